"""Spiking runtime: batched Numba kernels and the NeuralController built on them."""

from spikeosc.runtime.controller import ControllerConfigError, NeuralController

__all__ = ["ControllerConfigError", "NeuralController"]

"""Recorders: declared components of an episode that keep something beside the log.

A recorder is called after each control step by the Python backend (`rec(k)`) and gives the
compiled backend its `compiled_params()` (a named tuple the compiled loop fills); both write
the same arrays, so what the recorder returns does not depend on the backend that ran.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

# k0 <= k < k1: the window of control steps; out (k1 - k0, n_sub, N) uint8 spike counts of robot 0
RasterParams = namedtuple("RasterParams", ["k0", "k1", "out"])


class SpikeRaster:
    """Every spike (time, neuron) of robot 0 in the control steps [k_start, k_stop).

    The controller must keep its last period's spikes (`NeuralController(record=True)`). Counts
    are stored per neural step as uint8 (a neuron fires at most once per step: the refractory
    period exceeds dt), 1.3 MB per second of 5 x 256 neurons at dt = 0.5 ms.
    """

    def __init__(self, controller, k_start: int, k_stop: int):
        if not getattr(controller, "record", False):
            raise ValueError("SpikeRaster needs a controller built with record=True")
        if not 0 <= k_start <= k_stop:
            raise ValueError(f"spike window [{k_start}, {k_stop}) is not a range of control steps")
        self.ctrl = controller
        self.k_start, self.k_stop = int(k_start), int(k_stop)
        self.reset()

    def reset(self) -> None:
        c = self.ctrl
        self.out = np.zeros((self.k_stop - self.k_start, c.n_sub, c.n_neurons), dtype=np.uint8)

    def __call__(self, k: int) -> None:
        if self.k_start <= k < self.k_stop:
            self.out[k - self.k_start] = np.minimum(self.ctrl.last_spikes()[0], 255)

    def compiled_params(self) -> RasterParams:
        return RasterParams(self.k_start, self.k_stop, self.out)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(times [s], neuron indices): each spike at the end of its neural step."""
        kk, sub, idx = np.nonzero(self.out)
        n_sub = self.out.shape[1]
        times = (self.k_start + kk + (sub + 1) / n_sub) * self.ctrl.control_period
        return times, idx.astype(np.int64)

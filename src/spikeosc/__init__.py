"""spikeosc: task-space robot control with spiking silicon neurons."""

__version__ = "0.1.0"

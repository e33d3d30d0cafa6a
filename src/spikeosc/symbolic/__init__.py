"""Symbolic robot model and control law derived from the MJCF itself (see kinematics.py)."""

from spikeosc.symbolic.law import ControlLaw, task_force_law
from spikeosc.symbolic.model import SymbolicModel, coord_symbols, derive, force_symbols

__all__ = [
    "ControlLaw",
    "SymbolicModel",
    "coord_symbols",
    "derive",
    "force_symbols",
    "task_force_law",
]

"""Task-space control: PD force law, analytical operational-space controller, trajectories."""

from spikeosc.control.osc import AnalyticalController, Gains, TaskPD
from spikeosc.control.trajectory import ReachConfig, ReachTrajectory, make_reach_trajectory

__all__ = ["AnalyticalController", "Gains", "ReachConfig", "ReachTrajectory", "TaskPD", "make_reach_trajectory"]

"""Robot models: MJCF files shipped with spikeosc and the RobotModel wrapper."""

from spikeosc.robots.model import BUILTIN_ROBOTS, ModelError, RobotModel, builtin_path

__all__ = ["BUILTIN_ROBOTS", "ModelError", "RobotModel", "builtin_path"]

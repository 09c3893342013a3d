"""The robot: reach field (and, next, its motion planned on the MultibodyPlant)."""

from fallplan.robot.reach import RobotReach

__all__ = ["RobotReach"]

"""The robot: its reach field (numpy only) and its motion planned on the MultibodyPlant (Drake).

``RobotMotionPlanner`` is imported on first use, so that the numpy-only planning layer can use
the reach field without loading Drake.
"""

from fallplan.robot.reach import ConfigurationSpace, RobotReach

__all__ = ["ConfigurationSpace", "RobotMotionConfig", "RobotMotionPlanner", "RobotPlan", "RobotReach"]


def __getattr__(name):
    if name in ("RobotMotionConfig", "RobotMotionPlanner", "RobotPlan"):
        from fallplan.robot import motion

        return getattr(motion, name)
    raise AttributeError(f"module 'fallplan.robot' has no attribute {name!r}")

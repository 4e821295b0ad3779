"""ROS-free numerical core of parerr: designs, kinematics and local maximum errors.

Imports numpy and scipy only (PyYAML lazily, when a design file is read), so it can be used
and tested without ROS 2.
"""

from .analysis import MethodUsed, PoseErrors, Status, local_max_errors
from .design import (
    METHODS,
    DesignError,
    RobotDesign,
    builtin_robots,
    design_from_mapping,
    load_design,
)
from .single_pose import PoseResult, SinglePoseEvaluator

__all__ = [
    "METHODS",
    "DesignError",
    "MethodUsed",
    "PoseErrors",
    "PoseResult",
    "SinglePoseEvaluator",
    "RobotDesign",
    "Status",
    "builtin_robots",
    "design_from_mapping",
    "load_design",
    "local_max_errors",
]

"""ROS-free numerical core of parerr: designs, kinematics and local maximum errors.

Imports numpy and scipy only (numba optionally, PyYAML lazily when a design file is read), so
it can be used and tested without ROS 2.
"""

from .design import (
    MAX_DESIGN_FILE_BYTES,
    MAX_EDGE_POINTS,
    METHODS,
    DesignError,
    DesignWarning,
    RobotDesign,
    builtin_robots,
    design_from_mapping,
    load_design,
)
from .methods import (
    compiled_available,
    local_max_errors,
    resolve_method,
    select_backend,
)
from .results import MethodUsed, PoseErrors, PoseResult, Status
from .single_pose import SinglePoseEvaluator

__all__ = [
    "MAX_DESIGN_FILE_BYTES",
    "MAX_EDGE_POINTS",
    "METHODS",
    "DesignError",
    "DesignWarning",
    "MethodUsed",
    "PoseErrors",
    "PoseResult",
    "RobotDesign",
    "SinglePoseEvaluator",
    "Status",
    "builtin_robots",
    "compiled_available",
    "design_from_mapping",
    "load_design",
    "local_max_errors",
    "resolve_method",
    "select_backend",
]

"""Local maximum position and orientation errors at nominal poses (Briot & Bonev).

For a nominal pose X0 with joints q0 and joint errors bounded by |dq_i| <= eps_i, the actual
pose is the direct-kinematics solution at q0 + dq reached from X0. The local maxima of

    position error    |(x, y) - (x0, y0)|     and    orientation error    |phi - phi0|

over the box are computed by one of four methods:

``corners``
    the 8 corners of the box (exact when the paper's section III conditions do not hold);
``edges``
    n points on each of the 12 edges, corners included (maxima of the third kind);
``auto``
    the paper's procedure: corners, and edges for an error where one of its conditions holds
    somewhere in the box (orientation: two leg wrenches parallel; position: two wrenches meeting
    at the platform centre, or the direction of dX/dq_i varying by more than a threshold);
``exhaustive``
    an independent check: a dense grid through the whole box followed by bounded local
    maximisation (:mod:`.exhaustive`). Slow; for verification.

Poses that cannot be analysed get a status instead of an exception (see
:class:`.results.Status`).

Two backends give the same results behind the same function names, in the style of
``scipy.spatial.transform``: the compiled per-pose kernel (numba, all cores) and the vectorized
numpy code. :func:`select_backend` is the one place that chooses: compiled when numba is
installed and not disabled by ``PARERR_NO_NUMBA=1`` and the method is not ``exhaustive``,
numpy otherwise. Each backend module has ``NAME``, ``local_max_errors(design, poses, method,
edge_points) -> PoseErrors`` (arguments validated) and ``pose_evaluator(design, method,
edge_points)``, a function ``(x, y, phi) -> PoseErrors`` for one pose.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

from . import _compiled_backend, _numpy_backend
from .design import METHODS, RobotDesign
from .results import PoseErrors

#: Backend names accepted by :func:`select_backend` (None: the default choice).
BACKENDS = ("numpy", "compiled")


def compiled_available() -> bool:
    """True when the compiled kernel can be used (numba installed, not PARERR_NO_NUMBA)."""
    return _compiled_backend.AVAILABLE


def resolve_method(
    design: RobotDesign, method: str | None, edge_points: int | None
) -> tuple[str, int]:
    """The method and points per edge to use (None = the design's defaults), validated.

    Raises:
        ValueError: unknown method or edge_points < 2.
    """
    method = method or design.analysis.method
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)} (got {method!r})")
    edge_points = edge_points or design.analysis.edge_points
    if edge_points < 2:
        raise ValueError(f"edge_points must be >= 2 (got {edge_points})")
    return method, edge_points


def select_backend(method: str, prefer: str | None = None) -> ModuleType:
    """The backend that runs ``method``: the compiled one when available and the method is
    not ``exhaustive``, else numpy. ``prefer="numpy"`` or ``"compiled"`` forces one.

    Raises:
        ValueError: unknown ``prefer``, or ``"compiled"`` where it cannot run ``method``.
    """
    compiled = compiled_available() and method in _compiled_backend.METHODS
    if prefer is None:
        return _compiled_backend if compiled else _numpy_backend
    if prefer not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)} (got {prefer!r})")
    if prefer == "compiled" and not compiled:
        if not compiled_available():
            raise ValueError("the compiled backend is unavailable (numba missing or disabled)")
        raise ValueError(f"the compiled backend cannot run method {method!r}")
    return _compiled_backend if prefer == "compiled" else _numpy_backend


def local_max_errors(
    design: RobotDesign,
    poses: np.ndarray,
    method: str | None = None,
    edge_points: int | None = None,
    *,
    backend: str | None = None,
) -> PoseErrors:
    """Local maximum position and orientation errors at each nominal pose.

    Args:
        design: the robot.
        poses: (N, 3) or (3,) nominal poses (x [m], y [m], phi [rad]).
        method: ``corners``, ``edges``, ``auto`` or ``exhaustive``; None = design default.
        edge_points: points per box edge including corners; None = design default.
        backend: None (the default choice), ``"numpy"`` or ``"compiled"``: see
            :func:`select_backend`.
    Returns:
        :class:`PoseErrors` for the N poses (never raises for bad poses: see ``status``).
    """
    method, edge_points = resolve_method(design, method, edge_points)
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must have shape (N, 3) (got {poses.shape})")
    return select_backend(method, backend).local_max_errors(design, poses, method, edge_points)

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
installed and not disabled by ``PARERR_NO_NUMBA=1`` and the method is not ``exhaustive``, and
the work pays for loading it (see :func:`select_backend`), numpy otherwise. The compiled
backend is imported only when it is chosen, and numba with it (about 0.6 s of imports and type
registries) only when its JIT kernels are needed: ``corners`` runs the same kernel compiled
ahead of time when ``make setup`` built it (:mod:`.kernel_build`). Each backend module has
``NAME``, ``local_max_errors(design, poses, method, edge_points) -> PoseErrors`` (arguments
validated; ``auto``'s edge maxima are refined here, :func:`local_max_errors`) and
``pose_evaluator(design, method, edge_points)``, a function ``(x, y, phi) -> PoseResult`` for
one pose, refined in it (:class:`.SinglePoseEvaluator`).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from types import ModuleType

import numpy as np

from . import _numpy_backend
from ._kernel_layout import METHOD_CODES
from .design import MAX_EDGE_POINTS, METHODS, RobotDesign
from .edge_maxima import refine_edge_maxima
from .kernel_build import numba_disabled
from .results import PoseErrors

#: Backend names accepted by :func:`select_backend` (None: the default choice).
BACKENDS = ("numpy", "compiled")

#: Methods the compiled kernel runs.
COMPILED_METHODS = tuple(METHOD_CODES)

#: Fewest direct-kinematics solves (poses x box points) for which the default choice loads the
#: compiled backend when it is not loaded yet: loading numba and the cached kernel costs about
#: 0.5 s, in which the numpy backend does a few hundred thousand corner solves. The choice
#: depends on the call alone (not on what ran before), so a call's numbers are reproducible;
#: callers that make many small calls (studies) pass ``poses=None``.
COMPILED_MIN_SOLVES = 200_000

_COMPILED_MODULE = f"{__package__}._compiled_backend"


def compiled_available() -> bool:
    """True when the compiled kernel can be used (numba installed, not PARERR_NO_NUMBA).
    Does not import numba."""
    if _COMPILED_MODULE in sys.modules:
        return sys.modules[_COMPILED_MODULE].AVAILABLE
    if numba_disabled():
        return False
    return importlib.util.find_spec("numba") is not None


def _solves(method: str, poses: int, edge_points: int | None) -> int:
    """Direct-kinematics solves of ``poses`` poses at most (auto: as if edges were needed)."""
    if method == "corners":
        return 8 * poses
    return (8 + 12 * max(0, (edge_points or 21) - 2)) * poses


def resolve_method(
    design: RobotDesign, method: str | None, edge_points: int | None
) -> tuple[str, int]:
    """The method and points per edge to use (None = the design's defaults), validated.

    Raises:
        ValueError: unknown method, or edge_points not an integer in 2..MAX_EDGE_POINTS.
    """
    method = method or design.analysis.method
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)} (got {method!r})")
    edge_points = edge_points or design.analysis.edge_points
    if (
        isinstance(edge_points, bool)
        or not isinstance(edge_points, int | np.integer)
        or not 2 <= edge_points <= MAX_EDGE_POINTS
    ):
        raise ValueError(
            f"edge_points must be an integer >= 2 and <= {MAX_EDGE_POINTS} (got {edge_points!r})"
        )
    edge_points = int(edge_points)
    return method, edge_points


def select_backend(
    method: str,
    prefer: str | None = None,
    *,
    poses: int | None = None,
    edge_points: int | None = None,
) -> ModuleType:
    """The backend that runs ``method``; ``prefer="numpy"`` or ``"compiled"`` forces one.

    The default choice is the compiled backend when it is available and runs the method (not
    ``exhaustive``), and either it is loaded already in this process, or the work is unknown
    (``poses=None``: a long-running caller such as :class:`.SinglePoseEvaluator`, or one that
    makes many calls), or the work (``poses`` poses, ``edge_points`` per edge) has at least
    :data:`COMPILED_MIN_SOLVES` solves. Otherwise numpy: a handful of poses is done before
    numba would be imported.

    Raises:
        ValueError: unknown ``prefer``, or ``"compiled"`` where it cannot run ``method``.
    """
    compiled = compiled_available() and method in COMPILED_METHODS
    if prefer is None:
        if compiled and not (
            poses is None
            or _COMPILED_MODULE in sys.modules
            or _solves(method, poses, edge_points) >= COMPILED_MIN_SOLVES
        ):
            compiled = False
        return _compiled(method) if compiled else _numpy_backend
    if prefer not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)} (got {prefer!r})")
    if prefer == "compiled" and not compiled:
        if not compiled_available():
            raise ValueError("the compiled backend is unavailable (numba missing or disabled)")
        raise ValueError(f"the compiled backend cannot run method {method!r}")
    return _compiled(method) if prefer == "compiled" else _numpy_backend


def _compiled(method: str) -> ModuleType:
    """The compiled backend, imported on first use, with the kernel of ``method`` loaded (its
    ``prepare`` imports numba and the JIT kernels unless the kernel compiled ahead of time
    will do)."""
    backend = importlib.import_module(_COMPILED_MODULE)
    backend.prepare(method)
    return backend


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
        backend: None (the default choice for this many poses), ``"numpy"`` or
            ``"compiled"``: see :func:`select_backend`.
    Returns:
        :class:`PoseErrors` for the N poses (never raises for bad poses: see ``status``).
    """
    method, edge_points = resolve_method(design, method, edge_points)
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must have shape (N, 3) (got {poses.shape})")
    chosen = select_backend(method, backend, poses=len(poses), edge_points=edge_points)
    return refine_edge_maxima(design, chosen.local_max_errors(design, poses, method, edge_points))

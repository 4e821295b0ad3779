"""One pose at a time, at the lowest latency: the node's compute path.

The backend's ``pose_evaluator`` does the work: the compiled one runs the kernel on the pose and
builds the :class:`.results.PoseResult` straight from the kernel's output row
(:func:`._compiled_backend.decode_pose`), with no :class:`.results.PoseErrors` in between; the
numpy one reads it from its one-pose columns. ``auto``'s edge maxima are refined in both.
"""

from __future__ import annotations

import numpy as np

from .design import RobotDesign
from .methods import resolve_method, select_backend
from .results import PoseResult


class SinglePoseEvaluator:
    """Low-latency analysis of one pose at a time, for a fixed design and method.

    ``evaluate(x, y, phi)`` gives the same numbers, status, detail and method description as
    ``local_max_errors(design, [[x, y, phi]], method, edge_points).record(0)``, in a few tens
    of microseconds with the compiled kernel (about a millisecond on the numpy backend, and
    always for ``exhaustive``). Construction validates the arguments and, unless
    ``warm_up=False``, runs one pose so that compiling or loading the cached kernel (seconds the
    very first time, well under a second from the on-disk cache) happens here and not in the
    first real call. ``evaluate`` is thread-safe (it keeps no per-call state). ``backend``
    forces ``"numpy"`` or ``"compiled"`` (see :func:`.methods.select_backend`).

    Raises:
        ValueError: unknown method or edge_points < 2 (as :func:`.methods.local_max_errors`),
            or a backend that cannot run the method.
    """

    def __init__(
        self,
        design: RobotDesign,
        method: str | None = None,
        edge_points: int | None = None,
        *,
        warm_up: bool = True,
        backend: str | None = None,
    ):
        method, edge_points = resolve_method(design, method, edge_points)
        self.design = design
        self.method = method
        self.edge_points = edge_points
        chosen = select_backend(method, backend)
        #: Name of the backend evaluate() runs: "compiled" or "numpy".
        self.backend = chosen.NAME
        self._evaluate = chosen.pose_evaluator(design, method, edge_points)
        if warm_up:
            centre = np.mean(design.workspace.bounds(), axis=0)
            self.evaluate(float(centre[0]), float(centre[1]), 0.0)

    @property
    def compiled(self) -> bool:
        """True when evaluate() runs the compiled kernel."""
        return self.backend == "compiled"

    def evaluate(self, x: float, y: float, phi: float) -> PoseResult:
        """Local maximum errors at the nominal pose (x [m], y [m], phi [rad])."""
        return self._evaluate(x, y, phi)

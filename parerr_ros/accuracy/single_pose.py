"""One pose at a time, at the lowest latency: the node's compute path."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _kernels
from .analysis import (
    MethodUsed,
    PoseErrors,
    Status,
    _local_max_errors_numpy,
    _method_description,
    resolve_method,
)
from .compiled import compiled_kernel_used, detail_from_kernel, edge_interiors
from .design import RobotDesign


def _number(value: float) -> float | None:
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class PoseResult:
    """Results for one pose (SI units), as returned by :meth:`SinglePoseEvaluator.evaluate`.

    The fields mirror :meth:`PoseErrors.record`: NaN (not None) marks a missing value here;
    :meth:`record` gives the JSON-ready dict, identical to ``PoseErrors.record(0)``.
    """

    x: float
    y: float
    phi: float
    status: Status
    status_detail: str
    method: str  # description, as PoseErrors.method_description
    position_method: MethodUsed
    orientation_method: MethodUsed
    max_position_error: float  # [m], NaN unless OK
    max_orientation_error: float  # [rad], NaN unless OK
    nominal_joints: tuple[float, float, float]
    position_worst_joint_errors: tuple[float, float, float]
    orientation_worst_joint_errors: tuple[float, float, float]
    min_singularity_measure: float

    @property
    def ok(self) -> bool:
        return self.status == Status.OK

    def record(self) -> dict:
        """JSON-ready dict, equal to ``PoseErrors.record(0)`` for the same pose."""
        return {
            "x": _number(self.x),
            "y": _number(self.y),
            "phi": _number(self.phi),
            "status": self.status.name.lower(),
            "status_detail": self.status_detail,
            "method": self.method,
            "position_method": self.position_method.name.lower(),
            "orientation_method": self.orientation_method.name.lower(),
            "max_position_error": _number(self.max_position_error),
            "max_orientation_error": _number(self.max_orientation_error),
            "nominal_joints": [_number(v) for v in self.nominal_joints],
            "position_worst_joint_errors": [_number(v) for v in self.position_worst_joint_errors],
            "orientation_worst_joint_errors": [
                _number(v) for v in self.orientation_worst_joint_errors
            ],
            "min_singularity_measure": _number(self.min_singularity_measure),
        }

    @classmethod
    def from_pose_errors(cls, result: PoseErrors, index: int = 0) -> PoseResult:
        """The ``index``-th pose of a :class:`PoseErrors`."""
        x, y, phi = (float(v) for v in result.poses[index])
        return cls(
            x=x,
            y=y,
            phi=phi,
            status=Status(int(result.status[index])),
            status_detail=result.details.get(index, ""),
            method=result.method_description(index),
            position_method=MethodUsed(int(result.position_method[index])),
            orientation_method=MethodUsed(int(result.orientation_method[index])),
            max_position_error=float(result.max_position_error[index]),
            max_orientation_error=float(result.max_orientation_error[index]),
            nominal_joints=tuple(float(v) for v in result.nominal_joints[index]),
            position_worst_joint_errors=tuple(
                float(v) for v in result.position_worst_joint_errors[index]
            ),
            orientation_worst_joint_errors=tuple(
                float(v) for v in result.orientation_worst_joint_errors[index]
            ),
            min_singularity_measure=float(result.min_type2_measure[index]),
        )


class SinglePoseEvaluator:
    """Low-latency analysis of one pose at a time, for a fixed design and method.

    ``evaluate(x, y, phi)`` gives the same numbers, status, detail and method description as
    ``local_max_errors(design, [[x, y, phi]], method, edge_points).record(0)``, in a few tens
    of microseconds with the compiled kernel (about a millisecond on the numpy fallback, and
    always for ``exhaustive``). Construction validates the arguments and, unless
    ``warm_up=False``, runs one pose so that compiling or loading the cached kernel (seconds the
    very first time, well under a second from the on-disk cache) happens here and not in the
    first real call. ``evaluate`` is thread-safe (it keeps no per-call state).

    Raises:
        ValueError: unknown method or edge_points < 2 (as :func:`local_max_errors`).
    """

    def __init__(
        self,
        design: RobotDesign,
        method: str | None = None,
        edge_points: int | None = None,
        *,
        warm_up: bool = True,
    ):
        method, edge_points = resolve_method(design, method, edge_points)
        self.design = design
        self.method = method
        self.edge_points = edge_points
        #: True when evaluate() runs the compiled kernel.
        self.compiled = compiled_kernel_used(method)
        if self.compiled:
            self._prm, self._kinds = _kernels.pack_design(design)
            self._interior = edge_interiors(method, edge_points)
            self._n_inner = max(0, edge_points - 2)
            self._method_code = _kernels.METHOD_CODES[method]
        self._threshold = design.analysis.direction_threshold
        if warm_up:
            centre = np.mean(design.workspace.bounds(), axis=0)
            self.evaluate(float(centre[0]), float(centre[1]), 0.0)

    def evaluate(self, x: float, y: float, phi: float) -> PoseResult:
        """Local maximum errors at the nominal pose (x [m], y [m], phi [rad])."""
        if not self.compiled:
            result = _local_max_errors_numpy(
                self.design, np.array([[x, y, phi]], dtype=float), self.method, self.edge_points
            )
            return PoseResult.from_pose_errors(result, 0)
        k = _kernels
        fout = np.empty((1, k.N_FLOAT_OUT))
        iout = np.empty((1, k.N_INT_OUT), dtype=np.uint8)
        k.analyse_poses(
            self._prm,
            self._kinds,
            np.array([[x, y, phi]], dtype=float),
            self._method_code,
            self._interior,
            self._n_inner,
            fout,
            iout,
            np.zeros(4, dtype=np.int64),
        )
        f = fout[0].tolist()
        i = iout[0].tolist()
        status = Status(i[k.I_STATUS])
        detail = ""
        if i[k.I_REASON]:
            detail = detail_from_kernel(
                self.design, i[k.I_REASON], i[k.I_REASON_LEG], f[k.F_REASON_VALUE], f[0:3]
            )
        position_method = MethodUsed(i[k.I_POSMETHOD])
        orientation_method = MethodUsed(i[k.I_ORIMETHOD])
        description = _method_description(
            self.method,
            status,
            position_method,
            orientation_method,
            i[k.I_MEET : k.I_MEET + 3],
            f[k.F_DIRVAR : k.F_DIRVAR + 3],
            i[k.I_PARALLEL : k.I_PARALLEL + 3],
            self._threshold,
        )
        return PoseResult(
            x=float(x),
            y=float(y),
            phi=float(phi),
            status=status,
            status_detail=detail,
            method=description,
            position_method=position_method,
            orientation_method=orientation_method,
            max_position_error=f[k.F_MAXPOS],
            max_orientation_error=f[k.F_MAXORI],
            nominal_joints=tuple(f[k.F_Q0 : k.F_Q0 + 3]),
            position_worst_joint_errors=tuple(f[k.F_POSDQ : k.F_POSDQ + 3]),
            orientation_worst_joint_errors=tuple(f[k.F_ORIDQ : k.F_ORIDQ + 3]),
            min_singularity_measure=f[k.F_MINT2],
        )

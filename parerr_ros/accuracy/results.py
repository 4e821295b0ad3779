"""The one result type of the analysis, its enums and its texts.

:class:`PoseErrors` holds the results of N poses as columns; :class:`PoseResult` is the result
of one pose (the node's single-pose path): the compiled backend builds it straight from the
kernel's output row, and :meth:`PoseResult.from_pose_errors` reads it from a :class:`PoseErrors`
row (the numpy backend, batches); :meth:`PoseResult.record` is the one mapping from a result to a
JSON-ready dict. :class:`Status`, :class:`MethodUsed` and :class:`Reason` are
defined here once; the compiled kernel derives its integer codes from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from enum import Enum, IntEnum

import numpy as np

from .design import RobotDesign
from .units import degrees_text

#: Leg pairs (i, j), index of the third leg k: condition for pair (i, j) concerns dX/dq_k.
LEG_PAIRS = ((0, 1, 2), (0, 2, 1), (1, 2, 0))


class Status(IntEnum):
    """Outcome of the analysis of one pose; values match ``parerr_msgs/PoseError``."""

    OK = 0
    UNREACHABLE = 1
    SINGULAR = 2
    INVALID = 3
    NO_CONVERGENCE = 4


class MethodUsed(IntEnum):
    """How one error value was obtained."""

    NONE = 0  # no value (status not OK)
    CORNERS = 1
    EDGES = 2  # the paper's n points per edge (``edges``)
    EXHAUSTIVE = 3
    EDGES_REFINED = 4  # ``auto``: the edges' sampled maxima refined to the edge maxima


class Reason(IntEnum):
    """Why a pose is not OK; the compiled kernel reports it, :func:`detail_text` words it."""

    NONE = 0
    INVALID = 1
    LEG_CANNOT_REACH = 2
    JOINT_LIMITS = 3
    TYPE2_FLIP = 4
    TYPE2_MEASURE = 5
    TYPE1_FLIP = 6
    TYPE1_MEASURE = 7
    CORNER_NO_CONVERGENCE = 8
    EDGE_NO_CONVERGENCE = 9


#: Members by value (the values are 0, 1, ...): lookups cheaper than Enum calls, for the
#: single-pose latency (``STATUS_BY_CODE[code]`` is ``Status(code)``).
STATUS_BY_CODE = tuple(Status)
METHOD_USED_BY_CODE = tuple(MethodUsed)
_METHOD_NAMES = tuple(member.name.lower() for member in MethodUsed)

INVALID_TEXT = "pose has a NaN or infinite value"
CORNER_NO_CONVERGENCE_TEXT = "direct kinematics did not converge at a box corner"
EDGE_NO_CONVERGENCE_TEXT = "direct kinematics did not converge at a box edge or interior point"


def unreachable_text(design: RobotDesign, leg_index: int, value: float) -> str:
    """Detail of an UNREACHABLE pose: leg cannot reach (value NaN) or joint box off limits."""
    if np.isnan(value):
        return f"leg {leg_index + 1} cannot reach the pose"
    low, high = design.legs[leg_index].joint_limits
    eps = design.eps[leg_index]
    return (
        f"joint {leg_index + 1} range [{value - eps:.6g}, {value + eps:.6g}] "
        f"leaves its limits [{low:.6g}, {high:.6g}]"
    )


def singular_text(which: int, flip: bool, value: float, threshold: float) -> str:
    """Detail of a SINGULAR pose; which = 2 (Type 2) or 1 (Type 1)."""
    if which == 2:
        reason = (
            "det A changes sign in the box"
            if flip
            else f"Type 2 measure {value:.3g} below {threshold:g}"
        )
        return f"near a Type 2 singularity: {reason}"
    reason = (
        "a leg Jacobian entry changes sign"
        if flip
        else f"Type 1 measure {value:.3g} below {threshold:g}"
    )
    return f"near a Type 1 singularity: {reason}"


def detail_text(design: RobotDesign, reason: int, leg: int, value: float, q0) -> str:
    """The status detail of a pose from its :class:`Reason` (not NONE), the leg concerned,
    the measure below its threshold (SINGULAR) and the nominal joints q0."""
    thresholds = design.analysis
    if reason == Reason.INVALID:
        return INVALID_TEXT
    if reason in (Reason.LEG_CANNOT_REACH, Reason.JOINT_LIMITS):
        return unreachable_text(design, leg, q0[leg])
    if reason in (Reason.TYPE2_FLIP, Reason.TYPE2_MEASURE):
        return singular_text(2, reason == Reason.TYPE2_FLIP, value, thresholds.type2_threshold)
    if reason in (Reason.TYPE1_FLIP, Reason.TYPE1_MEASURE):
        return singular_text(1, reason == Reason.TYPE1_FLIP, value, thresholds.type1_threshold)
    if reason == Reason.CORNER_NO_CONVERGENCE:
        return CORNER_NO_CONVERGENCE_TEXT
    return EDGE_NO_CONVERGENCE_TEXT


def position_reasons(meet, variation, threshold: float) -> list[str]:
    """Conditions of section III.B that fired: wrench pairs meeting at the platform centre
    (``meet``, per pair) and directions of dX/dq_k varying more than ``threshold`` [rad]."""
    reasons = [
        f"wrenches {i + 1}-{j + 1} meet at platform centre"
        for p, (i, j, _) in enumerate(LEG_PAIRS)
        if meet[p]
    ]
    for k in range(3):
        if variation[k] > threshold:
            reasons.append(f"direction of dX/dq{k + 1} varies {degrees_text(variation[k])}")
    return reasons


def orientation_reasons(parallel) -> list[str]:
    """Conditions of section III.A that fired: wrench pairs that can become parallel."""
    return [
        f"parallel wrenches {i + 1}-{j + 1}" for p, (i, j, _) in enumerate(LEG_PAIRS) if parallel[p]
    ]


def method_description(
    method, status, position_method, orientation_method, meet, variation, parallel, threshold
) -> str:
    """Which method gave each value and, for ``auto``, why, e.g.
    ``auto: position=corners; orientation=edges (parallel wrenches 1-2)``."""
    if status != Status.OK:
        return method
    pos = _METHOD_NAMES[position_method]
    ori = _METHOD_NAMES[orientation_method]
    if method != "auto":
        return method if pos == ori else f"{method}: position={pos}; orientation={ori}"
    pos_reasons = position_reasons(meet, variation, threshold)
    ori_reasons = orientation_reasons(parallel)
    pos_text = f"{pos} ({', '.join(pos_reasons)})" if pos_reasons else pos
    ori_text = f"{ori} ({', '.join(ori_reasons)})" if ori_reasons else ori
    return f"auto: position={pos_text}; orientation={ori_text}"


@dataclass
class PoseErrors:
    """Results for N poses. Units: m for positions, rad for angles, joint units per leg.

    Attributes:
        poses: (N, 3) nominal poses.
        status: (N,) :class:`Status` values.
        details: reason text for poses whose status is not OK, by pose index.
        nominal_joints: (N, 3) q0 (NaN where unreachable).
        max_position_error: (N,) [m], NaN unless OK.
        max_orientation_error: (N,) [rad], NaN unless OK.
        position_worst_joint_errors: (N, 3) dq attaining the position maximum.
        orientation_worst_joint_errors: (N, 3) dq attaining the orientation maximum.
        position_method, orientation_method: (N,) :class:`MethodUsed` values.
        parallel_wrenches: (N, 3) the pair (1-2, 1-3, 2-3) can become parallel in the box.
        wrenches_meet_centre: (N, 3) the pair can meet at the platform centre in the box.
        direction_variation: (N, 3) largest change of the direction of dX/dq_i along a box
            edge on which only q_i moves [rad]. These three (the section III conditions)
            are evaluated for ``edges``, ``auto`` and ``exhaustive`` only: with ``corners``
            they stay False / NaN.
        min_type2_measure: (N,) smallest |normalised det A| over nominal and corners.
        method: method requested; edge_points: points per edge used by edges/auto.
    """

    poses: np.ndarray
    status: np.ndarray
    details: dict[int, str]
    nominal_joints: np.ndarray
    max_position_error: np.ndarray
    max_orientation_error: np.ndarray
    position_worst_joint_errors: np.ndarray
    orientation_worst_joint_errors: np.ndarray
    position_method: np.ndarray
    orientation_method: np.ndarray
    parallel_wrenches: np.ndarray
    wrenches_meet_centre: np.ndarray
    direction_variation: np.ndarray
    min_type2_measure: np.ndarray
    method: str
    edge_points: int
    direction_threshold: float = field(default=math.radians(1.0))

    @classmethod
    def empty(cls, poses: np.ndarray, method: str, edge_points: int, design: RobotDesign):
        """All poses OK with no values yet (NaN, method NONE, no condition)."""
        count = len(poses)
        nan1, nan3 = np.full(count, np.nan), np.full((count, 3), np.nan)
        return cls(
            poses=poses,
            status=np.zeros(count, dtype=np.uint8),
            details={},
            nominal_joints=nan3.copy(),
            max_position_error=nan1.copy(),
            max_orientation_error=nan1.copy(),
            position_worst_joint_errors=nan3.copy(),
            orientation_worst_joint_errors=nan3.copy(),
            position_method=np.zeros(count, dtype=np.uint8),
            orientation_method=np.zeros(count, dtype=np.uint8),
            parallel_wrenches=np.zeros((count, 3), dtype=bool),
            wrenches_meet_centre=np.zeros((count, 3), dtype=bool),
            direction_variation=nan3.copy(),
            min_type2_measure=nan1.copy(),
            method=method,
            edge_points=edge_points,
            direction_threshold=design.analysis.direction_threshold,
        )

    def __len__(self) -> int:
        return len(self.status)

    def method_description(self, index: int) -> str:
        """Which method gave each value and, for ``auto``, why (see :func:`method_description`)."""
        return method_description(
            self.method,
            int(self.status[index]),
            int(self.position_method[index]),
            int(self.orientation_method[index]),
            self.wrenches_meet_centre[index].tolist(),
            self.direction_variation[index].tolist(),
            self.parallel_wrenches[index].tolist(),
            self.direction_threshold,
        )

    def position_reasons(self, index: int) -> list[str]:
        """Conditions of section III.B that fired at this pose."""
        return position_reasons(
            self.wrenches_meet_centre[index],
            self.direction_variation[index],
            self.direction_threshold,
        )

    def orientation_reasons(self, index: int) -> list[str]:
        """Conditions of section III.A that fired at this pose."""
        return orientation_reasons(self.parallel_wrenches[index])

    def pose_result(self, index: int) -> PoseResult:
        """The ``index``-th pose as a :class:`PoseResult`."""
        return PoseResult.from_pose_errors(self, index)

    def record(self, index: int) -> dict:
        """One pose as a JSON-ready dict (SI units); see :meth:`PoseResult.record`."""
        return PoseResult.from_pose_errors(self, index).record()


def _number(value: float) -> float | None:
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class PoseResult:
    """Results for one pose (SI units), as returned by ``SinglePoseEvaluator.evaluate``.

    The same values as that pose's row of a :class:`PoseErrors` (:meth:`from_pose_errors`);
    NaN (not None) marks a missing value here. The field names are the keys of :meth:`record`.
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
        """JSON-ready dict: enums as lower-case names, NaN and infinities as None."""
        out = {}
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, Enum):
                value = value.name.lower()
            elif isinstance(value, tuple):
                value = [_number(v) for v in value]
            elif isinstance(value, float):
                value = _number(value)
            out[item.name] = value
        return out

    @classmethod
    def from_pose_errors(cls, result: PoseErrors, index: int = 0) -> PoseResult:
        """The ``index``-th pose of a :class:`PoseErrors`."""
        x, y, phi = result.poses[index].tolist()
        status = int(result.status[index])
        position_method = int(result.position_method[index])
        orientation_method = int(result.orientation_method[index])
        return cls(
            x=x,
            y=y,
            phi=phi,
            status=STATUS_BY_CODE[status],
            status_detail=result.details.get(index, ""),
            method=result.method_description(index),
            position_method=METHOD_USED_BY_CODE[position_method],
            orientation_method=METHOD_USED_BY_CODE[orientation_method],
            max_position_error=float(result.max_position_error[index]),
            max_orientation_error=float(result.max_orientation_error[index]),
            nominal_joints=tuple(result.nominal_joints[index].tolist()),
            position_worst_joint_errors=tuple(result.position_worst_joint_errors[index].tolist()),
            orientation_worst_joint_errors=tuple(
                result.orientation_worst_joint_errors[index].tolist()
            ),
            min_singularity_measure=float(result.min_type2_measure[index]),
        )

"""Parts shared by the two forms of the certified item bounds (:mod:`.cell_bounds`, the
inverse-kinematics form; :mod:`.closure_bounds`, the closure form): their result type and
reasons, the rounding margin, the Krawczyk trial schedule, the affine part's maximum over an
item's vertices and the magnitude |I - Y M| over an interval matrix M."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .interval_kinematics import gradient_enclosure, limits_crossed
from .intervals import Interval
from .intervals import outward_down as _down
from .intervals import outward_up as _up
from .kinematics import constraint_jacobians, det3, inverse_kinematics

#: Relative margin on the floating-point sums after the interval enclosures: their error is
#: below 4 ulp (1e-15), see docs/certified-bound.md.
ROUNDING_MARGIN = 1e-13

#: Krawczyk tries per item (each inflates the trial box D by :data:`INFLATION`).
KRAWCZYK_TRIES = 4
INFLATION = 1.5


class CellReason(enum.IntEnum):
    """Why a cell has no bound (0: it has one). Ordered by precedence when several apply."""

    CERTIFIED = 0
    UNREACHABLE = 1
    JOINT_LIMITS = 2
    TYPE1 = 3
    TYPE2 = 4
    NOT_PROVEN = 5

    @property
    def label(self) -> str:
        return _LABELS[self]


_LABELS = {
    CellReason.CERTIFIED: "certified",
    CellReason.UNREACHABLE: "unreachable pose (a leg cannot reach)",
    CellReason.JOINT_LIMITS: "joint limits crossed",
    CellReason.TYPE1: "Type 1 singularity (a leg's inverse kinematics degenerates)",
    CellReason.TYPE2: "Type 2 singularity (det of dg/dp changes sign)",
    CellReason.NOT_PROVEN: "uniqueness of the assembly-mode solution not provable",
}


@dataclass(frozen=True)
class ItemBounds:
    """Bounds over N items, each a cell of nominal poses times a sub-box of joint errors.

    Attributes:
        reason: (N,) :class:`CellReason` codes; the bounds hold where it is CERTIFIED.
        position, orientation: (N,) upper bounds of |d_xy| [m] and |d_phi| [rad] over the item.
        centre_error: (N, 3) d*, the error at the item's centre (nominal pose and joint errors).
        box_radius: (N, 3) D: for every (p0, dq) of the item the actual pose is the only one in
            p0 + d* + [-D, D] [m, m, rad].
        enclosure_radius: (N, 3) K <= D: it lies in p0 + d* + [-K, K].
        joint_reach: (N, 3) the trial radius D that the joint sub-box alone asks for,
            INFLATION (|Y| r + |Y n|) [m, m, rad]: against the cell's half widths, it says
            whether a failed test is the cell's width or the joint box's.
        cell_limited: (N,) for the items the closure form tried and could not prove: 1.0
            where its test failed on the cell's width more than on the joint box's (a smaller
            joint sub-box would not help), else 0.0; NaN where the closure form did not say
            (the certifier then compares ``joint_reach`` with the cell's half widths).
    """

    reason: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    centre_error: np.ndarray
    box_radius: np.ndarray
    enclosure_radius: np.ndarray
    joint_reach: np.ndarray
    cell_limited: np.ndarray | None = None


_CORNER_SIGNS = np.array([[1.0 if (i >> b) & 1 else -1.0 for b in range(3)] for i in range(8)])


def affine_maxima(constant, inverse, slope, half, dq_half, remainder):
    """Upper bounds of |d_xy| and |d_phi| over an item, d = constant + Y v - P u + rho with
    |u| <= h, |v| <= r, |rho| <= remainder: the affine part's largest norm is at one of the 64
    vertices (a norm of an affine map is convex), and each sum is rounded up."""
    signs = _CORNER_SIGNS
    joint_corners = np.einsum("nij,nvj->nvi", inverse, dq_half[:, None, :] * signs)  # (N, 8, 3)
    pose_corners = np.einsum("nij,nvj->nvi", slope, half[:, None, :] * signs)  # (N, 8, 3)
    planar_sq = sum(
        (
            constant[:, None, None, axis]
            + joint_corners[:, :, None, axis]
            - pose_corners[:, None, :, axis]
        )
        ** 2
        for axis in (0, 1)
    )  # (N, 8, 8): the squared planar norm at each vertex pair
    planar = np.sqrt(planar_sq.reshape(len(constant), -1).max(axis=1))
    scale = (
        np.abs(constant)
        + np.einsum("nij,nj->ni", np.abs(inverse), dq_half)
        + np.einsum("nij,nj->ni", np.abs(slope), half)
    )
    position = (
        planar
        + np.hypot(remainder[:, 0], remainder[:, 1])
        + ROUNDING_MARGIN * np.hypot(scale[:, 0], scale[:, 1])
    ) * (1.0 + ROUNDING_MARGIN)
    orientation = (scale[:, 2] + remainder[:, 2] + ROUNDING_MARGIN * scale[:, 2]) * (
        1.0 + ROUNDING_MARGIN
    )
    return position, orientation


@dataclass(frozen=True)
class ItemFrame:
    """What both forms start from, over N items: the cells' (x, y, phi) Intervals (N,), their
    centres p_c and half widths h (N, 3), the joint sub-boxes' ends, centres dq_c and half
    widths r (N, 3), and the cells' inverse-kinematics enclosures (G = dg/dp as lo, hi
    (N, 3, 3), the joint values, unreachable, degenerate, joint limits crossed (N,)). Built by
    :func:`.cell_bounds.item_bounds`, so that a form tried after another one does not
    enclose the same cells again."""

    cell: tuple
    centre: np.ndarray
    half: np.ndarray
    dq_lo: np.ndarray
    dq_hi: np.ndarray
    dq_centre: np.ndarray
    dq_half: np.ndarray
    gradient_lo: np.ndarray
    gradient_hi: np.ndarray
    joints: Interval
    unreachable: np.ndarray
    degenerate: np.ndarray
    limits: np.ndarray
    #: (N, 3) or None: the smallest trial box D of Krawczyk's test (a caller that needs
    #: uniqueness in a box at least that large, as the branch check does)
    least_box: np.ndarray | None = None

    @classmethod
    def build(cls, design, cells: np.ndarray, dq_lo: np.ndarray, dq_hi: np.ndarray):
        """The frame of ``cells`` (N, 6) as x_lo, x_hi, y_lo, y_hi, phi_lo, phi_hi [m, rad]
        and joint sub-boxes ``dq_lo``, ``dq_hi`` (N, 3)."""
        cell = tuple(Interval.hull(cells[:, 2 * k], cells[:, 2 * k + 1]) for k in range(3))
        dq_centre = 0.5 * (dq_lo + dq_hi)
        g_lo, g_hi, joints, unreachable, degenerate = gradient_enclosure(design, *cell)
        return cls(
            cell=cell,
            centre=np.stack([v.mid for v in cell], axis=1),
            half=np.stack([half_width(v) for v in cell], axis=1),
            dq_lo=dq_lo,
            dq_hi=dq_hi,
            dq_centre=dq_centre,
            dq_half=_up(np.maximum(dq_hi - dq_centre, dq_centre - dq_lo)),
            gradient_lo=g_lo,
            gradient_hi=g_hi,
            joints=joints,
            unreachable=unreachable,
            degenerate=degenerate,
            limits=limits_crossed(design, joints),
        )

    def subset(self, index: np.ndarray) -> ItemFrame:
        """The frame of the items ``index``."""
        return ItemFrame(
            cell=tuple(v[index] for v in self.cell),
            **{
                name: None if getattr(self, name) is None else getattr(self, name)[index]
                for name in self.__dataclass_fields__
                if name != "cell"
            },
        )


def mid_radius(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A midpoint of [lo, hi] (as :attr:`.intervals.Interval.mid`) and an upper bound of its
    distance to either end."""
    mid = 0.5 * lo + 0.5 * hi
    return mid, _up(np.maximum(hi - mid, mid - lo))


def half_width(interval: Interval) -> np.ndarray:
    """An upper bound of the distance from ``interval.mid`` to either end."""
    return mid_radius(interval.lo, interval.hi)[1]


def contraction_magnitude(inverse: np.ndarray, g_lo: np.ndarray, g_hi: np.ndarray) -> np.ndarray:
    """An upper bound of |I - Y G| over G in [g_lo, g_hi], (N, 3, 3), rounding included:
    |I - Y G_mid| + |Y| G_rad, plus a margin covering the float products and sums."""
    g_mid = 0.5 * (g_lo + g_hi)
    g_rad = _up(np.maximum(g_hi - g_mid, g_mid - g_lo))
    identity = np.eye(3)
    inverse_abs = np.abs(inverse)
    magnitude = np.abs(identity - inverse @ g_mid) + inverse_abs @ g_rad
    rounding = ROUNDING_MARGIN * (identity + inverse_abs @ np.abs(g_mid) + inverse_abs @ g_rad)
    return (magnitude + rounding) * (1.0 + ROUNDING_MARGIN)


@dataclass(frozen=True)
class KrawczykOutcome:
    """The inflation schedule's outcome over N items: ``proven`` (N,), and where proven, the
    trial box D (``box_radius``), the enclosure K (``enclosure_radius``), both (N, 3), and
    the bound M of |I - Y A1| that proved it (``contraction``, (N, 3, 3))."""

    proven: np.ndarray
    box_radius: np.ndarray
    enclosure_radius: np.ndarray
    contraction: np.ndarray


def krawczyk_tries(
    fixed: np.ndarray, pending: np.ndarray, contraction_at, least: np.ndarray | None = None
) -> KrawczykOutcome:
    """Krawczyk's test K = fixed + M(D) D < D over the items ``pending`` (N,) with the trial
    boxes D = INFLATION fixed, each failed try inflating D by INFLATION (up to
    KRAWCZYK_TRIES). ``fixed`` (N, 3) is the part of K that does not depend on D;
    ``contraction_at(index, trial)`` gives M (n, 3, 3) over the items ``index`` with their
    trial boxes (n, 3), and (n,) where the test may hold at all. ``least`` (N, 3), if given,
    is the smallest trial box (any box that passes proves uniqueness in it)."""
    count = len(fixed)
    trial = INFLATION * fixed + 1e-300
    if least is not None:
        trial = np.maximum(trial, np.where(np.isfinite(least), least, 0.0))
    pending = pending.copy()
    proven = np.zeros(count, dtype=bool)
    box_radius = np.full((count, 3), np.nan)
    enclosure_radius = np.full((count, 3), np.nan)
    contraction = np.full((count, 3, 3), np.nan)
    for _ in range(KRAWCZYK_TRIES):
        index = np.flatnonzero(pending)
        if index.size == 0:
            break
        magnitude, admissible = contraction_at(index, trial[index])
        radius = (fixed[index] + np.einsum("nij,nj->ni", magnitude, trial[index])) * (
            1.0 + ROUNDING_MARGIN
        )
        ok = admissible & np.isfinite(radius).all(axis=1) & (radius < trial[index]).all(1)
        done = index[ok]
        proven[done] = True
        box_radius[done] = trial[done]
        enclosure_radius[done] = radius[ok]
        contraction[done] = magnitude[ok]
        pending[done] = False
        retry = index[~ok]
        bigger = np.where(np.isfinite(radius[~ok]), radius[~ok], 0.0)
        trial[retry] = INFLATION * np.maximum(bigger, trial[retry])
    return KrawczykOutcome(proven, box_radius, enclosure_radius, contraction)


def remainder_bound(parts, outcome: KrawczykOutcome) -> np.ndarray:
    """(N, 3) the remainder of the bound: the sum of ``parts`` (arrays (N, 3), the spreads of
    the affine part's coefficients times the item's half widths) plus M K, rounded up."""
    total = np.einsum("nij,nj->ni", outcome.contraction, outcome.enclosure_radius)
    for part in parts:
        total = total + part
    return total * (1.0 + ROUNDING_MARGIN)


def grown_boxes(cell, centre_error, index, trial) -> list:
    """The boxes E = cell + d* + [-D, D] of the items ``index``: ``cell`` the (x, y, phi)
    Intervals of all items, ``centre_error`` d* (N, 3), ``trial`` D of those items (n, 3)."""
    return [
        Interval(
            _down(v.lo[index] + centre_error[index, k] - trial[:, k]),
            _up(v.hi[index] + centre_error[index, k] + trial[:, k]),
        )
        for k, v in enumerate(cell)
    ]


def refusal_reasons(design, frame: ItemFrame, proven: np.ndarray, type1: np.ndarray) -> np.ndarray:
    """(N,) int8 :class:`CellReason` of each item: CERTIFIED where ``proven``; else, the
    frame's unreachable pose or joint limits, a Type 1 singularity (the frame's, or where the
    form's ``type1`` (N,) says one may lie in its box), a Type 2 one (the determinant changes
    sign in the cell), in that order of precedence; otherwise NOT_PROVEN."""
    x, y, phi = frame.cell
    reason = np.where(proven, CellReason.CERTIFIED, CellReason.NOT_PROVEN).astype(np.int8)
    unproven = np.flatnonzero(~proven)
    if unproven.size:
        changes = determinant_sign_changes(design, x[unproven], y[unproven], phi[unproven])
        reason[unproven[changes]] = CellReason.TYPE2
    reason[frame.degenerate | (type1 & ~proven)] = CellReason.TYPE1
    reason[frame.limits] = CellReason.JOINT_LIMITS
    reason[frame.unreachable] = CellReason.UNREACHABLE
    return reason


def determinant_sign_changes(design, x, y, phi) -> np.ndarray:
    """(N,) True where det(dg/dp) has other signs at the cell's vertices than at its centre:
    the cell then holds a Type 2 singularity (or a Type 1 one, flagged first), by continuity.
    The signs are those of floating-point determinants (this names a refusal's reason; no bound
    rests on it): dg/dp = -B^-1 A at each point's inverse kinematics."""
    vertices = [
        np.stack([vx, vy, vphi], axis=-1)
        for vx in (x.lo, x.hi)
        for vy in (y.lo, y.hi)
        for vphi in (phi.lo, phi.hi)
    ]
    points = np.concatenate([np.stack([x.mid, y.mid, phi.mid], axis=-1), *vertices])
    with np.errstate(all="ignore"):
        _, a_matrix, b_diagonal = constraint_jacobians(
            design, points, inverse_kinematics(design, points)
        )
        det = det3(-a_matrix / b_diagonal[:, :, None]).reshape(9, -1)
    return (det[1:] * det[0] < 0.0).any(axis=0)

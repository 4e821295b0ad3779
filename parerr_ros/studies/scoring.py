"""Scoring one design over the required workspace, and judging its feasibility.

:func:`score_batch` is what a Dask task runs: it never raises for a bad design, it returns a
row whose ``status`` says what happened (``ok``, ``invalid`` or ``failed``) and why.
Metrics are SI: errors in m and rad, strokes in each joint's unit (m or rad).

With ``auto`` (and the compiled kernel) a design is scored corners first: the vectorized
corner kernel gives every node's status, joints and corner maxima; ``auto`` itself (its
section III conditions, and its edges where they fire) then runs only on the *decisive*
nodes, those whose value can be a row's maximum or one of the two order statistics of its
95th percentile (:func:`decisive_nodes`). Every number of the row is then the one a full
``auto`` pass gives, to the last bit for the errors (see :data:`EDGE_EXCESS`).
"""

from __future__ import annotations

import math
import os
import socket
import time
import traceback
from dataclasses import dataclass

import numpy as np

from parerr_ros.accuracy import (
    DesignError,
    Status,
    compiled_available,
    design_from_mapping,
    local_max_errors,
    select_backend,
)
from parerr_ros.accuracy.workspace import grid_points

NODE_STATUSES = tuple(status.name.lower() for status in Status)

#: Relative agreement assumed between the vectorized corner kernel's maxima and ``auto``'s
#: corner maxima (the two Newton paths stop at different last bits: measured within 2.0e-11
#: relative on 200 designs of the shipped study's table, 9250 nodes each).
CORNER_AGREEMENT = 1e-9
#: Absolute agreement assumed between the two kernels' Type 2 measures [1] (a nearly
#: singular node's measure is a difference of products: measured within 8e-17).
MEASURE_AGREEMENT = 1e-12
#: Largest relative amount by which ``auto``'s value at a node is assumed to exceed its corner
#: maximum (where its conditions send it to the edges). Measured: at most 4.9e-11 over the
#: 4212 edge nodes of those 200 designs (exact edge maxima included). Each decisive node
#: checks the assumption on itself: a node beyond it (or a status that differs) makes the
#: design fall back to ``auto`` on every node.
EDGE_EXCESS = 1e-3


@dataclass(frozen=True)
class ScoringSettings:
    """What every candidate is scored on: orientations [rad], grid step [m], method; with
    ``certify``, also the certified worst position error over the workspace and the range of
    the orientations, to the relative gap ``certify_gap`` within ``certify_seconds`` [s]."""

    orientations: tuple[float, ...]
    step: float
    method: str
    edge_points: int | None = None
    certify: bool = False
    certify_gap: float = 0.05
    certify_seconds: float = 120.0
    #: ``auto`` corners first, on the decisive nodes only (False: ``auto`` on every node, the
    #: same numbers slower; the bench's check).
    corners_first: bool = True


def metric_names(orientation_count: int) -> list[str]:
    """Names of the numeric columns :func:`score_mapping` returns, in table order."""
    names = [
        "worst_position_error",
        "p95_position_error",
        "worst_orientation_error",
        "fraction_ok",
        "min_singularity_measure",
        "stroke",
        "required_stroke",
    ]
    names += [f"worst_position_error_o{k}" for k in range(orientation_count)]
    names += [f"worst_orientation_error_o{k}" for k in range(orientation_count)]
    for leg in (1, 2, 3):
        names += [f"stroke_{leg}", f"joint_low_{leg}", f"joint_high_{leg}", f"eps_{leg}"]
    return names


#: Columns of the certified bound (studies whose objective is certified_worst_position_error):
#: the upper bound [m], its certified lower bound [m], the flagged area fraction [1] (floats)
#: and whether the gap was reached with no flagged cell (bool).
CERTIFIED_FLOATS = (
    "certified_worst_position_error",
    "certified_position_lower",
    "certified_flagged_fraction",
    "certified_seconds",
)
CERTIFIED_BOOL = "certified_reached"


def count_names() -> list[str]:
    """Integer columns: node count and the count of nodes per core status."""
    return ["n_nodes", *(f"n_{name}" for name in NODE_STATUSES)]


def required_poses(design, settings: ScoringSettings) -> np.ndarray:
    """Grid nodes strictly inside the design's workspace at every orientation, (N, 3)."""
    xs, ys, inside = grid_points(design.workspace, settings.step)
    rows, cols = np.nonzero(inside)
    blocks = [
        np.stack([xs[cols], ys[rows], np.full(rows.size, phi)], axis=1)
        for phi in settings.orientations
    ]
    return np.concatenate(blocks) if blocks else np.zeros((0, 3))


#: The required poses of the last workspaces seen in this process, by (workspace, settings):
#: every candidate of a study has the same required workspace, so its grid and mask are
#: computed once per worker. Read-only arrays (several designs share them).
_POSES: dict[tuple, np.ndarray] = {}


def cached_required_poses(design, settings: ScoringSettings) -> np.ndarray:
    """:func:`required_poses`, computed once per workspace and settings in this process."""
    key = (repr(design.workspace), settings.orientations, settings.step)
    poses = _POSES.get(key)
    if poses is None:
        if len(_POSES) >= 8:
            _POSES.clear()
        poses = required_poses(design, settings)
        poses.setflags(write=False)
        _POSES[key] = poses
    return poses


@dataclass
class NodeValues:
    """What a row needs of every node (N nodes): status, max position error [m] and max
    orientation error [rad] (NaN where not OK), nominal joints (N, 3), Type 2 measure."""

    status: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    nominal_joints: np.ndarray
    min_type2_measure: np.ndarray
    decisive: int  # nodes analysed by the method itself (all of them without the shortcut)


def _values_of(result) -> NodeValues:
    ok = result.status == Status.OK
    return NodeValues(
        status=np.asarray(result.status),
        position=np.where(ok, result.max_position_error, np.nan),
        orientation=np.where(ok, result.max_orientation_error, np.nan),
        nominal_joints=np.asarray(result.nominal_joints),
        min_type2_measure=np.asarray(result.min_type2_measure),
        decisive=len(ok),
    )


def percentile_ranks(count: int, q: float = 95.0) -> tuple[int, int]:
    """The two order statistics (0-based ranks) numpy's linear percentile reads for count
    values."""
    virtual = (count - 1) * q / 100.0
    low = int(math.floor(virtual))
    return low, min(low + 1, count - 1)


def _band(values: np.ndarray, subset: np.ndarray, ranks: tuple[int, ...]) -> np.ndarray:
    """Nodes of ``subset`` (indices) that can hold the given order statistics of the true
    values, when each true value lies in [v (1 - CORNER_AGREEMENT), v (1 + EDGE_EXCESS)]."""
    chosen = values[subset]
    low = chosen * (1.0 - CORNER_AGREEMENT)
    high = chosen * (1.0 + EDGE_EXCESS)
    if ranks == (len(subset) - 1,):  # the maximum: every low is below the largest high
        return subset[high >= low.max()]
    band_low = np.partition(low, min(ranks))[min(ranks)]
    band_high = np.partition(high, max(ranks))[max(ranks)]
    return subset[(high >= band_low) & (low <= band_high)]


def decisive_nodes(values: NodeValues, blocks: list[slice]) -> np.ndarray:
    """Indices of the nodes whose exact value can decide a row's order statistics: the
    maxima of both errors overall and per orientation block, the two order statistics of
    the position error's 95th percentile, and the smallest Type 2 measure.

    Every other node is certainly below or above the band of the statistic it could affect,
    so the statistic of an array holding exact values at these nodes (and the corner maxima
    elsewhere) is the statistic of the exact values.
    """
    ok = np.flatnonzero(values.status == Status.OK)
    found = []
    if ok.size:
        for array in (values.position, values.orientation):
            found.append(_band(array, ok, (ok.size - 1,)))
            for block in blocks:
                inside = ok[(ok >= block.start) & (ok < block.stop)]
                if inside.size:
                    found.append(_band(array, inside, (inside.size - 1,)))
        found.append(_band(values.position, ok, percentile_ranks(ok.size)))
    # The smallest Type 2 measure, over every node that has one (OK or not).
    measure = np.abs(values.min_type2_measure)
    known = np.flatnonzero(np.isfinite(measure))
    if known.size:
        slack = measure[known] * CORNER_AGREEMENT + MEASURE_AGREEMENT
        found.append(known[measure[known] - slack <= np.min(measure[known] + slack)])
    return np.unique(np.concatenate(found)) if found else np.zeros(0, dtype=np.intp)


def node_values(design, poses: np.ndarray, settings: ScoringSettings, blocks) -> NodeValues:
    """The per-node values of one design, as ``settings.method`` gives them (see the module
    docstring for ``auto``'s corners-first shortcut)."""
    if settings.method != "auto" or not settings.corners_first or not compiled_available():
        backend = select_backend(settings.method).NAME
        result = local_max_errors(
            design, poses, settings.method, settings.edge_points, backend=backend
        )
        return _values_of(result)
    corners = _values_of(local_max_errors(design, poses, "corners", backend="compiled"))
    nodes = decisive_nodes(corners, blocks)
    if not nodes.size:  # no node OK: nothing for auto to decide
        corners.decisive = 0
        return corners
    exact = local_max_errors(design, poses[nodes], "auto", settings.edge_points, backend="compiled")
    exact_values = _values_of(exact)
    ok = exact_values.status == Status.OK
    with np.errstate(invalid="ignore", divide="ignore"):
        assumption_holds = bool(np.array_equal(exact_values.status, corners.status[nodes]))
        for mine, theirs in (
            (exact_values.position, corners.position),
            (exact_values.orientation, corners.orientation),
        ):
            ratio = mine[ok] / theirs[nodes][ok]
            assumption_holds &= bool(
                np.all((ratio >= 1.0 - CORNER_AGREEMENT) & (ratio <= 1.0 + EDGE_EXCESS))
            )
    if not assumption_holds:
        return _values_of(
            local_max_errors(design, poses, "auto", settings.edge_points, backend="compiled")
        )
    for name in ("position", "orientation", "min_type2_measure"):
        getattr(corners, name)[nodes] = getattr(exact_values, name)
    corners.nominal_joints[nodes] = exact_values.nominal_joints
    corners.decisive = int(nodes.size)
    return corners


def joint_span(values: np.ndarray, revolute: bool) -> tuple[float, float]:
    """Smallest interval [low, high] holding every finite joint value (NaN, NaN if none).

    For a revolute joint the values are angles: the interval is the shortest arc covering
    them, so a range through ±pi is not reported as nearly 2 pi.
    """
    values = values[np.isfinite(values)]
    if values.size == 0:
        return math.nan, math.nan
    if not revolute:
        return float(values.min()), float(values.max())
    angles = np.sort(np.mod(values, 2.0 * math.pi))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2.0 * math.pi]))
    widest = int(np.argmax(gaps))
    low = float(angles[(widest + 1) % angles.size])
    width = 2.0 * math.pi - float(gaps[widest])
    low = math.atan2(math.sin(low), math.cos(low))
    return low, low + width


def score_mapping(mapping: dict, settings: ScoringSettings) -> dict:
    """Metrics of one design mapping over the required workspace.

    Raises:
        DesignError: the mapping is not a valid design.
    """
    design = design_from_mapping(mapping)
    poses = cached_required_poses(design, settings)
    count = len(settings.orientations)
    per_orientation = len(poses) // max(count, 1)
    blocks = [slice(k * per_orientation, (k + 1) * per_orientation) for k in range(count)]
    # Many designs per worker: the backend for a long-running caller (compiled when available),
    # the same for every design, whatever its number of poses.
    result = node_values(design, poses, settings, blocks)
    ok = result.status == Status.OK
    position, orientation = result.position, result.orientation
    row: dict = {"n_nodes": int(len(poses))}
    for status in Status:
        row[f"n_{status.name.lower()}"] = int(np.sum(result.status == status))
    row["worst_position_error"] = _nanmax(position)
    row["p95_position_error"] = float(np.percentile(position[ok], 95.0)) if ok.any() else math.nan
    row["worst_orientation_error"] = _nanmax(orientation)
    row["fraction_ok"] = float(ok.mean()) if len(ok) else 0.0
    row["min_singularity_measure"] = _nanmin(np.abs(result.min_type2_measure))
    for k, block in enumerate(blocks):
        row[f"worst_position_error_o{k}"] = _nanmax(position[block])
        row[f"worst_orientation_error_o{k}"] = _nanmax(orientation[block])
    strokes, required = [], []
    for leg_index, leg in enumerate(design.legs):
        low, high = joint_span(result.nominal_joints[:, leg_index], not leg.actuated_is_prismatic)
        eps = float(design.eps[leg_index])
        n = leg_index + 1
        row[f"stroke_{n}"], row[f"joint_low_{n}"], row[f"joint_high_{n}"] = high - low, low, high
        row[f"eps_{n}"] = eps
        strokes.append(high - low)
        required.append(high - low + 2.0 * eps)
    row["stroke"] = _nanmax(np.array(strokes))
    row["required_stroke"] = _nanmax(np.array(required))
    if settings.certify:
        row.update(certified_row(design, settings))
    return row


def certified_row(design, settings: ScoringSettings) -> dict:
    """The certified bound of the max position error over the design's workspace and the
    range of the study's orientations (:func:`parerr_ros.maps.certify.certify`)."""
    from parerr_ros.maps.certify import certify

    phi = (min(settings.orientations), max(settings.orientations))
    bound = certify(
        design,
        design.workspace,
        phi,
        gap=settings.certify_gap,
        max_seconds=settings.certify_seconds,
    )
    upper = float(bound.position_upper)
    return {
        "certified_worst_position_error": upper if math.isfinite(upper) else math.nan,
        "certified_position_lower": float(bound.position_lower.value),
        "certified_flagged_fraction": float(bound.flagged_fraction),
        "certified_seconds": float(bound.seconds),
        CERTIFIED_BOOL: bool(bound.reached),
    }


def _nanmax(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else math.nan


def _nanmin(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.min()) if finite.size else math.nan


#: glibc's mallopt parameters (malloc.h) and the values a scoring process sets.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_TRIM_THRESHOLD = 256 << 20  # [bytes]: keep freed memory for the next design
_MMAP_THRESHOLD = 32 << 20  # [bytes]: glibc's largest; a design's arrays come from the heap
_malloc_tuned = False


def keep_freed_memory() -> bool:
    """Let this process reuse the memory of the last design's arrays (glibc only).

    Dask starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also freezes glibc's
    mmap threshold at 128 kB: each design's arrays of a few hundred kB (9250 nodes) were then
    mapped and unmapped anew, about 360 page faults per design inside a worker against 4 in a
    plain process. Set on the first task, so it holds on any cluster (``--scheduler`` too).
    Returns whether the settings were applied.
    """
    global _malloc_tuned
    if _malloc_tuned:
        return True
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        applied = libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD) == 1
        applied &= libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD) == 1
    except (OSError, AttributeError):  # not glibc: its defaults stand
        applied = False
    _malloc_tuned = True
    return applied


def score_batch(batch: list[tuple[str, dict, dict]], settings: ScoringSettings) -> list[dict]:
    """Score designs ``(design_id, parameter values, mapping)``; one row each, never raises.

    Runs on a Dask worker. The core's own threads are limited to one per task
    (``PARERR_THREADS=1`` unless the worker's environment sets it), since Dask already runs
    one task per worker thread.
    """
    os.environ.setdefault("PARERR_THREADS", "1")
    keep_freed_memory()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows = []
    for identifier, values, mapping in batch:
        started = time.perf_counter()
        row = {"design_id": identifier, **values, "status": "ok", "reason": ""}
        try:
            row.update(score_mapping(mapping, settings))
        except DesignError as error:
            reasons = "; ".join(f"{path}: {why}" for path, why in error.problems)
            row.update(status="invalid", reason=f"invalid design: {reasons}")
        except Exception as error:  # noqa: BLE001 - any failure is recorded, not raised
            last = traceback.extract_tb(error.__traceback__)[-1]
            row.update(status="failed", reason=f"{type(error).__name__}: {error} ({last.name})")
        row["seconds"] = time.perf_counter() - started
        row["worker"] = worker
        rows.append(row)
    return rows


class CandidateBatch:
    """One task's designs as ``(design_id, parameter values)`` with their study spec; the task
    builds the design mappings itself (:func:`score_candidates`).

    An opaque object rather than a list of mappings: Dask walks every list, tuple and dict of a
    task's arguments looking for futures (about 280,000 objects over the shipped study), and
    the main process no longer deep-copies the base design for every candidate.
    """

    __slots__ = ("items", "spec")

    def __init__(self, spec, items: list[tuple[str, dict[str, float]]]) -> None:
        self.spec = spec
        self.items = items

    def __getstate__(self):
        return self.spec, self.items

    def __setstate__(self, state) -> None:
        self.spec, self.items = state


def score_candidates(batch: CandidateBatch, settings: ScoringSettings) -> list[dict]:
    """:func:`score_batch` of a :class:`CandidateBatch`; one row each, never raises."""
    from .params import candidate_mapping

    rows = []
    for identifier, values in batch.items:
        try:
            mapping = candidate_mapping(batch.spec, values)
        except Exception as error:  # noqa: BLE001 - recorded, as score_batch does
            rows.append(
                {
                    "design_id": identifier,
                    **values,
                    "status": "failed",
                    "reason": f"candidate mapping: {type(error).__name__}: {error}",
                    "seconds": 0.0,
                    "worker": f"{socket.gethostname()}:{os.getpid()}",
                }
            )
            continue
        rows.extend(score_batch([(identifier, values, mapping)], settings))
    return rows


def judge(row: dict, constraints, labels: dict[str, str] | None = None) -> tuple[bool, str]:
    """Feasibility of a scored row under the study's constraints, with the reasons if not.

    Args:
        row: a row from :func:`score_batch`; constraints: a :class:`~.spec.Constraints`.
    Returns:
        (feasible, reason text; empty when feasible).
    """
    if row.get("status") != "ok":
        return False, row.get("reason", "") or row.get("status", "")
    reasons = []
    fraction = row["fraction_ok"]
    if not fraction >= constraints.min_fraction_ok:
        bad = [
            f"{row[f'n_{name}']} {name}"
            for name in NODE_STATUSES
            if name != "ok" and row.get(f"n_{name}", 0)
        ]
        reasons.append(
            f"{row['n_ok']} of {row['n_nodes']} nodes OK ({', '.join(bad)}), "
            f"below {constraints.min_fraction_ok:g}"
        )
    for leg in (1, 2, 3):
        need = row[f"stroke_{leg}"] + 2.0 * row[f"eps_{leg}"]
        limit = constraints.max_stroke[leg - 1]
        if not need <= limit:
            reasons.append(f"leg {leg} needs a {need:.6g} stroke (incl. ±eps), over {limit:.6g}")
    for metric, bound in constraints.upper.items():
        if not row[metric] <= bound:
            reasons.append(f"{metric} {row[metric]:.6g} > {bound:.6g}")
    for metric, bound in constraints.lower.items():
        if not row[metric] >= bound:
            reasons.append(f"{metric} {row[metric]:.6g} < {bound:.6g}")
    return not reasons, "; ".join(reasons)

"""``auto``'s corners-first shortcut: the per-node values a study row is computed from.

A row (:func:`.scoring.score_mapping`) needs, of every node, its status, its errors, its
nominal joints and its Type 2 measure (:class:`NodeValues`). With ``auto`` (and the compiled
kernel) they are found corners first: the vectorized corner kernel gives every node's status,
joints and corner maxima; ``auto`` itself (its section III conditions, and its edges where they
fire) then runs only on the *decisive* nodes, those whose value can be a row's maximum or one
of the two order statistics of its 95th percentile (:func:`decisive_nodes`). Every number of the
row is then the one a full ``auto`` pass gives, to the last bit for the errors (see
:data:`EDGE_EXCESS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from parerr_ros.accuracy import Status, compiled_available, local_max_errors, select_backend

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


def node_values_of(result) -> NodeValues:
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


def _percentile_band(values: np.ndarray, ok: np.ndarray, ranks: tuple[int, int]) -> np.ndarray:
    """Nodes of ``ok`` (indices) that can hold the given order statistics of the true values,
    when each true value lies in [v (1 - CORNER_AGREEMENT), v (1 + EDGE_EXCESS)]."""
    chosen = values[ok]
    low = chosen * (1.0 - CORNER_AGREEMENT)
    high = chosen * (1.0 + EDGE_EXCESS)
    band_low = np.partition(low, ranks[0])[ranks[0]]
    band_high = np.partition(high, ranks[1])[ranks[1]]
    return ok[(high >= band_low) & (low <= band_high)]


def decisive_nodes(values: NodeValues, blocks: list[slice]) -> np.ndarray:
    """Indices (sorted) of the nodes whose exact value can decide a row's order statistics:
    the maxima of both errors overall and per orientation block, the two order statistics of
    the position error's 95th percentile, and the smallest Type 2 measure.

    Every other node is certainly below or above the band of the statistic it could affect,
    so the statistic of an array holding exact values at these nodes (and the corner maxima
    elsewhere) is the statistic of the exact values. The errors are NaN where a node is not
    OK, and NaN takes no part in a maximum or a comparison here.
    """
    decisive = np.zeros(len(values.status), dtype=bool)
    ok = np.flatnonzero(values.status == Status.OK)
    with np.errstate(invalid="ignore"):
        if ok.size:
            blocks_with_ok = [b for b in blocks if np.any(values.status[b] == Status.OK)]
            for array in (values.position, values.orientation):
                low = array * (1.0 - CORNER_AGREEMENT)
                high = array * (1.0 + EDGE_EXCESS)
                # A node can hold a maximum when its highest value reaches the largest lowest
                # value of the nodes it is compared with.
                decisive |= high >= np.fmax.reduce(low[ok])
                for block in blocks_with_ok:
                    decisive[block] |= high[block] >= np.fmax.reduce(low[block])
            decisive[_percentile_band(values.position, ok, percentile_ranks(ok.size))] = True
        # The smallest Type 2 measure, over every node that has one (OK or not).
        measure = np.abs(values.min_type2_measure)
        if np.isfinite(measure).any():
            slack = measure * CORNER_AGREEMENT + MEASURE_AGREEMENT
            decisive |= measure - slack <= np.fmin.reduce(measure + slack)
    return np.flatnonzero(decisive)


def node_values(
    design,
    poses: np.ndarray,
    method: str,
    edge_points: int | None,
    blocks: list[slice],
    *,
    corners_first: bool = True,
) -> NodeValues:
    """The per-node values of one design at ``poses``, as ``method`` gives them; ``blocks``:
    the poses of each orientation. With ``auto``, ``corners_first`` and the compiled kernel,
    by the corners-first shortcut (see the module docstring)."""
    if method != "auto" or not corners_first or not compiled_available():
        backend = select_backend(method).NAME
        return node_values_of(local_max_errors(design, poses, method, edge_points, backend=backend))
    corners = node_values_of(local_max_errors(design, poses, "corners", backend="compiled"))
    nodes = decisive_nodes(corners, blocks)
    if not nodes.size:  # no node OK: nothing for auto to decide
        corners.decisive = 0
        return corners
    exact = local_max_errors(design, poses[nodes], "auto", edge_points, backend="compiled")
    exact_values = node_values_of(exact)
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
        return node_values_of(
            local_max_errors(design, poses, "auto", edge_points, backend="compiled")
        )
    for name in ("position", "orientation", "min_type2_measure"):
        getattr(corners, name)[nodes] = getattr(exact_values, name)
    corners.nominal_joints[nodes] = exact_values.nominal_joints
    corners.decisive = int(nodes.size)
    return corners

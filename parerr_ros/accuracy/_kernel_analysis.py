"""Compiled kernel, part 2: the per-pose analysis of corners / edges / auto, in stages.

One call of :func:`analyse_poses` analyses a block of nominal poses completely, each pose in
the stages below (numba inlines them into :func:`analyse_one`):

1. :func:`nominal_stage`: valid input, inverse kinematics and joint limits;
2. :func:`corner_stage`: Jacobians and singularity measures at the nominal pose and the 8 box
   corners, Newton direct kinematics at the corners from the first-order prediction X0 + J dq
   (by continuation from X0, :func:`._kernel_legs.continuation`, where that fails);
3. :func:`check_stage`: the singularity and convergence checks that end the analysis;
4. :func:`wrench_stage` and :func:`direction_stage`: the section III conditions (``auto``);
5. :func:`corner_maxima`, then for edges :func:`edge_stage`: the interior edge points, each
   warm-started from the previous point of its edge as X_prev + J_prev (dq - dq_prev)
   (then from X0 + J dq, then by continuation).

The arithmetic is the numpy backend's (:mod:`._numpy_backend`, :mod:`.kinematics`, :mod:`.legs`)
formula for formula (the leg stage, :mod:`._kernel_legs`): both agree to rounding. Results go to
flat per-pose columns (``F_*``, ``I_*`` below), decoded by :func:`._compiled_backend.decode`;
status, method and reason codes are those of :mod:`.results`.

The kernel releases the GIL (``nogil``) so that :mod:`._compiled_backend` can run blocks of
poses on several threads (never numba's own threading layer, not re-entrant across threads).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import _kernel_layout, _kernel_legs, kinematics
from ._kernel_layout import (  # noqa: F401 - the kernel modules import them from here
    F_DIRVAR,
    F_MAXORI,
    F_MAXPOS,
    F_MINT2,
    F_ORIDQ,
    F_POSDQ,
    F_Q0,
    F_REASON_VALUE,
    I_MEET,
    I_ORIMETHOD,
    I_PARALLEL,
    I_POSMETHOD,
    I_REASON,
    I_REASON_LEG,
    I_STATUS,
    M_AUTO,
    M_CORNERS,
    M_EDGES,
    METHOD_CODES,
    N_FLOAT_OUT,
    N_INT_OUT,
)
from ._kernel_legs import (
    P_DIRTHR,
    P_EPS,
    P_HIGH,
    P_LOW,
    P_PLAT,
    P_SCALE,
    P_T1THR,
    P_T2THR,
    RPR0,
    RRR,
    continuation,
    continuation_work,
    finite3,
    forward_jacobian,
    inverse_leg,
    jit,
    jit_inline,
    jit_plain,
    newton,
    orientation_error,
    pose_distance,
    sign,
    sincos_near,
    solve3,
    system,
    wrench_measures,
    zero_in_range,
)
from .results import MethodUsed, Reason, Status


def drop_stale_cache(module_file: str, *inlined: str) -> None:
    """numba's on-disk cache of a function watches only that function's own file: drop the
    cached kernels of the kernel module ``module_file`` when a file whose functions they
    inline (``_kernel_legs.py``, ``_kernel_layout.py``, ``kinematics.py`` and the files
    ``inlined``) is newer."""
    here = Path(module_file)
    sources = (_kernel_legs.__file__, _kernel_layout.__file__, kinematics.__file__, *inlined)
    try:
        legs_changed = max(Path(f).stat().st_mtime for f in sources)
        for index in (here.parent / "__pycache__").glob(f"{here.stem}.*.nbi"):
            if index.stat().st_mtime < legs_changed:
                index.unlink(missing_ok=True)
    except OSError:  # pragma: no cover - read-only install: nothing is edited there
        pass


drop_stale_cache(__file__)
drop_stale_cache(_kernel_legs.__file__)  # its own kernels inline kinematics.py's step bound

# Codes of results.Status, results.MethodUsed and results.Reason (numba compile-time constants).
S_UNREACHABLE = int(Status.UNREACHABLE)
S_SINGULAR = int(Status.SINGULAR)
S_INVALID = int(Status.INVALID)
S_NO_CONVERGENCE = int(Status.NO_CONVERGENCE)
U_NONE = int(MethodUsed.NONE)
U_CORNERS = int(MethodUsed.CORNERS)
U_EDGES = int(MethodUsed.EDGES)
R_INVALID = int(Reason.INVALID)
R_LEG_CANNOT_REACH = int(Reason.LEG_CANNOT_REACH)
R_JOINT_LIMITS = int(Reason.JOINT_LIMITS)
R_TYPE2_FLIP = int(Reason.TYPE2_FLIP)
R_TYPE2_MEASURE = int(Reason.TYPE2_MEASURE)
R_TYPE1_FLIP = int(Reason.TYPE1_FLIP)
R_TYPE1_MEASURE = int(Reason.TYPE1_MEASURE)
R_CORNER_NO_CONVERGENCE = int(Reason.CORNER_NO_CONVERGENCE)
R_EDGE_NO_CONVERGENCE = int(Reason.EDGE_NO_CONVERGENCE)

# Leg pairs (i, j) of the section III conditions, results.LEG_PAIRS order.
PAIR_I = (0, 0, 1)
PAIR_J = (1, 2, 2)

# Adams-Bashforth weights of the third-order warm start along an edge.
AB3_0, AB3_1, AB3_2 = 23.0 / 12.0, 16.0 / 12.0, 5.0 / 12.0


@jit
def analyse_poses(prm, kinds, poses, method, interior, n_inner, fout, iout, stats):
    """Analyse poses (N, 3); fills fout (N, N_FLOAT_OUT) and iout (N, N_INT_OUT, uint8).

    interior: (12 * n_inner, 3) interior edge points in units of eps, in the order of
    box.box_edge_interiors (edge by edge, along +axis); unused unless edges are needed.
    stats: int64 (4,), incremented by Newton steps and solves at corners, then at edge points.
    """
    # Scratch, allocated once per block. fab: F, A (row-major 3x3), diag B of one solve,
    # and the continuation's scratch.
    fab = (np.empty(3), np.empty(9), np.empty(3), continuation_work())
    # J0 at the nominal pose, Jc at a corner (row-major 3x3).
    jac = (np.empty(9), np.empty(9))
    # q0, q, sin q, cos q, dq, sin q0, cos q0.
    joints = (
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(3),
    )
    # Per corner: pose, A, B, unit point, the first two rows of its J.
    corners = (
        np.empty((8, 3)),
        np.empty((8, 9)),
        np.empty((8, 3)),
        np.empty((8, 3)),
        np.empty((8, 6)),
    )
    corner_unit = corners[3]
    for c in range(8):
        for k in range(3):
            corner_unit[c, k] = 1.0 if (c >> (2 - k)) & 1 else -1.0
    # Unit wrench directions and lever arms at the nominal pose and the corners.
    wrench = np.empty((9, 9))
    values = (np.empty(9), np.empty(9))
    # Along an edge: previous pose, A, B, dq, and the last two first-order steps.
    edge = (np.empty(3), np.empty(9), np.empty(3), np.empty(3), np.empty(3), np.empty(3))
    trig_q = False  # only RPR (actuated revolute) and RRR legs use sin q, cos q
    for i in range(3):
        if kinds[i] == RPR0 or kinds[i] == RRR:
            trig_q = True
    for n in range(poses.shape[0]):
        analyse_one(
            prm,
            kinds,
            poses[n, 0],
            poses[n, 1],
            poses[n, 2],
            method,
            interior,
            n_inner,
            fout[n],
            iout[n],
            (fab, jac, joints, corners, wrench, values, edge),
            trig_q,
            stats,
        )


@jit_plain
def analyse_one(prm, kinds, x0, y0, p0, method, interior, n_inner, fo, io, scratch, trig_q, stats):
    """One pose: the stages in order; fo, io are its output rows. Without reference counting
    (:data:`._kernel_legs.jit_plain`): everything it uses is in ``scratch``."""
    fab, jac, joints, corners, wrench, values, edge = scratch
    if not input_stage(x0, y0, p0, fo, io):
        return
    cos_p = math.cos(p0)
    sin_p = math.sin(p0)
    if not nominal_stage(prm, kinds, x0, y0, sin_p, cos_p, joints[0], fo, io):
        return
    nominal = (x0, y0, p0, sin_p, cos_p)
    min_type2, min_type1, type2_flip, type1_flip, all_corners_ok = corner_stage(
        prm, kinds, nominal, trig_q, fab, jac[0], joints, corners, wrench, stats
    )
    fo[F_MINT2] = min_type2
    if not check_stage(prm, min_type2, min_type1, type2_flip, type1_flip, all_corners_ok, fo, io):
        return
    best_pos, best_ori = corner_maxima(prm, x0, y0, p0, corners, fo)
    if method == M_CORNERS:
        # The section III conditions only choose between corners and edges: not evaluated
        # (parallel/meet stay 0, the direction variations NaN, as in the numpy backend).
        io[I_POSMETHOD] = U_CORNERS
        io[I_ORIMETHOD] = U_CORNERS
        fo[F_MAXPOS] = best_pos
        fo[F_MAXORI] = best_ori
        return
    any_parallel, any_meet = wrench_stage(wrench, values[0], values[1], io)
    any_direction = direction_stage(prm, corners, jac[1], fo)

    if method == M_EDGES:
        edges_position = True
        edges_orientation = True
    elif method == M_AUTO:
        edges_position = any_meet or any_direction
        edges_orientation = any_parallel
    else:
        edges_position = False
        edges_orientation = False
    io[I_POSMETHOD] = U_EDGES if edges_position else U_CORNERS
    io[I_ORIMETHOD] = U_EDGES if edges_orientation else U_CORNERS

    if edges_position or edges_orientation:
        best_pos, best_ori, failed = edge_stage(
            prm,
            kinds,
            nominal,
            trig_q,
            interior,
            n_inner,
            (edges_position, edges_orientation),
            (best_pos, best_ori),
            fab,
            jac[0],
            joints,
            corners,
            edge,
            fo,
            stats,
        )
        if failed:
            io[I_STATUS] = S_NO_CONVERGENCE
            io[I_REASON] = R_EDGE_NO_CONVERGENCE
            io[I_POSMETHOD] = U_NONE
            io[I_ORIMETHOD] = U_NONE
            for k in range(3):
                fo[F_POSDQ + k] = math.nan
                fo[F_ORIDQ + k] = math.nan
            return

    fo[F_MAXPOS] = best_pos
    fo[F_MAXORI] = best_ori


@jit_inline
def input_stage(x0, y0, p0, fo, io):
    """Resets the output rows (NaN, 0); False (status INVALID set) for a non-finite pose."""
    for k in range(N_FLOAT_OUT):
        fo[k] = math.nan
    for k in range(N_INT_OUT):
        io[k] = 0
    if not finite3(x0, y0, p0):
        io[I_STATUS] = S_INVALID
        io[I_REASON] = R_INVALID
        return False
    return True


@jit_inline
def nominal_stage(prm, kinds, x0, y0, sin_p, cos_p, q0, fo, io):
    """Inverse kinematics into q0 and fo; False (status UNREACHABLE set) when a leg cannot
    reach the pose or its joint box leaves the joint limits."""
    for i in range(3):
        px = prm[P_PLAT + 2 * i]
        py = prm[P_PLAT + 2 * i + 1]
        cx = x0 + (cos_p * px - sin_p * py)
        cy = y0 + (sin_p * px + cos_p * py)
        q0[i] = inverse_leg(kinds[i], prm, i, cx, cy)
        fo[F_Q0 + i] = q0[i]
    for i in range(3):
        if math.isnan(q0[i]):
            io[I_STATUS] = S_UNREACHABLE
            io[I_REASON] = R_LEG_CANNOT_REACH
            io[I_REASON_LEG] = i
            return False
        eps = prm[P_EPS + i]
        if not (q0[i] - eps >= prm[P_LOW + i] and q0[i] + eps <= prm[P_HIGH + i]):
            io[I_STATUS] = S_UNREACHABLE
            io[I_REASON] = R_JOINT_LIMITS
            io[I_REASON_LEG] = i
            return False
    return True


@jit_inline
def corner_stage(prm, kinds, nominal, trig_q, fab, J0, joints, corners, wrench, stats):
    """Nominal J0 and measures, then Newton at the 8 corners (poses, A, B into ``corners``,
    wrenches into ``wrench``). Returns (min Type 2 measure, min Type 1 measure, Type 2 sign
    flip, Type 1 sign flip, all corners converged)."""
    x0, y0, p0, sin_p, cos_p = nominal
    F, A, B, work = fab
    q0, q, sq, cq, dq, sq0, cq0 = joints
    corner_pose, corner_a, corner_b, corner_unit, _ = corners
    scale = prm[P_SCALE]
    for i in range(3):
        sq0[i] = math.sin(q0[i]) if trig_q else 0.0
        cq0[i] = math.cos(q0[i]) if trig_q else 0.0
    system(prm, kinds, x0, y0, sin_p, cos_p, q0, sq0, cq0, F, A, B, 0)
    forward_jacobian(A, B, J0)
    type2_nominal, type1_nominal_0, type1_nominal_1, type1_nominal_2 = wrench_measures(
        prm, A, B, wrench, 0
    )
    sign_t2n = sign(type2_nominal)
    sign_t1n_0 = sign(type1_nominal_0)
    sign_t1n_1 = sign(type1_nominal_1)
    sign_t1n_2 = sign(type1_nominal_2)

    min_t2_corners = math.inf
    any_t2 = False
    min_t1_corners = math.inf
    any_t1 = False
    type2_flip = False
    type1_flip = False
    all_corners_ok = True
    for c in range(8):
        for k in range(3):
            dq[k] = corner_unit[c, k] * prm[P_EPS + k]
            q[k] = q0[k] + dq[k]
            if trig_q:
                sq[k], cq[k] = sincos_near(q[k], q0[k], sq0[k], cq0[k])
        px = x0 + (J0[0] * dq[0] + J0[1] * dq[1] + J0[2] * dq[2])
        py = y0 + (J0[3] * dq[0] + J0[4] * dq[1] + J0[5] * dq[2])
        pp = p0 + (J0[6] * dq[0] + J0[7] * dq[1] + J0[8] * dq[2])
        x, y, p, ok, steps = newton(prm, kinds, q, sq, cq, px, py, pp, p0, sin_p, cos_p, F, A, B)
        stats[0] += steps
        stats[1] += 1
        first_order = pose_distance(scale, px, py, pp, x0, y0, p0)
        deviation = pose_distance(scale, x, y, p, px, py, pp)
        ok = ok and deviation <= 0.5 * first_order + 1e-12
        if not ok:  # large joint errors: follow the path from the nominal pose
            x, y, p, ok, steps = continuation(prm, kinds, q0, sq0, cq0, dq, nominal, F, A, B, work)
            stats[0] += steps
        all_corners_ok = all_corners_ok and ok
        corner_pose[c, 0] = x
        corner_pose[c, 1] = y
        corner_pose[c, 2] = p
        for k in range(9):
            corner_a[c, k] = A[k]
        for k in range(3):
            corner_b[c, k] = B[k]
        t2, t1_0, t1_1, t1_2 = wrench_measures(prm, A, B, wrench, c + 1)
        if not math.isnan(t2):
            any_t2 = True
            min_t2_corners = min(min_t2_corners, abs(t2))
        if sign(t2) != sign_t2n:  # NaN compares unequal, as np.sign(NaN) != s
            type2_flip = True
        for i in range(3):
            t1 = t1_0 if i == 0 else (t1_1 if i == 1 else t1_2)
            if not math.isnan(t1):
                any_t1 = True
                min_t1_corners = min(min_t1_corners, abs(t1))
            reference = sign_t1n_0 if i == 0 else (sign_t1n_1 if i == 1 else sign_t1n_2)
            if sign(t1) != reference:
                type1_flip = True

    # np.minimum propagates NaN; np.nanmin of an all-NaN slice is NaN.
    if math.isnan(type2_nominal) or not any_t2:
        min_type2 = math.nan
    else:
        min_type2 = min(abs(type2_nominal), min_t2_corners)
    nominal_t1 = math.nan
    if not (
        math.isnan(type1_nominal_0) or math.isnan(type1_nominal_1) or math.isnan(type1_nominal_2)
    ):
        nominal_t1 = min(abs(type1_nominal_0), abs(type1_nominal_1), abs(type1_nominal_2))
    if math.isnan(nominal_t1) or not any_t1:
        min_type1 = math.nan
    else:
        min_type1 = min(nominal_t1, min_t1_corners)
    return min_type2, min_type1, type2_flip, type1_flip, all_corners_ok


@jit_inline
def check_stage(prm, min_type2, min_type1, type2_flip, type1_flip, all_corners_ok, fo, io):
    """False (status SINGULAR or NO_CONVERGENCE set) when the pose cannot be analysed."""
    if min_type2 < prm[P_T2THR] or type2_flip:
        io[I_STATUS] = S_SINGULAR
        io[I_REASON] = R_TYPE2_FLIP if type2_flip else R_TYPE2_MEASURE
        fo[F_REASON_VALUE] = min_type2
        return False
    if min_type1 < prm[P_T1THR] or type1_flip:
        io[I_STATUS] = S_SINGULAR
        io[I_REASON] = R_TYPE1_FLIP if type1_flip else R_TYPE1_MEASURE
        fo[F_REASON_VALUE] = min_type1
        return False
    if not all_corners_ok:
        io[I_STATUS] = S_NO_CONVERGENCE
        io[I_REASON] = R_CORNER_NO_CONVERGENCE
        return False
    return True


@jit_inline
def wrench_stage(wrench, values_i, values_j, io):
    """Section III conditions on the wrenches over nominal pose and corners, per leg pair:
    can become parallel, can meet at the platform centre. Returns (any parallel, any meet)."""
    any_parallel = False
    any_meet = False
    for pair in range(3):
        i = PAIR_I[pair]
        j = PAIR_J[pair]
        for m in range(9):
            values_i[m] = (
                wrench[m, 3 * i] * wrench[m, 3 * j + 1] - wrench[m, 3 * i + 1] * wrench[m, 3 * j]
            )
        parallel = zero_in_range(values_i, 9)
        for m in range(9):
            values_i[m] = wrench[m, 3 * i + 2]
            values_j[m] = wrench[m, 3 * j + 2]
        meet = zero_in_range(values_i, 9) and zero_in_range(values_j, 9)
        io[I_PARALLEL + pair] = 1 if parallel else 0
        io[I_MEET + pair] = 1 if meet else 0
        any_parallel = any_parallel or parallel
        any_meet = any_meet or meet
    return any_parallel, any_meet


@jit_inline
def direction_stage(prm, corners, Jc, fo):
    """Direction change of dX/dq_k along each box edge on which only q_k moves (into fo);
    True when one exceeds the direction threshold."""
    _, corner_a, corner_b, _, corner_j = corners
    any_direction = False
    for c in range(8):
        forward_jacobian(corner_a[c], corner_b[c], Jc)
        for k in range(6):
            corner_j[c, k] = Jc[k]
    for k in range(3):
        bit = 1 << (2 - k)
        variation = -math.inf
        for low in range(8):
            if low & bit:
                continue
            s0, s1 = corner_j[low, k], corner_j[low, 3 + k]
            e0, e1 = corner_j[low + bit, k], corner_j[low + bit, 3 + k]
            value = abs(math.atan2(s0 * e1 - s1 * e0, s0 * e0 + s1 * e1))
            if math.isnan(value) or math.isnan(variation):
                variation = math.nan
            else:
                variation = max(variation, value)
        fo[F_DIRVAR + k] = variation
        if variation > prm[P_DIRTHR]:
            any_direction = True
    return any_direction


@jit_inline
def corner_maxima(prm, x0, y0, p0, corners, fo):
    """Largest position and orientation errors over the corners (their dq into fo)."""
    corner_pose, _, _, corner_unit, _ = corners
    best_pos = -math.inf
    best_ori = -math.inf
    best_pos_at = 0
    best_ori_at = 0
    for c in range(8):
        ex = corner_pose[c, 0] - x0
        ey = corner_pose[c, 1] - y0
        position = math.sqrt(ex * ex + ey * ey)
        orientation = orientation_error(corner_pose[c, 2] - p0)
        if position > best_pos:
            best_pos, best_pos_at = position, c
        if orientation > best_ori:
            best_ori, best_ori_at = orientation, c
    for k in range(3):
        fo[F_POSDQ + k] = corner_unit[best_pos_at, k] * prm[P_EPS + k]
        fo[F_ORIDQ + k] = corner_unit[best_ori_at, k] * prm[P_EPS + k]
    return best_pos, best_ori


@jit_inline
def edge_stage(
    prm,
    kinds,
    nominal,
    trig_q,
    interior,
    n_inner,
    wanted,
    best,
    fab,
    J0,
    joints,
    corners,
    edge,
    fo,
    stats,
):
    """Interior edge points, warm started along each edge. nominal: (x0, y0, p0, sin p0,
    cos p0); wanted: (edges for position, edges for orientation); best: the maxima so far
    (position, orientation), updated with their dq into fo. Returns (best position, best
    orientation, a point failed to converge)."""
    x0, y0, p0, sin_p, cos_p = nominal
    edges_position, edges_orientation = wanted
    best_pos, best_ori = best
    F, A, B, work = fab
    q0, q, sq, cq, dq, sq0, cq0 = joints
    corner_pose, corner_a, corner_b, corner_unit, _ = corners
    prev_pose, prev_a, prev_b, prev_dq, prev_w, prev_w2 = edge
    scale = prm[P_SCALE]
    for edge_index in range(12):
        axis = edge_index // 4
        for j in range(n_inner):
            row = edge_index * n_inner + j
            if j == 0:
                start = 0
                for k in range(3):
                    if k != axis and interior[row, k] > 0.0:
                        start += 1 << (2 - k)
                for k in range(3):
                    prev_pose[k] = corner_pose[start, k]
                    prev_b[k] = corner_b[start, k]
                    prev_dq[k] = corner_unit[start, k] * prm[P_EPS + k]
                for k in range(9):
                    prev_a[k] = corner_a[start, k]
            for k in range(3):
                dq[k] = interior[row, k] * prm[P_EPS + k]
                q[k] = q0[k] + dq[k]
                if trig_q:
                    sq[k], cq[k] = sincos_near(q[k], q0[k], sq0[k], cq0[k])
            # Warm start from the previous point of the edge: X_prev - w with
            # w = -J_prev (dq - dq_prev), the first-order step. The edge points are evenly
            # spaced, so the steps w of the points before give higher orders as in
            # Adams-Bashforth: X_prev - (3 w - w_1) / 2, then - (23 w - 16 w_1 + 5 w_2) / 12,
            # an O(spacing^4) start after which one Newton step reaches 1e-15.
            w0, w1, w2 = solve3(
                prev_a,
                prev_b[0] * (dq[0] - prev_dq[0]),
                prev_b[1] * (dq[1] - prev_dq[1]),
                prev_b[2] * (dq[2] - prev_dq[2]),
            )
            if j == 0:
                c0, c1, c2 = w0, w1, w2
            elif j == 1:
                c0 = 1.5 * w0 - 0.5 * prev_w[0]
                c1 = 1.5 * w1 - 0.5 * prev_w[1]
                c2 = 1.5 * w2 - 0.5 * prev_w[2]
            else:
                c0 = AB3_0 * w0 - AB3_1 * prev_w[0] + AB3_2 * prev_w2[0]
                c1 = AB3_0 * w1 - AB3_1 * prev_w[1] + AB3_2 * prev_w2[1]
                c2 = AB3_0 * w2 - AB3_1 * prev_w[2] + AB3_2 * prev_w2[2]
            for k in range(3):
                prev_w2[k] = prev_w[k]
            prev_w[0], prev_w[1], prev_w[2] = w0, w1, w2
            # Same assembly-mode test as at the corners: against the nominal prediction.
            px = x0 + (J0[0] * dq[0] + J0[1] * dq[1] + J0[2] * dq[2])
            py = y0 + (J0[3] * dq[0] + J0[4] * dq[1] + J0[5] * dq[2])
            pp = p0 + (J0[6] * dq[0] + J0[7] * dq[1] + J0[8] * dq[2])
            first_order = pose_distance(scale, px, py, pp, x0, y0, p0)
            sx, sy, sp = prev_pose[0] - c0, prev_pose[1] - c1, prev_pose[2] - c2
            accepted = False
            for _ in range(2):  # one call site: newton is inlined
                x, y, p, ok, steps = newton(
                    prm, kinds, q, sq, cq, sx, sy, sp, p0, sin_p, cos_p, F, A, B
                )
                stats[2] += steps
                stats[3] += 1
                deviation = pose_distance(scale, x, y, p, px, py, pp)
                accepted = ok and deviation <= 0.5 * first_order + 1e-12
                if accepted:
                    break
                # The warm start failed: retry from the numpy path's start, X0 + J dq.
                sx, sy, sp = px, py, pp
            if not accepted:  # as the numpy path: follow the path from the nominal pose
                x, y, p, accepted, steps = continuation(
                    prm, kinds, q0, sq0, cq0, dq, nominal, F, A, B, work
                )
                stats[2] += steps
            if not accepted:
                return best_pos, best_ori, True
            if edges_position:
                position = math.sqrt((x - x0) ** 2 + (y - y0) ** 2)
                if position > best_pos:
                    best_pos = position
                    for k in range(3):
                        fo[F_POSDQ + k] = dq[k]
            if edges_orientation:
                orientation = orientation_error(p - p0)
                if orientation > best_ori:
                    best_ori = orientation
                    for k in range(3):
                        fo[F_ORIDQ + k] = dq[k]
            prev_pose[0] = x
            prev_pose[1] = y
            prev_pose[2] = p
            for k in range(9):
                prev_a[k] = A[k]
            for k in range(3):
                prev_b[k] = B[k]
                prev_dq[k] = dq[k]
    return best_pos, best_ori, False

"""Compiled kernel: the per-pose analysis of ``edges`` and ``auto``, in stages.

One call of :func:`analyse_poses` analyses a block of nominal poses completely, each pose in
the stages below (numba inlines them into :func:`analyse_one`):

1. :func:`nominal_stage`: valid input, inverse kinematics and joint limits;
2. :func:`corner_stage`: Jacobians and singularity measures at the nominal pose and the 8 box
   corners, Newton direct kinematics at the corners from the first-order prediction X0 + J dq
   (by continuation from X0, :func:`._kernel_legs.continuation`, where that fails);
3. :func:`check_stage`: the singularity and convergence checks that end the analysis;
4. :func:`wrench_stage` and :func:`direction_stage`: the section III conditions (``auto``);
5. :func:`corner_maxima`, then for edges :func:`._kernel_edges.edge_stage`: the interior edge
   points, each warm-started from the previous point of its edge as X_prev + J_prev (dq -
   dq_prev) (then from X0 + J dq, then by continuation).

It runs the methods ``edges`` and ``auto``; ``corners`` has its own kernel
(:mod:`._kernel_corners`).

The arithmetic is the numpy backend's (:mod:`._numpy_backend`, :mod:`.kinematics`, :mod:`.legs`)
formula for formula (the leg stage, :mod:`._kernel_legs`): both agree to rounding. Results go to
flat per-pose columns (``F_*``, ``I_*`` below), decoded by :func:`._compiled_backend.decode`;
status, method and reason codes are those of :mod:`.results`.

The kernel releases the GIL (``nogil``) so that :mod:`._compiled_backend` can run blocks of
poses on several threads (never numba's own threading layer, not re-entrant across threads).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from ._kernel_edges import edge_stage
from ._kernel_layout import (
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
    M_EDGES,
    N_FLOAT_OUT,
    N_INT_OUT,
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
)
from ._kernel_legs import (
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
    system,
    wrench_measures,
    zero_in_range,
)
from .results import MethodUsed, Reason, Status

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

#: Joint values of one pose (3,) each: q0 (nominal), q, sin q, cos q (a box point), dq,
#: sin q0, cos q0.
Joints = namedtuple("Joints", "q0 q sq cq dq sq0 cq0")
#: Per corner (8 rows): pose (3), A (9, row-major), B (3), unit point (signs of dq / eps,
#: 3), the first two rows of its forward Jacobian (6).
CornerStore = namedtuple("CornerStore", "pose a b unit jacobian_rows")
#: The analysis kernel's scratch, allocated once per call by :func:`analyse_poses`:
#: ``system``: F, A, B and the continuation's work of one solve; ``nominal_jacobian``,
#: ``corner_jacobian``: J0 and the J of a corner (9, row-major); ``joints``: :class:`Joints`;
#: ``corners``: :class:`CornerStore`; ``wrench``: (9, 9) unit wrench directions and lever arms
#: at the nominal pose and the corners; ``pair_values``: two (9,) rows of a leg pair's
#: condition; ``edge``: along an edge, the previous pose, A, B, dq and the last two
#: first-order steps.
AnalysisScratch = namedtuple(
    "AnalysisScratch",
    "system nominal_jacobian corner_jacobian joints corners wrench pair_values edge",
)

# Leg pairs (i, j) of the section III conditions, results.LEG_PAIRS order.
PAIR_I = (0, 0, 1)
PAIR_J = (1, 2, 2)


@jit
def analyse_poses(params, kinds, poses, method, interior, n_inner, float_out, int_out, stats):
    """Analyse poses (N, 3); fills float_out (N, N_FLOAT_OUT) and int_out (N, N_INT_OUT, uint8).

    interior: (12 * n_inner, 3) interior edge points in units of eps, in the order of
    box.box_edge_interiors (edge by edge, along +axis); unused unless edges are needed.
    stats: int64 (4,), incremented by Newton steps and solves at corners, then at edge points.
    """
    scratch = AnalysisScratch(
        (np.empty(3), np.empty(9), np.empty(3), continuation_work()),
        np.empty(9),
        np.empty(9),
        Joints(
            np.empty(3),
            np.empty(3),
            np.empty(3),
            np.empty(3),
            np.empty(3),
            np.empty(3),
            np.empty(3),
        ),
        CornerStore(
            np.empty((8, 3)),
            np.empty((8, 9)),
            np.empty((8, 3)),
            np.empty((8, 3)),
            np.empty((8, 6)),
        ),
        np.empty((9, 9)),
        (np.empty(9), np.empty(9)),
        (np.empty(3), np.empty(9), np.empty(3), np.empty(3), np.empty(3), np.empty(3)),
    )
    corner_unit = scratch.corners.unit
    for c in range(8):
        for k in range(3):
            corner_unit[c, k] = 1.0 if (c >> (2 - k)) & 1 else -1.0
    trig_q = False  # only RPR (actuated revolute) and RRR legs use sin q, cos q
    for i in range(3):
        if kinds[i] == RPR0 or kinds[i] == RRR:
            trig_q = True
    for n in range(poses.shape[0]):
        analyse_one(
            params,
            kinds,
            poses[n, 0],
            poses[n, 1],
            poses[n, 2],
            method,
            interior,
            n_inner,
            float_out[n],
            int_out[n],
            scratch,
            trig_q,
            stats,
        )


@jit_plain
def analyse_one(
    params, kinds, x0, y0, p0, method, interior, n_inner, float_row, int_row, scratch, trig_q, stats
):
    """One pose: the stages in order; float_row, int_row are its output rows. Without
    reference counting (:data:`._kernel_legs.jit_plain`): everything it uses is in
    ``scratch`` (:class:`AnalysisScratch`)."""
    system_scratch, joints, corners, wrench = (
        scratch.system,
        scratch.joints,
        scratch.corners,
        scratch.wrench,
    )
    if not input_stage(x0, y0, p0, float_row, int_row):
        return
    cos_p = math.cos(p0)
    sin_p = math.sin(p0)
    if not nominal_stage(params, kinds, x0, y0, sin_p, cos_p, joints.q0, float_row, int_row):
        return
    nominal = (x0, y0, p0, sin_p, cos_p)
    min_type2, min_type1, type2_flip, type1_flip, all_corners_ok = corner_stage(
        params,
        kinds,
        nominal,
        trig_q,
        system_scratch,
        scratch.nominal_jacobian,
        joints,
        corners,
        wrench,
        stats,
    )
    float_row[F_MINT2] = min_type2
    if not check_stage(
        params, min_type2, min_type1, type2_flip, type1_flip, all_corners_ok, float_row, int_row
    ):
        return
    best_pos, best_ori = corner_maxima(params, x0, y0, p0, corners, float_row)
    values_i, values_j = scratch.pair_values
    any_parallel, any_meet = wrench_stage(wrench, values_i, values_j, int_row)
    any_direction = direction_stage(params, corners, scratch.corner_jacobian, float_row)

    if method == M_EDGES:
        edges_position = True
        edges_orientation = True
    elif method == M_AUTO:
        edges_position = any_meet or any_direction
        edges_orientation = any_parallel
    else:
        edges_position = False
        edges_orientation = False
    int_row[I_POSMETHOD] = U_EDGES if edges_position else U_CORNERS
    int_row[I_ORIMETHOD] = U_EDGES if edges_orientation else U_CORNERS

    if edges_position or edges_orientation:
        best_pos, best_ori, failed = edge_stage(
            params,
            kinds,
            nominal,
            trig_q,
            interior,
            n_inner,
            (edges_position, edges_orientation),
            (best_pos, best_ori),
            system_scratch,
            scratch.nominal_jacobian,
            joints,
            corners,
            scratch.edge,
            float_row,
            stats,
        )
        if failed:
            int_row[I_STATUS] = S_NO_CONVERGENCE
            int_row[I_REASON] = R_EDGE_NO_CONVERGENCE
            int_row[I_POSMETHOD] = U_NONE
            int_row[I_ORIMETHOD] = U_NONE
            for k in range(3):
                float_row[F_POSDQ + k] = math.nan
                float_row[F_ORIDQ + k] = math.nan
            return

    float_row[F_MAXPOS] = best_pos
    float_row[F_MAXORI] = best_ori


@jit_inline
def input_stage(x0, y0, p0, float_row, int_row):
    """Resets the output rows (NaN, 0); False (status INVALID set) for a non-finite pose."""
    for k in range(N_FLOAT_OUT):
        float_row[k] = math.nan
    for k in range(N_INT_OUT):
        int_row[k] = 0
    if not finite3(x0, y0, p0):
        int_row[I_STATUS] = S_INVALID
        int_row[I_REASON] = R_INVALID
        return False
    return True


@jit_inline
def nominal_stage(params, kinds, x0, y0, sin_p, cos_p, q0, float_row, int_row):
    """Inverse kinematics into q0 and float_row; False (status UNREACHABLE set) when a leg cannot
    reach the pose or its joint box leaves the joint limits."""
    for i in range(3):
        px = params[P_PLAT + 2 * i]
        py = params[P_PLAT + 2 * i + 1]
        cx = x0 + (cos_p * px - sin_p * py)
        cy = y0 + (sin_p * px + cos_p * py)
        q0[i] = inverse_leg(kinds[i], params, i, cx, cy)
        float_row[F_Q0 + i] = q0[i]
    for i in range(3):
        if math.isnan(q0[i]):
            int_row[I_STATUS] = S_UNREACHABLE
            int_row[I_REASON] = R_LEG_CANNOT_REACH
            int_row[I_REASON_LEG] = i
            return False
        eps = params[P_EPS + i]
        if not (q0[i] - eps >= params[P_LOW + i] and q0[i] + eps <= params[P_HIGH + i]):
            int_row[I_STATUS] = S_UNREACHABLE
            int_row[I_REASON] = R_JOINT_LIMITS
            int_row[I_REASON_LEG] = i
            return False
    return True


@jit_inline
def corner_stage(
    params, kinds, nominal, trig_q, system_scratch, J0, joints, corners, wrench, stats
):
    """Nominal J0 and measures, then Newton at the 8 corners (poses, A, B into ``corners``,
    wrenches into ``wrench``). Returns (min Type 2 measure, min Type 1 measure, Type 2 sign
    flip, Type 1 sign flip, all corners converged)."""
    x0, y0, p0, sin_p, cos_p = nominal
    F, A, B, work = system_scratch
    q0, q, sq, cq, dq, sq0, cq0 = joints
    corner_pose, corner_a, corner_b, corner_unit, _ = corners
    scale = params[P_SCALE]
    for i in range(3):
        sq0[i] = math.sin(q0[i]) if trig_q else 0.0
        cq0[i] = math.cos(q0[i]) if trig_q else 0.0
    system(params, kinds, x0, y0, sin_p, cos_p, q0, sq0, cq0, F, A, B, 0)
    forward_jacobian(A, B, J0)
    type2_nominal, type1_nominal_0, type1_nominal_1, type1_nominal_2 = wrench_measures(
        params, A, B, wrench, 0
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
            dq[k] = corner_unit[c, k] * params[P_EPS + k]
            q[k] = q0[k] + dq[k]
            if trig_q:
                sq[k], cq[k] = sincos_near(q[k], q0[k], sq0[k], cq0[k])
        px = x0 + (J0[0] * dq[0] + J0[1] * dq[1] + J0[2] * dq[2])
        py = y0 + (J0[3] * dq[0] + J0[4] * dq[1] + J0[5] * dq[2])
        pp = p0 + (J0[6] * dq[0] + J0[7] * dq[1] + J0[8] * dq[2])
        x, y, p, ok, steps = newton(params, kinds, q, sq, cq, px, py, pp, p0, sin_p, cos_p, F, A, B)
        stats[0] += steps
        stats[1] += 1
        first_order = pose_distance(scale, px, py, pp, x0, y0, p0)
        deviation = pose_distance(scale, x, y, p, px, py, pp)
        ok = ok and deviation <= 0.5 * first_order + 1e-12
        if not ok:  # large joint errors: follow the path from the nominal pose
            x, y, p, ok, steps = continuation(
                params, kinds, q0, sq0, cq0, dq, nominal, F, A, B, work
            )
            stats[0] += steps
        all_corners_ok = all_corners_ok and ok
        corner_pose[c, 0] = x
        corner_pose[c, 1] = y
        corner_pose[c, 2] = p
        for k in range(9):
            corner_a[c, k] = A[k]
        for k in range(3):
            corner_b[c, k] = B[k]
        t2, t1_0, t1_1, t1_2 = wrench_measures(params, A, B, wrench, c + 1)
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
def check_stage(
    params, min_type2, min_type1, type2_flip, type1_flip, all_corners_ok, float_row, int_row
):
    """False (status SINGULAR or NO_CONVERGENCE set) when the pose cannot be analysed."""
    if min_type2 < params[P_T2THR] or type2_flip:
        int_row[I_STATUS] = S_SINGULAR
        int_row[I_REASON] = R_TYPE2_FLIP if type2_flip else R_TYPE2_MEASURE
        float_row[F_REASON_VALUE] = min_type2
        return False
    if min_type1 < params[P_T1THR] or type1_flip:
        int_row[I_STATUS] = S_SINGULAR
        int_row[I_REASON] = R_TYPE1_FLIP if type1_flip else R_TYPE1_MEASURE
        float_row[F_REASON_VALUE] = min_type1
        return False
    if not all_corners_ok:
        int_row[I_STATUS] = S_NO_CONVERGENCE
        int_row[I_REASON] = R_CORNER_NO_CONVERGENCE
        return False
    return True


@jit_inline
def wrench_stage(wrench, values_i, values_j, int_row):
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
        int_row[I_PARALLEL + pair] = 1 if parallel else 0
        int_row[I_MEET + pair] = 1 if meet else 0
        any_parallel = any_parallel or parallel
        any_meet = any_meet or meet
    return any_parallel, any_meet


@jit_inline
def direction_stage(params, corners, Jc, float_row):
    """Direction change of dX/dq_k along each box edge on which only q_k moves (into float_row);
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
            # dX/dq_k (x, y) at the edge's two corners: the angle between them.
            start_x, start_y = corner_j[low, k], corner_j[low, 3 + k]
            end_x, end_y = corner_j[low + bit, k], corner_j[low + bit, 3 + k]
            value = abs(
                math.atan2(start_x * end_y - start_y * end_x, start_x * end_x + start_y * end_y)
            )
            if math.isnan(value) or math.isnan(variation):
                variation = math.nan
            else:
                variation = max(variation, value)
        float_row[F_DIRVAR + k] = variation
        if variation > params[P_DIRTHR]:
            any_direction = True
    return any_direction


@jit_inline
def corner_maxima(params, x0, y0, p0, corners, float_row):
    """Largest position and orientation errors over the corners (their dq into float_row)."""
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
        float_row[F_POSDQ + k] = corner_unit[best_pos_at, k] * params[P_EPS + k]
        float_row[F_ORIDQ + k] = corner_unit[best_ori_at, k] * params[P_EPS + k]
    return best_pos, best_ori

"""Compiled kernel: the ``corners`` method alone, without what it does not need.

:func:`corner_poses` fills the same output columns as :func:`._kernel_analysis.analyse_poses`
would for ``corners``, from the same stages (inverse kinematics and joint limits, Newton at
the 8 corners, the singularity and convergence checks), but keeps nothing per corner beyond
the running maxima: no stored corner poses, A and B matrices, wrench lines or corner
Jacobians, and no section III conditions (they only choose between corners and edges; their
columns stay 0 / NaN, as in the numpy backend).

It works on blocks of BLOCK_POSES poses: :func:`corner_prelude` per pose (scalar), then the
corner solves of the whole block as lanes (:mod:`._kernel_lanes`: loops the compiler
vectorizes), then :func:`corner_tail` per pose. Newton starts from X0 + J dq at corners 0-3
and from the opposite corner's solution at corners 4-7; the singularity measures are taken
squared. Its answers equal the analysis kernel's to Newton's tolerance (1e-15), not to the
bit, and do not depend on how poses are split into blocks or calls. Scratch is allocated once
per call by :func:`corner_poses` (:class:`CornerScratch`); :func:`corner_block`, into which
the rest is inlined, runs without reference counting.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from ._kernel_analysis import U_CORNERS, check_stage, input_stage, nominal_stage
from ._kernel_lanes import (
    BLOCK_POSES,
    L_B,
    L_CP0,
    L_OK,
    L_P,
    L_P0,
    L_POSITION,
    L_SIGNS,
    L_SP0,
    L_STEPS,
    L_TYPE1,
    L_TYPE1_FLIP,
    L_TYPE2,
    L_TYPE2_FLIP,
    L_USABLE,
    L_VALID,
    L_X0,
    L_Y0,
    LANE_ROWS,
    LANES,
    N_CQ0,
    N_J0,
    N_Q0,
    N_ROWS,
    N_SHARED,
    N_SQ0,
    N_TRIG,
    N_TYPE1,
    N_TYPE2,
    PHASE_ROWS,
    at,
    corner_lane,
    lane_fallback,
    lane_matrix,
    lane_newton,
    lane_results,
    lane_starts,
    lane_vector,
    opposite_starts,
    squared_measures,
    squared_summary,
)
from ._kernel_layout import (
    F_MAXORI,
    F_MAXPOS,
    F_MINT2,
    F_ORIDQ,
    F_POSDQ,
    I_ORIMETHOD,
    I_POSMETHOD,
    P_BASE,
    P_EPS,
    P_MODE,
    P_PLAT,
    P_SCALE,
    P_T1SCALE,
    RPR0,
    RRR,
)
from ._kernel_legs import (
    continuation,
    continuation_work,
    forward_jacobian,
    jit,
    jit_inline,
    jit_plain,
    matrix,
    orientation_error,
    sign,
    sincos_near,
    system,
)

#: The corner kernel's scratch, allocated by :func:`corner_poses`:
#: ``nominal_system``: F, A, B, J0 at the nominal pose (3, 9, 3, 9);
#: ``joints``: q0, sin q0, cos q0, dq (3,) of the pose whose corner takes the continuation;
#: ``fallback``: F, A, B and the continuation's work of one scalar solve;
#: ``lane_joints``: q, sin q, cos q (3,) of a lane the scalar Newton takes;
#: ``lanes``: (LANE_ROWS * LANES,), see :mod:`._kernel_lanes`;
#: ``nominal``: (N_ROWS, BLOCK_POSES), one column per pose of the block;
#: ``unit``: (8, 3) the corners' signs of dq / eps (corner c, joint k: bit 2 - k of c).
CornerScratch = namedtuple(
    "CornerScratch", "nominal_system joints fallback lane_joints lanes nominal unit"
)


@jit_inline
def leg_direction(params, i, x0, y0, sin_p, cos_p):
    """(sin q0, cos q0) of an RPR leg with actuated revolute from its geometry: q0 is the
    direction of the line from the base joint to the attachment point (reversed in working
    mode -1), so no libm sine and cosine of q0 are needed."""
    px, py = params[P_PLAT + 2 * i], params[P_PLAT + 2 * i + 1]
    dx = x0 + (cos_p * px - sin_p * py) - params[P_BASE + 2 * i]
    dy = y0 + (sin_p * px + cos_p * py) - params[P_BASE + 2 * i + 1]
    inverse = params[P_MODE + i] / math.sqrt(dx * dx + dy * dy)
    return dy * inverse, dx * inverse


@jit_inline
def measures(A, B, inv_scale, inv_t1_0, inv_t1_1, inv_t1_2):
    """The singularity measures of :func:`._kernel_legs.wrench_measures` (Type 2, Type 1 of
    legs 1-3) with 3 divisions instead of 15: det of the normalised rows as det A times the
    inverse norms, B_i / |g_i| / scale_i as products (equal to rounding). A, B: tuples of 9
    (row-major) and 3."""
    a, b, c, d, e, f, g, h, k = A
    i0 = 1.0 / math.sqrt(a * a + b * b)
    i1 = 1.0 / math.sqrt(d * d + e * e)
    i2 = 1.0 / math.sqrt(g * g + h * h)
    det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    return (
        det * (i0 * i1 * i2 * inv_scale),
        B[0] * i0 * inv_t1_0,
        B[1] * i1 * inv_t1_1,
        B[2] * i2 * inv_t1_2,
    )


# ------------------------------------------------------------------ the kernel


@jit
def corner_poses(params, kinds, poses, float_out, int_out, stats):
    """The 8-corner method at poses (N, 3): fills float_out (N, N_FLOAT_OUT) and int_out (N,
    N_INT_OUT, uint8) as ``analyse_poses`` does for its methods. stats: int64 (4,), [0] and
    [1] incremented by the Newton steps and solves. Allocates the scratch for
    :func:`corner_block`, which does the work."""
    scratch = CornerScratch(
        (np.empty(3), np.empty(9), np.empty(3), np.empty(9)),
        (np.empty(3), np.empty(3), np.empty(3), np.empty(3)),
        (np.empty(3), np.empty(9), np.empty(3), continuation_work()),
        (np.empty(3), np.empty(3), np.empty(3)),
        np.zeros(LANE_ROWS * LANES),  # zeros: no stale denormals in unused lanes
        np.zeros((N_ROWS, BLOCK_POSES)),
        np.empty((8, 3)),
    )
    corner_block(params, kinds, poses, float_out, int_out, stats, scratch)


@jit_plain
def corner_block(params, kinds, poses, float_out, int_out, stats, scratch):
    """:func:`corner_poses` on its scratch (:class:`CornerScratch`), block by block, without
    reference counting (no array is allocated here or in what it calls)."""
    unit = scratch.unit
    for c in range(8):
        for k in range(3):
            unit[c, k] = 1.0 if (c >> (2 - k)) & 1 else -1.0
    trig_q = False  # only RPR (actuated revolute) and RRR legs use sin q, cos q
    for i in range(3):
        if kinds[i] == RPR0 or kinds[i] == RRR:
            trig_q = True
    inverse_scales = (
        1.0 / params[P_SCALE],
        1.0 / params[P_T1SCALE],
        1.0 / params[P_T1SCALE + 1],
        1.0 / params[P_T1SCALE + 2],
    )
    lanes, nominal = scratch.lanes, scratch.nominal
    # Values the compiler cannot fold (the scratch's sizes): loops over them then vectorize.
    lane_count = lanes.shape[0] // LANE_ROWS
    poses_in_block = nominal.shape[1]
    steps_total = 0
    solves_total = 0
    for first in range(0, poses.shape[0], BLOCK_POSES):
        count = min(BLOCK_POSES, poses.shape[0] - first)
        for n in range(BLOCK_POSES):
            valid = n < count and corner_prelude(
                params,
                kinds,
                poses,
                float_out,
                int_out,
                first + n,
                n,
                trig_q,
                inverse_scales,
                scratch,
            )
            if not valid:
                nominal[N_SHARED + L_VALID - L_X0, n] = 0.0
        lane_starts(params, lanes, nominal, unit, poses_in_block)
        lane_newton(params, kinds, lanes, 0, lane_count)
        steps_total += lane_fallback(params, kinds, lanes, 0, scratch.lane_joints, scratch.fallback)
        opposite_starts(lanes, lane_count)
        lane_newton(params, kinds, lanes, PHASE_ROWS, lane_count)
        steps_total += lane_fallback(
            params, kinds, lanes, PHASE_ROWS, scratch.lane_joints, scratch.fallback
        )
        lane_results(params, lanes, 0, lane_count, inverse_scales)
        lane_results(params, lanes, PHASE_ROWS, lane_count, inverse_scales)
        for lane in range(LANES):
            if lanes[at(L_VALID, lane)] != 0.0:
                steps_total += int(lanes[at(L_STEPS, lane)])
                steps_total += int(lanes[at(PHASE_ROWS + L_STEPS, lane)])
        for n in range(count):
            if lanes[at(L_VALID, n)] != 0.0:
                steps_total += corner_tail(
                    params,
                    kinds,
                    float_out[first + n],
                    int_out[first + n],
                    n,
                    inverse_scales,
                    scratch,
                )
                solves_total += 8
    stats[0] += steps_total
    stats[1] += solves_total


@jit_inline
def corner_prelude(
    params, kinds, poses, float_out, int_out, index, n, trig_q, inverse_scales, scratch
):
    """Pose ``index`` as the block's pose n, up to its corner solves: its output rows reset,
    the inverse kinematics and joint limits (False, status set, when it cannot be analysed),
    and what :func:`._kernel_lanes.lane_starts` and :func:`corner_tail` need in its column of
    ``nominal``: q0 and its sines and cosines, the nominal measures, J0, the sines and cosines
    of q0 -+ eps, and the lanes' shared rows."""
    F, A, B, J0 = scratch.nominal_system
    q0, sq0, cq0, _ = scratch.joints
    nominal = scratch.nominal
    float_row, int_row = float_out[index], int_out[index]
    x0, y0, p0 = poses[index, 0], poses[index, 1], poses[index, 2]
    if not input_stage(x0, y0, p0, float_row, int_row):
        return False
    cos_p = math.cos(p0)
    sin_p = math.sin(p0)
    if not nominal_stage(params, kinds, x0, y0, sin_p, cos_p, q0, float_row, int_row):
        return False
    inv_scale, inv_t1_0, inv_t1_1, inv_t1_2 = inverse_scales
    for i in range(3):
        if kinds[i] == RPR0:
            sq0[i], cq0[i] = leg_direction(params, i, x0, y0, sin_p, cos_p)
        else:
            sq0[i] = math.sin(q0[i]) if trig_q else 0.0
            cq0[i] = math.cos(q0[i]) if trig_q else 0.0
    system(params, kinds, x0, y0, sin_p, cos_p, q0, sq0, cq0, F, A, B, 0)
    forward_jacobian(A, B, J0)
    type2_nominal, type1_nominal_0, type1_nominal_1, type1_nominal_2 = measures(
        matrix(A, 0), (B[0], B[1], B[2]), inv_scale, inv_t1_0, inv_t1_1, inv_t1_2
    )
    for k in range(3):
        nominal[N_Q0 + k, n], nominal[N_SQ0 + k, n], nominal[N_CQ0 + k, n] = q0[k], sq0[k], cq0[k]
    nominal[N_TYPE2, n] = type2_nominal
    nominal[N_TYPE1, n] = type1_nominal_0
    nominal[N_TYPE1 + 1, n] = type1_nominal_1
    nominal[N_TYPE1 + 2, n] = type1_nominal_2
    for k in range(9):
        nominal[N_J0 + k, n] = J0[k]
    for k in range(3):  # each joint takes two values over the corners, q0 - eps and q0 + eps
        for side in range(2):
            value = q0[k] + (2.0 * side - 1.0) * params[P_EPS + k]
            sin_q, cos_q = sincos_near(value, q0[k], sq0[k], cq0[k]) if trig_q else (0.0, 0.0)
            nominal[N_TRIG + 4 * k + 2 * side, n] = sin_q
            nominal[N_TRIG + 4 * k + 2 * side + 1, n] = cos_q
    for row, value in (
        (L_X0, x0),
        (L_Y0, y0),
        (L_P0, p0),
        (L_SP0, sin_p),
        (L_CP0, cos_p),
        (L_VALID, 1.0),
        (L_SIGNS, sign(type2_nominal)),
        (L_SIGNS + 1, sign(type1_nominal_0)),
        (L_SIGNS + 2, sign(type1_nominal_1)),
        (L_SIGNS + 3, sign(type1_nominal_2)),
    ):
        nominal[N_SHARED + row - L_X0, n] = value
    return True


@jit_inline
def corner_tail(params, kinds, float_row, int_row, n, inverse_scales, scratch):
    """The block's pose n after its corner solves, into its output rows float_row, int_row:
    the assembly-mode check (the path from the nominal pose where it fails), the singularity
    checks and the maxima over the 8 corners; returns the continuation's Newton steps."""
    q0, sq0, cq0, dq = scratch.joints
    lanes, nominal, unit = scratch.lanes, scratch.nominal, scratch.unit
    x0, y0, p0 = lanes[at(L_X0, n)], lanes[at(L_Y0, n)], lanes[at(L_P0, n)]
    sin_p, cos_p = lanes[at(L_SP0, n)], lanes[at(L_CP0, n)]
    type2_nominal = nominal[N_TYPE2, n]
    type1_nominal_0 = nominal[N_TYPE1, n]
    type1_nominal_1 = nominal[N_TYPE1 + 1, n]
    type1_nominal_2 = nominal[N_TYPE1 + 2, n]
    inv_scale, inv_t1_0, inv_t1_1, inv_t1_2 = inverse_scales
    signs = (
        sign(type2_nominal),
        sign(type1_nominal_0),
        sign(type1_nominal_1),
        sign(type1_nominal_2),
    )
    steps = 0
    min_t2 = min_t2_squared = math.inf
    any_t2 = False
    min_t1 = min_t1_squared = math.inf
    any_t1 = False
    type2_flip = False
    type1_flip = False
    all_ok = True
    best_pos = -math.inf
    best_ori = -math.inf
    best_pos_at = 0
    best_ori_at = 0
    for c in range(8):
        phase, lane = corner_lane(c, n)
        if lanes[at(phase + L_OK, lane)] != 0.0:
            position = lanes[at(phase + L_POSITION, lane)]
            dp = lanes[at(phase + L_P, lane)] - p0
            usable = lanes[at(phase + L_USABLE, lane)] != 0.0
            t2_squared = lanes[at(phase + L_TYPE2, lane)]
            t1_squared = lanes[at(phase + L_TYPE1, lane)]
            flip2 = lanes[at(phase + L_TYPE2_FLIP, lane)] != 0.0
            flip1 = lanes[at(phase + L_TYPE1_FLIP, lane)] != 0.0
            A = lane_matrix(lanes, phase, lane)
            B = lane_vector(lanes, phase + L_B, lane)
        else:  # large joint errors, or no convergence: follow the path from the nominal pose
            for k in range(3):
                q0[k], sq0[k], cq0[k] = (
                    nominal[N_Q0 + k, n],
                    nominal[N_SQ0 + k, n],
                    nominal[N_CQ0 + k, n],
                )
                dq[k] = unit[c, k] * params[P_EPS + k]
            path_start = (x0, y0, p0, sin_p, cos_p)
            F, A_out, B_out, work = scratch.fallback
            x, y, p, ok, count = continuation(
                params, kinds, q0, sq0, cq0, dq, path_start, F, A_out, B_out, work
            )
            steps += count
            all_ok = all_ok and ok
            A = matrix(A_out, 0)
            B = (B_out[0], B_out[1], B_out[2])
            position = (x - x0) * (x - x0) + (y - y0) * (y - y0)
            dp = p - p0
            usable, det, type2_squared, scaled_type1, type1_squared = squared_measures(
                A, B, inv_t1_0, inv_t1_1, inv_t1_2
            )
            t2_squared, t1_squared, flip2, flip1 = squared_summary(
                det, type2_squared, scaled_type1, type1_squared, signs
            )
        if usable:
            if not math.isnan(t2_squared):
                any_t2 = True
                min_t2_squared = min(min_t2_squared, t2_squared)
            if not math.isnan(t1_squared):
                any_t1 = True
                min_t1_squared = min(min_t1_squared, t1_squared)
            type2_flip = type2_flip or flip2
            type1_flip = type1_flip or flip1
        else:  # exact measures: the squared ones would underflow or overflow
            t2, t1_0, t1_1, t1_2 = measures(A, B, inv_scale, inv_t1_0, inv_t1_1, inv_t1_2)
            if not math.isnan(t2):
                any_t2 = True
                min_t2 = min(min_t2, abs(t2))
            if sign(t2) != signs[0]:
                type2_flip = True
            for t1, reference in ((t1_0, signs[1]), (t1_1, signs[2]), (t1_2, signs[3])):
                if not math.isnan(t1):
                    any_t1 = True
                    min_t1 = min(min_t1, abs(t1))
                if sign(t1) != reference:
                    type1_flip = True
        orientation = orientation_error(dp)
        if position > best_pos:
            best_pos, best_pos_at = position, c
        if orientation > best_ori:
            best_ori, best_ori_at = orientation, c
    min_t2 = min(min_t2, math.sqrt(min_t2_squared) * inv_scale)
    min_t1 = min(min_t1, math.sqrt(min_t1_squared))
    # np.minimum propagates NaN; np.nanmin of an all-NaN slice is NaN.
    if math.isnan(type2_nominal) or not any_t2:
        min_type2 = math.nan
    else:
        min_type2 = min(abs(type2_nominal), min_t2)
    nominal_t1 = math.nan
    if not (
        math.isnan(type1_nominal_0) or math.isnan(type1_nominal_1) or math.isnan(type1_nominal_2)
    ):
        nominal_t1 = min(abs(type1_nominal_0), abs(type1_nominal_1), abs(type1_nominal_2))
    min_type1 = math.nan if math.isnan(nominal_t1) or not any_t1 else min(nominal_t1, min_t1)
    float_row[F_MINT2] = min_type2
    if not check_stage(
        params, min_type2, min_type1, type2_flip, type1_flip, all_ok, float_row, int_row
    ):
        return steps
    for k in range(3):
        float_row[F_POSDQ + k] = unit[best_pos_at, k] * params[P_EPS + k]
        float_row[F_ORIDQ + k] = unit[best_ori_at, k] * params[P_EPS + k]
    int_row[I_POSMETHOD] = U_CORNERS
    int_row[I_ORIMETHOD] = U_CORNERS
    float_row[F_MAXPOS] = math.sqrt(best_pos)
    float_row[F_MAXORI] = best_ori
    return steps

"""Compiled kernel: the corner solves of a block of poses as vectorized lanes (inlined into
:func:`._kernel_corners.corner_block`).

The Newton solves of a block of BLOCK_POSES poses run as lanes: phase 0 solves corners 0-3
(lane j * BLOCK_POSES + n is corner j of pose n), phase 1 corners 7-4 (lane j: corner 7 - j,
the opposite of phase 0's lane j, whose solution gives its start). Each stage is a loop over
the lanes without branches that depend on them, which the compiler vectorizes (4 lanes per
AVX2 instruction); lanes that are done keep their values (selects, not branches), so that a
pose's results do not depend on the other poses of its block.

The lane array ``lanes`` is flat, LANE_ROWS rows of LANES values, read and written through
:func:`at`: ``lanes[at(row, lane)]``. Its rows (``L_*`` below) are the values of one kind for
every lane. A phase's rows start at ``phase`` (0 or PHASE_ROWS): ``lanes[at(phase + L_X,
lane)]`` is the x iterate of that lane in that phase; the rows from L_X0 on are shared by both
phases. (Flat with a constant row length, not 2-D: the compiler then knows that rows never
overlap and vectorizes the lane loops; a 2-D ``[row, lane]`` array, whose row stride is a
run-time value, made the corner kernel 1.5x slower, measured.) The block's per-pose values
(``N_*``) are in ``nominal[row, n]``, one column per pose.
"""

from __future__ import annotations

import math

from ._kernel_layout import P_BASE, P_EPS, P_PLAT, P_RESTOL, P_SCALE, PRR, RPR0, RPR1, RRR
from ._kernel_legs import (
    SERIES_LIMIT,
    STEP_BOUNDED,
    inverse_norm3,
    jit_inline,
    leg_closure,
    newton,
    pose_distance,
    sign,
    sincos_series,
    step_done,
)

#: Poses per block (4 BLOCK_POSES lanes per phase; a multiple of 8 keeps every lane in the
#: vectorized loop body).
BLOCK_POSES = 16
LANES = 4 * BLOCK_POSES
#: Newton iterations run over the lanes per phase; a lane still moving after them is solved
#: again by the scalar Newton, as a corner that does not converge.
LANE_ITERATIONS = 4


@jit_inline
def at(row, lane):
    """Index of (row, lane) in the flat lane array."""
    return row * LANES + lane


# Rows of the lane array. Per phase, at phase + L_*:
L_SX, L_SY, L_SP = 0, 1, 2  # first-order prediction X0 + J dq (the scalar Newton's start)
L_Q, L_SQ, L_CQ = 3, 6, 9  # q, sin q, cos q of the lane's corner (3 rows each)
L_X, L_Y, L_P = 12, 13, 14  # Newton iterate, then solution
L_F, L_A, L_B = 15, 18, 27  # F, A (row-major), B where the last step was computed (3, 9, 3)
L_ACTIVE = 30  # 1: still moving
L_BOUNDED = 31  # 1: stopped by the bound on the next step (F, A, B then evaluated again)
L_CONVERGED = 32
L_STEPS = 33
L_SERIES = 34  # 0: its angle left the series' range (the scalar Newton takes the lane)
# The corner's results (:func:`lane_results`):
L_OK = 35  # 1: converged in the nominal assembly mode
L_POSITION = 36  # squared position error
L_USABLE = 37  # 1: the squared measures below apply (else measures() from A, B)
L_TYPE2 = 38  # squared Type 2 measure / inv_scale^2
L_TYPE1 = 39  # smallest squared Type 1 measure of the legs (NaN: all NaN)
L_TYPE2_FLIP, L_TYPE1_FLIP = 40, 41  # 1: a sign differs from the nominal pose's
PHASE_ROWS = 42
# Shared by both phases: the lane's pose, and scratch.
L_X0, L_Y0, L_P0, L_SP0, L_CP0 = 84, 85, 86, 87, 88  # nominal pose, sin and cos of its angle
L_VALID = 89  # 1: the pose reached the corner stage
L_SIN, L_COS = 90, 91  # sin and cos of the iterate's angle
L_SIGNS = 92  # signs of the nominal Type 2 and Type 1 measures (4 rows)
LANE_ROWS = 96

# Rows of ``nominal`` (each BLOCK_POSES long: one column per pose of the block).
N_Q0, N_SQ0, N_CQ0 = 0, 3, 6  # q0, sin q0, cos q0 (3 rows each)
N_TYPE2, N_TYPE1 = 9, 10  # nominal measures (Type 2; Type 1 of legs 1-3)
N_J0 = 13  # forward Jacobian (9 rows, row-major)
N_TRIG = 22  # per joint k: sin, cos of q0 - eps, then of q0 + eps, at N_TRIG + 4 k
N_SHARED = 34  # the lanes' shared rows L_X0 .. L_SIGNS + 3, in their order
N_SHARED_ROWS = L_SIGNS + 4 - L_X0
N_ROWS = N_SHARED + N_SHARED_ROWS


@jit_inline
def solve3_norm(A, r0, r1, r2):
    """A^-1 r by the adjugate, with one division (1 / det A) instead of three; also returns
    ||A^-1||_inf (:func:`._kernel_legs.inverse_norm3`, whose cofactors the compiler shares).
    A: a tuple of 9, row-major."""
    a, b, c, d, e, f, g, h, k = A
    m0, m3, m6 = e * k - f * h, f * g - d * k, d * h - e * g
    det = a * m0 + b * m3 + c * m6
    inv = 1.0 / det
    x0 = (m0 * r0 + (c * h - b * k) * r1 + (b * f - c * e) * r2) * inv
    x1 = (m3 * r0 + (a * k - c * g) * r1 + (c * d - a * f) * r2) * inv
    x2 = (m6 * r0 + (b * g - a * h) * r1 + (a * e - b * d) * r2) * inv
    return x0, x1, x2, inverse_norm3(A, inv)


@jit_inline
def near_prediction(scale, x, y, p, px, py, pp, x0, y0, p0):
    """Whether Newton's solution X stayed near its first-order prediction P (the nominal
    assembly mode): pose_distance(X, P) <= 0.5 pose_distance(P, X0) + 1e-12, settled by
    bounds without square roots but where they do not decide it (rare: X is O(|dq|^2) from
    P, P is O(|dq|) from X0): |dx| + |dy| is at least the distance, max(|dx|, |dy|) at most."""
    deviation_above = abs(x - px) + abs(y - py) + scale * abs(p - pp)
    first_order_below = max(abs(px - x0), abs(py - y0)) + scale * abs(pp - p0)
    if deviation_above <= 0.5 * first_order_below:
        return True
    deviation = pose_distance(scale, x, y, p, px, py, pp)
    return deviation <= 0.5 * pose_distance(scale, px, py, pp, x0, y0, p0) + 1e-12


@jit_inline
def squared_measures(A, B, inv_t1_0, inv_t1_1, inv_t1_2):
    """The corner measures of :func:`._kernel_corners.measures` without square roots, with
    one division.

    Returns (usable, det A, (Type 2 / inv_scale)^2, scaled Type 1: the Type 1 measures of legs
    1-3 times |g_i| (3, same signs), type 1 squared: the squared Type 1 measures (3)). Their
    minima are those of ``measures`` squared (equal to rounding), and the signs are those of
    det A and of B_i. usable is False when |g_0|^2 |g_1|^2 |g_2|^2 is not a positive finite
    number: ``measures`` then."""
    a, b, c, d, e, f, g, h, k = A
    n0, n1, n2 = a * a + b * b, d * d + e * e, g * g + h * h
    product = n0 * n1 * n2
    if not (0.0 < product < math.inf):
        return False, 0.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    inverse = 1.0 / product
    det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    u0 = B[0] * inv_t1_0
    u1 = B[1] * inv_t1_1
    u2 = B[2] * inv_t1_2
    return (
        True,
        det,
        det * det * inverse,
        (u0, u1, u2),
        (
            u0 * u0 * (n1 * n2 * inverse),
            u1 * u1 * (n0 * n2 * inverse),
            u2 * u2 * (n0 * n1 * inverse),
        ),
    )


@jit_inline
def squared_summary(det, type2_squared, scaled_type1, type1_squared, signs):
    """One corner's part of the minima and sign checks, from :func:`squared_measures`:
    (squared Type 2 measure, smallest squared Type 1 measure of the legs (NaN: all NaN),
    Type 2 sign flip, Type 1 sign flip) against the nominal pose's signs (4,) of the Type 2
    and Type 1 measures (NaN compares unequal, as np.sign(NaN) != s)."""
    u0, u1, u2 = scaled_type1
    leg0, leg1, leg2 = type1_squared
    smallest = math.inf
    smallest = smallest if math.isnan(leg0) else min(smallest, leg0)
    smallest = smallest if math.isnan(leg1) else min(smallest, leg1)
    smallest = smallest if math.isnan(leg2) else min(smallest, leg2)
    some = not (math.isnan(leg0) & math.isnan(leg1) & math.isnan(leg2))
    flip1 = (sign(u0) != signs[1]) | (sign(u1) != signs[2]) | (sign(u2) != signs[3])
    return type2_squared, smallest if some else math.nan, sign(det) != signs[0], flip1


# ------------------------------------------------------------------ lane stages


@jit_inline
def corner_lane(c, n):
    """(phase, lane) of corner c of the block's pose n: its phase's first row and its lane."""
    if c < 4:
        return 0, c * BLOCK_POSES + n
    return PHASE_ROWS, (7 - c) * BLOCK_POSES + n


@jit_inline
def any_active(lanes, phase):
    for lane in range(LANES):
        if lanes[at(phase + L_ACTIVE, lane)] != 0.0:
            return True
    return False


@jit_inline
def lane_system(params, kinds, lanes, phase, lane_count):
    """F, A, B (:func:`._kernel_legs.system`) at the iterate of every active lane, into its
    rows (the others keep theirs). lane_count: LANES, as a value the compiler does not know (a
    loop of a known short count is unrolled, not vectorized)."""
    for lane in range(lane_count):
        d = lanes[at(phase + L_P, lane)] - lanes[at(L_P0, lane)]
        sin_p, cos_p = sincos_series(d, lanes[at(L_SP0, lane)], lanes[at(L_CP0, lane)])
        lanes[at(L_SIN, lane)] = sin_p
        lanes[at(L_COS, lane)] = cos_p
        inside = (abs(d) <= SERIES_LIMIT) | (lanes[at(phase + L_ACTIVE, lane)] == 0.0)
        series = lanes[at(phase + L_SERIES, lane)]
        lanes[at(phase + L_SERIES, lane)] = series if inside else 0.0
    for i in range(3):
        # One loop per leg model, with the kind a compile-time constant in each.
        kind = kinds[i]
        if kind == RPR0:
            lane_leg(params, RPR0, i, lanes, phase, lane_count)
        elif kind == RPR1:
            lane_leg(params, RPR1, i, lanes, phase, lane_count)
        elif kind == PRR:
            lane_leg(params, PRR, i, lanes, phase, lane_count)
        elif kind == RRR:
            lane_leg(params, RRR, i, lanes, phase, lane_count)
        else:  # unknown kind code (pack_design refuses them): NaN closure, no convergence
            lane_leg(params, -1, i, lanes, phase, lane_count)


@jit_inline
def lane_leg(params, kind, i, lanes, phase, lane_count):
    """Leg i's rows of F, A, B at the active lanes (kind a constant here: one loop per leg
    model, without a branch inside)."""
    px = params[P_PLAT + 2 * i]
    py = params[P_PLAT + 2 * i + 1]
    bx = params[P_BASE + 2 * i]
    by = params[P_BASE + 2 * i + 1]
    f_row = phase + L_F + i
    a_row = phase + L_A + 3 * i  # the leg's row of A: 3 lane rows
    b_row = phase + L_B + i
    for lane in range(lane_count):
        sin_p = lanes[at(L_SIN, lane)]
        cos_p = lanes[at(L_COS, lane)]
        lx = cos_p * px - sin_p * py
        ly = sin_p * px + cos_p * py
        dx = lanes[at(phase + L_X, lane)] + lx - bx
        dy = lanes[at(phase + L_Y, lane)] + ly - by
        f, gx, gy, fq = leg_closure(
            kind,
            params,
            i,
            dx,
            dy,
            lanes[at(phase + L_Q + i, lane)],
            lanes[at(phase + L_SQ + i, lane)],
            lanes[at(phase + L_CQ + i, lane)],
        )
        keep = lanes[at(phase + L_ACTIVE, lane)] == 0.0
        lanes[at(f_row, lane)] = lanes[at(f_row, lane)] if keep else f
        lanes[at(a_row, lane)] = lanes[at(a_row, lane)] if keep else gx
        lanes[at(a_row + 1, lane)] = lanes[at(a_row + 1, lane)] if keep else gy
        moment = lx * gy - ly * gx
        lanes[at(a_row + 2, lane)] = lanes[at(a_row + 2, lane)] if keep else moment
        lanes[at(b_row, lane)] = lanes[at(b_row, lane)] if keep else fq


@jit_inline
def lane_matrix(lanes, phase, lane):
    """A of a lane, as a tuple of 9 (row-major)."""
    a = phase + L_A
    return (
        lanes[at(a, lane)],
        lanes[at(a + 1, lane)],
        lanes[at(a + 2, lane)],
        lanes[at(a + 3, lane)],
        lanes[at(a + 4, lane)],
        lanes[at(a + 5, lane)],
        lanes[at(a + 6, lane)],
        lanes[at(a + 7, lane)],
        lanes[at(a + 8, lane)],
    )


@jit_inline
def lane_vector(lanes, row, lane):
    """The 3 values of a lane at rows row, row + 1, row + 2 (F, B), as a tuple."""
    return lanes[at(row, lane)], lanes[at(row + 1, lane)], lanes[at(row + 2, lane)]


@jit_inline
def lane_step(params, lanes, phase, lane_count):
    """One Newton step at every active lane, with the stopping rule and convergence flags of
    :func:`._kernel_legs.newton` (a step, or the bound on the next one, below 1e-15)."""
    for lane in range(lane_count):
        A = lane_matrix(lanes, phase, lane)
        f0, f1, f2 = lane_vector(lanes, phase + L_F, lane)
        step_x, step_y, step_p, inverse_norm = solve3_norm(A, f0, f1, f2)
        x = lanes[at(phase + L_X, lane)] - step_x
        y = lanes[at(phase + L_Y, lane)] - step_y
        p = lanes[at(phase + L_P, lane)] - step_p
        how = step_done(params, A, step_x, step_y, step_p, inverse_norm)
        finite = math.isfinite(x) & math.isfinite(y) & math.isfinite(p)
        stops = (how != 0) | (not finite)
        keep = lanes[at(phase + L_ACTIVE, lane)] == 0.0
        for row, value in ((L_X, x), (L_Y, y), (L_P, p)):
            lanes[at(phase + row, lane)] = lanes[at(phase + row, lane)] if keep else value
        steps = lanes[at(phase + L_STEPS, lane)]
        lanes[at(phase + L_STEPS, lane)] = steps if keep else steps + 1.0
        done = 1.0 if (how != 0) & finite else 0.0
        converged = lanes[at(phase + L_CONVERGED, lane)]
        lanes[at(phase + L_CONVERGED, lane)] = converged if keep else done
        bounded = lanes[at(phase + L_BOUNDED, lane)]
        lanes[at(phase + L_BOUNDED, lane)] = (
            bounded if keep else (1.0 if how == STEP_BOUNDED else 0.0)
        )
        lanes[at(phase + L_ACTIVE, lane)] = 0.0 if keep or stops else 1.0


@jit_inline
def lane_newton(params, kinds, lanes, phase, lane_count):
    """Newton at the lanes of one phase, from their iterates: at most LANE_ITERATIONS steps
    over the lanes, then F, A, B at the solution of the lanes stopped by the bound, then the
    residual test there (or, after a step below the tolerance, where it was computed), as in
    the numpy loop. Lanes that do not converge this way keep L_CONVERGED = 0."""
    for _ in range(LANE_ITERATIONS):
        if not any_active(lanes, phase):
            break
        lane_system(params, kinds, lanes, phase, lane_count)
        lane_step(params, lanes, phase, lane_count)
    for lane in range(lane_count):  # evaluate again where the bound stopped Newton
        again = (lanes[at(phase + L_CONVERGED, lane)] != 0.0) & (
            lanes[at(phase + L_BOUNDED, lane)] != 0.0
        )
        lanes[at(phase + L_ACTIVE, lane)] = 1.0 if again else 0.0
    lane_system(params, kinds, lanes, phase, lane_count)
    tolerance = params[P_RESTOL]
    for lane in range(lane_count):
        f0, f1, f2 = lane_vector(lanes, phase + L_F, lane)
        residual = max(abs(f0), abs(f1), abs(f2))
        ok = (
            (lanes[at(phase + L_CONVERGED, lane)] != 0.0)
            & (lanes[at(phase + L_SERIES, lane)] != 0.0)
            & (residual <= tolerance)
        )
        lanes[at(phase + L_CONVERGED, lane)] = 1.0 if ok else 0.0


@jit_inline
def lane_fallback(params, kinds, lanes, phase, joints, system_scratch):
    """The scalar Newton (:func:`._kernel_legs.newton`, with its libm trigonometry) from the
    first-order prediction, at the valid lanes of a phase that did not converge; returns its
    steps. joints: q, sin q, cos q (3,) scratch; system_scratch: F, A, B (and continuation
    work) of one solve."""
    q, sq, cq = joints
    F, A, B, _ = system_scratch
    steps = 0
    for lane in range(LANES):
        if lanes[at(L_VALID, lane)] == 0.0 or lanes[at(phase + L_CONVERGED, lane)] != 0.0:
            continue
        for k in range(3):
            q[k] = lanes[at(phase + L_Q + k, lane)]
            sq[k] = lanes[at(phase + L_SQ + k, lane)]
            cq[k] = lanes[at(phase + L_CQ + k, lane)]
        x, y, p, ok, count = newton(
            params,
            kinds,
            q,
            sq,
            cq,
            lanes[at(phase + L_SX, lane)],
            lanes[at(phase + L_SY, lane)],
            lanes[at(phase + L_SP, lane)],
            lanes[at(L_P0, lane)],
            lanes[at(L_SP0, lane)],
            lanes[at(L_CP0, lane)],
            F,
            A,
            B,
        )
        steps += count
        lanes[at(phase + L_X, lane)] = x
        lanes[at(phase + L_Y, lane)] = y
        lanes[at(phase + L_P, lane)] = p
        lanes[at(phase + L_CONVERGED, lane)] = 1.0 if ok else 0.0
        for k in range(3):
            lanes[at(phase + L_F + k, lane)] = F[k]
            lanes[at(phase + L_B + k, lane)] = B[k]
        for k in range(9):
            lanes[at(phase + L_A + k, lane)] = A[k]
    return steps


@jit_inline
def opposite_starts(lanes, lane_count):
    """Phase 1's iterates: corner 7 - c (dq -> -dq) from X_c - 2 J dq_c where corner c
    converged, since X(dq) - X(-dq) = 2 J dq + O(|dq|^3): off by O(|dq|^3) instead of O(|dq|^2)
    (3-RPR: 1.53 Newton steps per corner solve from the first-order start alone); else from
    its first-order prediction."""
    for lane in range(lane_count):
        converged = lanes[at(L_CONVERGED, lane)] != 0.0
        for axis, nominal_row in ((0, L_X0), (1, L_Y0), (2, L_P0)):
            solved = lanes[at(L_X + axis, lane)]
            predicted = lanes[at(L_SX + axis, lane)]
            reflected = solved - 2.0 * (predicted - lanes[at(nominal_row, lane)])
            own = lanes[at(PHASE_ROWS + L_SX + axis, lane)]
            lanes[at(PHASE_ROWS + L_X + axis, lane)] = reflected if converged else own
        lanes[at(PHASE_ROWS + L_ACTIVE, lane)] = lanes[at(L_VALID, lane)]
        for row in (L_BOUNDED, L_CONVERGED, L_STEPS):
            lanes[at(PHASE_ROWS + row, lane)] = 0.0
        lanes[at(PHASE_ROWS + L_SERIES, lane)] = 1.0


@jit_inline
def lane_results(params, lanes, phase, lane_count, inverse_scales):
    """Per lane of a phase, what the maxima and singularity checks of
    :func:`._kernel_corners.corner_tail` need: the assembly-mode check, the squared position
    error and the squared singularity measures with their sign flips
    (:func:`squared_summary`)."""
    scale = params[P_SCALE]
    _, inv_t1_0, inv_t1_1, inv_t1_2 = inverse_scales
    for lane in range(lane_count):
        x = lanes[at(phase + L_X, lane)]
        y = lanes[at(phase + L_Y, lane)]
        p = lanes[at(phase + L_P, lane)]
        x0, y0, p0 = lanes[at(L_X0, lane)], lanes[at(L_Y0, lane)], lanes[at(L_P0, lane)]
        near = near_prediction(
            scale,
            x,
            y,
            p,
            lanes[at(phase + L_SX, lane)],
            lanes[at(phase + L_SY, lane)],
            lanes[at(phase + L_SP, lane)],
            x0,
            y0,
            p0,
        )
        ok = near & (lanes[at(phase + L_CONVERGED, lane)] != 0.0)
        lanes[at(phase + L_OK, lane)] = 1.0 if ok else 0.0
        lanes[at(phase + L_POSITION, lane)] = (x - x0) * (x - x0) + (y - y0) * (y - y0)
        usable, det, type2_squared, scaled_type1, type1_squared = squared_measures(
            lane_matrix(lanes, phase, lane),
            lane_vector(lanes, phase + L_B, lane),
            inv_t1_0,
            inv_t1_1,
            inv_t1_2,
        )
        signs = (
            lanes[at(L_SIGNS, lane)],
            lanes[at(L_SIGNS + 1, lane)],
            lanes[at(L_SIGNS + 2, lane)],
            lanes[at(L_SIGNS + 3, lane)],
        )
        type2, type1, flip2, flip1 = squared_summary(
            det, type2_squared, scaled_type1, type1_squared, signs
        )
        lanes[at(phase + L_USABLE, lane)] = 1.0 if usable else 0.0
        lanes[at(phase + L_TYPE2, lane)] = type2
        lanes[at(phase + L_TYPE1, lane)] = type1
        lanes[at(phase + L_TYPE2_FLIP, lane)] = 1.0 if flip2 else 0.0
        lanes[at(phase + L_TYPE1_FLIP, lane)] = 1.0 if flip1 else 0.0


@jit_inline
def lane_starts(params, lanes, nominal, unit, poses_in_block):
    """The lanes of the block's poses from their ``nominal`` rows
    (:func:`._kernel_corners.corner_prelude`): the pose's shared rows, each corner's joints
    q0 + dq (with their sines and cosines) and first-order prediction X0 + J dq, and phase 0's
    iterates (the predictions). unit: (8, 3) the corners' signs of dq / eps.
    poses_in_block: BLOCK_POSES, as a value the compiler does not fold."""
    for phase in (0, PHASE_ROWS):
        for j in range(4):
            c = j if phase == 0 else 7 - j
            d0 = unit[c, 0] * params[P_EPS]
            d1 = unit[c, 1] * params[P_EPS + 1]
            d2 = unit[c, 2] * params[P_EPS + 2]
            # Rows of sin, cos of q0 - eps (unit -1) or q0 + eps (unit +1), per joint.
            trig_rows = (
                N_TRIG + (2 if unit[c, 0] > 0.0 else 0),
                N_TRIG + 4 + (2 if unit[c, 1] > 0.0 else 0),
                N_TRIG + 8 + (2 if unit[c, 2] > 0.0 else 0),
            )
            first = j * BLOCK_POSES
            for n in range(poses_in_block):
                lane = first + n
                for k, d in ((0, d0), (1, d1), (2, d2)):
                    lanes[at(phase + L_Q + k, lane)] = nominal[N_Q0 + k, n] + d
                    lanes[at(phase + L_SQ + k, lane)] = nominal[trig_rows[k], n]
                    lanes[at(phase + L_CQ + k, lane)] = nominal[trig_rows[k] + 1, n]
                for axis, origin in ((0, L_X0), (1, L_Y0), (2, L_P0)):
                    jacobian_row = N_J0 + 3 * axis
                    predicted = nominal[N_SHARED + origin - L_X0, n] + (
                        nominal[jacobian_row, n] * d0
                        + nominal[jacobian_row + 1, n] * d1
                        + nominal[jacobian_row + 2, n] * d2
                    )
                    lanes[at(phase + L_SX + axis, lane)] = predicted
            if phase == 0:
                for n in range(poses_in_block):
                    lane = first + n
                    for row in range(N_SHARED_ROWS):
                        lanes[at(L_X0 + row, lane)] = nominal[N_SHARED + row, n]
                    for axis in range(3):
                        lanes[at(L_X + axis, lane)] = lanes[at(L_SX + axis, lane)]
                    lanes[at(L_ACTIVE, lane)] = lanes[at(L_VALID, lane)]
                    lanes[at(L_SERIES, lane)] = 1.0
                    lanes[at(L_BOUNDED, lane)] = 0.0
                    lanes[at(L_CONVERGED, lane)] = 0.0
                    lanes[at(L_STEPS, lane)] = 0.0

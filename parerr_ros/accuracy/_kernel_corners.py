"""Compiled kernel, part 3: the ``corners`` method alone, without what it does not need.

:func:`corner_poses` fills the same output columns as :func:`._kernel_analysis.analyse_poses`
with method ``corners``, from the same stages (inverse kinematics and joint limits, Newton at
the 8 corners, the singularity and convergence checks), but keeps nothing per corner beyond
the running maxima: no stored corner poses, A and B matrices, wrench lines or corner
Jacobians, and no section III conditions (they only choose between corners and edges; their
columns stay 0 / NaN, as in the numpy backend).

It works on blocks of BLOCK_POSES poses: :func:`corner_prelude` per pose (scalar), then the
corner solves of the whole block as lanes (see "lanes" below: loops the compiler vectorizes),
then :func:`corner_tail` per pose. Newton starts from X0 + J dq at corners 0-3 and from the
opposite corner's solution at corners 4-7; the singularity measures are taken squared. Its
answers equal the analysis kernel's to Newton's tolerance (1e-15), not to the bit, and do not
depend on how poses are split into blocks or calls. Scratch is allocated once per call by
:func:`corner_poses`; :func:`corner_block`, into which the rest is inlined, runs without
reference counting.
"""

from __future__ import annotations

import math

import numpy as np

from . import _kernel_analysis
from ._kernel_analysis import (
    F_MAXORI,
    F_MAXPOS,
    F_MINT2,
    F_ORIDQ,
    F_POSDQ,
    I_ORIMETHOD,
    I_POSMETHOD,
    U_CORNERS,
    check_stage,
    drop_stale_cache,
    input_stage,
    nominal_stage,
)
from ._kernel_legs import (
    P_BASE,
    P_EPS,
    P_MODE,
    P_PLAT,
    P_RESTOL,
    P_SCALE,
    P_T1SCALE,
    PRR,
    RPR0,
    RPR1,
    RRR,
    SERIES_LIMIT,
    STEP_BOUNDED,
    continuation,
    continuation_work,
    forward_jacobian,
    inverse_norm3,
    jit,
    jit_inline,
    jit_plain,
    leg_closure,
    matrix,
    newton,
    orientation_error,
    pose_distance,
    sign,
    sincos_near,
    sincos_series,
    step_done,
    system,
)

drop_stale_cache(__file__, _kernel_analysis.__file__)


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
def leg_direction(prm, i, x0, y0, sin_p, cos_p):
    """(sin q0, cos q0) of an RPR leg with actuated revolute from its geometry: q0 is the
    direction of the line from the base joint to the attachment point (reversed in working
    mode -1), so no libm sine and cosine of q0 are needed."""
    px, py = prm[P_PLAT + 2 * i], prm[P_PLAT + 2 * i + 1]
    dx = x0 + (cos_p * px - sin_p * py) - prm[P_BASE + 2 * i]
    dy = y0 + (sin_p * px + cos_p * py) - prm[P_BASE + 2 * i + 1]
    inverse = prm[P_MODE + i] / math.sqrt(dx * dx + dy * dy)
    return dy * inverse, dx * inverse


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


@jit_inline
def squared_measures(A, B, inv_t1_0, inv_t1_1, inv_t1_2):
    """The corner measures of :func:`measures` without square roots, with one division.

    Returns (usable, det A, (Type 2 / inv_scale)^2, the Type 1 measures of legs 1-3 times
    |g_i| (same signs), their squares). Their minima are those of :func:`measures` squared
    (equal to rounding), and the signs are those of det A and of B_i. usable is False when
    |g_0|^2 |g_1|^2 |g_2|^2 is not a positive finite number: :func:`measures` then."""
    a, b, c, d, e, f, g, h, k = A
    n0, n1, n2 = a * a + b * b, d * d + e * e, g * g + h * h
    product = n0 * n1 * n2
    if not (0.0 < product < math.inf):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    inverse = 1.0 / product
    det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    u0 = B[0] * inv_t1_0
    u1 = B[1] * inv_t1_1
    u2 = B[2] * inv_t1_2
    return (
        True,
        det,
        det * det * inverse,
        u0,
        u1,
        u2,
        u0 * u0 * (n1 * n2 * inverse),
        u1 * u1 * (n0 * n2 * inverse),
        u2 * u2 * (n0 * n1 * inverse),
    )


@jit_inline
def squared_summary(det, t2_squared, u0, u1, u2, s0, s1, s2, signs):
    """One corner's part of the minima and sign checks, from :func:`squared_measures`:
    (squared Type 2 measure, smallest squared Type 1 measure of the legs (NaN: all NaN),
    Type 2 sign flip, Type 1 sign flip) against the nominal pose's signs (4,) of the Type 2
    and Type 1 measures (NaN compares unequal, as np.sign(NaN) != s)."""
    smallest = math.inf
    smallest = smallest if math.isnan(s0) else min(smallest, s0)
    smallest = smallest if math.isnan(s1) else min(smallest, s1)
    smallest = smallest if math.isnan(s2) else min(smallest, s2)
    some = not (math.isnan(s0) & math.isnan(s1) & math.isnan(s2))
    flip1 = (sign(u0) != signs[1]) | (sign(u1) != signs[2]) | (sign(u2) != signs[3])
    return t2_squared, smallest if some else math.nan, sign(det) != signs[0], flip1


# ------------------------------------------------------------------ lanes
# The Newton solves of a block of BLOCK_POSES poses run as lanes: phase 0 solves corners 0-3
# (lane j * BLOCK_POSES + n is corner j of pose n), phase 1 corners 7-4 (lane j: corner 7 - j,
# the opposite of phase 0's lane j, whose solution gives its start). Each stage is a loop over
# the lanes without branches that depend on them, which the compiler vectorizes (4 lanes per
# AVX2 instruction); lanes that are done keep their values (selects, not branches), so that a
# pose's results do not depend on the other poses of its block.

#: Poses per block (4 BLOCK_POSES lanes per phase; a multiple of 8 keeps every lane in the
#: vectorized loop body).
BLOCK_POSES = 16
LANES = 4 * BLOCK_POSES
#: Newton iterations run over the lanes per phase; a lane still moving after them is solved
#: again by the scalar Newton, as a corner that does not converge.
LANE_ITERATIONS = 4

# Rows of the lane array (each LANES long). Per phase, at phase * PHASE_ROWS:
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
def corner_lane(c, n):
    """(phase row offset, lane) of corner c of the block's pose n."""
    if c < 4:
        return 0, c * BLOCK_POSES + n
    return PHASE_ROWS, (7 - c) * BLOCK_POSES + n


@jit_inline
def any_active(W, base):
    for lane in range(LANES):
        if W[(base + L_ACTIVE) * LANES + lane] != 0.0:
            return True
    return False


@jit_inline
def lane_system(prm, kinds, W, base, lanes):
    """F, A, B (:func:`._kernel_legs.system`) at the iterate of every active lane, into its
    rows (the others keep theirs). lanes: LANES, as a value the compiler does not know (a
    loop of a known short count is unrolled, not vectorized)."""
    active_row = (base + L_ACTIVE) * LANES
    for lane in range(lanes):
        d = W[(base + L_P) * LANES + lane] - W[L_P0 * LANES + lane]
        sin_p, cos_p = sincos_series(d, W[L_SP0 * LANES + lane], W[L_CP0 * LANES + lane])
        W[L_SIN * LANES + lane] = sin_p
        W[L_COS * LANES + lane] = cos_p
        inside = (abs(d) <= SERIES_LIMIT) | (W[active_row + lane] == 0.0)
        series = (base + L_SERIES) * LANES + lane
        W[series] = W[series] if inside else 0.0
    for i in range(3):
        kind = kinds[i]
        if kind == RPR0:
            lane_leg(prm, RPR0, i, W, base, lanes)
        elif kind == RPR1:
            lane_leg(prm, RPR1, i, W, base, lanes)
        elif kind == PRR:
            lane_leg(prm, PRR, i, W, base, lanes)
        else:
            lane_leg(prm, RRR, i, W, base, lanes)


@jit_inline
def lane_leg(prm, kind, i, W, base, lanes):
    """Leg i's rows of F, A, B at the active lanes (kind a constant here: one loop per leg
    model, without a branch inside)."""
    px = prm[P_PLAT + 2 * i]
    py = prm[P_PLAT + 2 * i + 1]
    bx = prm[P_BASE + 2 * i]
    by = prm[P_BASE + 2 * i + 1]
    active_row = (base + L_ACTIVE) * LANES
    f_row = (base + L_F + i) * LANES
    a_row = (base + L_A + 3 * i) * LANES
    b_row = (base + L_B + i) * LANES
    for lane in range(lanes):
        sin_p = W[L_SIN * LANES + lane]
        cos_p = W[L_COS * LANES + lane]
        lx = cos_p * px - sin_p * py
        ly = sin_p * px + cos_p * py
        dx = W[(base + L_X) * LANES + lane] + lx - bx
        dy = W[(base + L_Y) * LANES + lane] + ly - by
        f, gx, gy, fq = leg_closure(
            kind,
            prm,
            i,
            dx,
            dy,
            W[(base + L_Q + i) * LANES + lane],
            W[(base + L_SQ + i) * LANES + lane],
            W[(base + L_CQ + i) * LANES + lane],
        )
        keep = W[active_row + lane] == 0.0
        W[f_row + lane] = W[f_row + lane] if keep else f
        W[a_row + lane] = W[a_row + lane] if keep else gx
        W[a_row + LANES + lane] = W[a_row + LANES + lane] if keep else gy
        moment = lx * gy - ly * gx
        W[a_row + 2 * LANES + lane] = W[a_row + 2 * LANES + lane] if keep else moment
        W[b_row + lane] = W[b_row + lane] if keep else fq


@jit_inline
def lane_matrix(W, base, lane):
    """A of a lane, as a tuple of 9 (row-major)."""
    o = (base + L_A) * LANES + lane
    return (
        W[o],
        W[o + LANES],
        W[o + 2 * LANES],
        W[o + 3 * LANES],
        W[o + 4 * LANES],
        W[o + 5 * LANES],
        W[o + 6 * LANES],
        W[o + 7 * LANES],
        W[o + 8 * LANES],
    )


@jit_inline
def lane_step(prm, W, base, lanes):
    """One Newton step at every active lane, with the stopping rule and convergence flags of
    :func:`._kernel_legs.newton` (a step, or the bound on the next one, below 1e-15)."""
    for lane in range(lanes):
        A = lane_matrix(W, base, lane)
        f = (base + L_F) * LANES + lane
        s0, s1, s2, inverse_norm = solve3_norm(A, W[f], W[f + LANES], W[f + 2 * LANES])
        x = W[(base + L_X) * LANES + lane] - s0
        y = W[(base + L_Y) * LANES + lane] - s1
        p = W[(base + L_P) * LANES + lane] - s2
        how = step_done(prm, A, s0, s1, s2, inverse_norm)
        finite = math.isfinite(x) & math.isfinite(y) & math.isfinite(p)
        stops = (how != 0) | (not finite)
        active = (base + L_ACTIVE) * LANES + lane
        keep = W[active] == 0.0
        for row, value in ((L_X, x), (L_Y, y), (L_P, p)):
            W[(base + row) * LANES + lane] = W[(base + row) * LANES + lane] if keep else value
        steps = (base + L_STEPS) * LANES + lane
        W[steps] = W[steps] if keep else W[steps] + 1.0
        converged = (base + L_CONVERGED) * LANES + lane
        done = 1.0 if (how != 0) & finite else 0.0
        W[converged] = W[converged] if keep else done
        bounded = (base + L_BOUNDED) * LANES + lane
        W[bounded] = W[bounded] if keep else (1.0 if how == STEP_BOUNDED else 0.0)
        W[active] = 0.0 if keep or stops else 1.0


@jit_inline
def lane_newton(prm, kinds, W, base, lanes):
    """Newton at the lanes of one phase, from their iterates: at most LANE_ITERATIONS steps
    over the lanes, then F, A, B at the solution of the lanes stopped by the bound, then the
    residual test there (or, after a step below the tolerance, where it was computed), as in
    the numpy loop. Lanes that do not converge this way keep L_CONVERGED = 0."""
    for _ in range(LANE_ITERATIONS):
        if not any_active(W, base):
            break
        lane_system(prm, kinds, W, base, lanes)
        lane_step(prm, W, base, lanes)
    for lane in range(lanes):  # evaluate again where the bound stopped Newton
        again = (W[(base + L_CONVERGED) * LANES + lane] != 0.0) & (
            W[(base + L_BOUNDED) * LANES + lane] != 0.0
        )
        W[(base + L_ACTIVE) * LANES + lane] = 1.0 if again else 0.0
    lane_system(prm, kinds, W, base, lanes)
    tol = prm[P_RESTOL]
    for lane in range(lanes):
        f = (base + L_F) * LANES + lane
        residual = max(abs(W[f]), abs(W[f + LANES]), abs(W[f + 2 * LANES]))
        ok = (
            (W[(base + L_CONVERGED) * LANES + lane] != 0.0)
            & (W[(base + L_SERIES) * LANES + lane] != 0.0)
            & (residual <= tol)
        )
        W[(base + L_CONVERGED) * LANES + lane] = 1.0 if ok else 0.0


@jit_inline
def lane_fallback(prm, kinds, W, base, joints, fallback):
    """The scalar Newton (:func:`._kernel_legs.newton`, with its libm trigonometry) from the
    first-order prediction, at the valid lanes of a phase that did not converge; returns its
    steps. joints: q, sin q, cos q (3,) scratch; fallback: F, A, B (and continuation work)."""
    q, sq, cq = joints
    fF, fA, fB, _ = fallback
    steps = 0
    for lane in range(LANES):
        if W[L_VALID * LANES + lane] == 0.0 or W[(base + L_CONVERGED) * LANES + lane] != 0.0:
            continue
        for k in range(3):
            q[k] = W[(base + L_Q + k) * LANES + lane]
            sq[k] = W[(base + L_SQ + k) * LANES + lane]
            cq[k] = W[(base + L_CQ + k) * LANES + lane]
        x, y, p, ok, count = newton(
            prm,
            kinds,
            q,
            sq,
            cq,
            W[(base + L_SX) * LANES + lane],
            W[(base + L_SY) * LANES + lane],
            W[(base + L_SP) * LANES + lane],
            W[L_P0 * LANES + lane],
            W[L_SP0 * LANES + lane],
            W[L_CP0 * LANES + lane],
            fF,
            fA,
            fB,
        )
        steps += count
        W[(base + L_X) * LANES + lane] = x
        W[(base + L_Y) * LANES + lane] = y
        W[(base + L_P) * LANES + lane] = p
        W[(base + L_CONVERGED) * LANES + lane] = 1.0 if ok else 0.0
        for k in range(3):
            W[(base + L_F + k) * LANES + lane] = fF[k]
            W[(base + L_B + k) * LANES + lane] = fB[k]
        for k in range(9):
            W[(base + L_A + k) * LANES + lane] = fA[k]
    return steps


@jit_inline
def opposite_starts(W, lanes):
    """Phase 1's iterates: corner 7 - c (dq -> -dq) from X_c - 2 J dq_c where corner c
    converged, since X(dq) - X(-dq) = 2 J dq + O(|dq|^3): off by O(|dq|^3) instead of O(|dq|^2)
    (3-RPR: 1.53 Newton steps per corner solve from the first-order start alone); else from
    its first-order prediction."""
    for lane in range(lanes):
        converged = W[L_CONVERGED * LANES + lane] != 0.0
        for row, nominal in ((L_SX, L_X0), (L_SY, L_Y0), (L_SP, L_P0)):
            solved = W[(L_X + row) * LANES + lane]  # L_X + row: the iterate row of that axis
            reflected = solved - 2.0 * (W[row * LANES + lane] - W[nominal * LANES + lane])
            own = W[(PHASE_ROWS + row) * LANES + lane]
            W[(PHASE_ROWS + L_X + row) * LANES + lane] = reflected if converged else own
        W[(PHASE_ROWS + L_ACTIVE) * LANES + lane] = W[L_VALID * LANES + lane]
        for row in (L_BOUNDED, L_CONVERGED, L_STEPS):
            W[(PHASE_ROWS + row) * LANES + lane] = 0.0
        W[(PHASE_ROWS + L_SERIES) * LANES + lane] = 1.0


@jit_inline
def lane_results(prm, W, base, lanes, inverse_scales):
    """Per lane of a phase, what the maxima and singularity checks of :func:`corner_tail`
    need: the assembly-mode check, the squared position error and the squared singularity
    measures with their sign flips (:func:`squared_summary`)."""
    scale = prm[P_SCALE]
    _, inv_t1_0, inv_t1_1, inv_t1_2 = inverse_scales
    for lane in range(lanes):
        x = W[(base + L_X) * LANES + lane]
        y = W[(base + L_Y) * LANES + lane]
        p = W[(base + L_P) * LANES + lane]
        x0, y0, p0 = W[L_X0 * LANES + lane], W[L_Y0 * LANES + lane], W[L_P0 * LANES + lane]
        near = near_prediction(
            scale,
            x,
            y,
            p,
            W[(base + L_SX) * LANES + lane],
            W[(base + L_SY) * LANES + lane],
            W[(base + L_SP) * LANES + lane],
            x0,
            y0,
            p0,
        )
        ok = near & (W[(base + L_CONVERGED) * LANES + lane] != 0.0)
        W[(base + L_OK) * LANES + lane] = 1.0 if ok else 0.0
        W[(base + L_POSITION) * LANES + lane] = (x - x0) * (x - x0) + (y - y0) * (y - y0)
        b = (base + L_B) * LANES + lane
        usable, det, t2_squared, u0, u1, u2, s0, s1, s2 = squared_measures(
            lane_matrix(W, base, lane),
            (W[b], W[b + LANES], W[b + 2 * LANES]),
            inv_t1_0,
            inv_t1_1,
            inv_t1_2,
        )
        signs = L_SIGNS * LANES + lane
        type2, type1, flip2, flip1 = squared_summary(
            det,
            t2_squared,
            u0,
            u1,
            u2,
            s0,
            s1,
            s2,
            (W[signs], W[signs + LANES], W[signs + 2 * LANES], W[signs + 3 * LANES]),
        )
        W[(base + L_USABLE) * LANES + lane] = 1.0 if usable else 0.0
        W[(base + L_TYPE2) * LANES + lane] = type2
        W[(base + L_TYPE1) * LANES + lane] = type1
        W[(base + L_TYPE2_FLIP) * LANES + lane] = 1.0 if flip2 else 0.0
        W[(base + L_TYPE1_FLIP) * LANES + lane] = 1.0 if flip1 else 0.0


# ------------------------------------------------------------------ the kernel


@jit
def corner_poses(prm, kinds, poses, fout, iout, stats):
    """The 8-corner method at poses (N, 3): fills fout (N, N_FLOAT_OUT) and iout (N,
    N_INT_OUT, uint8) as ``analyse_poses`` does for ``corners``. stats: int64 (4,), [0] and
    [1] incremented by the Newton steps and solves. Allocates the scratch for
    :func:`corner_block`, which does the work."""
    nominal_system = (np.empty(3), np.empty(9), np.empty(3), np.empty(9))  # F, A, B, J0
    joints = (np.empty(3), np.empty(3), np.empty(3), np.empty(3))  # q0, sin q0, cos q0, dq
    fallback = (np.empty(3), np.empty(9), np.empty(3), continuation_work())  # F, A, B, work
    lane_joints = (np.empty(3), np.empty(3), np.empty(3))  # q, sin q, cos q
    lanes = np.zeros(LANE_ROWS * LANES)  # zeros: no stale denormals in unused lanes
    nominal = np.zeros((N_ROWS, BLOCK_POSES))  # per pose of the block (corner_prelude)
    unit = np.empty((8, 3))
    scratch = (nominal_system, joints, fallback, lane_joints, lanes, nominal, unit)
    corner_block(prm, kinds, poses, fout, iout, stats, scratch)


@jit_plain
def corner_block(prm, kinds, poses, fout, iout, stats, scratch):
    """:func:`corner_poses` on its scratch, block by block, without reference counting (no
    array is allocated here or in what it calls)."""
    unit = scratch[-1]
    for c in range(8):
        for k in range(3):
            unit[c, k] = 1.0 if (c >> (2 - k)) & 1 else -1.0
    trig_q = False  # only RPR (actuated revolute) and RRR legs use sin q, cos q
    for i in range(3):
        if kinds[i] == RPR0 or kinds[i] == RRR:
            trig_q = True
    inverse_scales = (
        1.0 / prm[P_SCALE],
        1.0 / prm[P_T1SCALE],
        1.0 / prm[P_T1SCALE + 1],
        1.0 / prm[P_T1SCALE + 2],
    )
    W, nominal = scratch[4], scratch[5]
    # Values the compiler cannot fold (the scratch's sizes): loops over them then vectorize.
    lanes = W.shape[0] // LANE_ROWS
    poses_in_block = nominal.shape[1]
    steps_total = 0
    solves_total = 0
    for first in range(0, poses.shape[0], BLOCK_POSES):
        count = min(BLOCK_POSES, poses.shape[0] - first)
        for n in range(BLOCK_POSES):
            valid = n < count and corner_prelude(
                prm, kinds, poses, fout, iout, first + n, n, trig_q, inverse_scales, scratch
            )
            if not valid:
                nominal[N_SHARED + L_VALID - L_X0, n] = 0.0
        lane_starts(prm, W, nominal, unit, poses_in_block)
        lane_newton(prm, kinds, W, 0, lanes)
        steps_total += lane_fallback(prm, kinds, W, 0, scratch[3], scratch[2])
        opposite_starts(W, lanes)
        lane_newton(prm, kinds, W, PHASE_ROWS, lanes)
        steps_total += lane_fallback(prm, kinds, W, PHASE_ROWS, scratch[3], scratch[2])
        lane_results(prm, W, 0, lanes, inverse_scales)
        lane_results(prm, W, PHASE_ROWS, lanes, inverse_scales)
        for lane in range(LANES):
            if W[L_VALID * LANES + lane] != 0.0:
                steps_total += int(W[L_STEPS * LANES + lane])
                steps_total += int(W[(PHASE_ROWS + L_STEPS) * LANES + lane])
        for n in range(count):
            if W[L_VALID * LANES + n] != 0.0:
                steps_total += corner_tail(
                    prm, kinds, fout[first + n], iout[first + n], n, inverse_scales, scratch
                )
                solves_total += 8
    stats[0] += steps_total
    stats[1] += solves_total


@jit_inline
def corner_prelude(prm, kinds, poses, fout, iout, index, n, trig_q, inverse_scales, scratch):
    """Pose ``index`` as the block's pose n, up to its corner solves: its output rows reset,
    the inverse kinematics and joint limits (False, status set, when it cannot be analysed),
    and what :func:`lane_starts` and :func:`corner_tail` need in its column of ``nominal``:
    q0 and its sines and cosines, the nominal measures, J0, the sines and cosines of q0 -+
    eps, and the lanes' shared rows."""
    nominal_system, joints, _, _, _, nominal, _ = scratch
    F, A, B, J0 = nominal_system
    q0, sq0, cq0, _ = joints
    fo, io = fout[index], iout[index]
    x0, y0, p0 = poses[index, 0], poses[index, 1], poses[index, 2]
    if not input_stage(x0, y0, p0, fo, io):
        return False
    cos_p = math.cos(p0)
    sin_p = math.sin(p0)
    if not nominal_stage(prm, kinds, x0, y0, sin_p, cos_p, q0, fo, io):
        return False
    inv_scale, inv_t1_0, inv_t1_1, inv_t1_2 = inverse_scales
    for i in range(3):
        if kinds[i] == RPR0:
            sq0[i], cq0[i] = leg_direction(prm, i, x0, y0, sin_p, cos_p)
        else:
            sq0[i] = math.sin(q0[i]) if trig_q else 0.0
            cq0[i] = math.cos(q0[i]) if trig_q else 0.0
    system(prm, kinds, x0, y0, sin_p, cos_p, q0, sq0, cq0, F, A, B, 0)
    forward_jacobian(A, B, J0)
    t2n, t1n_0, t1n_1, t1n_2 = measures(
        matrix(A, 0), (B[0], B[1], B[2]), inv_scale, inv_t1_0, inv_t1_1, inv_t1_2
    )
    for k in range(3):
        nominal[N_Q0 + k, n], nominal[N_SQ0 + k, n], nominal[N_CQ0 + k, n] = q0[k], sq0[k], cq0[k]
    nominal[N_TYPE2, n] = t2n
    nominal[N_TYPE1, n], nominal[N_TYPE1 + 1, n], nominal[N_TYPE1 + 2, n] = t1n_0, t1n_1, t1n_2
    for k in range(9):
        nominal[N_J0 + k, n] = J0[k]
    for k in range(3):  # each joint takes two values over the corners, q0 - eps and q0 + eps
        for side in range(2):
            value = q0[k] + (2.0 * side - 1.0) * prm[P_EPS + k]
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
        (L_SIGNS, sign(t2n)),
        (L_SIGNS + 1, sign(t1n_0)),
        (L_SIGNS + 2, sign(t1n_1)),
        (L_SIGNS + 3, sign(t1n_2)),
    ):
        nominal[N_SHARED + row - L_X0, n] = value
    return True


@jit_inline
def lane_starts(prm, W, nominal, unit, poses_in_block):
    """The lanes of the block's poses from their ``nominal`` rows (:func:`corner_prelude`):
    the pose's shared rows, each corner's joints q0 + dq (with their sines and cosines) and
    first-order prediction X0 + J dq, and phase 0's iterates (the predictions).
    poses_in_block: BLOCK_POSES, as a value the compiler does not fold."""
    for base in (0, PHASE_ROWS):
        for j in range(4):
            c = j if base == 0 else 7 - j
            d0 = unit[c, 0] * prm[P_EPS]
            d1 = unit[c, 1] * prm[P_EPS + 1]
            d2 = unit[c, 2] * prm[P_EPS + 2]
            # Rows of sin, cos of q0 - eps (unit -1) or q0 + eps (unit +1), per joint.
            sides = (
                N_TRIG + (2 if unit[c, 0] > 0.0 else 0),
                N_TRIG + 4 + (2 if unit[c, 1] > 0.0 else 0),
                N_TRIG + 8 + (2 if unit[c, 2] > 0.0 else 0),
            )
            first = j * BLOCK_POSES
            for n in range(poses_in_block):
                lane = first + n
                for k, d in ((0, d0), (1, d1), (2, d2)):
                    W[(base + L_Q + k) * LANES + lane] = nominal[N_Q0 + k, n] + d
                    W[(base + L_SQ + k) * LANES + lane] = nominal[sides[k], n]
                    W[(base + L_CQ + k) * LANES + lane] = nominal[sides[k] + 1, n]
                for axis, origin in ((0, L_X0), (1, L_Y0), (2, L_P0)):
                    J = N_J0 + 3 * axis
                    predicted = nominal[N_SHARED + origin - L_X0, n] + (
                        nominal[J, n] * d0 + nominal[J + 1, n] * d1 + nominal[J + 2, n] * d2
                    )
                    W[(base + L_SX + axis) * LANES + lane] = predicted
            if base == 0:
                for n in range(poses_in_block):
                    lane = first + n
                    for row in range(N_SHARED_ROWS):
                        W[(L_X0 + row) * LANES + lane] = nominal[N_SHARED + row, n]
                    for axis in range(3):
                        W[(L_X + axis) * LANES + lane] = W[(L_SX + axis) * LANES + lane]
                    W[L_ACTIVE * LANES + lane] = W[L_VALID * LANES + lane]
                    W[L_SERIES * LANES + lane] = 1.0
                    W[L_BOUNDED * LANES + lane] = 0.0
                    W[L_CONVERGED * LANES + lane] = 0.0
                    W[L_STEPS * LANES + lane] = 0.0


@jit_inline
def corner_tail(prm, kinds, fo, io, n, inverse_scales, scratch):
    """The block's pose n after its corner solves, into its output rows fo, io: the
    assembly-mode check (the path from the nominal pose where it fails), the singularity
    checks and the maxima over the 8 corners; returns the continuation's Newton steps."""
    _, joints, fallback, _, W, nominal, unit = scratch
    q0, sq0, cq0, dq = joints
    x0, y0, p0 = W[L_X0 * LANES + n], W[L_Y0 * LANES + n], W[L_P0 * LANES + n]
    sin_p, cos_p = W[L_SP0 * LANES + n], W[L_CP0 * LANES + n]
    t2n = nominal[N_TYPE2, n]
    t1n_0, t1n_1, t1n_2 = nominal[N_TYPE1, n], nominal[N_TYPE1 + 1, n], nominal[N_TYPE1 + 2, n]
    inv_scale, inv_t1_0, inv_t1_1, inv_t1_2 = inverse_scales
    signs = (sign(t2n), sign(t1n_0), sign(t1n_1), sign(t1n_2))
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
        base, lane = corner_lane(c, n)
        if W[(base + L_OK) * LANES + lane] != 0.0:
            position = W[(base + L_POSITION) * LANES + lane]
            dp = W[(base + L_P) * LANES + lane] - p0
            usable = W[(base + L_USABLE) * LANES + lane] != 0.0
            t2_squared = W[(base + L_TYPE2) * LANES + lane]
            t1_squared = W[(base + L_TYPE1) * LANES + lane]
            flip2 = W[(base + L_TYPE2_FLIP) * LANES + lane] != 0.0
            flip1 = W[(base + L_TYPE1_FLIP) * LANES + lane] != 0.0
            b = (base + L_B) * LANES + lane
            A = lane_matrix(W, base, lane)
            B = (W[b], W[b + LANES], W[b + 2 * LANES])
        else:  # large joint errors, or no convergence: follow the path from the nominal pose
            for k in range(3):
                q0[k], sq0[k], cq0[k] = (
                    nominal[N_Q0 + k, n],
                    nominal[N_SQ0 + k, n],
                    nominal[N_CQ0 + k, n],
                )
                dq[k] = unit[c, k] * prm[P_EPS + k]
            path_start = (x0, y0, p0, sin_p, cos_p)
            x, y, p, ok, count = continuation(prm, kinds, q0, sq0, cq0, dq, path_start, *fallback)
            steps += count
            all_ok = all_ok and ok
            A = matrix(fallback[1], 0)
            B = (fallback[2][0], fallback[2][1], fallback[2][2])
            position = (x - x0) * (x - x0) + (y - y0) * (y - y0)
            dp = p - p0
            usable, det, t2, u0, u1, u2, s0, s1, s2 = squared_measures(
                A, B, inv_t1_0, inv_t1_1, inv_t1_2
            )
            t2_squared, t1_squared, flip2, flip1 = squared_summary(
                det, t2, u0, u1, u2, s0, s1, s2, signs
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
    min_type2 = math.nan if math.isnan(t2n) or not any_t2 else min(abs(t2n), min_t2)
    nominal_t1 = math.nan
    if not (math.isnan(t1n_0) or math.isnan(t1n_1) or math.isnan(t1n_2)):
        nominal_t1 = min(abs(t1n_0), abs(t1n_1), abs(t1n_2))
    min_type1 = math.nan if math.isnan(nominal_t1) or not any_t1 else min(nominal_t1, min_t1)
    fo[F_MINT2] = min_type2
    if not check_stage(prm, min_type2, min_type1, type2_flip, type1_flip, all_ok, fo, io):
        return steps
    for k in range(3):
        fo[F_POSDQ + k] = unit[best_pos_at, k] * prm[P_EPS + k]
        fo[F_ORIDQ + k] = unit[best_ori_at, k] * prm[P_EPS + k]
    io[I_POSMETHOD] = U_CORNERS
    io[I_ORIMETHOD] = U_CORNERS
    fo[F_MAXPOS] = math.sqrt(best_pos)
    fo[F_MAXORI] = best_ori
    return steps

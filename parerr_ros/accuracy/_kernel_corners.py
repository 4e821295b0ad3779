"""Compiled kernel, part 3: the ``corners`` method alone, without what it does not need.

:func:`corner_poses` fills the same output columns as :func:`._kernel_analysis.analyse_poses`
with method ``corners``, from the same stages (inverse kinematics and joint limits, Newton at
the 8 corners, the singularity and convergence checks), but keeps nothing per corner beyond
the running maxima: no stored corner poses, A and B matrices, wrench lines or corner
Jacobians, and no section III conditions (they only choose between corners and edges; their
columns stay 0 / NaN, as in the numpy backend). Newton starts from X0 + J dq at corners 0-3
and from the opposite corner's solution at corners 4-7; the singularity measures are taken
squared. Its answers equal the analysis kernel's to Newton's tolerance (1e-15), not to the
bit. Scratch is allocated once per block by :func:`corner_poses`, and the per-pose work is
inlined into the loop of :func:`corner_block`, which runs without reference counting.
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
    N_FLOAT_OUT,
    N_INT_OUT,
    U_CORNERS,
    check_stage,
    drop_stale_cache,
    input_stage,
    nominal_stage,
)
from ._kernel_legs import (
    NEWTON_MAX_ITERATIONS,
    P_BASE,
    P_EPS,
    P_MODE,
    P_PLAT,
    P_RESTOL,
    P_SCALE,
    P_T1SCALE,
    RPR0,
    RRR,
    STEP_BOUNDED,
    continuation,
    continuation_work,
    finite3,
    forward_jacobian,
    inverse_norm3,
    jit,
    jit_inline,
    jit_plain,
    newton,
    orientation_error,
    pose_distance,
    sign,
    sincos_near,
    step_done,
    system,
)

drop_stale_cache(__file__, _kernel_analysis.__file__)


@jit_inline
def solve3_norm(A, row, r0, r1, r2):
    """A^-1 r by the adjugate, with one division (1 / det A) instead of three; also returns
    ||A^-1||_inf (:func:`._kernel_legs.inverse_norm3`, whose cofactors the compiler shares).
    A: row-major 9 at [9 row, 9 row + 9)."""
    o = 9 * row
    a, b, c = A[o], A[o + 1], A[o + 2]
    d, e, f = A[o + 3], A[o + 4], A[o + 5]
    g, h, k = A[o + 6], A[o + 7], A[o + 8]
    m0, m3, m6 = e * k - f * h, f * g - d * k, d * h - e * g
    det = a * m0 + b * m3 + c * m6
    inv = 1.0 / det
    x0 = (m0 * r0 + (c * h - b * k) * r1 + (b * f - c * e) * r2) * inv
    x1 = (m3 * r0 + (a * k - c * g) * r1 + (c * d - a * f) * r2) * inv
    x2 = (m6 * r0 + (b * g - a * h) * r1 + (a * e - b * d) * r2) * inv
    return x0, x1, x2, inverse_norm3(A, row, inv)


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
    assembly mode): pose_distance(X, P) <= 0.5 pose_distance(P, X0) + 1e-12. The two square
    roots are taken only where bounds do not settle it (rare: X is O(|dq|^2) from P, P is
    O(|dq|) from X0): |dx| + |dy| is at least the distance, max(|dx|, |dy|) at most."""
    deviation_above = abs(x - px) + abs(y - py) + scale * abs(p - pp)
    first_order_below = max(abs(px - x0), abs(py - y0)) + scale * abs(pp - p0)
    if deviation_above <= 0.5 * first_order_below:
        return True
    deviation = pose_distance(scale, x, y, p, px, py, pp)
    return deviation <= 0.5 * pose_distance(scale, px, py, pp, x0, y0, p0) + 1e-12


@jit_inline
def measures(A, B, row, inv_scale, inv_t1_0, inv_t1_1, inv_t1_2):
    """The singularity measures of :func:`._kernel_legs.wrench_measures` (Type 2, Type 1 of
    legs 1-3) with 3 divisions instead of 15: det of the normalised rows as det A times the
    inverse norms, B_i / |g_i| / scale_i as products (equal to rounding). A at [9 row, 9 row
    + 9), B at [3 row, 3 row + 3)."""
    o = 9 * row
    a, b, c = A[o], A[o + 1], A[o + 2]
    d, e, f = A[o + 3], A[o + 4], A[o + 5]
    g, h, k = A[o + 6], A[o + 7], A[o + 8]
    i0 = 1.0 / math.sqrt(a * a + b * b)
    i1 = 1.0 / math.sqrt(d * d + e * e)
    i2 = 1.0 / math.sqrt(g * g + h * h)
    det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    return (
        det * (i0 * i1 * i2 * inv_scale),
        B[3 * row] * i0 * inv_t1_0,
        B[3 * row + 1] * i1 * inv_t1_1,
        B[3 * row + 2] * i2 * inv_t1_2,
    )


@jit_inline
def squared_measures(A, B, row, inv_t1_0, inv_t1_1, inv_t1_2):
    """The corner measures of :func:`measures` without square roots, with one division.

    Returns (usable, det A, (Type 2 / inv_scale)^2, the Type 1 measures of legs 1-3 times
    |g_i| (same signs), their squares). Their minima are those of :func:`measures` squared
    (equal to rounding), and the signs are those of det A and of B_i. usable is False when
    |g_0|^2 |g_1|^2 |g_2|^2 is not a positive finite number: :func:`measures` then."""
    o = 9 * row
    a, b, c = A[o], A[o + 1], A[o + 2]
    d, e, f = A[o + 3], A[o + 4], A[o + 5]
    g, h, k = A[o + 6], A[o + 7], A[o + 8]
    n0, n1, n2 = a * a + b * b, d * d + e * e, g * g + h * h
    product = n0 * n1 * n2
    if not (0.0 < product < math.inf):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    inverse = 1.0 / product
    det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    u0 = B[3 * row] * inv_t1_0
    u1 = B[3 * row + 1] * inv_t1_1
    u2 = B[3 * row + 2] * inv_t1_2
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
def lockstep_newton(prm, kinds, p0, sin_p0, cos_p0, corner, F, A, B, fallback, first):
    """Newton at corners first .. first + 3 in lockstep: iteration k of every corner still
    moving, then iteration k + 1, so that the CPU overlaps independent dependency chains (a
    single Newton is bound by the latency of its chain, not by arithmetic).

    corner: (start (8, 3), pose (8, 3), q, sin q, cos q (24,) each, converged (8,),
    bounded (8,), steps (8,) int); pose holds each corner's initial point on entry and its
    solution on return. F, A, B: (24,), (72,), (24,), corner c's system at [3 c, 3 c + 3) and
    [9 c, 9 c + 9), left at each corner's solution (flat, indexed: no views in this loop).
    Stopping rule and tests of :func:`._kernel_legs.newton` (a step, or the bound on the next
    one, below 1e-15; at most 30 steps; then F, A, B at the solution and the residual test
    there), without its last evaluation after a step below 1e-15: F, A and B are then those
    of the iterate that step was computed at (within 1e-15 of the solution). A corner that
    does not converge this way is solved again from its start (the first-order prediction)
    by :func:`._kernel_legs.newton` (and its fallbacks).
    fallback: scratch (F, A, B, continuation work) of one solve. Returns the total number of
    steps."""
    start, pose, q, sq, cq, converged, bounded, steps = corner
    tol = prm[P_RESTOL]
    last = first + 4
    moving = 4
    for c in range(first, last):
        steps[c] = 0
        converged[c] = False
    for _ in range(NEWTON_MAX_ITERATIONS):
        if moving == 0:
            break
        for c in range(first, last):
            if steps[c] < 0:
                continue  # done
            x, y, p = pose[c, 0], pose[c, 1], pose[c, 2]
            sin_p, cos_p = sincos_near(p, p0, sin_p0, cos_p0)
            system(prm, kinds, x, y, sin_p, cos_p, q, sq, cq, F, A, B, c)
            s0, s1, s2, inverse_norm = solve3_norm(A, c, F[3 * c], F[3 * c + 1], F[3 * c + 2])
            x -= s0
            y -= s1
            p -= s2
            pose[c, 0], pose[c, 1], pose[c, 2] = x, y, p
            steps[c] += 1
            how = step_done(prm, A, c, s0, s1, s2, inverse_norm)
            if how != 0 or not finite3(x, y, p):
                converged[c] = how != 0 and finite3(x, y, p)
                bounded[c] = how == STEP_BOUNDED
                steps[c] = -steps[c]  # done, stays negative
                moving -= 1
    for c in range(first, last):
        if converged[c] and bounded[c]:  # F, A, B at the solution
            x, y, p = pose[c, 0], pose[c, 1], pose[c, 2]
            sin_p, cos_p = sincos_near(p, p0, sin_p0, cos_p0)
            system(prm, kinds, x, y, sin_p, cos_p, q, sq, cq, F, A, B, c)
        # The residual test: at the solution, or (the last step below the tolerance) where
        # that step was computed, as in the numpy loop.
        residual = max(abs(F[3 * c]), abs(F[3 * c + 1]), abs(F[3 * c + 2]))
        converged[c] = converged[c] and residual <= tol
    total = 0
    fF, fA, fB, _ = fallback
    for c in range(first, last):
        total += abs(steps[c])
        if converged[c]:
            continue
        joints = slice(3 * c, 3 * c + 3)  # views: this path is rare
        x, y, p, ok, count = newton(
            prm,
            kinds,
            q[joints],
            sq[joints],
            cq[joints],
            start[c, 0],
            start[c, 1],
            start[c, 2],
            p0,
            sin_p0,
            cos_p0,
            fF,
            fA,
            fB,
        )
        total += count
        pose[c, 0], pose[c, 1], pose[c, 2] = x, y, p
        converged[c] = ok
        for k in range(3):
            F[3 * c + k], B[3 * c + k] = fF[k], fB[k]
        for k in range(9):
            A[9 * c + k] = fA[k]
    return total


@jit
def corner_poses(prm, kinds, poses, fout, iout, stats):
    """The 8-corner method at poses (N, 3): fills fout (N, N_FLOAT_OUT) and iout (N,
    N_INT_OUT, uint8) as ``analyse_poses`` does for ``corners``. stats: int64 (4,), [0] and
    [1] incremented by the Newton steps and solves. Allocates the scratch for
    :func:`corner_block`, which does the work."""
    fo, io = np.empty(N_FLOAT_OUT), np.empty(N_INT_OUT, dtype=np.uint8)  # one pose's rows
    nominal_system = (np.empty(3), np.empty(9), np.empty(3), np.empty(9))  # F, A, B, J0
    joints = (np.empty(3), np.empty(3), np.empty(3), np.empty(3))  # q0, sin q0, cos q0, dq
    fallback = (np.empty(3), np.empty(9), np.empty(3), continuation_work())  # F, A, B, work
    systems = (np.empty(24), np.empty(72), np.empty(24))  # F, A, B of the 8 corners
    corner = (
        np.empty((8, 3)),  # start
        np.empty((8, 3)),  # pose
        np.empty(24),  # q
        np.zeros(24),  # sin q
        np.zeros(24),  # cos q
        np.empty(8, dtype=np.bool_),  # converged
        np.empty(8, dtype=np.bool_),  # bounded
        np.empty(8, dtype=np.int64),  # steps
    )
    trig = np.empty((2, 3, 2))  # sin, cos of q0 -+ eps per joint
    unit = np.empty((8, 3))
    scratch = (fo, io, nominal_system, joints, fallback, systems, corner, trig, unit)
    corner_block(prm, kinds, poses, fout, iout, stats, scratch)


@jit_plain
def corner_block(prm, kinds, poses, fout, iout, stats, scratch):
    """:func:`corner_poses` on its scratch, without reference counting (no array is
    allocated here or in what it calls)."""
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
    fo, io = scratch[0], scratch[1]
    steps_total = 0
    solves_total = 0
    for n in range(poses.shape[0]):
        steps, solves = corner_pose(
            prm, kinds, poses[n, 0], poses[n, 1], poses[n, 2], trig_q, inverse_scales, scratch
        )
        steps_total += steps
        solves_total += solves
        for k in range(N_FLOAT_OUT):
            fout[n, k] = fo[k]
        for k in range(N_INT_OUT):
            iout[n, k] = io[k]
    stats[0] += steps_total
    stats[1] += solves_total


@jit_inline
def corner_pose(prm, kinds, x0, y0, p0, trig_q, inverse_scales, scratch):
    """One pose of :func:`corner_poses` into the scratch rows fo, io; returns its Newton
    steps and solves. inverse_scales: 1 / the platform scale, 1 / the Type 1 scale of each
    leg."""
    fo, io, nominal_system, joints, fallback, systems, corner, trig, unit = scratch
    F, A, B, J0 = nominal_system
    q0, sq0, cq0, dq = joints
    Fs, As, Bs = systems
    start, pose, q, sq, cq, converged = corner[:6]
    if not input_stage(x0, y0, p0, fo, io):
        return 0, 0
    cos_p = math.cos(p0)
    sin_p = math.sin(p0)
    if not nominal_stage(prm, kinds, x0, y0, sin_p, cos_p, q0, fo, io):
        return 0, 0
    scale = prm[P_SCALE]
    inv_scale, inv_t1_0, inv_t1_1, inv_t1_2 = inverse_scales
    for i in range(3):
        if kinds[i] == RPR0:
            sq0[i], cq0[i] = leg_direction(prm, i, x0, y0, sin_p, cos_p)
        else:
            sq0[i] = math.sin(q0[i]) if trig_q else 0.0
            cq0[i] = math.cos(q0[i]) if trig_q else 0.0
    system(prm, kinds, x0, y0, sin_p, cos_p, q0, sq0, cq0, F, A, B, 0)
    forward_jacobian(A, B, J0)
    t2n, t1n_0, t1n_1, t1n_2 = measures(A, B, 0, inv_scale, inv_t1_0, inv_t1_1, inv_t1_2)
    sign_t2n, sign_t1n_0, sign_t1n_1, sign_t1n_2 = (
        sign(t2n),
        sign(t1n_0),
        sign(t1n_1),
        sign(t1n_2),
    )
    if trig_q:  # each joint takes two values over the corners, q0 - eps and q0 + eps
        for k in range(3):
            for side in range(2):
                value = q0[k] + (2.0 * side - 1.0) * prm[P_EPS + k]
                trig[side, k, 0], trig[side, k, 1] = sincos_near(value, q0[k], sq0[k], cq0[k])
    for c in range(8):
        d0 = unit[c, 0] * prm[P_EPS]
        d1 = unit[c, 1] * prm[P_EPS + 1]
        d2 = unit[c, 2] * prm[P_EPS + 2]
        q[3 * c], q[3 * c + 1], q[3 * c + 2] = q0[0] + d0, q0[1] + d1, q0[2] + d2
        if trig_q:
            for k in range(3):
                side = (c >> (2 - k)) & 1
                sq[3 * c + k], cq[3 * c + k] = trig[side, k, 0], trig[side, k, 1]
        start[c, 0] = x0 + (J0[0] * d0 + J0[1] * d1 + J0[2] * d2)
        start[c, 1] = y0 + (J0[3] * d0 + J0[4] * d1 + J0[5] * d2)
        start[c, 2] = p0 + (J0[6] * d0 + J0[7] * d1 + J0[8] * d2)
    # Corners 0-3 from their first-order predictions; then each opposite corner 7 - c (dq ->
    # -dq) from X_c - 2 J dq_c, since X(dq) + X(-dq) = 2 X0 + O(|dq|^4): its start is off by
    # O(|dq|^3) instead of O(|dq|^2), and one Newton step is enough (3-RPR: 1.53 steps per
    # corner solve from the first-order start alone).
    for c in range(4):
        pose[c, 0], pose[c, 1], pose[c, 2] = start[c, 0], start[c, 1], start[c, 2]
    steps = lockstep_newton(prm, kinds, p0, sin_p, cos_p, corner, Fs, As, Bs, fallback, 0)
    for c in range(4):
        a = 7 - c
        if converged[c]:
            pose[a, 0] = pose[c, 0] - 2.0 * (start[c, 0] - x0)
            pose[a, 1] = pose[c, 1] - 2.0 * (start[c, 1] - y0)
            pose[a, 2] = pose[c, 2] - 2.0 * (start[c, 2] - p0)
        else:
            pose[a, 0], pose[a, 1], pose[a, 2] = start[a, 0], start[a, 1], start[a, 2]
    steps += lockstep_newton(prm, kinds, p0, sin_p, cos_p, corner, Fs, As, Bs, fallback, 4)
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
        x, y, p = pose[c, 0], pose[c, 1], pose[c, 2]
        px, py, pp = start[c, 0], start[c, 1], start[c, 2]
        ok = converged[c] and near_prediction(scale, x, y, p, px, py, pp, x0, y0, p0)
        if not ok:  # large joint errors: follow the path from the nominal pose
            for k in range(3):
                dq[k] = unit[c, k] * prm[P_EPS + k]
            nominal = (x0, y0, p0, sin_p, cos_p)
            x, y, p, ok, count = continuation(prm, kinds, q0, sq0, cq0, dq, nominal, *fallback)
            steps += count
            for k in range(9):
                As[9 * c + k] = fallback[1][k]
            for k in range(3):
                Bs[3 * c + k] = fallback[2][k]
        all_ok = all_ok and ok
        usable, det, t2_squared, u0, u1, u2, s0, s1, s2 = squared_measures(
            As, Bs, c, inv_t1_0, inv_t1_1, inv_t1_2
        )
        if usable:  # the square roots and divisions of measures() were 10 % of the kernel
            if not math.isnan(t2_squared):
                any_t2 = True
                min_t2_squared = min(min_t2_squared, t2_squared)
            if sign(det) != sign_t2n:  # NaN compares unequal, as np.sign(NaN) != s
                type2_flip = True
            for u, squared, reference in (
                (u0, s0, sign_t1n_0),
                (u1, s1, sign_t1n_1),
                (u2, s2, sign_t1n_2),
            ):
                if not math.isnan(squared):
                    any_t1 = True
                    min_t1_squared = min(min_t1_squared, squared)
                if sign(u) != reference:
                    type1_flip = True
        else:
            t2, t1_0, t1_1, t1_2 = measures(As, Bs, c, inv_scale, inv_t1_0, inv_t1_1, inv_t1_2)
            if not math.isnan(t2):
                any_t2 = True
                min_t2 = min(min_t2, abs(t2))
            if sign(t2) != sign_t2n:
                type2_flip = True
            for t1, reference in ((t1_0, sign_t1n_0), (t1_1, sign_t1n_1), (t1_2, sign_t1n_2)):
                if not math.isnan(t1):
                    any_t1 = True
                    min_t1 = min(min_t1, abs(t1))
                if sign(t1) != reference:
                    type1_flip = True
        ex = x - x0
        ey = y - y0
        position = ex * ex + ey * ey  # squared: one square root at the end
        orientation = orientation_error(p - p0)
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
        return steps, 8
    for k in range(3):
        fo[F_POSDQ + k] = unit[best_pos_at, k] * prm[P_EPS + k]
        fo[F_ORIDQ + k] = unit[best_ori_at, k] * prm[P_EPS + k]
    io[I_POSMETHOD] = U_CORNERS
    io[I_ORIMETHOD] = U_CORNERS
    fo[F_MAXPOS] = math.sqrt(best_pos)
    fo[F_MAXORI] = best_ori
    return steps, 8

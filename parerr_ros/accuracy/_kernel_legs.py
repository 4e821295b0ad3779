"""Compiled kernel: the numba switch and the leg stage (numba, optional).

The leg models of :mod:`.legs` and the kinematics of :mod:`.kinematics` for one pose, formula
for formula: inverse kinematics of a leg, the closure equations F(X, q) with A = dF/dX and
diag B = dF/dq, 3x3 solves, the forward Jacobian and Newton's method with the numpy path's
stopping rule (a step, or the bound on the next one, below 1e-15; at most 30 steps) and
convergence tests. The analysis
stages that use them are in :mod:`._kernel_analysis`.

numba is optional: :data:`AVAILABLE` is False when it is not installed or when the environment
variable ``PARERR_NO_NUMBA`` is set to anything but ``""``/``"0"``; the numpy backend is used
then, and :func:`jit` leaves functions as plain Python. Compiled code is cached on disk
(``cache=True``): the first call in a fresh checkout takes a few seconds, later processes load
it in well under a second. Functions are compiled ``nogil`` so that blocks of poses can run on
several Python threads.
"""

from __future__ import annotations

import math

import numpy as np

from ._kernel_layout import (
    NEWTON_MAX_ITERATIONS,
    NEWTON_TOLERANCE,
    P_BASE,
    P_CENTRE,
    P_CONT_FIRST,
    P_CONT_MIN,
    P_CURVATURE,
    P_GUIDE,
    P_L1,
    P_L2,
    P_LEVER,
    P_LINK,
    P_MODE,
    P_PLAT,
    P_RESTOL,
    P_SCALE,
    P_T1SCALE,
    PRR,
    RPR0,
    RPR1,
    RRR,
)
from .kernel_build import drop_stale_cache, numba_disabled
from .kinematics import newton_next_step_bound

drop_stale_cache()

DISABLED_BY_ENV = numba_disabled()

try:
    if DISABLED_BY_ENV:
        raise ImportError("disabled by PARERR_NO_NUMBA")
    import numba
except ImportError:  # pragma: no cover - exercised in the PARERR_NO_NUMBA test
    numba = None

#: True when the compiled kernel can be used.
AVAILABLE = numba is not None

if AVAILABLE:
    #: Compiles a kernel function (cached on disk, without the GIL).
    jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    #: As :data:`jit`, inlined into its callers (numba IR inlining): small hot helpers and
    #: the analysis stages.
    jit_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
    #: As :data:`jit`, without numba's reference counting (NRT): for the corner kernel's
    #: loop over poses. With it, every array an inlined helper takes (F, A, B and the
    #: scratch rows) is counted in and out per call with atomic operations: 26-40 % of the
    #: kernel's time (perf). Such functions allocate nothing: their callers pass scratch.
    #: No FMA contraction (``fastmath={"contract"}``): 5-10 % faster, but whether LLVM fuses
    #: a * b + c depends on the code generation path, and a freshly compiled kernel then
    #: gave other bits than the same kernel loaded from numba's cache or built ahead of time.
    jit_plain = numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
else:  # pragma: no cover

    def jit(function):
        return function

    jit_inline = jit_plain = jit


# ------------------------------------------------------------------ small helpers


@jit_inline
def finite3(x, y, p):
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(p)


@jit_inline
def numpy_mod(a, b):
    """numpy's floating ``np.mod`` (result has the sign of b)."""
    if 0.0 <= a < b:  # fmod returns a itself there: the same bits without the libm call
        return a
    mod = np.fmod(a, b)
    if mod != 0.0:
        if (b < 0.0) != (mod < 0.0):
            mod += b
    else:
        mod = math.copysign(0.0, b)
    return mod


@jit_inline
def wrap(angle, centre):
    return centre + numpy_mod(angle - centre + math.pi, 2.0 * math.pi) - math.pi


@jit
def sign(value):
    """np.sign: -1, 0, 1, NaN for NaN."""
    if value > 0.0:
        return 1.0
    if value < 0.0:
        return -1.0
    if value == 0.0:
        return 0.0
    return math.nan


#: Largest |theta - theta0| for which sincos_near uses its series (else libm).
SERIES_LIMIT = 1e-2
# Taylor coefficients (multiplications: divisions would dominate the kernel's time).
_S3, _S5, _S7 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0
_C4, _C6, _C8 = 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0


@jit_inline
def sincos_near(theta, theta0, sin0, cos0):
    """(sin theta, cos theta) from those of a nearby theta0: angle addition with the Taylor
    series of the small difference (to 1-2 ulp; libm when the difference is not small)."""
    d = theta - theta0
    if not abs(d) <= SERIES_LIMIT:
        return math.sin(theta), math.cos(theta)
    return sincos_series(d, sin0, cos0)


@jit_inline
def sincos_series(d, sin0, cos0):
    """(sin, cos) of theta0 + d from sin0, cos0 by the series of :func:`sincos_near` (valid
    for |d| <= SERIES_LIMIT; branch-free, so that loops over lanes vectorize)."""
    d2 = d * d
    sin_d = d + d * d2 * (_S3 + d2 * (_S5 + d2 * _S7))
    cos_d = 1.0 + d2 * (-0.5 + d2 * (_C4 + d2 * (_C6 + d2 * _C8)))
    return sin0 * cos_d + cos0 * sin_d, cos0 * cos_d - sin0 * sin_d


@jit_inline
def inverse_leg(kind, params, i, cx, cy):
    """legs.LegGeometry.inverse for one leg and one attachment point."""
    dx = cx - params[P_BASE + 2 * i]
    dy = cy - params[P_BASE + 2 * i + 1]
    if kind == RPR0:
        q = math.atan2(dy, dx)
        if params[P_MODE + i] < 0.0:
            q = q + math.pi
        # hypot(dx, dy) > 0, without the call: NaN gives NaN either way.
        return wrap(q, params[P_CENTRE + i]) if dx != 0.0 or dy != 0.0 else math.nan
    if kind == RPR1:
        dist = math.hypot(dx, dy)
        return dist if dist > 0.0 else math.nan
    if kind == PRR:
        ux, uy = params[P_GUIDE + 2 * i], params[P_GUIDE + 2 * i + 1]
        along = dx * ux + dy * uy
        across = dx * -uy + dy * ux
        square = params[P_LINK + i] ** 2 - across**2
        root = math.sqrt(square) if square >= 0.0 else math.nan
        return along + params[P_MODE + i] * root
    if kind == RRR:
        l1, l2 = params[P_L1 + i], params[P_L2 + i]
        dist = math.hypot(dx, dy)
        cos_beta = (l1**2 + dist**2 - l2**2) / (2.0 * l1 * dist)
        beta = math.acos(cos_beta) if abs(cos_beta) <= 1.0 else math.nan
        q = math.atan2(dy, dx) + params[P_MODE + i] * beta
        return wrap(q, params[P_CENTRE + i])
    return math.nan  # unknown kind code (pack_design refuses them): unreachable, never RRR


@jit_inline
def leg_closure(kind, params, i, dx, dy, qi, sin_q, cos_q):
    """Leg i's closure equation (kinematics.py) from the offset (dx, dy) of its platform
    attachment point from its base joint: (F_i, g_i = (dF_i/dx, dF_i/dy), dF_i/dq_i); sin q,
    cos q are used by the legs whose actuated joint is a revolute."""
    if kind == RPR0:
        return dx * sin_q - dy * cos_q, sin_q, -cos_q, dx * cos_q + dy * sin_q
    if kind == RPR1:
        return 0.5 * (dx**2 + dy**2 - qi**2), dx, dy, -qi
    if kind == PRR:
        ux, uy = params[P_GUIDE + 2 * i], params[P_GUIDE + 2 * i + 1]
        rx = dx - qi * ux
        ry = dy - qi * uy
        return 0.5 * (rx**2 + ry**2 - params[P_LINK + i] ** 2), rx, ry, -(rx * ux + ry * uy)
    if kind == RRR:
        l1 = params[P_L1 + i]
        rx = dx - l1 * cos_q
        ry = dy - l1 * sin_q
        fq = -(rx * (l1 * -sin_q) + ry * (l1 * cos_q))
        return 0.5 * (rx**2 + ry**2 - params[P_L2 + i] ** 2), rx, ry, fq
    return math.nan, math.nan, math.nan, math.nan  # unknown kind code: never RRR


@jit_inline
def system(params, kinds, x, y, sin_p, cos_p, q, sq, cq, F, A, B, row):
    """F(X, q), A = dF/dX (row-major 9) and diag B = dF/dq at one pose (kinematics.py);
    the pose is (x, y) and the sine and cosine of its angle.

    The arrays are flat and may hold several systems: q, sq, cq, F, B at [3 row, 3 row + 3),
    A at [9 row, 9 row + 9) (indices, not views: a view costs two atomic reference counts,
    a quarter of the corner kernel's time when it took F[c] etc.)."""
    for i in range(3):
        px = params[P_PLAT + 2 * i]
        py = params[P_PLAT + 2 * i + 1]
        lx = cos_p * px - sin_p * py
        ly = sin_p * px + cos_p * py
        dx = x + lx - params[P_BASE + 2 * i]
        dy = y + ly - params[P_BASE + 2 * i + 1]
        j = 3 * row + i
        f, gx, gy, fq = leg_closure(kinds[i], params, i, dx, dy, q[j], sq[j], cq[j])
        F[j] = f
        a = 9 * row + 3 * i
        A[a] = gx
        A[a + 1] = gy
        A[a + 2] = lx * gy - ly * gx
        B[j] = fq


@jit_inline
def matrix(A, row):
    """The row-major 3x3 matrix at [9 row, 9 row + 9) of a flat array, as a tuple of 9."""
    o = 9 * row
    return (A[o], A[o + 1], A[o + 2], A[o + 3], A[o + 4], A[o + 5], A[o + 6], A[o + 7], A[o + 8])


#: How a Newton iteration ended (:func:`step_done`).
STEP_SMALL, STEP_BOUNDED = 1, 2

#: kinematics.newton_next_step_bound, compiled (one source for both backends).
next_step_bound = jit_inline(newton_next_step_bound)


@jit_inline
def step_done(params, A, step_x, step_y, step_p, inverse_norm):
    """kinematics.newton_step_done for one step s computed at A (a tuple of 9, row-major): 0
    (go on), STEP_SMALL (the step is below the tolerance: A is within it of the solution's)
    or STEP_BOUNDED (the bound on the next step is)."""
    scale = params[P_SCALE]
    if max(abs(step_x), abs(step_y)) + scale * abs(step_p) <= NEWTON_TOLERANCE:
        return STEP_SMALL
    wrench_norm = max(abs(A[0]) + abs(A[1]), abs(A[3]) + abs(A[4]), abs(A[6]) + abs(A[7]))
    next_step, contraction = next_step_bound(
        abs(step_x) + abs(step_y),
        abs(step_p),
        wrench_norm,
        inverse_norm,
        params[P_LEVER],
        params[P_CURVATURE],
        scale,
    )
    if contraction <= 0.5 and next_step <= NEWTON_TOLERANCE:
        return STEP_BOUNDED
    return 0


@jit_inline
def inverse_norm3(A, inverse_det):
    """||A^-1||_inf from A (a tuple of 9, row-major) and 1 / det A."""
    a, b, c, d, e, f, g, h, k = A
    row0 = abs(e * k - f * h) + abs(c * h - b * k) + abs(b * f - c * e)
    row1 = abs(f * g - d * k) + abs(a * k - c * g) + abs(c * d - a * f)
    row2 = abs(d * h - e * g) + abs(b * g - a * h) + abs(a * e - b * d)
    return max(row0, row1, row2) * abs(inverse_det)


@jit_inline
def det3(A):
    return (
        A[0] * (A[4] * A[8] - A[5] * A[7])
        - A[1] * (A[3] * A[8] - A[5] * A[6])
        + A[2] * (A[3] * A[7] - A[4] * A[6])
    )


@jit_inline
def solve3(A, r0, r1, r2):
    """Cramer's rule with the adjugate, as kinematics.solve3."""
    a, b, c, d, e, f, g, h, k = A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8]
    det = det3(A)
    x0 = ((e * k - f * h) * r0 + (c * h - b * k) * r1 + (b * f - c * e) * r2) / det
    x1 = ((f * g - d * k) * r0 + (a * k - c * g) * r1 + (c * d - a * f) * r2) / det
    x2 = ((d * h - e * g) * r0 + (b * g - a * h) * r1 + (a * e - b * d) * r2) / det
    return x0, x1, x2


@jit_inline
def forward_jacobian(A, B, J):
    """J = -A^-1 B (row-major 9), as kinematics.forward_jacobian."""
    a, b, c, d, e, f, g, h, k = A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8]
    det = det3(A)
    adj = (
        e * k - f * h,
        c * h - b * k,
        b * f - c * e,
        f * g - d * k,
        a * k - c * g,
        c * d - a * f,
        d * h - e * g,
        b * g - a * h,
        a * e - b * d,
    )
    inverse = 1.0 / det  # one division instead of nine (equal to rounding)
    for r in range(3):
        for col in range(3):
            J[3 * r + col] = -(adj[3 * r + col] * inverse) * B[col]


@jit_inline
def newton(params, kinds, q, sq, cq, x, y, p, p0, sin_p0, cos_p0, F, A, B):
    """Newton from (x, y, p); returns the pose, the convergence flag and the number of steps.
    F, A, B are left at the returned pose. p0 is the nominal angle (sine and cosine given)
    near which p stays."""
    steps = 0
    done = False
    while True:  # one system call site: the kernel inlines this function twice
        sin_p, cos_p = sincos_near(p, p0, sin_p0, cos_p0)
        system(params, kinds, x, y, sin_p, cos_p, q, sq, cq, F, A, B, 0)
        if done or steps == NEWTON_MAX_ITERATIONS:
            break  # F, A, B are at the returned pose
        step_x, step_y, step_p = solve3(A, F[0], F[1], F[2])
        x -= step_x
        y -= step_y
        p -= step_p
        steps += 1
        # Stop when the step or the bound on the next one is below the tolerance; a
        # non-finite pose stays non-finite (not converged, as in the numpy loop).
        values = matrix(A, 0)
        done = (
            step_done(params, values, step_x, step_y, step_p, inverse_norm3(values, 1.0 / det3(A)))
            != 0
        )
        done = done or not finite3(x, y, p)
    tol = params[P_RESTOL]
    converged = finite3(x, y, p) and abs(F[0]) <= tol and abs(F[1]) <= tol and abs(F[2]) <= tol
    return x, y, p, converged, steps


@jit_inline
def continuation_work():
    """Scratch of :func:`continuation`: q, sin q, cos q (3,) each, A (9,), B (3,) of the
    last accepted sub-step."""
    return (np.empty(3), np.empty(3), np.empty(3), np.empty(9), np.empty(3))


@jit
def continuation(params, kinds, q0, sq0, cq0, dq, nominal, F, A, B, work):
    """kinematics.direct_kinematics_continuation for one box point, step for step: the
    fallback when Newton from X0 + J dq fails or leaves the nominal assembly mode.

    q0, sin q0, cos q0 (3,) at the nominal pose; dq (3,): the joint errors; nominal: (x0, y0,
    p0, sin p0, cos p0). Returns the pose, the convergence flag and the number of Newton
    steps; F, A, B are left at the returned pose (failed: the last sub-step tried).
    work: scratch of :func:`continuation_work` (it allocates nothing: the corner kernel
    runs without numba's reference counting, see :data:`jit_plain`)."""
    x0, y0, p0, sin_p0, cos_p0 = nominal
    q, sq, cq, a_prev, b_prev = work
    scale = params[P_SCALE]
    first_step = params[P_CONT_FIRST]
    system(params, kinds, x0, y0, sin_p0, cos_p0, q0, sq0, cq0, F, a_prev, b_prev, 0)
    mode = sign(det3(a_prev))
    x, y, p = x0, y0, p0
    t = 0.0
    h = first_step
    steps = 0
    while True:
        w0, w1, w2 = solve3(
            a_prev, b_prev[0] * (h * dq[0]), b_prev[1] * (h * dq[1]), b_prev[2] * (h * dq[2])
        )
        px, py, pp = x - w0, y - w1, p - w2
        for i in range(3):
            q[i] = q0[i] + (t + h) * dq[i]
            sq[i], cq[i] = sincos_near(q[i], q0[i], sq0[i], cq0[i])
        nx, ny, n_p, ok, count = newton(
            params, kinds, q, sq, cq, px, py, pp, p0, sin_p0, cos_p0, F, A, B
        )
        steps += count
        deviation = pose_distance(scale, nx, ny, n_p, px, py, pp)
        first_order = pose_distance(scale, px, py, pp, x, y, p)
        good = ok and deviation <= 0.5 * first_order + 1e-12 and sign(det3(A)) == mode
        if good:
            x, y, p = nx, ny, n_p
            for k in range(9):
                a_prev[k] = A[k]
            for k in range(3):
                b_prev[k] = B[k]
            t = t + h
            h = min(2.0 * h, first_step)
        else:
            h = 0.5 * h
        h = min(h, 1.0 - t)
        if t >= 1.0:
            return x, y, p, True, steps  # F, A, B: at (x, y, p), the last sub-step's
        if not good and h < params[P_CONT_MIN]:
            return nx, ny, n_p, False, steps


@jit_inline
def wrench_measures(params, A, B, wrench, m):
    """Unit wrench directions and lever arms of the three legs at box point m (into
    wrench[m] as dir_x, dir_y, lever per leg), and the singularity measures there:
    (kinematics.type2_measure, kinematics.type1_measure for legs 1, 2, 3)."""
    inv_scale = 1.0 / params[P_SCALE]
    n0 = math.sqrt(A[0] ** 2 + A[1] ** 2)
    n1 = math.sqrt(A[3] ** 2 + A[4] ** 2)
    n2 = math.sqrt(A[6] ** 2 + A[7] ** 2)
    a, b, c = A[0] / n0, A[1] / n0, A[2] / n0
    d, e, f = A[3] / n1, A[4] / n1, A[5] / n1
    g, h, k = A[6] / n2, A[7] / n2, A[8] / n2
    wrench[m, 0], wrench[m, 1], wrench[m, 2] = a, b, c
    wrench[m, 3], wrench[m, 4], wrench[m, 5] = d, e, f
    wrench[m, 6], wrench[m, 7], wrench[m, 8] = g, h, k
    c, f, k = c * inv_scale, f * inv_scale, k * inv_scale
    type2 = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    return (
        type2,
        B[0] / n0 / params[P_T1SCALE],
        B[1] / n1 / params[P_T1SCALE + 1],
        B[2] / n2 / params[P_T1SCALE + 2],
    )


@jit
def zero_in_range(values, count):
    low = values[0]
    high = values[0]
    for n in range(1, count):
        low = min(low, values[n])
        high = max(high, values[n])
    margin = 0.5 * (high - low)
    return (low - margin <= 0.0) and (high + margin >= 0.0)


@jit_inline
def pose_distance(scale, ax, ay, ap, bx, by, bp):
    dx = ax - bx
    dy = ay - by
    return math.sqrt(dx * dx + dy * dy) + scale * abs(ap - bp)


@jit_inline
def orientation_error(dp):
    """|angle(exp(1j dp))|: |dp| wrapped into [0, pi]."""
    if abs(dp) <= 3.0:
        return abs(dp)
    return abs(math.atan2(math.sin(dp), math.cos(dp)))

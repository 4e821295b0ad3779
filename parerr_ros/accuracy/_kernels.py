"""Compiled per-pose kernel of the corner / edge / auto analysis (numba, optional).

One call analyses a block of nominal poses completely: inverse kinematics and joint limits,
Jacobians and singularity measures at the nominal pose and the 8 box corners, Newton direct
kinematics at the corners from the first-order prediction X0 + J dq, the section III conditions
(``auto``), and for edges the interior edge points, each warm-started from the previous point
of its edge as X_prev + J_prev (dq - dq_prev). The arithmetic is the one of the numpy path
(:mod:`.analysis`, :mod:`.kinematics`, :mod:`.legs`), formula for formula, with the same Newton
stopping rule (every step below 1e-15, at most 30 steps) and the same convergence tests, so both
give the same numbers to rounding.

The kernel releases the GIL (``nogil``) so that :mod:`.analysis` can run blocks of poses on
several threads; it never uses numba's own threading layer, which must not be entered from two
Python threads at once.

numba is optional: :data:`AVAILABLE` is False when it is not installed or when the environment
variable ``PARERR_NO_NUMBA`` is set to anything but ``""``/``"0"``; callers then use the numpy
path. Compiled code is cached on disk (``cache=True``): the first call in a fresh checkout takes
a few seconds, later processes load it in well under a second.
"""

from __future__ import annotations

import math
import os

import numpy as np

DISABLED_BY_ENV = os.environ.get("PARERR_NO_NUMBA", "").strip() not in ("", "0")

try:
    if DISABLED_BY_ENV:
        raise ImportError("disabled by PARERR_NO_NUMBA")
    import numba
except ImportError:  # pragma: no cover - exercised in the PARERR_NO_NUMBA test
    numba = None

#: True when the compiled kernel can be used.
AVAILABLE = numba is not None

if AVAILABLE:
    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    # Small hot helpers are inlined into their callers (numba IR inlining).
    _jit_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
else:  # pragma: no cover

    def _jit(function):
        return function

    _jit_inline = _jit


# ------------------------------------------------------------------ packed parameters
# Leg kinds.
RPR0, RPR1, PRR, RRR = 0, 1, 2, 3
KIND_CODES = {("RPR", 0): RPR0, ("RPR", 1): RPR1, ("PRR", 0): PRR, ("RRR", 0): RRR}

# Offsets into the float parameter vector (per-leg blocks of 3 or 3 x 2 values).
P_BASE = 0  # A_i (x, y)
P_PLAT = 6  # c_i (x, y)
P_GUIDE = 12  # u_i (x, y), PRR
P_LINK = 18  # L_i, PRR
P_L1 = 21  # l1_i, RRR
P_L2 = 24  # l2_i, RRR
P_MODE = 27  # working mode, +-1
P_LOW = 30  # joint limits
P_HIGH = 33
P_CENTRE = 36  # centre of the angle-wrapping window
P_EPS = 39  # joint-error bounds
P_T1SCALE = 42  # Type 1 length scales
P_SCALE = 45  # platform scale
P_RESTOL = 46  # residual tolerance of the convergence test
P_T2THR = 47
P_T1THR = 48
P_DIRTHR = 49
N_PARAMS = 50

# Methods.
M_CORNERS, M_EDGES, M_AUTO = 0, 1, 2
METHOD_CODES = {"corners": M_CORNERS, "edges": M_EDGES, "auto": M_AUTO}

# Columns of the float output (per pose).
F_Q0 = 0  # 3 nominal joints
F_MAXPOS = 3
F_MAXORI = 4
F_POSDQ = 5  # 3
F_ORIDQ = 8  # 3
F_DIRVAR = 11  # 3
F_MINT2 = 14
F_REASON_VALUE = 15  # min Type 2 or Type 1 measure for the singular detail text
N_FLOAT_OUT = 16

# Columns of the integer output (uint8).
I_STATUS = 0
I_POSMETHOD = 1
I_ORIMETHOD = 2
I_PARALLEL = 3  # 3
I_MEET = 6  # 3
I_REASON = 9
I_REASON_LEG = 10
N_INT_OUT = 11

# Status values (analysis.Status) and method values (analysis.MethodUsed).
S_OK, S_UNREACHABLE, S_SINGULAR, S_INVALID, S_NO_CONVERGENCE = 0, 1, 2, 3, 4
U_NONE, U_CORNERS, U_EDGES = 0, 1, 2

# Reason codes, turned into detail text by analysis.py.
R_NONE = 0
R_INVALID = 1
R_LEG_CANNOT_REACH = 2
R_JOINT_LIMITS = 3
R_TYPE2_FLIP = 4
R_TYPE2_MEASURE = 5
R_TYPE1_FLIP = 6
R_TYPE1_MEASURE = 7
R_CORNER_NO_CONVERGENCE = 8
R_EDGE_NO_CONVERGENCE = 9

#: Newton stopping rule, as in kinematics.direct_kinematics_newton.
NEWTON_TOLERANCE = 1e-15
NEWTON_MAX_ITERATIONS = 30

# Leg pairs (i, j) of the section III conditions, analysis.LEG_PAIRS order.
_PAIR_I = (0, 0, 1)
_PAIR_J = (1, 2, 2)


def pack_design(design) -> tuple[np.ndarray, np.ndarray]:
    """Float parameter vector and leg kind codes of a design, for the kernel."""
    prm = np.zeros(N_PARAMS)
    kinds = np.zeros(3, dtype=np.int64)
    for i, leg in enumerate(design.legs):
        kinds[i] = KIND_CODES[leg.kind]
        prm[P_BASE + 2 * i : P_BASE + 2 * i + 2] = leg.base
        prm[P_PLAT + 2 * i : P_PLAT + 2 * i + 2] = leg.platform
        if leg.guide is not None:
            prm[P_GUIDE + 2 * i : P_GUIDE + 2 * i + 2] = leg.guide
        prm[P_LINK + i] = leg.link_length
        prm[P_L1 + i] = leg.proximal_length
        prm[P_L2 + i] = leg.distal_length
        prm[P_MODE + i] = leg.mode
        low, high = leg.joint_limits
        prm[P_LOW + i], prm[P_HIGH + i] = low, high
        prm[P_CENTRE + i] = 0.5 * (low + high) if np.isfinite(low) and np.isfinite(high) else 0.0
        if leg.actuated_is_prismatic:
            prm[P_T1SCALE + i] = 1.0
        elif leg.kind == ("RRR", 0):
            prm[P_T1SCALE + i] = leg.proximal_length
        else:
            prm[P_T1SCALE + i] = design.base_scale
    prm[P_EPS : P_EPS + 3] = design.eps
    scale = design.platform_scale
    prm[P_SCALE] = scale
    prm[P_RESTOL] = 1e-12 * max(scale, 1.0) ** 2
    prm[P_T2THR] = design.analysis.type2_threshold
    prm[P_T1THR] = design.analysis.type1_threshold
    prm[P_DIRTHR] = design.analysis.direction_threshold
    return prm, kinds


# ------------------------------------------------------------------ small helpers


@_jit_inline
def _finite3(x, y, p):
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(p)


@_jit
def _numpy_mod(a, b):
    """numpy's floating ``np.mod`` (result has the sign of b)."""
    mod = np.fmod(a, b)
    if mod != 0.0:
        if (b < 0.0) != (mod < 0.0):
            mod += b
    else:
        mod = math.copysign(0.0, b)
    return mod


@_jit
def _wrap(angle, centre):
    return centre + _numpy_mod(angle - centre + math.pi, 2.0 * math.pi) - math.pi


@_jit
def _sign(value):
    """np.sign: -1, 0, 1, NaN for NaN."""
    if value > 0.0:
        return 1.0
    if value < 0.0:
        return -1.0
    if value == 0.0:
        return 0.0
    return math.nan


#: Largest |theta - theta0| for which _sincos_near uses its series (else libm).
SERIES_LIMIT = 1e-2
# Taylor coefficients (multiplications: divisions would dominate the kernel's time).
_S3, _S5, _S7 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0
_C4, _C6, _C8 = 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0
_AB3_0, _AB3_1, _AB3_2 = 23.0 / 12.0, 16.0 / 12.0, 5.0 / 12.0


@_jit_inline
def _sincos_near(theta, theta0, sin0, cos0):
    """(sin theta, cos theta) from those of a nearby theta0: angle addition with the Taylor
    series of the small difference (to 1-2 ulp; libm when the difference is not small)."""
    d = theta - theta0
    if not abs(d) <= SERIES_LIMIT:
        return math.sin(theta), math.cos(theta)
    d2 = d * d
    sin_d = d + d * d2 * (_S3 + d2 * (_S5 + d2 * _S7))
    cos_d = 1.0 + d2 * (-0.5 + d2 * (_C4 + d2 * (_C6 + d2 * _C8)))
    return sin0 * cos_d + cos0 * sin_d, cos0 * cos_d - sin0 * sin_d


@_jit
def _inverse_leg(kind, prm, i, cx, cy):
    """legs.LegGeometry.inverse for one leg and one attachment point."""
    dx = cx - prm[P_BASE + 2 * i]
    dy = cy - prm[P_BASE + 2 * i + 1]
    dist = math.hypot(dx, dy)
    if kind == RPR0:
        q = math.atan2(dy, dx)
        if prm[P_MODE + i] < 0.0:
            q = q + math.pi
        return _wrap(q, prm[P_CENTRE + i]) if dist > 0.0 else math.nan
    if kind == RPR1:
        return dist if dist > 0.0 else math.nan
    if kind == PRR:
        ux, uy = prm[P_GUIDE + 2 * i], prm[P_GUIDE + 2 * i + 1]
        along = dx * ux + dy * uy
        across = dx * -uy + dy * ux
        square = prm[P_LINK + i] ** 2 - across**2
        root = math.sqrt(square) if square >= 0.0 else math.nan
        return along + prm[P_MODE + i] * root
    l1, l2 = prm[P_L1 + i], prm[P_L2 + i]
    cos_beta = (l1**2 + dist**2 - l2**2) / (2.0 * l1 * dist)
    beta = math.acos(cos_beta) if abs(cos_beta) <= 1.0 else math.nan
    q = math.atan2(dy, dx) + prm[P_MODE + i] * beta
    return _wrap(q, prm[P_CENTRE + i])


@_jit_inline
def _system(prm, kinds, x, y, sin_p, cos_p, q, sq, cq, F, A, B):
    """F(X, q), A = dF/dX (row-major 9) and diag B = dF/dq at one pose (kinematics.py);
    the pose is (x, y) and the sine and cosine of its angle."""
    for i in range(3):
        px = prm[P_PLAT + 2 * i]
        py = prm[P_PLAT + 2 * i + 1]
        lx = cos_p * px - sin_p * py
        ly = sin_p * px + cos_p * py
        dx = x + lx - prm[P_BASE + 2 * i]
        dy = y + ly - prm[P_BASE + 2 * i + 1]
        kind = kinds[i]
        qi = q[i]
        if kind == RPR0:
            s, c = sq[i], cq[i]
            f, gx, gy, fq = dx * s - dy * c, s, -c, dx * c + dy * s
        elif kind == RPR1:
            f, gx, gy, fq = 0.5 * (dx**2 + dy**2 - qi**2), dx, dy, -qi
        elif kind == PRR:
            ux, uy = prm[P_GUIDE + 2 * i], prm[P_GUIDE + 2 * i + 1]
            rx = dx - qi * ux
            ry = dy - qi * uy
            f = 0.5 * (rx**2 + ry**2 - prm[P_LINK + i] ** 2)
            gx, gy, fq = rx, ry, -(rx * ux + ry * uy)
        else:
            l1 = prm[P_L1 + i]
            rx = dx - l1 * cq[i]
            ry = dy - l1 * sq[i]
            f = 0.5 * (rx**2 + ry**2 - prm[P_L2 + i] ** 2)
            gx, gy, fq = rx, ry, -(rx * (l1 * -sq[i]) + ry * (l1 * cq[i]))
        F[i] = f
        A[3 * i] = gx
        A[3 * i + 1] = gy
        A[3 * i + 2] = lx * gy - ly * gx
        B[i] = fq


@_jit_inline
def _det3(A):
    return (
        A[0] * (A[4] * A[8] - A[5] * A[7])
        - A[1] * (A[3] * A[8] - A[5] * A[6])
        + A[2] * (A[3] * A[7] - A[4] * A[6])
    )


@_jit_inline
def _solve3(A, r0, r1, r2):
    """Cramer's rule with the adjugate, as kinematics.solve3."""
    a, b, c, d, e, f, g, h, k = A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8]
    det = _det3(A)
    x0 = ((e * k - f * h) * r0 + (c * h - b * k) * r1 + (b * f - c * e) * r2) / det
    x1 = ((f * g - d * k) * r0 + (a * k - c * g) * r1 + (c * d - a * f) * r2) / det
    x2 = ((d * h - e * g) * r0 + (b * g - a * h) * r1 + (a * e - b * d) * r2) / det
    return x0, x1, x2


@_jit
def _forward_jacobian(A, B, J):
    """J = -A^-1 B (row-major 9), as kinematics.forward_jacobian."""
    a, b, c, d, e, f, g, h, k = A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8]
    det = _det3(A)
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
    for r in range(3):
        for col in range(3):
            J[3 * r + col] = -(adj[3 * r + col] / det) * B[col]


@_jit_inline
def _newton(prm, kinds, q, sq, cq, x, y, p, p0, sin_p0, cos_p0, F, A, B):
    """Newton from (x, y, p); returns the pose, the convergence flag and the number of steps.
    F, A, B are left at the returned pose. p0 is the nominal angle (sine and cosine given)
    near which p stays."""
    scale = prm[P_SCALE]
    steps = 0
    done = False
    while True:  # one _system call site: the kernel inlines this function twice
        sin_p, cos_p = _sincos_near(p, p0, sin_p0, cos_p0)
        _system(prm, kinds, x, y, sin_p, cos_p, q, sq, cq, F, A, B)
        if done or steps == NEWTON_MAX_ITERATIONS:
            break  # F, A, B are at the returned pose
        s0, s1, s2 = _solve3(A, F[0], F[1], F[2])
        x -= s0
        y -= s1
        p -= s2
        steps += 1
        # Stop when the step is below the tolerance; a non-finite pose stays non-finite
        # (not converged, as in the numpy loop).
        done = max(abs(s0), abs(s1)) + scale * abs(s2) <= NEWTON_TOLERANCE or not _finite3(x, y, p)
    tol = prm[P_RESTOL]
    converged = _finite3(x, y, p) and abs(F[0]) <= tol and abs(F[1]) <= tol and abs(F[2]) <= tol
    return x, y, p, converged, steps


@_jit_inline
def _wrench_measures(prm, A, B, wrench, m):
    """Unit wrench directions and lever arms of the three legs at box point m (into
    wrench[m] as dir_x, dir_y, lever per leg), and the singularity measures there:
    (kinematics.type2_measure, kinematics.type1_measure for legs 1, 2, 3)."""
    inv_scale = 1.0 / prm[P_SCALE]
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
        B[0] / n0 / prm[P_T1SCALE],
        B[1] / n1 / prm[P_T1SCALE + 1],
        B[2] / n2 / prm[P_T1SCALE + 2],
    )


@_jit
def _zero_in_range(values, count):
    low = values[0]
    high = values[0]
    for n in range(1, count):
        low = min(low, values[n])
        high = max(high, values[n])
    margin = 0.5 * (high - low)
    return (low - margin <= 0.0) and (high + margin >= 0.0)


@_jit_inline
def _pose_distance(scale, ax, ay, ap, bx, by, bp):
    dx = ax - bx
    dy = ay - by
    return math.sqrt(dx * dx + dy * dy) + scale * abs(ap - bp)


@_jit_inline
def _orientation_error(dp):
    """|angle(exp(1j dp))|: |dp| wrapped into [0, pi]."""
    if abs(dp) <= 3.0:
        return abs(dp)
    return abs(math.atan2(math.sin(dp), math.cos(dp)))


# ------------------------------------------------------------------ the kernel


@_jit
def analyse_poses(prm, kinds, poses, method, interior, n_inner, fout, iout, stats):
    """Analyse poses (N, 3); fills fout (N, N_FLOAT_OUT) and iout (N, N_INT_OUT, uint8).

    interior: (12 * n_inner, 3) interior edge points in units of eps, in the order of
    box.box_edge_interiors (edge by edge, along +axis); unused unless edges are needed.
    stats: int64 (4,), incremented by Newton steps and solves at corners, then at edge points.
    """
    F = np.empty(3)
    A = np.empty(9)
    B = np.empty(3)
    J0 = np.empty(9)
    Jc = np.empty(9)
    q0 = np.empty(3)
    q = np.empty(3)
    sq = np.empty(3)
    cq = np.empty(3)
    dq = np.empty(3)
    corner_pose = np.empty((8, 3))
    corner_a = np.empty((8, 9))
    corner_b = np.empty((8, 3))
    corner_ok = np.empty(8, dtype=np.bool_)
    corner_unit = np.empty((8, 3))
    for c in range(8):
        for k in range(3):
            corner_unit[c, k] = 1.0 if (c >> (2 - k)) & 1 else -1.0
    wrench = np.empty((9, 9))
    values_i = np.empty(9)
    values_j = np.empty(9)
    prev_pose = np.empty(3)
    prev_a = np.empty(9)
    prev_b = np.empty(3)
    prev_dq = np.empty(3)
    prev_w = np.empty(3)
    prev_w2 = np.empty(3)
    sq0 = np.empty(3)
    cq0 = np.empty(3)
    corner_j = np.empty((8, 6))
    trig_q = False  # only RPR (actuated revolute) and RRR legs use sin q, cos q
    for i in range(3):
        if kinds[i] == RPR0 or kinds[i] == RRR:
            trig_q = True
    for n in range(poses.shape[0]):
        _analyse_one(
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
            F,
            A,
            B,
            J0,
            Jc,
            q0,
            q,
            sq,
            cq,
            dq,
            corner_pose,
            corner_a,
            corner_b,
            corner_ok,
            corner_unit,
            wrench,
            values_i,
            values_j,
            prev_pose,
            prev_a,
            prev_b,
            prev_dq,
            prev_w,
            prev_w2,
            sq0,
            cq0,
            corner_j,
            trig_q,
            stats,
        )


@_jit
def _analyse_one(
    prm,
    kinds,
    x0,
    y0,
    p0,
    method,
    interior,
    n_inner,
    fo,
    io,
    F,
    A,
    B,
    J0,
    Jc,
    q0,
    q,
    sq,
    cq,
    dq,
    corner_pose,
    corner_a,
    corner_b,
    corner_ok,
    corner_unit,
    wrench,
    values_i,
    values_j,
    prev_pose,
    prev_a,
    prev_b,
    prev_dq,
    prev_w,
    prev_w2,
    sq0,
    cq0,
    corner_j,
    trig_q,
    stats,
):
    for k in range(N_FLOAT_OUT):
        fo[k] = math.nan
    for k in range(N_INT_OUT):
        io[k] = 0
    scale = prm[P_SCALE]

    # -------------------------------------------- valid input, inverse kinematics, limits
    if not _finite3(x0, y0, p0):
        io[I_STATUS] = S_INVALID
        io[I_REASON] = R_INVALID
        return
    cos_p = math.cos(p0)
    sin_p = math.sin(p0)
    for i in range(3):
        px = prm[P_PLAT + 2 * i]
        py = prm[P_PLAT + 2 * i + 1]
        cx = x0 + (cos_p * px - sin_p * py)
        cy = y0 + (sin_p * px + cos_p * py)
        q0[i] = _inverse_leg(kinds[i], prm, i, cx, cy)
        fo[F_Q0 + i] = q0[i]
    for i in range(3):
        if math.isnan(q0[i]):
            io[I_STATUS] = S_UNREACHABLE
            io[I_REASON] = R_LEG_CANNOT_REACH
            io[I_REASON_LEG] = i
            return
        eps = prm[P_EPS + i]
        if not (q0[i] - eps >= prm[P_LOW + i] and q0[i] + eps <= prm[P_HIGH + i]):
            io[I_STATUS] = S_UNREACHABLE
            io[I_REASON] = R_JOINT_LIMITS
            io[I_REASON_LEG] = i
            return

    # -------------------------------------------- nominal Jacobians and measures
    for i in range(3):
        sq0[i] = math.sin(q0[i]) if trig_q else 0.0
        cq0[i] = math.cos(q0[i]) if trig_q else 0.0
    _system(prm, kinds, x0, y0, sin_p, cos_p, q0, sq0, cq0, F, A, B)
    _forward_jacobian(A, B, J0)
    type2_nominal, type1_nominal_0, type1_nominal_1, type1_nominal_2 = _wrench_measures(
        prm, A, B, wrench, 0
    )
    sign_t2n = _sign(type2_nominal)
    sign_t1n_0 = _sign(type1_nominal_0)
    sign_t1n_1 = _sign(type1_nominal_1)
    sign_t1n_2 = _sign(type1_nominal_2)

    # -------------------------------------------- the 8 corners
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
                sq[k], cq[k] = _sincos_near(q[k], q0[k], sq0[k], cq0[k])
        px = x0 + (J0[0] * dq[0] + J0[1] * dq[1] + J0[2] * dq[2])
        py = y0 + (J0[3] * dq[0] + J0[4] * dq[1] + J0[5] * dq[2])
        pp = p0 + (J0[6] * dq[0] + J0[7] * dq[1] + J0[8] * dq[2])
        x, y, p, ok, steps = _newton(prm, kinds, q, sq, cq, px, py, pp, p0, sin_p, cos_p, F, A, B)
        stats[0] += steps
        stats[1] += 1
        first_order = _pose_distance(scale, px, py, pp, x0, y0, p0)
        deviation = _pose_distance(scale, x, y, p, px, py, pp)
        ok = ok and deviation <= 0.5 * first_order + 1e-12
        corner_ok[c] = ok
        all_corners_ok = all_corners_ok and ok
        corner_pose[c, 0] = x
        corner_pose[c, 1] = y
        corner_pose[c, 2] = p
        for k in range(9):
            corner_a[c, k] = A[k]
        for k in range(3):
            corner_b[c, k] = B[k]
        t2, t1_0, t1_1, t1_2 = _wrench_measures(prm, A, B, wrench, c + 1)
        if not math.isnan(t2):
            any_t2 = True
            min_t2_corners = min(min_t2_corners, abs(t2))
        if _sign(t2) != sign_t2n:  # NaN compares unequal, as np.sign(NaN) != s
            type2_flip = True
        for i in range(3):
            t1 = t1_0 if i == 0 else (t1_1 if i == 1 else t1_2)
            if not math.isnan(t1):
                any_t1 = True
                min_t1_corners = min(min_t1_corners, abs(t1))
            reference = sign_t1n_0 if i == 0 else (sign_t1n_1 if i == 1 else sign_t1n_2)
            if _sign(t1) != reference:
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
    fo[F_MINT2] = min_type2

    if min_type2 < prm[P_T2THR] or type2_flip:
        io[I_STATUS] = S_SINGULAR
        io[I_REASON] = R_TYPE2_FLIP if type2_flip else R_TYPE2_MEASURE
        fo[F_REASON_VALUE] = min_type2
        return
    if min_type1 < prm[P_T1THR] or type1_flip:
        io[I_STATUS] = S_SINGULAR
        io[I_REASON] = R_TYPE1_FLIP if type1_flip else R_TYPE1_MEASURE
        fo[F_REASON_VALUE] = min_type1
        return
    if not all_corners_ok:
        io[I_STATUS] = S_NO_CONVERGENCE
        io[I_REASON] = R_CORNER_NO_CONVERGENCE
        return

    # -------------------------------------------- section III conditions
    any_parallel = False
    any_meet = False
    for pair in range(3):
        i = _PAIR_I[pair]
        j = _PAIR_J[pair]
        for m in range(9):
            values_i[m] = (
                wrench[m, 3 * i] * wrench[m, 3 * j + 1] - wrench[m, 3 * i + 1] * wrench[m, 3 * j]
            )
        parallel = _zero_in_range(values_i, 9)
        for m in range(9):
            values_i[m] = wrench[m, 3 * i + 2]
            values_j[m] = wrench[m, 3 * j + 2]
        meet = _zero_in_range(values_i, 9) and _zero_in_range(values_j, 9)
        io[I_PARALLEL + pair] = 1 if parallel else 0
        io[I_MEET + pair] = 1 if meet else 0
        any_parallel = any_parallel or parallel
        any_meet = any_meet or meet
    any_direction = False
    for c in range(8):
        _forward_jacobian(corner_a[c], corner_b[c], Jc)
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

    # -------------------------------------------- maxima over the corners
    best_pos = -math.inf
    best_ori = -math.inf
    best_pos_at = 0
    best_ori_at = 0
    for c in range(8):
        ex = corner_pose[c, 0] - x0
        ey = corner_pose[c, 1] - y0
        position = math.sqrt(ex * ex + ey * ey)
        orientation = _orientation_error(corner_pose[c, 2] - p0)
        if position > best_pos:
            best_pos, best_pos_at = position, c
        if orientation > best_ori:
            best_ori, best_ori_at = orientation, c
    for k in range(3):
        fo[F_POSDQ + k] = corner_unit[best_pos_at, k] * prm[P_EPS + k]
        fo[F_ORIDQ + k] = corner_unit[best_ori_at, k] * prm[P_EPS + k]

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

    # -------------------------------------------- interior edge points, warm started
    if edges_position or edges_orientation:
        failed = False
        for edge in range(12):
            axis = edge // 4
            for j in range(n_inner):
                row = edge * n_inner + j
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
                        sq[k], cq[k] = _sincos_near(q[k], q0[k], sq0[k], cq0[k])
                # Warm start from the previous point of the edge: X_prev - w with
                # w = -J_prev (dq - dq_prev), the first-order step. The edge points are evenly
                # spaced, so the steps w of the points before give higher orders as in
                # Adams-Bashforth: X_prev - (3 w - w_1) / 2, then - (23 w - 16 w_1 + 5 w_2) / 12,
                # an O(spacing^4) start after which one Newton step reaches 1e-15.
                w0, w1, w2 = _solve3(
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
                    c0 = _AB3_0 * w0 - _AB3_1 * prev_w[0] + _AB3_2 * prev_w2[0]
                    c1 = _AB3_0 * w1 - _AB3_1 * prev_w[1] + _AB3_2 * prev_w2[1]
                    c2 = _AB3_0 * w2 - _AB3_1 * prev_w[2] + _AB3_2 * prev_w2[2]
                for k in range(3):
                    prev_w2[k] = prev_w[k]
                prev_w[0], prev_w[1], prev_w[2] = w0, w1, w2
                # Same assembly-mode test as at the corners: against the nominal prediction.
                px = x0 + (J0[0] * dq[0] + J0[1] * dq[1] + J0[2] * dq[2])
                py = y0 + (J0[3] * dq[0] + J0[4] * dq[1] + J0[5] * dq[2])
                pp = p0 + (J0[6] * dq[0] + J0[7] * dq[1] + J0[8] * dq[2])
                first_order = _pose_distance(scale, px, py, pp, x0, y0, p0)
                sx, sy, sp = prev_pose[0] - c0, prev_pose[1] - c1, prev_pose[2] - c2
                accepted = False
                for _ in range(2):  # one call site: _newton is inlined
                    x, y, p, ok, steps = _newton(
                        prm, kinds, q, sq, cq, sx, sy, sp, p0, sin_p, cos_p, F, A, B
                    )
                    stats[2] += steps
                    stats[3] += 1
                    deviation = _pose_distance(scale, x, y, p, px, py, pp)
                    accepted = ok and deviation <= 0.5 * first_order + 1e-12
                    if accepted:
                        break
                    # The warm start failed: retry from the numpy path's start, X0 + J dq.
                    sx, sy, sp = px, py, pp
                if not accepted:
                    failed = True
                    break
                if edges_position:
                    position = math.sqrt((x - x0) ** 2 + (y - y0) ** 2)
                    if position > best_pos:
                        best_pos = position
                        for k in range(3):
                            fo[F_POSDQ + k] = dq[k]
                if edges_orientation:
                    orientation = _orientation_error(p - p0)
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
            if failed:
                break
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

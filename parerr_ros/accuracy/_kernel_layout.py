"""The compiled kernel's data layout, without numba: packed design parameters, leg kind
codes, the Newton stopping rule's constants and the columns of the kernel's output.

Shared by the kernel modules (:mod:`._kernel_legs`, :mod:`._kernel_analysis`,
:mod:`._kernel_corners`, where numba reads them as compile-time constants), the backend that
feeds and decodes them (:mod:`._compiled_backend`) and the kernel compiled ahead of time
(:mod:`.kernel_build`), which must not import numba.
"""

from __future__ import annotations

import numpy as np

from .kinematics import (  # noqa: F401 - NEWTON_TOLERANCE: the kernel's, from here
    CONTINUATION_FIRST_STEP,
    CONTINUATION_MIN_STEP,
    NEWTON_TOLERANCE,
    closure_curvature,
)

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
P_CONT_FIRST = 50  # continuation: first (largest) sub-step, fraction of the path
P_CONT_MIN = 51  # continuation: smallest sub-step
P_LEVER = 52  # largest |c_i|, the rotation's lever in the Newton step bound
P_CURVATURE = 53  # 1 if a leg's closure equation is quadratic, 0 if all are linear
N_PARAMS = 54

#: Newton stopping rule, as in kinematics.direct_kinematics_newton (kinematics.newton_step_done).
NEWTON_MAX_ITERATIONS = 30


def kind_code(kind: tuple[str, int]) -> int:
    """The kernel's code of a leg kind ``(type, actuated)``.

    Raises:
        ValueError: a kind the kernel has no model for (naming it).
    """
    try:
        return KIND_CODES[kind]
    except (KeyError, TypeError):
        known = ", ".join(f"{name} (actuated {actuated})" for name, actuated in KIND_CODES)
        raise ValueError(f"no compiled model for leg kind {kind!r} (known: {known})") from None


def pack_design(design) -> tuple[np.ndarray, np.ndarray]:
    """Float parameter vector and leg kind codes of a design, for the kernel."""
    params = np.zeros(N_PARAMS)
    kinds = np.zeros(3, dtype=np.int64)
    for i, leg in enumerate(design.legs):
        kinds[i] = kind_code(leg.kind)
        params[P_BASE + 2 * i : P_BASE + 2 * i + 2] = leg.base
        params[P_PLAT + 2 * i : P_PLAT + 2 * i + 2] = leg.platform
        if leg.guide is not None:
            params[P_GUIDE + 2 * i : P_GUIDE + 2 * i + 2] = leg.guide
        params[P_LINK + i] = leg.link_length
        params[P_L1 + i] = leg.proximal_length
        params[P_L2 + i] = leg.distal_length
        params[P_MODE + i] = leg.mode
        low, high = leg.joint_limits
        params[P_LOW + i], params[P_HIGH + i] = low, high
        params[P_CENTRE + i] = 0.5 * (low + high) if np.isfinite(low) and np.isfinite(high) else 0.0
        if leg.actuated_is_prismatic:
            params[P_T1SCALE + i] = 1.0
        elif leg.kind == ("RRR", 0):
            params[P_T1SCALE + i] = leg.proximal_length
        else:
            params[P_T1SCALE + i] = design.base_scale
    params[P_EPS : P_EPS + 3] = design.eps
    scale = design.platform_scale
    params[P_SCALE] = scale
    params[P_RESTOL] = 1e-12 * max(scale, 1.0) ** 2
    params[P_T2THR] = design.analysis.type2_threshold
    params[P_T1THR] = design.analysis.type1_threshold
    params[P_DIRTHR] = design.analysis.direction_threshold
    # Parameters, not compile-time constants: the cached kernel follows a change of them.
    params[P_CONT_FIRST] = CONTINUATION_FIRST_STEP
    params[P_CONT_MIN] = CONTINUATION_MIN_STEP
    params[P_LEVER] = design.platform_lever
    params[P_CURVATURE] = closure_curvature(design)
    return params, kinds


# ------------------------------------------------------------------ kernel output
M_CORNERS, M_EDGES, M_AUTO = 0, 1, 2  # methods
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

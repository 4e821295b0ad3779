"""The two baselines the benchmark ratios are measured against (issue #12), written from the
paper's equations and independent of the library's solvers; both share only the design data
(leg geometry, eps) and, for maps, the library's grid mask (the same poses).

- :func:`fsolve_max_errors`: what a researcher writes first. Per nominal pose, inverse
  kinematics, then one ``scipy.optimize.fsolve`` per corner of the input-error box, started at
  the nominal pose, on a *scalar* closure residual per leg type (plain Python floats and the
  math module, no numpy overhead per call), ``xtol=1e-14``.
- :func:`numpy_max_errors`: a plain vectorized numpy implementation of the 8 corners: inverse
  kinematics, J = -A^-1 B at the nominal pose, Newton over all (pose, corner) pairs at once from
  X0 + J dq (``np.linalg.solve`` on the stacked 3x3 systems), each solve until its step is
  below 1e-15 (|dx|, |dy| and platform scale x |dphi|; at most 30 steps).
  No singularity or assembly-mode checks: on OK poses it is the same work as ``corners``.

Both return (N, 2): the maximum position error [m] and orientation error [rad] over the corners.
Closure equations F_i(X, q_i) = 0 with C_i = P + R(phi) c_i and d = C_i - A_i:

    RPR (actuated base revolute q):  d_x sin q - d_y cos q
    RPR (actuated length q):         (|d|^2 - q^2) / 2
    PRR (slider q along u, link L):  (|d - q u|^2 - L^2) / 2
    RRR (crank q, links l1, l2):     (|d - l1 (cos q, sin q)|^2 - l2^2) / 2
"""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
from scipy.optimize import fsolve

XTOL = 1e-14
NEWTON_TOLERANCE = 1e-15
NEWTON_MAX_ITERATIONS = 30
CHUNK_POSES = 20_000

# fsolve at xtol 1e-14 sometimes reports slow progress at the rounding floor (the answers still
# agree to ~1e-12); set once, outside the timed loops.
warnings.filterwarnings("ignore", "The iteration is not making good progress", RuntimeWarning)
warnings.filterwarnings("ignore", "The number of calls to function has reached", RuntimeWarning)
warnings.filterwarnings("ignore", "xtol=.* is too small", RuntimeWarning)

CORNERS = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))  # (8, 3)


def _leg_table(design) -> list[tuple]:
    """Per leg: (kind, base x, y, platform x, y, mode, guide x, y, L, l1, l2) as floats."""
    table = []
    for leg in design.legs:
        guide = leg.guide if leg.guide is not None else (0.0, 0.0)
        table.append(
            (
                leg.kind,
                float(leg.base[0]),
                float(leg.base[1]),
                float(leg.platform[0]),
                float(leg.platform[1]),
                float(leg.mode),
                float(guide[0]),
                float(guide[1]),
                float(leg.link_length),
                float(leg.proximal_length),
                float(leg.distal_length),
            )
        )
    return table


# ------------------------------------------------------------------ scalar, for fsolve


def _scalar_inverse(leg, x, y, phi) -> float:
    kind, ax, ay, cx, cy, mode, ux, uy, link, l1, l2 = leg
    c, s = math.cos(phi), math.sin(phi)
    dx = x + c * cx - s * cy - ax
    dy = y + s * cx + c * cy - ay
    if kind == ("RPR", 0):
        return math.atan2(dy, dx) + (math.pi if mode < 0 else 0.0)
    if kind == ("RPR", 1):
        return math.hypot(dx, dy)
    if kind == ("PRR", 0):
        across = -dx * uy + dy * ux
        return dx * ux + dy * uy + mode * math.sqrt(link * link - across * across)
    dist = math.hypot(dx, dy)
    beta = math.acos((l1 * l1 + dist * dist - l2 * l2) / (2.0 * l1 * dist))
    return math.atan2(dy, dx) + mode * beta


def _scalar_residual(legs, q):
    """F(X) at fixed joints q (3 floats), as a function of a pose sequence (x, y, phi)."""

    def residual(pose):
        x, y, phi = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(phi), math.sin(phi)
        out = [0.0, 0.0, 0.0]
        for i, (kind, ax, ay, cx, cy, _, ux, uy, link, l1, l2) in enumerate(legs):
            dx = x + c * cx - s * cy - ax
            dy = y + s * cx + c * cy - ay
            qi = q[i]
            if kind == ("RPR", 0):
                out[i] = dx * math.sin(qi) - dy * math.cos(qi)
            elif kind == ("RPR", 1):
                out[i] = 0.5 * (dx * dx + dy * dy - qi * qi)
            elif kind == ("PRR", 0):
                rx, ry = dx - qi * ux, dy - qi * uy
                out[i] = 0.5 * (rx * rx + ry * ry - link * link)
            else:
                rx, ry = dx - l1 * math.cos(qi), dy - l1 * math.sin(qi)
                out[i] = 0.5 * (rx * rx + ry * ry - l2 * l2)
        return out

    return residual


def fsolve_max_errors(design, poses: np.ndarray, points: np.ndarray | None = None) -> np.ndarray:
    """(N, 2) maximum position [m] and orientation [rad] errors over the 8 corners (or the box
    ``points`` (M, 3), in units of eps), one ``fsolve`` (scalar residual, started at the
    nominal pose) per point, in Python loops."""
    legs = _leg_table(design)
    eps = [float(e) for e in design.eps]
    corners = (CORNERS if points is None else points).tolist()
    out = np.empty((len(poses), 2))
    for n, (x, y, phi) in enumerate(poses.tolist()):
        q0 = [_scalar_inverse(leg, x, y, phi) for leg in legs]
        worst_position = worst_orientation = 0.0
        for unit in corners:
            q = [q0[i] + unit[i] * eps[i] for i in range(3)]
            sx, sy, sp = fsolve(_scalar_residual(legs, q), (x, y, phi), xtol=XTOL)
            worst_position = max(worst_position, math.hypot(sx - x, sy - y))
            worst_orientation = max(worst_orientation, abs(sp - phi))
        out[n] = worst_position, worst_orientation
    return out


# ------------------------------------------------------------------ plain vectorized numpy


def _closure(legs, poses, q):
    """F (..., 3), A = dF/dX (..., 3, 3) and diag B = dF/dq (..., 3) at poses (..., 3)."""
    x, y, phi = poses[..., 0], poses[..., 1], poses[..., 2]
    c, s = np.cos(phi), np.sin(phi)
    f, a, b = [], [], []
    for i, (kind, ax, ay, cx, cy, _, ux, uy, link, l1, l2) in enumerate(legs):
        lx, ly = c * cx - s * cy, s * cx + c * cy  # R(phi) c_i
        dx, dy = x + lx - ax, y + ly - ay
        qi = q[..., i]
        if kind == ("RPR", 0):
            sq, cq = np.sin(qi), np.cos(qi)
            fi, gx, gy, bi = dx * sq - dy * cq, sq, -cq, dx * cq + dy * sq
        elif kind == ("RPR", 1):
            fi, gx, gy, bi = 0.5 * (dx**2 + dy**2 - qi**2), dx, dy, -qi
        elif kind == ("PRR", 0):
            rx, ry = dx - qi * ux, dy - qi * uy
            fi, gx, gy, bi = 0.5 * (rx**2 + ry**2 - link**2), rx, ry, -(rx * ux + ry * uy)
        else:
            sq, cq = np.sin(qi), np.cos(qi)
            rx, ry = dx - l1 * cq, dy - l1 * sq
            fi, gx, gy, bi = 0.5 * (rx**2 + ry**2 - l2**2), rx, ry, l1 * (rx * sq - ry * cq)
        f.append(fi)
        a.append(np.stack([gx, gy, lx * gy - ly * gx], axis=-1))  # d/d(x, y, phi)
        b.append(bi)
    return np.stack(f, axis=-1), np.stack(a, axis=-2), np.stack(b, axis=-1)


def _numpy_inverse(legs, poses):
    x, y, phi = poses[:, 0], poses[:, 1], poses[:, 2]
    c, s = np.cos(phi), np.sin(phi)
    q = []
    for kind, ax, ay, cx, cy, mode, ux, uy, link, l1, l2 in legs:
        dx, dy = x + c * cx - s * cy - ax, y + s * cx + c * cy - ay
        if kind == ("RPR", 0):
            q.append(np.arctan2(dy, dx) + (np.pi if mode < 0 else 0.0))
        elif kind == ("RPR", 1):
            q.append(np.hypot(dx, dy))
        elif kind == ("PRR", 0):
            across = -dx * uy + dy * ux
            q.append(dx * ux + dy * uy + mode * np.sqrt(link**2 - across**2))
        else:
            dist = np.hypot(dx, dy)
            beta = np.arccos((l1**2 + dist**2 - l2**2) / (2.0 * l1 * dist))
            q.append(np.arctan2(dy, dx) + mode * beta)
    return np.stack(q, axis=-1)


def numpy_max_errors(design, poses: np.ndarray) -> np.ndarray:
    """(N, 2) maximum position [m] and orientation [rad] errors over the 8 corners, Newton
    vectorized over poses x corners (chunks of :data:`CHUNK_POSES` poses)."""
    legs = _leg_table(design)
    dq = CORNERS * design.eps  # (8, 3)
    out = np.empty((len(poses), 2))
    for begin in range(0, len(poses), CHUNK_POSES):
        nominal = poses[begin : begin + CHUNK_POSES]
        q0 = _numpy_inverse(legs, nominal)
        _, a0, b0 = _closure(legs, nominal, q0)
        jacobian = -np.linalg.solve(a0, b0[:, :, None] * np.eye(3))  # J = -A^-1 B, (n, 3, 3)
        q = q0[:, None, :] + dq  # (n, 8, 3)
        pose = nominal[:, None, :] + np.einsum("nij,cj->nci", jacobian, dq)
        pose, q = pose.reshape(-1, 3), q.reshape(-1, 3)
        moving = np.arange(len(pose))  # each solve stops when its own step is below 1e-15
        for _ in range(NEWTON_MAX_ITERATIONS):
            f, a, _ = _closure(legs, pose[moving], q[moving])
            step = np.linalg.solve(a, f[..., None])[..., 0]
            pose[moving] -= step
            size = np.abs(step[:, :2]).max(axis=1) + design.platform_scale * np.abs(step[:, 2])
            moving = moving[size > NEWTON_TOLERANCE]  # NaN (diverged) stops too
            if not moving.size:
                break
        pose = pose.reshape(-1, 8, 3)
        offset = pose - nominal[:, None, :]
        out[begin : begin + len(nominal), 0] = np.hypot(offset[..., 0], offset[..., 1]).max(1)
        out[begin : begin + len(nominal), 1] = np.abs(offset[..., 2]).max(axis=1)
    return out

"""Compiled kernel: the edge stage of ``edges`` and ``auto`` (inlined into
:func:`._kernel_analysis.analyse_one`).

The interior points of the 12 box edges, each warm-started from the previous point of its
edge: X_prev + J_prev (dq - dq_prev), with the Adams-Bashforth corrections of the steps
before, then from the numpy path's start X0 + J dq, then by continuation from the nominal
pose (:func:`._kernel_legs.continuation`), as :mod:`._numpy_backend` does.
"""

from __future__ import annotations

import math

from ._kernel_layout import F_ORIDQ, F_POSDQ, P_EPS, P_SCALE
from ._kernel_legs import (
    continuation,
    jit_inline,
    newton,
    orientation_error,
    pose_distance,
    sincos_near,
    solve3,
)

# Adams-Bashforth weights of the third-order warm start along an edge.
AB3_0, AB3_1, AB3_2 = 23.0 / 12.0, 16.0 / 12.0, 5.0 / 12.0


@jit_inline
def edge_stage(
    params,
    kinds,
    nominal,
    trig_q,
    interior,
    n_inner,
    wanted,
    best,
    system_scratch,
    J0,
    joints,
    corners,
    edge,
    float_row,
    stats,
):
    """Interior edge points, warm started along each edge. nominal: (x0, y0, p0, sin p0,
    cos p0); wanted: (edges for position, edges for orientation); best: the maxima so far
    (position, orientation), updated with their dq into float_row. Returns (best position, best
    orientation, a point failed to converge)."""
    x0, y0, p0, sin_p, cos_p = nominal
    edges_position, edges_orientation = wanted
    best_pos, best_ori = best
    F, A, B, work = system_scratch
    q0, q, sq, cq, dq, sq0, cq0 = joints
    corner_pose, corner_a, corner_b, corner_unit, _ = corners
    prev_pose, prev_a, prev_b, prev_dq, prev_w, prev_w2 = edge
    scale = params[P_SCALE]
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
                    prev_dq[k] = corner_unit[start, k] * params[P_EPS + k]
                for k in range(9):
                    prev_a[k] = corner_a[start, k]
            for k in range(3):
                dq[k] = interior[row, k] * params[P_EPS + k]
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
                    params, kinds, q, sq, cq, sx, sy, sp, p0, sin_p, cos_p, F, A, B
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
                    params, kinds, q0, sq0, cq0, dq, nominal, F, A, B, work
                )
                stats[2] += steps
            if not accepted:
                return best_pos, best_ori, True
            if edges_position:
                position = math.sqrt((x - x0) ** 2 + (y - y0) ** 2)
                if position > best_pos:
                    best_pos = position
                    for k in range(3):
                        float_row[F_POSDQ + k] = dq[k]
            if edges_orientation:
                orientation = orientation_error(p - p0)
                if orientation > best_ori:
                    best_ori = orientation
                    for k in range(3):
                        float_row[F_ORIDQ + k] = dq[k]
            prev_pose[0] = x
            prev_pose[1] = y
            prev_pose[2] = p
            for k in range(9):
                prev_a[k] = A[k]
            for k in range(3):
                prev_b[k] = B[k]
                prev_dq[k] = dq[k]
    return best_pos, best_ori, False

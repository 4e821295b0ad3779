"""Direct kinematics with large joint errors: the continuation fallback (issue #9, point 7).

A 3-RPR with OA = 0.1 m, PB = 0.12 m and eps = 0.05 rad: at poses outside the base circle the
first-order start X0 + J dq lands too far from the solution for the assembly-mode test, though
the box is singularity-free (det A within 0.70-1.28 of its nominal value over the edges).
Every method used to answer no_convergence there; the values are now checked against the
closed-form 3-RPR solutions followed along the path.
"""

import functools
import math

import numpy as np
import pytest

from parerr_ros.accuracy import (
    Status,
    compiled_available,
    design_from_mapping,
    kinematics,
    local_max_errors,
    rpr_closed_form,
)
from parerr_ros.accuracy.box import box_edge_points, pose_errors

BACKENDS = ["numpy"] + (["compiled"] if compiled_available() else [])
POSE = np.array([0.14, -0.03, 0.1745])


def coarse_rpr():
    legs = []
    for angle in (210.0, 330.0, 90.0):
        unit = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
        legs.append(
            {
                "type": "RPR",
                "actuated": 0,
                "base": (0.1 * unit).tolist(),
                "platform": (0.12 * unit).tolist(),
            }
        )
    return design_from_mapping(
        {
            "name": "coarse-3rpr",
            "eps": 0.05,
            "legs": legs,
            "workspace": {"type": "disk", "center": [0.0, 0.0], "radius": 0.3},
        }
    )


@functools.cache
def _tracked_edges():
    return _tracked_closed_form(coarse_rpr(), POSE, box_edge_points(21))


def _tracked_closed_form(design, pose, unit_points, steps=1000):
    """Box-point poses by the closed form, each step the solution nearest the previous one."""
    q0 = kinematics.inverse_kinematics(design, pose)
    dq = unit_points * design.eps
    current = np.repeat(pose[None], len(dq), axis=0)
    for t in np.linspace(0.0, 1.0, steps + 1)[1:]:
        current = rpr_closed_form.rpr_closed_form_nearest(design, q0 + t * dq, current)
    return current


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("method", ["corners", "edges", "auto", "exhaustive"])
def test_issue_case_converges_to_the_tracked_closed_form(method, backend):
    if method == "exhaustive" and backend == "compiled":
        pytest.skip("exhaustive runs on numpy")
    design = coarse_rpr()
    result = local_max_errors(design, POSE, method, 21, backend=backend).record(0)
    assert result["status"] == "ok", result
    points = box_edge_points(21)
    tracked = _tracked_edges()
    position, orientation = pose_errors(tracked[None], POSE[None])
    if method == "corners":
        position, orientation = position[:, :8], orientation[:, :8]
    if method in ("exhaustive", "auto"):
        # exhaustive searches the whole box, auto refines the edge samples into the edges'
        # maxima: at least the sampled maxima, and attained where they say (tracked closed form)
        assert result["max_position_error"] >= position.max() * (1 - 1e-12)
        assert result["max_orientation_error"] >= orientation.max() * (1 - 1e-12)
        if method == "auto":
            worst = np.array(
                [result["position_worst_joint_errors"], result["orientation_worst_joint_errors"]]
            )
            at_worst = _tracked_closed_form(design, POSE, worst / design.eps)
            attained, _ = pose_errors(at_worst[None], POSE[None])
            _, attained_orientation = pose_errors(at_worst[None], POSE[None])
            assert attained[0, 0] == pytest.approx(result["max_position_error"], rel=1e-9)
            assert attained_orientation[0, 1] == pytest.approx(
                result["max_orientation_error"], rel=1e-9
            )
    else:
        assert result["max_position_error"] == pytest.approx(position.max(), rel=1e-9)
        assert result["max_orientation_error"] == pytest.approx(orientation.max(), rel=1e-9)
    # The box is singularity-free: det A keeps its sign and stays near its nominal value.
    q0 = kinematics.inverse_kinematics(design, POSE)
    _, a0, _ = kinematics.constraint_jacobians(design, POSE, q0)
    _, a, _ = kinematics.constraint_jacobians(design, tracked, q0 + points * design.eps)
    ratio = kinematics.det3(a) / kinematics.det3(a0)
    assert 0.6 < ratio.min() and ratio.max() < 1.4


@pytest.mark.slow
def test_backends_agree_outside_the_base_circle():
    if not compiled_available():
        pytest.skip("numba unavailable")
    design = coarse_rpr()
    grid = np.linspace(-0.3, 0.3, 13)
    poses = np.array([[x, y, phi] for x in grid for y in grid for phi in (0.0, 0.1745)])
    poses = poses[np.hypot(poses[:, 0], poses[:, 1]) > 0.1]
    for method in ("corners", "auto"):
        fast = local_max_errors(design, poses, method, 11, backend="compiled")
        reference = local_max_errors(design, poses, method, 11, backend="numpy")
        ok = (fast.status == Status.OK) & (reference.status == Status.OK)
        assert ok.mean() > 0.9
        unusable = (Status.SINGULAR, Status.NO_CONVERGENCE)
        differ = np.flatnonzero(fast.status != reference.status)
        assert all(fast.status[i] in unusable and reference.status[i] in unusable for i in differ)
        for name in ("max_position_error", "max_orientation_error"):
            np.testing.assert_allclose(
                getattr(fast, name)[ok], getattr(reference, name)[ok], rtol=1e-9, atol=0
            )


def test_continuation_equals_newton_where_newton_converges(rpr, prr):
    for design in (rpr, prr):
        pose = np.array([0.01, -0.02, 0.1])
        q0 = kinematics.inverse_kinematics(design, pose)
        dq = box_edge_points(5) * design.eps
        newton, converged = kinematics.direct_kinematics_newton(design, q0 + dq, pose + 0.0 * dq)
        path, ok = kinematics.direct_kinematics_continuation(design, q0, dq, pose)
        assert converged.all() and ok.all()
        np.testing.assert_allclose(path, newton, rtol=0, atol=1e-13)


def test_continuation_does_not_cross_a_type2_singularity():
    design = coarse_rpr()
    pose = np.array([0.0, 0.0, 0.0])
    q0 = kinematics.inverse_kinematics(design, pose)
    _, a0, _ = kinematics.constraint_jacobians(design, pose, q0)
    mode = np.sign(kinematics.det3(a0))
    # Joint errors that carry the platform far: whatever is reached keeps the nominal sign.
    dq = np.array([[1.0, -1.0, 1.0], [-1.0, 1.0, 1.0], [1.0, 1.0, -1.0]]) * 0.6
    poses, ok = kinematics.direct_kinematics_continuation(design, q0, dq, pose)
    _, a, _ = kinematics.constraint_jacobians(design, poses, q0 + dq)
    signs = np.sign(kinematics.det3(a))
    assert np.all(signs[ok] == mode)

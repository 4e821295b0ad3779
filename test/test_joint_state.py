"""JointState input: joint readings to poses (the direct kinematics), reading checks, the
JointState CDR reader, and the node's ``~/joint_pose_error`` answers.

The direct kinematics is checked against an independent one: the paper robots' closure
equations written here from docs/robots.md (not from the package's leg models), solved by
scipy's least squares from a grid of starts, and against poses known by construction (the
readings are the inverse kinematics of a chosen pose, again written here).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from parerr_ros.accuracy import Status
from parerr_ros.accuracy.joint_readings import (
    JointPoseSolver,
    check_joint_readings,
    joint_reading_text,
)

ALPHA = np.radians([210.0, 330.0, 90.0])
RADIAL = np.stack([np.cos(ALPHA), np.sin(ALPHA)], axis=-1)  # e_i
TANGENT = np.stack([-np.sin(ALPHA), np.cos(ALPHA)], axis=-1)  # t_i
BASE = 0.35 * RADIAL
PLATFORM = 0.1 * RADIAL
LINK = 0.4


def platform_points(pose):
    x, y, phi = pose
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[x + c * px - s * py, y + s * px + c * py] for px, py in PLATFORM])


def rpr_joints(pose):
    """robots.md: q_i = direction angle of A_i -> B_i."""
    d = platform_points(pose) - BASE
    return np.arctan2(d[:, 1], d[:, 0])


def prr_joints(pose):
    """robots.md: q_i = (C_i - A_i).u_i + mode sqrt(L^2 - ((C_i - A_i).e_i)^2), mode -1."""
    d = platform_points(pose) - BASE
    along = np.sum(d * TANGENT, axis=1)
    across = np.sum(d * RADIAL, axis=1)
    return along - np.sqrt(LINK**2 - across**2)


def rpr_residual(pose, q):
    d = platform_points(pose) - BASE
    return d[:, 0] * np.sin(q) - d[:, 1] * np.cos(q)


def prr_residual(pose, q):
    r = platform_points(pose) - (BASE + q[:, None] * TANGENT)
    return np.hypot(r[:, 0], r[:, 1]) - LINK


ROBOTS = {"paper-3rpr": (rpr_joints, rpr_residual), "paper-3prr": (prr_joints, prr_residual)}


def all_solutions(residual, q):
    """Every direct-kinematics solution scipy finds from a grid of starts (distinct ones)."""
    found = []
    for x in np.linspace(-0.3, 0.3, 5):
        for y in np.linspace(-0.3, 0.3, 5):
            for phi in np.linspace(-math.pi, math.pi, 8, endpoint=False):
                fit = least_squares(residual, [x, y, phi], args=(q,), xtol=1e-15, ftol=1e-15)
                if np.max(np.abs(fit.fun)) < 1e-11:
                    pose = fit.x.copy()
                    pose[2] = math.remainder(pose[2], 2 * math.pi)
                    if all(np.max(np.abs(pose - other)) > 1e-7 for other in found):
                        found.append(pose)
    return found


def random_poses(design, count, seed):
    rng = np.random.default_rng(seed)
    poses = []
    while len(poses) < count:
        x, y = rng.uniform(-0.2, 0.2, 2)
        if design.workspace.contains(np.array([[x, y]]))[0] and abs(x) + abs(y) < 0.2:
            poses.append([x, y, rng.uniform(-0.15, 0.15)])
    return np.array(poses)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_poses_from_readings_are_the_poses_the_readings_came_from(name, request):
    design = request.getfixturevalue("rpr" if name == "paper-3rpr" else "prr")
    joints, residual = ROBOTS[name]
    solver = JointPoseSolver(design)
    poses = random_poses(design, 12, seed=1)
    q = np.array([joints(pose) for pose in poses])
    solved, found = solver.solve(q)  # no start: continuation from the home pose
    assert found.all()
    np.testing.assert_allclose(solved, poses, rtol=0, atol=1e-10)
    for pose, readings in zip(solved, q, strict=True):
        assert np.max(np.abs(residual(pose, readings))) < 1e-12  # the independent closure


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_the_other_assembly_modes_are_not_taken(name, request):
    """scipy finds every solution; started at any other one, the solver still returns the pose
    of the readings (the home pose's assembly mode, the design's working modes)."""
    design = request.getfixturevalue("rpr" if name == "paper-3rpr" else "prr")
    joints, residual = ROBOTS[name]
    solver = JointPoseSolver(design)
    pose = np.array([0.03, -0.02, 0.08])
    q = joints(pose)
    solutions = all_solutions(residual, q)
    others = [s for s in solutions if np.max(np.abs(s - pose)) > 1e-7]
    assert any(np.max(np.abs(s - pose)) < 1e-9 for s in solutions)
    assert others, "the closure should have more than one solution"
    for other in others:
        solved, found = solver.solve(q, start=other)
        assert found
        np.testing.assert_allclose(solved, pose, rtol=0, atol=1e-10)


def test_a_stream_of_readings_is_tracked_from_the_last_pose(prr):
    solver = JointPoseSolver(prr)
    path = np.column_stack(
        [np.linspace(-0.05, 0.05, 40), np.linspace(0.02, -0.03, 40), np.linspace(0, 0.1, 40)]
    )
    last = None
    for pose in path:
        solved, found = solver.solve(prr_joints(pose), start=last)
        assert found
        np.testing.assert_allclose(solved, pose, rtol=0, atol=1e-10)
        last = solved


def test_revolute_readings_a_turn_apart_give_the_same_pose(rpr):
    solver = JointPoseSolver(rpr)
    pose = np.array([0.02, 0.04, -0.05])
    q = rpr_joints(pose) + np.array([2 * math.pi, 0.0, -2 * math.pi])
    solved, found = solver.solve(q)
    assert found
    np.testing.assert_allclose(solved, pose, rtol=0, atol=1e-10)


def test_readings_with_no_pose_are_not_found(prr):
    solver = JointPoseSolver(prr)
    # Within the stroke, but the three sliders far apart: no link closes.
    solved, found = solver.solve(np.array([0.25, -0.45, 0.25]))
    assert not found and np.all(np.isnan(solved))


def test_reading_checks(prr):
    low, high = prr.legs[1].joint_limits
    q = np.array(
        [
            [0.0, 0.0, 0.0],
            [math.nan, 0.0, 0.0],
            [0.0, high + 1e-6, 0.0],
            [0.0, 0.0, low - 1.0],
            [0.0, high + 1.0, math.inf],  # a non-finite reading outranks a limit
        ]
    )
    status, leg = check_joint_readings(prr, q)
    assert status.tolist() == [Status.OK, Status.INVALID, Status.UNREACHABLE, Status.UNREACHABLE, 3]
    assert leg.tolist() == [-1, 0, 1, 2, 2]
    assert "joint 2 reading" in joint_reading_text(prr, Status.UNREACHABLE, 1, high + 1e-6)
    assert "outside its limits" in joint_reading_text(prr, Status.UNREACHABLE, 1, high + 1e-6)
    assert "NaN or infinite" in joint_reading_text(prr, Status.INVALID, 0, math.nan)

"""Kinematics checked against independent computations: round trips, finite differences,
a closed form, numpy's solver and scipy's fsolve."""

import re

import numpy as np
import pytest
from scipy.optimize import fsolve
from support import actuated_prismatic_rpr, mixed_design

from parerr_ros.accuracy import kinematics, rpr_closed_form
from parerr_ros.accuracy.legs import LegGeometry
from parerr_ros.accuracy.workspace import grid_points


def _sample_poses(design, phi, count, seed=0):
    xs, ys, inside = grid_points(design.workspace, 0.01)
    gx, gy = np.meshgrid(xs, ys)
    rng = np.random.default_rng(seed)
    pick = rng.choice(inside.sum(), size=count, replace=False)
    return np.column_stack([gx[inside][pick], gy[inside][pick], np.full(count, phi)])


@pytest.fixture(params=["paper-3rpr", "paper-3prr", "mixed", "rpr-prismatic"])
def any_design(request, rpr, prr):
    return {
        "paper-3rpr": rpr,
        "paper-3prr": prr,
        "mixed": mixed_design(),
        "rpr-prismatic": actuated_prismatic_rpr(),
    }[request.param]


def test_inverse_then_direct_round_trip(any_design):
    """IK(DKP(q)) = q to 1e-12, with DKP solved from a perturbed start."""
    poses = _sample_poses(any_design, 0.1, 50)
    q = kinematics.inverse_kinematics(any_design, poses)
    assert np.all(np.isfinite(q))
    rng = np.random.default_rng(1)
    q_moved = q + rng.uniform(-1, 1, q.shape) * any_design.eps
    start = poses + rng.normal(0, 1e-4, poses.shape)
    solved, converged = kinematics.direct_kinematics_newton(any_design, q_moved, start)
    assert converged.all()
    back = kinematics.inverse_kinematics(any_design, solved)
    np.testing.assert_allclose(back, q_moved, rtol=0, atol=1e-12)


def test_constraint_jacobians_match_finite_differences(any_design):
    poses = _sample_poses(any_design, 0.2, 10)
    q = kinematics.inverse_kinematics(any_design, poses)
    _, a_matrix, b_diagonal = kinematics.constraint_jacobians(any_design, poses, q)
    step = 1e-7
    for k in range(3):
        delta = np.zeros(3)
        delta[k] = step
        numeric = (
            kinematics.closure_residual(any_design, poses + delta, q)
            - kinematics.closure_residual(any_design, poses - delta, q)
        ) / (2 * step)
        np.testing.assert_allclose(a_matrix[..., k], numeric, atol=1e-8)
        numeric_q = (
            kinematics.closure_residual(any_design, poses, q + delta)
            - kinematics.closure_residual(any_design, poses, q - delta)
        ) / (2 * step)
        np.testing.assert_allclose(b_diagonal[:, k], numeric_q[:, k], atol=1e-8)


def test_forward_jacobian_matches_direct_kinematics_differences(any_design):
    """J = -A^-1 B against central differences of the direct kinematics."""
    poses = _sample_poses(any_design, 0.0, 5)
    q = kinematics.inverse_kinematics(any_design, poses)
    _, a_matrix, b_diagonal = kinematics.constraint_jacobians(any_design, poses, q)
    jacobian = kinematics.forward_jacobian(a_matrix, b_diagonal)
    step = 1e-6
    for k in range(3):
        delta = np.zeros(3)
        delta[k] = step
        plus, _ = kinematics.direct_kinematics_newton(any_design, q + delta, poses)
        minus, _ = kinematics.direct_kinematics_newton(any_design, q - delta, poses)
        np.testing.assert_allclose(
            jacobian[..., k], (plus - minus) / (2 * step), rtol=1e-6, atol=1e-7
        )


def test_solve3_matches_numpy():
    rng = np.random.default_rng(3)
    m = rng.normal(size=(100, 3, 3))
    b = rng.normal(size=(100, 3))
    np.testing.assert_allclose(
        kinematics.solve3(m, b), np.linalg.solve(m, b[..., None])[..., 0], rtol=1e-9
    )
    np.testing.assert_allclose(kinematics.det3(m), np.linalg.det(m), rtol=1e-9)


def test_rpr_closed_form_agrees_with_newton(rpr):
    for phi in rpr.orientations:
        poses = _sample_poses(rpr, phi, 200, seed=4)
        q = kinematics.inverse_kinematics(rpr, poses)
        rng = np.random.default_rng(5)
        q_moved = q + rng.choice([-1.0, 1.0], q.shape) * rpr.eps
        closed = rpr_closed_form.rpr_closed_form_nearest(rpr, q_moved, poses)
        newton, converged = kinematics.direct_kinematics_newton(rpr, q_moved, poses)
        assert converged.all()
        np.testing.assert_allclose(closed, newton, rtol=0, atol=1e-12)
        # Both roots solve the closure equations; the other root is a different assembly.
        both = rpr_closed_form.rpr_closed_form_solutions(rpr, q_moved)
        for root in range(2):
            residual = kinematics.closure_residual(rpr, both[:, root], q_moved)
            assert np.nanmax(np.abs(residual)) < 1e-12


def test_newton_agrees_with_fsolve_on_the_3prr(prr):
    """scipy's MINPACK hybrid solver as an independent direct kinematics."""
    poses = _sample_poses(prr, 0.17453292519943295, 8, seed=6)
    q = kinematics.inverse_kinematics(prr, poses)
    q_moved = q + np.array([1.0, -1.0, 1.0]) * prr.eps
    newton, converged = kinematics.direct_kinematics_newton(prr, q_moved, poses)
    assert converged.all()
    for n in range(len(poses)):
        reference = fsolve(
            lambda x, n=n: kinematics.closure_residual(prr, x, q_moved[n]), poses[n], xtol=1e-13
        )
        np.testing.assert_allclose(newton[n], reference, rtol=0, atol=1e-13)


@pytest.mark.parametrize("kind", [("RPP", 0), ("RRR", 1), ("PRR", 2)])
def test_an_unknown_leg_kind_is_an_error_naming_it(kind):
    """Every leg model dispatches on the kind; an unknown one must not be computed as the
    last model in the list (RRR)."""
    with pytest.raises(ValueError, match=re.escape(repr(kind))):
        LegGeometry(kind=kind, base=np.zeros(2), platform=np.array([0.1, 0.0]))

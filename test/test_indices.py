"""Classic indices (first-order estimate, conditioning) against independent computations."""

import dataclasses
import json
import math

import numpy as np
import pytest

from parerr_ros.accuracy import Status, kinematics, load_design, local_max_errors
from parerr_ros.cli import main
from parerr_ros.maps import (
    classic_indices,
    compare_summary,
    compute_error_map,
    format_comparison,
    index_map,
    singularity_grids,
    type1_points,
)

POSES = {
    "paper-3rpr": [(0.0, 0.0), (0.1, 0.05), (-0.15, -0.12), (0.05, 0.2), (0.2, -0.1)],
    "paper-3prr": [(0.0, 0.0), (0.1, 0.02), (-0.1, -0.1), (0.0, 0.2), (0.15, -0.1)],
}


def fd_jacobian(design, pose, h=1e-7):
    """J = (dq/dX)^-1 with dq/dX from central differences of the inverse kinematics."""
    inverse = np.empty((3, 3))
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        plus = kinematics.inverse_kinematics(design, (pose + step)[None])[0]
        minus = kinematics.inverse_kinematics(design, (pose - step)[None])[0]
        inverse[:, k] = (plus - minus) / (2 * h)
    return np.linalg.inv(inverse)


def brute_force_first_order(design, jacobian):
    """max over all 8 corners, written out with explicit loops."""
    best_position = best_orientation = 0.0
    for s1 in (-1, 1):
        for s2 in (-1, 1):
            for s3 in (-1, 1):
                dq = np.array([s1, s2, s3]) * design.eps
                dx = jacobian @ dq
                best_position = max(best_position, math.hypot(dx[0], dx[1]))
                best_orientation = max(best_orientation, abs(dx[2]))
    return best_position, best_orientation


@pytest.mark.parametrize("name", ["paper-3rpr", "paper-3prr"])
@pytest.mark.parametrize("phi_deg", [0.0, 10.0])
def test_first_order_and_condition_match_finite_differences(name, phi_deg):
    design = load_design(name)
    poses = np.array([(x, y, math.radians(phi_deg)) for x, y in POSES[name]])
    values = classic_indices(design, poses)
    length = design.platform_scale
    for index, pose in enumerate(poses):
        jacobian = fd_jacobian(design, pose)
        np.testing.assert_allclose(values.jacobian[index], jacobian, rtol=1e-5, atol=1e-9)
        position, orientation = brute_force_first_order(design, jacobian)
        assert values.first_order_position[index] == pytest.approx(position, rel=1e-6)
        assert values.first_order_orientation[index] == pytest.approx(orientation, rel=1e-6)
        # Same joint type on all legs: the column scaling does not change cond.
        homogenised = np.diag([1.0, 1.0, length]) @ jacobian
        assert values.condition[index] == pytest.approx(np.linalg.cond(homogenised), rel=1e-5)
        assert values.dexterity[index] == pytest.approx(1 / np.linalg.cond(homogenised), rel=1e-5)
        assert values.condition_position[index] == pytest.approx(
            np.linalg.cond(jacobian[:2]), rel=1e-5
        )


def test_orientation_estimate_is_the_sum_of_absolute_row_entries(prr):
    values = classic_indices(prr, np.array([[0.05, 0.02, 0.1]]))
    row = values.jacobian[0, 2]
    assert values.first_order_orientation[0] == pytest.approx(np.sum(np.abs(row) * prr.eps))


def test_corner_maximum_bounds_the_whole_box(rpr):
    """The linear model's maximum over the box is at a corner (convexity, see the docstring)."""
    rng = np.random.default_rng(7)
    values = classic_indices(rpr, np.array([[0.12, -0.05, 0.0]]))
    jacobian = values.jacobian[0]
    samples = rng.uniform(-1, 1, size=(20000, 3)) * rpr.eps
    samples[:200] = np.sign(samples[:200]) * rpr.eps  # some corners too
    dx = samples @ jacobian.T
    assert np.hypot(dx[:, 0], dx[:, 1]).max() <= values.first_order_position[0] * (1 + 1e-12)
    assert np.abs(dx[:, 2]).max() <= values.first_order_orientation[0] * (1 + 1e-12)
    assert np.hypot(dx[:, 0], dx[:, 1]).max() == pytest.approx(values.first_order_position[0])


@pytest.mark.parametrize("name", ["paper-3rpr", "paper-3prr"])
def test_first_order_converges_to_exact_for_small_eps(name):
    """The estimate is the first-order term of the exact maximum: the gap shrinks with eps."""
    design = load_design(name)
    poses = np.array([(x, y, 0.0) for x, y in POSES[name]])
    gaps = []
    for scale in (1.0, 1e-2):
        small = dataclasses.replace(design, eps=design.eps * scale)
        exact = local_max_errors(small, poses, "edges")
        estimate = classic_indices(small, poses)
        assert (exact.status == Status.OK).all()
        gaps.append(np.abs(estimate.first_order_position / exact.max_position_error - 1).max())
    assert gaps[1] < 0.05 * gaps[0] + 1e-9


def test_unreachable_poses_give_nan(prr):
    values = classic_indices(prr, np.array([[0.5, 0.5, 0.0], [0.0, 0.0, 0.0]]))
    assert np.isnan(values.first_order_position[0]) and np.isnan(values.condition[0])
    assert np.isfinite(values.first_order_position[1]) and values.condition[1] >= 1.0


def _ranks(values):
    order = np.argsort(values, kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(len(values))
    return ranks


@pytest.mark.process
def test_compare_cli_numbers_match_an_independent_computation(tmp_path, capsys):
    out = tmp_path / "cmp"
    argv = ["compare", "--robot", "paper-3rpr", "--phi-deg", "10", "--step", "0.03"]
    assert main([*argv, "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary == json.loads((out / "compare.json").read_text())
    assert (out / "compare.png").stat().st_size > 0
    grids = np.load(out / "compare.npz")
    design = load_design("paper-3rpr")
    ok = grids["status"] == Status.OK
    rows, cols = np.nonzero(ok)
    assert summary["n_ok"] == rows.size > 50

    first_order, exact, dexterity = [], [], []
    for row, col in zip(rows, cols, strict=True):
        pose = np.array([grids["xs"][col], grids["ys"][row], math.radians(10)])
        jacobian = fd_jacobian(design, pose)
        position, _ = brute_force_first_order(design, jacobian)
        first_order.append(position)
        dexterity.append(1 / np.linalg.cond(np.diag([1, 1, design.platform_scale]) @ jacobian))
        exact.append(local_max_errors(design, pose).max_position_error[0])
    first_order, exact, dexterity = map(np.array, (first_order, exact, dexterity))
    np.testing.assert_allclose(grids["first_order_position"][ok], first_order, rtol=1e-5)
    np.testing.assert_allclose(grids["max_position_error"][ok], exact, rtol=1e-12)
    np.testing.assert_allclose(grids["dexterity"][ok], dexterity, rtol=1e-5)

    relative = first_order / exact - 1
    stats = summary["relative_error_position"]
    assert stats["min"] == pytest.approx(relative.min(), rel=1e-3, abs=1e-9)
    assert stats["max"] == pytest.approx(relative.max(), rel=1e-3, abs=1e-9)
    worst = np.argmin(relative)
    assert (stats["min_at"]["x"], stats["min_at"]["y"]) == pytest.approx(
        (grids["xs"][cols[worst]], grids["ys"][rows[worst]])
    )
    rho = np.corrcoef(_ranks(dexterity), _ranks(exact))[0, 1]
    assert summary["spearman"]["dexterity_vs_exact_position"] == pytest.approx(rho, abs=1e-6)
    best = np.argmax(dexterity)
    assert summary["best_dexterity"]["x"] == pytest.approx(grids["xs"][cols[best]])
    assert summary["best_dexterity"]["exact_position_error"] == pytest.approx(exact[best])
    assert summary["exact_position_error"]["min"] == pytest.approx(exact.min())


def test_compare_text_names_the_findings(capsys):
    assert main(["compare", "--robot", "paper-3prr", "--phi-deg", "0", "--step", "0.04"]) == 0
    out = capsys.readouterr().out
    assert "under-estimates" in out and "Spearman" in out and "best dexterity" in out
    assert "µm" in out and "deg" in out


def test_summary_of_a_map_without_ok_poses(prr):
    error_map = compute_error_map(prr, 0.0, 0.05)
    error_map.status[error_map.status == Status.OK] = Status.UNREACHABLE
    summary = compare_summary(index_map(error_map, prr))
    assert summary["n_ok"] == 0 and summary["findings"] == ["no analysable pose in the map"]
    assert "0 of" in format_comparison(summary)
    json.dumps(summary)


def test_rpr_type1_points_lie_on_its_type2_circle(rpr):
    for phi_deg, radius in ((0.0, 0.25), (10.0, 0.2521)):
        points = type1_points(rpr, math.radians(phi_deg))
        assert points.shape == (3, 2)
        np.testing.assert_allclose(np.hypot(points[:, 0], points[:, 1]), radius, atol=5e-5)
    # The Type 2 measure changes sign across that circle, and not inside the workspace.
    xs = np.linspace(-0.3, 0.3, 121)
    type2, type1 = singularity_grids(rpr, 0.0, xs, xs)
    gx, gy = np.meshgrid(xs, xs)
    radius = np.hypot(gx, gy)
    inside, outside = type2[radius < 0.245], type2[(radius > 0.255) & (radius < 0.3)]
    assert np.all(np.sign(inside) == np.sign(inside[0]))
    assert np.all(np.sign(outside) == -np.sign(inside[0]))
    assert (type1 > 0).all()  # RPR legs: isolated Type 1 points only


def test_prr_type1_loci_are_the_workspace_edges_at_phi_0(prr):
    xs = np.linspace(-0.35, 0.35, 141)
    _, type1 = singularity_grids(prr, 0.0, xs, xs)
    gx, gy = np.meshgrid(xs, xs)
    inside = prr.workspace.contains(np.stack([gx, gy], axis=-1))
    assert (type1[inside] > 0).all()
    # Just below the lower edge (y = -0.15) the leg parallel to it can no longer reach.
    row = np.argmin(np.abs(xs + 0.155))
    col = np.argmin(np.abs(xs))
    assert type1[row, col].min() == 0.0
    assert type1_points(prr, 0.0).shape == (0, 2)

"""The four error methods against each other, a brute-force reference and synthetic designs."""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import fsolve

from parerr_ros.accuracy import Status, kinematics, load_design, local_max_errors, rpr_closed_form
from parerr_ros.accuracy.box import box_corners, box_edge_points
from parerr_ros.accuracy.workspace import grid_points

DATA = Path(__file__).parent / "data"


def _random_workspace_poses(design, phi, count, seed):
    xs, ys, inside = grid_points(design.workspace, 0.004)
    gx, gy = np.meshgrid(xs, ys)
    pick = np.random.default_rng(seed).choice(inside.sum(), size=count, replace=False)
    return np.column_stack([gx[inside][pick], gy[inside][pick], np.full(count, phi)])


@pytest.mark.parametrize("phi", [0.0, math.radians(10.0)])
@pytest.mark.parametrize("method", ["corners", "auto"])
def test_corner_and_auto_maxima_never_below_exhaustive(paper_design, phi, method):
    poses = _random_workspace_poses(paper_design, phi, 6, seed=11)
    fast = local_max_errors(paper_design, poses, method)
    slow = local_max_errors(paper_design, poses, "exhaustive")
    ok = (fast.status == Status.OK) & (slow.status == Status.OK)
    assert ok.sum() >= 5
    assert np.all(fast.max_position_error[ok] >= slow.max_position_error[ok] * (1 - 1e-9))
    assert np.all(fast.max_orientation_error[ok] >= slow.max_orientation_error[ok] * (1 - 1e-9))


def test_corner_maxima_match_brute_force_fsolve(prr):
    """Corner maxima recomputed with scipy's fsolve from the nominal pose, one corner at a time."""
    poses = _random_workspace_poses(prr, math.radians(10.0), 5, seed=3)
    result = local_max_errors(prr, poses, "corners")
    for n, pose in enumerate(poses):
        q0 = kinematics.inverse_kinematics(prr, pose)
        solutions = [
            fsolve(
                lambda x, q=q0 + corner * prr.eps: kinematics.closure_residual(prr, x, q),
                pose,
                xtol=1e-13,
            )
            for corner in box_corners()
        ]
        offsets = np.array(solutions) - pose
        assert result.max_position_error[n] == pytest.approx(
            np.hypot(offsets[:, 0], offsets[:, 1]).max(), rel=1e-9
        )
        assert result.max_orientation_error[n] == pytest.approx(
            np.abs(offsets[:, 2]).max(), rel=1e-8
        )


def test_3rpr_corner_maxima_match_closed_form(rpr):
    """Corner maxima with the paper's analytic direct kinematics (nearest of two solutions)."""
    poses = _random_workspace_poses(rpr, 0.0, 40, seed=5)
    result = local_max_errors(rpr, poses, "corners")
    q0 = kinematics.inverse_kinematics(rpr, poses)
    corners = box_corners() * rpr.eps
    solved = rpr_closed_form.rpr_closed_form_nearest(
        rpr, q0[:, None] + corners, np.repeat(poses[:, None], 8, 1)
    )
    offsets = solved - poses[:, None]
    np.testing.assert_allclose(
        result.max_position_error, np.hypot(offsets[..., 0], offsets[..., 1]).max(1), rtol=1e-9
    )
    np.testing.assert_allclose(
        result.max_orientation_error, np.abs(offsets[..., 2]).max(1), rtol=1e-9
    )


def test_worst_joint_errors_reproduce_the_maxima(paper_design):
    poses = _random_workspace_poses(paper_design, 0.0, 20, seed=8)
    result = local_max_errors(paper_design, poses, "edges", 5)
    q0 = kinematics.inverse_kinematics(paper_design, poses)
    for dq, expected, which in (
        (result.position_worst_joint_errors, result.max_position_error, "position"),
        (result.orientation_worst_joint_errors, result.max_orientation_error, "orientation"),
    ):
        solved, converged = kinematics.direct_kinematics_newton(paper_design, q0 + dq, poses)
        assert converged.all()
        offset = solved - poses
        value = (
            np.hypot(offset[:, 0], offset[:, 1]) if which == "position" else np.abs(offset[:, 2])
        )
        np.testing.assert_allclose(value, expected, rtol=1e-10)
    assert np.all(np.abs(result.position_worst_joint_errors) <= paper_design.eps * (1 + 1e-12))


def test_edges_include_every_edge_point_once():
    points = box_edge_points(21)
    assert points.shape == (8 + 12 * 19, 3)
    assert len(np.unique(points.round(12), axis=0)) == len(points)
    on_edge = np.sum(np.isclose(np.abs(points), 1.0), axis=1) >= 2
    assert on_edge.all()


@pytest.mark.parametrize("which", ["position", "orientation"])
def test_synthetic_maximum_inside_an_edge(which):
    """Designs found by random search whose true maximum lies inside a box edge.

    Corners miss it, edges and auto find it, exhaustive search (grid + L-BFGS-B) confirms it.
    """
    design = load_design(DATA / f"synthetic_edge_{'pos' if which == 'position' else 'ori'}.yaml")
    pose = np.array(
        [
            {
                "position": [0.014216318252886356, -0.06675437233747356],
                "orientation": [-0.02087917854101988, 0.0670110612286079],
            }[which]
            + [design.orientations[0]]
        ]
    )
    results = {
        m: local_max_errors(design, pose, m, 21) for m in ("corners", "edges", "auto", "exhaustive")
    }
    value = {m: getattr(r, f"max_{which}_error")[0] for m, r in results.items()}
    assert all(r.status[0] == Status.OK for r in results.values())
    assert value["edges"] > value["corners"] * (1 + 1e-4)
    # auto refines the best samples into the edge's maximum (test_edge_maxima checks it
    # against a dense scan); the paper's 21 points per edge are close below it
    assert value["auto"] >= value["edges"]
    assert value["exhaustive"] >= value["edges"] * (1 - 1e-12)
    assert value["edges"] == pytest.approx(value["exhaustive"], rel=1e-5)
    assert value["auto"] == pytest.approx(value["exhaustive"], rel=1e-7)
    worst = getattr(results["edges"], f"{which}_worst_joint_errors")[0] / design.eps
    assert np.sum(np.isclose(np.abs(worst), 1.0)) == 2  # two joints at a limit: an edge point
    text = results["auto"].method_description(0)
    assert f"{which}=edges_refined" in text


def test_auto_uses_corners_where_the_paper_says_corners_suffice(prr):
    poses = _random_workspace_poses(prr, 0.0, 50, seed=2)
    result = local_max_errors(prr, poses, "auto")
    # 3-PRR: direction variation far below 1 deg and no wrench meeting at P (paper IV.B).
    assert np.all(result.position_method[result.status == Status.OK] == 1)
    assert np.nanmax(np.degrees(result.direction_variation)) < 0.1

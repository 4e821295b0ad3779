"""The facts Briot & Bonev state about their two robots, recomputed with our core."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from parerr_ros.accuracy import Status, kinematics
from parerr_ros.accuracy.workspace import distance_to_segment
from parerr_ros.maps import compute_error_map

TEN_DEG = math.radians(10.0)


def _type2_along_ray(design, phi, angle):
    def measure(radius):
        pose = np.array([radius * math.cos(angle), radius * math.sin(angle), phi])
        q = kinematics.inverse_kinematics(design, pose)
        _, a_matrix, _ = kinematics.constraint_jacobians(design, pose, q)
        return float(kinematics.type2_measure(design, a_matrix))

    return measure


@pytest.mark.parametrize(("phi", "paper_radius"), [(0.0, 0.25), (TEN_DEG, 0.2521)])
def test_3rpr_type2_circle_radius(rpr, phi, paper_radius):
    """Zero of det A along rays from O: a circle of the paper's radius at both orientations."""
    formula = math.sqrt(0.35**2 + 0.1**2 - 2 * 0.35 * 0.1 * math.cos(phi))
    for angle in np.linspace(0.0, 2 * math.pi, 13)[:-1] + 0.1:
        radius = brentq(_type2_along_ray(rpr, phi, angle), 0.2, 0.3, xtol=1e-14)
        assert radius == pytest.approx(formula, abs=1e-9)
        assert radius == pytest.approx(paper_radius, abs=5e-5)  # paper gives 4 decimals


def test_3rpr_type2_everywhere_at_73_4_degrees(rpr):
    phi = math.acos(0.1 / 0.35)
    assert math.degrees(phi) == pytest.approx(73.4, abs=0.05)
    rng = np.random.default_rng(0)
    poses = np.column_stack(
        [rng.uniform(-0.2, 0.2, 50), rng.uniform(-0.2, 0.2, 50), np.full(50, phi)]
    )
    q = kinematics.inverse_kinematics(rpr, poses)
    _, a_matrix, _ = kinematics.constraint_jacobians(rpr, poses, q)
    assert np.abs(kinematics.type2_measure(rpr, a_matrix)).max() < 1e-12


def test_3rpr_type1_points_lie_on_the_type2_circle(rpr):
    """A_i = B_i: the platform point B_i sits on the base joint; the pose is on the circle."""
    for phi in (0.0, TEN_DEG):
        for leg in rpr.legs:
            centre = leg.base - kinematics.rotation_apply(np.array(phi), leg.platform[None])[0]
            formula = math.sqrt(0.35**2 + 0.1**2 - 2 * 0.35 * 0.1 * math.cos(phi))
            assert np.hypot(*centre) == pytest.approx(formula, abs=1e-12)


@pytest.fixture(scope="module")
def paper_maps(rpr, prr):
    return {
        (design.name, phi): compute_error_map(design, phi, 0.005, "auto")
        for design in (rpr, prr)
        for phi in (0.0, TEN_DEG)
    }


@pytest.mark.parametrize("phi", [0.0, TEN_DEG])
def test_paper_workspaces_are_free_of_singularities(prr, paper_maps, phi):
    """Every 3-RPR node is analysable; the 3-PRR only loses a thin boundary band at 10 deg."""
    rpr_map = paper_maps[("paper-3rpr", phi)]
    assert np.all(rpr_map.status[rpr_map.status != 255] == Status.OK)
    prr_map = paper_maps[("paper-3prr", phi)]
    inside = prr_map.status != 255
    lost = inside & (prr_map.status != Status.OK)
    if phi == 0.0:
        assert not lost.any()
    else:
        assert set(np.unique(prr_map.status[lost])) <= {Status.UNREACHABLE, Status.SINGULAR}
        assert _distance_to_boundary(prr, prr_map)[lost].max() < 0.01
        assert lost.sum() < 0.02 * inside.sum()


def _distance_to_boundary(prr, error_map):
    gx, gy = np.meshgrid(error_map.xs, error_map.ys)
    vertices = prr.workspace.vertices
    return np.min(
        [distance_to_segment(gx, gy, *vertices[i], *vertices[(i + 1) % 3]) for i in range(3)],
        axis=0,
    )


@pytest.mark.parametrize("phi", [0.0, TEN_DEG])
def test_3prr_position_error_about_11_to_17_um(prr, paper_maps, phi):
    """The paper reads "from about 11 um to 17 um" off its contour plots (Figs. 15, 16).

    Tolerance: contour labels are read to about 1 um, and a plot shows the bulk of the
    workspace, not the thin band along the triangle's edges where a leg nears its Type 1
    (perpendicular to its guide) and the error changes fast. So: the 5th-95th percentile band
    of the map lies within [10, 18] um and spans at least half of the stated 6 um range, and
    every node at least 1 cm inside the boundary lies within [9, 18] um.
    """
    error_map = paper_maps[("paper-3prr", phi)]
    ok = error_map.status == Status.OK
    micrometres = error_map.max_position_error[ok] * 1e6
    low, high = np.percentile(micrometres, [5, 95])
    assert 10.0 <= low and high <= 18.0
    assert high - low >= 3.0
    interior = ok & (_distance_to_boundary(prr, error_map) >= 0.01)
    assert 9.0 <= error_map.max_position_error[interior].min() * 1e6
    assert error_map.max_position_error[interior].max() * 1e6 <= 18.0
    # "only slightly larger than the input errors eps = 10 um" in the bulk.
    assert np.median(micrometres) == pytest.approx(12.7, abs=1.0)


@pytest.mark.parametrize("phi", [0.0, TEN_DEG])
def test_3prr_orientation_error_nearly_constant_and_virtually_zero(paper_maps, phi):
    prr_map = paper_maps[("paper-3prr", phi)]
    rpr_map = paper_maps[("paper-3rpr", phi)]
    degrees = np.degrees(prr_map.max_orientation_error[prr_map.status == Status.OK])
    assert degrees.max() < 0.01  # virtually zero: below a hundredth of a degree everywhere
    # Nearly constant: the 5th-95th percentile ratio is small, unlike the 3-RPR's.
    rpr_degrees = np.degrees(rpr_map.max_orientation_error[rpr_map.status == Status.OK])
    assert np.percentile(degrees, 95) / np.percentile(degrees, 5) < 1.5
    assert np.percentile(rpr_degrees, 95) / np.percentile(rpr_degrees, 5) > 5
    assert np.median(rpr_degrees) > 5 * np.median(degrees)


@pytest.mark.parametrize("phi", [0.0, TEN_DEG])
def test_3rpr_most_accurate_in_the_centre(paper_maps, phi):
    error_map = paper_maps[("paper-3rpr", phi)]
    gx, gy = np.meshgrid(error_map.xs, error_map.ys)
    radius = np.hypot(gx, gy)
    ok = error_map.status == Status.OK
    best = np.nanargmin(np.where(ok, error_map.max_position_error, np.nan))
    assert radius.flat[best] < 0.01
    # Mean error over rings grows monotonically towards the singularity circle.
    rings = np.linspace(0.0, 0.245, 8)
    means = [
        np.mean(error_map.max_position_error[ok & (radius >= a) & (radius < b)])
        for a, b in zip(rings[:-1], rings[1:], strict=True)
    ]
    assert np.all(np.diff(means) > 0)
    # Orientation error "virtually zero in the central part": under 0.05 deg within 5 cm.
    centre = ok & (radius < 0.05)
    assert np.degrees(error_map.max_orientation_error[centre]).max() < 0.05


def test_3prr_corners_match_20_interval_edges(paper_maps, prr):
    """The paper checked its 3-PRR against 20 intervals per edge and found corners enough."""
    for phi in (0.0, TEN_DEG):
        edges = compute_error_map(prr, phi, 0.02, "edges", 21)
        corners = compute_error_map(prr, phi, 0.02, "corners")
        ok = corners.status == Status.OK
        # Equal to Newton's tolerance (1e-15): the corners-only kernel starts half of its
        # corner solves from the opposite corner's solution, the edge analysis from X0 + J dq.
        np.testing.assert_allclose(
            edges.max_position_error[ok], corners.max_position_error[ok], rtol=1e-12, atol=2e-15
        )

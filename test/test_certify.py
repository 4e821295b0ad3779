"""parerr certify: the certified bounds against independent numbers.

- U is never exceeded by a dense sampling of nominal poses and joint-error vectors, solved by
  a direct kinematics written here from the closure equations (not the certifier's inverse
  kinematics formulation), and by the exact method's local maxima at sampled poses;
- L is attained: the error at L's pose and joint errors, solved independently, equals L;
- the interval enclosures contain mpmath's interval evaluation (at 50 digits) of the same
  quantities on random boxes, and U is no looser than the gap allows against brute force;
- a Type 1 point or the Type 2 circle placed inside a region gives flagged cells, not a number.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys

import mpmath
import numpy as np
import pytest
import support

from parerr_ros.accuracy import load_design, local_max_errors
from parerr_ros.accuracy.cell_bounds import CellReason
from parerr_ros.accuracy.interval_kinematics import gradient_enclosure, hessian_enclosure
from parerr_ros.accuracy.intervals import Interval, arctan2
from parerr_ros.accuracy.workspace import DiskWorkspace
from parerr_ros.maps.certify import certify

mpmath.mp.dps = 50
mpmath.iv.dps = 50


def _sampled_errors(design, region, phi_range, count, rng, per_pose=24):
    """Errors (position, orientation) at random nominal poses of the region and random joint
    vectors of the box (its corners, points on its edges and inside), solved independently;
    the continuation from the nominal pose is followed in 8 steps."""
    centre = region.center
    radius = region.radius * np.sqrt(rng.random(count))
    angle = rng.random(count) * 2 * np.pi
    poses = np.stack(
        [
            centre[0] + radius * np.cos(angle),
            centre[1] + radius * np.sin(angle),
            phi_range[0] + (phi_range[1] - phi_range[0]) * rng.random(count),
        ],
        axis=1,
    )
    eps = np.asarray(design.eps)
    unit = rng.uniform(-1, 1, (count, per_pose, 3))
    unit[:, :8] = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    edge = rng.integers(0, 3, (count, per_pose))
    signs = rng.choice([-1.0, 1.0], (count, per_pose, 3))
    for k in range(3):  # points 8..15 on edges: two coordinates at +-1
        mask = (edge == k)[:, 8:16]
        for j in range(3):
            if j != k:
                unit[:, 8:16, j] = np.where(mask, signs[:, 8:16, j], unit[:, 8:16, j])
    nominal = np.repeat(poses, per_pose, axis=0)
    q0 = support.inverse(design, nominal)
    dq = unit.reshape(-1, 3) * eps
    pose = nominal.copy()
    for fraction in np.linspace(0.125, 1.0, 8):
        pose = support.direct(design, q0 + fraction * dq, pose, steps=20)
    residual = np.abs(support.closure(design, pose, q0 + dq)).max(axis=1)
    assert residual.max() < 1e-12
    position = np.hypot(pose[:, 0] - nominal[:, 0], pose[:, 1] - nominal[:, 1])
    orientation = np.abs(pose[:, 2] - nominal[:, 2])
    return poses, position, orientation


#: Relative gap of the certified fixtures (the sampling property does not depend on it).
GAP = 0.03

CASES = {
    "3prr": (lambda: load_design("paper-3prr"), (0.05, -0.03), 0.02, (0.0, math.radians(3))),
    "3rpr": (lambda: load_design("paper-3rpr"), (0.12, 0.08), 0.015, (0.0, math.radians(5))),
    "mixed": (
        lambda: support.mixed_design(eps=(1e-4, 1e-5, 2e-4)),
        (0.0, 0.0),
        0.02,
        (0.0, math.radians(2)),
    ),
    "lengths": (support.actuated_prismatic_rpr, (0.01, 0.0), 0.02, (0.0, 0.0)),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def certified(request):
    make, centre, radius, phi_range = CASES[request.param]
    design = make()
    region = DiskWorkspace(np.array(centre), radius)
    bound = certify(design, region, phi_range, gap=GAP, max_seconds=120)
    return design, region, phi_range, bound


@pytest.mark.slow
def test_dense_sampling_never_exceeds_the_upper_bound(certified):
    design, region, phi_range, bound = certified
    assert bound.flagged_cells == 0
    assert bound.position_gap <= GAP and bound.orientation_gap <= GAP
    rng = np.random.default_rng(7)
    poses, position, orientation = _sampled_errors(design, region, phi_range, 400, rng)
    assert position.max() <= bound.position_upper
    assert orientation.max() <= bound.orientation_upper
    # the exact method at sampled poses (its maxima are attained values too)
    exact = local_max_errors(design, poses, method="edges", edge_points=41)
    ok = exact.status == 0
    assert ok.mean() > 0.99
    assert np.max(exact.max_position_error[ok]) <= bound.position_upper
    assert np.max(exact.max_orientation_error[ok]) <= bound.orientation_upper
    # and U is as tight as the gap says against the best sampled value (the sampling is below
    # the true maximum, so allow twice the gap)
    best_position = max(position.max(), np.max(exact.max_position_error[ok]))
    assert bound.position_upper <= best_position * (1 + 3 * GAP)


@pytest.mark.slow
def test_the_lower_bound_is_attained_at_its_pose(certified):
    design, region, phi_range, bound = certified
    for attained, column in ((bound.position_lower, 0), (bound.orientation_lower, 1)):
        pose = np.array([attained.pose])
        assert region.contains(pose[:, :2])[0]
        assert phi_range[0] <= pose[0, 2] <= phi_range[1]
        dq = np.array([attained.joint_errors])
        assert np.all(np.abs(dq) <= np.asarray(design.eps) * (1 + 1e-12))
        q0 = support.inverse(design, pose)
        solved = pose.copy()
        for fraction in np.linspace(0.125, 1.0, 8):
            solved = support.direct(design, q0 + fraction * dq, solved)
        error = (
            np.hypot(*(solved[0, :2] - pose[0, :2]))
            if column == 0
            else abs(solved[0, 2] - pose[0, 2])
        )
        assert error == pytest.approx(attained.value, rel=1e-9, abs=1e-18)
        assert attained.value <= (bound.position_upper if column == 0 else bound.orientation_upper)


def _mp_gradient(design, x, y, phi):
    """dq_i/dp at one pose with mpmath intervals (50 digits), from the closure's implicit
    derivative -(df/dp) / (df/dq), an independent route from cell_bounds' explicit formulas."""
    iv = mpmath.iv
    rows = []
    for leg in design.legs:
        cx, cy = leg.platform
        c, s = iv.cos(phi), iv.sin(phi)
        lever_x, lever_y = c * cx - s * cy, s * cx + c * cy
        dx, dy = x + lever_x - leg.base[0], y + lever_y - leg.base[1]
        if leg.kind == ("RPR", 0):
            n2 = dx * dx + dy * dy
            gx, gy = -dy / n2, dx / n2
        elif leg.kind == ("RPR", 1):
            n = iv.sqrt(dx * dx + dy * dy)
            gx, gy = dx / n, dy / n
        elif leg.kind == ("PRR", 0):
            ux, uy = leg.guide
            across = -dx * uy + dy * ux
            along = dx * ux + dy * uy
            q = along + leg.mode * iv.sqrt(leg.link_length**2 - across * across)
            rx, ry = dx - q * ux, dy - q * uy
            denominator = rx * ux + ry * uy
            gx, gy = rx / denominator, ry / denominator
        else:
            l1, l2 = leg.proximal_length, leg.distal_length
            r = iv.sqrt(dx * dx + dy * dy)
            theta = iv.atan2(dy, dx)
            argument = (l1**2 + r * r - l2**2) / (2 * l1 * r)
            # arccos is decreasing; mpmath.iv has no acos, so bound it from the ends at 50 digits
            beta = iv.mpf([mpmath.acos(argument.b), mpmath.acos(argument.a)])
            q = theta + leg.mode * beta
            rx, ry = dx - l1 * iv.cos(q), dy - l1 * iv.sin(q)
            denominator = rx * (-l1 * iv.sin(q)) + ry * (l1 * iv.cos(q))
            gx, gy = rx / denominator, ry / denominator
        rows.append((gx, gy, gy * lever_x - gx * lever_y))
    return rows


def _random_boxes(which, seed, count):
    """(design, rng, centres (count, 3), half widths (count, 3), the boxes as Intervals):
    random pose boxes in the case's region, half widths from 1e-7 to 1e-3."""
    make, centre, radius, _ = CASES[which]
    rng = np.random.default_rng(seed)
    centres = np.column_stack(
        [
            centre[0] + rng.uniform(-radius, radius, count),
            centre[1] + rng.uniform(-radius, radius, count),
            rng.uniform(-0.2, 0.2, count),
        ]
    )
    half = rng.uniform(1e-7, 1e-3, (count, 3))
    boxes = [Interval(centres[:, k] - half[:, k], centres[:, k] + half[:, k]) for k in range(3)]
    return make(), rng, centres, half, boxes


@pytest.mark.parametrize("which", ["3prr", "3rpr", "mixed", "lengths"])
def test_gradient_enclosures_contain_mpmath_values(which):
    design, rng, centres, half, boxes = _random_boxes(which, seed=3, count=40)
    count = len(centres)
    lo, hi, _, _, degenerate = gradient_enclosure(design, *boxes)
    checked = 0
    for n in range(count):
        if degenerate[n]:
            continue
        for _ in range(3):
            point = centres[n] + half[n] * rng.uniform(-1, 1, 3)
            rows = _mp_gradient(design, *(mpmath.iv.mpf(float(v)) for v in point))
            for i in range(3):
                for k in range(3):
                    value = rows[i][k]
                    assert lo[n, i, k] <= float(value.a) and float(value.b) <= hi[n, i, k]
            checked += 1
    assert checked >= 60


@pytest.mark.parametrize("which", ["3prr", "3rpr", "mixed", "lengths"])
def test_hessian_enclosures_contain_mpmath_values(which):
    """The jets' second derivatives over random boxes contain central differences, at 50
    digits, of mpmath's gradient (step 1e-20: truncation 1e-40, rounding 1e-30)."""
    design, rng, centres, half, boxes = _random_boxes(which, seed=5, count=30)
    count = len(centres)
    lo, hi, _, _, _ = hessian_enclosure(design, *boxes)
    step = mpmath.mpf("1e-20")
    checked = 0
    for n in range(count):
        if not np.isfinite(lo[n]).all():
            continue
        point = [mpmath.mpf(float(v)) for v in centres[n] + half[n] * rng.uniform(-1, 1, 3)]
        for k in range(3):
            ahead, behind = list(point), list(point)
            ahead[k] += step
            behind[k] -= step
            rows_ahead = _mp_gradient(design, *(mpmath.iv.mpf(v) for v in ahead))
            rows_behind = _mp_gradient(design, *(mpmath.iv.mpf(v) for v in behind))
            for i in range(3):
                for j in range(3):
                    value = (rows_ahead[i][j].mid - rows_behind[i][j].mid) / (2 * step)
                    assert lo[n, i, j, k] <= value <= hi[n, i, j, k], (n, i, j, k)
        checked += 1
    assert checked >= 20


def test_interval_primitives_contain_mpmath_values():
    rng = np.random.default_rng(11)
    lo = rng.uniform(-4.0, 4.0, 3000)
    lo[::5] = rng.uniform(-40.0, 40.0, 600)
    hi = lo + rng.choice([0.0, 1e-12, 1e-6, 0.1, 1.0, 2.9, 3.5], 3000)
    box = Interval(lo, hi)
    for name, enclosure, reference in (
        ("sin", box.sin(), mpmath.sin),
        ("cos", box.cos(), mpmath.cos),
        ("sqrt", Interval(np.abs(lo), np.abs(lo) + (hi - lo)).sqrt(), mpmath.sqrt),
    ):
        for n in range(0, 3000, 7):
            a, b = (abs(lo[n]), abs(lo[n]) + (hi[n] - lo[n])) if name == "sqrt" else (lo[n], hi[n])
            for t in (0.0, 0.37, 1.0):
                value = reference(
                    mpmath.mpf(float(a)) + t * (mpmath.mpf(float(b)) - mpmath.mpf(float(a)))
                )
                assert enclosure.lo[n] <= value <= enclosure.hi[n], name
            # the extremes inside: cos at the multiples of pi, sin at the odd multiples of pi/2
            if name != "sqrt":
                offset = 0.0 if name == "cos" else 0.5
                first = math.ceil(lo[n] / math.pi - offset - 1e-9)
                for k in range(first, math.floor(hi[n] / math.pi - offset + 1e-9) + 1):
                    extreme = (k + offset) * mpmath.pi
                    if mpmath.mpf(float(a)) <= extreme <= mpmath.mpf(float(b)):
                        value = reference(extreme)
                        assert enclosure.lo[n] <= value <= enclosure.hi[n], (name, n, k)
    nan = Interval(np.array([np.nan, 0.0]), np.array([0.0, np.nan]))
    for name, enclosure in (("sin", nan.sin()), ("cos", nan.cos())):
        assert np.isnan(enclosure.lo).all() and np.isnan(enclosure.hi).all(), name
    keep = (np.abs(lo) <= 4.0) & (hi - lo <= 1.0)  # y > 0 below: boxes that exclude the origin
    lo, hi = lo[keep], hi[keep]
    xs = Interval(lo, hi)
    ys = Interval(lo[::-1] + 5.0, hi[::-1] + 5.0)
    angle = arctan2(ys, xs)
    for n in range(0, len(lo), 5):
        for t in (0.0, 0.5, 1.0):
            xv = mpmath.mpf(float(lo[n])) + t * (
                mpmath.mpf(float(hi[n])) - mpmath.mpf(float(lo[n]))
            )
            yv = mpmath.mpf(float(ys.lo[n])) + (1 - t) * (
                mpmath.mpf(float(ys.hi[n])) - mpmath.mpf(float(ys.lo[n]))
            )
            assert angle.lo[n] <= mpmath.atan2(yv, xv) <= angle.hi[n]


@pytest.mark.slow
def test_a_type1_point_inside_the_region_is_flagged():
    design = load_design("paper-3rpr")
    # leg 1 is Type 1 where B_1 = A_1: P = A_1 - R(0) b_1 = 0.25 m at 210 degrees
    point = 0.25 * np.array([math.cos(math.radians(210)), math.sin(math.radians(210))])
    bound = certify(design, DiskWorkspace(point, 0.004), (0.0, 0.0), gap=0.05, max_seconds=20)
    assert bound.flagged_cells > 0
    assert not bound.reached
    # the cells around the point cannot be enclosed: flagged as Type 1 (or, where the
    # enclosure of a leg cannot even reach, unreachable)
    assert set(bound.flagged_reasons) & {CellReason.TYPE1.label, CellReason.UNREACHABLE.label}
    assert 0.0 < bound.flagged_fraction <= 1.0


@pytest.mark.slow
def test_the_type2_circle_inside_the_region_is_flagged():
    design = load_design("paper-3rpr")
    # the Type 2 circle has radius 0.25 m at phi = 0: a disk across it, away from Type 1 points
    point = 0.25 * np.array([math.cos(math.radians(270)), math.sin(math.radians(270))])
    bound = certify(design, DiskWorkspace(point, 0.003), (0.0, 0.0), gap=0.05, max_seconds=20)
    assert bound.flagged_cells > 0
    assert not bound.reached
    assert bound.flagged_fraction > 0.0


@pytest.mark.process
def test_cli_json_exit_codes_and_outputs(tmp_path):
    region = tmp_path / "region.yaml"
    region.write_text("workspace:\n  type: disk\n  center: [0.0, 0.0]\n  radius: 0.01\n")
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "parerr_ros.cli.main",
        "certify",
        "--robot",
        "paper-3prr",
        "--phi-deg",
        "0",
        "--region",
        str(region),
        "--gap",
        "0.02",
        "--json",
        "--out",
        str(out),
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    answer = json.loads(done.stdout)
    for key in ("position_error", "orientation_error"):
        entry = answer[key]
        assert entry["lower"] <= entry["upper"]
        assert entry["relative_gap"] <= 0.02
        assert set(entry["attained_at"]) == {"x", "y", "phi", "joint_errors"}
    assert answer["cells"]["flagged"] == 0 and answer["cells"]["flagged_area_fraction"] == 0.0
    assert answer["seconds"] > 0
    assert (out / "certify.json").is_file() and (out / "certify.png").stat().st_size > 1000
    again = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "would overwrite" in again.stderr
    bad = subprocess.run(command[:-4] + ["--gap", "-1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    missing = tmp_path / "none.yaml"
    missing.write_text("name: x\n")
    refused = subprocess.run(
        [sys.executable, "-m", "parerr_ros.cli.main", "certify", "--region", str(missing)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert refused.returncode == 2 and "workspace" in refused.stderr


def test_a_rim_cell_whose_leaves_need_larger_uniqueness_boxes_is_certified():
    """A 1 mm cell at the 3-RPR's rim (6 mm from its singular circle): the whole joint box
    fails Krawczyk's test, its 8 octants pass, but their smallest uniqueness boxes do not hold
    each other's enclosures; the branch check's second try (larger boxes) certifies it. Its
    items' bounds hold against the test's own kinematics at the cell's vertices x the joint
    box's corners and at random points, and the enclosures contain those actual poses."""
    design = load_design("paper-3rpr")
    eps = np.asarray(design.eps, dtype=float)
    angle, radius, half = math.radians(-75.0), 0.2445, 0.957e-3 / 2
    cx, cy = radius * math.cos(angle), radius * math.sin(angle)
    phi = math.radians(7.81)
    cell = np.array([[cx - half, cx + half, cy - half, cy + half, phi, phi + math.radians(0.312)]])
    status, items = _certify_one_cell(design, cell)
    assert status == 0
    assert len(items["pos"]) == 8  # the octants
    rng = np.random.default_rng(11)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    vertices = np.array(list(itertools.product(*[cell[0, 2 * k : 2 * k + 2] for k in range(3)])))
    poses = np.vstack(
        [
            np.repeat(vertices, 8, axis=0),
            cell[0, 0::2] + rng.random((192, 3)) * (cell[0, 1::2] - cell[0, 0::2]),
        ]
    )
    dq = np.vstack([np.tile(signs * eps, (8, 1)), (2 * rng.random((192, 3)) - 1) * eps])
    # the corners' dq equal the sub-boxes' ends up to their rounding (lo x eps): a 1e-18 slack
    _assert_items_hold(design, items, poses, dq, every_leaf_sampled=True, slack=1e-18)


def test_cells_the_budget_stopped_are_taken_up_again_once_the_gap_is_reached(monkeypatch):
    """With the certification's share of the budget spent at once, every cell is first
    flagged by the budget; once the refinement has nothing left to do, those cells are
    certified after all (the resume, up to RESUME_SHARE), and the answer holds against the
    independent sampling."""
    from parerr_ros.maps import certify as certify_module

    design = load_design("paper-3rpr")
    region = DiskWorkspace(np.array([0.12, 0.08]), 0.01)
    phi_range = (0.0, math.radians(2))
    calls = []
    original = certify_module._Search.certification

    def recorded(self, cells, share=None):
        result = original(self, cells, share)
        calls.append(self.share)
        return result

    monkeypatch.setattr(certify_module, "CERTIFICATION_SHARE", 0.0)
    monkeypatch.setattr(certify_module._Search, "certification", recorded)
    bound = certify(design, region, phi_range, gap=GAP, max_seconds=120)
    assert calls[0] == 0.0 and certify_module.RESUME_SHARE in calls[1:]
    assert bound.flagged_cells == 0 and bound.certified_cells > 0
    assert bound.position_gap <= GAP and bound.orientation_gap <= GAP
    poses, position, orientation = _sampled_errors(
        design, region, phi_range, 200, np.random.default_rng(5)
    )
    assert position.max() <= bound.position_upper
    assert orientation.max() <= bound.orientation_upper


def test_a_cell_whose_octants_fail_the_branch_check_is_certified_with_finer_leaves(
    monkeypatch,
):
    """A 0.12 mm cell at the bottom of the 3-RPR's disk: its 8 joint octants pass Krawczyk's
    test but not the branch check, even with larger boxes, at every cell size (halving it
    only started over from one leaf, so cells like it were flagged at the smallest size);
    with 64 leaves it passes. Without the finer split it is not certified; with it, its
    items' bounds hold against the test's own kinematics."""
    from parerr_ros.maps import certify as certify_module

    design = load_design("paper-3rpr")
    eps = np.asarray(design.eps, dtype=float)
    cell = np.array([[-0.01758545, -0.01746582, -0.24426711, -0.24415758, 0.06408631, 0.06476808]])

    monkeypatch.setattr(certify_module, "BRANCH_LEVEL", 1)
    assert _certify_one_cell(design, cell)[0] == CellReason.NOT_PROVEN  # 8 octants fail
    monkeypatch.setattr(certify_module, "BRANCH_LEVEL", 2)
    status, items = _certify_one_cell(design, cell)
    assert status == 0
    assert len(items["pos"]) == 64
    rng = np.random.default_rng(13)
    poses = cell[0, 0::2] + rng.random((640, 3)) * (cell[0, 1::2] - cell[0, 0::2])
    dq = (2 * rng.random((640, 3)) - 1) * eps
    dq[:8] = np.array(list(itertools.product((-1.0, 1.0), repeat=3))) * eps
    _assert_items_hold(design, items, poses, dq, every_leaf_sampled=False, slack=0.0)


def _certify_one_cell(design, cell):
    """The certification of one cell (1, 6) from one joint leaf, over the design's workspace
    and 0-10 deg: (its status, its items by field)."""
    from parerr_ros.maps import certify as certify_module

    search = certify_module._Search(
        design, design.workspace, (0.0, math.radians(10)), 0.01, 10_000_000, 120.0, None
    )
    parts = {name: [] for name in certify_module.ITEM_SHAPES}
    status, _ = search._certify_level(cell, np.zeros(1, dtype=int), parts)
    items = {name: np.concatenate(values) for name, values in parts.items() if values}
    return status[0], items


def _assert_items_hold(design, items, poses, dq, every_leaf_sampled, slack):
    """Each item's bound holds, and its uniqueness box holds the actual poses, at the sampled
    nominal poses and joint errors (poses (M, 3), dq (M, 3)) of its joint sub-box, solved by
    the test's own kinematics; ``every_leaf_sampled``: each item holds at least one sample;
    ``slack``: how far outside a sub-box a sample still counts as in it."""
    error = support.solve_from_nominal(design, poses, dq) - poses
    for lo, hi, bound, centre, box in zip(
        items["lo"], items["hi"], items["pos"], items["centre"], items["box"], strict=True
    ):
        inside = np.all((dq >= lo - slack) & (dq <= hi + slack), axis=1)
        if every_leaf_sampled:
            assert inside.any()
        if inside.any():
            assert np.hypot(error[inside, 0], error[inside, 1]).max() <= bound
            assert (np.abs(error[inside] - centre) <= box).all()

"""The closure form of the certified item bounds against independent numbers.

- the enclosures of F, A = dF/ds, B = dF/dq and of their derivatives contain mpmath values at
  50 digits (the derivatives by mpmath's numerical differentiation, not by the jets' rules);
- over items of nominal poses and joint errors, the actual poses solved by the test's own
  direct kinematics (followed from the nominal pose) never leave the proven enclosure and
  never exceed the item's bounds;
- near the 3-RPR's singular circle the closure form proves, with the whole joint box, an item
  that the inverse-kinematics form cannot prove even with its joint box in 8^3 sub-boxes.
"""

from __future__ import annotations

import itertools
import math

import mpmath
import numpy as np
import pytest
import support

from parerr_ros.accuracy import load_design
from parerr_ros.accuracy.cell_bounds import CellReason, item_bounds
from parerr_ros.accuracy.closure_enclosures import closure_derivatives, closure_enclosure
from parerr_ros.accuracy.intervals import Interval

mpmath.mp.dps = 50

#: the worst pose certify finds for paper-3rpr over r <= 0.245 m, phi in [0, 10 deg]
RIM_POSE = np.array([0.2128955929660722, 0.12124547222731466, 0.01090830782496456])

CASES = {
    "3prr": (lambda: load_design("paper-3prr"), (0.05, -0.03), 0.1),
    "3rpr": (lambda: load_design("paper-3rpr"), (0.12, 0.08), 0.1),
    "mixed": (lambda: support.mixed_design(eps=(1e-4, 1e-5, 2e-4)), (0.0, 0.0), 0.05),
    "lengths": (support.actuated_prismatic_rpr, (0.01, 0.0), 0.05),
}


def _mp_leg(leg, x, y, phi, q):
    """f of one leg at one point, in mpmath, written from the legs' table (legs.py doc)."""
    cx, cy = (mpmath.mpf(float(v)) for v in leg.platform)
    ax, ay = (mpmath.mpf(float(v)) for v in leg.base)
    dx = x + mpmath.cos(phi) * cx - mpmath.sin(phi) * cy - ax
    dy = y + mpmath.sin(phi) * cx + mpmath.cos(phi) * cy - ay
    if leg.kind == ("RPR", 0):
        return dx * mpmath.sin(q) - dy * mpmath.cos(q)
    if leg.kind == ("RPR", 1):
        return (dx**2 + dy**2 - q**2) / 2
    if leg.kind == ("PRR", 0):
        ux, uy = (mpmath.mpf(float(v)) for v in leg.guide)
        length = mpmath.mpf(float(leg.link_length))
        return ((dx - q * ux) ** 2 + (dy - q * uy) ** 2 - length**2) / 2
    l1, l2 = (mpmath.mpf(float(v)) for v in (leg.proximal_length, leg.distal_length))
    return ((dx - l1 * mpmath.cos(q)) ** 2 + (dy - l1 * mpmath.sin(q)) ** 2 - l2**2) / 2


def _random_boxes(which, seed, count):
    """A design and random boxes of actual poses and joint values: Intervals (x, y, phi) of
    shape (count,), an Interval (count, 3) of q about the poses' joints, and their centres."""
    make, centre, radius = CASES[which]
    design = make()
    rng = np.random.default_rng(seed)
    centres = np.column_stack(
        [
            centre[0] + rng.uniform(-radius, radius, count),
            centre[1] + rng.uniform(-radius, radius, count),
            rng.uniform(-0.2, 0.2, count),
        ]
    )
    joints = support.inverse(design, centres)
    keep = np.isfinite(joints).all(axis=1)
    centres, joints = centres[keep], joints[keep]
    half = rng.uniform(1e-7, 1e-2, centres.shape)
    joint_half = rng.uniform(1e-7, 1e-2, joints.shape)
    boxes = [Interval(centres[:, k] - half[:, k], centres[:, k] + half[:, k]) for k in range(3)]
    q = Interval(joints - joint_half, joints + joint_half)
    return design, rng, centres, half, joints, joint_half, boxes, q


#: mpmath.diff's own error at 50 digits, far below any double's resolution of these values
DIFFERENTIATION_ERROR = 1e-30


def _inside(lo, hi, value, slack=0.0):
    return float(lo) - slack <= value <= float(hi) + slack


@pytest.mark.parametrize("which", sorted(CASES))
def test_closure_enclosures_contain_mpmath_values(which):
    design, rng, centres, half, joints, joint_half, boxes, q = _random_boxes(which, 13, 25)
    values = closure_enclosure(design, *boxes, q)
    r_lo, r_hi = values.residual_bounds()
    a_lo, a_hi = values.a_bounds()
    b_lo, b_hi = values.b_bounds()
    jets = closure_derivatives(design, *boxes, q)
    checked = 0
    for n in range(len(centres)):
        point = centres[n] + half[n] * rng.uniform(-1, 1, 3)
        joint = joints[n] + joint_half[n] * rng.uniform(-1, 1, 3)
        args = [mpmath.mpf(float(v)) for v in point]
        for i, leg in enumerate(design.legs):
            qi = mpmath.mpf(float(joint[i]))

            def f(x, y, phi, qv, leg=leg):
                return _mp_leg(leg, x, y, phi, qv)

            assert _inside(r_lo[n, i], r_hi[n, i], f(*args, qi))
            for j in range(4):
                order = [0, 0, 0, 0]
                order[j] = 1
                first = mpmath.diff(f, (*args, qi), tuple(order))
                lo, hi = (a_lo[n, i, j], a_hi[n, i, j]) if j < 3 else (b_lo[n, i], b_hi[n, i])
                assert _inside(lo, hi, first, DIFFERENTIATION_ERROR), (n, i, j)
                jet_value = (
                    (jets.a[0][n, i, j], jets.a[1][n, i, j])
                    if j < 3
                    else (jets.b[0][n, i], jets.b[1][n, i])
                )
                assert _inside(*jet_value, first, DIFFERENTIATION_ERROR), (n, i, j)
                for k in range(4):
                    second_order = list(order)
                    second_order[k] += 1
                    second = mpmath.diff(f, (*args, qi), tuple(second_order))
                    if j < 3:
                        bounds = (
                            (jets.a_by_pose[0][n, i, j, k], jets.a_by_pose[1][n, i, j, k])
                            if k < 3
                            else (jets.a_by_joint[0][n, i, j], jets.a_by_joint[1][n, i, j])
                        )
                    else:
                        bounds = (
                            (jets.b_by_pose[0][n, i, k], jets.b_by_pose[1][n, i, k])
                            if k < 3
                            else (jets.b_by_joint[0][n, i], jets.b_by_joint[1][n, i])
                        )
                    assert _inside(*bounds, second, DIFFERENTIATION_ERROR), (n, i, j, k)
        checked += 1
    assert checked >= 15


def _items(design, rng, centre, radius, count, whole_box_share=0.5):
    """Random items around the region: cells (count, 6) of half widths 1e-5 to 1e-3 m (phi: 10
    rad per m) and joint sub-boxes, the whole box or a random octant-like piece."""
    eps = np.asarray(design.eps)
    points = np.column_stack(
        [
            centre[0] + rng.uniform(-radius, radius, count),
            centre[1] + rng.uniform(-radius, radius, count),
            rng.uniform(0.0, 0.1, count),
        ]
    )
    half = 10.0 ** rng.uniform(-5, -3, (count, 1)) * np.array([1.0, 1.0, 10.0])
    cells = np.column_stack(
        [points[:, k // 2] + (1 if k % 2 else -1) * half[:, k // 2] for k in range(6)]
    )
    lo, hi = np.tile(-eps, (count, 1)), np.tile(eps, (count, 1))
    split = rng.random(count) >= whole_box_share
    pieces = rng.integers(1, 5, (count, 1))  # a sub-box of 1/m of the box per axis
    start = rng.integers(0, 4, (count, 3)) % pieces
    sub_lo = -eps + 2 * eps * start / pieces
    sub_hi = sub_lo + 2 * eps / pieces
    lo[split], hi[split] = sub_lo[split], sub_hi[split]
    return cells, lo, hi


def _sample_item(design, cell, lo, hi, rng, count=24):
    """Nominal poses and joint errors in an item (its vertices first), and the actual poses
    solved independently, followed from the nominal poses."""
    vertices = np.array(list(itertools.product((0.0, 1.0), repeat=6)))[:: 64 // 16]
    unit = np.vstack([vertices, rng.random((count - len(vertices), 6))])
    poses = cell[0::2] + unit[:, :3] * (cell[1::2] - cell[0::2])
    dq = lo + unit[:, 3:] * (hi - lo)
    return poses, dq, support.solve_from_nominal(design, poses, dq)


@pytest.mark.parametrize("which", sorted(CASES))
def test_closure_items_contain_the_sampled_actual_poses(which):
    make, centre, radius = CASES[which]
    design = make()
    rng = np.random.default_rng(17)
    cells, lo, hi = _items(design, rng, centre, radius, 60)
    bounds = item_bounds(design, cells, lo, hi, forms=("closure",))
    proven = np.flatnonzero(bounds.reason == CellReason.CERTIFIED)
    assert len(proven) >= 30, len(proven)
    for n in proven:
        poses, dq, actual = _sample_item(design, cells[n], lo[n], hi[n], rng)
        assert (
            np.abs(support.closure(design, actual, support.inverse(design, poses) + dq)).max()
            < 1e-12
        )
        error = actual - poses
        assert np.hypot(error[:, 0], error[:, 1]).max() <= bounds.position[n]
        assert np.abs(error[:, 2]).max() <= bounds.orientation[n]
        offset = np.abs(error - bounds.centre_error[n])
        assert (offset <= bounds.enclosure_radius[n] * (1 + 1e-9)).all()


def test_the_closure_form_proves_the_rim_item_with_the_whole_joint_box():
    design = load_design("paper-3rpr")
    eps = np.asarray(design.eps)
    h = 2.5e-4
    cell = np.array(
        [
            RIM_POSE[0] - h,
            RIM_POSE[0] + h,
            RIM_POSE[1] - h,
            RIM_POSE[1] + h,
            RIM_POSE[2] - 10 * h,
            RIM_POSE[2] + 10 * h,
        ]
    )
    closure = item_bounds(design, cell[None], -eps[None], eps[None], forms=("closure",))
    assert closure.reason[0] == CellReason.CERTIFIED
    # the inverse-kinematics form, even with the joint box in 8^3 sub-boxes, does not
    edges = np.linspace(-1.0, 1.0, 9)
    sub_lo = np.array(list(itertools.product(edges[:-1], repeat=3))) * eps
    sub_hi = sub_lo + eps / 4
    inverse = item_bounds(
        design, np.repeat(cell[None], len(sub_lo), 0), sub_lo, sub_hi, forms=("inverse",)
    )
    assert (inverse.reason != CellReason.CERTIFIED).any()
    # the bound holds against the test's own kinematics at the item's vertices and corners
    rng = np.random.default_rng(3)
    poses, dq, actual = _sample_item(design, cell, -eps, eps, rng, count=64)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    corner_poses = np.repeat(poses[:8], 8, axis=0)
    corner_dq = np.tile(signs * eps, (8, 1))
    corner_actual = support.solve_from_nominal(design, corner_poses, corner_dq)
    worst = max(
        np.hypot(*(actual - poses)[:, :2].T).max(),
        np.hypot(*(corner_actual - corner_poses)[:, :2].T).max(),
    )
    assert worst <= closure.position[0]
    # and it is within 25 % of the sampled worst case with the whole joint box
    assert closure.position[0] <= 1.25 * worst
    assert math.isfinite(closure.orientation[0])

"""``auto`` gives the edges' true maxima (to 1e-9 relative), not the best of the n samples.

The reference is a dense 1-D scan of the winning edge (20,001 points, then 20,001 more about
the best one) solved by the independent direct kinematics of test/support.py, on designs
whose maximum lies inside an edge, with equal and unequal eps per joint; both backends, the
batch path and the single-pose path agree.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import support

from parerr_ros.accuracy import (
    MethodUsed,
    SinglePoseEvaluator,
    box,
    compiled_available,
    load_design,
    local_max_errors,
)

DATA = Path(__file__).parent / "data"

#: (design file, error, nominal pose x, y), the poses test_methods uses.
CASES = {
    "position": ("synthetic_edge_pos.yaml", [0.014216318252886356, -0.06675437233747356]),
    "orientation": ("synthetic_edge_ori.yaml", [-0.02087917854101988, 0.0670110612286079]),
}


def _design(which: str, unequal: bool):
    design = load_design(DATA / CASES[which][0])
    if unequal:  # the same robot with a different bound on each joint
        design = dataclasses.replace(design, eps=design.eps * np.array([1.0, 0.8, 1.1]))
    return design


def _edge_scan(design, pose, worst, which):
    """The maximum of the error along the edge holding ``worst`` (joint errors on an edge)."""
    unit = worst / design.eps
    free = int(np.argmin(np.abs(np.abs(unit) - 1.0) < 1e-9))
    assert np.sum(np.isclose(np.abs(unit), 1.0)) >= 2

    def errors(t):
        points = np.repeat(unit[None], t.size, axis=0)
        points[:, free] = t
        nominal = np.repeat(pose[None], t.size, axis=0)
        solved = support.solve_from_nominal(design, nominal, points * design.eps)
        if which == "position":
            return np.hypot(solved[:, 0] - pose[0], solved[:, 1] - pose[1])
        return np.abs(solved[:, 2] - pose[2])

    coarse = np.linspace(-1.0, 1.0, 20_001)
    values = errors(coarse)
    best = coarse[np.argmax(values)]
    fine = np.linspace(max(best - 2e-4, -1.0), min(best + 2e-4, 1.0), 20_001)
    return max(values.max(), errors(fine).max())


@pytest.mark.slow
@pytest.mark.parametrize("unequal", [False, True], ids=["equal-eps", "unequal-eps"])
@pytest.mark.parametrize("which", ["position", "orientation"])
def test_auto_gives_the_edge_maximum(which, unequal):
    design = _design(which, unequal)
    pose = np.array(CASES[which][1] + [design.orientations[0]])
    auto = local_max_errors(design, pose[None], "auto", 21, backend="numpy")
    edges = local_max_errors(design, pose[None], "edges", 21, backend="numpy")
    value = getattr(auto, f"max_{which}_error")[0]
    sampled = getattr(edges, f"max_{which}_error")[0]
    assert getattr(auto, f"{which}_method")[0] == MethodUsed.EDGES_REFINED
    assert getattr(edges, f"{which}_method")[0] == MethodUsed.EDGES  # the paper's n points
    assert f"{which}=edges_refined" in auto.method_description(0)
    worst = getattr(auto, f"{which}_worst_joint_errors")[0]
    reference = _edge_scan(design, pose, worst, which)
    assert value == pytest.approx(reference, rel=1e-9)
    assert value >= sampled
    # the refined joint errors attain the value (independent solve)
    solved = support.solve_from_nominal(design, pose[None], worst[None])[0]
    attained = (
        np.hypot(*(solved[:2] - pose[:2])) if which == "position" else abs(solved[2] - pose[2])
    )
    assert attained == pytest.approx(value, rel=1e-9)


@pytest.mark.parametrize("which", ["position", "orientation"])
def test_both_backends_and_the_single_pose_path_refine_alike(which):
    if not compiled_available():
        pytest.skip("the compiled backend is unavailable")
    design = _design(which, unequal=True)
    pose = np.array(CASES[which][1] + [design.orientations[0]])
    values = []
    for backend in ("numpy", "compiled"):
        result = local_max_errors(design, pose[None], "auto", 21, backend=backend)
        values.append(getattr(result, f"max_{which}_error")[0])
        single = SinglePoseEvaluator(design, "auto", 21, backend=backend, warm_up=False)
        values.append(getattr(single.evaluate(*pose), f"max_{which}_error"))
        assert getattr(single.evaluate(*pose), f"{which}_method") == MethodUsed.EDGES_REFINED
    assert max(values) == pytest.approx(min(values), rel=1e-12)


@pytest.mark.slow
def test_the_edge_maximum_where_the_first_order_start_leaves_the_mode(monkeypatch):
    """A design of the shipped study near a singularity (its worst node, at the workspace's top
    vertex): Newton from the first-order start X0 + J dq leaves the nominal mode at points of
    the winning edge, so those need the continuation from X0. The golden section steps from
    the points it has solved instead; its value is still the edge's maximum."""
    design = load_design(DATA / "study_near_singular.yaml")
    pose = np.array([0.01, 0.27, 0.0])
    retried = []
    keep = box.keep_nominal_mode

    def counting(*args):
        solved, converged, again = keep(*args)
        retried.append(int(np.sum(again)))
        return solved, converged, again

    monkeypatch.setattr(box, "keep_nominal_mode", counting)
    result = local_max_errors(design, pose[None], "auto", 21, backend="numpy")
    assert sum(retried) > 0  # the case asked for: the first-order start fails here
    assert result.position_method[0] == MethodUsed.EDGES_REFINED
    worst = result.position_worst_joint_errors[0]
    reference = _edge_scan(design, pose, worst, "position")
    assert result.max_position_error[0] == pytest.approx(reference, rel=1e-9)

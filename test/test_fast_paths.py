"""The fast paths against the numpy reference: compiled kernel (numba) vs numpy, threads,
the single-pose evaluator, the PARERR_NO_NUMBA switch and the compacting Newton loop."""

import dataclasses
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from support import (
    actuated_prismatic_rpr,
    grid_poses,
    json_from_child_without_numba,
    mixed_design,
)

from parerr_ros.accuracy import (
    PoseResult,
    SinglePoseEvaluator,
    Status,
    compiled_available,
    kinematics,
    load_design,
    local_max_errors,
    select_backend,
)
from parerr_ros.maps import compute_error_map

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).resolve().parents[1]

needs_numba = pytest.mark.skipif(not compiled_available(), reason="numba missing or disabled")


def local_max_errors_compiled(design, poses, method, edge_points):
    return local_max_errors(design, poses, method, edge_points, backend="compiled")


def local_max_errors_numpy(design, poses, method, edge_points):
    return local_max_errors(design, poses, method, edge_points, backend="numpy")


def _error_at(design, poses, dq, which):
    """Position or orientation error of the direct kinematics at q0 + dq (from the pose)."""
    q0 = kinematics.inverse_kinematics(design, poses)
    solved, converged = kinematics.direct_kinematics_newton(design, q0 + dq, poses)
    assert converged.all()
    offset = solved - poses
    if which == "position":
        return np.hypot(offset[:, 0], offset[:, 1])
    return np.abs(offset[:, 2])


UNUSABLE = {Status.SINGULAR, Status.NO_CONVERGENCE}


def _assert_same(design, fast, reference, poses, strict=True):
    """Same statuses, details, flags and methods; same numbers to 1e-9 relative.

    strict=False allows the one known difference: next to a Type 2 singularity, a corner's
    Newton that does not converge wanders for its 30 steps, and where it ends depends on
    rounding, so one path may call the pose SINGULAR (the wandering corner flips det A, or its
    measure is small) and the other NO_CONVERGENCE. Such poses (at most 1 %) are excluded.
    """
    same = fast.status == reference.status
    if strict:
        np.testing.assert_array_equal(fast.status, reference.status)
    else:
        differ = np.flatnonzero(~same)
        assert all(
            fast.status[i] in UNUSABLE and reference.status[i] in UNUSABLE for i in differ
        ), differ
        assert differ.size <= 0.01 * len(poses)
    # The measure of a non-converged corner is arbitrary: such SINGULAR details may differ.
    firm = same & ((reference.status != Status.SINGULAR) | strict)
    for index in np.flatnonzero(firm & (reference.status != Status.OK)):
        assert fast.details[index] == reference.details[index]
    if strict:
        assert fast.details == reference.details
    for name in ("position_method", "orientation_method"):
        np.testing.assert_array_equal(getattr(fast, name)[same], getattr(reference, name)[same])
    for name in ("parallel_wrenches", "wrenches_meet_centre"):
        np.testing.assert_array_equal(getattr(fast, name)[same], getattr(reference, name)[same])
    for name in ("nominal_joints", "max_position_error", "max_orientation_error"):
        np.testing.assert_allclose(
            getattr(fast, name)[same],
            getattr(reference, name)[same],
            rtol=1e-9,
            atol=0,
            equal_nan=True,
        )
    # Measures at non-converged corners are arbitrary too.
    measured = np.ones(len(poses), bool) if strict else same & (reference.status == Status.OK)
    np.testing.assert_allclose(
        fast.min_type2_measure[measured],
        reference.min_type2_measure[measured],
        rtol=1e-9,
        atol=0,
        equal_nan=True,
    )
    # A difference of nearly parallel vectors: absolute agreement is what is meaningful.
    np.testing.assert_allclose(
        fast.direction_variation[same],
        reference.direction_variation[same],
        rtol=1e-9,
        atol=1e-10,
        equal_nan=True,
    )
    ok = same & (reference.status == Status.OK)
    for which in ("position", "orientation"):
        dq_fast = getattr(fast, f"{which}_worst_joint_errors")
        dq_reference = getattr(reference, f"{which}_worst_joint_errors")
        np.testing.assert_array_equal(np.isnan(dq_fast[same]), np.isnan(dq_reference[same]))
        # Symmetric box points can tie to rounding: then either is right if it reproduces
        # the maximum.
        differ = ok & np.any(dq_fast != dq_reference, axis=1)
        if differ.any():
            value = _error_at(design, poses[differ], dq_fast[differ], which)
            expected = getattr(reference, f"max_{which}_error")[differ]
            np.testing.assert_allclose(value, expected, rtol=1e-9)


def _assert_same_record(record, expected, design):
    """Two PoseErrors.record dicts: equal, floats to 1e-9 relative (batch and single-pose
    numpy calls round differently); worst joint errors may pick another of tied box points."""
    assert record.keys() == expected.keys()
    pose = np.array([[record["x"], record["y"], record["phi"]]])
    for which in ("position", "orientation"):
        key = f"{which}_worst_joint_errors"
        if record[key] != expected[key] and None not in record[key]:
            value = _error_at(design, pose, np.array([record[key]]), which)
            assert value[0] == pytest.approx(expected[f"max_{which}_error"], rel=1e-9)
            record = {**record, key: expected[key]}
    for key, value in expected.items():
        values, got = (value, record[key]) if isinstance(value, list) else ([value], [record[key]])
        for a, b in zip(got, values, strict=True):
            if isinstance(b, float):
                assert a == pytest.approx(b, rel=1e-9, abs=0), key
            else:
                assert a == b, key


@needs_numba
@pytest.mark.parametrize("method,edge_points", [("corners", 21), ("edges", 5), ("auto", 21)])
@pytest.mark.parametrize("phi", [0.0, math.radians(10.0)])
def test_compiled_matches_numpy_on_the_paper_robots(paper_design, phi, method, edge_points):
    poses = grid_poses(paper_design, phi, 0.02)
    fast = local_max_errors_compiled(paper_design, poses, method, edge_points)
    reference = local_max_errors_numpy(paper_design, poses, method, edge_points)
    assert (reference.status == Status.OK).sum() > 50
    _assert_same(paper_design, fast, reference, poses)


@needs_numba
def test_compiled_matches_numpy_with_21_edge_points(paper_design):
    poses = grid_poses(paper_design, 0.0, 0.05)
    fast = local_max_errors_compiled(paper_design, poses, "edges", 21)
    reference = local_max_errors_numpy(paper_design, poses, "edges", 21)
    _assert_same(paper_design, fast, reference, poses)


@pytest.mark.slow
@needs_numba
@pytest.mark.parametrize("which", ["mixed", "rpr-prismatic", "synthetic-pos", "synthetic-ori"])
@pytest.mark.parametrize("method", ["corners", "edges", "auto"])
def test_compiled_matches_numpy_on_every_leg_kind(which, method):
    design = {
        "mixed": mixed_design,
        "rpr-prismatic": actuated_prismatic_rpr,
        "synthetic-pos": lambda: load_design(DATA / "synthetic_edge_pos.yaml"),
        "synthetic-ori": lambda: load_design(DATA / "synthetic_edge_ori.yaml"),
    }[which]()
    poses = grid_poses(design, design.orientations[0], 0.01)
    fast = local_max_errors_compiled(design, poses, method, 7)
    reference = local_max_errors_numpy(design, poses, method, 7)
    assert (reference.status == Status.OK).sum() > 10
    # eps up to 3 mm (synthetic designs): some boxes reach a Type 2 singularity.
    _assert_same(design, fast, reference, poses, strict=False)


@pytest.mark.slow
@needs_numba
@pytest.mark.parametrize("method", ["auto", "corners"])
def test_compiled_matches_numpy_outside_the_workspace(paper_design, method):
    """Unreachable, invalid, joint-limit and singular poses get the same statuses and details
    (up to the non-convergence case of _assert_same); in the corner kernel they share blocks
    of lanes with poses that are analysed."""
    poses = grid_poses(paper_design, 0.3, 0.005, stretch=1.1)
    poses[::97, 0] = np.nan
    poses[5::101, 2] = np.inf
    fast = local_max_errors_compiled(paper_design, poses, method, 21)
    reference = local_max_errors_numpy(paper_design, poses, method, 21)
    assert len(set(reference.status.tolist())) >= 3
    _assert_same(paper_design, fast, reference, poses, strict=False)


@pytest.mark.slow
@needs_numba
@pytest.mark.parametrize("scale", [30.0, 100.0])
def test_compiled_corners_match_numpy_with_large_joint_errors(paper_design, scale):
    """Joint errors 30 and 100x the paper's: corner angles leave the range of the corner
    kernel's sine series in its lanes (3-RPR: 62 % and 91 % of the first phase's lanes, 3-PRR:
    0 and 29 %, counted in a scratch copy), so its scalar fallbacks run (Newton with libm
    trigonometry, then the path from the nominal pose), and some 3-RPR boxes reach a
    singularity. (At 300x, 1.5 % of the 3-RPR poses are SINGULAR in one backend and
    NO_CONVERGENCE in the other, the known case of _assert_same, with the previous kernel
    too.)"""
    design = dataclasses.replace(paper_design, eps=paper_design.eps * scale)
    poses = grid_poses(design, 0.0, 0.01)
    fast = local_max_errors_compiled(design, poses, "corners", 21)
    reference = local_max_errors_numpy(design, poses, "corners", 21)
    assert (reference.status == Status.OK).sum() > 0.5 * len(poses)
    _assert_same(design, fast, reference, poses, strict=False)


@needs_numba
def test_threads_give_identical_results(monkeypatch, prr):
    poses = grid_poses(prr, 0.0, 0.004)
    assert len(poses) > 4 * select_backend("auto", "compiled").THREAD_BLOCK_POSES
    monkeypatch.setenv("PARERR_THREADS", "1")
    one = local_max_errors(prr, poses, "auto")
    monkeypatch.setenv("PARERR_THREADS", "3")
    three = local_max_errors(prr, poses, "auto")
    for name in ("status", "max_position_error", "max_orientation_error", "direction_variation"):
        np.testing.assert_array_equal(getattr(one, name), getattr(three, name))


@needs_numba
def test_threads_work_in_a_forked_child(prr):
    """A forked child (multiprocessing workers) gets its own thread pool."""
    poses = grid_poses(prr, 0.0, 0.005)
    assert len(poses) > 4 * select_backend("auto", "compiled").THREAD_BLOCK_POSES
    expected = local_max_errors(prr, poses, "corners").max_position_error
    reader, writer = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: exit without running pytest's teardown
        try:
            values = local_max_errors(prr, poses, "corners").max_position_error
            os.write(writer, b"1" if np.array_equal(values, expected, equal_nan=True) else b"0")
        finally:
            os._exit(0)
    os.close(writer)
    _, status = os.waitpid(pid, 0)
    assert os.read(reader, 1) == b"1" and status == 0


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False])
def test_single_pose_evaluator_gives_the_record_of_local_max_errors(paper_design, compiled):
    if compiled and not compiled_available():
        pytest.skip("numba missing or disabled")
    poses = grid_poses(paper_design, math.radians(10.0), 0.03, stretch=1.3)[:120]
    poses = np.vstack([poses, [[np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    evaluator = SinglePoseEvaluator(
        paper_design, "auto", 21, backend="compiled" if compiled else "numpy"
    )
    reference = (local_max_errors_compiled if compiled else local_max_errors_numpy)(
        paper_design, poses, "auto", 21
    )
    statuses = set()
    for n, (x, y, phi) in enumerate(poses):
        result = evaluator.evaluate(x, y, phi)
        assert isinstance(result, PoseResult)
        if compiled:
            assert result.record() == reference.record(n)
        else:
            _assert_same_record(result.record(), reference.record(n), paper_design)
        statuses.add(result.status)
    assert {Status.OK, Status.INVALID} <= statuses


@needs_numba
def test_single_pose_evaluator_paths_agree(rpr):
    fast = SinglePoseEvaluator(rpr, "edges", 21)
    slow = SinglePoseEvaluator(rpr, "edges", 21, warm_up=False, backend="numpy")
    for x, y in [(0.0, 0.0), (0.1, -0.05), (-0.2, 0.1)]:
        a, b = fast.evaluate(x, y, 0.1), slow.evaluate(x, y, 0.1)
        assert a.status == b.status == Status.OK
        assert a.method == b.method and a.status_detail == b.status_detail
        assert a.max_position_error == pytest.approx(b.max_position_error, rel=1e-9)
        assert a.max_orientation_error == pytest.approx(b.max_orientation_error, rel=1e-9)


def test_single_pose_evaluator_rejects_bad_arguments(rpr):
    with pytest.raises(ValueError, match="method"):
        SinglePoseEvaluator(rpr, "nearest")
    with pytest.raises(ValueError, match="edge_points"):
        SinglePoseEvaluator(rpr, "edges", 1)


def test_exhaustive_single_pose_uses_numpy(rpr):
    evaluator = SinglePoseEvaluator(rpr, "exhaustive", warm_up=False)
    assert not evaluator.compiled


_CHILD = """
import json, sys
import numpy as np
from parerr_ros.accuracy import compiled_available, load_design, local_max_errors, select_backend
design = load_design("paper-3prr")
poses = np.array(json.loads(sys.argv[1]))
result = local_max_errors(design, poses, "auto")
print(json.dumps({"available": compiled_available(),
                  "compiled": select_backend("auto").NAME == "compiled",
                  "records": [result.record(i) for i in range(len(poses))]}))
"""


def test_parerr_no_numba_switches_to_numpy_with_the_same_numbers(prr):
    poses = grid_poses(prr, 0.0, 0.05)[:40]
    child = json_from_child_without_numba(_CHILD, json.dumps(poses.tolist()))
    assert child["available"] is False and child["compiled"] is False
    here = local_max_errors(prr, poses, "auto")
    for n, record in enumerate(child["records"]):
        mine = here.record(n)
        assert record["status"] == mine["status"] and record["method"] == mine["method"]
        for key in ("max_position_error", "max_orientation_error"):
            assert record[key] == pytest.approx(mine[key], rel=1e-9)


def test_newton_keeps_shapes_and_broadcasts(prr):
    poses = grid_poses(prr, 0.0, 0.05)[:6]
    q = kinematics.inverse_kinematics(prr, poses)
    single, converged = kinematics.direct_kinematics_newton(prr, q[0], poses[0])
    assert single.shape == (3,) and converged.shape == () and bool(converged)
    start = np.repeat(poses[:, None, :], 4, axis=1)
    moved = q[:, None, :] + np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]]) * prr.eps
    batch, converged = kinematics.direct_kinematics_newton(prr, moved, start)
    assert batch.shape == (6, 4, 3) and converged.shape == (6, 4) and converged.all()
    for n in range(6):
        one, _ = kinematics.direct_kinematics_newton(prr, moved[n], start[n])
        np.testing.assert_allclose(one, batch[n], rtol=0, atol=1e-15)


def test_error_map_chunks_do_not_change_the_map(monkeypatch, rpr):
    whole = compute_error_map(rpr, 0.0, 0.02, "auto")
    monkeypatch.setattr("parerr_ros.maps.error_map.CHUNK_POSES", 37)
    chunked = compute_error_map(rpr, 0.0, 0.02, "auto")
    np.testing.assert_array_equal(whole.status, chunked.status)
    np.testing.assert_array_equal(whole.max_position_error, chunked.max_position_error)
    np.testing.assert_array_equal(whole.max_orientation_error, chunked.max_orientation_error)

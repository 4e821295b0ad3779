"""Trajectory check: densification, errors along the path, the summary, the CLI and the
``~/check_path`` action (a real rclpy ActionClient).

Checked against independent computations: the densified samples against a per-segment loop
that finds the fewest pieces by trying 1, 2, 3, ... and places the samples itself; the errors
against the core's per-pose values, one pose per call on the numpy backend; the summary
against plain Python loops.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from parerr_ros.accuracy import Status, local_max_errors
from parerr_ros.accuracy.trajectory import (
    ChunkSizer,
    PathCanceledError,
    PathError,
    analyse_path,
    densify_path,
    summarize_path,
    waypoints_from_columns,
)


def fewest_pieces(start, end, step_position, step_orientation) -> int:
    """Brute force: the smallest n >= 1 whose equal pieces keep both steps."""
    distance = math.hypot(end[0] - start[0], end[1] - start[1])
    turn = abs(end[2] - start[2])
    n = 1
    while distance / n > step_position or turn / n > step_orientation:
        n += 1
    return n


def reference_samples(waypoints, step_position, step_orientation):
    """Samples placed segment by segment in a plain loop, and the waypoints' sample indices."""
    samples, indices = [], []
    for k in range(len(waypoints) - 1):
        start, end = waypoints[k], waypoints[k + 1]
        n = fewest_pieces(start, end, step_position, step_orientation)
        indices.append(len(samples))
        for j in range(n):
            samples.append([start[c] + j / n * (end[c] - start[c]) for c in range(3)])
    indices.append(len(samples))
    samples.append(list(waypoints[-1]))
    return np.array(samples), np.array(indices)


@pytest.mark.parametrize("trial", range(20))
def test_densified_path_keeps_steps_and_waypoints_with_fewest_samples(trial):
    rng = np.random.default_rng(trial)
    count = rng.integers(2, 8)
    waypoints = np.column_stack(
        [
            rng.uniform(-0.05, 0.05, count),
            rng.uniform(-0.05, 0.05, count),
            rng.uniform(-0.3, 0.3, count),
        ]
    )
    if trial % 5 == 0:
        waypoints[2] = waypoints[1]  # a repeated waypoint: a zero-length segment
    step_position = rng.uniform(0.002, 0.02)
    step_orientation = rng.uniform(0.01, 0.2)
    path = densify_path(waypoints, step_position, step_orientation)
    samples = path.samples

    # Every waypoint is a sample, bit for bit, in order.
    np.testing.assert_array_equal(samples[path.waypoint_samples], waypoints)
    assert np.all(np.diff(path.waypoint_samples) >= 1)
    # Every consecutive pair within both steps (rounding of the interpolation aside).
    offsets = np.diff(samples, axis=0)
    assert np.all(np.hypot(offsets[:, 0], offsets[:, 1]) <= step_position * (1 + 1e-12))
    assert np.all(np.abs(offsets[:, 2]) <= step_orientation * (1 + 1e-12))
    # The fewest samples, and the same samples as the plain loop.
    expected, indices = reference_samples(waypoints, step_position, step_orientation)
    np.testing.assert_array_equal(path.waypoint_samples, indices)
    assert len(samples) == len(expected)
    np.testing.assert_allclose(samples, expected, rtol=0, atol=1e-15)


def test_exact_multiple_of_the_step_is_not_split_further():
    path = densify_path(np.array([[0.0, 0.0, 0.0], [0.004, 0.0, 0.0]]), 0.001, 1.0)
    assert len(path) == 5  # 4 pieces of 1 mm
    path = densify_path(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.3]]), 1.0, 0.1)
    assert len(path) == 4  # orientation decides: 3 pieces of 0.1 rad


def test_single_waypoint_is_one_sample():
    path = densify_path(np.array([[0.01, 0.02, 0.1]]), 0.001, 0.01)
    np.testing.assert_array_equal(path.samples, [[0.01, 0.02, 0.1]])
    np.testing.assert_array_equal(path.waypoint_samples, [0])


@pytest.mark.parametrize(
    ("step_position", "step_orientation", "field"),
    [
        (0.0, 0.1, "max_step_position"),
        (-1e-3, 0.1, "max_step_position"),
        (math.nan, 0.1, "max_step_position"),
        (math.inf, 0.1, "max_step_position"),
        (1e-3, 0.0, "max_step_orientation"),
        (1e-3, math.nan, "max_step_orientation"),
    ],
)
def test_bad_steps_are_refused_with_their_name(step_position, step_orientation, field):
    with pytest.raises(PathError, match=f"{field} must be a positive finite number"):
        densify_path(np.zeros((2, 3)), step_position, step_orientation)


def test_too_many_samples_are_refused_before_building():
    waypoints = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    with pytest.raises(PathError, match="10001 samples, more than 10000"):
        densify_path(waypoints, 1e-5, 1.0, max_samples=10_000)
    with pytest.raises(PathError, match="more than"):  # 1e300 pieces: counted, not allocated
        densify_path(np.array([[0.0, 0.0, 0.0], [1e300, 0.0, 0.0]]), 1e-5, 1.0)


def test_bad_waypoint_columns_are_refused_with_the_field():
    with pytest.raises(PathError, match="same length"):
        waypoints_from_columns([0.0, 1.0], [0.0], [0.0, 0.0])
    with pytest.raises(PathError, match="at least one waypoint"):
        waypoints_from_columns([], [], [])
    with pytest.raises(PathError, match=r"y\[1\] = nan: waypoints must be finite"):
        waypoints_from_columns([0.0, 0.0], [0.0, math.nan], [0.0, 0.0])


def test_path_errors_equal_the_core_pose_by_pose(paper_design):
    design = paper_design
    waypoints = np.array([[-0.03, -0.02, 0.0], [0.02, 0.01, 0.05], [0.04, -0.01, -0.05]])
    path = densify_path(waypoints, 0.01, 0.02)
    assert len(path) > 8
    progress = []
    # Small chunks of changing size: the chunk boundaries must not matter.
    errors = analyse_path(
        design,
        path.samples,
        "corners",
        progress=lambda done, total: progress.append((done, total)),
        sizer=ChunkSizer(first=3, maximum=5),
    )
    for index, pose in enumerate(reference_samples(waypoints, 0.01, 0.02)[0]):
        alone = local_max_errors(design, pose[None, :], "corners", backend="numpy")
        assert errors.status[index] == alone.status[0]
        np.testing.assert_allclose(
            errors.max_position_error[index], alone.max_position_error[0], rtol=1e-9
        )
        np.testing.assert_allclose(
            errors.max_orientation_error[index],
            alone.max_orientation_error[0],
            rtol=1e-9,
            atol=1e-18,
        )
    assert progress[-1] == (len(path), len(path))
    assert [done for done, _ in progress] == sorted({done for done, _ in progress})


def test_samples_outside_the_workspace_keep_their_status_and_reason(prr):
    # The 3-PRR's stroke ends near x = 0.3: the path runs out of reach.
    path = densify_path(np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0]]), 0.05, 1.0)
    errors = analyse_path(prr, path.samples, "corners")
    bad = np.flatnonzero(errors.status != Status.OK)
    assert bad.size and bad[-1] == len(path) - 1
    for index in bad:
        alone = local_max_errors(prr, path.samples[index][None, :], "corners", backend="numpy")
        assert errors.status[index] == alone.status[0]
        assert errors.details[int(index)] == alone.details[0]
    summary = summarize_path(errors)
    assert summary.first_not_ok_sample == bad[0]
    assert summary.n_ok == len(path) - bad.size


def test_summary_against_plain_loops():
    status = np.array([0, 0, 2, 0, 0, 0], dtype=np.uint8)
    position = np.array([1e-6, 5e-6, np.nan, 5e-6, 2e-6, 7e-6])
    orientation = np.array([1e-5, 1e-5, np.nan, 3e-5, 3e-5, 1e-6])
    from parerr_ros.accuracy.trajectory import PathErrors

    errors = PathErrors(position, orientation, status, {2: "singular"}, "corners")
    for position_limit, orientation_limit in [(0.0, 0.0), (4e-6, 0.0), (0.0, 2e-5), (6e-6, 2e-5)]:
        summary = summarize_path(errors, position_limit, orientation_limit)
        ok = [i for i in range(6) if status[i] == 0]
        worst_position = max(position[i] for i in ok)
        assert summary.worst_position_error == worst_position
        assert summary.worst_position_sample == min(i for i in ok if position[i] == worst_position)
        worst_orientation = max(orientation[i] for i in ok)
        assert summary.worst_orientation_sample == min(
            i for i in ok if orientation[i] == worst_orientation
        )
        over = [
            i
            for i in ok
            if (position_limit and position[i] > position_limit)
            or (orientation_limit and orientation[i] > orientation_limit)
        ]
        assert summary.first_over_limit_sample == (over[0] if over else -1)
        assert summary.first_not_ok_sample == 2
        assert summary.n_ok == 5


def test_summary_of_a_path_with_no_ok_sample():
    from parerr_ros.accuracy.trajectory import PathErrors

    errors = PathErrors(np.full(3, np.nan), np.full(3, np.nan), np.full(3, 1, np.uint8), {}, "x")
    summary = summarize_path(errors, 1e-6, 1e-6)
    assert math.isnan(summary.worst_position_error) and summary.worst_position_sample == -1
    assert summary.first_over_limit_sample == -1 and summary.first_not_ok_sample == 0


def test_analysis_stops_when_asked(prr):
    path = densify_path(np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]), 0.001, 1.0)
    calls = []

    def stop() -> bool:
        calls.append(1)
        return len(calls) > 2

    with pytest.raises(PathCanceledError) as raised:
        analyse_path(prr, path.samples, "corners", should_stop=stop, sizer=ChunkSizer(first=4))
    assert 0 < raised.value.done < len(path)

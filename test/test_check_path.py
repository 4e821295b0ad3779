"""Trajectory check: densification, errors along the path, the summary, the CLI and the
``~/check_path`` action (a real rclpy ActionClient).

Checked against independent computations: the densified samples against a per-segment loop
that finds the fewest pieces by trying 1, 2, 3, ... and places the samples itself; the errors
against the core's per-pose values, one pose per call on the numpy backend; the summary
against plain Python loops.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from support import wait_until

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


# ------------------------------------------------------------------ the ~/check_path action


class ActionHarness:
    """A node serving ``~/check_path`` and a client node, on one executor in a thread.

    ``node`` is the real AccuracyNode when ``real`` is set; otherwise a bare node with the
    action server alone, whose chunks run on a thread pool instead of the worker process
    (``delay`` seconds added per chunk, to make a long path).
    """

    def __init__(self, design=None, delay=0.0, real=False, **parameters):
        import concurrent.futures
        import threading

        import rclpy
        from rclpy.action import ActionClient
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from parerr_msgs.action import CheckPath

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        if real:
            from parerr_ros.ros.node import AccuracyNode

            overrides = [Parameter(name, value=value) for name, value in parameters.items()]
            self.node = AccuracyNode(context=self.context, parameter_overrides=overrides)
            self.pool = None
        else:
            from parerr_ros.ros.path_check import PathCheckServer

            self.node = rclpy.create_node("parerr", context=self.context)
            self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)

            def slow_chunk(function, *args):
                time.sleep(delay)
                return function(*args)

            self.server = PathCheckServer(
                self.node,
                design,
                "corners",
                21,
                parameters.get("position_error_limit", 0.0),
                parameters.get("orientation_error_limit", 0.0),
                lambda function, *args: self.pool.submit(slow_chunk, function, *args),
            )
        self.tester = rclpy.create_node("path_tester", context=self.context)
        self.client = ActionClient(self.tester, CheckPath, "/parerr/check_path")
        # rclpy's client drops a goal's feedback once its result is in, and the two come on
        # separate channels: the goal's last feedback is read from the topic itself.
        self.fractions_on_topic: dict[bytes, list[float]] = {}
        self.tester.create_subscription(
            CheckPath.Impl.FeedbackMessage,
            "/parerr/check_path/_action/feedback",
            self._record_feedback,
            10,
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.tester)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        assert self.client.wait_for_server(timeout_sec=60)

    def send(self, waypoints, step_position, step_orientation, method=""):
        from parerr_msgs.action import CheckPath

        goal = CheckPath.Goal(
            max_step_position=step_position, max_step_orientation=step_orientation, method=method
        )
        goal.x, goal.y, goal.phi = ([float(v) for v in waypoints[:, k]] for k in range(3))
        feedback = []
        future = self.client.send_goal_async(goal, feedback_callback=feedback.append)
        wait_until(future.done, what="goal response")
        goal_handle = future.result()
        assert goal_handle.accepted
        return goal_handle, feedback

    def _record_feedback(self, message) -> None:
        fractions = self.fractions_on_topic.setdefault(bytes(message.goal_id.uuid), [])
        fractions.append(message.feedback.fraction_done)

    def wait_final_feedback(self, goal_handle) -> None:
        """Return once the goal's feedback with fraction done 1 was published."""
        uuid = bytes(goal_handle.goal_id.uuid)
        wait_until(
            lambda: 1.0 in self.fractions_on_topic.get(uuid, ()),
            timeout=10.0,
            what="the final feedback (fraction done 1)",
        )

    def result(self, goal_handle, timeout=120.0):
        future = goal_handle.get_result_async()
        wait_until(future.done, timeout=timeout, what="result")
        return future.result()

    def close(self):
        import rclpy

        self.executor.shutdown(timeout_sec=2.0)
        if self.pool is None:
            self.node.close()
        else:
            self.server.close()
            self.pool.shutdown(wait=True, cancel_futures=True)
        self.node.destroy_node()
        self.tester.destroy_node()
        rclpy.shutdown(context=self.context)


def check_result_against_core(result, design, waypoints, step_position, step_orientation, limits):
    """Every per-sample column and the summary, against independent computations."""
    expected, indices = reference_samples(waypoints, step_position, step_orientation)
    assert result.success, result.message
    assert result.n_samples == len(expected)
    assert list(result.waypoint_samples) == indices.tolist()
    samples = np.column_stack([result.x, result.y, result.phi])
    np.testing.assert_allclose(samples, expected, rtol=0, atol=1e-15)
    position, orientation = (
        np.array(result.max_position_error),
        np.array(result.max_orientation_error),
    )
    status = np.array(result.status)
    details = dict(zip(result.detail_samples, result.details, strict=True))
    for index, pose in enumerate(expected):
        alone = local_max_errors(design, pose[None, :], result.method, backend="numpy")
        assert status[index] == alone.status[0]
        assert details.get(index, "") == alone.details.get(0, "")
        np.testing.assert_allclose(position[index], alone.max_position_error[0], rtol=1e-9)
        np.testing.assert_allclose(
            orientation[index], alone.max_orientation_error[0], rtol=1e-9, atol=1e-18
        )
    ok = [i for i in range(len(expected)) if status[i] == Status.OK]
    worst = max(ok, key=lambda i: (position[i], -i))
    assert result.worst_position_sample == worst
    assert result.worst_position_error == position[worst]
    assert result.worst_orientation_sample == max(ok, key=lambda i: (orientation[i], -i))
    position_limit, orientation_limit = limits
    over = [
        i
        for i in ok
        if (position_limit and position[i] > position_limit)
        or (orientation_limit and orientation[i] > orientation_limit)
    ]
    assert result.first_over_limit_sample == (over[0] if over else -1)
    not_ok = [i for i in range(len(expected)) if status[i] != Status.OK]
    assert result.first_not_ok_sample == (not_ok[0] if not_ok else -1)
    assert (result.position_error_limit, result.orientation_error_limit) == limits


@pytest.fixture
def bare_action(prr):
    harness = ActionHarness(prr, delay=0.05, position_error_limit=11.5e-6)
    yield harness
    harness.close()


def test_action_result_and_feedback(bare_action, prr):
    from action_msgs.msg import GoalStatus

    waypoints = np.array([[-0.05, -0.04, 0.0], [0.05, 0.02, 0.1], [0.1, -0.05, -0.1]])
    goal_handle, feedback = bare_action.send(waypoints, 0.001, 0.005)
    answer = bare_action.result(goal_handle)
    assert answer.status == GoalStatus.STATUS_SUCCEEDED
    check_result_against_core(answer.result, prr, waypoints, 0.001, 0.005, (11.5e-6, 0.0))
    assert answer.result.first_over_limit_sample > 0  # the limit is crossed along the path
    bare_action.wait_final_feedback(goal_handle)
    fractions = bare_action.fractions_on_topic[bytes(goal_handle.goal_id.uuid)]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert len({f for f in fractions}) > 2  # it went through several chunks
    assert all(m.feedback.n_samples == answer.result.n_samples for m in feedback)


def test_action_cancel_is_honoured(prr):
    from action_msgs.msg import GoalStatus

    harness = ActionHarness(prr, delay=0.3)  # 0.3 s per chunk: a long path
    try:
        waypoints = np.array([[-0.05, 0.0, 0.0], [0.05, 0.0, 0.0]])
        goal_handle, feedback = harness.send(waypoints, 1e-5, 1.0)  # 10,001 samples
        wait_until(lambda: len(feedback) >= 2, what="feedback")
        cancel = goal_handle.cancel_goal_async()
        wait_until(cancel.done, what="cancel response")
        assert len(cancel.result().goals_canceling) == 1
        answer = harness.result(goal_handle, timeout=10.0)
        assert answer.status == GoalStatus.STATUS_CANCELED
        assert not answer.result.success and "canceled after" in answer.result.message
        # A new goal runs at once afterwards.
        goal_handle, _ = harness.send(waypoints[:1], 1e-3, 1.0)
        assert harness.result(goal_handle).result.n_samples == 1
    finally:
        harness.close()


@pytest.mark.parametrize(
    ("waypoints", "steps", "text"),
    [
        (np.zeros((2, 3)), (0.0, 0.1), "max_step_position must be a positive finite number"),
        (np.zeros((2, 3)), (1e-3, math.inf), "max_step_orientation must be a positive finite"),
        (np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), (1e-6, 1.0), "more than 1000000"),
        (np.array([[0.0, math.nan, 0.0]]), (1e-3, 0.1), "y[0] = nan: waypoints must be finite"),
        (np.zeros((0, 3)), (1e-3, 0.1), "at least one waypoint"),
    ],
)
def test_action_refuses_bad_goals_with_the_reason(bare_action, waypoints, steps, text):
    from action_msgs.msg import GoalStatus

    goal_handle, _ = bare_action.send(waypoints, *steps)
    answer = bare_action.result(goal_handle)
    assert answer.status == GoalStatus.STATUS_ABORTED
    assert not answer.result.success and text in answer.result.message


def test_action_refuses_an_unknown_method(bare_action):
    goal_handle, _ = bare_action.send(np.zeros((1, 3)), 1e-3, 0.1, method="nope")
    answer = bare_action.result(goal_handle)
    assert not answer.result.success and "method" in answer.result.message


# ------------------------------------------------------------------ parerr check-path


def run_cli(argv, capsys):
    from parerr_ros.cli.main import main

    try:
        code = main(argv)
    except SystemExit as stop:  # argparse's errors and exits
        code = stop.code
    out, err = capsys.readouterr()
    return code, out, err


def write_waypoints(path, rows, angle="phi_deg"):
    path.write_text(f"x,y,{angle}\n" + "".join(",".join(map(str, row)) + "\n" for row in rows))
    return path


def test_cli_json_equals_the_core_at_independent_samples(tmp_path, capsys, prr):
    import json

    rows = [(-0.05, -0.04, 0.0), (0.05, 0.02, 5.0), (0.02, -0.03, -3.0)]
    csv_path = write_waypoints(tmp_path / "path.csv", rows)
    code, out, _ = run_cli(
        [
            "check-path",
            "--robot",
            "paper-3prr",
            "--poses",
            str(csv_path),
            "--max-step",
            "0.005",
            "--max-step-orientation",
            "0.02",
            "--method",
            "corners",
            "--json",
        ],
        capsys,
    )
    assert code == 0
    record = json.loads(out)
    waypoints = np.array([[x, y, math.radians(p)] for x, y, p in rows])
    expected, indices = reference_samples(waypoints, 0.005, 0.02)
    assert record["n_samples"] == len(expected) and record["waypoint_samples"] == indices.tolist()
    columns = record["samples"]
    np.testing.assert_allclose(
        np.column_stack([columns["x"], columns["y"], columns["phi"]]), expected, atol=1e-15
    )
    for index, pose in enumerate(expected):
        alone = local_max_errors(prr, pose[None, :], "corners", backend="numpy")
        assert columns["status"][index] == "ok" and alone.status[0] == Status.OK
        np.testing.assert_allclose(
            columns["max_position_error"][index], alone.max_position_error[0], rtol=1e-9
        )
    worst = int(np.argmax(columns["max_position_error"]))
    assert record["worst_position_sample"] == worst
    assert record["first_not_ok_sample"] == -1 and record["first_over_limit_sample"] == -1


def test_cli_exit_status_follows_the_limits_and_the_statuses(tmp_path, capsys):
    inside = write_waypoints(tmp_path / "in.csv", [(-0.05, 0.0, 0.0), (0.05, 0.0, 0.0)])
    base = ["check-path", "--robot", "paper-3prr", "--max-step", "0.01", "--method", "corners"]
    code, out, _ = run_cli([*base, "--poses", str(inside)], capsys)
    assert code == 0 and "samples OK: 11 of 11" in out and "µm" in out and "deg" in out
    code, out, _ = run_cli([*base, "--poses", str(inside), "--limit-position", "1e-6"], capsys)
    assert code == 1 and "first sample over them: sample 0" in out
    code, out, _ = run_cli([*base, "--poses", str(inside), "--limit-position", "1e-3"], capsys)
    assert code == 0 and "first sample over them: none" in out
    leaving = write_waypoints(tmp_path / "out.csv", [(0.0, 0.0, 0.0), (0.6, 0.0, 0.0)])
    code, out, _ = run_cli([*base, "--poses", str(leaving)], capsys)
    assert code == 1 and "first sample not OK" in out and "cannot reach" in out


@pytest.mark.parametrize(
    ("extra", "text"),
    [
        (["--max-step", "0"], "--max-step must be a positive finite number"),
        (["--max-step", "0.01", "--max-step-orientation", "-1"], "--max-step-orientation must"),
        (["--max-step", "0.01", "--limit-position", "nan"], "--limit-position must be"),
        (["--max-step", "1e-9"], "more than 1000000"),
    ],
)
def test_cli_refuses_bad_steps_and_limits(tmp_path, capsys, extra, text):
    csv_path = write_waypoints(tmp_path / "p.csv", [(0.0, 0.0, 0.0), (0.05, 0.0, 0.0)])
    code, _, err = run_cli(["check-path", "--poses", str(csv_path), *extra], capsys)
    assert code == 2 and text in err


def test_cli_takes_phi_in_radians(tmp_path, capsys):
    import json

    csv_path = write_waypoints(tmp_path / "p.csv", [(0.0, 0.0, 0.0), (0.0, 0.0, 0.1)], "phi")
    code, out, _ = run_cli(
        [
            "check-path",
            "--poses",
            str(csv_path),
            "--max-step",
            "0.001",
            "--max-step-orientation",
            "0.025",
            "--json",
        ],
        capsys,
    )
    record = json.loads(out)
    assert code == 0 and record["n_samples"] == 5 and record["samples"]["phi"][-1] == 0.1


@pytest.mark.process
def test_action_on_the_node_while_the_pose_stream_is_answered(prr):
    """The node's own ~/check_path: goal, feedback, result (against the core at every sample)
    and cancel, while commanded poses keep being answered during the goal."""
    from action_msgs.msg import GoalStatus
    from geometry_msgs.msg import PoseStamped

    from parerr_msgs.msg import PoseError

    harness = ActionHarness(real=True, robot="paper-3prr", position_error_limit=11.5e-6)
    try:
        answers = []
        harness.tester.create_subscription(PoseError, "/parerr/pose_error", answers.append, 1000)
        publisher = harness.tester.create_publisher(PoseStamped, "/commanded_pose", 1000)
        wait_until(lambda: publisher.get_subscription_count() > 0, what="pose subscription")
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.orientation.w = 0.01, 1.0

        waypoints = np.array([[-0.05, -0.04, 0.0], [0.05, 0.02, 0.1], [0.1, -0.05, -0.1]])
        goal_handle, feedback = harness.send(waypoints, 0.001, 0.005, method="corners")
        sent = 0
        result_future = goal_handle.get_result_async()
        while not result_future.done():  # poses at ~50 Hz for as long as the goal runs
            publisher.publish(pose)
            sent += 1
            time.sleep(0.02)
        answer = result_future.result()
        assert answer.status == GoalStatus.STATUS_SUCCEEDED, answer.result.message
        check_result_against_core(answer.result, prr, waypoints, 0.001, 0.005, (11.5e-6, 0.0))
        harness.wait_final_feedback(goal_handle)
        wait_until(lambda: len(answers) == sent, what="an answer to every pose sent")

        # Cancel a long goal on the node; the next goal runs at once.
        goal_handle, feedback = harness.send(
            np.array([[-0.05, 0.0, 0.0], [0.05, 0.0, 0.0]]), 2e-6, 1.0
        )
        wait_until(lambda: any(m.feedback.samples_done > 0 for m in feedback), what="progress")
        cancel = goal_handle.cancel_goal_async()
        wait_until(cancel.done, what="cancel response")
        answer = harness.result(goal_handle, timeout=30.0)
        assert answer.status == GoalStatus.STATUS_CANCELED
        assert answer.result.message.startswith("canceled after")
        goal_handle, _ = harness.send(waypoints[:1], 1e-3, 0.1)
        assert harness.result(goal_handle).result.n_samples == 1
    finally:
        harness.close()


@pytest.mark.slow
def test_feedback_goes_on_while_a_chunk_is_computed(prr):
    """One chunk that takes 2 s: the feedback does not wait for it (every 0.25 s, so about 8
    messages while it runs; 3 leave room for a loaded machine)."""
    harness = ActionHarness(prr, delay=2.0)
    try:
        goal_handle, feedback = harness.send(np.array([[0.0, 0.0, 0.0]]), 1e-3, 0.1)
        answer = harness.result(goal_handle)
        assert answer.result.success, answer.result.message
        waiting = [m for m in feedback if m.feedback.samples_done == 0]
        assert len(waiting) >= 3, f"{len(feedback)} feedback messages"
        harness.wait_final_feedback(goal_handle)
    finally:
        harness.close()

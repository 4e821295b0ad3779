"""JointState input: joint readings to poses (the direct kinematics), reading checks, the
JointState CDR reader, and the node's ``~/joint_pose_error`` answers.

The direct kinematics is checked against an independent one: the paper robots' closure
equations written here from docs/robots.md (not from the package's leg models), solved by
scipy's least squares from a grid of starts, and against poses known by construction (the
readings are the inverse kinematics of a chosen pose, again written here).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares
from support import wait_until

from parerr_ros.accuracy import Status
from parerr_ros.accuracy.joint_readings import (
    JointPoseSolver,
    check_joint_readings,
    joint_reading_text,
)

ALPHA = np.radians([210.0, 330.0, 90.0])
RADIAL = np.stack([np.cos(ALPHA), np.sin(ALPHA)], axis=-1)  # e_i
TANGENT = np.stack([-np.sin(ALPHA), np.cos(ALPHA)], axis=-1)  # t_i
BASE = 0.35 * RADIAL
PLATFORM = 0.1 * RADIAL
LINK = 0.4


def platform_points(pose):
    x, y, phi = pose
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[x + c * px - s * py, y + s * px + c * py] for px, py in PLATFORM])


def rpr_joints(pose):
    """robots.md: q_i = direction angle of A_i -> B_i."""
    d = platform_points(pose) - BASE
    return np.arctan2(d[:, 1], d[:, 0])


def prr_joints(pose):
    """robots.md: q_i = (C_i - A_i).u_i + mode sqrt(L^2 - ((C_i - A_i).e_i)^2), mode -1."""
    d = platform_points(pose) - BASE
    along = np.sum(d * TANGENT, axis=1)
    across = np.sum(d * RADIAL, axis=1)
    return along - np.sqrt(LINK**2 - across**2)


def rpr_residual(pose, q):
    d = platform_points(pose) - BASE
    return d[:, 0] * np.sin(q) - d[:, 1] * np.cos(q)


def prr_residual(pose, q):
    r = platform_points(pose) - (BASE + q[:, None] * TANGENT)
    return np.hypot(r[:, 0], r[:, 1]) - LINK


ROBOTS = {"paper-3rpr": (rpr_joints, rpr_residual), "paper-3prr": (prr_joints, prr_residual)}


def all_solutions(residual, q):
    """Every direct-kinematics solution scipy finds from a grid of starts (distinct ones)."""
    found = []
    for x in np.linspace(-0.3, 0.3, 5):
        for y in np.linspace(-0.3, 0.3, 5):
            for phi in np.linspace(-math.pi, math.pi, 8, endpoint=False):
                fit = least_squares(residual, [x, y, phi], args=(q,), xtol=1e-15, ftol=1e-15)
                if np.max(np.abs(fit.fun)) < 1e-11:
                    pose = fit.x.copy()
                    pose[2] = math.remainder(pose[2], 2 * math.pi)
                    if all(np.max(np.abs(pose - other)) > 1e-7 for other in found):
                        found.append(pose)
    return found


def random_poses(design, count, seed):
    rng = np.random.default_rng(seed)
    poses = []
    while len(poses) < count:
        x, y = rng.uniform(-0.2, 0.2, 2)
        if design.workspace.contains(np.array([[x, y]]))[0] and abs(x) + abs(y) < 0.2:
            poses.append([x, y, rng.uniform(-0.15, 0.15)])
    return np.array(poses)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_poses_from_readings_are_the_poses_the_readings_came_from(name, request):
    design = request.getfixturevalue("rpr" if name == "paper-3rpr" else "prr")
    joints, residual = ROBOTS[name]
    solver = JointPoseSolver(design)
    poses = random_poses(design, 12, seed=1)
    q = np.array([joints(pose) for pose in poses])
    solved, found = solver.solve(q)  # no start: continuation from the home pose
    assert found.all()
    np.testing.assert_allclose(solved, poses, rtol=0, atol=1e-10)
    for pose, readings in zip(solved, q, strict=True):
        assert np.max(np.abs(residual(pose, readings))) < 1e-12  # the independent closure


def solve_with(solver, way, q, start=None):
    """The solver's array path (``solve``) or its one-reading path (``solve_one``)."""
    return solver.solve(q, start) if way == "arrays" else solver.solve_one(q, start)


@pytest.mark.parametrize("way", ["arrays", "one"])
@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_the_other_assembly_modes_are_not_taken(name, way, request):
    """scipy finds every solution; started at any other one, the solver still returns the pose
    of the readings (the home pose's assembly mode, the design's working modes)."""
    design = request.getfixturevalue("rpr" if name == "paper-3rpr" else "prr")
    joints, residual = ROBOTS[name]
    solver = JointPoseSolver(design)
    pose = np.array([0.03, -0.02, 0.08])
    q = joints(pose)
    solutions = all_solutions(residual, q)
    others = [s for s in solutions if np.max(np.abs(s - pose)) > 1e-7]
    assert any(np.max(np.abs(s - pose)) < 1e-9 for s in solutions)
    assert others, "the closure should have more than one solution"
    for other in others:
        solved, found = solve_with(solver, way, q, start=other)
        assert found
        np.testing.assert_allclose(solved, pose, rtol=0, atol=1e-10)


@pytest.mark.parametrize("way", ["arrays", "one"])
def test_a_stream_of_readings_is_tracked_from_the_last_pose(prr, way):
    solver = JointPoseSolver(prr)
    path = np.column_stack(
        [np.linspace(-0.05, 0.05, 40), np.linspace(0.02, -0.03, 40), np.linspace(0, 0.1, 40)]
    )
    last = None
    for pose in path:
        solved, found = solve_with(solver, way, prr_joints(pose), start=last)
        assert found
        np.testing.assert_allclose(solved, pose, rtol=0, atol=1e-10)
        last = solved


@pytest.mark.parametrize("way", ["arrays", "one"])
def test_revolute_readings_a_turn_apart_give_the_same_pose(rpr, way):
    solver = JointPoseSolver(rpr)
    pose = np.array([0.02, 0.04, -0.05])
    q = rpr_joints(pose) + np.array([2 * math.pi, 0.0, -2 * math.pi])
    solved, found = solve_with(solver, way, q, start=pose + 0.01)
    assert found
    np.testing.assert_allclose(solved, pose, rtol=0, atol=1e-10)


@pytest.mark.parametrize("way", ["arrays", "one"])
def test_readings_with_no_pose_are_not_found(prr, way):
    solver = JointPoseSolver(prr)
    # Within the stroke, but the three sliders far apart: no link closes.
    solved, found = solve_with(solver, way, np.array([0.25, -0.45, 0.25]), np.zeros(3))
    assert not found and np.all(np.isnan(solved))


def test_reading_checks(prr):
    low, high = prr.legs[1].joint_limits
    q = np.array(
        [
            [0.0, 0.0, 0.0],
            [math.nan, 0.0, 0.0],
            [0.0, high + 1e-6, 0.0],
            [0.0, 0.0, low - 1.0],
            [0.0, high + 1.0, math.inf],  # a non-finite reading outranks a limit
        ]
    )
    status, leg = check_joint_readings(prr, q)
    assert status.tolist() == [Status.OK, Status.INVALID, Status.UNREACHABLE, Status.UNREACHABLE, 3]
    assert leg.tolist() == [-1, 0, 1, 2, 2]
    assert "joint 2 reading" in joint_reading_text(prr, Status.UNREACHABLE, 1, high + 1e-6)
    assert "outside its limits" in joint_reading_text(prr, Status.UNREACHABLE, 1, high + 1e-6)
    assert "NaN or infinite" in joint_reading_text(prr, Status.INVALID, 0, math.nan)


# ------------------------------------------------------------------ JointState bytes


def random_joint_state(rng, frame_id):
    from sensor_msgs.msg import JointState

    message = JointState()
    message.header.frame_id = frame_id
    message.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
    message.header.stamp.nanosec = int(rng.integers(0, 10**9))
    count = int(rng.integers(0, 6))
    message.name = ["j" * int(rng.integers(1, 9)) + f"_{i}" + "é" * (i % 2) for i in range(count)]
    message.position = rng.normal(size=int(rng.integers(0, 6))).tolist()
    message.velocity = rng.normal(size=int(rng.integers(0, 3))).tolist()
    message.effort = rng.normal(size=int(rng.integers(0, 3))).tolist()
    return message


@pytest.mark.parametrize("frame_id", ["", "s", "stage", "stage_frame_7"])
def test_read_joint_state_matches_rclpy(frame_id):
    from rclpy.serialization import serialize_message

    from parerr_ros.ros.joint_cdr import read_joint_state

    rng = np.random.default_rng(len(frame_id))
    for _ in range(50):
        message = random_joint_state(rng, frame_id)
        header, names, positions = read_joint_state(serialize_message(message))
        assert names == list(message.name)
        assert positions == tuple(message.position)
        # The header bytes are the serialized header: the message's stamp and frame.
        sec, nanosec, length = np.frombuffer(header[:12], dtype="<i4, <u4, <u4")[0]
        assert (sec, nanosec) == (message.header.stamp.sec, message.header.stamp.nanosec)
        assert header[12 : 12 + length - 1].decode() == frame_id


def test_truncated_joint_state_bytes_are_refused():
    from rclpy.serialization import serialize_message

    from parerr_ros.ros.cdr import CdrError
    from parerr_ros.ros.joint_cdr import read_joint_state

    message = random_joint_state(np.random.default_rng(3), "stage")
    message.name, message.position = ["a", "b", "c"], [1.0, 2.0, 3.0]
    message.velocity, message.effort = [], []
    raw = serialize_message(message)
    import struct

    end = raw.index(struct.pack("<3d", 1.0, 2.0, 3.0)) + 24  # where the positions end
    for cut in range(4, end):
        with pytest.raises(CdrError):
            read_joint_state(raw[:cut])
    with pytest.raises(CdrError, match="little-endian"):
        read_joint_state(b"\x00\x00" + raw[2:])


def test_sequence_gaps_are_counted_per_publisher():
    from parerr_ros.ros.raw_stream import SequenceGaps

    gaps = SequenceGaps()
    a, b = {"data": b"a"}, {"data": b"b"}
    counts = [
        gaps.missing({"publication_sequence_number": n, "publisher_gid": gid})
        for n, gid in [(1, a), (2, a), (1, b), (5, a), (4, a), (3, b), (6, a)]
    ]
    assert counts == [0, 0, 0, 2, 0, 1, 0]
    assert gaps.missing({}) == 0


def test_readings_by_name():
    from parerr_ros.ros.joint_stream import readings_by_name

    names = ("q1", "q2", "q3")
    q, reason = readings_by_name(names, ["x", "q3", "q1", "q2"], (9.0, 3.0, 1.0, 2.0))
    assert q.tolist() == [1.0, 2.0, 3.0] and reason == ""
    q, reason = readings_by_name(names, ["q1", "q3"], (1.0, 3.0))
    assert np.isnan(q[1]) and "joint_names 'q2' missing from the JointState" in reason
    q, reason = readings_by_name(names, ["q1", "q2", "q3"], (1.0, 2.0))
    assert "3 names but 2 positions: no position for 'q3'" in reason
    q, reason = readings_by_name(names, ["q1", "q2", "q3", "q2"], (1.0, 2.0, 3.0, 4.0))
    assert "names 'q2' more than once" in reason


# ------------------------------------------------------------------ the node's joint stream


JOINTS = ("slider_1", "slider_2", "slider_3")


class JointHarness:
    """A node with a JointStream (or the whole AccuracyNode, ``real``), a publisher of
    JointState and a subscriber of ``/parerr/joint_pose_error``, on one executor."""

    def __init__(self, design, real=False, **parameters):
        import threading
        from types import SimpleNamespace

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState

        from parerr_msgs.msg import PoseError
        from parerr_ros.accuracy import SinglePoseEvaluator

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.log = []
        if real:
            from parerr_ros.ros.node import AccuracyNode

            overrides = [Parameter(name, value=value) for name, value in parameters.items()]
            self.node = AccuracyNode(context=self.context, parameter_overrides=overrides)
        else:
            from parerr_ros.ros.diagnostics import DiagnosticsState
            from parerr_ros.ros.joint_stream import JointStream

            self.node = rclpy.create_node("parerr", context=self.context)
            settings = SimpleNamespace(position_error_limit=0.0, orientation_error_limit=0.0)
            self.diagnostics = DiagnosticsState(settings)
            self.evaluator = SinglePoseEvaluator(design, "corners", backend="numpy")
            self.stream = JointStream(
                self.node, "joint_states", JOINTS, 100, self.evaluator, self.diagnostics, self
            )
        self.tester = rclpy.create_node("joint_tester", context=self.context)
        self.received = []
        self.tester.create_subscription(
            PoseError, "/parerr/joint_pose_error", self.received.append, 100
        )
        self.publisher = self.tester.create_publisher(JointState, "/joint_states", 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.tester)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        wait_until(lambda: self.publisher.get_subscription_count() > 0)
        wait_until(lambda: self.tester.count_publishers("/parerr/joint_pose_error") > 0)

    def write_serialized(self, topic, raw, *stamps):  # the log's interface, recorded
        self.log.append((topic, raw))

    def send(self, positions, names=JOINTS, stamp_ns=0, frame="stage"):
        from sensor_msgs.msg import JointState

        message = JointState(name=list(names), position=[float(v) for v in positions])
        message.header.frame_id = frame
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, 10**9)
        count = len(self.received)
        self.publisher.publish(message)
        wait_until(lambda: len(self.received) > count, what="joint_pose_error")
        return self.received[-1]

    def close(self):
        import rclpy

        self.executor.shutdown(timeout_sec=2.0)
        if hasattr(self.node, "close"):
            self.node.close()
        self.node.destroy_node()
        self.tester.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def joint_harness(prr):
    harness = JointHarness(prr)
    yield harness
    harness.close()


def test_each_joint_state_is_answered_with_its_pose_and_errors(joint_harness, prr):
    from parerr_ros.accuracy import local_max_errors

    poses = random_poses(prr, 6, seed=7)
    for index, pose in enumerate(poses):
        answer = joint_harness.send(prr_joints(pose), stamp_ns=1000 + index, frame="stage")
        assert answer.header.stamp.nanosec == 1000 + index and answer.header.frame_id == "stage"
        assert answer.status == Status.OK, answer.status_detail
        np.testing.assert_allclose([answer.x, answer.y, answer.phi], pose, rtol=0, atol=1e-10)
        np.testing.assert_allclose(answer.nominal_joints, prr_joints(pose), rtol=0, atol=1e-10)
        core = local_max_errors(prr, pose[None, :], "corners", backend="numpy")
        np.testing.assert_allclose(answer.max_position_error, core.max_position_error[0], rtol=1e-7)
        np.testing.assert_allclose(
            answer.max_orientation_error, core.max_orientation_error[0], rtol=1e-6, atol=1e-15
        )
    # Logged: each JointState's bytes and each reply's bytes, in order.
    topics = [topic for topic, _ in joint_harness.log]
    assert topics == ["/joint_states", "/parerr/joint_pose_error"] * len(poses)


def test_bad_readings_get_their_status_and_reason(joint_harness, prr):
    high = prr.legs[2].joint_limits[1]
    good = prr_joints(np.array([0.01, 0.02, 0.0]))
    cases = [
        (good[:2], JOINTS[:2], Status.INVALID, "'slider_3' missing from the JointState"),
        ([good[0], math.nan, good[2]], JOINTS, Status.INVALID, "joint 2 reading is nan"),
        ([good[0], good[1], high + 0.01], JOINTS, Status.UNREACHABLE, "outside its limits"),
        ([0.25, -0.45, 0.25], JOINTS, Status.NO_CONVERGENCE, "found no pose"),
    ]
    for positions, names, status, text in cases:
        answer = joint_harness.send(positions, names=names, stamp_ns=77)
        assert answer.status == status and text in answer.status_detail
        assert answer.header.stamp.nanosec == 77
        assert math.isnan(answer.x) and math.isnan(answer.max_position_error)
    # After the failures, a good reading is solved again (from the home pose).
    answer = joint_harness.send(good)
    assert answer.status == Status.OK
    np.testing.assert_allclose([answer.x, answer.y, answer.phi], [0.01, 0.02, 0.0], atol=1e-10)
    counts = joint_harness.diagnostics.counts
    assert counts["error"] == 4 and counts["ok"] == 1


def test_sequence_gaps_of_joint_states_are_counted_as_dropped(joint_harness, prr):
    """A publisher's sequence numbers 1, 2, 5, 9: 2 + 3 messages never reached the node."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    raw = serialize_message(JointState(name=list(JOINTS), position=[0.0, 0.0, 0.0]))
    gid = {"data": b"publisher-under-test"}
    count = len(joint_harness.received)
    for sequence in (1, 2, 5, 9):
        joint_harness.stream._answer(
            raw, {"publication_sequence_number": sequence, "publisher_gid": gid}
        )
    assert joint_harness.diagnostics.dropped == 5
    wait_until(lambda: len(joint_harness.received) == count + 4, what="4 answers")


@pytest.mark.process
def test_node_answers_joint_states_and_logs_them(tmp_path, prr):
    from parerr_ros.logs.reader import iter_messages

    log = tmp_path / "joints.mcap"
    harness = JointHarness(
        prr,
        real=True,
        robot="paper-3prr",
        method="corners",
        joint_state_topic="/joint_states",
        joint_names=list(JOINTS),
        mcap_path=str(log),
    )
    try:
        poses = random_poses(prr, 5, seed=11)
        answers = [harness.send(prr_joints(p), stamp_ns=500 + i) for i, p in enumerate(poses)]
        answers.append(harness.send([math.nan, 0.0, 0.0], stamp_ns=505))
    finally:
        harness.close()
    for answer, pose in zip(answers, poses, strict=False):
        assert answer.status == Status.OK
        np.testing.assert_allclose([answer.x, answer.y, answer.phi], pose, atol=1e-10)
    assert (
        answers[-1].status == Status.INVALID
        and "joint 1 reading is nan" in answers[-1].status_detail
    )
    logged = list(iter_messages(log, ["/joint_states", "/parerr/joint_pose_error"]))
    readings = [m.message for m in logged if m.topic == "/joint_states"]
    replies = [m.message for m in logged if m.topic == "/parerr/joint_pose_error"]
    assert [m.header.stamp.nanosec for m in readings] == list(range(500, 506))
    assert [m.header.stamp.nanosec for m in replies] == list(range(500, 506))
    assert [m.x for m in replies[:-1]] == [a.x for a in answers[:-1]]


@pytest.mark.process
@pytest.mark.parametrize(
    ("names", "text"),
    [
        (["a", "b"], "joint_names: must be three joint names"),
        (["a", "b", "a"], "joint_names: must be three different names"),
        (["a", "", "c"], "joint_names: must be three non-empty names"),
    ],
)
def test_bad_joint_names_stop_start_up_with_the_parameter_named(names, text):
    import rclpy
    from rclpy.parameter import Parameter

    from parerr_ros.ros.node import AccuracyNode
    from parerr_ros.ros.parameters import ConfigError

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        overrides = [
            Parameter("joint_state_topic", value="joint_states"),
            Parameter("joint_names", value=names),
        ]
        with pytest.raises(ConfigError, match=text):
            AccuracyNode(context=context, parameter_overrides=overrides)
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("way", ["arrays", "one"])
def test_absurd_readings_and_starts_give_no_pose_and_no_warning(rpr, way):
    solver = JointPoseSolver(rpr)  # revolute joints without limits: every finite value passes
    for q in ([1e300, 0.0, 0.0], [1e17, -1e300, 3.0], [1e-300, 1e8, -3.0]):
        for start in (None, np.array([1e300, 0.0, 0.0]), np.array([0.0, 0.0, 1e300])):
            solved, found = solve_with(solver, way, np.array(q), start)
            assert found in (True, False)
            if found:  # a pose only if it closes the independent equations
                assert np.max(np.abs(rpr_residual(solved, np.array(q)))) < 1e-9

"""Bounds on the live pose topic (issue 24, item 5): an oversized frame_id or message is
answered INVALID with an emptied frame_id and logged as a small well-formed stand-in; Pose2D
theta beyond 2 pi is answered and warned about, beyond 1e6 rad refused."""

from __future__ import annotations

import math
import signal

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from support import NodeClient, pose_stamped, start_node, stop, wait_until, write_params

from parerr_msgs.msg import PoseError
from parerr_ros.ros.cdr import MAX_FRAME_ID_BYTES, MAX_POSE_MESSAGE_BYTES

pytestmark = pytest.mark.process


@pytest.fixture
def client():
    instance = NodeClient()
    yield instance
    instance.close()


def test_oversized_frame_ids_and_messages_are_invalid_and_not_logged(tmp_path, client):
    log = tmp_path / "bounds.mcap"
    process = start_node(write_params(tmp_path / "p.yaml", robot="paper-3prr", mcap_path=str(log)))
    try:
        client.wait_connected(process)
        at_limit = "f" * MAX_FRAME_ID_BYTES
        sent = {
            1: pose_stamped(0.0, 0.0, 0.0, frame=at_limit, stamp_ns=1),  # accepted
            2: pose_stamped(0.0, 0.0, 0.0, frame=at_limit + "f", stamp_ns=2),
            3: pose_stamped(0.0, 0.0, 0.0, frame="g" * 5_000_000, stamp_ns=3),
        }
        for message in sent.values():
            client.publisher.publish(message)
        # A well-formed pose followed by junk: a message over the size bound.
        padded = serialize_message(pose_stamped(0.0, 0.0, 0.0, stamp_ns=4)) + bytes(5000)
        client.publisher.publish(padded)
        wait_until(lambda: len(client.received) == 4, what="four answers")
    finally:
        code, stderr = stop(process, signal.SIGINT)
    assert code == 0, stderr
    answers = client.received
    assert answers[1].status == PoseError.STATUS_OK and answers[1].header.frame_id == at_limit
    too_long = f"frame_id is {MAX_FRAME_ID_BYTES + 1} bytes, more than the {MAX_FRAME_ID_BYTES}"
    too_large = f"bytes, more than the {MAX_POSE_MESSAGE_BYTES} accepted"
    assert too_long in answers[2].status_detail
    assert too_large in answers[3].status_detail and too_large in answers[4].status_detail
    assert f"message is {len(padded)} bytes" in answers[4].status_detail
    for stamp in (2, 3, 4):
        assert answers[stamp].status == PoseError.STATUS_INVALID
        assert answers[stamp].header.frame_id == "" and answers[stamp].header.stamp.nanosec == stamp
        assert math.isnan(answers[stamp].x)
    # The log holds every message, all readable, none with the oversized bytes.
    assert log.stat().st_size < 100_000, log.stat().st_size
    commanded = {}
    with log.open("rb") as stream:
        for _, channel, _, message in make_reader(
            stream, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            if channel.topic == "/commanded_pose":
                commanded[message.header.stamp.nanosec] = message
    assert sorted(commanded) == [1, 2, 3, 4]
    assert commanded[1].header.frame_id == at_limit
    for stamp in (2, 3, 4):
        assert commanded[stamp].header.frame_id == ""
        assert math.isnan(commanded[stamp].pose.position.x)


def test_pose2d_theta_beyond_two_pi_is_answered_and_warned(tmp_path):
    import rclpy
    from geometry_msgs.msg import Pose2D
    from rclpy.executors import SingleThreadedExecutor

    params = write_params(tmp_path / "p.yaml", robot="paper-3prr", pose_type="Pose2D")
    process = start_node(params)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("theta_tester", context=context)
    answers = []
    node.create_subscription(PoseError, "/parerr/pose_error", answers.append, 10)
    publisher = node.create_publisher(Pose2D, "/commanded_pose", 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline_spin = lambda: executor.spin_once(timeout_sec=0.05)  # noqa: E731
        wait_until(
            lambda: deadline_spin() or publisher.get_subscription_count() > 0,
            what="the node's subscription",
        )
        wait_until(lambda: deadline_spin() or node.count_publishers("/parerr/pose_error") > 0)
        for theta in (5.0, 2 * math.pi + 0.5, 1e308):
            publisher.publish(Pose2D(x=0.0, y=0.0, theta=theta))
            count = len(answers)
            wait_until(lambda count=count: deadline_spin() or len(answers) > count)
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.shutdown(context=context)
        code, stderr = stop(process)
    assert code == 0, stderr
    ok, invalid = PoseError.STATUS_OK, PoseError.STATUS_INVALID
    assert [answer.status for answer in answers] == [ok, ok, invalid], answers
    assert "1e+308 rad is beyond 1e+06 rad: not an angle" in answers[2].status_detail
    warnings = [line for line in stderr.splitlines() if "theta" in line]
    assert len(warnings) == 1 and "theta = 6.78319 rad is beyond 2 pi" in warnings[0], stderr


def test_diagnostics_go_idle_at_ok_when_the_stream_stops(tmp_path, client):
    """One pose above the position limit (WARN), then nothing: within a few periods
    /diagnostics says OK "idle" with the last figures and the cumulative counts."""
    from diagnostic_msgs.msg import DiagnosticArray

    statuses = []
    client.node.create_subscription(
        DiagnosticArray, "/diagnostics", lambda array: statuses.extend(array.status), 10
    )
    params = write_params(
        tmp_path / "p.yaml",
        robot="paper-3prr",
        diagnostics_period=0.2,
        position_error_limit=1e-9,
    )
    process = start_node(params)
    try:
        client.wait_connected(process)
        client.publisher.publish(pose_stamped(0.0, 0.0, 0.0, stamp_ns=1))
        wait_until(lambda: 1 in client.received, what="the answer")
        wait_until(lambda: any(s.level == b"\x01" for s in statuses), what="WARN status")
        first_warn = next(i for i, s in enumerate(statuses) if s.level == b"\x01")
        wait_until(lambda: "idle" in statuses[-1].message, timeout=10, what="idle status")
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr
    idle = statuses[-1]
    values = {value.key: value.value for value in idle.values}
    assert idle.level == b"\x00"
    assert values["poses warn"] == "1" and float(values["counted since node start [s]"]) > 0.4
    shown = float(values["last max position error [m]"])  # 6 significant digits
    assert shown == pytest.approx(client.received[1].max_position_error, rel=1e-5)
    # Idle came after two quiet periods: two WARN reports (the pose's period, and the next one,
    # which repeats the last pose's level), then OK.
    after = [s.level for s in statuses[first_warn:]]
    assert after[:2] == [b"\x01"] * 2 and set(after[2:]) == {b"\x00"}, after

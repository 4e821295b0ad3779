"""The node in-process: the node and a test node on the node's own (single-threaded) executor.

The node starts its worker process for the services: every test here is ``process``.
"""

import concurrent.futures
import logging
import math
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose2D, PoseStamped
from rclpy.parameter import Parameter
from support import TIMEOUT, call_answered, done_within, pose2d, pose_stamped, wait_until

from parerr_msgs.msg import PoseError
from parerr_msgs.srv import ComputeErrorMap, ComputePoseErrors
from parerr_ros.accuracy import Status, load_design, local_max_errors
from parerr_ros.maps import compute_error_map
from parerr_ros.ros.node import AccuracyNode, create_executor
from parerr_ros.ros.parameters import ConfigError
from parerr_ros.ros.workers import await_worker

pytestmark = pytest.mark.process


class Harness:
    """An AccuracyNode and a test node spinning on the executor ``parerr_node`` runs."""

    def __init__(self, **parameters):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        overrides = [Parameter(name, value=value) for name, value in parameters.items()]
        self.node = AccuracyNode(context=self.context, parameter_overrides=overrides)
        self.tester = rclpy.create_node("tester", context=self.context)
        self.received: list[PoseError] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.tester.create_subscription(PoseError, "/parerr/pose_error", self.received.append, 1000)
        self.tester.create_subscription(
            DiagnosticArray, "/diagnostics", self.diagnostics.append, 100
        )
        pose_class = Pose2D if parameters.get("pose_type") == "Pose2D" else PoseStamped
        self.publisher = self.tester.create_publisher(pose_class, "/commanded_pose", 1000)
        self.executor = create_executor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.tester)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        wait_until(lambda: self.publisher.get_subscription_count() > 0)
        wait_until(lambda: self.node.pose_error_publisher.get_subscription_count() > 0)

    def call(self, service_type, name, request, retry=False):
        client = self.tester.create_client(service_type, name)
        assert client.wait_for_service(timeout_sec=TIMEOUT)
        if retry:  # the batch server is another process: see support.call_answered
            return call_answered(client, request, done_within)
        future = client.call_async(request)
        wait_until(future.done, timeout=120.0)
        return future.result()

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.thread.join(timeout=30)  # the spin ended before its entities are destroyed
        self.node.close()
        self.node.destroy_node()
        self.tester.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def harness():
    instance = Harness(robot="paper-3prr", position_error_limit=15e-6, diagnostics_period=0.2)
    yield instance
    instance.close()


def test_published_errors_equal_the_offline_core(harness, prr):
    rng = np.random.default_rng(0)
    poses = np.column_stack(
        [rng.uniform(-0.1, 0.1, 30), rng.uniform(-0.1, 0.1, 30), rng.uniform(-0.2, 0.2, 30)]
    )
    for index, (x, y, phi) in enumerate(poses):
        harness.publisher.publish(pose_stamped(x, y, phi, stamp_ns=index + 1))
    wait_until(lambda: len(harness.received) == len(poses))
    expected = local_max_errors(prr, poses, "auto")
    by_stamp = {m.header.stamp.nanosec: m for m in harness.received}
    for index in range(len(poses)):
        message = by_stamp[index + 1]
        assert message.header.frame_id == "stage"
        assert message.status == Status.OK
        assert message.x == poses[index, 0] and message.y == poses[index, 1]
        assert message.phi == pytest.approx(poses[index, 2], abs=1e-15)
        assert message.max_position_error == pytest.approx(
            expected.max_position_error[index], rel=1e-12
        )
        assert message.max_orientation_error == pytest.approx(
            expected.max_orientation_error[index], rel=1e-9
        )
        np.testing.assert_allclose(
            message.nominal_joints, expected.nominal_joints[index], rtol=1e-12
        )
        np.testing.assert_array_equal(
            message.position_worst_joint_errors, expected.position_worst_joint_errors[index]
        )
        assert message.method.startswith("auto: position=corners")
        assert message.computation_time > 0


def test_every_bad_pose_gets_exactly_one_flagged_message(harness):
    cases = [
        (pose_stamped(math.nan, 0.0, 0.0, stamp_ns=1), Status.INVALID, "NaN"),
        (
            pose_stamped(0.0, 0.0, 0.0, stamp_ns=2, quaternion=(0.0, 0.0, 0.0, 0.0)),
            Status.INVALID,
            "normalised",
        ),
        (
            pose_stamped(0.0, 0.0, 0.0, stamp_ns=3, quaternion=(0.1, 0.0, 0.0, 0.995)),
            Status.INVALID,
            "about z",
        ),
        (pose_stamped(0.5, 0.5, 0.0, stamp_ns=4), Status.UNREACHABLE, "cannot reach"),
        (pose_stamped(0.0, -0.16, 0.0, stamp_ns=5), Status.UNREACHABLE, "limits"),
        (pose_stamped(0.0, -0.14999999, 0.0, stamp_ns=6), Status.SINGULAR, "Type 1"),
        (pose_stamped(0.0, 0.0, 0.0, stamp_ns=7), Status.OK, ""),
    ]
    for message, _, _ in cases:
        harness.publisher.publish(message)
    wait_until(lambda: len(harness.received) == len(cases))
    time.sleep(0.2)
    assert len(harness.received) == len(cases)
    by_stamp = {m.header.stamp.nanosec: m for m in harness.received}
    for index, (_, status, text) in enumerate(cases):
        message = by_stamp[index + 1]
        assert message.status == status, message.status_detail
        assert text in message.status_detail
        if status != Status.OK:
            assert math.isnan(message.max_position_error)


def test_diagnostics_follow_the_limits(harness, prr):
    """15 µm limit: the centre (10.4 µm) is OK, a pose near the edge (> 15 µm) WARNs, a pose
    outside the workspace is an ERROR; each status names the last pose's errors as the offline
    core computes them."""
    cases = (((0.0, 0.0), 0, "within limits"), ((0.0, -0.145), 1, "above 15.000 µm"))
    cases += (((0.5, 0.5), 2, "cannot reach"),)
    for pose, level, text in cases:
        harness.diagnostics.clear()
        for _ in range(3):
            harness.publisher.publish(pose_stamped(*pose, 0.0))

        # Only a period that saw a pose reports the last error ("no commanded pose yet" is
        # level 0 as well); earlier iterations' periods have other levels.
        def reported(level=level):
            for array in list(harness.diagnostics):
                status = array.status[0]
                keys = {value.key for value in status.values}
                if status.level == bytes([level]) and "last max position error [m]" in keys:
                    return status
            return None

        wait_until(lambda: reported() is not None)
        status = reported()
        assert status.hardware_id == "paper-3prr"
        assert text in status.message
        expected = local_max_errors(prr, [[*pose, 0.0]], "auto")
        values = {value.key: float(value.value) for value in status.values}  # 6 digits
        for key, column in (
            ("last max position error [m]", expected.max_position_error),
            ("last max orientation error [rad]", expected.max_orientation_error),
        ):
            assert values[key] == pytest.approx(column[0], rel=1e-5, nan_ok=True), key


@pytest.mark.slow
def test_map_service_matches_the_core_while_poses_keep_flowing(harness, prr):
    """An edges map takes a second or more; poses sent at 50 Hz meanwhile are answered as they
    come."""
    request = ComputeErrorMap.Request(phi=math.radians(10.0), resolution=0.002, method="edges")
    client = harness.tester.create_client(ComputeErrorMap, "/parerr/compute_error_map")
    assert client.wait_for_service(timeout_sec=TIMEOUT)
    future = client.call_async(request)
    sent = 0
    backlog = []
    deadline = time.monotonic() + 120.0
    while not future.done():
        assert time.monotonic() < deadline, "no map response"
        harness.publisher.publish(pose_stamped(0.01, 0.02, 0.0, stamp_ns=sent + 1))
        sent += 1
        time.sleep(0.02)
        backlog.append(sent - len(harness.received))
    answered_during_map = len(harness.received)
    response = future.result()
    wait_until(lambda: len(harness.received) == sent)
    assert sent >= 20  # the map ran for a good fraction of a second of pose traffic
    # ...and the poses were answered as they came, not after the map (margin for a busy CI).
    assert answered_during_map >= 0.9 * sent
    assert np.median(backlog) <= 1
    assert response.success, response.message
    expected = compute_error_map(prr, math.radians(10.0), 0.002, "edges")
    assert (response.width, response.height) == (len(expected.xs), len(expected.ys))
    assert response.origin_x == expected.xs[0] and response.resolution == pytest.approx(0.002)
    np.testing.assert_array_equal(
        np.asarray(response.max_position_error), expected.max_position_error.ravel()
    )
    np.testing.assert_array_equal(
        np.asarray(response.status, dtype=np.uint8), expected.status.ravel()
    )
    summary = expected.summary()
    assert response.n_poses == summary["n_poses"]
    assert response.n_ok == summary["counts"]["ok"]
    assert response.n_unreachable == summary["counts"]["unreachable"] > 0
    assert response.max_position_error_value == summary["position_error"]["max"]
    assert response.mean_orientation_error == pytest.approx(summary["orientation_error"]["mean"])


def test_last_map_is_latched_for_late_subscribers(harness):
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import Image
    from std_msgs.msg import Float64MultiArray

    request = ComputeErrorMap.Request(phi=0.0, resolution=0.01, method="corners")
    response = harness.call(ComputeErrorMap, "/parerr/compute_error_map", request)
    assert response.success
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {}
    for topic, kind in (
        ("/parerr/error_map/position_image", Image),
        ("/parerr/error_map/position", Float64MultiArray),
        ("/parerr/error_map/orientation", Float64MultiArray),
        ("/parerr/error_map/position_legend", Image),
        ("/parerr/error_map/orientation_legend", Image),
    ):
        harness.tester.create_subscription(
            kind, topic, lambda m, t=topic: got.setdefault(t, m), latched
        )
    wait_until(lambda: len(got) == 5)
    for name in ("position", "orientation"):  # each image's legend: a colour bar with units
        legend = got[f"/parerr/error_map/{name}_legend"]
        assert legend.encoding == "rgb8" and legend.height > 50 and legend.width > 100
        colours = np.frombuffer(bytes(legend.data), dtype=np.uint8).reshape(-1, 3)
        assert len(np.unique(colours, axis=0)) > 50  # a graded bar, not a blank picture
    image = got["/parerr/error_map/position_image"]
    assert (image.height, image.width, image.encoding) == (response.height, response.width, "rgb8")
    pixels = np.frombuffer(bytes(image.data), dtype=np.uint8).reshape(image.height, image.width, 3)
    values = np.asarray(response.max_position_error).reshape(response.height, response.width)
    # North up: image row 0 is the top (largest y) row of the grid; NaN nodes are black.
    np.testing.assert_array_equal(pixels[::-1].sum(axis=2) == 0, np.isnan(values))
    raw = got["/parerr/error_map/position"]
    assert [d.size for d in raw.layout.dim] == [response.height, response.width]
    np.testing.assert_array_equal(np.asarray(raw.data), np.asarray(response.max_position_error))
    np.testing.assert_array_equal(
        np.asarray(got["/parerr/error_map/orientation"].data),
        np.asarray(response.max_orientation_error),
    )


def test_map_service_refuses_bad_requests(harness):
    for request, text in (
        (ComputeErrorMap.Request(phi=math.nan), "phi"),
        (ComputeErrorMap.Request(resolution=-1.0), "resolution"),
        (ComputeErrorMap.Request(method="magic"), "method"),
        (ComputeErrorMap.Request(resolution=1e-5), "coarser"),
    ):
        response = harness.call(ComputeErrorMap, "/parerr/compute_error_map", request)
        assert not response.success and text in response.message
    # ... and the node still answers poses afterwards.
    harness.publisher.publish(pose_stamped(0.0, 0.0, 0.0, stamp_ns=1))
    wait_until(lambda: len(harness.received) == 1)


def test_batch_service(harness, prr):
    """The reply is columnar (one array per PoseError field, three-vectors flattened)."""
    request = ComputePoseErrors.Request(
        x=[0.0, 0.05, math.nan], y=[0.0, 0.01, 0.0], phi=[0.0, 0.1, 0.0]
    )
    response = harness.call(ComputePoseErrors, "/parerr/compute_pose_errors", request, retry=True)
    assert response.success, response.message
    assert list(response.status) == [Status.OK, Status.OK, Status.INVALID]
    assert list(response.detail_poses) == [2] and "NaN" in response.details[0]
    expected = local_max_errors(prr, [[0.05, 0.01, 0.1]])
    # The worker and this process may run different backends (numba loaded or not for
    # three poses); they agree to ~1e-11 relative, not to the bit.
    assert response.max_position_error[1] == pytest.approx(
        expected.max_position_error[0], rel=1e-12
    )
    np.testing.assert_allclose(response.nominal_joints[3:6], expected.nominal_joints[0], rtol=1e-12)
    bad = harness.call(
        ComputePoseErrors,
        "/parerr/compute_pose_errors",
        ComputePoseErrors.Request(x=[0.0]),
        retry=True,
    )
    assert not bad.success and "same length" in bad.message
    assert len(bad.x) == 0 and len(bad.status) == 0  # a refused batch has no columns


def test_pose2d_input():
    harness = Harness(robot="paper-3rpr", pose_type="Pose2D", method="corners")
    try:
        harness.publisher.publish(pose2d(0.1, -0.05, math.radians(10)))
        wait_until(lambda: len(harness.received) == 1)
        result = harness.received[0]
        expected = local_max_errors(
            load_design("paper-3rpr"), [[0.1, -0.05, math.radians(10)]], "corners"
        )
        assert result.max_position_error == expected.max_position_error[0]
        assert result.method == "corners"
        assert result.header.stamp.sec > 0  # Pose2D has no header: stamped on receipt
    finally:
        harness.close()


@pytest.mark.parametrize(
    ("parameters", "text"),
    [
        ({"robot": "nope"}, "robot"),
        ({"method": "magic"}, "method"),
        ({"edge_points": 1}, "edge_points"),
        ({"pose_type": "Odometry"}, "pose_type"),
        ({"map_resolution": -0.1}, "map_resolution"),
        ({"qos_depth": 0}, "qos_depth"),
        ({"mcap_compression": "gzip"}, "mcap_compression: must be none .or empty. or zstd"),
    ],
)
def test_bad_parameters_stop_start_up_with_a_readable_message(parameters, text):
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        overrides = [Parameter(name, value=value) for name, value in parameters.items()]
        with pytest.raises(ConfigError, match=text):
            AccuracyNode(context=context, parameter_overrides=overrides)
    finally:
        rclpy.shutdown(context=context)


def test_zstd_log_describes_itself_and_every_channel_decodes(tmp_path, prr):
    """mcap_compression zstd: every chunk compressed, every message decoded by rosbags and by
    mcap-ros2-support; the metadata record carries the design's YAML text, eps and the ROS
    distribution, so ``parerr replay --verify`` checks the log without --robot; maps from the
    service and from the action are both logged (request and ErrorMap answer)."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from mcap.reader import make_reader
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.action import ActionClient
    from rosbags.highlevel import AnyReader
    from rosbags.typesys.msg import normalize_msgtype

    from parerr_msgs.action import ComputeErrorMap as MapAction
    from parerr_ros.accuracy import builtin_robots
    from parerr_ros.ros.compat import rclpy_major_version

    path = tmp_path / "node.mcap"
    harness = Harness(robot="paper-3prr", mcap_path=str(path), mcap_compression="zstd")
    try:
        for index in range(5):
            harness.publisher.publish(pose_stamped(0.01 * index, 0.0, 0.0, stamp_ns=index + 1))
        wait_until(lambda: len(harness.received) == 5)
        request = ComputeErrorMap.Request(phi=0.0, resolution=0.02, method="corners")
        served = harness.call(ComputeErrorMap, "/parerr/compute_error_map", request)
        assert served.success, served.message
        client = ActionClient(harness.tester, MapAction, "/parerr/error_map")
        assert client.wait_for_server(timeout_sec=TIMEOUT)
        sent = client.send_goal_async(MapAction.Goal(phi=0.1, resolution=0.02, method="corners"))
        wait_until(sent.done)
        result = sent.result().get_result_async()
        wait_until(result.done, timeout=120.0)
        assert result.result().result.success
        # No wait here: closing the node sends and logs what its reply thread still holds.
    finally:
        harness.close()

    with open(path, "rb") as stream:
        chunks = [r for r in StreamReader(stream, emit_chunks=True).records if isinstance(r, Chunk)]
    assert chunks and {chunk.compression for chunk in chunks} == {"zstd"}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        decoded = [(c.topic, obj) for _, c, _, obj in reader.iter_decoded_messages()]
    record = metadata["parerr"]
    assert record["design_yaml"] == Path(builtin_robots()["paper-3prr"]).read_text()
    assert json.loads(record["eps"]) == [float(value) for value in prr.eps]
    distro = {3: "humble", 7: "jazzy", 9: "kilted"}[rclpy_major_version()]
    assert record["ros_distro"] == os.environ.get("ROS_DISTRO", distro)
    assert (record["method"], record["edge_points"]) == ("auto", "21")
    assert record["robot"] == "paper-3prr"
    topics = [topic for topic, _ in decoded]
    for topic in (
        "/parerr/compute_error_map/request",
        "/parerr/compute_error_map/response",
        "/parerr/error_map/request",
        "/parerr/error_map/response",
    ):
        assert topics.count(topic) == 1, topic
    answers = {topic: obj for topic, obj in decoded if topic.endswith("/response")}
    logged = answers["/parerr/compute_error_map/response"]
    np.testing.assert_array_equal(logged.max_position_error, served.max_position_error)
    assert math.isnan(logged.certified_position_upper) and logged.certify_status == ""
    assert answers["/parerr/error_map/response"].phi == pytest.approx(0.1)
    assert topics.count("/parerr/pose_error") == 5
    with AnyReader([path]) as bag:
        count = 0
        for connection, _, raw in bag.messages():
            bag.typestore.deserialize_cdr(raw, normalize_msgtype(connection.msgtype))
            count += 1
    assert count == len(decoded)
    parerr = Path(sys.executable).parent / "parerr"
    verified = subprocess.run(
        [str(parerr), "replay", "--verify", str(path)], capture_output=True, text=True, timeout=120
    )
    assert verified.returncode == 0, verified.stdout + verified.stderr


def test_a_worker_call_cancelled_before_it_started_fails_its_awaiter_quietly(caplog):
    """The worker's executor shut down with the call still queued (the node stopping): the
    awaiting coroutine gets an error, and no callback traceback is printed."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("awaiter", context=context)
    executor = create_executor(context=context)
    executor.add_node(node)
    try:
        queued = concurrent.futures.Future()
        task = executor.create_task(await_worker(executor, queued))
        executor.spin_once(timeout_sec=0.1)
        with caplog.at_level(logging.ERROR, logger="concurrent.futures"):
            assert queued.cancel()
            # the executor raises what its task raised
            with pytest.raises(RuntimeError, match="stopped before the call started"):
                executor.spin_until_future_complete(task, timeout_sec=10)
        assert task.done() and isinstance(task.exception(), RuntimeError)
        assert not [r for r in caplog.records if r.name == "concurrent.futures"]
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.shutdown(context=context)

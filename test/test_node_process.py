"""parerr_node as a real process: params file, pose stream, map service, signals, MCAP log.

The log is opened with two independent readers (rosbags' AnyReader on the bare .mcap file and
mcap-ros2-support's decoder) and compared with what this test received over ROS.
"""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from support import NODE, NodeClient, stamped, start_node, stop, wait_until, write_params

from parerr_msgs.msg import PoseError
from parerr_msgs.srv import ComputeErrorMap
from parerr_ros.accuracy import Status, builtin_robots
from parerr_ros.cli import main as parerr_main

POSES = 300

pytestmark = pytest.mark.process


def commanded_poses() -> tuple[np.ndarray, list[Status]]:
    """Valid poses inside the 3-PRR triangle, NaN poses and unreachable poses, interleaved."""
    rng = np.random.default_rng(42)
    poses, expected = [], []
    for index in range(POSES):
        if index % 10 == 3:
            poses.append((math.nan, 0.0, 0.0))
            expected.append(Status.INVALID)
        elif index % 10 == 7:
            poses.append((0.4 + rng.uniform(0, 0.1), 0.4, 0.0))
            expected.append(Status.UNREACHABLE)
        else:
            poses.append(
                (rng.uniform(-0.08, 0.08), rng.uniform(-0.08, 0.08), rng.uniform(-0.1, 0.1))
            )
            expected.append(Status.OK)
    return np.array(poses), expected


@pytest.fixture
def client():
    instance = NodeClient()
    yield instance
    instance.close()


def test_node_process_end_to_end(tmp_path, client):
    log = tmp_path / "log" / "parerr.mcap"
    params = write_params(
        tmp_path / "params.yaml", robot="paper-3prr", method="auto", mcap_path=str(log)
    )
    process = start_node(params)
    try:
        client.wait_connected(process)
        assert client.map_client.wait_for_service(timeout_sec=60)
        poses, expected = commanded_poses()
        map_future = None
        for index, pose in enumerate(poses):
            client.publisher.publish(stamped(index, pose))
            if index == 100:
                request = ComputeErrorMap.Request(phi=0.0, resolution=0.004, method="edges")
                map_future = client.map_client.call_async(request)
            time.sleep(0.004)
        wait_until(
            lambda: len(client.received) == POSES and map_future.done(),
            what="every pose answered and the map",
        )
        response = map_future.result()
    finally:
        code, stderr = stop(process, signal.SIGINT)
    assert code == 0, stderr
    assert "Traceback" not in stderr
    assert response is not None and response.success, response.message
    assert sorted(client.received) == list(range(1, POSES + 1))  # each pose's own answer
    statuses = [client.received[index + 1].status for index in range(POSES)]
    assert statuses == expected
    assert response.n_poses > 5000 and response.n_ok == response.n_poses

    check_log_with_rosbags(log, client.received, response)
    check_log_with_mcap_ros2(log, client.received)
    assert parerr_main(["replay", str(log), "--verify"]) == 0
    assert parerr_main(["log-info", str(log)]) == 0
    # A changed design (eps doubled) is caught by --verify: every OK pose differs.
    changed = tmp_path / "changed.yaml"
    changed.write_text(
        builtin_robots()["paper-3prr"].read_text().replace("eps: 1.0e-5", "eps: 2.0e-5")
    )
    assert parerr_main(["replay", str(log), "--verify", "--robot", str(changed)]) == 1


def check_log_with_rosbags(log: Path, received: dict[int, PoseError], response) -> None:
    counts: dict[str, int] = {}
    with AnyReader([log]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/commanded_pose"] == "geometry_msgs/msg/PoseStamped"
        assert types["/parerr/pose_error"] == "parerr_msgs/msg/PoseError"
        for connection, _, raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            # A user's first loop: every channel decodes with the plain API.
            message = reader.deserialize(raw, connection.msgtype)
            if connection.topic == "/parerr/pose_error":
                original = received[message.header.stamp.nanosec]
                assert message.status == original.status
                np.testing.assert_equal(message.max_position_error, original.max_position_error)
                np.testing.assert_equal(
                    message.max_orientation_error, original.max_orientation_error
                )
                assert message.method == original.method
                np.testing.assert_array_equal(
                    message.position_worst_joint_errors, original.position_worst_joint_errors
                )
            elif connection.topic.endswith("compute_error_map/request"):
                assert connection.msgtype == "parerr_msgs/msg/ErrorMapRequest"
                assert message.call_id == 1
            elif connection.topic.endswith("compute_error_map/response"):
                assert connection.msgtype == "parerr_msgs/msg/ErrorMap"
                assert message.call_id == 1
                assert message.n_ok == response.n_ok
                np.testing.assert_array_equal(
                    message.max_position_error, response.max_position_error
                )
    assert counts["/commanded_pose"] == POSES
    assert counts["/parerr/pose_error"] == POSES
    assert counts["/parerr/compute_error_map/request"] == 1
    assert counts["/parerr/compute_error_map/response"] == 1


def check_log_with_mcap_ros2(log: Path, received: dict[int, PoseError]) -> None:
    poses = 0
    errors = 0
    topics = set()
    with log.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, _, message in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            topics.add(channel.topic)
            if channel.topic == "/commanded_pose":
                poses += 1
                assert message.header.frame_id == "stage"
            elif channel.topic == "/parerr/pose_error":
                errors += 1
                original = received[message.header.stamp.nanosec]
                np.testing.assert_equal(message.max_position_error, original.max_position_error)
                assert message.status_detail == original.status_detail
    assert (poses, errors) == (POSES, POSES)
    # Every channel decoded, the map's request and answer included.
    assert {"/parerr/compute_error_map/request", "/parerr/compute_error_map/response"} <= topics


def test_sigterm_finalizes_the_log(tmp_path, client):
    log = tmp_path / "term.mcap"
    process = start_node(
        write_params(tmp_path / "params.yaml", robot="paper-3rpr", mcap_path=str(log))
    )
    try:
        client.wait_connected(process)
        for index in range(20):
            client.publisher.publish(stamped(index, (0.01 * index, 0.0, 0.0)))
        wait_until(lambda: len(client.received) == 20, what="20 answers")
    finally:
        code, stderr = stop(process, signal.SIGTERM)
    assert code == 0, stderr
    assert "Traceback" not in stderr
    with AnyReader([log]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/commanded_pose"] == 20 and counts["/parerr/pose_error"] == 20
    assert set(counts) <= {"/commanded_pose", "/parerr/pose_error", "/diagnostics"}


@pytest.mark.parametrize(
    ("values", "text"),
    [
        ({"robot": "no-such-robot"}, "robot"),
        ({"method": "magic"}, "method"),
        ({"edge_points": "many"}, "edge_points"),
    ],
)
def test_bad_config_exits_with_one_readable_message(tmp_path, values, text):
    process = start_node(write_params(tmp_path / "params.yaml", **values))
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == 2
    assert "Traceback" not in stderr
    assert "bad configuration" in stderr and text in stderr


def test_existing_log_is_not_overwritten(tmp_path):
    log = tmp_path / "old.mcap"
    log.write_bytes(b"precious")
    process = start_node(write_params(tmp_path / "params.yaml", mcap_path=str(log)))
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == 2 and "mcap_path" in stderr
    assert log.read_bytes() == b"precious"


def test_call_map_and_replay_against_a_running_node(tmp_path, client, prr):
    """`parerr call-map` saves what the service computed; `parerr replay` feeds a node a log."""
    from parerr_ros.logs import McapLogWriter
    from parerr_ros.maps import compute_error_map

    log = tmp_path / "recorded.mcap"
    with McapLogWriter(log) as writer:
        writer.add_metadata(
            "parerr", {"robot": "paper-3prr", "method": "auto", "edge_points": "21"}
        )
        for index in range(50):
            stamp_ns = 1_000_000_000 + index * 2_000_000  # recorded at 500 Hz
            writer.write("/commanded_pose", stamped(index, (0.001 * index, 0.0, 0.0)), stamp_ns)
    process = start_node(write_params(tmp_path / "params.yaml", robot="paper-3prr"))
    try:
        client.wait_connected(process)
        parerr = Path(sys.executable).parent / "parerr"
        out = tmp_path / "map"
        called = subprocess.run(
            [
                str(parerr),
                "call-map",
                "--phi-deg",
                "10",
                "--resolution",
                "0.02",
                "--out",
                str(out),
                "--png",
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert called.returncode == 0, called.stderr
        replayed = subprocess.run(
            [str(parerr), "replay", str(log), "--rate", "1"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert replayed.returncode == 0, replayed.stderr
        assert "replayed 50 poses" in replayed.stdout
        wait_until(lambda: len(client.received) == 50, what="50 replayed poses answered")
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr
    assert sorted(client.received) == list(range(1, 51))
    expected = compute_error_map(prr, math.radians(10), 0.02)
    grids = np.load(out / "errors.npz")
    # The node's worker and this process may run different backends (the compiled kernel is
    # loaded only for work that pays for it): equal to rounding, statuses identical.
    np.testing.assert_allclose(
        grids["max_position_error"], expected.max_position_error, rtol=1e-9, atol=0
    )
    np.testing.assert_array_equal(grids["status"], expected.status)
    assert (out / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads(called.stdout)
    assert summary["counts"] == expected.summary()["counts"]


def test_ctrl_c_during_a_map_stops_cleanly(tmp_path, client):
    """Ctrl-C reaches the whole process group, map worker included: still no traceback."""
    log = tmp_path / "ctrl_c.mcap"
    params = write_params(tmp_path / "params.yaml", robot="paper-3rpr", mcap_path=str(log))
    process = subprocess.Popen(
        [str(NODE), "--ros-args", "--params-file", str(params)],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    # stderr is read as it comes: the node logs "computing error map" once the request is in
    # its MCAP log, just before the worker gets it: the moment to press Ctrl-C (not a sleep).
    lines: list[str] = []
    map_started = threading.Event()

    def read_stderr():
        for line in process.stderr:
            lines.append(line)
            if "computing error map" in line:
                map_started.set()

    stderr_reader = threading.Thread(target=read_stderr, daemon=True)
    stderr_reader.start()
    try:
        client.wait_connected(process, communicate=False)
        assert client.map_client.wait_for_service(timeout_sec=60)
        client.map_client.call_async(
            ComputeErrorMap.Request(phi=0.0, resolution=0.002, method="edges")
        )
        assert map_started.wait(timeout=60), "map never started: " + "".join(lines)
        os.killpg(process.pid, signal.SIGINT)
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        stderr_reader.join(timeout=30)
    stderr = "".join(lines)
    assert process.returncode == 0, stderr
    assert "Traceback" not in stderr
    with AnyReader([log]) as reader:  # finalized, with the request that was in flight
        topics = {c.topic: c.msgcount for c in reader.connections}
    assert topics.get("/parerr/compute_error_map/request") == 1


@pytest.mark.slow
def test_map_service_certifies_the_workspace_bound(tmp_path, client, prr):
    """A map asked with certify: the certified upper bounds are >= every value of that map and
    of an independent map on another grid (this process, the offline function), and the
    attained lower bounds are <= them; a negative certify_gap is refused with its field."""
    from parerr_ros.maps import compute_error_map

    process = start_node(write_params(tmp_path / "params.yaml", robot="paper-3prr"))
    try:
        client.wait_connected(process)
        name = "/parerr/compute_error_map"
        refused = ComputeErrorMap.Request(certify=True, certify_gap=-1.0)
        bad = client.call(ComputeErrorMap, name, refused)
        assert not bad.success and "certify_gap" in bad.message
        request = ComputeErrorMap.Request(phi=0.0, resolution=0.01, method="auto", certify=True)
        response = client.call(ComputeErrorMap, name, request, timeout=600.0)
        # The same through the action, as `parerr call-map --certify` asks for it.
        called = subprocess.run(
            [str(Path(sys.executable).parent / "parerr"), "call-map", "--phi", "0"]
            + ["--resolution", "0.01", "--method", "auto", "--certify", "--json"],
            capture_output=True,
            text=True,
            timeout=600,
        )
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr
    assert response.success, response.message
    print(
        f"certified in the node: position {response.certified_position_lower * 1e6:.3f}.."
        f"{response.certified_position_upper * 1e6:.3f} um, orientation "
        f"{math.degrees(response.certified_orientation_lower):.5f}.."
        f"{math.degrees(response.certified_orientation_upper):.5f} deg, flagged "
        f"{response.certified_flagged_fraction:.3%}; {response.certify_status}"
    )
    assert response.certify_status
    assert called.returncode == 0, called.stderr
    by_action = json.loads(called.stdout)["certified"]
    # The certification is deterministic: the action's figures are the service's.
    assert by_action["position_error"]["upper"] == response.certified_position_upper
    assert by_action["orientation_error"]["lower"] == response.certified_orientation_lower
    assert by_action["status"].split(" (")[0] == response.certify_status.split(" (")[0]
    assert 0.0 <= response.certified_flagged_fraction <= 1.0
    independent = compute_error_map(prr, 0.0, 0.0037, "auto")
    for grid, upper, lower in (
        (
            (response.max_position_error, independent.max_position_error),
            response.certified_position_upper,
            response.certified_position_lower,
        ),
        (
            (response.max_orientation_error, independent.max_orientation_error),
            response.certified_orientation_upper,
            response.certified_orientation_lower,
        ),
    ):
        values = np.concatenate([np.asarray(g, dtype=float).ravel() for g in grid])
        assert np.isfinite(values).sum() > 100  # the maps have OK nodes to compare with
        assert math.isfinite(upper) and np.nanmax(values) <= upper
        assert 0.0 < lower <= upper


def test_long_jobs_are_served_by_a_node_of_their_own_under_remapped_names(tmp_path, client):
    """The map service, the map action, the map topics and the path check come from the node
    ``<name>_jobs`` (its own DDS participant, so a large reply never holds back the pose
    answers), under the names the node resolves: its namespace and its remaps apply; the batch
    service comes from ``<name>_batches``, the pose stream from the node itself."""
    params = tmp_path / "params.yaml"
    params.write_text("/stage/parerr:\n  ros__parameters:\n    robot: paper-3prr\n")
    process = subprocess.Popen(
        [str(NODE), "--ros-args", "--params-file", str(params), "-r", "__ns:=/stage"]
        + ["-r", "/stage/parerr/compute_error_map:=/stage/maps"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    graph = client.node
    try:

        def served_by(node_name: str) -> set[str]:
            if (node_name, "/stage") not in graph.get_node_names_and_namespaces():
                return set()  # Kilted raises for a node not discovered yet
            names = graph.get_service_names_and_types_by_node(node_name, "/stage")
            return {name for name, _ in names}

        def offered() -> bool:
            nodes = set(graph.get_node_names_and_namespaces())
            return {("parerr", "/stage"), ("parerr_jobs", "/stage")} <= nodes and (
                "/stage/maps" in served_by("parerr_jobs")
            )

        wait_until(offered, 60, "the map node and its service")
        maps = served_by("parerr_jobs")
        assert "/stage/parerr/error_map/_action/send_goal" in maps
        assert "/stage/parerr/check_path/_action/send_goal" in maps
        assert not {"/stage/maps", "/stage/parerr/compute_error_map"} & served_by("parerr")
        wait_until(
            lambda: "/stage/parerr/compute_pose_errors" in served_by("parerr_batches"),
            60,
            "the batch service",
        )
        topics = {
            name for name, _ in graph.get_publisher_names_and_types_by_node("parerr_jobs", "/stage")
        }
        assert {"/stage/parerr/error_map/position", "/stage/parerr/error_map/orientation"} <= (
            topics
        )
        response = client.call(
            ComputeErrorMap, "/stage/maps", ComputeErrorMap.Request(phi=0.0, resolution=0.02)
        )
        assert response.success and response.n_ok > 0, response.message
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr

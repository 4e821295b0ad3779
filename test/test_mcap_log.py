"""MCAP logging (parerr_ros.logs): files that rosbag2-compatible readers decode exactly.

Every check compares decoded values with what was written, through two readers that share no
code with the writer: rosbags (Ternaris, its own CDR and .msg parser) and mcap-ros2-support
(Foxglove). No ROS graph is needed: messages are constructed and serialized in-process.
"""

from __future__ import annotations

import gc
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import warnings
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("parerr_msgs")

from geometry_msgs.msg import Pose2D, PoseStamped  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys.msg import normalize_msgtype  # noqa: E402

from parerr_msgs.msg import PoseError  # noqa: E402
from parerr_msgs.srv import ComputeErrorMap  # noqa: E402
from parerr_ros import logs  # noqa: E402
from parerr_ros.logs import (  # noqa: E402
    McapLogWriter,
    TruncatedLogWarning,
    iter_messages,
    iter_service_calls,
    message_definition,
    read_log_info,
    recover,
)

NAN = float("nan")
T0 = 1_750_000_000_000_000_000  # log times [ns since epoch]
N_POSES = 300
N_POSE2D = 50
SERVICE = "/parerr/compute_error_map"
TOPICS = {
    "/parerr/commanded_pose": "geometry_msgs/msg/PoseStamped",
    "/parerr/commanded_pose_2d": "geometry_msgs/msg/Pose2D",
    "/parerr/pose_error": "parerr_msgs/msg/PoseError",
    f"{SERVICE}/request": "parerr_msgs/srv/ComputeErrorMap_Request",
    f"{SERVICE}/response": "parerr_msgs/srv/ComputeErrorMap_Response",
}


# ---------------------------------------------------------------------------------------------
# Messages and comparison
# ---------------------------------------------------------------------------------------------


def pose_stamped(i: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp.sec = 1_750_000_000 + i
    msg.header.stamp.nanosec = (i * 7_919_113) % 1_000_000_000
    msg.header.frame_id = ["world", "base", "platform_ü"][i % 3]
    msg.pose.position.x = 0.1 + i * 1e-4
    msg.pose.position.y = -0.2 + i * 3.3e-5
    msg.pose.position.z = 0.0
    phi = 0.01 * i
    msg.pose.orientation.z = math.sin(phi / 2)
    msg.pose.orientation.w = math.cos(phi / 2)
    return msg


def pose_2d(i: int) -> Pose2D:
    return Pose2D(x=0.05 * i, y=-0.01 * i, theta=NAN if i == 7 else 0.003 * i)


def pose_error(i: int) -> PoseError:
    status = i % 5  # STATUS_OK .. STATUS_NO_CONVERGENCE
    ok = status == PoseError.STATUS_OK
    msg = PoseError()
    msg.header = pose_stamped(i).header
    msg.x, msg.y, msg.phi = 0.1 + i * 1e-4, -0.2 + i * 3.3e-5, 0.01 * i
    msg.max_position_error = 1.25e-5 * (1 + i) if ok else NAN
    msg.max_orientation_error = 3.5e-4 / (1 + i) if ok else NAN
    msg.status = status
    msg.status_detail = "" if ok else f"status {status} at pose {i}"
    msg.method = "auto: position=corners; orientation=edges(parallel wrenches 1-2)"
    msg.position_method = "corners"
    msg.orientation_method = ["edges", "exhaustive"][i % 2]
    msg.nominal_joints = [0.1 * i, -0.2, NAN if i % 11 == 0 else 1.5]
    msg.position_worst_joint_errors = [1e-4, -1e-4, 1e-4] if ok else [NAN, NAN, NAN]
    msg.orientation_worst_joint_errors = [-1e-4, 1e-4, -1e-4] if ok else [NAN] * 3
    msg.min_singularity_measure = 0.5 / (1 + i)
    msg.computation_time = 1e-3 * (i % 17)
    return msg


def map_request(phi: float) -> ComputeErrorMap.Request:
    return ComputeErrorMap.Request(phi=phi, resolution=0.005, method="exhaustive")


def map_response() -> ComputeErrorMap.Response:
    width, height = 10, 10
    n = width * height
    status = [255 if k % 13 == 0 else k % 5 for k in range(n)]
    pos = [NAN if s != 0 else 1e-6 * (k + 1) for k, s in enumerate(status)]
    ori = [NAN if s != 0 else 2e-5 / (k + 1) for k, s in enumerate(status)]
    return ComputeErrorMap.Response(
        success=True,
        message="100 cells, 20 ok",
        robot="paper-3prr",
        phi=0.5,
        method="exhaustive",
        origin_x=-0.25,
        origin_y=-0.125,
        resolution=0.005,
        width=width,
        height=height,
        max_position_error=pos,
        max_orientation_error=ori,
        status=status,
        n_poses=92,
        n_ok=sum(s == 0 for s in status),
        n_unreachable=sum(s == 1 for s in status),
        n_singular=sum(s == 2 for s in status),
        n_invalid=sum(s == 3 for s in status),
        n_no_convergence=sum(s == 4 for s in status),
        min_position_error=1e-6,
        max_position_error_value=1e-4,
        mean_position_error=5e-5,
        min_orientation_error=NAN,
        max_orientation_error_value=2e-5,
        mean_orientation_error=1e-6,
        computation_time=0.75,
    )


def assert_same(expected, actual, where: str = "msg") -> None:
    """Field-by-field equality of a ROS message and another reader's object (NaN == NaN).

    Exact float equality on purpose: CDR carries IEEE doubles unchanged.
    """
    for name in expected.get_fields_and_field_types():
        a, b = getattr(expected, name), getattr(actual, name)
        here = f"{where}.{name}"
        if hasattr(a, "get_fields_and_field_types"):
            assert_same(a, b, here)
        elif isinstance(a, str):
            assert a == b, here
        elif hasattr(a, "__len__"):  # list, array.array, numpy array; b may be bytes, list ...
            a, b = list(a), list(b)
            assert len(a) == len(b), here
            for k, (x, y) in enumerate(zip(a, b, strict=True)):
                if hasattr(x, "get_fields_and_field_types"):
                    assert_same(x, y, f"{here}[{k}]")
                else:
                    assert_scalar(x, y, f"{here}[{k}]")
        else:
            assert_scalar(a, b, here)


def assert_scalar(a, b, where: str) -> None:
    if isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), f"{where}: {b!r} is not NaN"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


# ---------------------------------------------------------------------------------------------
# The log under test
# ---------------------------------------------------------------------------------------------


def write_log(path: Path) -> list[tuple[str, int, int, object]]:
    """Write the reference log; returns (topic, log_time_ns, publish_time_ns, message) in order."""
    written: list[tuple[str, int, int, object]] = []
    with McapLogWriter(path) as log:
        log.add_topic("/parerr/commanded_pose", "geometry_msgs/msg/PoseStamped")
        log.add_topic("/parerr/commanded_pose_2d", Pose2D, qos_depth=5)
        log.add_topic("/parerr/pose_error", "parerr_msgs/msg/PoseError", qos_depth=50)
        t = T0
        for i in range(N_POSES):
            stamp = pose_stamped(i).header.stamp
            for topic, msg in (
                ("/parerr/commanded_pose", pose_stamped(i)),
                ("/parerr/pose_error", pose_error(i)),
            ):
                publish = stamp.sec * 1_000_000_000 + stamp.nanosec
                log.write(topic, msg, log_time_ns=t, publish_time_ns=publish)
                written.append((topic, t, publish, msg))
                t += 1_000_000
            if i < N_POSE2D:
                log.write("/parerr/commanded_pose_2d", pose_2d(i), log_time_ns=t)
                written.append(("/parerr/commanded_pose_2d", t, t, pose_2d(i)))
                t += 1_000_000
        # Two map calls: one answered, one whose response never came (e.g. node died).
        for phi, answer in ((0.5, True), (-0.25, False)):
            call_id = log.write_request(SERVICE, map_request(phi), log_time_ns=t)
            written.append((f"{SERVICE}/request", t, t, map_request(phi)))
            t += 250_000_000
            if answer:
                log.write_response(SERVICE, call_id, map_response(), log_time_ns=t)
                written.append((f"{SERVICE}/response", t, t, map_response()))
                t += 1_000_000
    return written


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> tuple[Path, list[tuple[str, int, int, object]]]:
    path = tmp_path_factory.mktemp("mcap") / "sub" / "run.mcap"  # parent dir created by writer
    return path, write_log(path)


def by_topic(records, topic: str) -> list:
    return [r for r in records if r[0] == topic]


# ---------------------------------------------------------------------------------------------
# Independent readers
# ---------------------------------------------------------------------------------------------


def test_rosbags_anyreader_decodes_everything(log):
    path, written = log
    with AnyReader([path]) as reader:  # the bare .mcap file, no metadata.yaml
        topics = reader.topics
        assert {name: info.msgtype for name, info in topics.items()} == TOPICS
        for name in TOPICS:
            assert topics[name].msgcount == len(by_topic(written, name)), name
        assert reader.message_count == len(written)
        assert reader.start_time == T0
        assert reader.end_time == written[-1][1] + 1  # rosbags' end is exclusive

        # rosbags recomputes each message type's RIHS01 hash from the schema text in the file:
        # equal to the installed type description's hash = the schema defines the real type.
        for conn in reader.connections:
            if "/srv/" not in conn.msgtype:
                assert reader.typestore.hash_rihs01(conn.msgtype) == logs.type_hash(conn.msgtype)
            assert conn.ext.serialization_format == "cdr"
            qos = conn.ext.offered_qos_profiles  # parsed by rosbags from our YAML
            assert len(qos) == 1 and qos[0].reliability.name == "RELIABLE"
            assert (qos[0].history.name, qos[0].durability.name) == ("KEEP_LAST", "VOLATILE")
            assert qos[0].depth == {"/parerr/commanded_pose_2d": 5, "/parerr/pose_error": 50}.get(
                conn.topic, 10
            )

        seen = {name: 0 for name in TOPICS}
        for conn, timestamp, raw in reader.messages():
            # rosbags has no /srv/ types; it files service parts under pkg/srv/msg/Name.
            msg = reader.typestore.deserialize_cdr(raw, normalize_msgtype(conn.msgtype))
            expected = by_topic(written, conn.topic)[seen[conn.topic]]
            seen[conn.topic] += 1
            assert timestamp == expected[1]
            assert_same(expected[3], msg, conn.topic)
        assert seen == {name: len(by_topic(written, name)) for name in TOPICS}


def test_mcap_ros2_decoder_decodes_everything(log):
    path, written = log
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        assert header.library.startswith("parerr_ros ")
        summary = reader.get_summary()
        assert summary is not None  # finalized: summary + footer
        assert summary.statistics.message_count == len(written)
        assert summary.statistics.message_start_time == T0
        assert summary.statistics.message_end_time == written[-1][1]
        assert {s.name for s in summary.schemas.values()} == set(TOPICS.values())
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert TOPICS[channel.topic] == summary.schemas[channel.schema_id].name
            assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            count = summary.statistics.channel_message_counts[channel.id]
            assert count == len(by_topic(written, channel.topic))

        decoded = list(reader.iter_decoded_messages(log_time_order=True))
    assert len(decoded) == len(written)
    for (schema, channel, message, obj), (topic, log_time, publish_time, expected) in zip(
        decoded, written, strict=True
    ):
        assert channel.topic == topic
        assert schema.name == TOPICS[topic]
        assert (message.log_time, message.publish_time) == (log_time, publish_time)
        assert_same(expected, obj, topic)
    # Per-channel sequence counters from 1; the map response shares its request's number.
    sequences = [m.sequence for _, c, m, _ in decoded if c.topic == "/parerr/commanded_pose"]
    assert sequences == list(range(1, N_POSES + 1))
    assert [m.sequence for _, c, m, _ in decoded if c.topic.startswith(SERVICE)] == [1, 1, 2]


def test_message_definition_is_rosbag2_style():
    text = message_definition("geometry_msgs/msg/PoseStamped")
    share = Path(sys.prefix) / "share"
    own = (share / "geometry_msgs/msg/PoseStamped.msg").read_text()
    assert text.startswith(own)  # the top-level file verbatim, comments included
    sep = "\n" + "=" * 80 + "\n"
    headers = [part.split("\n", 1)[0] for part in text.split(sep)[1:]]
    # Depth first, dependencies sorted, each once, spelled as the fields spell them.
    assert headers == [
        "MSG: geometry_msgs/Pose",
        "MSG: geometry_msgs/Point",
        "MSG: geometry_msgs/Quaternion",
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
    ]
    header_part = text.split(sep)[4]
    assert header_part == "MSG: std_msgs/Header\n" + (share / "std_msgs/msg/Header.msg").read_text()

    srv = (share / "parerr_msgs/srv/ComputeErrorMap.srv").read_text()
    request, response = srv.split("\n---\n")
    assert message_definition("parerr_msgs/srv/ComputeErrorMap_Request") == request + "\n"
    assert message_definition("parerr_msgs/srv/ComputeErrorMap_Response") == response
    # The columnar batch reply: its own part of the .srv verbatim (constants and comments
    # included), then its one field type, std_msgs/Header, and Header's builtin_interfaces/Time,
    # depth first, each after the 80-'=' line and "MSG: " as the field spells it.
    srv = (share / "parerr_msgs/srv/ComputePoseErrors.srv").read_text()
    response = srv.split("\n---\n")[1]
    assert message_definition("parerr_msgs/srv/ComputePoseErrors_Response") == (
        response
        + f"{sep}MSG: std_msgs/Header\n"
        + (share / "std_msgs/msg/Header.msg").read_text()
        + f"{sep}MSG: builtin_interfaces/Time\n"
        + (share / "builtin_interfaces/msg/Time.msg").read_text()
    )
    with pytest.raises(LookupError):
        message_definition("parerr_msgs/msg/NoSuchType")


# ---------------------------------------------------------------------------------------------
# Our reading API
# ---------------------------------------------------------------------------------------------


def test_iter_messages_round_trip(log):
    path, written = log
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a complete log must not warn
        got = list(iter_messages(path))
    assert len(got) == len(written)
    for item, (topic, log_time, publish_time, expected) in zip(got, written, strict=True):
        t, type_name, lt, pt, msg = item  # unpacks as the documented 5-tuple
        assert (t, type_name, lt, pt) == (topic, TOPICS[topic], log_time, publish_time)
        assert type(msg) is type(expected)
        assert_same(expected, msg, topic)
    only = list(iter_messages(path, topics=["/parerr/commanded_pose_2d"]))
    assert [m.message.x for m in only] == [pose_2d(i).x for i in range(N_POSE2D)]


def test_read_log_info(log):
    path, written = log
    info = read_log_info(path)
    assert info["profile"] == "ros2"
    assert info["complete"] is True and info["problem"] is None
    assert info["message_count"] == len(written)
    assert info["start_ns"] == T0
    assert info["end_ns"] == written[-1][1]
    assert info["duration_s"] == pytest.approx((written[-1][1] - T0) / 1e9)
    assert [t["topic"] for t in info["topics"]] == sorted(TOPICS)
    for entry in info["topics"]:
        mine = by_topic(written, entry["topic"])
        assert entry["type"] == TOPICS[entry["topic"]]
        assert entry["count"] == len(mine)
        assert (entry["first_ns"], entry["last_ns"]) == (mine[0][1], mine[-1][1])
        assert (entry["message_encoding"], entry["schema_encoding"]) == ("cdr", "ros2msg")
        assert entry["topic_type_hash"] == logs.type_hash(entry["type"])


def test_iter_service_calls_pairs_requests_and_responses(log):
    path, _ = log
    calls = list(iter_service_calls(path, SERVICE))
    assert [c.call_id for c in calls] == [1, 2]
    assert calls[0].request.phi == 0.5 and calls[1].request.phi == -0.25
    assert_same(map_response(), calls[0].response)
    assert calls[0].response_time_ns - calls[0].request_time_ns == 250_000_000
    assert calls[1].response is None and calls[1].response_time_ns is None


# ---------------------------------------------------------------------------------------------
# Robustness
# ---------------------------------------------------------------------------------------------


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "a.mcap"
    with McapLogWriter(path) as log:
        log.write("/x", Pose2D(x=1.0))
    with pytest.raises(FileExistsError):
        McapLogWriter(path)
    assert [m.message.x for m in iter_messages(path)] == [1.0]  # untouched
    with McapLogWriter(path, overwrite=True) as log:
        log.write("/x", Pose2D(x=2.0))
    assert [m.message.x for m in iter_messages(path)] == [2.0]


def test_type_errors_and_close(tmp_path):
    log = McapLogWriter(tmp_path / "b.mcap")
    log.add_topic("/p", "geometry_msgs/msg/Pose2D")
    log.add_topic("/p", "geometry_msgs/msg/Pose2D")  # same again: no-op
    with pytest.raises(ValueError, match="already logged"):
        log.add_topic("/p", "geometry_msgs/msg/PoseStamped")
    with pytest.raises(TypeError):
        log.write("/p", PoseStamped())
    with pytest.raises(LookupError):
        log.add_topic("/q", "no_such_pkg/msg/Thing")
    log.close()
    log.close()  # idempotent
    assert log.closed
    with pytest.raises(ValueError, match="closed"):
        log.write("/p", Pose2D())
    info = read_log_info(tmp_path / "b.mcap")
    assert info["complete"] and info["message_count"] == 0
    assert [(t["topic"], t["count"]) for t in info["topics"]] == [("/p", 0)]


def test_truncated_log_is_recoverable(tmp_path):
    """A writer that never closed: the file on disk has complete chunks but no summary/footer."""
    live = tmp_path / "live.mcap"
    log = McapLogWriter(live, chunk_size=4096, flush_interval_s=60)
    for i in range(200):
        log.write("/parerr/pose_error", pose_error(i), log_time_ns=T0 + i)
    log.flush()  # what the periodic flush does
    flushed = live.read_bytes()
    for i in range(200, 203):  # less than a chunk, in the writer's memory only: lost on a kill
        log.write("/parerr/pose_error", pose_error(i), log_time_ns=T0 + i)
    snapshot = tmp_path / "killed.mcap"
    shutil.copyfile(live, snapshot)
    log.close()
    assert snapshot.read_bytes() == flushed

    # Worse: the last chunk torn in half (killed while the OS was writing it).
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(flushed[:-1500])

    for path, expect_at_least in ((snapshot, 200), (torn, 1)):
        with pytest.warns(TruncatedLogWarning, match="recovered"):
            got = list(iter_messages(path))
        n = len(got)
        assert expect_at_least <= n <= 200
        for i, item in enumerate(got):  # a prefix, value for value
            assert item.log_time_ns == T0 + i
            assert_same(pose_error(i), item.message)
        with pytest.warns(TruncatedLogWarning):
            info = read_log_info(path)
        assert not info["complete"]
        assert f"recovered {n} messages" in info["problem"]
        assert info["message_count"] == n and info["topics"][0]["count"] == n

        fixed = tmp_path / f"fixed-{path.name}"
        result = recover(path, fixed)
        assert result["message_count"] == n and not result["complete"]
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert read_log_info(fixed)["complete"]
        with AnyReader([fixed]) as reader:  # rosbags refuses the truncated file, not the copy
            assert reader.message_count == n
            for k, (conn, _, raw) in enumerate(reader.messages()):
                assert_same(pose_error(k), reader.deserialize(raw, conn.msgtype))
        with open(fixed, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            decoded = [obj for _, _, _, obj in reader.iter_decoded_messages()]
            assert reader.get_summary().channels[1].metadata["offered_qos_profiles"]
        assert len(decoded) == n
        assert_same(pose_error(n - 1), decoded[-1])

    # Why recover() exists: rosbags (like rosbag2) needs the footer.
    with pytest.raises(Exception, match="magic"):
        with AnyReader([snapshot]):
            pass


def test_killed_process_loses_at_most_the_flush_interval(tmp_path):
    """SIGKILL a real writer process: the periodic flusher has already put the data on disk."""
    path = tmp_path / "kill.mcap"
    script = textwrap.dedent(
        f"""
        import os, signal, sys, time, warnings
        from geometry_msgs.msg import Pose2D
        from parerr_ros.logs import McapLogWriter, iter_messages
        log = McapLogWriter({str(path)!r}, flush_interval_s=0.1)
        for i in range(100):
            log.write("/parerr/commanded_pose_2d", Pose2D(x=float(i)), log_time_ns={T0} + i)
        # No further writes: only the flusher thread can put them on disk. Wait until the file
        # holds all 100 (generous deadline, not a sleep guessed long enough), then die.
        deadline = time.monotonic() + 60
        while True:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    on_disk = sum(1 for _ in iter_messages({str(path)!r}))
                except Exception:
                    on_disk = 0
            if on_disk == 100:
                break
            if time.monotonic() > deadline:
                sys.exit(f"flusher did not write the messages: {{on_disk}} of 100 on disk")
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    with pytest.warns(TruncatedLogWarning):
        got = [m.message.x for m in iter_messages(path)]
    assert got == [float(i) for i in range(100)]


def test_threads_write_concurrently(tmp_path):
    path = tmp_path / "threads.mcap"
    n_threads, n_each = 4, 250
    with McapLogWriter(path, chunk_size=2048) as log:

        def worker(k: int) -> None:
            for i in range(n_each):
                log.write(f"/t{k % 2}", Pose2D(x=float(k), y=float(i)))
                if i % 50 == 0:
                    log.write_request(SERVICE, map_request(k + i / 1000))

        threads = [threading.Thread(target=worker, args=(k,)) for k in range(n_threads)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert log.message_count == n_threads * (n_each + n_each // 50)

    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [(c.topic, m, obj) for _, c, m, obj in reader.iter_decoded_messages()]
    poses = [(obj.x, obj.y) for topic, _, obj in decoded if topic.startswith("/t")]
    assert sorted(poses) == sorted(
        (float(k), float(i)) for k in range(n_threads) for i in range(n_each)
    )
    for k in range(n_threads):  # each thread's messages stay in its own order
        mine = [y for x, y in poses if x == k]
        assert mine == sorted(mine)
    # Default log times are taken under the lock: file order is time order.
    times = [m.log_time for _, m, _ in decoded]
    assert times == sorted(times)
    # Call ids unique and dense despite concurrent callers.
    ids = sorted(m.sequence for topic, m, _ in decoded if topic == f"{SERVICE}/request")
    assert ids == list(range(1, n_threads * (n_each // 50) + 1))
    with AnyReader([path]) as reader:
        assert reader.topics["/t0"].msgcount == reader.topics["/t1"].msgcount == 2 * n_each


def test_environment_has_no_ament_prefix_requirement(monkeypatch):
    """Definitions are found through sys.prefix in a venv, AMENT_PREFIX_PATH in a ROS install."""
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    assert message_definition("parerr_msgs/msg/PoseError").startswith("# Local maximum")
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(["/nonexistent", sys.prefix]))
    assert "MSG: std_msgs/Header" in message_definition("parerr_msgs/msg/PoseError")


def test_unclosed_writer_is_finalized_when_dropped(tmp_path):
    path = tmp_path / "dropped.mcap"
    log = McapLogWriter(path)
    log.write("/x", Pose2D(x=3.0), log_time_ns=T0)
    del log
    gc.collect()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        info = read_log_info(path)
    assert info["complete"] and info["message_count"] == 1


# ---------------------------------------------------------------------------------------------
# Serialized writes, a writer that never blocks, write faults
# ---------------------------------------------------------------------------------------------


class FaultyFile:
    """A real file whose writes can be made to fail (``fail_with``) or to wait (``gate``)."""

    def __init__(self, path: Path) -> None:
        self._file = open(path, "wb")  # closed by the log writer
        self.fail_with: OSError | None = None
        self.gate: threading.Event | None = None  # writes wait until it is set
        self.waiting = threading.Event()  # set while a write waits at the gate

    def write(self, data) -> int:
        if self.gate is not None and not self.gate.is_set():
            self.waiting.set()
            self.gate.wait()
        if self.fail_with is not None:
            raise self.fail_with
        return self._file.write(data)

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        if self.fail_with is not None:
            raise self.fail_with
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read_with_mcap_ros2(path: Path) -> list:
    """(topic, raw message record, decoded object) of a finalized file, by mcap-ros2-support."""
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [(c.topic, m, obj) for _, c, m, obj in reader.iter_decoded_messages()]


def test_write_serialized_logs_the_exact_bytes(tmp_path):
    from rclpy.serialization import serialize_message

    path = tmp_path / "raw.mcap"
    sent = [serialize_message(pose_stamped(i)) for i in range(20)]
    with McapLogWriter(path) as log:
        log.add_topic("/parerr/commanded_pose", PoseStamped, qos_depth=7)
        for i, data in enumerate(sent):
            assert log.write_serialized("/parerr/commanded_pose", data, T0 + i, T0 - i)
        # An unregistered topic needs its type; a wrong type for a known topic is refused.
        with pytest.raises(ValueError, match="not registered"):
            log.write_serialized("/parerr/pose_error", b"\0\1\0\0")
        with pytest.raises(TypeError, match="logged as geometry_msgs/msg/PoseStamped"):
            log.write_serialized(
                "/parerr/commanded_pose", sent[0], type_name="geometry_msgs/Pose2D"
            )
        raw_error = serialize_message(pose_error(3))
        log.write_serialized(
            "/parerr/pose_error", raw_error, T0 + 99, type_name="parerr_msgs/msg/PoseError"
        )
        assert log.topics == {
            "/parerr/commanded_pose": "geometry_msgs/msg/PoseStamped",
            "/parerr/pose_error": "parerr_msgs/msg/PoseError",
        }
    decoded = read_with_mcap_ros2(path)
    assert [m.data for _, m, _ in decoded] == [*sent, raw_error]  # byte for byte
    assert [(m.log_time, m.publish_time) for _, m, _ in decoded[:3]] == [
        (T0, T0),
        (T0 + 1, T0 - 1),
        (T0 + 2, T0 - 2),
    ]
    for i, (_, _, obj) in enumerate(decoded[:20]):
        assert_same(pose_stamped(i), obj)
    assert_same(pose_error(3), decoded[-1][2])


def test_offered_qos_profiles_parse_as_rclpy_policies():
    """Independent of rosbags: PyYAML reads our text, rclpy's enums give the expected values."""
    import yaml
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, ReliabilityPolicy

    for depth, reliable, transient_local in ((10, True, False), (1, False, True)):
        (profile,) = yaml.safe_load(logs.offered_qos_profiles(depth, reliable, transient_local))
        assert profile == {
            "history": HistoryPolicy.KEEP_LAST.value,
            "depth": depth,
            "reliability": (
                ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
            ).value,
            "durability": (
                DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE
            ).value,
            "deadline": {"sec": 0, "nsec": 0},
            "lifespan": {"sec": 0, "nsec": 0},
            "liveliness": LivelinessPolicy.AUTOMATIC.value,
            "liveliness_lease_duration": {"sec": 0, "nsec": 0},
            "avoid_ros_namespace_conventions": False,
        }


def test_type_hash_is_the_installed_type_description():
    """The hash comes from rosidl's .json, read here with json instead of through parerr."""
    share = Path(sys.prefix) / "share"
    for type_name, file in (
        ("parerr_msgs/msg/PoseError", "parerr_msgs/msg/PoseError.json"),
        ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseStamped.json"),
        ("parerr_msgs/srv/ComputeErrorMap_Request", "parerr_msgs/srv/ComputeErrorMap.json"),
    ):
        hashes = json.loads((share / file).read_text())["type_hashes"]
        expected = next(h["hash_string"] for h in hashes if h["type_name"] == type_name)
        assert logs.type_hash(type_name) == expected
    assert logs.type_hash("parerr_msgs/msg/NoSuchType") == ""


def test_full_queue_drops_instead_of_blocking(tmp_path):
    """While the disk hangs, writes return at once; beyond the queue bound they are counted."""
    stream = FaultyFile(tmp_path / "slow.mcap")
    log = McapLogWriter(tmp_path / "slow.mcap", stream=stream, chunk_size=1, max_queue_messages=5)
    log.add_topic("/x", Pose2D)
    assert log.flush(timeout_s=60)  # the registration is on disk: the thread waits for work
    stream.gate = threading.Event()
    release = threading.Timer(60.0, stream.gate.set)  # only if write_serialized ever blocked
    release.start()
    try:
        assert log.write("/x", Pose2D(x=0.0))  # the writer thread takes it and hangs in write()
        assert stream.waiting.wait(30.0)
        accepted = [log.write("/x", Pose2D(x=float(i))) for i in range(1, 21)]
        assert not stream.gate.is_set(), "write() blocked until the safety timer fired"
    finally:
        stream.gate.set()
        release.cancel()
    assert accepted == [True] * 5 + [False] * 15
    assert (log.dropped, log.message_count) == (15, 6)
    log.close()
    assert log.error is None and log.dropped == 15
    assert [obj.x for _, _, obj in read_with_mcap_ros2(tmp_path / "slow.mcap")] == [
        float(i) for i in range(6)
    ]


@pytest.mark.parametrize("errno_code", [28, 5])  # ENOSPC, EIO
def test_write_fault_never_reaches_the_caller(tmp_path, errno_code):
    """A full disk: the caller goes on, the error is recorded, the flushed part stays readable."""
    path = tmp_path / "full.mcap"
    stream = FaultyFile(path)
    log = McapLogWriter(path, stream=stream, chunk_size=4096, flush_interval_s=60)
    for i in range(100):
        assert log.write("/parerr/pose_error", pose_error(i), log_time_ns=T0 + i)
    assert log.flush(timeout_s=60)
    stream.fail_with = OSError(errno_code, os.strerror(errno_code))
    for i in range(100, 200):
        log.write("/parerr/pose_error", pose_error(i), log_time_ns=T0 + i)  # does not raise
    assert log.flush(timeout_s=60)  # the thread met the fault and stopped
    assert isinstance(log.error, OSError) and log.error.errno == errno_code
    assert log.write("/parerr/pose_error", pose_error(200)) is False
    assert log.dropped == 101  # every message after the last good flush
    log.close()  # finalizing fails too, silently
    log.close()
    assert log.closed and log.error.errno == errno_code

    with pytest.warns(TruncatedLogWarning):
        got = list(iter_messages(path))
    assert [m.log_time_ns for m in got] == [T0 + i for i in range(100)]
    fixed = tmp_path / "fixed.mcap"
    assert recover(path, fixed)["message_count"] == 100
    with AnyReader([fixed]) as reader:
        assert reader.message_count == 100
    decoded = read_with_mcap_ros2(fixed)
    assert_same(pose_error(99), decoded[-1][2])


def test_logs_package_imports_no_ros():
    """logs/ writes and reads CDR bytes; only the convenience calls import rclpy, lazily."""
    script = (
        "import sys, parerr_ros.logs\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'geometry_msgs', 'parerr_msgs', 'std_msgs')]\n"
        "assert not bad, bad\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()

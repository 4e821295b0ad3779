"""The node process under faults: bad configs, a full disk, SIGKILL, a dying worker, bursts of
service calls, runtime parameter changes. Every request gets one answer; the node survives."""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import QoSProfile
from rosbags.highlevel import AnyReader
from support import (
    NODE,
    NodeClient,
    call_answered,
    done_within,
    stamped,
    start_node,
    stop,
    wait_until,
    write_params,
)

from parerr_msgs.srv import ComputeErrorMap, ComputePoseErrors
from parerr_ros.accuracy import load_design, local_max_errors
from parerr_ros.cli import main as parerr_main

pytestmark = pytest.mark.process


@pytest.fixture
def client():
    instance = NodeClient()
    yield instance
    instance.close()


@pytest.mark.parametrize(
    ("values", "text"),
    [
        ({"edge_points": 100_000_000}, "edge_points"),
        ({"diagnostics_period": 1e-9}, "diagnostics_period"),
        ({"qos_depth": 2**62}, "qos_depth"),
        ({"qos_depth": -1}, "qos_depth"),
        ({"map_resolution": -1.0}, "map_resolution"),
        ({"pose_topic": "bad topic!!"}, "topic"),
        ({"robot": "/etc/passwd"}, "robot"),
    ],
)
def test_values_that_could_take_the_node_down_end_in_one_message(tmp_path, values, text):
    process = start_node(write_params(tmp_path / "params.yaml", **values))
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 2, stderr
    assert "Traceback" not in stderr
    assert text in stderr and len(stderr.strip().splitlines()) <= 3


def test_params_file_rcl_cannot_parse_ends_in_one_message(tmp_path):
    params = tmp_path / "anchors.yaml"
    params.write_text(
        "base: &base\n  map_resolution: 0.005\nparerr:\n  ros__parameters:\n    <<: *base\n"
    )
    process = start_node(params)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 2, stderr
    assert "Traceback" not in stderr and "params file" in stderr


def test_runtime_parameter_changes_are_refused_with_a_reason(tmp_path, client):
    process = start_node(write_params(tmp_path / "params.yaml", robot="paper-3prr"))
    try:
        client.wait_connected(process)
        request = SetParameters.Request()
        for name, value in (("robot", "paper-3rpr"), ("map_resolution", -1.0)):
            kind = ParameterType.PARAMETER_STRING if isinstance(value, str) else 3
            parameter_value = ParameterValue(type=kind)
            if isinstance(value, str):
                parameter_value.string_value = value
            else:
                parameter_value.double_value = value
            request.parameters.append(Parameter(name=name, value=parameter_value))
        response = client.call(SetParameters, "/parerr/set_parameters", request)
        assert [result.successful for result in response.results] == [False, False]
        assert all("read-only" in result.reason for result in response.results)
        # ... and the node still answers with its own design.
        client.publisher.publish(stamped(0, (0.0, 0.0, 0.0)))
        wait_until(lambda: 1 in client.received, what="a pose answer")
        answer = client.received[1]
        assert answer.status == 0
        # The pose's error is the 3-PRR's (as the offline core computes it), not the 3-RPR's.
        prr, rpr = (
            local_max_errors(load_design(name), [[0.0, 0.0, 0.0]]).max_position_error[0]
            for name in ("paper-3prr", "paper-3rpr")
        )
        assert abs(prr - rpr) > 1e-3 * prr
        assert answer.max_position_error == pytest.approx(prr, rel=1e-9)
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr


def test_twenty_concurrent_map_calls_are_all_answered(tmp_path, client):
    process = start_node(write_params(tmp_path / "params.yaml", robot="paper-3rpr"))
    try:
        client.wait_connected(process)
        # A client's queue must fit its own burst too: with rclpy's default depth (10), the
        # eleventh of twenty requests sent at once overwrites the first before it is sent.
        service = client.node.create_client(
            ComputeErrorMap, "/parerr/compute_error_map", qos_profile=QoSProfile(depth=100)
        )
        assert service.wait_for_service(timeout_sec=30)
        futures = [
            service.call_async(ComputeErrorMap.Request(phi=0.01 * k, resolution=0.02))
            for k in range(20)
        ]
        wait_until(lambda: all(f.done() for f in futures), 300, "20 map replies")
        responses = [f.result() for f in futures]
        assert all(r.success for r in responses), [r.message for r in responses if not r.success]
        assert sorted(round(r.phi, 6) for r in responses) == [round(0.01 * k, 6) for k in range(20)]
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process [s], from /proc (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def worker_pids(pid: int) -> list[int]:
    """Child processes of ``pid`` (the node's worker), from /proc."""
    children = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        children += [int(child) for child in text]
    return children


def batch_server_warm(client) -> None:
    """One small batch answered: the batch server process is up and its worker warm, so that
    their start-up CPU is not taken for a map's worker computing (:func:`a_worker_computes`)."""
    small = ComputePoseErrors.Request(x=[0.0], y=[0.0], phi=[0.0])
    assert client.call(ComputePoseErrors, "/parerr/compute_pose_errors", small, retry=True).success


def a_worker_computes(node_pid: int, seconds: float):
    """A predicate: true once one of the node's children has spent ``seconds`` of CPU more than
    when first seen (those there now are seen now; the node's children, multiprocessing's
    resource tracker and its workers, start at different moments)."""
    first_seen = {pid: cpu_seconds(pid) for pid in worker_pids(node_pid)}

    def computes() -> bool:
        for pid in worker_pids(node_pid):
            spent = cpu_seconds(pid)
            if spent > first_seen.setdefault(pid, spent) + seconds:
                return True
        return False

    return computes


def test_a_dead_worker_fails_its_call_and_the_next_one_works(tmp_path, client):
    process = start_node(write_params(tmp_path / "params.yaml", robot="paper-3rpr"))
    try:
        client.wait_connected(process)
        batch_server_warm(client)
        service = client.node.create_client(ComputeErrorMap, "/parerr/compute_error_map")
        assert service.wait_for_service(timeout_sec=30)
        # a map of many seconds (edges at 0.5 mm; exhaustive maps this large are refused)
        slow = service.call_async(
            ComputeErrorMap.Request(phi=0.0, resolution=0.0005, method="edges")
        )
        # kill only once a worker computes the map (its CPU time grows), on any machine's load
        wait_until(a_worker_computes(process.pid, 0.3), 60, "a worker computing the map")
        for pid in worker_pids(process.pid):
            os.kill(pid, signal.SIGKILL)
        wait_until(slow.done, 120, "the killed map's reply")
        assert not slow.result().success
        assert "worker process died" in slow.result().message
        after = client.call(
            ComputeErrorMap,
            "/parerr/compute_error_map",
            ComputeErrorMap.Request(phi=0.0, resolution=0.02),
        )
        assert after.success and after.n_ok > 0
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr
    assert "worker process died" in stderr


def test_ctrl_c_on_call_map_during_its_goal_ends_without_a_traceback(tmp_path, client):
    """``parerr call-map`` interrupted while its goal computes: exit 130, one line saying the
    goal was canceled, no traceback, and the next goal runs at once (the long one is gone). The
    Ctrl-C is raised only between two spins, never inside one of rclpy's constructors. The
    Ctrl-C can come before the goal's acceptance reached the command (on Kilted in about one
    run of four): the goal is then canceled by its id."""
    process = start_node(write_params(tmp_path / "params.yaml", robot="paper-3rpr"))
    parerr = [str(Path(sys.executable).parent / "parerr"), "call-map", "--phi", "0"]
    try:
        client.wait_connected(process)
        batch_server_warm(client)  # and the map action's worker warm by a quick goal
        quick = subprocess.run([*parerr, "--resolution", "0.02"], capture_output=True, text=True)
        assert quick.returncode == 0, quick.stderr
        computes = a_worker_computes(process.pid, 0.5)  # the idle CPU of each, before the goal
        # edges at 0.5 mm: a goal of a minute or more
        slow = subprocess.Popen(
            [*parerr, "--resolution", "0.0005", "--method", "edges"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        wait_until(computes, 60, "the goal computing")
        slow.send_signal(signal.SIGINT)
        _, stderr = slow.communicate(timeout=30)
        assert slow.returncode == 130, stderr
        assert "Traceback" not in stderr and "Exception ignored" not in stderr
        assert stderr.strip().splitlines()[-1] == "parerr: interrupted; map goal canceled", stderr
        started = time.monotonic()
        again = subprocess.run([*parerr, "--resolution", "0.02"], capture_output=True, text=True)
        assert again.returncode == 0, again.stderr
        assert "queued" not in again.stderr and time.monotonic() - started < 30, again.stderr
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr


def _batch_server_pid(node_pid: int) -> int:
    """The node's child that has children of its own: the batch server (its worker below it);
    the node's other children (the workers, multiprocessing's resource tracker) have none."""
    servers = [pid for pid in worker_pids(node_pid) if worker_pids(pid)]
    assert len(servers) == 1, servers
    return servers[0]


def test_batches_are_served_by_a_process_that_is_replaced_when_it_dies(tmp_path, client):
    process = start_node(write_params(tmp_path / "params.yaml", robot="paper-3prr"))
    poses = ComputePoseErrors.Request(x=[0.0, 0.05], y=[0.0, 0.01], phi=[0.0, 0.1])
    expected = local_max_errors(load_design("paper-3prr"), [[0.05, 0.01, 0.1]])
    try:
        client.wait_connected(process)
        first = client.call(ComputePoseErrors, "/parerr/compute_pose_errors", poses, retry=True)
        assert first.success and list(first.status) == [0, 0]
        assert first.max_position_error[1] == pytest.approx(
            expected.max_position_error[0], rel=1e-12
        )
        server = _batch_server_pid(process.pid)
        os.kill(server, signal.SIGKILL)
        wait_until(lambda: server not in worker_pids(process.pid), 30, "the server gone")

        def a_new_server_answers() -> bool:  # per call: the dead server's reply never comes
            service = client.node.create_client(ComputePoseErrors, "/parerr/compute_pose_errors")
            try:
                if not service.wait_for_service(timeout_sec=5):
                    return False
                future = service.call_async(poses)
                deadline = time.monotonic() + 10
                while not future.done() and time.monotonic() < deadline:
                    time.sleep(0.05)
                return future.done() and future.result().success
            finally:
                client.node.destroy_client(service)

        wait_until(a_new_server_answers, 90, "a batch answered by the new server")
        assert _batch_server_pid(process.pid) != server
        # the node itself answered poses all along
        client.publisher.publish(stamped(7, (0.0, 0.0, 0.0)))
        wait_until(lambda: 8 in client.received, 30, "a pose answered")  # stamped: index + 1
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr
    assert "the batch server process ended" in stderr


def test_poses_are_answered_while_a_batch_runs(tmp_path, client):
    process = start_node(write_params(tmp_path / "params.yaml", robot="paper-3prr"))
    try:
        client.wait_connected(process)
        service = client.node.create_client(ComputePoseErrors, "/parerr/compute_pose_errors")
        assert service.wait_for_service(timeout_sec=30)
        small = ComputePoseErrors.Request(x=[0.0], y=[0.0], phi=[0.0])
        assert call_answered(service, small, done_within).success  # matched: see its doc
        n = 20_000
        request = ComputePoseErrors.Request(
            x=[0.01 * math.sin(k) for k in range(n)],
            y=[0.0] * n,
            phi=[0.0] * n,
            method="edges",
        )
        future = service.call_async(request)
        index = 0
        answered_during = 0
        while not future.done():
            client.publisher.publish(stamped(index, (0.0, 0.0, 0.0)))
            index += 1
            time.sleep(0.01)
            if not future.done():
                answered_during = len(client.received)
        assert future.result().success and len(future.result().status) == n
        assert answered_during > 0  # the stream went on while the batch was computed
        limit = 1_000_000  # ComputePoseErrors.srv's
        too_big = ComputePoseErrors.Request()
        for column in (too_big.x, too_big.y, too_big.phi):
            column.frombytes(np.zeros(limit + 1).tobytes())
        refused = client.call(ComputePoseErrors, "/parerr/compute_pose_errors", too_big, retry=True)
        assert not refused.success and "split the batch" in refused.message
        assert f"{limit + 1} poses" in refused.message and len(refused.x) == 0
    finally:
        code, stderr = stop(process)
    assert code == 0, stderr


def read_every_channel(path: Path) -> dict[str, int]:
    """Messages per topic, every one decoded by rosbags and by mcap-ros2-support."""
    counts: dict[str, int] = {}
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    decoded: dict[str, int] = {}
    with path.open("rb") as stream:
        for _, channel, _, _ in make_reader(
            stream, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
    assert decoded == counts
    return counts


def test_sigkilled_log_is_recovered_and_read_by_both_readers(tmp_path, client):
    log = tmp_path / "killed.mcap"
    process = start_node(write_params(tmp_path / "params.yaml", mcap_path=str(log)))
    client.wait_connected(process)
    for index in range(200):
        client.publisher.publish(stamped(index, (0.001 * index, 0.0, 0.0)))
        time.sleep(0.005)
    wait_until(lambda: len(client.received) == 200, what="200 answers")
    time.sleep(2.5)  # more than the writer's flush interval: the poses are on disk
    process.kill()
    process.communicate(timeout=30)
    info = subprocess.run(
        [str(NODE.parent / "parerr"), "log-info", str(log)], capture_output=True, text=True
    )
    assert "parerr log-recover" in info.stdout
    fixed = tmp_path / "fixed.mcap"
    assert parerr_main(["log-recover", str(log), str(fixed)]) == 0
    counts = read_every_channel(fixed)
    assert counts["/commanded_pose"] == 200 and counts["/parerr/pose_error"] == 200


def mount_tmpfs(folder: Path, size: str) -> bool:
    folder.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
        capture_output=True,
    )
    return done.returncode == 0


def test_a_full_disk_stops_the_log_not_the_poses(tmp_path, client):
    disk = tmp_path / "disk"
    if not mount_tmpfs(disk, "256k"):
        pytest.skip("cannot mount a tmpfs here (the writer's fault injection is in test_mcap_log)")
    try:
        log = disk / "full.mcap"
        process = start_node(
            write_params(tmp_path / "params.yaml", mcap_path=str(log), diagnostics_period=0.2)
        )
        client.wait_connected(process)
        poses = 1500  # about 600 kB of log: the 256 kB disk fills on the way
        for index in range(poses):
            client.publisher.publish(stamped(index, (0.0001 * (index % 500), 0.0, 0.0)))
            time.sleep(0.004)
        wait_until(lambda: len(client.received) == poses, what="every pose answered")
        code, stderr = stop(process)
        assert code == 0, stderr
        assert "Traceback" not in stderr
        assert stderr.count("MCAP log") == 1 and "stopped" in stderr  # one ERROR line
        fixed = tmp_path / "fixed.mcap"
        assert parerr_main(["log-recover", str(log), str(fixed)]) == 0
        counts = read_every_channel(fixed)
        assert 0 < counts["/parerr/pose_error"] < poses
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


INTERRUPT_DURING_SET_UP = """
import os, signal, sys, time
from parerr_ros.ros import entry, services
def interrupting_worker():  # after the log is open: Ctrl-C arrives, as from a terminal
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.5)
    raise AssertionError("SIGINT did not interrupt the start-up")
services.ComputeWorker = interrupting_worker
sys.exit(entry.run(["--ros-args", "--params-file", sys.argv[1]]))
"""

INTERRUPT_DURING_IMPORTS = """
import os, signal, sys, threading
threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
from parerr_ros.ros.entry import run
sys.exit(run())
"""


def interrupt_inside(constructor: str, arm_at_spin: bool) -> str:
    """A script that runs parerr_node and sends itself SIGINT inside the next call of
    ``constructor`` (dotted, e.g. ``rclpy.task.Future``) once armed: when the executor is
    built (``arm_at_spin`` False) or when it starts spinning (True)."""
    module = constructor.rsplit(".", 1)[0]
    arm_now = "" if arm_at_spin else "    armed.append(True)\n"
    arm_later = (
        "    spin = executor.spin\n"
        "    def armed_spin():\n"
        "        armed.append(True)\n"
        "        spin()\n"
        "    executor.spin = armed_spin\n"
        if arm_at_spin
        else ""
    )
    return f"""
import os, signal, sys
import {module}
from parerr_ros.ros import entry, node
armed = []
built = {constructor}.__init__
def interrupted_init(self, *args, **kwargs):  # Ctrl-C lands in the constructor
    if armed and armed.pop():
        os.kill(os.getpid(), signal.SIGINT)
    built(self, *args, **kwargs)
{constructor}.__init__ = interrupted_init
made = node.create_executor
def arming_executor(context=None):
{arm_now}    executor = made(context)
{arm_later}    return executor
node.create_executor = arming_executor
sys.exit(entry.run(["--ros-args", "--params-file", sys.argv[1]]))
"""


INTERRUPT_INSIDE_A_FUTURE = interrupt_inside("rclpy.task.Future", arm_at_spin=True)
INTERRUPT_INSIDE_THE_EXECUTOR = interrupt_inside(
    "rclpy.executors.GuardCondition", arm_at_spin=False
)


def test_ctrl_c_while_the_executor_is_built_is_clean(tmp_path):
    """SIGINT inside the executor's constructor (its first guard condition), the last step
    of start-up: exit 130, the one line, nothing else. (A half-built executor's ``__del__``
    once printed a traceback after an interrupted start-up on Kilted; this window was a
    suspect, but the old code passes here too: the test guards the window, it does not
    reproduce that failure.)"""
    params = write_params(tmp_path / "params.yaml", mcap_path=str(tmp_path / "built.mcap"))
    done = subprocess.run(
        [sys.executable, "-c", INTERRUPT_INSIDE_THE_EXECUTOR, str(params)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr
    assert done.stderr.strip().splitlines()[-1] == "parerr_node: interrupted during start-up"


def test_ctrl_c_inside_an_rclpy_constructor_while_spinning_is_clean(tmp_path):
    """SIGINT while the executor builds a Future (the first task it runs once spinning):
    a clean exit 0 and no traceback. A KeyboardInterrupt raised there left a half-built
    Future, whose ``__del__`` (Kilted's rclpy) printed a traceback."""
    log = tmp_path / "spinning.mcap"
    params = write_params(tmp_path / "params.yaml", mcap_path=str(log), diagnostics_period=0.05)
    done = subprocess.run(
        [sys.executable, "-c", INTERRUPT_INSIDE_A_FUTURE, str(params)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr
    with log.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None


def test_ctrl_c_during_start_up_ends_in_one_line_and_a_readable_log(tmp_path):
    """SIGINT while the node sets itself up (its log already open) or while it imports
    rclpy: exit status 130, one line, no traceback; the log is closed, with its summary."""
    log = tmp_path / "interrupted.mcap"
    params = write_params(tmp_path / "params.yaml", mcap_path=str(log))
    for script, args in ((INTERRUPT_DURING_SET_UP, [str(params)]), (INTERRUPT_DURING_IMPORTS, [])):
        done = subprocess.run(
            [sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 130, done.stderr
        assert "Traceback" not in done.stderr
        assert done.stderr.strip().splitlines() == ["parerr_node: interrupted during start-up"]
    with log.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics.message_count == 0

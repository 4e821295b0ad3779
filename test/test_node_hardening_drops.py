"""Dropped poses counted on every distribution: the node process stopped (SIGSTOP) in a 1 kHz
stream, the poses it never answered equal the count on /diagnostics (issue 24, item 1)."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest
from support import NODE, pose_stamped, wait_until, write_params

pytestmark = pytest.mark.process


def _node(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [str(NODE), *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )


class _StreamClient:
    """A test node publishing commanded poses at a steady rate and counting the answers (raw,
    so that a 1 kHz stream costs it little) and the node's ``poses dropped`` on /diagnostics."""

    def __init__(self, publishers: int = 1):
        import threading

        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor

        from parerr_msgs.msg import PoseError

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("drop_tester", context=self.context)
        self.answered: set[int] = set()
        self.dropped_reported = None
        self.node.create_subscription(
            PoseError, "/parerr/pose_error", self._on_answer, 10_000, raw=True
        )
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        # Each publisher is its own DDS writer, with its own sequence numbers.
        self.publishers = [
            self.node.create_publisher(PoseStamped, "/commanded_pose", 1000)
            for _ in range(publishers)
        ]
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_answer(self, raw: bytes) -> None:
        import struct

        _, nanosec = struct.unpack_from("<iI", raw, 4)  # the command's stamp, copied
        self.answered.add(nanosec)

    def _on_diagnostics(self, array) -> None:
        for status in array.status:
            values = {value.key: value.value for value in status.values}
            if "poses dropped" in values:
                self.dropped_reported = int(values["poses dropped"])

    def close(self):
        import rclpy

        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.mark.parametrize("publishers", [1, 3])
def test_poses_lost_while_the_node_is_stopped_are_the_ones_counted(tmp_path, publishers):
    """A 1 kHz stream (from one publisher, or three in turn: on Jazzy, without their GIDs, the
    sequence numbers interleave); the node process SIGSTOPped for 2.5 s, then SIGCONTed: the
    poses sent and never answered equal ``poses dropped`` on /diagnostics, exactly."""
    params = write_params(
        tmp_path / "params.yaml", robot="paper-3prr", qos_depth=100, diagnostics_period=0.25
    )
    process = _node("--ros-args", "--params-file", str(params))
    client = _StreamClient(publishers)
    try:
        wait_until(
            lambda: (
                all(publisher.get_subscription_count() > 0 for publisher in client.publishers)
                and client.node.count_publishers("/parerr/pose_error") > 0
                and client.dropped_reported is not None
            ),
            what="the node's subscription, answers and diagnostics",
        )
        from rclpy.impl.implementation_singleton import rclpy_implementation

        RCLError = rclpy_implementation.RCLError
        period, sent, attempts, stopped_at = 0.001, 0, 0, None
        stop_after, stop_for, total = 1.0, 2.5, 6.0  # seconds of the stream
        started = time.monotonic()
        while (now := time.monotonic() - started) < total:
            if stopped_at is None and now >= stop_after:
                os.kill(process.pid, signal.SIGSTOP)
                stopped_at = now
            elif stopped_at is not None and stopped_at > 0 and now >= stopped_at + stop_for:
                os.kill(process.pid, signal.SIGCONT)
                stopped_at = -1.0
            attempts += 1
            try:
                publisher = client.publishers[attempts % publishers]
                publisher.publish(pose_stamped(0.0, 0.0, 0.0, stamp_ns=sent + 1))
            except RCLError:  # Kilted's writer refuses while its history waits for the reader
                pass
            else:
                sent += 1
            time.sleep(max(0.0, started + attempts * period - time.monotonic()))
        # Every pose is answered or counted once the node has caught up (and the next
        # diagnostics period has reported the count).
        try:
            wait_until(
                lambda: len(client.answered) + (client.dropped_reported or 0) >= sent,
                timeout=30,
                what="answers + counted drops to reach the poses sent",
            )
            time.sleep(1.0)  # a late answer or count would show now
        except AssertionError:
            pass
        lost = sent - len(client.answered)
        print(f"sent {sent}, answered {len(client.answered)}, counted {client.dropped_reported}")
        assert lost > 100, f"the stop lost only {lost} of {sent} poses: it tested nothing"
        assert client.dropped_reported == lost, (sent, len(client.answered))
    finally:
        os.kill(process.pid, signal.SIGCONT)
        client.close()
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=30)

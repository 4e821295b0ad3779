"""Soak benchmark of the running node: a 1 kHz commanded-pose stream for 60 s.

Starts ``parerr_node`` (default params, no log unless --log) as its own process, publishes
PoseStamped at the given rate from this process, and matches every ``PoseError`` to its pose
through the header stamp (copied by the node). Prints the number of lost poses and the
pose-to-error latency percentiles, and exits non-zero when a pose was lost or the achieved
rate fell short of the target.

    .venv/bin/python bench/node_soak.py [--rate 1000] [--seconds 60] [--log out/soak.mcap]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="commanded poses per second")
    parser.add_argument("--seconds", type=float, default=60.0, help="duration of the stream")
    parser.add_argument("--robot", default="paper-3prr")
    parser.add_argument("--method", default="auto")
    parser.add_argument("--log", type=Path, help="let the node log to this MCAP file")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor

    from parerr_msgs.msg import PoseError

    command = [
        str(Path(sys.executable).parent / "parerr_node"),
        "--ros-args",
        "-p",
        f"robot:={args.robot}",
        "-p",
        f"method:={args.method}",
        "--log-level",
        "warn",
    ]
    if args.log:
        args.log.unlink(missing_ok=True)
        command += ["-p", f"mcap_path:={args.log}"]
    node_process = subprocess.Popen(command)
    rclpy.init()
    node = rclpy.create_node("parerr_soak")
    count = int(args.rate * args.seconds)
    sent_ns = np.zeros(count, dtype=np.int64)
    received_ns = np.zeros(count, dtype=np.int64)
    statuses = np.full(count, 255, dtype=np.uint8)

    status_offset = _status_offset()

    def on_error(raw: bytes) -> None:
        # Raw CDR: 4-byte encapsulation, then header.stamp (int32 sec, uint32 nanosec). Not
        # deserializing keeps this process from being the bottleneck it would measure.
        sec, nanosec = struct.unpack_from("<iI", raw, 4)
        index = sec * 1_000_000 + nanosec // 1000
        if 0 <= index < count and received_ns[index] == 0:
            received_ns[index] = time.monotonic_ns()
            statuses[index] = raw[status_offset(raw)]

    node.create_subscription(PoseError, "/parerr/pose_error", on_error, 10000, raw=True)
    publisher = node.create_publisher(PoseStamped, "/commanded_pose", 10000)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    try:
        deadline = time.monotonic() + 30
        while (
            node.count_publishers("/parerr/pose_error") == 0
            or publisher.get_subscription_count() == 0
        ):
            if time.monotonic() > deadline or node_process.poll() is not None:
                print("node did not come up", file=sys.stderr)
                return 2
            time.sleep(0.05)
        time.sleep(1.0)  # let discovery settle in both directions
        rng = np.random.default_rng(0)
        poses = np.column_stack(
            [
                rng.uniform(-0.1, 0.1, count),
                rng.uniform(-0.1, 0.1, count),
                rng.uniform(-0.1, 0.1, count),
            ]
        )
        message = PoseStamped()
        message.header.frame_id = "stage"
        period_ns = int(1e9 / args.rate)
        start = time.monotonic_ns()
        for index in range(count):
            due = start + index * period_ns
            while (now := time.monotonic_ns()) < due:
                if due - now > 200_000:
                    time.sleep((due - now - 100_000) / 1e9)
            # The stamp carries the pose index (in microsecond units) so replies can be matched.
            message.header.stamp.sec, micro = divmod(index, 1_000_000)
            message.header.stamp.nanosec = micro * 1000
            message.pose.position.x, message.pose.position.y = poses[index, 0], poses[index, 1]
            message.pose.orientation.z = math.sin(poses[index, 2] / 2)
            message.pose.orientation.w = math.cos(poses[index, 2] / 2)
            sent_ns[index] = time.monotonic_ns()
            publisher.publish(message)
        achieved = count / ((time.monotonic_ns() - start) / 1e9)
        wait_until = time.monotonic() + 10
        while (received_ns == 0).any() and time.monotonic() < wait_until:
            time.sleep(0.05)
    finally:
        node_process.send_signal(signal.SIGINT)
        node_process.wait(timeout=30)
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()

    got = received_ns > 0
    latency_us = (received_ns[got] - sent_ns[got]) / 1e3
    lost = int(count - got.sum())
    p50, p90, p99, p999 = (
        np.percentile(latency_us, [50, 90, 99, 99.9]) if got.any() else [math.nan] * 4
    )
    print(
        f"node soak: {count} poses at {achieved:.1f} Hz (target {args.rate:g} Hz) for "
        f"{args.seconds:g} s, robot {args.robot}, method {args.method}"
    )
    print(f"  lost poses: {lost} (target 0)")
    worst = latency_us.max() if got.any() else math.nan
    print(
        f"  pose-to-error latency [µs]: p50 {p50:.0f}  p90 {p90:.0f}  p99 {p99:.0f}  "
        f"p99.9 {p999:.0f}  max {worst:.0f}"
    )
    values, counts = np.unique(statuses[got], return_counts=True)
    print(f"  statuses: {dict(zip(values.tolist(), counts.tolist(), strict=True))}")
    ok = lost == 0 and achieved >= 0.98 * args.rate
    print(f"  {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


def _status_offset():
    """Byte offset of PoseError.status in a serialized message (after the variable frame_id)."""

    def offset(raw: bytes) -> int:
        # CDR aligns relative to the payload, which starts after the 4-byte encapsulation.
        (frame_length,) = struct.unpack_from("<I", raw, 12)  # includes the NUL
        after_frame = 12 + frame_length
        first_double = (after_frame + 7) & ~7  # x; then y, phi and the two errors
        return 4 + first_double + 5 * 8

    return offset


if __name__ == "__main__":
    sys.exit(main())

"""Do the services stall the pose stream? The largest gap between pose answers during a call.

parerr_node runs as its own process; this process sends commanded poses at 100 Hz and, once the
stream runs, calls ``~/compute_pose_errors`` with a large batch and ``~/compute_error_map`` at a
fine resolution. For each call it prints the largest gap between consecutive ``PoseError``
answers while the call was in flight (an undisturbed stream has gaps of 10 ms), the call's own
time, and passes when every gap is within ``--max-gap`` (default 50 ms).

    .venv-jazzy/bin/python bench/service_gaps.py [--runs 3] [--batch 20000] [--resolution 0.0005]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--batch", type=int, default=20_000, help="poses in the batch call")
    parser.add_argument("--resolution", type=float, default=0.0005, help="map step [m]")
    parser.add_argument("--max-gap", type=float, default=50.0, help="target [ms]")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from parerr_msgs.msg import PoseError
    from parerr_msgs.srv import ComputeErrorMap, ComputePoseErrors

    rclpy.init()
    node = rclpy.create_node("parerr_gaps")
    answers: list[int] = []
    node.create_subscription(
        PoseError,
        "/parerr/pose_error",
        lambda _: answers.append(time.monotonic_ns()),
        1000,
        raw=True,
    )
    publisher = node.create_publisher(PoseStamped, "/commanded_pose", 1000)
    batch_client = node.create_client(ComputePoseErrors, "/parerr/compute_pose_errors")
    map_client = node.create_client(ComputeErrorMap, "/parerr/compute_error_map")
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    threading.Thread(target=spin, daemon=True).start()
    command = [
        str(Path(sys.executable).parent / "parerr_node"),
        "--ros-args",
        "--log-level",
        "warn",
    ]
    process = subprocess.Popen(command)
    stop = threading.Event()

    def stream() -> None:
        message = PoseStamped()
        message.pose.orientation.w = 1.0
        index = 0
        while not stop.is_set():
            message.pose.position.x = 0.05 * math.sin(index / 50)
            publisher.publish(message)
            index += 1
            time.sleep(0.01)

    n = args.batch
    rng = np.random.default_rng(0)
    batch = ComputePoseErrors.Request(
        x=rng.uniform(-0.1, 0.1, n).tolist(),
        y=rng.uniform(-0.1, 0.1, n).tolist(),
        phi=[0.0] * n,
        method="auto",
    )
    fine_map = ComputeErrorMap.Request(phi=0.0, resolution=args.resolution, method="corners")
    ok = True
    try:
        if not (batch_client.wait_for_service(timeout_sec=60) and map_client.wait_for_service(60)):
            print("node did not come up", file=sys.stderr)
            return 2
        threading.Thread(target=stream, daemon=True).start()
        time.sleep(2.0)
        print(
            f"service gaps: poses at 100 Hz; largest gap between answers during each call "
            f"(target <= {args.max_gap:g} ms), {args.runs} runs"
        )
        for run in range(1, args.runs + 1):
            for name, client, request in (
                (f"batch of {n} poses", batch_client, batch),
                (f"map at {args.resolution * 1e3:g} mm (corners)", map_client, fine_map),
            ):
                start = time.monotonic_ns()
                future = client.call_async(request)
                while not future.done():
                    time.sleep(0.01)
                end = time.monotonic_ns()
                time.sleep(0.1)
                inside = [t for t in answers if start - 50_000_000 <= t <= end + 50_000_000]
                gap = max(np.diff(inside), default=0) / 1e6 if len(inside) > 1 else math.inf
                response = future.result()
                success = response.success
                print(
                    f"  run {run}: {name:32s} answered in {(end - start) / 1e9:6.2f} s "
                    f"(success {success}); largest pose-answer gap {gap:6.1f} ms"
                )
                ok &= success and gap <= args.max_gap
    finally:
        stop.set()
        process.send_signal(signal.SIGINT)
        process.wait(timeout=60)
        rclpy.try_shutdown()
    print(f"  {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

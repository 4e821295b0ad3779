"""Do large calls stall the pose stream? The largest gap between pose answers during each call.

parerr_node runs as its own process with its MCAP log on. A second process plays the stage
controller: it sends commanded poses at 100 Hz and notes when each ``PoseError`` reached it
(the middleware's receive time, so this process's own executor cannot add gaps). This process
makes the large calls, each while the stream runs: a 20,000-pose and a 1,000,000-pose
``~/compute_pose_errors`` batch and a 0.5 mm ``~/compute_error_map`` corners map (the issue's
three cases), and the same map as a goal of the ``~/error_map`` action (what ``parerr
call-map`` sends; its result is sent by rclpy's action server on the executor). For each call
it prints the largest gap between consecutive answers from 50 ms before the call to 500 ms
after its answer (what it leaves behind, its log and map topics, counts too; an
undisturbed stream has gaps of 10 ms), the call's own time, and whether every gap is within
``--max-gap`` (default 50 ms, the issue's target). Beside it, the largest answer latency
(receive time minus the send time the stream stamps in each pose, copied into its answer):
on a loaded machine the stream process itself can stall, which makes an answer gap that is no
wait of the node's; a node's stall shows as latency, a sender's does not.

    .venv-jazzy/bin/python bench/service_gaps.py [--runs 3] [--max-gap 50]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

BATCHES = (20_000, 1_000_000)
MAP_RESOLUTION = 0.0005  # [m]


def stream(out: Path) -> int:
    """The controller process: poses at 100 Hz, each stamped with its send time; (receive,
    send) times [ns] of the answers to ``out`` on SIGINT."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from parerr_msgs.msg import PoseError

    rclpy.init()
    node = rclpy.create_node("parerr_gaps_stream")
    answers: list[tuple[int, int]] = []

    def on_answer(raw, info) -> None:
        sec, nanosec = struct.unpack_from("<iI", raw, 4)  # header.stamp after the CDR header
        received = info.get("received_timestamp") or time.time_ns()
        answers.append((received, sec * 1_000_000_000 + nanosec))

    node.create_subscription(PoseError, "/parerr/pose_error", on_answer, 1000, raw=True)
    publisher = node.create_publisher(PoseStamped, "/commanded_pose", 1000)
    stop = threading.Event()

    def publish() -> None:
        message = PoseStamped()
        message.pose.orientation.w = 1.0
        index, next_time = 0, time.monotonic()
        while not stop.is_set():
            message.pose.position.x = 0.05 * math.sin(index / 50)
            now = time.time_ns()
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(now, 1_000_000_000)
            publisher.publish(message)
            index += 1
            next_time += 0.01
            time.sleep(max(0.0, next_time - time.monotonic()))

    threading.Thread(target=publish, daemon=True).start()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    stop.set()
    np.save(out, np.array(answers, dtype=np.int64).reshape(-1, 2))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--max-gap", type=float, default=50.0, help="target [ms]")
    parser.add_argument("--stream", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.stream:
        return stream(args.stream)

    import rclpy
    from rclpy.action import ActionClient
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from parerr_msgs.action import ComputeErrorMap as MapAction
    from parerr_msgs.srv import ComputeErrorMap, ComputePoseErrors

    rclpy.init()
    node = rclpy.create_node("parerr_gaps")
    batch_client = node.create_client(ComputePoseErrors, "/parerr/compute_pose_errors")
    map_client = node.create_client(ComputeErrorMap, "/parerr/compute_error_map")
    action_client = ActionClient(node, MapAction, "/parerr/error_map")
    from parerr_msgs.msg import PoseError

    answered = []  # the stream's answers seen here too: the runs start once they flow
    node.create_subscription(PoseError, "/parerr/pose_error", answered.append, 1000, raw=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    folder = Path(tempfile.mkdtemp(prefix="parerr-gaps-"))
    bin_dir = Path(sys.executable).parent
    node_process = subprocess.Popen(
        [str(bin_dir / "parerr_node"), "--ros-args", "--log-level", "warn"]
        + ["-p", f"mcap_path:={folder / 'gaps.mcap'}"]
    )
    answers_file = folder / "answers.npy"
    stream_process = subprocess.Popen([sys.executable, __file__, "--stream", str(answers_file)])
    rng = np.random.default_rng(0)
    calls = []
    for n in BATCHES:
        request = ComputePoseErrors.Request(method="auto")
        for name in ("x", "y"):
            getattr(request, name).frombytes(rng.uniform(-0.1, 0.1, n).tobytes())
        request.phi.frombytes(np.zeros(n).tobytes())
        calls.append((f"batch of {n:,} poses", batch_client, request))
    fine_map = ComputeErrorMap.Request(phi=0.0, resolution=MAP_RESOLUTION, method="corners")
    calls.append((f"map at {MAP_RESOLUTION * 1e3:g} mm (corners)", map_client, fine_map))
    fine_goal = MapAction.Goal(phi=0.0, resolution=MAP_RESOLUTION, method="corners")
    calls.append((f"map at {MAP_RESOLUTION * 1e3:g} mm, action", action_client, fine_goal))

    def call(client, request):
        """The call's answer (service response or action result), waited for here."""
        if client is not action_client:
            future = client.call_async(request)
            while not future.done():
                time.sleep(0.01)
            return future.result()
        sent = client.send_goal_async(request)
        while not sent.done():
            time.sleep(0.01)
        result = sent.result().get_result_async()
        while not result.done():
            time.sleep(0.01)
        return result.result().result

    windows = []  # (name, run, start ns, end ns, seconds, success)
    try:
        if not (
            batch_client.wait_for_service(timeout_sec=60)
            and map_client.wait_for_service(60)
            and action_client.wait_for_server(60)
        ):
            print("node did not come up", file=sys.stderr)
            return 2
        deadline = time.monotonic() + 120
        while len(answered) < 100:  # the stream process is up and answered (1 s of poses)
            if time.monotonic() > deadline:
                print("the pose stream is not answered", file=sys.stderr)
                return 2
            time.sleep(0.1)
        time.sleep(5.0)  # the node's workers warm up
        # One unmeasured call of each kind: what is loaded or compiled on first use anywhere
        # (the kernels of a fresh numba cache) is not what is measured.
        for _name, client, request in calls[:1] + calls[2:]:
            call(client, request)
        for run in range(1, args.runs + 1):
            for name, client, request in calls:
                start = time.time_ns()
                answer = call(client, request)
                end = time.time_ns()
                windows.append((name, run, start, end, answer.success))
                time.sleep(1.0)
    finally:
        stream_process.send_signal(signal.SIGINT)
        stream_process.wait(timeout=60)
        node_process.send_signal(signal.SIGINT)
        node_process.wait(timeout=60)
        executor.shutdown(timeout_sec=5)  # before rclpy: a spinning thread at exit aborts
        spinner.join(timeout=5)
        rclpy.try_shutdown()
    pairs = np.load(answers_file)
    pairs = pairs[np.argsort(pairs[:, 0])]
    answers, latencies = pairs[:, 0], pairs[:, 0] - pairs[:, 1]
    print(
        f"service gaps, log on: poses at 100 Hz from a separate process; largest gap between "
        f"answers during each call (target <= {args.max_gap:g} ms), {args.runs} runs"
    )
    ok = True
    worst: dict[str, list[float]] = {}
    for name, run, start, end, success in windows:
        # The call's time, 50 ms before it and 500 ms after (what a call leaves behind once
        # answered: its log, its map topics), widened to the last answer before and the first
        # after, so that a stall longer than the window still measures as a gap.
        first = np.searchsorted(answers, start - 50_000_000, side="left") - 1
        last = np.searchsorted(answers, end + 500_000_000, side="right")
        window = np.zeros(len(answers), dtype=bool)
        window[max(first, 0) : last + 1] = True
        inside = answers[window]
        gap = float(np.diff(inside).max()) / 1e6 if len(inside) > 1 else math.inf
        latency = float(latencies[window].max()) / 1e6 if window.any() else math.inf
        met = success and gap <= args.max_gap
        ok &= met
        worst.setdefault(name, []).append(gap)
        print(
            f"  run {run}: {name:28s} answered in {(end - start) / 1e9:6.2f} s "
            f"(success {success}); largest pose-answer gap {gap:7.1f} ms "
            f"{'met' if met else 'MISSED'} (largest latency {latency:6.1f} ms)"
        )
    for name, gaps in worst.items():
        print(f"  {name:28s} largest gap over the runs {min(gaps):.1f}-{max(gaps):.1f} ms")
    print(f"  {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

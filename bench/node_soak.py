"""Soak and capacity benchmark of the running node, against a minimal rclpy node.

The node runs as its own process (as a user runs it); this process is the stage controller: it
publishes ``PoseStamped`` at a fixed rate and matches every ``PoseError`` to its pose through
the header stamp (the node copies it). Replies are read as raw CDR, so the measuring process
is not the bottleneck it measures. Both processes share this machine's cores.

Modes:

- ``soak`` (default): ``--runs`` times, the minimal node (``bench/minimal_node.py``: subscribe,
  copy the header into a ``PoseError``, publish; no compute, no log) and then parerr_node with
  its MCAP log on, each for ``--seconds`` at ``--rate``. Passes when parerr lost no pose in any
  run and its p99 latency is within ``--p99-ratio`` of the minimal node's in every run.
- ``capacity``: parerr_node with its log on, ``--seconds`` at each of ``--rates``; the capacity
  is the highest rate with no pose lost. Passes when it is at least ``--capacity-target``.

    .venv-jazzy/bin/python bench/node_soak.py soak [--runs 5] [--rate 1000] [--seconds 60]
    .venv-jazzy/bin/python bench/node_soak.py capacity [--rates 1000,2000,3000,4000] [--seconds 20]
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
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent


def node_command(
    kind: str, log: Path | None, robot: str, method: str, depth: int | None = None
) -> list[str]:
    """The command line of the node under test."""
    if kind == "minimal":
        return [sys.executable, str(BENCH / "minimal_node.py")]
    command = [
        str(Path(sys.executable).parent / "parerr_node"),
        "--ros-args",
        "-p",
        f"robot:={robot}",
        "-p",
        f"method:={method}",
        "--log-level",
        "warn",
    ]
    if log is not None:
        command += ["-p", f"mcap_path:={log}"]
    if depth is not None:
        command += ["-p", f"qos_depth:={depth}"]
    return command


def receive(shm_name: str, count: int, ready, stop) -> None:
    """Receiver process: the receive time of every ``PoseError``, by pose index (in shm).

    Its own process, so that timing the replies never competes with sending the poses for one
    interpreter lock; replies are read as raw CDR and drained in bursts, so this process is not
    the bottleneck it measures.
    """
    from multiprocessing import shared_memory

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from parerr_msgs.msg import PoseError

    memory = shared_memory.SharedMemory(name=shm_name)
    received_ns = np.ndarray((count,), dtype=np.int64, buffer=memory.buf)
    rclpy.init()
    node = rclpy.create_node("parerr_soak_receiver")

    def record(raw: bytes) -> None:
        # 4-byte encapsulation, then header.stamp (int32 sec, uint32 nanosec) = the pose index.
        sec, nanosec = struct.unpack_from("<iI", raw, 4)
        index = sec * 1_000_000 + nanosec // 1000
        if 0 <= index < count and received_ns[index] == 0:
            received_ns[index] = time.monotonic_ns()

    def on_error(raw: bytes) -> None:
        record(raw)
        handle = subscription.handle
        while True:
            with handle:
                taken = handle.take_message(PoseError, True)
            if taken is None:
                return
            record(taken[0])

    subscription = node.create_subscription(
        PoseError, "/parerr/pose_error", on_error, 100_000, raw=True
    )
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set():
            if not ready.is_set() and node.count_publishers("/parerr/pose_error") > 0:
                ready.set()
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
        received_ns = None  # noqa: F841 - release the view before closing the shared memory
        memory.close()


class Client:
    """The stage controller: a process publishing poses, and a receiver process timing replies."""

    def __init__(self) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped

        rclpy.init()
        self.node = rclpy.create_node("parerr_soak")
        self.publisher = self.node.create_publisher(PoseStamped, "/commanded_pose", 100_000)
        self.message = PoseStamped()
        self.message.header.frame_id = "stage"

    def run(self, command: list[str], rate: float, seconds: float) -> dict:
        """Start the node, stream ``rate * seconds`` poses, stop it; figures of the run."""
        import multiprocessing
        from multiprocessing import shared_memory

        count = int(rate * seconds)
        memory = shared_memory.SharedMemory(create=True, size=8 * count)
        received_ns = np.ndarray((count,), dtype=np.int64, buffer=memory.buf)
        received_ns[:] = 0
        sent_ns = np.zeros(count, dtype=np.int64)
        context = multiprocessing.get_context("spawn")
        ready, stop = context.Event(), context.Event()
        receiver = context.Process(target=receive, args=(memory.name, count, ready, stop))
        receiver.start()
        process = subprocess.Popen(command)
        try:
            if not self._wait_connected(process, ready):
                raise RuntimeError(f"node did not come up: {' '.join(command)}")
            achieved = self._stream(count, rate, sent_ns)
            deadline = time.monotonic() + 10
            while (received_ns == 0).any() and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
            stop.set()
            receiver.join(timeout=30)
        got = received_ns > 0
        latency_ms = (received_ns[got] - sent_ns[got]) / 1e6
        p50, p99, worst = np.percentile(latency_ms, [50, 99, 100]) if got.any() else [math.nan] * 3
        lost = int(count - got.sum())
        del received_ns
        memory.close()
        memory.unlink()
        return {
            "lost": lost,
            "count": count,
            "achieved": achieved,
            "p50": p50,
            "p99": p99,
            "max": worst,
            "exit": process.returncode,
        }

    def _wait_connected(self, process, ready) -> bool:
        deadline = time.monotonic() + 60
        while not ready.is_set() or self.publisher.get_subscription_count() == 0:
            if time.monotonic() > deadline or process.poll() is not None:
                return False
            time.sleep(0.05)
        time.sleep(1.0)  # let matching settle in both directions
        return True

    def _stream(self, count: int, rate: float, sent_ns: np.ndarray) -> float:
        """Publish the poses on schedule; returns the achieved rate [Hz].

        Each pose is published as CDR bytes patched into one buffer (the stamp = the pose
        index, the position and the quaternion), so that sending costs this process little
        of the machine the node under test shares."""
        from rclpy.serialization import serialize_message

        rng = np.random.default_rng(0)
        poses = rng.uniform(-0.1, 0.1, (count, 3))
        buffer = bytearray(serialize_message(self.message))
        (frame_length,) = struct.unpack_from("<I", buffer, 12)
        pose_offset = 4 + ((12 + frame_length + 7) & ~7)  # payload is aligned after the 4 bytes
        stamp, pose = struct.Struct("<iI"), struct.Struct("<7d")
        publish = self.publisher.publish
        period_ns = int(1e9 / rate)
        start = time.monotonic_ns()
        for index in range(count):
            due = start + index * period_ns
            pause = due - time.monotonic_ns()
            if pause > 0:
                time.sleep(pause / 1e9)
            sec, micro = divmod(index, 1_000_000)
            stamp.pack_into(buffer, 4, sec, micro * 1000)
            x, y, phi = poses[index]
            pose.pack_into(
                buffer, pose_offset, x, y, 0.0, 0.0, 0.0, math.sin(phi / 2), math.cos(phi / 2)
            )
            sent_ns[index] = time.monotonic_ns()
            publish(bytes(buffer))
        return count / ((time.monotonic_ns() - start) / 1e9)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown()


def line(name: str, figures: dict) -> str:
    return (
        f"  {name:22s} lost {figures['lost']:6d} of {figures['count']}"
        f"  at {figures['achieved']:7.1f} Hz"
        f"  latency p50 {figures['p50']:7.2f} ms  p99 {figures['p99']:7.2f} ms"
        f"  max {figures['max']:8.2f} ms  exit {figures['exit']}"
    )


def soak(args, client: Client, folder: Path) -> bool:
    print(
        f"node soak: {args.runs} runs of {args.seconds:g} s at {args.rate:g} Hz, minimal node vs "
        f"parerr_node ({args.robot}, {args.method}, MCAP log on)"
    )
    ok = True
    ratios, parerr_p99, minimal_p99, lost = [], [], [], []
    for run in range(1, args.runs + 1):
        minimal = client.run(
            node_command("minimal", None, args.robot, args.method), args.rate, args.seconds
        )
        log = folder / f"soak{run}.mcap"
        parerr = client.run(
            node_command("parerr", log, args.robot, args.method), args.rate, args.seconds
        )
        ratio = parerr["p99"] / minimal["p99"]
        ratios.append(ratio)
        parerr_p99.append(parerr["p99"])
        minimal_p99.append(minimal["p99"])
        lost.append(parerr["lost"])
        print(f" run {run}:")
        print(line("minimal node", minimal))
        print(line("parerr_node + log", parerr) + f"  p99 ratio {ratio:.2f}")
        ok &= parerr["lost"] == 0 and ratio <= args.p99_ratio and parerr["exit"] == 0
        ok &= parerr["achieved"] >= 0.98 * args.rate
        log.unlink(missing_ok=True)
    print(
        f"  summary over {args.runs} runs: parerr lost {min(lost)}-{max(lost)}; p99 parerr "
        f"{min(parerr_p99):.2f}-{max(parerr_p99):.2f} ms, minimal {min(minimal_p99):.2f}-"
        f"{max(minimal_p99):.2f} ms; ratio {min(ratios):.2f}-{max(ratios):.2f} "
        f"(target 0 lost in every run, ratio <= {args.p99_ratio:g})"
    )
    print(f"  {'PASS' if ok else 'FAIL'}")
    return ok


def capacity(args, client: Client, folder: Path) -> bool:
    rates = [float(rate) for rate in args.rates.split(",")]
    print(
        f"node capacity: parerr_node ({args.robot}, {args.method}, MCAP log on), "
        f"{args.seconds:g} s per rate"
    )
    best = 0.0
    for rate in rates:
        log = folder / f"capacity{rate:g}.mcap"
        figures = client.run(
            node_command("parerr", log, args.robot, args.method, args.qos_depth),
            rate,
            args.seconds,
        )
        print(line(f"{rate:g} Hz", figures))
        log.unlink(missing_ok=True)
        if figures["lost"] == 0 and figures["achieved"] >= 0.98 * rate:
            best = max(best, rate)
    ok = best >= args.capacity_target
    print(f"  capacity (0 lost): {best:g} Hz (target >= {args.capacity_target:g} Hz)")
    print(f"  {'PASS' if ok else 'FAIL'}")
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", nargs="?", choices=("soak", "capacity"), default="soak")
    parser.add_argument("--rate", type=float, default=1000.0, help="commanded poses per second")
    parser.add_argument("--rates", default="1000,2000,3000,4000", help="capacity: rates [Hz]")
    parser.add_argument("--seconds", type=float, default=60.0, help="duration of each stream [s]")
    parser.add_argument("--runs", type=int, default=5, help="soak: number of runs")
    parser.add_argument("--p99-ratio", type=float, default=2.0, help="soak: p99 target ratio")
    parser.add_argument("--capacity-target", type=float, default=3000.0, help="[Hz]")
    parser.add_argument("--qos-depth", type=int, help="capacity: the node's qos_depth")
    parser.add_argument("--robot", default="paper-3prr")
    parser.add_argument("--method", default="auto")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    client = Client()
    try:
        with tempfile.TemporaryDirectory() as folder:
            ok = (soak if args.mode == "soak" else capacity)(args, client, Path(folder))
    finally:
        client.close()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

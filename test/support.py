"""What several test files share: waiting, commanded-pose builders, a node process and its client.

Import it as ``import support`` (pytest puts test/ on the path). ROS is imported inside the
functions that need it, so tests of the numerical core can use the rest without ROS.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: Generous: a loaded CI machine must never hit it.
TIMEOUT = 60.0

#: The node's console script in this venv.
NODE = Path(sys.executable).parent / "parerr_node"


def wait_until(predicate: Callable[[], object], timeout: float = TIMEOUT, what: str = "") -> None:
    """Return once ``predicate()`` is true; AssertionError after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what or predicate}")
        time.sleep(0.01)


def call_answered(client, request, wait_done, per_try: float = 20.0, tries: int = 3):
    """A service call's response, the request sent again when no reply came within
    ``per_try`` seconds (``wait_done(future, seconds)`` says whether it came). A server in
    another process can miss the first reply to a client created just before its call: it
    sends before its middleware has matched the client's reply reader (seen with Fast DDS).
    Only for idempotent calls (batches, refusals); one answered call proves the match, so
    the next calls of that client need no retry."""
    for _ in range(tries):
        future = client.call_async(request)
        if wait_done(future, per_try):
            return future.result()
    raise AssertionError(f"no reply to {tries} calls of {client.srv_name}")


def done_within(future, seconds: float) -> bool:
    """``wait_done`` for a client whose node an executor spins in another thread."""
    deadline = time.monotonic() + seconds
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    return future.done()


def pose_stamped(x, y, phi, frame: str = "stage", stamp_ns: int = 0, quaternion=None):
    """A ``geometry_msgs/PoseStamped`` at (x [m], y [m]) rotated by phi [rad] about z.

    ``quaternion`` (x, y, z, w) replaces the one phi gives (to send bad orientations); the
    stamp is ``stamp_ns`` nanoseconds.
    """
    from geometry_msgs.msg import PoseStamped

    message = PoseStamped()
    message.header.frame_id = frame
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    message.pose.position.x, message.pose.position.y = float(x), float(y)
    qx, qy, qz, qw = quaternion or (0.0, 0.0, math.sin(phi / 2), math.cos(phi / 2))
    message.pose.orientation.x, message.pose.orientation.y = qx, qy
    message.pose.orientation.z, message.pose.orientation.w = qz, qw
    return message


def pose2d(x, y, theta):
    """A ``geometry_msgs/Pose2D`` (x [m], y [m], theta [rad])."""
    from geometry_msgs.msg import Pose2D

    return Pose2D(x=float(x), y=float(y), theta=float(theta))


# ------------------------------------------------------------------ a node process


def write_params(path: Path, **values) -> Path:
    """A params file for the node named ``parerr`` with ``values``."""
    lines = ["parerr:", "  ros__parameters:"]
    for key, value in values.items():
        lines.append(f"    {key}: {value!r}" if isinstance(value, str) else f"    {key}: {value}")
    path.write_text("\n".join(lines) + "\n")
    return path


def start_node(params: Path) -> subprocess.Popen:
    """``parerr_node`` on ``params``, its stdout and stderr piped (text)."""
    return subprocess.Popen(
        [str(NODE), "--ros-args", "--params-file", str(params)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def stop(process: subprocess.Popen, sig=signal.SIGINT) -> tuple[int, str]:
    """Send ``sig`` and wait: ``(exit status, stderr)``; AssertionError if it does not stop."""
    process.send_signal(sig)
    try:
        _, stderr = process.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        _, stderr = process.communicate()
        raise AssertionError(f"node did not stop on {sig!r}: {stderr}") from None
    return process.returncode, stderr


class NodeClient:
    """A test node in this process talking to a node process: publishes commanded poses,
    collects the ``PoseError`` answers by stamp nanoseconds (``received``)."""

    def __init__(self):
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor

        from parerr_msgs.msg import PoseError
        from parerr_msgs.srv import ComputeErrorMap

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("process_tester", context=self.context)
        self.received: dict = {}
        self.subscription = self.node.create_subscription(
            PoseError, "/parerr/pose_error", self._on_error, 1000
        )
        self.publisher = self.node.create_publisher(PoseStamped, "/commanded_pose", 1000)
        self.map_client = self.node.create_client(ComputeErrorMap, "/parerr/compute_error_map")
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_error(self, message):
        self.received[message.header.stamp.nanosec] = message

    def wait_connected(self, process, communicate=True):
        """Until both directions are matched with the node process (AssertionError if it
        exits or is not discovered within a minute)."""
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if (
                self.publisher.get_subscription_count() > 0
                and self.node.count_publishers("/parerr/pose_error") > 0
                # matched on this side too, else the first PoseErrors can be lost
                and self.subscription.get_publisher_count() > 0
            ):
                return
            if process.poll() is not None:
                stderr = process.communicate()[1] if communicate else "(stderr read elsewhere)"
                raise AssertionError(f"node exited: {stderr}")
            time.sleep(0.05)
        raise AssertionError("node not discovered")

    def call(self, service_type, name: str, request, timeout: float = 180.0, retry=False):
        """One service call to the node process, its response (``retry``: see
        :func:`call_answered`)."""
        service = self.node.create_client(service_type, name)
        assert service.wait_for_service(timeout_sec=30), f"no service {name}"
        if retry:
            return call_answered(service, request, done_within)
        future = service.call_async(request)
        wait_until(future.done, timeout, f"{name} reply")
        return future.result()

    def close(self):
        import rclpy

        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def stamped(index: int, pose):
    """The ``index``-th commanded pose of a stream: stamp 1 s + (index + 1) ns, so the answers
    are keyed by ``index + 1`` in :attr:`NodeClient.received`."""
    x, y, phi = pose
    return pose_stamped(x, y, phi, stamp_ns=1_000_000_000 + index + 1)


# ------------------------------------------------ independent kinematics (numerical core)
# The closure equations and inverse kinematics written from the leg definitions (robots.md and
# the legs' docs), and a Newton solver with a finite-difference Jacobian: checks of the core
# that do not reuse its own formulas.


def closure(design, poses, q):
    """Closure residuals (N, 3) written from the leg definitions (robots.md, legs' docs)."""
    x, y, phi = poses[:, 0], poses[:, 1], poses[:, 2]
    out = []
    for i, leg in enumerate(design.legs):
        cx, cy = leg.platform
        px = x + np.cos(phi) * cx - np.sin(phi) * cy - leg.base[0]
        py = y + np.sin(phi) * cx + np.cos(phi) * cy - leg.base[1]
        qi = q[:, i]
        kind = leg.kind
        if kind == ("RPR", 0):  # C on the line through A at angle q
            out.append(px * np.sin(qi) - py * np.cos(qi))
        elif kind == ("RPR", 1):  # |C - A| = q
            out.append(np.hypot(px, py) - qi)
        elif kind == ("PRR", 0):  # |C - (A + q u)| = L
            ux, uy = leg.guide
            out.append(np.hypot(px - qi * ux, py - qi * uy) - leg.link_length)
        else:  # RRR: |C - (A + l1 e(q))| = l2
            ex, ey = leg.proximal_length * np.cos(qi), leg.proximal_length * np.sin(qi)
            out.append(np.hypot(px - ex, py - ey) - leg.distal_length)
    return np.stack(out, axis=1)


def inverse(design, poses):
    """Joint values (N, 3) in the working modes, from the geometry (no parerr IK)."""
    x, y, phi = poses[:, 0], poses[:, 1], poses[:, 2]
    out = []
    for leg in design.legs:
        cx, cy = leg.platform
        px = x + np.cos(phi) * cx - np.sin(phi) * cy - leg.base[0]
        py = y + np.sin(phi) * cx + np.cos(phi) * cy - leg.base[1]
        if leg.kind == ("RPR", 0):
            out.append(np.arctan2(py, px) + (np.pi if leg.mode < 0 else 0.0))
        elif leg.kind == ("RPR", 1):
            out.append(np.hypot(px, py))
        elif leg.kind == ("PRR", 0):
            ux, uy = leg.guide
            along, across = px * ux + py * uy, -px * uy + py * ux
            out.append(along + leg.mode * np.sqrt(leg.link_length**2 - across**2))
        else:
            l1, l2 = leg.proximal_length, leg.distal_length
            r = np.hypot(px, py)
            beta = np.arccos((l1**2 + r**2 - l2**2) / (2 * l1 * r))
            out.append(np.arctan2(py, px) + leg.mode * beta)
    return np.stack(out, axis=1)


def direct(design, q, start, steps=40):
    """Newton on the closure with a central-difference Jacobian, from ``start`` (N, 3)."""
    pose = start.copy()
    for _ in range(steps):
        residual = closure(design, pose, q)
        jac = np.empty((len(pose), 3, 3))
        for k in range(3):
            h = np.zeros(3)
            h[k] = 1e-7
            jac[:, :, k] = (closure(design, pose + h, q) - closure(design, pose - h, q)) / 2e-7
        step = np.linalg.solve(jac, residual[..., None])[..., 0]
        pose = pose - step
        if np.abs(step).max() < 1e-16:
            break
    return pose


def solve_from_nominal(design, nominal, dq, stages=8):
    """The actual poses (N, 3) at joints inverse(nominal) + dq, followed from the nominal poses
    in ``stages`` equal joint steps (the assembly mode reached continuously)."""
    q0 = inverse(design, nominal)
    pose = nominal.copy()
    for fraction in np.linspace(1.0 / stages, 1.0, stages):
        pose = direct(design, q0 + fraction * dq, pose, steps=20)
    return pose


# ------------------------------------------------------------------- process memory


def wait_measuring_peak(process: subprocess.Popen, timeout: float) -> tuple[int | None, int]:
    """Wait for ``process`` (at most ``timeout`` s; None as exit status if it is still
    running, then it is killed) and return (exit status, its peak RSS [KiB]).

    The peak is the child's own: /proc/<pid>/status VmHWM, sampled every 5 ms, belongs to the
    memory of the program the child runs. (``ru_maxrss`` from wait4 or getrusage includes the
    pytest process's own RSS, which a child inherits across fork and keeps across exec.)
    """
    peak = 0
    deadline = time.monotonic() + timeout
    status_file = Path(f"/proc/{process.pid}/status")
    while process.poll() is None:
        try:
            for line in status_file.read_text().splitlines():
                if line.startswith("VmHWM:"):
                    peak = max(peak, int(line.split()[1]))
        except (OSError, ValueError, IndexError):
            pass
        if time.monotonic() > deadline:
            process.kill()
            process.wait()
            return None, peak
        time.sleep(0.005)
    return process.returncode, peak


def json_from_child_without_numba(code: str, *args: str) -> object:
    """Run ``python -c code args`` from the checkout's root with ``PARERR_NO_NUMBA=1`` (the
    numpy backend everywhere); what it printed, parsed as JSON."""
    import json
    import os

    output = subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PARERR_NO_NUMBA": "1"},
        cwd=Path(__file__).resolve().parents[1],
    )
    return json.loads(output.stdout)


# ------------------------------------------------------------------ the single-pose path


def mixed_poses(design, phi_deg: float, step: float) -> np.ndarray:
    """Grid poses inside and outside the workspace (unreachable, singular ones among them),
    plus poses with a NaN or infinite value."""
    poses = grid_poses(design, math.radians(phi_deg), step, stretch=1.6)
    bad = [[math.nan, 0.0, 0.0], [0.0, math.inf, 0.0], [0.0, 0.0, -math.inf], [10.0, 10.0, 0.0]]
    return np.vstack([poses, bad])


def result_differences(single, batch) -> list[str]:
    """The fields where two ``PoseResult`` differ: value (NaN equal to NaN) or type."""
    import dataclasses

    from parerr_ros.accuracy import PoseResult

    found = []
    for item in dataclasses.fields(PoseResult):
        mine, theirs = getattr(single, item.name), getattr(batch, item.name)
        if type(mine) is not type(theirs):
            found.append(f"{item.name}: type {type(mine).__name__} != {type(theirs).__name__}")
            continue
        pairs = zip(mine, theirs, strict=True) if isinstance(mine, tuple) else [(mine, theirs)]
        for a, b in pairs:
            if type(a) is not type(b):
                found.append(f"{item.name}: element type {type(a).__name__} != {type(b).__name__}")
            elif isinstance(a, float):
                if not (a == b or (math.isnan(a) and math.isnan(b))):
                    found.append(f"{item.name}: {a!r} != {b!r}")
            elif a != b:
                found.append(f"{item.name}: {a!r} != {b!r}")
    return found


def single_pose_mismatches(design, poses, method, backend=None):
    """Every pose through ``SinglePoseEvaluator`` against the batch path's ``PoseResult``
    (test_single_pose.py, in-process and in a PARERR_NO_NUMBA child): (backend, mismatches,
    statuses seen, methods used seen)."""
    from parerr_ros.accuracy import SinglePoseEvaluator, local_max_errors

    evaluator = SinglePoseEvaluator(design, method, backend=backend)
    batch = local_max_errors(design, poses, method, backend=evaluator.backend)
    mismatches, statuses, used = [], set(), set()
    for n, pose in enumerate(poses):
        single = evaluator.evaluate(*pose.tolist())
        expected = batch.pose_result(n)
        if evaluator.backend == "numpy":
            # numpy's vectorized solves may round a pose differently beside others: the same
            # pose alone through the batch path is the bit-for-bit reference.
            expected = local_max_errors(design, pose, method, backend="numpy").pose_result(0)
        problems = result_differences(single, expected)
        if problems:
            mismatches.append((pose.tolist(), problems))
        statuses.add(single.status)
        used.update((single.position_method, single.orientation_method))
    return evaluator.backend, mismatches, statuses, used


# ------------------------------------------------------------------ designs for the tests


def _design_from_mapping(mapping):
    from parerr_ros.accuracy import design_from_mapping

    return design_from_mapping(mapping)


def mixed_design(eps=(1e-4, 1e-5, 1e-4)):
    """One leg of each supported kind, to exercise every code path; ``eps`` per joint."""
    return _design_from_mapping(
        {
            "name": "mixed",
            "eps": list(eps),
            "legs": [
                {
                    "type": "RRR",
                    "base": [-0.35, -0.2],
                    "proximal_length": 0.3,
                    "distal_length": 0.3,
                    "platform": [-0.09, -0.05],
                    "mode": 1,
                },
                {
                    "type": "PRR",
                    "base": [0.3, -0.17],
                    "guide": [0.5, 0.87],
                    "link_length": 0.4,
                    "platform": [0.09, -0.05],
                    "mode": -1,
                },
                {"type": "RPR", "actuated": 0, "base": [0.0, 0.35], "platform": [0.0, 0.1]},
            ],
            "workspace": {"type": "disk", "center": [0.0, 0.0], "radius": 0.05},
        }
    )


def actuated_prismatic_rpr():
    """The classic 3-RPR (actuated leg lengths), platform triangle turned by 60 degrees."""
    return _design_from_mapping(
        {
            "name": "rpr-prismatic",
            "eps": 1e-5,
            "legs": [
                {
                    "type": "RPR",
                    "actuated": 1,
                    "base": [-0.303109, -0.175],
                    "platform": [0.0, -0.1],
                },
                {
                    "type": "RPR",
                    "actuated": 1,
                    "base": [0.303109, -0.175],
                    "platform": [0.086603, 0.05],
                },
                {"type": "RPR", "actuated": 1, "base": [0.0, 0.35], "platform": [-0.086603, 0.05]},
            ],
            "workspace": {"type": "disk", "center": [0.0, 0.0], "radius": 0.05},
        }
    )


def grid_poses(design, phi, step, stretch=1.0):
    """Grid nodes of the workspace's bounding box (stretched about 0: poses outside too)."""
    from parerr_ros.accuracy.workspace import grid_points

    xs, ys, inside = grid_points(design.workspace, step)
    gx, gy = np.meshgrid(xs, ys)
    if stretch == 1.0:
        gx, gy = gx[inside], gy[inside]
    return np.column_stack([gx.ravel() * stretch, gy.ravel() * stretch, np.full(gx.size, phi)])

"""The parerr ROS 2 node: commanded poses in, local maximum errors out.

Topics and services (names relative to the node, so ``--ros-args -r`` remaps them):

- subscribes ``<pose_topic>`` (default ``commanded_pose``), ``geometry_msgs/PoseStamped`` (yaw
  from the quaternion) or ``geometry_msgs/Pose2D``;
- publishes ``~/pose_error`` (``parerr_msgs/PoseError``): exactly one per commanded pose, with a
  status for poses that are invalid, unreachable or near a singularity;
- serves ``~/compute_error_map`` (``parerr_msgs/ComputeErrorMap``) and ``~/compute_pose_errors``
  (``parerr_msgs/ComputePoseErrors``, a batch of poses), both computed in a worker process;
- publishes ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): OK, WARN above the error
  limits, ERROR for singular/unreachable/invalid poses.

The node spins on a single-threaded executor: rclpy's multi-threaded one costs too much per
callback for a 1 kHz stream. Service callbacks are coroutines that await the worker, so they
never hold the executor.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import InvalidTopicNameException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray, Header

from parerr_msgs.msg import PoseError
from parerr_msgs.srv import ComputeErrorMap, ComputePoseErrors

from ..accuracy import SinglePoseEvaluator, builtin_robots
from . import conversions, entry, services
from .diagnostics import DiagnosticsState
from .parameters import ConfigError, declare_parameters, read_settings
from .pose_stream import PoseStream
from .workers import BrokenProcessPool, ComputeWorker


class AccuracyNode(Node):
    """Serves local maximum errors for commanded poses of one robot design."""

    def __init__(self, **kwargs) -> None:
        super().__init__("parerr", **kwargs)
        try:
            self._set_up()
        except BaseException:  # bad config, or Ctrl-C during start-up: close what is open
            self.close()
            self.destroy_node()
            raise

    def _set_up(self) -> None:
        declare_parameters(self)
        self.settings = settings = read_settings(self)
        self.design = settings.design
        # Built (and its compiled kernel loaded) before the first pose arrives.
        self.evaluator = SinglePoseEvaluator(self.design, settings.method, settings.edge_points)
        self._log = None
        self._log_lock = threading.Lock()
        if settings.mcap_path:
            self._open_log(settings.mcap_path)

        self._diagnostics = DiagnosticsState(settings)
        self.pose_stream = PoseStream(self, settings, self.evaluator, self._diagnostics)
        self.pose_error_publisher = self.pose_stream.publisher
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # resolve_service_name is not in every rclpy (Humble); "~/" is the node's own name.
        self.map_service_name = f"{self.get_fully_qualified_name()}/compute_error_map"
        # Reentrant: every request is taken at once and queued for the worker (or refused when
        # too many wait), so none waits unseen in the middleware's queue; the deeper service
        # queue absorbs bursts until the executor takes them.
        services_group = ReentrantCallbackGroup()
        service_qos = QoSProfile(depth=services.SERVICE_QUEUE_DEPTH)
        self.map_service = self.create_service(
            ComputeErrorMap,
            "~/compute_error_map",
            self._on_map_request,
            qos_profile=service_qos,
            callback_group=services_group,
        )
        self.batch_service = self.create_service(
            ComputePoseErrors,
            "~/compute_pose_errors",
            self._on_batch_request,
            qos_profile=service_qos,
            callback_group=services_group,
        )
        # Latched: RViz/Foxglove joining later still get the last map.
        latched = QoSProfile(
            depth=1,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
            reliability=ReliabilityPolicy.RELIABLE,
        )
        self.map_publishers = {
            name: (
                self.create_publisher(Image, f"~/error_map/{name}_image", latched),
                self.create_publisher(Float64MultiArray, f"~/error_map/{name}", latched),
            )
            for name in ("position", "orientation")
        }
        self._worker = ComputeWorker()
        self._map_calls = 0
        self._worker_jobs = 0
        self.create_timer(settings.diagnostics_period, self._publish_diagnostics)
        if self._log is not None:
            pose_class = self.pose_stream.pose_class
            self._log.add_metadata("parerr", self._log_metadata())
            depth = settings.qos_depth
            self._log.add_topic(self.pose_stream.subscription.topic_name, pose_class, depth)
            self._log.add_topic(self.pose_error_publisher.topic_name, PoseError, depth)
            self._log.add_topic(self.diagnostics_publisher.topic_name, DiagnosticArray, 10)
            self.pose_stream.set_log(self._log)
        self.get_logger().info(
            f"{self.design.name} ({self.design.kind_label}), method {settings.method}: "
            f"{settings.pose_type} on {self.pose_stream.subscription.topic_name} -> "
            f"{self.pose_error_publisher.topic_name}"
            + (f", logging to {settings.mcap_path}" if self._log else "")
        )

    def _log_metadata(self) -> dict[str, str]:
        """What ``parerr replay --verify`` needs to recompute the logged poses."""
        from .. import __version__

        robot = self.settings.robot
        source = builtin_robots().get(robot) or robot
        return {
            "robot": robot,
            "design_name": self.design.name,
            "design_yaml": Path(source).read_text(),
            "method": self.settings.method,
            "edge_points": str(self.settings.edge_points),
            "pose_type": self.settings.pose_type,
            "parerr_version": __version__,
        }

    def _open_log(self, path: str) -> None:
        from ..logs import McapLogWriter

        try:
            self._log = McapLogWriter(path)
        except (OSError, ValueError) as error:
            raise ConfigError(f"mcap_path: cannot create {path!r}: {error}") from error

    # ------------------------------------------------------------------ services

    async def _in_worker(self, function, *args):
        """``function(*args)`` computed in the worker, awaited without holding the executor.

        Raises:
            services.WorkerBusyError: too many requests already wait for the worker.
            RuntimeError: the worker process died during the call (a new one is started).
        """
        if self._worker_jobs >= services.MAX_WAITING_JOBS:
            raise services.WorkerBusyError(
                f"{self._worker_jobs} requests already wait for the worker "
                f"(at most {services.MAX_WAITING_JOBS}); try again later"
            )
        self._worker_jobs += 1
        try:
            return await services.await_worker(self.executor, self._worker.submit(function, *args))
        except BrokenProcessPool:
            message = "the worker process died during the computation; a new one is started"
            self.get_logger().error(message)
            raise RuntimeError(message) from None
        finally:
            self._worker_jobs -= 1

    async def _on_batch_request(self, request, response):
        method = request.method or self.settings.method
        problems = services.batch_request_problems(request, self.settings, method)
        if problems:
            response.success, response.message = False, "; ".join(problems)
            return response
        started = time.perf_counter()
        poses = np.column_stack([request.x, request.y, request.phi]).reshape(-1, 3)
        edge_points = self.settings.edge_points
        try:
            errors = await self._in_worker(
                services.batch_in_worker, self.design, poses, method, edge_points
            )
        except Exception as error:  # noqa: BLE001 - a failed batch must not stop the node
            response.success, response.message = False, f"batch refused or failed: {error}"
            self.get_logger().error(response.message)
            return response
        elapsed = time.perf_counter() - started
        stamp = self.get_clock().now().to_msg()
        response.results = conversions.pose_errors_to_messages(errors, stamp, elapsed)
        response.success = True
        response.message = f"{len(poses)} poses in {elapsed:.3f} s"
        return response

    async def _on_map_request(self, request, response):
        self._map_calls += 1
        call_id = self._map_calls
        self._log_call(conversions.map_request_message(request, call_id), call_id)
        try:
            await self._compute_map(request, response)
        except Exception as error:  # noqa: BLE001 - a failed map must not stop the node
            response.success = False
            response.message = f"map refused or failed: {error}"
            self.get_logger().error(response.message)
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=self.settings.map_frame_id)
        self._log_call(conversions.map_message(response, call_id, header), call_id, answer=True)
        return response

    async def _compute_map(self, request, response) -> None:
        method = request.method or self.settings.method
        step = request.resolution or self.settings.map_resolution
        problems = services.map_request_problems(request, self.settings, method, step)
        if problems:
            response.success, response.message = False, "; ".join(problems)
            return
        self.get_logger().info(
            f"computing error map at phi = {request.phi:.6g} rad, step {step} m, {method}"
        )
        edge_points = self.settings.edge_points
        reply = await self._in_worker(
            services.map_in_worker, self.design, request.phi, step, method, edge_points
        )
        conversions.fill_map_response(response, reply.error_map)
        self.get_logger().info(f"error map done: {response.message}")
        stamp = self.get_clock().now().to_msg()
        messages = services.map_messages(reply, stamp, self.settings.map_frame_id)
        for name, (image, raw) in messages.items():
            image_publisher, raw_publisher = self.map_publishers[name]
            image_publisher.publish(image)
            raw_publisher.publish(raw)

    # ------------------------------------------------------------------ diagnostics

    def _publish_diagnostics(self) -> None:
        self._check_log()
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [self._diagnostics.status_message(self.design.name)]
        self.diagnostics_publisher.publish(array)
        with self._log_lock:
            if self._log is not None:  # drops and log problems are in the log too
                self._log.write(self.diagnostics_publisher.topic_name, array)

    # ------------------------------------------------------------------ log

    def _check_log(self) -> None:
        """A log whose writes failed (disk full, I/O error) is stopped and reported, once."""
        with self._log_lock:
            log = self._log
            if log is None:
                return
            self._diagnostics.log_dropped = log.dropped
            if log.error is None:
                return
            self.pose_stream.set_log(None)
            self._log = None
        text = (
            f"MCAP log {self.settings.mcap_path} stopped: {log.error}; poses are still "
            "answered, and what was written before stays readable (parerr log-recover)"
        )
        self.get_logger().error(text)
        self._diagnostics.set_log_problem(text)
        log.close()

    def _log_call(self, message, call_id: int, answer: bool = False) -> None:
        """Log a map request (``ErrorMapRequest``) or its answer (``ErrorMap``)."""
        with self._log_lock:
            if self._log is None:
                return
            if answer:
                self._log.write_response(self.map_service_name, call_id, message)
            else:
                self._log.write_request(self.map_service_name, message, call_id=call_id)

    def close(self) -> None:
        """Finalize the MCAP log and stop the worker (idempotent; also after a start-up that
        stopped half-way)."""
        pose_stream = getattr(self, "pose_stream", None)
        if pose_stream is not None:
            pose_stream.set_log(None)
        lock = getattr(self, "_log_lock", None)
        if lock is not None:
            with lock:
                if self._log is not None:
                    self._log.close()
                    self._log = None
        worker = getattr(self, "_worker", None)
        if worker is not None:
            worker.close()


def interrupted_during_start_up() -> int:
    """:func:`.entry.interrupted_during_start_up`, after shutting rclpy down."""
    status = entry.interrupted_during_start_up()
    rclpy.try_shutdown()
    return status


def main(args: list[str] | None = None) -> int:
    """Console script ``parerr_node`` (also ``ros2 run parerr_ros parerr_node``)."""
    try:
        rclpy.init(args=args)
    except RuntimeError as error:  # rcl's parse of --ros-args / the params file
        print(f"parerr_node: bad arguments or params file: {error}", file=sys.stderr)
        return 2
    try:
        node = AccuracyNode()
    except (ConfigError, ParameterException, InvalidTopicNameException) as error:
        print(f"parerr_node: bad configuration: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return interrupted_during_start_up()
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C during start-up: rclpy's handler shut the context down, so the next rcl call
        # of the constructor failed; the node has closed what it had opened.
        return interrupted_during_start_up()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.close()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

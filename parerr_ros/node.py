"""The parerr ROS 2 node: commanded poses in, local maximum errors out.

Topics and services (names relative to the node, so ``--ros-args -r`` remaps them):

- subscribes ``<pose_topic>`` (default ``commanded_pose``), ``geometry_msgs/PoseStamped`` (yaw
  from the quaternion) or ``geometry_msgs/Pose2D``;
- publishes ``~/pose_error`` (``parerr_msgs/PoseError``): exactly one per commanded pose, with a
  status for poses that are invalid, unreachable or near a singularity;
- serves ``~/compute_error_map`` (``parerr_msgs/ComputeErrorMap``) and ``~/compute_pose_errors``
  (``parerr_msgs/ComputePoseErrors``, a batch of poses);
- publishes ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): OK, WARN above the error
  limits, ERROR for singular/unreachable/invalid poses.

A map takes seconds, a pose tens of microseconds. The map is computed in a worker process, and
its service callback (own callback group) is a coroutine that waits for the worker without
holding the executor, so the pose stream keeps being answered at full rate meanwhile. The node
spins on a single-threaded executor: rclpy's multi-threaded one costs too much per callback
for a 1 kHz stream (bench/node_soak.py, 20 s at 1 kHz: 16457 of 20000 poses lost with it,
none with this).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose2D, PoseStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from parerr_msgs.msg import PoseError
from parerr_msgs.srv import ComputeErrorMap, ComputePoseErrors

from . import conversions
from .accuracy import METHODS, DesignError, RobotDesign, load_design, local_max_errors
from .accuracy.errormap import compute_error_map
from .accuracy.single_pose import SinglePoseEvaluator
from .accuracy.workspace import grid_shape
from .map_worker import start_map_worker

POSE_TYPES = {"PoseStamped": PoseStamped, "Pose2D": Pose2D}

#: A map request with more grid nodes than this is refused (memory and time).
MAX_MAP_NODES = 4_000_000


class ConfigError(ValueError):
    """A parameter value the node cannot start with."""


def _descriptor(text: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=text)


PARAMETERS = {
    "robot": ("paper-3prr", "built-in design name (parerr robots) or path of a design YAML file"),
    "method": ("auto", "error method: corners, edges, auto or exhaustive"),
    "edge_points": (21, "points per input-error box edge, corners included (edges/auto)"),
    "pose_topic": ("commanded_pose", "topic of the commanded platform poses"),
    "pose_type": ("PoseStamped", "message type of pose_topic: PoseStamped or Pose2D"),
    "mcap_path": ("", "MCAP log file to write (empty: no log); must not exist yet"),
    "map_resolution": (0.005, "default grid step of compute_error_map [m]"),
    "qos_depth": (1000, "queue depth of the pose subscription and the pose_error publisher"),
    "position_error_limit": (0.0, "WARN on /diagnostics above this position error [m]; 0 = off"),
    "orientation_error_limit": (
        0.0,
        "WARN on /diagnostics above this orientation error [rad]; 0 = off",
    ),
    "diagnostics_period": (1.0, "period of the /diagnostics summary [s]"),
    "map_frame_id": ("stage", "frame_id of the published error-map images"),
}


class AccuracyNode(Node):
    """Serves local maximum errors for commanded poses of one robot design."""

    def __init__(self, **kwargs) -> None:
        super().__init__("parerr", **kwargs)
        for name, (default, text) in PARAMETERS.items():
            self.declare_parameter(name, default, _descriptor(text))
        self.settings = self._read_settings()
        self.design: RobotDesign = self.settings["design"]
        # Built (and its compiled kernel loaded) before the first pose arrives.
        self.evaluator = SinglePoseEvaluator(
            self.design, self.settings["method"], self.settings["edge_points"]
        )
        self._log = None
        self._log_lock = threading.Lock()
        if self.settings["mcap_path"]:
            self._open_log(self.settings["mcap_path"])

        depth = self.settings["qos_depth"]
        self.pose_error_publisher = self.create_publisher(PoseError, "~/pose_error", depth)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        pose_class = POSE_TYPES[self.settings["pose_type"]]
        self.pose_subscription = self.create_subscription(
            pose_class,
            self.settings["pose_topic"],
            self._on_pose,
            depth,
            callback_group=MutuallyExclusiveCallbackGroup(),
        )
        map_group = MutuallyExclusiveCallbackGroup()
        # resolve_service_name is not in every rclpy (Humble); "~/" is the node's own name.
        resolve = getattr(self, "resolve_service_name", None)
        self.map_service_name = (
            resolve("~/compute_error_map")
            if resolve
            else f"{self.get_fully_qualified_name()}/compute_error_map"
        )
        self.map_service = self.create_service(
            ComputeErrorMap, "~/compute_error_map", self._on_map_request, callback_group=map_group
        )
        self.batch_service = self.create_service(
            ComputePoseErrors,
            "~/compute_pose_errors",
            self._on_batch_request,
            callback_group=MutuallyExclusiveCallbackGroup(),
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
        self._map_worker = start_map_worker()
        self._diagnostics = _DiagnosticsState(self.settings)
        self.create_timer(self.settings["diagnostics_period"], self._publish_diagnostics)
        if self._log is not None:
            self._log.add_metadata("parerr", self._log_metadata())
            self._log.add_topic(self.pose_subscription.topic_name, pose_class, depth)
            self._log.add_topic(self.pose_error_publisher.topic_name, PoseError, depth)
        self.get_logger().info(
            f"{self.design.name} ({self.design.kind_label}), method {self.settings['method']}: "
            f"{self.settings['pose_type']} on {self.pose_subscription.topic_name} -> "
            f"{self.pose_error_publisher.topic_name}"
            + (f", logging to {self.settings['mcap_path']}" if self._log else "")
        )

    # ------------------------------------------------------------------ settings

    def _read_settings(self) -> dict:
        values = {name: self.get_parameter(name).value for name in PARAMETERS}
        problems = []
        for name, (default, _) in PARAMETERS.items():
            expected = float if isinstance(default, float) else type(default)
            value = values[name]
            if expected is float and isinstance(value, int) and not isinstance(value, bool):
                values[name] = value = float(value)
            if not isinstance(value, expected) or isinstance(value, bool):
                problems.append(f"{name}: must be a {expected.__name__} (got {value!r})")
        if problems:
            raise ConfigError("; ".join(problems))
        if values["method"] not in METHODS:
            problems.append(
                f"method: must be one of {', '.join(METHODS)} (got {values['method']!r})"
            )
        if values["edge_points"] < 2:
            problems.append(f"edge_points: must be >= 2 (got {values['edge_points']})")
        if values["pose_type"] not in POSE_TYPES:
            problems.append(
                f"pose_type: must be PoseStamped or Pose2D (got {values['pose_type']!r})"
            )
        if not values["pose_topic"]:
            problems.append("pose_topic: must not be empty")
        if not (math.isfinite(values["map_resolution"]) and values["map_resolution"] > 0):
            problems.append(
                f"map_resolution: must be a positive step in m (got {values['map_resolution']})"
            )
        if values["qos_depth"] < 1:
            problems.append(f"qos_depth: must be >= 1 (got {values['qos_depth']})")
        for name in ("position_error_limit", "orientation_error_limit"):
            if not (math.isfinite(values[name]) and values[name] >= 0):
                problems.append(f"{name}: must be >= 0 (got {values[name]})")
        if not (values["diagnostics_period"] > 0):
            problems.append(
                f"diagnostics_period: must be > 0 s (got {values['diagnostics_period']})"
            )
        try:
            values["design"] = load_design(values["robot"])
        except DesignError as error:
            problems.append(f"robot: {error}")
        if problems:
            raise ConfigError("; ".join(problems))
        return values

    def _log_metadata(self) -> dict[str, str]:
        """What ``parerr replay --verify`` needs to recompute the logged poses."""
        from . import __version__
        from .accuracy.design import builtin_robots

        robot = self.settings["robot"]
        path = builtin_robots().get(robot)
        source = path if path is not None else robot
        return {
            "robot": robot,
            "design_name": self.design.name,
            "design_yaml": Path(source).read_text(),
            "method": self.settings["method"],
            "edge_points": str(self.settings["edge_points"]),
            "pose_type": self.settings["pose_type"],
            "parerr_version": __version__,
        }

    def _open_log(self, path: str) -> None:
        from .mcap_log import McapLogWriter

        try:
            self._log = McapLogWriter(path)
        except (OSError, ValueError) as error:
            raise ConfigError(f"mcap_path: cannot create {path!r}: {error}") from error

    # ------------------------------------------------------------------ poses

    def _on_pose(self, message) -> None:
        received = self.get_clock().now()
        self._write_log(self.pose_subscription.topic_name, message)
        result = self.compute_pose_error(message)
        if isinstance(message, PoseStamped):
            result.header = message.header
        else:
            result.header.stamp = received.to_msg()
        self.pose_error_publisher.publish(result)
        self._write_log(self.pose_error_publisher.topic_name, result)
        self._diagnostics.update(result)

    def compute_pose_error(self, message) -> PoseError:
        """The ``PoseError`` of one commanded pose (header not set)."""
        return conversions.pose_error_from_message(self.evaluator, message)

    def _on_batch_request(self, request, response):
        lengths = {len(request.x), len(request.y), len(request.phi)}
        method = request.method or self.settings["method"]
        if len(lengths) != 1:
            response.success = False
            response.message = f"x, y and phi must have the same length (got {sorted(lengths)})"
            return response
        if method not in METHODS:
            response.success = False
            response.message = (
                f"method must be one of {', '.join(METHODS)} or empty (got {method!r})"
            )
            return response
        poses = list(zip(request.x, request.y, request.phi, strict=True))
        started = time.perf_counter()
        results = []
        if poses:
            errors = local_max_errors(self.design, poses, method, self.settings["edge_points"])
            stamp = self.get_clock().now().to_msg()
            for index in range(len(poses)):
                message = conversions.fill_pose_error(PoseError(), errors, index)
                message.header.stamp = stamp
                results.append(message)
        elapsed = time.perf_counter() - started
        for message in results:
            message.computation_time = elapsed / len(results)
        response.success = True
        response.results = results
        response.message = f"{len(results)} poses in {elapsed:.3f} s"
        return response

    # ------------------------------------------------------------------ maps

    async def _on_map_request(self, request, response):
        call_id = self._log_call(request)
        try:
            await self._compute_map(request, response)
        except Exception as error:  # noqa: BLE001 - a failed map must not stop the node
            response.success = False
            response.message = f"map computation failed: {error}"
            self.get_logger().error(response.message)
        self._log_call(response, call_id)
        return response

    async def _compute_map(self, request, response) -> None:
        method = request.method or self.settings["method"]
        step = request.resolution or self.settings["map_resolution"]
        problems = []
        if method not in METHODS:
            problems.append(f"method must be one of {', '.join(METHODS)} or empty (got {method!r})")
        if not math.isfinite(request.phi):
            problems.append(f"phi must be finite (got {request.phi})")
        if not (math.isfinite(step) and step > 0):
            problems.append(
                f"resolution must be > 0 m or 0 for the default (got {request.resolution})"
            )
        if not problems:
            height, width = grid_shape(self.design.workspace, step)
            if height * width > MAX_MAP_NODES:
                problems.append(
                    f"resolution {step} m gives {height * width} grid nodes, more than "
                    f"{MAX_MAP_NODES}; use a coarser resolution"
                )
        if problems:
            response.success = False
            response.message = "; ".join(problems)
            return
        self.get_logger().info(
            f"computing error map at phi = {math.degrees(request.phi):.4g} deg, "
            f"step {step} m, {method}"
        )
        # The map runs in the worker process while this coroutine is suspended, so the executor
        # thread goes on serving poses. The done callback's scheduling wakes the executor.
        finished = Future(executor=self.executor)
        finished.add_done_callback(lambda _: None)
        self._map_worker.apply_async(
            compute_error_map,
            (self.design, request.phi, step, method, self.settings["edge_points"]),
            callback=finished.set_result,
            error_callback=finished.set_exception,
        )
        error_map = await finished
        conversions.fill_map_response(response, error_map)
        self.get_logger().info(f"error map done: {response.message}")
        self._publish_map(error_map)

    def _publish_map(self, error_map) -> None:
        """Last map as colour images (north up) and raw row-major values, on latched topics."""
        from .plotting import colour_image

        stamp = self.get_clock().now().to_msg()
        grids = {
            "position": (error_map.max_position_error, "viridis", "m"),
            "orientation": (error_map.max_orientation_error, "magma", "rad"),
        }
        for name, (grid, cmap, unit) in grids.items():
            image_publisher, raw_publisher = self.map_publishers[name]
            pixels = colour_image(grid, cmap)
            image = Image(height=pixels.shape[0], width=pixels.shape[1], encoding="rgb8")
            image.header.stamp = stamp
            image.header.frame_id = self.settings["map_frame_id"]
            image.step = 3 * pixels.shape[1]
            image.data = pixels.tobytes()
            image_publisher.publish(image)
            raw = Float64MultiArray()
            raw.layout.dim = [
                MultiArrayDimension(
                    label="rows: y [m] upward", size=grid.shape[0], stride=grid.size
                ),
                MultiArrayDimension(
                    label=f"columns: x [m]; values [{unit}]",
                    size=grid.shape[1],
                    stride=grid.shape[1],
                ),
            ]
            raw.data = conversions.float_array(grid)
            raw_publisher.publish(raw)

    # ------------------------------------------------------------------ diagnostics

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [self._diagnostics.status_message(self.design.name)]
        self.diagnostics_publisher.publish(array)

    # ------------------------------------------------------------------ log

    def _write_log(self, topic: str, message) -> None:
        if self._log is None:
            return
        with self._log_lock:
            if self._log is not None:
                self._log.write(topic, message)

    def _log_call(self, message, call_id: int | None = None) -> int | None:
        """Log a map request (returns its call id) or, given the id, its response."""
        with self._log_lock:
            if self._log is None:
                return None
            if call_id is None:
                return self._log.write_request(self.map_service_name, message)
            self._log.write_response(self.map_service_name, call_id, message)
            return call_id

    def close(self) -> None:
        """Finalize the MCAP log and stop the map worker (idempotent)."""
        with self._log_lock:
            if self._log is not None:
                self._log.close()
                self._log = None
        if self._map_worker is not None:
            # A map still running is abandoned: terminate, not wait.
            self._map_worker.terminate()
            self._map_worker.join()
            self._map_worker = None


LEVEL_NAMES = ("ok", "warn", "error")


class _DiagnosticsState:
    """Worst level seen since the last /diagnostics publication, and running counts.

    Levels are the ints 0 (OK), 1 (WARN), 2 (ERROR) of ``DiagnosticStatus``.
    """

    def __init__(self, settings: dict) -> None:
        self._settings = settings
        self._lock = threading.Lock()
        self.level = 0
        self.message = "no commanded pose yet"
        self.counts = dict.fromkeys(LEVEL_NAMES, 0)
        self.last: PoseError | None = None

    def update(self, result: PoseError) -> None:
        level, text = pose_level(result, self._settings)
        with self._lock:
            self.counts[LEVEL_NAMES[level]] += 1
            if self.last is None or level >= self.level:
                self.level, self.message = level, text
            self.last = result

    def status_message(self, robot: str) -> DiagnosticStatus:
        with self._lock:
            status = DiagnosticStatus(name="parerr: pose accuracy", hardware_id=robot)
            status.level = bytes([self.level])
            status.message = self.message
            values = [KeyValue(key=f"poses {k}", value=str(v)) for k, v in self.counts.items()]
            if self.last is not None:
                values += [
                    KeyValue(
                        key="last max position error [m]",
                        value=f"{self.last.max_position_error:.6g}",
                    ),
                    KeyValue(
                        key="last max orientation error [rad]",
                        value=f"{self.last.max_orientation_error:.6g}",
                    ),
                ]
                # The next period starts from the last pose's level, so a cleared alarm clears.
                self.level, self.message = pose_level(self.last, self._settings)
            status.values = values
            return status


def pose_level(result: PoseError, settings: dict) -> tuple[int, str]:
    """Diagnostic level of one result: 2 not OK, 1 above a limit, 0 otherwise."""
    if result.status != PoseError.STATUS_OK:
        return 2, f"pose ({result.x:.6g}, {result.y:.6g}): {result.status_detail}"
    position_limit = settings["position_error_limit"]
    orientation_limit = settings["orientation_error_limit"]
    if position_limit and result.max_position_error > position_limit:
        return 1, (
            f"max position error {result.max_position_error * 1e6:.3f} µm above "
            f"{position_limit * 1e6:.3f} µm"
        )
    if orientation_limit and result.max_orientation_error > orientation_limit:
        return 1, (
            f"max orientation error {math.degrees(result.max_orientation_error):.5f} deg above "
            f"{math.degrees(orientation_limit):.5f} deg"
        )
    return 0, "within limits"


def main(args: list[str] | None = None) -> int:
    """Console script ``parerr_node`` (also ``ros2 run parerr_ros parerr_node``)."""
    rclpy.init(args=args)
    try:
        node = AccuracyNode()
    except (ConfigError, rclpy.exceptions.ParameterException) as error:
        print(f"parerr_node: bad configuration: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    # One thread: rclpy's MultiThreadedExecutor costs more per callback than a 1 kHz pose
    # stream allows (measured: a third of the poses lost); maps do not need it (see above).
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

"""The parerr ROS 2 node: commanded poses in, local maximum errors out.

Topics and services (names relative to the node, so ``--ros-args -r`` remaps them):

- subscribes ``<pose_topic>`` (default ``commanded_pose``), ``geometry_msgs/PoseStamped`` (yaw
  from the quaternion) or ``geometry_msgs/Pose2D``;
- publishes ``~/pose_error`` (``parerr_msgs/PoseError``): exactly one per commanded pose, with a
  status for poses that are invalid, unreachable or near a singularity;
- serves ``~/compute_error_map`` (``parerr_msgs/ComputeErrorMap``), computed in a worker
  process, and publishes the maps on ``~/error_map/*``;
- has ``~/compute_pose_errors`` (``parerr_msgs/ComputePoseErrors``, a batch of poses) served by
  a process of its own, the node ``<name>_batches`` (:mod:`.batch_server`): a large batch's
  reply then never holds this process;
- serves the action ``~/error_map`` (``parerr_msgs/action/ComputeErrorMap``): maps as goals
  with feedback and cancel, in a worker process of their own (:mod:`.map_action`);
- with ``joint_state_topic`` set, subscribes it (``sensor_msgs/JointState``) and publishes
  ``~/joint_pose_error`` (``parerr_msgs/PoseError``): exactly one per message, the pose from the
  direct kinematics of the ``joint_names`` readings (:mod:`.joint_stream`);
- serves the action ``~/check_path`` (``parerr_msgs/action/CheckPath``): every pose along a
  densified waypoint path, chunks in the services' worker (:mod:`.path_check`);
- the maps (service, action, topics) and the path check are served by the node ``<name>_jobs``,
  in this process but on a DDS participant of its own (:mod:`.job_host`): a large reply then
  never holds back the pose stream's answers;
- publishes ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): OK, WARN above the error
  limits, ERROR for singular/unreachable/invalid poses.

The node only wires its parts together: :class:`.PoseStream` (the hot path),
:class:`.JobHost` (the maps and the path check), :class:`.BatchServer` (the batch
server process), :class:`.LogSession` (the MCAP
log), :class:`.DiagnosticsState` (what ``/diagnostics`` says). Start-up, the executor's spin and
Ctrl-C are :mod:`.entry`'s.

The node spins on a single-threaded executor (:func:`create_executor`): rclpy's multi-threaded
one costs too much per callback for a 1 kHz stream. Service callbacks are coroutines that await
the worker, so they never hold the executor.
"""

from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from parerr_msgs.msg import PoseError

from ..accuracy import SinglePoseEvaluator, builtin_robots
from .batch_server import BatchServer
from .diagnostics import DiagnosticsState
from .job_host import JobHost
from .joint_stream import JointStream
from .log_session import LogSession
from .parameters import NODE_NAME, declare_parameters, read_settings
from .pose_stream import PoseStream


def create_executor(context=None) -> SingleThreadedExecutor:
    """The executor the node runs on (``parerr_node`` and the in-process tests alike)."""
    return SingleThreadedExecutor(context=context)


class AccuracyNode(Node):
    """Serves local maximum errors for commanded poses of one robot design.

    Raises (from the constructor, after closing what it had opened):
        ConfigError: a parameter the node cannot start with (every problem, by name).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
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
        self.log_session = LogSession(settings.mcap_path, settings.mcap_compression)
        self._diagnostics = DiagnosticsState(settings)
        self.pose_stream = PoseStream(self, settings, self.evaluator, self._diagnostics)
        self.pose_error_publisher = self.pose_stream.publisher
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.job_host = JobHost(self, settings, self.log_session)
        self.map_services = self.job_host.services
        self.map_action = self.job_host.action
        self.path_check = self.job_host.path_check
        self.batch_server = BatchServer(self, settings)
        self.joint_stream = None
        if settings.joint_state_topic:
            self.joint_stream = JointStream(
                self,
                settings.joint_state_topic,
                settings.joint_names,
                settings.qos_depth,
                self.evaluator,
                self._diagnostics,
            )
        self.create_timer(settings.diagnostics_period, self._publish_diagnostics)
        depth = settings.qos_depth
        self.log_session.register(
            self._log_metadata(),
            [
                (self.pose_stream.subscription.topic_name, self.pose_stream.pose_class, depth),
                (self.pose_error_publisher.topic_name, PoseError, depth),
                (self.diagnostics_publisher.topic_name, DiagnosticArray, 10),
                *self._joint_log_topics(),
            ],
        )
        self.log_session.attach(self.pose_stream.set_log)
        if self.joint_stream is not None:
            self.log_session.attach(self.joint_stream.set_log)
        self.get_logger().info(
            f"{self.design.name} ({self.design.kind_label}), method {settings.method}: "
            f"{settings.pose_type} on {self.pose_stream.subscription.topic_name} -> "
            f"{self.pose_error_publisher.topic_name}"
            + (f", logging to {settings.mcap_path}" if self.log_session.active else "")
        )
        self.job_host.start()

    def _joint_log_topics(self) -> list[tuple[str, type, int]]:
        """The joint stream's logged channels (none when it is off)."""
        stream = self.joint_stream
        if stream is None:
            return []
        depth = self.settings.qos_depth
        return [
            (stream.subscription.topic_name, JointState, depth),
            (stream.publisher.topic_name, PoseError, depth),
        ]

    def _log_metadata(self) -> dict:
        """What ``parerr replay --verify`` needs to recompute the logged poses (the keywords
        of :meth:`.LogSession.register`)."""
        robot = self.settings.robot
        source = builtin_robots().get(robot) or robot
        return {
            "robot": robot,
            "design_name": self.design.name,
            "design_yaml": Path(source).read_text(),
            "method": self.settings.method,
            "edge_points": self.settings.edge_points,
            "eps": [float(value) for value in self.design.eps],
            "pose_type": self.settings.pose_type,
        }

    def _publish_diagnostics(self) -> None:
        dropped, failure = self.log_session.poll()
        self._diagnostics.log_dropped = dropped
        if failure:  # reported once; the log has stopped, the poses go on
            self.get_logger().error(failure)
            self._diagnostics.set_log_problem(failure)
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [self._diagnostics.status_message(self.design.name)]
        self.diagnostics_publisher.publish(array)
        # Logged too: the drops and the log's own problems are then in the log.
        self.log_session.write(self.diagnostics_publisher.topic_name, array)

    def close(self) -> None:
        """Stop the workers and finalize the MCAP log (idempotent; also after a start-up that
        stopped half-way)."""
        # first: closing a ComputeWorker also stops every other child process of this one
        # (see ComputeWorker.close), and the batch server must stop by itself, so that its
        # own worker's queues are released (else the resource tracker warns at exit)
        batch_server = getattr(self, "batch_server", None)
        if batch_server is not None:
            batch_server.close()
        job_host = getattr(self, "job_host", None)
        if job_host is not None:  # before the log: its reply thread logs the last maps
            job_host.close()
        log = getattr(self, "log_session", None)
        if log is not None:
            failure = log.close()
            if failure:
                self.get_logger().error(failure)

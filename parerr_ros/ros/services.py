"""The node's map service, computed in the worker process.

:class:`MapServices` creates ``~/compute_error_map``, the latched map topics and the
:class:`~.workers.ComputeWorker`, and owns the back-pressure (at most :data:`MAX_WAITING_JOBS`
requests wait for the worker; one more is refused with a message). The service callback is a
coroutine: it checks the request, hands the work to the worker and awaits it without holding the
executor, so the pose stream goes on being answered meanwhile. What is heavy about a reply (the
grids, the map images) is built in the worker (:mod:`.worker_jobs`), as flat arrays the executor
thread only copies; what is large about sending it (the response's conversion and
serialization, the map topics, the logged ``ErrorMap``) runs on a :class:`~.replies.ReplySender`
thread, the response first. Map requests and their answers are logged (:class:`.LogSession`),
the ``~/error_map`` action's too (:meth:`MapServices.check_map` and
:meth:`MapServices.deliver_map` are what the node gives :class:`~.map_action.ErrorMapAction`,
so both refuse, publish and log alike). The path check (:mod:`.path_check`) shares the worker
(:meth:`MapServices.submit`). Pose batches are served by a process of their own
(:mod:`.batch_server`).
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension

from parerr_msgs.srv import ComputeErrorMap

from ..accuracy import resolve_method
from ..accuracy.workspace import grid_shape
from . import conversions
from .log_session import LogSession
from .parameters import NodeSettings
from .replies import ReplySender, send_responses_from
from .worker_jobs import (
    MAX_EXHAUSTIVE_POSES,
    MapReply,
    certify_gap_of,
    certify_gap_problems,
    exhaustive_refusal,
    fill_certificate,
    map_in_worker,
    warm_up,
)
from .workers import ComputeWorker, WorkerCalls

#: A map request with more grid nodes than this is refused (memory and time).
MAX_MAP_NODES = 4_000_000
#: Finest map step accepted [m]; a finer one is refused (the grid would be absurd or empty).
MIN_MAP_RESOLUTION = 1e-5
#: Queue depth of the service: requests wait there only until the executor takes them.
SERVICE_QUEUE_DEPTH = 100
#: Requests that may wait for (or run in) the worker; one more is refused with a message.
MAX_WAITING_JOBS = 32


def map_request_problems(request, settings, method: str, step: float) -> list[str]:
    """Why a map request is refused (empty when it is accepted)."""
    problems = []
    try:
        resolve_method(settings.design, method, settings.edge_points)
    except ValueError as error:
        problems.append(f"method: {error}")
    refusal, _ = conversions.angle_problems("phi", request.phi)
    if refusal:
        problems.append(refusal)
    problems += certify_gap_problems(request)
    if not (math.isfinite(step) and step >= MIN_MAP_RESOLUTION):
        problems.append(
            f"resolution must be >= {MIN_MAP_RESOLUTION} m, or 0 for the default "
            f"(got {request.resolution})"
        )
    else:
        height, width = grid_shape(settings.design.workspace, step)
        if height * width > MAX_MAP_NODES:
            problems.append(
                f"resolution {step} m gives {height * width} grid nodes, more than "
                f"{MAX_MAP_NODES}; use a coarser resolution"
            )
        elif not (height > 1 and width > 1):
            problems.append(f"resolution {step} m is coarser than the workspace")
        elif method == "exhaustive" and height * width > MAX_EXHAUSTIVE_POSES:
            problems.append(exhaustive_refusal(height * width, "grid nodes"))
    return problems


def map_messages(reply: MapReply, stamp, frame_id: str) -> dict[str, tuple]:
    """The latched map topics' messages: name -> (Image, Float64MultiArray, legend Image or
    None when the map has no finite value)."""
    fields = reply.fields
    rows, columns = fields["height"], fields["width"]
    grids = {
        "position": (fields["max_position_error"], "m"),
        "orientation": (fields["max_orientation_error"], "rad"),
    }
    messages = {}

    def image_of(key):
        height, width, pixels = reply.images[key]
        image = Image(
            height=height,
            width=width,
            encoding="rgb8",
            step=3 * width,
            **conversions.ARRAYS_AS_GIVEN,
        )
        image.header.stamp = stamp
        image.header.frame_id = frame_id
        image.data = array.array("B", pixels)
        return image

    for name, (grid, unit) in grids.items():
        image = image_of(name)
        legend = image_of(f"{name}_legend") if f"{name}_legend" in reply.images else None
        raw = Float64MultiArray(**conversions.ARRAYS_AS_GIVEN)
        raw.layout.dim = [
            MultiArrayDimension(label="rows: y [m] upward", size=rows, stride=rows * columns),
            MultiArrayDimension(
                label=f"columns: x [m]; values [{unit}]", size=columns, stride=columns
            ),
        ]
        raw.data = grid  # the response's array.array, row-major (shared, never changed)
        messages[name] = (image, raw, legend)
    return messages


#: The map topics: (message class, name under ``~/error_map/``) per map and kind.
MAP_TOPICS = {
    name: ((Image, f"{name}_image"), (Float64MultiArray, name), (Image, f"{name}_legend"))
    for name in ("position", "orientation")
}


@dataclass(frozen=True)
class MapNames:
    """The full names of the node's long jobs' interfaces: the map ``service``, the map
    ``action``, the map ``topics`` (map name -> (image, grid, legend) topic names) and the
    ``path_check`` action."""

    service: str
    action: str
    topics: dict[str, tuple[str, str, str]]
    path_check: str

    @classmethod
    def resolved_by(cls, node: Node) -> MapNames:
        """The names ``node`` gives them (``~/compute_error_map``, ``~/error_map``,
        ``~/error_map/...``, ``~/check_path``; its remaps apply). An action's name resolves as
        a topic's."""
        return cls(
            service=node.resolve_service_name("~/compute_error_map"),
            action=node.resolve_topic_name("~/error_map"),
            topics={
                name: tuple(node.resolve_topic_name(f"~/error_map/{topic}") for _, topic in kinds)
                for name, kinds in MAP_TOPICS.items()
            },
            path_check=node.resolve_topic_name("~/check_path"),
        )


class MapServices:
    """The map service on ``node`` and the map topics, computed in one worker process, under
    ``names`` (default: ``node``'s own, :meth:`MapNames.resolved_by`).

    Call :meth:`close` to stop the worker (the node's ``close`` does).
    """

    def __init__(
        self, node: Node, settings: NodeSettings, log: LogSession, names: MapNames | None = None
    ) -> None:
        names = names or MapNames.resolved_by(node)
        self._node = node
        self._settings = settings
        self._log = log
        self._logger = node.get_logger()
        self._clock = node.get_clock()
        self.map_service_name = names.service
        # Reentrant: every request is taken at once and queued for the worker (or refused when
        # too many wait), so none waits unseen in the middleware's queue; the deeper service
        # queue absorbs bursts until the executor takes them. The map action and the path
        # check use the group too.
        self.callback_group = group = ReentrantCallbackGroup()
        service_qos = QoSProfile(depth=SERVICE_QUEUE_DEPTH)
        self.map_service = node.create_service(
            ComputeErrorMap,
            names.service,
            self._on_map_request,
            qos_profile=service_qos,
            callback_group=group,
        )
        # Latched: RViz/Foxglove joining later still get the last map.
        latched = QoSProfile(
            depth=1,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
            reliability=ReliabilityPolicy.RELIABLE,
        )
        self.map_publishers = {
            name: tuple(
                node.create_publisher(message_class, topic, latched)
                for (message_class, _), topic in zip(kinds, names.topics[name], strict=True)
            )
            for name, kinds in MAP_TOPICS.items()
        }
        self.map_action_name = names.action
        self._worker = ComputeWorker()
        # The kernels compiled (or loaded) and matplotlib imported now, not by the first call:
        # a first map or batch is then as fast as the next ones.
        self._worker.submit(warm_up, settings.design, settings.edge_points)
        self._in_worker = WorkerCalls(node, self._worker, MAX_WAITING_JOBS)
        self._map_calls = 0
        # Responses, map topics and logged maps leave on this thread, each response before
        # what its map publishes and logs (_after_map_reply).
        self._sender = ReplySender(self._logger.error)
        self._after_reply: dict[int, tuple] = {}  # id(response) -> deliver_map arguments
        send_responses_from(self.map_service, self._sender, then=self._after_map_reply)

    def close(self) -> None:
        """Send the replies still queued, then stop the worker (a computation still running is
        abandoned)."""
        self._sender.close()
        self._worker.close()

    def check_map(self, request) -> tuple[str, float, list[str]]:
        """``(method, step, problems)`` of a map request or goal: its method and grid step with
        the node's defaults filled in, and why it is refused (empty: accepted)."""
        settings = self._settings
        method = request.method or settings.method
        step = request.resolution or settings.map_resolution
        return method, step, map_request_problems(request, settings, method, step)

    def deliver_map(self, goal, result, reply: MapReply | None) -> None:
        """For the ``~/error_map`` action, each goal that ended (``reply`` None when no map was
        computed): its goal and result logged, its map published, on the sender's thread."""
        self._map_calls += 1
        call_id = self._map_calls
        self._sender.submit(self._deliver, self.map_action_name, call_id, goal, result, reply)

    def _after_map_reply(self, response) -> None:
        """On the sender's thread, once a map response is sent: publish and log its map."""
        arguments = self._after_reply.pop(id(response), None)
        if arguments is not None:
            self._deliver(*arguments)

    def _deliver(self, name: str, call_id: int, request, response, reply) -> None:
        """Publish ``reply``'s map topics (if any) and log ``request`` and ``response`` on
        ``name``'s request/response channels (the request only if not logged yet)."""
        if request is not None:
            logged = conversions.map_request_message(request, call_id)
            self._log.write_request(name, call_id, logged)
        header = Header(stamp=self._clock.now().to_msg(), frame_id=self._settings.map_frame_id)
        self._log.write_response(name, call_id, conversions.map_message(response, call_id, header))
        if reply is None:
            return
        messages = map_messages(reply, header.stamp, header.frame_id)
        for key, (image, raw, legend) in messages.items():
            image_publisher, raw_publisher, legend_publisher = self.map_publishers[key]
            image_publisher.publish(image)
            raw_publisher.publish(raw)
            if legend is not None:
                legend_publisher.publish(legend)

    def submit(self, function, *args):
        """``function(*args)`` in this worker process, as a ``concurrent.futures.Future``: for
        the node's other parts that share the worker (the path check's chunks)."""
        return self._worker.submit(function, *args)

    async def _on_map_request(self, request, _response):
        # Our own response, which takes the worker's arrays as they are (ARRAYS_AS_GIVEN).
        response = ComputeErrorMap.Response(**conversions.ARRAYS_AS_GIVEN)
        self._map_calls += 1
        call_id = self._map_calls
        self._log.write_request(
            self.map_service_name, call_id, conversions.map_request_message(request, call_id)
        )
        reply = None
        try:
            reply = await self._compute_map(request, response)
        except Exception as error:  # noqa: BLE001 - a failed map must not stop the node
            response.success = False
            response.message = f"map refused or failed: {error}"
            self._logger.error(response.message)
        if reply is None:
            fill_certificate(response, None)
        # Logged and published once the response has left (send_responses_from's ``then``).
        self._after_reply[id(response)] = (self.map_service_name, call_id, None, response, reply)
        return response

    async def _compute_map(self, request, response) -> MapReply | None:
        """Fill ``response``; the worker's reply, or None when the request is refused."""
        settings = self._settings
        method, step, problems = self.check_map(request)
        if problems:
            response.success, response.message = False, "; ".join(problems)
            return None
        gap = certify_gap_of(request)
        self._logger.info(
            f"computing error map at phi = {request.phi:.6g} rad, step {step} m, {method}"
            + (f", certified to a gap of {gap:g}" if gap is not None else "")
        )
        reply = await self._in_worker(
            map_in_worker, settings.design, request.phi, step, method, settings.edge_points, 0, gap
        )
        reply.fill(response)
        self._logger.info(f"error map done: {response.message}")
        return reply

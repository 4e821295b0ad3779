"""``~/compute_pose_errors`` served by a process of its own, so that no batch stalls the node.

Why a process, measured (a 1,000,000-pose batch, 123 MB of reply, on this project's 2-core
machine): rclpy holds the GIL while it converts a response to its C message and the middleware
serializes it, about 100 ms, and unpickling the worker's columns holds it about as long again.
In the node's process that stops every callback, from whichever thread the reply is sent, and
the pose stream went unanswered for 140-230 ms. So :class:`BatchServer`, in the node, spawns
:func:`serve` ("spawn", as the workers), which runs a node of its own, ``<node>_batches`` in the
node's namespace, serving the batch service under the node's resolved name
(``/parerr/compute_pose_errors`` by default; the node's remaps apply), and computing in a worker
process of its own (:class:`.ComputeWorker`: a worker that dies fails its call, and the next call
works). The node checks the server every :data:`CHECK_PERIOD` and starts a new one when it has
ended; the calls it had in flight get no reply then (the client's timeout), and the node logs it.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import signal
import time

import numpy as np
import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions

from parerr_msgs.srv import ComputePoseErrors

from ..accuracy import resolve_method
from . import critical
from .conversions import ARRAYS_AS_GIVEN
from .parameters import NodeSettings
from .worker_jobs import MAX_EXHAUSTIVE_POSES, batch_in_worker, exhaustive_refusal, warm_up
from .workers import ComputeWorker, WorkerCalls, leave_with_parent, sigint_blocked

#: A batch with more poses than this is refused (the limit ComputePoseErrors.srv states).
MAX_BATCH_POSES = 1_000_000
#: Queue depth of the service: requests wait there only until the server's executor takes them.
SERVICE_QUEUE_DEPTH = 100
#: Requests that may wait for (or run in) the server's worker; one more is refused.
MAX_WAITING_JOBS = 32
#: The batch server's node name: the node's own name with this suffix.
NAME_SUFFIX = "_batches"
#: How often the node checks that its batch server runs [s].
CHECK_PERIOD = 1.0
#: How long ``close`` waits for the server to stop by itself before it is terminated [s].
CLOSE_TIMEOUT = 5.0


def batch_request_problems(request, settings: NodeSettings, method: str) -> list[str]:
    """Why a batch request is refused (empty when it is accepted)."""
    problems = []
    lengths = {len(request.x), len(request.y), len(request.phi)}
    if len(lengths) != 1:
        problems.append(f"x, y and phi must have the same length (got {sorted(lengths)})")
    elif len(request.x) > MAX_BATCH_POSES:
        problems.append(
            f"{len(request.x)} poses in one call, more than {MAX_BATCH_POSES}; split the batch"
        )
    elif method == "exhaustive" and len(request.x) > MAX_EXHAUSTIVE_POSES:
        problems.append(exhaustive_refusal(len(request.x), "poses"))
    try:
        resolve_method(settings.design, method, settings.edge_points)
    except ValueError as error:
        problems.append(f"method: {error}")
    return problems


class BatchServer:
    """The node's side: starts the batch server process, restarts it when it has ended, and
    stops it (:meth:`close`, which the node's ``close`` calls, and at the latest at exit)."""

    def __init__(self, node, settings: NodeSettings) -> None:
        self._logger = node.get_logger()
        self.service_name = node.resolve_service_name("~/compute_pose_errors")
        self._arguments = (
            settings,
            self.service_name,
            f"{node.get_name()}{NAME_SUFFIX}",
            node.get_namespace(),
            node.context.get_domain_id(),
            os.getpid(),
        )
        self._context = multiprocessing.get_context("spawn")
        self._process = None
        self._stop = None  # this side's end of the stop pipe
        self._start()
        # the process is not a daemon (daemons may not have the worker as a child), so
        # multiprocessing joins it at exit: it must be told to stop first
        atexit.register(self.close)
        self._timer = node.create_timer(CHECK_PERIOD, self._check)

    def _start(self) -> None:
        # A pipe, not a multiprocessing Event: no semaphore for an interrupted start-up to
        # leave behind (the resource tracker warns about those at exit), and the server sees
        # its end of file when this process is gone.
        stop_reader, stop_writer = self._context.Pipe(duplex=False)
        process = self._context.Process(
            target=serve, args=(*self._arguments, stop_reader), name="parerr-batches"
        )
        # Ctrl-C reaches the whole process group; the node decides how its children stop
        with critical.section(), sigint_blocked():
            process.start()
        stop_reader.close()
        self._process, self._stop = process, stop_writer

    def _check(self) -> None:
        process = self._process
        if process is not None and not process.is_alive():
            self._logger.error(
                f"the batch server process ended (exit code {process.exitcode}); calls in "
                f"flight to {self.service_name} get no reply; a new one is started"
            )
            self._stop.close()
            self._start()

    def close(self) -> None:
        """Stop the server: it finishes the callback it runs, then ends (idempotent)."""
        process, self._process = self._process, None
        if process is None:
            return
        atexit.unregister(self.close)
        self._timer.cancel()
        self._stop.close()  # the server sees the end of file
        process.join(CLOSE_TIMEOUT)
        if process.is_alive():
            process.terminate()
            process.join(CLOSE_TIMEOUT)
        if process.is_alive():
            process.kill()
            process.join()


class BatchService:
    """The server's side: ``~/compute_pose_errors`` of ``node`` (named ``service_name``),
    computed in a worker process, at most :data:`MAX_WAITING_JOBS` requests waiting."""

    def __init__(self, node, settings: NodeSettings, service_name: str) -> None:
        self._node = node
        self._settings = settings
        self._clock = node.get_clock()
        self._worker = ComputeWorker()
        self._worker.submit(warm_up, settings.design, settings.edge_points)
        self._in_worker = WorkerCalls(node, self._worker, MAX_WAITING_JOBS)
        # Reentrant: every request is taken at once and queued for the worker (or refused when
        # too many wait), so none waits unseen in the middleware's queue.
        self.service = node.create_service(
            ComputePoseErrors,
            service_name,
            self._on_request,
            qos_profile=QoSProfile(depth=SERVICE_QUEUE_DEPTH),
            callback_group=ReentrantCallbackGroup(),
        )

    def close(self) -> None:
        self._worker.close()

    async def _on_request(self, request, _response):
        # Our own response, which takes the worker's columns as they are (ARRAYS_AS_GIVEN).
        response = ComputePoseErrors.Response(**ARRAYS_AS_GIVEN)
        settings = self._settings
        method = request.method or settings.method
        problems = batch_request_problems(request, settings, method)
        if problems:
            response.success, response.message = False, "; ".join(problems)
            return response
        started = time.perf_counter()
        # The request's columns are array.array buffers: one copy into the (N, 3) poses.
        poses = np.column_stack(
            [np.frombuffer(request.x), np.frombuffer(request.y), np.frombuffer(request.phi)]
        ).reshape(-1, 3)
        try:
            columns = await self._in_worker(
                batch_in_worker, settings.design, poses, method, settings.edge_points
            )
        except Exception as error:  # noqa: BLE001 - a failed batch must not stop the server
            response.success, response.message = False, f"batch refused or failed: {error}"
            self._node.get_logger().error(response.message)
            return response
        return columns.fill(response, self._clock.now().to_msg(), time.perf_counter() - started)


def serve(
    settings: NodeSettings,
    service_name: str,
    node_name: str,
    namespace: str,
    domain_id: int,
    parent_pid: int,
    stop,
) -> None:
    """The batch server process: a node serving ``service_name`` until ``stop`` (a pipe's
    reading end) has data or its end of file (the node closed it, or is gone)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the node stops it, through ``stop``
    leave_with_parent(parent_pid)
    if stop.poll():  # the node stopped during this process's start (its imports take seconds)
        return
    context = rclpy.Context()
    no_handlers = SignalHandlerOptions.NO
    rclpy.init(args=[], context=context, domain_id=domain_id, signal_handler_options=no_handlers)
    node = rclpy.create_node(
        node_name, namespace=namespace, context=context, start_parameter_services=False
    )
    service = BatchService(node, settings, service_name)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        while not stop.poll() and context.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        service.close()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)

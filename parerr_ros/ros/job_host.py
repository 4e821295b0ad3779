"""The node's long jobs (maps and path checks) on a DDS participant of their own.

Why, measured (``bench/service_gaps.py``, Fast DDS, this project's 2-core machine): with the
maps on the node itself, the pose stream went unanswered for 1.9-2.9 s in about one bench
invocation of three, just after a ``~/error_map`` goal's 16 MB result was sent. The node kept
answering all along (its executor took every pose and published every answer, py-spy); its
answers reached the stream seconds late, all at once: the middleware held the small messages
of the node's participant behind the large one. The batch server's 123 MB replies, from another
process and so another participant, never did that. So the jobs whose replies are large (the
map service, the map action, the map topics and the path check, whose result holds a column
per sample) get a participant of their own: a node ``<name>_jobs`` in the node's namespace, in
an rclpy context of its own (one participant per context), spun on a thread of its own. It
stays in the node's process, so it shares the node's MCAP log (:class:`.LogSession`) and needs
no process to start, watch and stop; the interfaces keep the names the node resolves for them
(``/parerr/compute_error_map``, ``/parerr/error_map``, ``/parerr/error_map/*``,
``/parerr/check_path``; the node's remaps apply).
"""

from __future__ import annotations

import threading

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .log_session import LogSession
from .map_action import ErrorMapAction
from .parameters import NodeSettings
from .path_check import PathCheckServer
from .services import MapNames, MapServices

#: The job host's node name: the node's own name with this suffix.
NAME_SUFFIX = "_jobs"
#: How long :meth:`JobHost.close` waits for the host's thread to end (it ends once the callback
#: it runs returns) [s].
CLOSE_TIMEOUT = 5.0


class JobHost:
    """The long jobs of ``node`` (:class:`.MapServices`, :class:`.ErrorMapAction`,
    :class:`.PathCheckServer`, the path checks in the map service's worker), served from a
    context, a node and an executor thread of their own. Call :meth:`close` to stop them (the
    node's ``close`` does)."""

    def __init__(self, node: Node, settings: NodeSettings, log: LogSession) -> None:
        names = MapNames.resolved_by(node)
        self.context = rclpy.Context()
        # No signal handlers: Ctrl-C is the node's to handle, and the node closes this host.
        rclpy.init(
            args=[],
            context=self.context,
            domain_id=node.context.get_domain_id(),
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self.node = None
        self.services = None
        self.action = None
        self.path_check = None
        self._executor = None
        self._thread = None
        try:
            self.node = rclpy.create_node(
                f"{node.get_name()}{NAME_SUFFIX}",
                namespace=node.get_namespace(),
                context=self.context,
                start_parameter_services=False,
            )
            self.services = services = MapServices(self.node, settings, log, names)
            self.action = ErrorMapAction(
                self.node,
                settings,
                services.check_map,
                services.deliver_map,
                services.callback_group,
                name=names.action,
            )
            self.path_check = PathCheckServer(
                self.node,
                settings.design,
                settings.method,
                settings.edge_points,
                settings.position_error_limit,
                settings.orientation_error_limit,
                services.submit,
                name=names.path_check,
            )
            self._executor = SingleThreadedExecutor(context=self.context)
            self._executor.add_node(self.node)
            self._stopping = threading.Event()
            self._wake = self.node.create_guard_condition(lambda: None)
        except BaseException:
            self.close()
            raise

    def start(self) -> None:
        """Start serving (the node calls it last in its set-up: no job is taken before the
        node is set up, so a Ctrl-C while a job runs is never one during start-up)."""
        self._thread = threading.Thread(target=self._spin, name="job-host", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        # Not executor.spin() stopped by executor.shutdown() from the closing thread: rclpy's
        # shutdown destroys the executor's guard condition at once, even while another thread
        # waits on it (a segfault at Ctrl-C, seen once in the test suite). The loop stops on
        # _stopping, woken by _wake; the executor is shut down after it, on the closing thread.
        # rclpy's SIGINT handler shuts every context down, this one too: the loop then ends
        # quietly (the node closes this host).
        try:
            while not self._stopping.is_set() and self.context.ok():
                self._executor.spin_once()
        except Exception:  # noqa: BLE001 - the context's shutdown surfaces as several kinds
            if self.context.ok():
                raise

    def close(self) -> None:
        """Stop the executor's thread, then the path checks, the map action and the map
        services (their workers; the replies still queued are sent first), then the executor,
        the node and the context (idempotent). As on the node's own executor, which has stopped
        when the node closes: no callback runs while the parts close."""
        if self._thread is not None:
            self._stopping.set()
            self._wake.trigger()
            self._thread.join(CLOSE_TIMEOUT)
            if self._thread.is_alive():  # a callback still runs: leave the rest to the exit
                return
            self._thread = None
        if self.path_check is not None:  # before the worker its goals use
            self.path_check.close()
            self.path_check = None
        if self.action is not None:
            self.action.close()
            self.action = None
        if self.services is not None:
            self.services.close()
            self.services = None
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=CLOSE_TIMEOUT)
            self._executor = None
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        rclpy.try_shutdown(context=self.context)

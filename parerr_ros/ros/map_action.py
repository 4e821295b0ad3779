"""The node's ``~/error_map`` action: error maps as long, preemptable goals with feedback.

Goals run one at a time, in the order they were accepted (FIFO); the others wait, and their
feedback says so (``queued``, ``goals_ahead``). Only the goal that runs is announced as
"computing error map". Maps run in a worker process of their own (a
:class:`~.workers.ComputeWorker` with a job channel), so neither the pose stream nor the
services wait for them, and the running map reports its progress through that channel.

Cancel: the worker checks between chunks of about ``worker_jobs.CHUNK_SECONDS`` and stops;
should it not have stopped within :data:`CANCEL_GRACE` (a chunk far slower than measured), its
process is killed and replaced. Either way the goal ends as canceled and the next goal starts.

Feedback is published at :data:`FEEDBACK_PERIOD` by a node timer, for the running goal (from
the worker's latest report) and for every queued goal; the worker's reports only update the
figures, so a slow chunk never makes the feedback stop.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node

from parerr_msgs.action import ComputeErrorMap

from .conversions import ARRAYS_AS_GIVEN
from .worker_jobs import (
    MapCanceledError,
    MapProgress,
    certify_gap_of,
    fill_certificate,
    map_in_worker,
    warm_up,
)
from .workers import BrokenProcessPool, ComputeWorker

#: Period of the feedback of every goal [s] (the issue asks for >= 2 Hz).
FEEDBACK_PERIOD = 0.2
#: How long a cancel may wait for the worker to stop on its own before it is killed [s].
CANCEL_GRACE = 0.15
#: Goals that may wait; one more is rejected (the client sees the rejection).
MAX_QUEUED_GOALS = 32


class ErrorMapAction:
    """Serves ``~/error_map`` (``parerr_msgs/action/ComputeErrorMap``) for ``node``.

    Args:
        node: the node; its executor runs the goals' coroutines.
        settings: the node's :class:`~.parameters.NodeSettings`.
        check: ``check(goal) -> (method, step, problems)``: the goal's method and step with the
            node's defaults filled in, and why it is refused (empty: accepted); the service's
            own check, so both refuse the same requests with the same words.
        deliver: ``deliver(goal, result, reply)`` after each goal that ended, whatever its
            outcome (``reply``: the worker's :class:`~.worker_jobs.MapReply`, None when no map
            was computed): publishing and logging, which must not hold the executor.
        callback_group: for the action server and the feedback timer.
        worker: the worker the maps run in (default: one of its own).
        name: the action's name (default ``~/error_map``, relative to ``node``).
    """

    def __init__(
        self,
        node: Node,
        settings,
        check: Callable,
        deliver: Callable,
        callback_group=None,
        worker: ComputeWorker | None = None,
        name: str = "~/error_map",
    ) -> None:
        self._node = node
        self._settings = settings
        self._check = check
        self._deliver = deliver
        self._worker = worker or ComputeWorker(job_channel=True)
        self._warm_up()
        self._waiting: collections.deque = collections.deque()
        self._running = None  # the goal handle that runs, or None
        self._running_job = 0
        self._running_started = 0.0
        self._progress: MapProgress | None = None
        self._jobs = 0
        self._lock = threading.Lock()  # the watchdog thread reads _running_job
        self.server = ActionServer(
            node,
            ComputeErrorMap,
            name,
            self._execute,
            goal_callback=self._on_goal,
            handle_accepted_callback=self._on_accepted,
            cancel_callback=self._on_cancel,
            callback_group=callback_group,
        )
        self._timer = node.create_timer(
            FEEDBACK_PERIOD, self._publish_feedback, callback_group=callback_group
        )

    # ------------------------------------------------------------------ goal life cycle

    def _on_goal(self, goal) -> GoalResponse:
        if len(self._waiting) >= MAX_QUEUED_GOALS:
            self._node.get_logger().warning(
                f"error map goal rejected: {MAX_QUEUED_GOALS} goals already wait"
            )
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_accepted(self, goal_handle) -> None:
        # A goal that will be refused is answered at once instead of waiting its turn.
        if self._check(goal_handle.request)[2]:
            goal_handle.execute()
            return
        self._waiting.append(goal_handle)
        self._publish_queued()
        self._start_next()

    def _start_next(self) -> None:
        if self._running is None and self._waiting:
            self._running = self._waiting.popleft()
            self._progress = None
            self._running.execute()

    def _on_cancel(self, goal_handle) -> CancelResponse:
        if goal_handle in self._waiting:  # never started: it ends as canceled at once
            self._waiting.remove(goal_handle)
            goal_handle.execute()
        elif goal_handle is self._running:
            with self._lock:
                job = self._running_job
            if job:
                self._worker.cancel(job)
                watchdog = threading.Timer(CANCEL_GRACE, self._stop_if_still_running, (job,))
                watchdog.daemon = True
                watchdog.start()
        return CancelResponse.ACCEPT

    def _warm_up(self) -> None:
        self._worker.submit(warm_up, self._settings.design, self._settings.edge_points)

    def _stop_if_still_running(self, job: int) -> None:
        with self._lock:
            still = self._running_job == job
        if still:
            self._node.get_logger().warning(
                f"error map job {job} did not stop within {CANCEL_GRACE} s of its cancel; "
                "its worker process is replaced"
            )
            self._worker.replace()
            self._warm_up()

    async def _execute(self, goal_handle):
        goal = goal_handle.request
        result = ComputeErrorMap.Result(**ARRAYS_AS_GIVEN)
        fill_certificate(result, None)
        reply = None
        try:
            method, step, problems = self._check(goal)
            if problems:
                result.success, result.message = False, "; ".join(problems)
                goal_handle.abort()
                return result
            if goal_handle.is_cancel_requested:
                result.success, result.message = False, "canceled before it started"
                goal_handle.canceled()
                return result
            reply = await self._compute(goal_handle, goal, method, step, result)
            return result
        finally:
            self._deliver(goal, result, reply)
            if goal_handle is self._running:
                self._running = None
                self._start_next()
                self._publish_queued()

    async def _compute(self, goal_handle, goal, method: str, step: float, result):
        """Fill ``result`` and end the goal; the worker's reply, None when it gave none."""
        from .workers import await_worker

        gap = certify_gap_of(goal)
        self._node.get_logger().info(
            f"computing error map at phi = {goal.phi:.6g} rad, step {step} m, {method}"
            + (f", certified to a gap of {gap:g}" if gap is not None else "")
        )
        self._jobs += 1
        job = self._jobs
        with self._lock:
            self._running_job = job
        self._running_started = time.monotonic()
        design, edge_points = self._settings.design, self._settings.edge_points
        try:
            future = self._worker.submit(
                map_in_worker, design, goal.phi, step, method, edge_points, job, gap
            )
            reply = await await_worker(self._node.executor, future)
        except (MapCanceledError, BrokenProcessPool) as error:
            if goal_handle.is_cancel_requested:
                result.success, result.message = False, "canceled"
                self._node.get_logger().info(f"error map canceled (job {job})")
                goal_handle.canceled()
                return None
            result.success = False
            result.message = f"map failed: the worker process died ({type(error).__name__})"
            self._node.get_logger().error(result.message)
            goal_handle.abort()
            return None
        except Exception as error:  # noqa: BLE001 - a failed map must not stop the node
            result.success, result.message = False, f"map refused or failed: {error}"
            self._node.get_logger().error(result.message)
            goal_handle.abort()
            return None
        finally:
            with self._lock:
                self._running_job = 0
        reply.fill(result)
        self._node.get_logger().info(f"error map done: {result.message}")
        goal_handle.succeed()
        return reply

    # ------------------------------------------------------------------ feedback

    def _publish_feedback(self) -> None:
        for job, report in self._worker.progress_reports():
            if job == self._running_job:
                self._progress = report
        running = self._running
        if running is not None and running.is_active:
            running.publish_feedback(self._running_feedback())
        self._publish_queued()

    def _running_feedback(self) -> ComputeErrorMap.Feedback:
        feedback = ComputeErrorMap.Feedback(queued=False, goals_ahead=0)
        report = self._progress
        if report is None:  # started, no chunk done yet
            feedback.worst_position_error = feedback.worst_orientation_error = math.nan
            feedback.seconds_left = math.nan
            feedback.seconds_elapsed = time.monotonic() - self._running_started
            return feedback
        feedback.poses_done, feedback.n_poses = report.poses_done, report.n_poses
        feedback.fraction_done = report.poses_done / report.n_poses if report.n_poses else 1.0
        feedback.worst_position_error = report.worst_position_error
        feedback.worst_orientation_error = report.worst_orientation_error
        feedback.seconds_left = report.seconds_left
        feedback.seconds_elapsed = report.seconds_elapsed
        return feedback

    def _publish_queued(self) -> None:
        ahead = 0 if self._running is None else 1
        for goal_handle in list(self._waiting):
            feedback = ComputeErrorMap.Feedback(queued=True, goals_ahead=ahead)
            feedback.worst_position_error = feedback.worst_orientation_error = math.nan
            feedback.seconds_left = math.nan
            goal_handle.publish_feedback(feedback)
            ahead += 1

    def close(self) -> None:
        """Stop the map worker (a map still running is abandoned)."""
        self._worker.close()

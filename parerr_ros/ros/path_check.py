"""The ``~/check_path`` action: a whole motion checked sample by sample, with progress and cancel.

A goal (``parerr_msgs/action/CheckPath``) gives waypoints as columns and the two largest steps;
the path is densified (:func:`~parerr_ros.accuracy.trajectory.densify_path`) and the local
maximum errors are computed at every sample, in chunks of about 0.2 s in the node's worker
process, so the pose stream goes on being answered and the goal can be canceled between two
chunks. The result holds the per-sample columns, the worst errors and where they occur, and
the first sample over the node's ``position_error_limit`` / ``orientation_error_limit`` (the
limits of its diagnostics; 0 = off).

Each goal runs on a thread of its own (densify, submit a chunk, wait for it, publish feedback,
fill the result), so the executor thread only starts the goal and sends its result. Feedback
(``fraction_done``) comes after every chunk and at least every :data:`FEEDBACK_PERIOD_S` while
a chunk waits (behind a map, say). Cancel requests are accepted: the goal ends, canceled,
within one chunk (the chunk in flight finishes in the worker and is dropped). A refused goal
(bad waypoints or steps, too many samples, an unknown method, too many goals at once) is
accepted and then aborted with ``success`` false and the reason in ``message``: a rejected goal
could not say why.
"""

from __future__ import annotations

import array
import concurrent.futures
import threading
import time
from collections.abc import Callable

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node

from parerr_msgs.action import CheckPath

from ..accuracy import RobotDesign, resolve_method
from ..accuracy.trajectory import (
    MAX_PATH_SAMPLES,
    ChunkSizer,
    PathError,
    PathErrors,
    chunk_errors,
    densify_path,
    summarize_path,
    waypoints_from_columns,
)
from ..accuracy.units import degrees_text, micrometres_text
from .conversions import ARRAYS_AS_GIVEN, float_array
from .workers import BrokenProcessPool, await_worker

#: Longest wait between two feedback messages while a chunk is computed or waits [s].
FEEDBACK_PERIOD_S = 0.25
#: Time one chunk should take in the worker [s]: feedback at several Hz, cancel within it.
CHUNK_TARGET_S = 0.2
#: Path checks running at once; one more goal is aborted with a message.
MAX_ACTIVE_GOALS = 4

Submit = Callable[..., concurrent.futures.Future]


class _CanceledError(Exception):
    pass


class PathCheckServer:
    """The node's ``~/check_path`` action server.

    Args:
        node: the node. design, method, edge_points: the node's design and default method.
        position_error_limit [m], orientation_error_limit [rad]: the node's limits (0 = off).
        submit: ``submit(function, *args)`` runs ``function(*args)`` in the worker process and
            returns a ``concurrent.futures.Future`` (:meth:`.workers.ComputeWorker.submit`).
        name: the action's name (default ``~/check_path``, relative to ``node``).
    """

    def __init__(
        self,
        node: Node,
        design: RobotDesign,
        method: str,
        edge_points: int,
        position_error_limit: float,
        orientation_error_limit: float,
        submit: Submit,
        name: str = "~/check_path",
    ) -> None:
        self._node = node
        self._design = design
        self._method = method
        self._edge_points = edge_points
        self._limits = (position_error_limit, orientation_error_limit)
        self._submit = submit
        self._logger = node.get_logger()
        self._lock = threading.Lock()
        self._active = 0
        self._closing = threading.Event()
        self.action_name = node.resolve_topic_name(name)  # an action resolves as a topic
        self.server = ActionServer(
            node,
            CheckPath,
            name,
            execute_callback=self._execute,
            goal_callback=lambda _goal: GoalResponse.ACCEPT,
            cancel_callback=lambda _goal_handle: CancelResponse.ACCEPT,
            callback_group=ReentrantCallbackGroup(),
        )

    def close(self) -> None:
        """Stop the running checks (each ends canceled at its next chunk) and the server."""
        if self._closing.is_set():
            return  # closed already (the node's close is idempotent)
        self._closing.set()
        self.server.destroy()

    async def _execute(self, goal_handle) -> CheckPath.Result:
        finished: concurrent.futures.Future = concurrent.futures.Future()
        thread = threading.Thread(
            target=self._run, args=(goal_handle, finished), name="check-path", daemon=True
        )
        thread.start()
        outcome, result = await await_worker(self._node.executor, finished)
        if outcome == "succeeded":
            goal_handle.succeed()
        elif outcome == "canceled" and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            goal_handle.abort()  # refused, failed, or stopped by the node's shutdown
            self._logger.warning(f"check_path: {result.message}")
        return result

    def _run(self, goal_handle, finished: concurrent.futures.Future) -> None:
        """The goal, on its own thread: (outcome, result) into ``finished``, never an error."""
        with self._lock:
            busy = self._active >= MAX_ACTIVE_GOALS
            if not busy:
                self._active += 1
        if busy:
            text = f"{MAX_ACTIVE_GOALS} path checks already run; try again later"
            finished.set_result(("aborted", _failure(text)))
            return
        started = time.perf_counter()
        try:
            outcome, result = self._check(goal_handle, started)
        except _CanceledError as canceled:
            outcome, result = "canceled", _failure(str(canceled))
        except BrokenProcessPool:
            text = "the worker process died during the path check; a new one is started"
            outcome, result = "aborted", _failure(text)
        except Exception as error:  # noqa: BLE001 - a failed check must not stop the node
            outcome, result = "aborted", _failure(f"path check failed: {error}")
        finally:
            with self._lock:
                self._active -= 1
        result.computation_time = time.perf_counter() - started
        finished.set_result((outcome, result))

    def _check(self, goal_handle, started: float) -> tuple[str, CheckPath.Result]:
        goal = goal_handle.request
        try:
            method, edge_points = resolve_method(
                self._design, goal.method or self._method, self._edge_points
            )
            waypoints = waypoints_from_columns(goal.x, goal.y, goal.phi)
            path = densify_path(
                waypoints, goal.max_step_position, goal.max_step_orientation, MAX_PATH_SAMPLES
            )
        except (PathError, ValueError) as error:
            return "aborted", _failure(f"path refused: {error}")
        total = len(path)
        errors = PathErrors.allocate(total, method)
        sizer = ChunkSizer(target_s=CHUNK_TARGET_S)
        done = 0
        self._feedback(goal_handle, done, total)
        while done < total:
            self._stop_if_asked(goal_handle, done, total)
            size = min(sizer.size, total - done)
            chunk_started = time.perf_counter()
            future = self._submit(
                chunk_errors, self._design, path.samples[done : done + size], method, edge_points
            )
            while True:
                try:
                    chunk = future.result(timeout=FEEDBACK_PERIOD_S)
                    break
                except concurrent.futures.TimeoutError:
                    self._feedback(goal_handle, done, total)
                    if self._stop_asked(goal_handle):
                        future.cancel()
                        self._stop_if_asked(goal_handle, done, total)
            errors.fill(done, chunk)
            sizer.update(size, time.perf_counter() - chunk_started)
            done += size
            self._feedback(goal_handle, done, total)
        return "succeeded", self._result(path, errors, method, time.perf_counter() - started)

    def _stop_asked(self, goal_handle) -> bool:
        return goal_handle.is_cancel_requested or self._closing.is_set()

    def _stop_if_asked(self, goal_handle, done: int, total: int) -> None:
        if self._stop_asked(goal_handle):
            why = "canceled" if goal_handle.is_cancel_requested else "stopped (node shutting down)"
            raise _CanceledError(f"{why} after {done} of {total} samples")

    @staticmethod
    def _feedback(goal_handle, done: int, total: int) -> None:
        feedback = CheckPath.Feedback(samples_done=done, n_samples=total)
        feedback.fraction_done = done / total if total else 0.0
        goal_handle.publish_feedback(feedback)

    def _result(self, path, errors: PathErrors, method: str, seconds: float) -> CheckPath.Result:
        position_limit, orientation_limit = self._limits
        summary = summarize_path(errors, position_limit, orientation_limit)
        result = CheckPath.Result(
            success=True, method=method, n_samples=len(path), **ARRAYS_AS_GIVEN
        )
        result.waypoint_samples = array.array("I", path.waypoint_samples.astype(np.uint32))
        result.x, result.y, result.phi = (float_array(path.samples[:, k]) for k in range(3))
        result.max_position_error = float_array(errors.max_position_error)
        result.max_orientation_error = float_array(errors.max_orientation_error)
        result.status = array.array("B", errors.status.astype(np.uint8).tobytes())
        samples = sorted(errors.details)
        result.detail_samples = array.array("I", samples)
        result.details = [errors.details[index] for index in samples]
        result.n_ok = summary.n_ok
        result.worst_position_error = summary.worst_position_error
        result.worst_position_sample = summary.worst_position_sample
        result.worst_orientation_error = summary.worst_orientation_error
        result.worst_orientation_sample = summary.worst_orientation_sample
        result.position_error_limit = position_limit
        result.orientation_error_limit = orientation_limit
        result.first_over_limit_sample = summary.first_over_limit_sample
        result.first_not_ok_sample = summary.first_not_ok_sample
        result.message = path_summary_text(len(path), len(path.waypoint_samples), summary, seconds)
        return result


def path_summary_text(samples: int, waypoints: int, summary, seconds: float) -> str:
    """One line on a checked path, errors in µm and degrees (labelled)."""
    parts = [f"{samples} samples ({waypoints} waypoints), {summary.n_ok} ok"]
    if summary.worst_position_sample >= 0:
        parts.append(
            f"worst position error {micrometres_text(summary.worst_position_error)} at sample "
            f"{summary.worst_position_sample}, worst orientation error "
            f"{degrees_text(summary.worst_orientation_error)} at sample "
            f"{summary.worst_orientation_sample}"
        )
    if summary.first_not_ok_sample >= 0:
        parts.append(f"first sample not OK: {summary.first_not_ok_sample}")
    if summary.first_over_limit_sample >= 0:
        parts.append(f"first sample over the limits: {summary.first_over_limit_sample}")
    return "; ".join(parts) + f"; {seconds:.2f} s"


def _failure(message: str) -> CheckPath.Result:
    return CheckPath.Result(success=False, message=message)

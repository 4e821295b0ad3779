"""The process that computes maps and pose batches for the node, away from its executor thread.

A map takes seconds and a large batch as long; the pose stream must not wait for either. The
work runs in one spawned process ("spawn": no fork of a process that runs DDS threads) behind a
:class:`concurrent.futures.ProcessPoolExecutor`, which, unlike ``multiprocessing.Pool``, notices
a worker that died: the call in flight fails with ``BrokenProcessPool`` instead of hanging, and
:class:`ComputeWorker` starts a fresh process for the next call.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from queue import Empty

from . import critical

__all__ = [
    "BrokenProcessPool",
    "ComputeWorker",
    "WorkerBusyError",
    "WorkerCalls",
    "await_worker",
    "cancel_requested",
    "leave_with_parent",
    "report_progress",
    "sigint_blocked",
]

#: How often the worker checks that the node is still alive [s].
PARENT_CHECK_PERIOD = 0.5

# Worker-side ends of the job channel (set by the initializer in the worker process; None in
# the node and in a worker made without a channel).
_progress_queue = None
_cancel_job = None


def _init_worker(parent_pid: int, progress_queue=None, cancel_job=None) -> None:
    """Worker initializer: leave when the node is gone (SIGKILL gives it no chance to stop us),
    and keep the job channel, if any."""
    global _progress_queue, _cancel_job
    _progress_queue, _cancel_job = progress_queue, cancel_job
    leave_with_parent(parent_pid)


def leave_with_parent(parent_pid: int) -> None:
    """In a child process: exit at once when ``parent_pid`` is no longer its parent (the node
    was killed; SIGKILL gives it no chance to stop its children)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_CHECK_PERIOD)
        os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def report_progress(job_id: int, report) -> None:
    """Worker side: send ``(job_id, report)`` to the node (nothing without a job channel)."""
    if _progress_queue is not None:
        _progress_queue.put((job_id, report))


def cancel_requested(job_id: int) -> bool:
    """Worker side: whether the node asked to cancel job ``job_id`` (see
    :meth:`ComputeWorker.cancel`)."""
    return _cancel_job is not None and _cancel_job.value == job_id


@contextlib.contextmanager
def sigint_blocked():
    """SIGINT blocked in this thread for the block (the worker is spawned from it).

    The child inherits the blocked mask through fork and exec, so a Ctrl-C at the terminal,
    which reaches the whole process group, never interrupts the worker; the node itself loses
    nothing: a SIGINT that arrives meanwhile is delivered to another thread, or stays pending
    here until the mask is restored. (Ignoring SIGINT process-wide instead, as before, threw
    away a Ctrl-C that came during the spawn, and the node ran on.)
    """
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class ComputeWorker:
    """One worker process; :meth:`submit` restarts it when it has died.

    ``job_channel=True`` gives the worker a way to talk back during a job: the job reports
    with :func:`report_progress` (the node reads :meth:`progress_reports`), and checks
    :func:`cancel_requested` for the job number the node passed to :meth:`cancel`.
    """

    def __init__(self, *, job_channel: bool = False) -> None:
        self._lock = threading.Lock()
        self._executor: ProcessPoolExecutor | None = None
        self._context = multiprocessing.get_context("spawn")
        self._job_channel = job_channel
        self._progress_queue = None
        self._cancel_job = None
        self._start()

    def _start(self) -> None:
        """A new executor and its process, spawned now (not by the first map).

        Ctrl-C in a terminal reaches the whole process group; the node, not its worker, decides
        how to stop. A spawned worker spends a second or more importing before any of our code
        runs in it, so it must never see SIGINT: it is spawned with SIGINT ignored, inherits
        that disposition through exec (a blocked mask would not do: multiprocessing clears it),
        and Python then installs no KeyboardInterrupt handler in it. The node ignores SIGINT
        only for the spawn itself (max_workers=1: later submits spawn nothing), so a Ctrl-C is
        never lost while maps are submitted.
        """
        if self._job_channel:
            # New ones for each process: a queue whose writer was killed may be corrupt.
            self._progress_queue = self._context.Queue()
            self._cancel_job = self._context.Value("q", 0, lock=False)
        self._executor = ProcessPoolExecutor(
            max_workers=1,
            mp_context=self._context,
            initializer=_init_worker,
            initargs=(os.getpid(), self._progress_queue, self._cancel_job),
        )
        with critical.section(), sigint_blocked():
            self._executor.submit(int)  # spawns the process

    def submit(self, function: Callable, *args) -> Future:
        """Run ``function(*args)`` in the worker; a dead worker is replaced first.

        A worker that dies during a call fails that call's future with ``BrokenProcessPool``;
        the next ``submit`` starts a new process.
        """
        with self._lock:
            if self._executor is None:
                raise RuntimeError("the compute worker is closed")
            try:
                return self._executor.submit(function, *args)
            except BrokenProcessPool:
                self._executor.shutdown(wait=False, cancel_futures=True)
                self._start()
                return self._executor.submit(function, *args)

    def cancel(self, job_id: int) -> None:
        """Ask the worker to stop job ``job_id`` at its next check (a job channel is needed)."""
        with self._lock:
            if self._cancel_job is not None:
                self._cancel_job.value = job_id

    def progress_reports(self) -> list:
        """The ``(job_id, report)`` pairs the worker sent since the last call (never blocks)."""
        with self._lock:
            queue = self._progress_queue
        reports = []
        while queue is not None:
            try:
                reports.append(queue.get_nowait())
            except (Empty, OSError, EOFError, ValueError):  # empty, or a replaced worker's
                break
        return reports

    def replace(self) -> None:
        """Kill the worker process now and start a new one: what runs or waits in the old one
        fails with ``BrokenProcessPool``. For a job that does not stop when asked."""
        with self._lock:
            if self._executor is None:
                return
            old = self._executor
            processes = list((getattr(old, "_processes", None) or {}).values())
            for process in processes:
                process.kill()
            old.shutdown(wait=False, cancel_futures=True)
            self._start()

    def process_ids(self) -> list[int]:
        """PIDs of the live worker processes (for tests and diagnostics)."""
        with self._lock:
            processes = getattr(self._executor, "_processes", None) or {}
            return [pid for pid, process in processes.items() if process.is_alive()]

    def close(self) -> None:
        """Stop the worker: a computation still running is abandoned, not waited for."""
        with self._lock:
            executor, self._executor = self._executor, None
        if executor is None:
            return
        processes = list((getattr(executor, "_processes", None) or {}).values())
        # a process whose start a Ctrl-C interrupted is not registered with the executor yet:
        # stopped too, before the queues it would read are closed (it would print a
        # traceback on the node's stderr); this runs only when the node closes
        processes += [p for p in multiprocessing.active_children() if p not in processes]
        for process in processes:
            process.terminate()
        executor.shutdown(wait=True, cancel_futures=True)


async def await_worker(executor, concurrent_future):
    """Await a ``concurrent.futures.Future`` inside an rclpy coroutine, executor left free."""
    from rclpy.task import Future  # here: the worker process imports this module, not rclpy

    finished = Future(executor=executor)
    # Setting the result from the worker's thread schedules the done callback, which wakes
    # the executor.
    finished.add_done_callback(lambda _: None)

    def forward(done) -> None:
        if done.cancelled():  # the worker was closed before the call started (shutdown)
            finished.set_exception(RuntimeError("the worker stopped before the call started"))
            return
        error = done.exception()
        if error is not None:
            finished.set_exception(error)
        else:
            finished.set_result(done.result())

    concurrent_future.add_done_callback(forward)
    return await finished


class WorkerBusyError(RuntimeError):
    """Too many requests already wait for the worker."""


class WorkerCalls:
    """Calls into a :class:`ComputeWorker` from an rclpy node's coroutines, awaited without
    holding its executor, at most ``max_waiting`` at a time (one more is refused)."""

    def __init__(self, node, worker: ComputeWorker, max_waiting: int) -> None:
        self._node = node
        self._worker = worker
        self._max_waiting = max_waiting
        self._waiting = 0

    async def __call__(self, function: Callable, *args):
        """``function(*args)`` computed in the worker.

        Raises:
            WorkerBusyError: too many requests already wait for the worker.
            RuntimeError: the worker process died during the call (a new one is started).
        """
        if self._waiting >= self._max_waiting:
            raise WorkerBusyError(
                f"{self._waiting} requests already wait for the worker "
                f"(at most {self._max_waiting}); try again later"
            )
        self._waiting += 1
        try:
            return await await_worker(self._node.executor, self._worker.submit(function, *args))
        except BrokenProcessPool:
            message = "the worker process died during the computation; a new one is started"
            self._node.get_logger().error(message)
            raise RuntimeError(message) from None
        finally:
            self._waiting -= 1

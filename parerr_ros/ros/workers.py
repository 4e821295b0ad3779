"""The process that computes maps and pose batches for the node, away from its executor thread.

A map takes seconds and a large batch as long; the pose stream must not wait for either. The
work runs in one spawned process ("spawn": no fork of a process that runs DDS threads) behind a
:class:`concurrent.futures.ProcessPoolExecutor`, which, unlike ``multiprocessing.Pool``, notices
a worker that died: the call in flight fails with ``BrokenProcessPool`` instead of hanging, and
:class:`ComputeWorker` starts a fresh process for the next call.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

__all__ = ["BrokenProcessPool", "ComputeWorker"]

#: How often the worker checks that the node is still alive [s].
PARENT_CHECK_PERIOD = 0.5


def _exit_with_parent(parent_pid: int) -> None:
    """Worker initializer: leave when the node is gone (SIGKILL gives it no chance to stop us)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_CHECK_PERIOD)
        os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored (process-wide) for the block, then the previous action restored exactly.

    Done with ``sigaction`` from libc rather than :func:`signal.signal`: rclpy installs its own
    C-level SIGINT handler (it wakes the executor), which ``signal.signal`` cannot save, and
    restoring Python's handler in its place would leave Ctrl-C to the next executor wake-up.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        previous = ctypes.create_string_buffer(256)  # >= sizeof(struct sigaction)
        ignore = ctypes.create_string_buffer(256)  # empty mask, no flags
        ctypes.c_void_p.from_buffer(ignore).value = 1  # sa_handler, the first member = SIG_IGN
        changed = libc.sigaction(signal.SIGINT, ignore, previous) == 0
    except (OSError, AttributeError):  # no libc sigaction here: spawn as it is
        changed = False
    try:
        yield
    finally:
        if changed:
            libc.sigaction(signal.SIGINT, previous, None)


class ComputeWorker:
    """One worker process; :meth:`submit` restarts it when it has died."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._executor: ProcessPoolExecutor | None = None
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
        self._executor = ProcessPoolExecutor(
            max_workers=1,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_exit_with_parent,
            initargs=(os.getpid(),),
        )
        with _sigint_ignored():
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
        for process in processes:
            process.terminate()
        executor.shutdown(wait=True, cancel_futures=True)

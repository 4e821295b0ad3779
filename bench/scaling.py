"""Thread scaling of the compiled corner kernel, against the scaling the machine itself gives.

On a shared virtual machine the second core is not always there: how much 2 threads gain over
1 says little about the kernel unless it is set against what 2 *independent* single-threaded
processes gain at the same moments (no shared memory, no GIL, no pool: the machine's own
ceiling for this work). :func:`paired_rounds` measures, in each round and back to back, one
thread in this process, two threads in this process, and two helper processes of one thread
each running the same call at once.
"""

from __future__ import annotations

import multiprocessing
import os
import time

import numpy as np
from figures import kernel_threads, timed

_design = None
_poses = None


def _load(design_name: str, poses: np.ndarray) -> None:
    """Helper process set-up: one kernel thread, the design and poses, the kernel loaded."""
    global _design, _poses
    os.environ["PARERR_THREADS"] = "1"
    from parerr_ros.accuracy import load_design, local_max_errors

    _design, _poses = load_design(design_name), poses
    local_max_errors(_design, _poses[:1000], "corners", backend="compiled")


def _timed_call(_: int) -> tuple[int, float, float]:
    """(process id, start, end) of one corner call; CLOCK_MONOTONIC is shared by processes."""
    from parerr_ros.accuracy import local_max_errors

    started = time.monotonic()
    local_max_errors(_design, _poses, "corners", backend="compiled")
    return os.getpid(), started, time.monotonic()


def _in_process(design, poses: np.ndarray, threads: int) -> float:
    from parerr_ros.accuracy import local_max_errors

    with kernel_threads(threads):
        return timed(lambda: local_max_errors(design, poses, "corners", backend="compiled"))[0]


def paired_rounds(design_name: str, design, poses: np.ndarray, rounds: int) -> dict[str, list]:
    """Per round: 2-thread speed-up in this process and the 2-process speed-up, both over the
    round's own 1-thread time. A round whose two calls did not run in two processes at once
    is measured again (at most ``2 * rounds`` attempts)."""
    threads, processes = [], []
    context = multiprocessing.get_context("spawn")
    with context.Pool(2, initializer=_load, initargs=(design_name, poses)) as pool:
        pool.map(_timed_call, [0, 1], chunksize=1)
        for _ in range(2 * rounds):
            if len(threads) == rounds:
                break
            one = _in_process(design, poses, 1)
            two = _in_process(design, poses, 2)
            calls = pool.map(_timed_call, [0, 1], chunksize=1)
            (pid_a, start_a, end_a), (pid_b, start_b, end_b) = calls
            if pid_a == pid_b or min(end_a, end_b) <= max(start_a, start_b):
                continue
            both = max(end_a, end_b) - min(start_a, start_b)
            threads.append(one / two)
            processes.append(2.0 * one / both)
    return {"threads": threads, "processes": processes}

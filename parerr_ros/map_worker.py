"""Process that computes error maps for the node, away from its executor thread.

Only the numerical core is imported here, so the worker starts fast and holds no ROS state.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.pool
import signal


def _ignore_interrupts() -> None:
    # Ctrl-C in a terminal reaches the whole process group; the node, not its worker, decides
    # how to stop (it terminates the worker), so the worker prints no KeyboardInterrupt.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def start_map_worker() -> multiprocessing.pool.Pool:
    """A one-process pool ("spawn": no fork of a process that runs DDS threads)."""
    return multiprocessing.get_context("spawn").Pool(processes=1, initializer=_ignore_interrupts)

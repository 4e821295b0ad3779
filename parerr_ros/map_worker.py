"""Process that computes error maps for the node, away from its executor thread.

Only the numerical core is imported here, so the worker starts fast and holds no ROS state.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.pool
import signal


def start_map_worker() -> multiprocessing.pool.Pool:
    """A one-process pool ("spawn": no fork of a process that runs DDS threads).

    Ctrl-C in a terminal reaches the whole process group; the node, not its worker, decides how
    to stop (it terminates the worker). A spawned worker spends a second or more importing before
    any code of ours runs in it, so it must never see SIGINT at all: SIGINT is ignored while the
    pool starts its process, the worker inherits that disposition through exec (a blocked mask
    would not do: multiprocessing clears it), and Python then installs no KeyboardInterrupt
    handler in it.
    """
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return multiprocessing.get_context("spawn").Pool(processes=1)
    finally:
        signal.signal(signal.SIGINT, previous)

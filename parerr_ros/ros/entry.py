"""Console script ``parerr_node``: :func:`.node.main`, with Ctrl-C during its imports (rclpy,
the message packages, the kernel: a second or more) answered by one line, not a traceback.

This module imports nothing at its top for that reason.
"""

from __future__ import annotations

import sys


def interrupted_during_start_up() -> int:
    """Exit status 130 (SIGINT) with one line instead of a traceback."""
    print("parerr_node: interrupted during start-up", file=sys.stderr)
    return 130


def run() -> int:
    try:
        from .node import main
    except KeyboardInterrupt:
        return interrupted_during_start_up()
    return main()

"""Console script ``parerr_node``: :func:`.node.main`, with Ctrl-C during its imports (rclpy,
the message packages, the kernel: a second or more) answered by one line, not a traceback.

This module imports nothing at its top for that reason.
"""

from __future__ import annotations

import sys


def run() -> int:
    try:
        from .node import main
    except KeyboardInterrupt:
        print("parerr_node: interrupted during start-up", file=sys.stderr)
        return 130
    return main()

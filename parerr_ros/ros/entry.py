"""Console script ``parerr_node`` (also ``ros2 run parerr_ros parerr_node``): start-up, spin,
Ctrl-C.

Ctrl-C (or SIGTERM) at any moment ends in a clean exit: during the imports (rclpy, the message
packages, the kernel: a second or more) and during the node's set-up with one line and exit
status 130 instead of a traceback; while spinning with status 0, the log finalized and the
worker stopped. A bad argument, params file or parameter ends in one line and status 2.

This module imports nothing heavy at its top for that reason: the imports are part of the
start-up that Ctrl-C may interrupt.
"""

from __future__ import annotations

import sys


def interrupted_during_start_up() -> int:
    """Exit status 130 (SIGINT) with one line instead of a traceback."""
    print("parerr_node: interrupted during start-up", file=sys.stderr)
    return 130


def run(args: list[str] | None = None) -> int:
    """Start the node on ``args`` (default ``sys.argv``), spin it until Ctrl-C or SIGTERM,
    close it; the process's exit status."""
    try:
        import rclpy

        from .node import AccuracyNode, create_executor
    except KeyboardInterrupt:
        return interrupted_during_start_up()
    try:
        rclpy.init(args=args)
    except RuntimeError as error:  # rcl's parse of --ros-args / the params file
        print(f"parerr_node: bad arguments or params file: {error}", file=sys.stderr)
        return 2
    node = _start(AccuracyNode)
    if isinstance(node, int):
        return node
    executor = create_executor()
    executor.add_node(node)
    from rclpy.executors import ExternalShutdownException

    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.close()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _start(node_class):
    """The node, or the exit status when it could not start (its reason printed)."""
    import rclpy
    from rclpy.exceptions import InvalidTopicNameException, ParameterException
    from rclpy.executors import ExternalShutdownException

    from .parameters import ConfigError

    try:
        return node_class()
    except (ConfigError, ParameterException, InvalidTopicNameException) as error:
        print(f"parerr_node: bad configuration: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C during start-up: rclpy's handler shut the context down, so the next rcl call
        # of the constructor failed; the node has closed what it had opened.
    status = interrupted_during_start_up()
    rclpy.try_shutdown()
    return status

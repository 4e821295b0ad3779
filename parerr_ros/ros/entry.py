"""Console script ``parerr_node`` (also ``ros2 run parerr_ros parerr_node``): start-up, spin,
Ctrl-C.

Ctrl-C (SIGINT) at any moment ends in a clean exit, never a traceback and never lost:

- during the start-up (the imports: rclpy, the message packages, the kernel, a second or more;
  the command line's checks; the node's set-up; up to the first spin): the node closes what it
  had opened (the log is finalized), one line ``parerr_node: interrupted during start-up`` and
  exit status 130;
- while spinning: a clean shutdown (log finalized, worker stopped), exit status 0. There the
  handler raises nothing: rclpy's own SIGINT handler shuts the context down, which ends the
  spin as a SIGTERM does. A KeyboardInterrupt raised inside the executor could land in the
  middle of a constructor of rclpy's (a ``Future`` in Kilted), whose ``__del__`` then prints a
  traceback when the half-built object is collected.

The SIGINT handler is installed first, before anything that takes time: it records the signal
and raises KeyboardInterrupt where the start-up is. A KeyboardInterrupt that some library code
swallows is not lost: the recorded signal is checked again before spinning (and rclpy's own
handler, which chains to this one, has shut its context down, so the set-up fails on its next
rcl call). SIGTERM is rclpy's: it shuts the context down, which ends the spin (status 0).

A bad argument, params file or parameter ends in one line and status 2 (see :mod:`.arguments`,
which checks the command line before rclpy reads it); ``--help`` prints the usage (status 0).

This module imports nothing heavy at its top for that reason: the imports are part of the
start-up that Ctrl-C may interrupt.
"""

from __future__ import annotations

import signal
import sys

from . import critical

INTERRUPTED_LINE = "parerr_node: interrupted during start-up"


def interrupted_during_start_up() -> int:
    """Exit status 130 (SIGINT) with one line instead of a traceback."""
    print(INTERRUPTED_LINE, file=sys.stderr)
    return 130


class _Interrupts:
    """SIGINT recorded (``pending``); during start-up the first one raises KeyboardInterrupt
    where the main thread is, later ones are only recorded (the clean-up it started runs to its
    end). Once ``spinning``, none raises: rclpy's handler has shut the context down."""

    def __init__(self) -> None:
        self.pending = False
        self.spinning = False
        signal.signal(signal.SIGINT, self._on_sigint)

    def _on_sigint(self, signum, frame) -> None:
        if not self.pending:
            self.pending = True
            if self.spinning:
                return
            if critical.active() or _in_compiler_callback(frame):
                # inside a critical section (a worker spawning), or numba's/llvmlite's ctypes
                # callbacks (a kernel compiling at start-up, where CPython would print
                # "Exception ignored ..." and drop it): only recorded, and raised at the
                # start-up's next check instead
                return
            raise KeyboardInterrupt


def _in_compiler_callback(frame) -> bool:
    """True when ``frame`` (where a signal is being handled) belongs to llvmlite or numba."""
    filename = frame.f_code.co_filename if frame is not None else ""
    return "llvmlite" in filename or "/numba/" in filename


def run(args: list[str] | None = None) -> int:
    """Start the node on ``args`` (default ``sys.argv``), spin it until Ctrl-C or SIGTERM,
    close it; the process's exit status."""
    interrupts = _Interrupts()
    argv = sys.argv[1:] if args is None else args  # rcl reads args from its first item
    node = executor = None
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException

        from .arguments import check_command_line
        from .node import AccuracyNode, create_executor

        status, lines = check_command_line(list(argv))
        try:
            for line in lines:
                print(line, file=sys.stdout if status == 0 else sys.stderr, flush=True)
        except BrokenPipeError:  # --help | head
            return status or 0
        if status is not None:
            return status
        try:
            rclpy.init(args=args)
        except RuntimeError as error:  # rcl's parse of --ros-args / the params file
            print(f"parerr_node: bad arguments or params file: {error}", file=sys.stderr)
            return 2
        node = _start(AccuracyNode, interrupts)
        if isinstance(node, int):
            status, node = node, None
            return status
        with critical.section():
            # an executor interrupted in its __init__ prints a traceback when collected
            # (rclpy's __del__ reads an attribute __init__ had not set yet)
            executor = create_executor()
            executor.add_node(node)
        if interrupts.pending:  # a KeyboardInterrupt swallowed on the way: not lost
            raise KeyboardInterrupt
        interrupts.spinning = True
        try:
            executor.spin()
        except ExternalShutdownException:  # SIGINT or SIGTERM (rclpy's handler) while spinning
            pass
    except BaseException as error:
        # a Ctrl-C during start-up, also when a library turned it into another exception
        # (rclpy's C-extension import wraps it in an ImportError)
        if not (isinstance(error, KeyboardInterrupt) or interrupts.pending):
            raise
        if not interrupts.spinning:
            _close(node)
            _collect_half_built()
            return interrupted_during_start_up()
    interrupts.pending = True  # from here on a SIGINT only waits for the clean-up
    node.close()
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _collect_half_built() -> None:
    """After an interrupted start-up: collect, now and silently, the rclpy objects whose
    construction the Ctrl-C broke. rclpy's own SIGINT handler shuts its context down, so an
    executor being built then fails half-way, and its ``__del__`` (and its guard condition's)
    reads attributes its ``__init__`` never set: CPython printed that as "Exception ignored
    ..." with a traceback at exit. Other unraisable errors are reported as before."""
    report = sys.unraisablehook

    def hook(unraisable) -> None:
        module = getattr(unraisable.object, "__module__", None) or ""
        if not (module.startswith("rclpy") and unraisable.exc_type is AttributeError):
            report(unraisable)

    sys.unraisablehook = hook
    import gc

    gc.collect()


def _close(node) -> None:
    """After an interrupted start-up: close the node if it was built, shut rclpy down."""
    try:
        import rclpy
    except BaseException:  # interrupted while importing it: nothing was started
        return
    if node is not None:
        node.close()
        node.destroy_node()
    # a node interrupted inside its constructor never closed the worker it had spawned: stop
    # it now, while it may still be starting (left alone, it would read this process's
    # queues after they are gone and print a traceback)
    multiprocessing = sys.modules.get("multiprocessing")
    if multiprocessing is not None:
        children = multiprocessing.active_children()
        for child in children:
            child.terminate()
        for child in children:
            child.join(timeout=5.0)
    rclpy.try_shutdown()


def _start(node_class, interrupts: _Interrupts):
    """The node, or the exit status when it could not start (its reason printed)."""
    import rclpy
    from rclpy.exceptions import InvalidTopicNameException, ParameterException
    from rclpy.executors import ExternalShutdownException

    from .parameters import ConfigError

    try:
        return node_class()
    except (ConfigError, ParameterException, InvalidTopicNameException) as error:
        if interrupts.pending:
            raise KeyboardInterrupt from None
        print(f"parerr_node: bad configuration: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except ExternalShutdownException:
        raise KeyboardInterrupt from None
    except Exception:
        if rclpy.ok() and not interrupts.pending:
            raise
        # Ctrl-C during start-up: rclpy's handler shut the context down, so the next rcl call
        # of the constructor failed; the node has closed what it had opened.
        raise KeyboardInterrupt from None

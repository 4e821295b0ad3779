"""The few rclpy differences between the ROS 2 distributions parerr runs on.

parerr is tested on Jazzy (rclpy 7.1, the default) and Kilted (rclpy 9.1) from the PyPI wheels,
not on Humble (rclpy 3.3): ``Node.resolve_service_name`` and ``resolve_topic_name``, which the
node uses for the names its batch server and job host serve under, are missing there. Everything
else it uses behaves the same on Jazzy and Kilted; ``tools/probe_rclpy_api.py`` checks that in
a venv, and the README's "ROS 2 distributions" section has the table. What differs, and what
this module does about it:

- ``rclpy.experimental.EventsExecutor`` exists on Jazzy and Kilted (not Humble), but in both
  wheels its ``spin()`` runs no callback at all and does not return on SIGINT/SIGTERM, while
  ``spin_once(timeout_sec=...)`` works (subscriptions, raw subscriptions, publishing serialized
  bytes, timers, and a ``while context.ok()`` loop of it stops cleanly on both signals).
  :func:`spin` spins any executor until shutdown, an EventsExecutor through that loop.
- Jazzy's EventsExecutor does not run coroutine (``async def``) callbacks: it hands the
  coroutine object to ``send_response`` (``TypeError``). Kilted's does.
  :func:`events_executor_runs_coroutines` says which; the node's service callbacks are coroutines.

The node itself does not use this module: it runs a ``SingleThreadedExecutor``
(:func:`.node.create_executor`). It is here for users who want to spin the node on another
executor, and ``test/test_compat.py`` checks every claim above on the installed distribution.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor

#: How long one ``spin_once`` of an EventsExecutor may wait in :func:`spin` [s]; bounds the
#: delay of noticing a shutdown only (events are handled as they come).
EVENTS_SPIN_PERIOD_S = 0.1

EXECUTOR_KINDS = ("single", "events")


@functools.cache
def rclpy_major_version() -> int:
    """Major version of the installed rclpy (3 Humble, 7 Jazzy, 9 Kilted), from its
    ``package.xml`` in ``<prefix>/share/rclpy``, the prefix holding the rclpy module (a venv of
    the wheels, ``/opt/ros/<distro>`` or a colcon install; no ``AMENT_PREFIX_PATH`` needed)."""
    module_dir = Path(rclpy.__file__).resolve().parent
    for prefix in module_dir.parents:
        xml = prefix / "share" / "rclpy" / "package.xml"
        if xml.is_file():
            match = re.search(r"<version>\s*(\d+)\.", xml.read_text(encoding="utf-8"))
            if match:
                return int(match.group(1))
    raise RuntimeError(f"no share/rclpy/package.xml with a <version> above {module_dir}")


def events_executor_available() -> bool:
    """Whether ``rclpy.experimental.EventsExecutor`` exists (Jazzy and later)."""
    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401
    except ImportError:
        return False
    return True


def events_executor_runs_coroutines() -> bool:
    """Whether the EventsExecutor runs ``async def`` callbacks (Kilted: yes; Jazzy: no)."""
    return events_executor_available() and rclpy_major_version() >= 8


def create_executor(kind: str = "single", *, context=None):
    """A ``SingleThreadedExecutor`` (``"single"``) or an EventsExecutor (``"events"``).

    Raises ``RuntimeError`` for ``"events"`` where rclpy has none, ``ValueError`` for another
    kind. Spin either with :func:`spin`.
    """
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    if kind == "events":
        if not events_executor_available():
            raise RuntimeError("this rclpy has no rclpy.experimental.EventsExecutor")
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    raise ValueError(f"executor kind must be one of {EXECUTOR_KINDS} (got {kind!r})")


def is_events_executor(executor) -> bool:
    """Whether ``executor`` is an EventsExecutor (a C++ object, not an ``Executor`` subclass)."""
    return not isinstance(executor, rclpy.executors.Executor) and hasattr(executor, "spin_once")


def spin(executor, *, context=None) -> None:
    """Run ``executor`` until its context shuts down (Ctrl-C, SIGTERM, ``rclpy.shutdown``).

    Raises what ``executor.spin()`` raises at shutdown (``ExternalShutdownException``,
    ``KeyboardInterrupt``): catch both, as for any executor. ``context`` is the executor's
    (default: rclpy's default context); only an EventsExecutor needs it.
    """
    if not is_events_executor(executor):
        executor.spin()
        return
    context = context or getattr(executor, "context", None) or rclpy.get_default_context()
    # EventsExecutor.spin() runs no callbacks in the Jazzy and Kilted wheels; spin_once does.
    while context.ok():
        executor.spin_once(timeout_sec=EVENTS_SPIN_PERIOD_S)

"""The node's MCAP log from start to end: open, register its channels, write, stop, close.

The log is optional (``mcap_path`` empty: no log); every method here is then a no-op, so the
node and its parts never ask whether there is one. The hot path does not come through here: the
pose stream writes its serialized bytes straight to the writer that :meth:`LogSession.attach`
handed it (the writer only queues them; its own thread writes the file).

A log whose writes failed (disk full, I/O error) is stopped by :meth:`LogSession.poll`: every
attached user is detached first, then the writer is closed, so what was written before stays
readable. The failure is returned once, for the node to report; poses go on being answered.
:meth:`LogSession.close` returns a failure of the finalization (the disk filling while the
summary is written) the same way.

The log describes itself: :meth:`LogSession.register` writes the ``parerr`` metadata record of
``McapLogWriter.add_design_metadata`` (the design's YAML text, method, edge points, eps, the
parerr version, the ROS distribution), which ``parerr log-info`` prints and ``parerr replay
--verify`` rebuilds the design from. Messages given as objects (maps, diagnostics) are
serialized outside this session's lock, so a thread logging a large map never makes another
wait for the lock.
"""

from __future__ import annotations

import importlib.metadata
import os
import threading
from collections.abc import Callable

from .parameters import ConfigError

#: ROS distribution of an rclpy major version, for installs that set no ROS_DISTRO (a venv of
#: the PyPI wheels).
DISTRO_OF_RCLPY = {3: "humble", 7: "jazzy", 9: "kilted"}


def ros_distro() -> str:
    """The ROS distribution the node runs on: ``ROS_DISTRO`` (a sourced install), else from
    the installed rclpy's version, else "unknown"."""
    distro = os.environ.get("ROS_DISTRO")
    if distro:
        return distro
    try:
        version = importlib.metadata.version("rclpy")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"
    major = int(version.split(".")[0]) if version.split(".")[0].isdigit() else -1
    return DISTRO_OF_RCLPY.get(major, f"unknown (rclpy {version})")


class LogSession:
    """The node's MCAP log (``path`` empty: none), thread-safe; ``compression``: the chunks'
    (``"none"``, rosbag2's default, or ``"zstd"``).

    Raises:
        ConfigError: the log file cannot be created (it exists already, or its folder is
            missing or not writable), with the path and the reason.
    """

    def __init__(self, path: str, compression: str = "none") -> None:
        self.path = path
        self._lock = threading.Lock()
        self._writer = None
        self._users: list[Callable] = []
        self._dropped = 0  # as the writer last counted them (kept after it stopped)
        if not path:
            return
        from ..logs import McapLogWriter

        try:
            self._writer = McapLogWriter(path, compression=compression)
        except (OSError, ValueError) as error:
            raise ConfigError(f"mcap_path: cannot create {path!r}: {error}") from error

    @property
    def active(self) -> bool:
        """Whether messages are being logged (a log was opened and has not stopped)."""
        return self._writer is not None

    def register(self, metadata: dict, topics: list[tuple[str, type, int]]) -> None:
        """Record the design metadata and the ``(topic, message class, QoS depth)`` channels,
        in this order (the channel ids follow it).

        ``metadata``: the keyword arguments of ``McapLogWriter.add_design_metadata`` but
        ``ros_distro`` (:func:`ros_distro`, unless given): ``design_yaml``, ``method``,
        ``edge_points``, ``eps`` (3 floats), ``robot``, ``design_name``, ``pose_type``."""
        with self._lock:
            if self._writer is None:
                return
            self._writer.add_design_metadata(**{"ros_distro": ros_distro(), **metadata})
            for topic, message_class, depth in topics:
                self._writer.add_topic(topic, message_class, depth)

    def attach(self, set_log: Callable) -> None:
        """Call ``set_log(writer)`` now and ``set_log(None)`` when the log stops or closes.

        For users that write serialized bytes to the writer themselves (the pose stream)."""
        with self._lock:
            if self._writer is None:
                return
            self._users.append(set_log)
            set_log(self._writer)

    def write(self, topic: str, message) -> None:
        """Log a message object on a registered topic."""
        self._outside_lock("write", topic, message)

    def write_request(self, service: str, call_id: int, message) -> None:
        """Log a service request with its call id."""
        self._outside_lock("write_request", service, message, call_id=call_id)

    def write_response(self, service: str, call_id: int, message) -> None:
        """Log the answer to the request ``call_id``."""
        self._outside_lock("write_response", service, call_id, message)

    def _outside_lock(self, method: str, *args, **kwargs) -> None:
        """``writer.<method>(*args)`` with the writer taken under the lock but called (and the
        message serialized) outside it; a writer closed meanwhile drops the message, as a
        stopped log does."""
        with self._lock:
            writer = self._writer
        if writer is None:
            return
        try:
            getattr(writer, method)(*args, **kwargs)
        except ValueError:
            if not writer.closed:  # "is closed" is the only ValueError expected here
                raise

    def poll(self) -> tuple[int, str]:
        """``(log messages dropped so far, failure text)``; the text is "" unless the writer
        failed since the last poll: the log is then stopped and closed (reported once)."""
        with self._lock:
            writer = self._writer
            if writer is None:
                return self._dropped, ""
            self._dropped = dropped = writer.dropped
            if writer.error is None:
                return dropped, ""
            self._detach_locked()
        text = (
            f"MCAP log {self.path} stopped: {writer.error}; poses are still "
            "answered, and what was written before stays readable (parerr log-recover)"
        )
        writer.close()
        return dropped, text

    def close(self) -> str:
        """Detach every user and finalize the file (idempotent): "" when the file is complete,
        else why it is not (a failure that :meth:`poll` already returned is not repeated)."""
        with self._lock:
            writer = self._writer
            self._detach_locked()
            error = writer.close() if writer is not None else None
        if error is None:
            return ""
        return (
            f"MCAP log {self.path} not finalized: {error}; what was written before stays "
            "readable (parerr log-recover)"
        )

    def _detach_locked(self) -> None:
        for set_log in self._users:
            set_log(None)
        self._users.clear()
        self._writer = None

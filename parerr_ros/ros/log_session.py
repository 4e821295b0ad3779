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
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from .parameters import ConfigError


class LogSession:
    """The node's MCAP log (``path`` empty: none), thread-safe.

    Raises:
        ConfigError: the log file cannot be created (it exists already, or its folder is
            missing or not writable), with the path and the reason.
    """

    def __init__(self, path: str) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._writer = None
        self._users: list[Callable] = []
        self._dropped = 0  # as the writer last counted them (kept after it stopped)
        if not path:
            return
        from ..logs import McapLogWriter

        try:
            self._writer = McapLogWriter(path)
        except (OSError, ValueError) as error:
            raise ConfigError(f"mcap_path: cannot create {path!r}: {error}") from error

    @property
    def active(self) -> bool:
        """Whether messages are being logged (a log was opened and has not stopped)."""
        return self._writer is not None

    def register(self, metadata: dict[str, str], topics: list[tuple[str, type, int]]) -> None:
        """Record ``metadata`` (as metadata record ``parerr``) and the ``(topic, message
        class, QoS depth)`` channels, in this order (the channel ids follow it)."""
        with self._lock:
            if self._writer is None:
                return
            self._writer.add_metadata("parerr", metadata)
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
        with self._lock:
            if self._writer is not None:
                self._writer.write(topic, message)

    def write_request(self, service: str, call_id: int, message) -> None:
        """Log a service request with its call id."""
        with self._lock:
            if self._writer is not None:
                self._writer.write_request(service, message, call_id=call_id)

    def write_response(self, service: str, call_id: int, message) -> None:
        """Log the answer to the request ``call_id``."""
        with self._lock:
            if self._writer is not None:
                self._writer.write_response(service, call_id, message)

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

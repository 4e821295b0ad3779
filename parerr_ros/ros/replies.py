"""Large replies sent, published and logged off the executor thread.

rclpy converts a service response to its C form and serializes it inside ``send_response``,
on the thread that calls it: by default the executor's, right after the service callback
returns. For a map (tens of MB) or a batch of up to a million poses that would hold the pose
stream for as long. :class:`ReplySender` runs such work on a thread of its own: each piece
(one response, one publish, one log write) is a single C call, between which the executor
thread gets the interpreter back.

:func:`send_responses_from` makes a service's responses go through a sender: rclpy's executor
calls ``service.send_response(response, header)`` with the request's header after the callback
(rclpy 7.1 and 9.1 alike); the service's own ``send_response`` is then called by the sender's
thread with that same header.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable

from rclpy.serialization import serialize_message


class ReplySender:
    """One background thread that runs queued callables in order; errors are reported to
    ``on_error(text)``, never raised into the executor."""

    def __init__(self, on_error: Callable[[str], None]) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._on_error = on_error
        self._thread = threading.Thread(target=self._run, name="reply-sender", daemon=True)
        self._thread.start()

    def submit(self, function: Callable, *args) -> None:
        """Run ``function(*args)`` on the sender's thread, after what was submitted before."""
        self._queue.put((function, args))

    def log_message(self, log, topic: str, message, time_ns: int | None = None) -> None:
        """Serialize ``message`` and queue it to ``log`` (an ``McapLogWriter``) as ``topic``,
        both on the sender's thread."""
        self.submit(_log_serialized, log, topic, message, time_ns)

    def _run(self) -> None:
        while True:
            function, args = self._queue.get()
            if function is None:
                return
            try:
                function(*args)
            except Exception as error:  # noqa: BLE001 - one failed reply must not stop the rest
                self._on_error(f"sending a reply failed: {type(error).__name__}: {error}")

    def close(self, timeout: float = 5.0) -> None:
        """Send what is queued, then stop the thread (waits at most ``timeout`` seconds)."""
        self._queue.put((None, ()))
        self._thread.join(timeout)


def _log_serialized(log, topic: str, message, time_ns: int | None) -> None:
    log.write_serialized(topic, serialize_message(message), time_ns, time_ns)


def send_responses_from(
    service, sender: ReplySender, then: Callable[[object], None] | None = None
) -> None:
    """Make ``service`` (an rclpy ``Service``) send its responses on ``sender``'s thread;
    ``then(response)``, if given, runs there right after each response is sent (or failed to
    be), for what may follow it (a map's topics and log records)."""
    send = service.send_response  # the bound method of rclpy's class

    def send_then(response, header) -> None:
        try:
            send(response, header)
        finally:
            then(response)

    def deferred(response, header) -> None:
        sender.submit(send if then is None else send_then, response, header)

    service.send_response = deferred

"""What the node's raw-bytes streams share: queued messages taken in one callback, and dropped
messages counted from the publishers' sequence numbers.

A stream (commanded poses, joint readings) subscribes with ``raw=True``: its callback gets the
CDR bytes and the message info, which carries the publisher's GID and its sequence number. A
gap in one publisher's numbers is messages that never reached the node (the subscription's
queue overflowed): :class:`SequenceGaps` counts them, so that answers plus drops account for
every message sent. :func:`answer_queued` answers the messages that queued up meanwhile in
the same callback: an executor round costs more than an answer, so under load a stream
catches up instead of falling further behind.
"""

from __future__ import annotations

from collections.abc import Callable


class SequenceGaps:
    """Counts the messages missing from each publisher's sequence numbers."""

    def __init__(self) -> None:
        self._last: dict[bytes, int] = {}

    def missing(self, info: dict) -> int:
        """How many messages of this message's publisher were skipped just before it (0 for
        the first one seen, one out of order, or an info without a sequence number)."""
        sequence = info.get("publication_sequence_number")
        gid = info.get("publisher_gid")
        if not sequence or gid is None:
            return 0
        key = gid["data"]
        last = self._last.get(key)
        self._last[key] = sequence if last is None else max(last, sequence)
        if last is not None and sequence > last + 1:
            return sequence - last - 1
        return 0


def answer_queued(
    subscription, message_class, answer: Callable[[bytes, dict], None], limit: int
) -> None:
    """Take up to ``limit`` messages already queued on a raw subscription and ``answer``
    each; returns at once when the queue is empty (then timers and services get their turn)."""
    handle = subscription.handle
    for _ in range(limit):
        with handle:
            taken = handle.take_message(message_class, True)
        if taken is None:
            return
        answer(*taken)

"""What the node's raw-bytes streams share: queued messages taken in one callback, and dropped
messages counted from the publishers' sequence numbers.

A stream (commanded poses, joint readings) subscribes with ``raw=True``: its callback gets the
CDR bytes and the message info, which carries the publisher's sequence number (and, from
rclpy 9 on, its GID). A gap in one publisher's numbers is messages that never reached the node
(the subscription's queue overflowed): :class:`SequenceGaps` counts them, so that answers plus
drops account for every message sent. :func:`answer_queued` answers the messages that queued up
meanwhile in the same callback: an executor round costs more than an answer, so under load a
stream catches up instead of falling further behind.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable

#: Most publishers told apart without a publisher identity (see :class:`SequenceGaps`).
MAX_ANONYMOUS_STREAMS = 64


class SequenceGaps:
    """Counts the messages missing from each publisher's sequence numbers.

    The publisher is known by the message info's ``publisher_gid`` where rclpy gives it
    (rclpy 9, Kilted). rclpy 7.1 (Jazzy) gives only ``publication_sequence_number`` and the two
    timestamps, so there the numbers of several publishers arrive interleaved with nothing to
    tell them apart: each number then continues the stream whose last number is the largest
    one below it, and starts a new stream when there is none (a publisher's numbers start at 1
    and only grow). With one publisher this is exact, as with the GID. With several it keeps
    publishers that run at similar rates apart and still counts each gap; what it cannot tell
    is which publisher a gap belongs to, so when one publisher's numbers jump past another's
    the per-publisher split (and in rare orders the total) can be off: the README says so.

    A gap is seen when the next message arrives: messages lost at the very end of a stream,
    with no later message from their publisher, are not counted.
    """

    def __init__(self) -> None:
        self._last: dict[bytes, int] = {}
        self._anonymous: list[int] = []  # last numbers of the streams told apart by order, sorted

    def missing(self, info: dict) -> int:
        """How many messages of this message's publisher were skipped just before it (0 for
        the first one seen, one out of order, or an info without a sequence number)."""
        sequence = info.get("publication_sequence_number")
        if not sequence:
            return 0
        gid = info.get("publisher_gid")
        if gid is None:
            return self._missing_without_identity(sequence)
        key = gid["data"]
        last = self._last.get(key)
        self._last[key] = sequence if last is None else max(last, sequence)
        if last is not None and sequence > last + 1:
            return sequence - last - 1
        return 0

    def _missing_without_identity(self, sequence: int) -> int:
        lasts = self._anonymous
        below = bisect.bisect_left(lasts, sequence)  # lasts[below - 1] < sequence
        if below == 0:  # no stream it continues: a new publisher
            lasts.insert(0, sequence)
            if len(lasts) > MAX_ANONYMOUS_STREAMS:
                del lasts[0]
            return 0
        last = lasts[below - 1]
        lasts[below - 1] = sequence  # still sorted: last < sequence <= lasts[below]
        return sequence - last - 1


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

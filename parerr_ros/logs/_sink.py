"""The writer thread of :class:`~parerr_ros.logs.McapLogWriter`: a bounded queue, one thread.

Only this thread touches the MCAP writer and the file, so the callers never wait for the disk.
Private to :mod:`parerr_ros.logs`.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import BinaryIO

from mcap.writer import Writer as McapWriter

from .types import MESSAGE_ENCODING, SCHEMA_ENCODING

#: How often the thread takes the queued messages [s].
BATCH_PERIOD_S = 0.02
#: A queue this long wakes the thread at once.
WAKE_QUEUE_MESSAGES = 2000


class Sink:
    """The open file, the MCAP writer, the queue and the thread that owns both.

    Separate from :class:`McapLogWriter` so that ``weakref.finalize`` and the thread can reach it
    without keeping the writer object alive (an unclosed writer is then still finalized on
    garbage collection or at interpreter exit). Only the thread touches the MCAP writer.
    """

    def __init__(
        self,
        stream: BinaryIO,
        writer: McapWriter,
        interval_s: float,
        max_messages: int,
        max_bytes: int,
    ) -> None:
        self.stream = stream
        self.writer = writer
        self.interval_s = interval_s
        self.max_messages = max_messages
        self.max_bytes = max_bytes
        self.closed = False  # no more items accepted
        self.error: BaseException | None = None
        self.dropped = 0
        self._items: collections.deque[tuple] = collections.deque()
        self._queued_messages = 0
        self._queued_bytes = 0
        self._wake = threading.Condition(threading.Lock())
        self._channels: dict[int, int] = {}  # topic key -> MCAP channel id
        self._schemas: dict[str, int] = {}  # type name -> MCAP schema id
        self._thread = threading.Thread(target=self._run, name="mcap-log-writer", daemon=True)
        self._thread.start()

    # -- caller side (never blocks on I/O) ------------------------------------------------------

    def put_message(self, item: tuple, size: int) -> bool:
        """Queue ("message", ...) unless the queue is full or the writer stopped."""
        with self._wake:
            if self.error is not None or self.closed:
                self.dropped += 1
                return False
            if self._queued_messages and (
                self._queued_messages >= self.max_messages
                or self._queued_bytes + size > self.max_bytes
            ):
                self.dropped += 1
                return False
            self._items.append(item)
            self._queued_messages += 1
            self._queued_bytes += size
            # No wake-up per message: the thread takes what queued every BATCH_PERIOD_S, so a
            # 1 kHz stream costs it a few wake-ups a second, not one per message (each would
            # contend for the interpreter lock with the caller). A long queue wakes it early.
            if self._queued_messages >= WAKE_QUEUE_MESSAGES:
                self._wake.notify()
            return True

    def put_control(self, item: tuple) -> None:
        """Queue a registration, metadata record or flush request (never dropped)."""
        with self._wake:
            if self.closed:
                raise ValueError("MCAP log is closed")
            self._items.append(item)
            self._wake.notify()

    def close(self) -> None:
        """Write what is queued, finalize the file and stop the thread. Idempotent."""
        with self._wake:
            if self.closed:
                return
            self.closed = True
            self._wake.notify()
        if self._thread is not threading.current_thread():
            self._thread.join()

    # -- the thread -----------------------------------------------------------------------------

    def _run(self) -> None:
        pending = False  # records added since the last flush
        unflushed = 0  # messages added since the last flush
        next_flush = time.monotonic() + self.interval_s
        while True:
            with self._wake:
                while not self.closed and len(self._items) < WAKE_QUEUE_MESSAGES:
                    left = next_flush - time.monotonic()
                    if left <= 0:
                        break  # time to flush
                    self._wake.wait(min(left, BATCH_PERIOD_S))
                    if self._items:
                        break
                batch = list(self._items)
                self._items.clear()
                self._queued_messages = self._queued_bytes = 0
                closing = self.closed
            done = 0
            try:
                if self.error is None:
                    for item in batch:
                        if self._process(item):
                            pending = True
                            unflushed += item[0] == "message"
                        elif item[0] == "flush":
                            pending, unflushed = False, 0
                            item[1].set()
                        done += 1
                    if pending and (closing or time.monotonic() >= next_flush):
                        self.writer.flush()  # finishes the chunk, flushes the stream
                        pending, unflushed = False, 0
            except Exception as exc:  # ENOSPC, EIO, a closed or deleted file ...
                with self._wake:
                    self.error = exc
                    self.dropped += unflushed  # not known to be in the file
                unflushed = 0
            if self.error is not None:
                self._release(batch[done:])
            if time.monotonic() >= next_flush:
                next_flush = time.monotonic() + self.interval_s
            if closing:
                self._finish()
                return

    def _process(self, item: tuple) -> bool:
        """Hand one queued item to the MCAP writer; True for a message."""
        kind = item[0]
        if kind == "message":
            _, key, data, log_time, publish_time, sequence = item
            self.writer.add_message(
                channel_id=self._channels[key],
                log_time=log_time,
                data=data,
                publish_time=publish_time,
                sequence=sequence & 0xFFFFFFFF,  # uint32 on disk
            )
            return True
        if kind == "topic":
            _, key, topic, type_name, definition, metadata = item
            if (schema_id := self._schemas.get(type_name)) is None:
                schema_id = self.writer.register_schema(type_name, SCHEMA_ENCODING, definition)
                self._schemas[type_name] = schema_id
            self._channels[key] = self.writer.register_channel(
                topic, MESSAGE_ENCODING, schema_id, metadata
            )
        elif kind == "metadata":
            self.writer.add_metadata(item[1], item[2])
            return True
        elif kind == "flush":
            self.writer.flush()
        return False

    def _release(self, items: list[tuple]) -> None:
        """After an error: wake flush() callers, count the messages that were not written.

        The item whose write failed is among them: a message it may have put partly in the file
        sits in a torn chunk, which readers drop.
        """
        for item in items:
            if item[0] == "flush":
                item[1].set()
        lost = sum(1 for item in items if item[0] == "message")
        with self._wake:
            self.dropped += lost

    def _finish(self) -> None:
        """Last chunk, summary (schemas, channels, stats, indexes), footer; never raises.

        After a write error the summary is not attempted: its indexes could point at a torn
        chunk. The file then reads like one whose writer was killed (complete chunks only).
        """
        try:
            if self.error is None:
                self.writer.finish()
        except Exception as exc:
            self.error = exc
        finally:
            try:
                self.stream.close()
            except Exception as exc:  # the buffered tail could not be written
                if self.error is None:
                    self.error = exc

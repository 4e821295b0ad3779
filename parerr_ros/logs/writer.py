"""The MCAP log writer: rosbag2-compatible files, written by a background thread.

The caller's side (:meth:`McapLogWriter.write_serialized` and friends) only checks the topic
(the registry of :mod:`.topics`), numbers the message and puts it in a bounded queue; a
background thread (:mod:`._sink`) does the MCAP encoding and the file I/O. So a callback that
logs never waits for the disk:

- When the queue is full (the disk or the thread cannot keep up), the message is not queued and
  is counted in :attr:`McapLogWriter.dropped`.
- When a write fails (ENOSPC, EIO, a file deleted under the writer ...), the thread stops,
  :attr:`McapLogWriter.error` holds the exception, and the messages not known to be in the file
  (since the last flush) and every later one are counted as dropped.
  No write error is ever raised into the caller. What was flushed before the error stays
  readable with :func:`~parerr_ros.logs.iter_messages` and :func:`~parerr_ros.logs.recover`.

A log is never left unreadable:

- :meth:`McapLogWriter.close` (also on ``with`` exit, garbage collection and interpreter exit)
  writes what is queued, then the summary and footer, so every reader can seek in the file.
- While writing, chunks are small (``chunk_size``) and the thread finishes the current chunk and
  hands it to the operating system every ``flush_interval_s`` seconds, so if the process is
  killed (SIGKILL, OOM killer, a crash in native code) at most the last ``flush_interval_s`` of
  messages is lost; everything before sits in complete, CRC-checked chunks. (Flushed data
  survives the process, not a power cut: there is no fsync.)

Records: ``log_time`` = receive time, ``publish_time`` = send time, both ns since the Unix epoch
(rosbag2's ``recv_timestamp``/``send_timestamp``). ``sequence`` is a per-channel counter from 1
(rosbag2 writes 0, which MCAP defines as "unset"; a counter is allowed and lets readers see the
write order of messages with equal times). Chunks are uncompressed by default, as rosbag2 writes
them; ``compression="zstd"`` (or ``"lz4"``) compresses them, and rosbags and mcap-ros2-support
still decode every channel. :meth:`McapLogWriter.add_design_metadata` writes the ``parerr``
metadata record (:mod:`.design_record`: design YAML text, method, edge points, eps, versions)
that makes a log self-describing. :meth:`McapLogWriter.close` returns the error that kept the
file from being complete (None when it is), so a disk that fills at shutdown is reported. No
``rosbag2`` metadata record: rosbag2 reads MCAP files without one (Humble bags have none) and a
hand-written ``BagMetadata`` YAML could only get out of step with rosbag2's schema.
"""

from __future__ import annotations

import os
import threading
import time
import weakref
from pathlib import Path
from typing import Any, BinaryIO

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as _McapWriter

from ._sink import Sink
from .design_record import DESIGN_METADATA_NAME, design_metadata
from .topics import Topic, TopicTable
from .types import PROFILE, normalize_type, serialize, service_topics, type_name_of

DEFAULT_CHUNK_SIZE = 64 * 1024  # bytes; small so a killed writer loses little (rosbag2: 768 KiB)
DEFAULT_FLUSH_INTERVAL_S = 1.0  # max age of unflushed data [s]
DEFAULT_MAX_QUEUE_MESSAGES = 100_000  # messages waiting for the writer thread
DEFAULT_MAX_QUEUE_BYTES = 256 * 1024 * 1024  # their payload [bytes]

COMPRESSION = {
    "none": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}


def library_string() -> str:
    """The MCAP header's ``library``: this package's version and the mcap library's."""
    try:
        from importlib.metadata import version

        ours = version("parerr_ros")
    except Exception:  # not installed as a distribution (e.g. run from a source tree)
        ours = "unknown"
    return f"parerr_ros {ours} logs; {LIBRARY_IDENTIFIER}"


class McapLogWriter:
    """Thread-safe, non-blocking ROS 2 MCAP writer (rosbag2-compatible).

    ``path``: the ``.mcap`` file; parent directories are created. An existing file is an error
    (:class:`FileExistsError`) unless ``overwrite=True``: silently replacing a previous run's log
    loses data. ``chunk_size`` [bytes] and ``flush_interval_s`` bound what a killed process loses
    (see the module docstring); ``compression`` is ``"none"`` (rosbag2's default), ``"zstd"`` or
    ``"lz4"``. ``max_queue_messages`` and ``max_queue_bytes`` bound what waits for the writer
    thread; beyond them messages are dropped and counted (:attr:`dropped`); a message larger
    than ``max_queue_bytes`` is still taken when the queue is empty.

    All methods may be called from several threads. Use as a context manager or call
    :meth:`close`; an unclosed writer is closed at interpreter exit.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        compression: str = "none",
        max_queue_messages: int = DEFAULT_MAX_QUEUE_MESSAGES,
        max_queue_bytes: int = DEFAULT_MAX_QUEUE_BYTES,
        stream: BinaryIO | None = None,
    ) -> None:
        """``stream``: write to this binary file object instead of opening ``path`` (which then
        only names the log in messages); the writer closes it."""
        if compression not in COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(COMPRESSION)}: {compression!r}")
        if chunk_size <= 0 or not flush_interval_s > 0:
            raise ValueError("chunk_size and flush_interval_s must be positive")
        if max_queue_messages < 1 or max_queue_bytes < 1:
            raise ValueError("max_queue_messages and max_queue_bytes must be positive")
        self.path = Path(path)
        if stream is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # "xb" makes the existence check and the creation one atomic step.
            stream = self.path.open("wb" if overwrite else "xb")
        try:
            writer = _McapWriter(
                stream,
                chunk_size=chunk_size,
                compression=COMPRESSION[compression],
                enable_crcs=True,  # lets recovery tell a complete chunk from a torn one
            )
            writer.start(profile=PROFILE, library=library_string())
            stream.flush()
        except BaseException:
            stream.close()
            raise
        self._lock = threading.Lock()
        self._sink = Sink(stream, writer, flush_interval_s, max_queue_messages, max_queue_bytes)
        self._finalizer = weakref.finalize(self, self._sink.close)
        self._topics = TopicTable(self._sink.put_control)
        self._message_count = 0

    # -- context manager ---------------------------------------------------------------------

    def __enter__(self) -> McapLogWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- state -------------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._sink.closed

    @property
    def message_count(self) -> int:
        """Messages accepted for writing so far (queued or written; not the dropped ones)."""
        return self._message_count

    @property
    def dropped(self) -> int:
        """Messages not written: queue full, or after (or lost in) a write error."""
        return self._sink.dropped

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the writer thread (e.g. ``OSError(ENOSPC)``), or None."""
        return self._sink.error

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics -> type names."""
        with self._lock:
            return self._topics.type_names()

    def _check_open(self) -> None:
        if self._sink.closed:
            raise ValueError(f"MCAP log {self.path} is closed")

    # -- topics ------------------------------------------------------------------------------

    def add_topic(
        self,
        topic: str,
        type_name: str | type,
        qos_depth: int = 10,
        *,
        reliable: bool = True,
        transient_local: bool = False,
    ) -> None:
        """Register a topic and its type (``pkg/msg/Type``, ``pkg/srv/Srv_Request``, or the class).

        Writes the schema (once per type) and the channel with the offered QoS that
        ``ros2 bag play`` will use. Registering the same topic again with the same type does
        nothing; with another type it raises :class:`ValueError`; a type whose definition is not
        installed raises :class:`LookupError`.
        """
        name = type_name_of(type_name) if isinstance(type_name, type) else normalize_type(type_name)
        with self._lock:
            self._check_open()
            self._topics.register(topic, name, qos_depth, reliable, transient_local)

    # -- writing -----------------------------------------------------------------------------

    def write_serialized(
        self,
        topic: str,
        data: bytes,
        log_time_ns: int | None = None,
        publish_time_ns: int | None = None,
        *,
        type_name: str | None = None,
    ) -> bool:
        """Queue one message given as its CDR bytes (what a publisher sends); never blocks.

        ``topic`` must be registered (:meth:`add_topic`), unless ``type_name`` is given: then an
        unregistered topic is registered with that type and default QoS. ``log_time_ns``
        (receive time) defaults to now, taken under the writer's lock so that file order is
        time order; ``publish_time_ns`` (send time) defaults to ``log_time_ns``.
        Returns False when the message was dropped (queue full, or the writer stopped on a
        write error: see :attr:`dropped` and :attr:`error`).
        """
        with self._lock:
            self._check_open()
            entry = self._topics.entry(topic, type_name)
            return self._queue_locked(entry, data, log_time_ns, publish_time_ns, None)

    def write(
        self,
        topic: str,
        message: Any,
        log_time_ns: int | None = None,
        publish_time_ns: int | None = None,
    ) -> bool:
        """Serialize one ROS 2 message instance (:func:`.types.serialize`) and queue it.

        An unregistered topic is registered with the message's type and default QoS. Times and
        the return value as in :meth:`write_serialized`.
        """
        type_name = type_name_of(message)
        data = serialize(message)  # outside the lock: the expensive part
        return self.write_serialized(topic, data, log_time_ns, publish_time_ns, type_name=type_name)

    def write_request(
        self,
        service: str,
        request: Any,
        log_time_ns: int | None = None,
        publish_time_ns: int | None = None,
        call_id: int | None = None,
    ) -> int:
        """Log a service request on ``<service>/request``; returns its call id.

        Call this when the request arrives, and :meth:`write_response` with the returned id when
        the response is sent: the id is the MCAP ``sequence`` of both records (a per-service
        counter from 1 unless the caller numbers its calls with ``call_id``), which is how
        :func:`~parerr_ros.logs.iter_service_calls` pairs them.
        """
        request_topic, response_topic = service_topics(service)
        type_name = type_name_of(request)
        data = serialize(request)
        with self._lock:
            self._check_open()
            entry = self._topics.entry(request_topic, type_name)
            answered = self._topics.get(response_topic)
            if call_id is None:
                call_id = max(entry.sequence, answered.sequence if answered else 0) + 1
            self._queue_locked(entry, data, log_time_ns, publish_time_ns, call_id)
            return call_id

    def write_response(
        self,
        service: str,
        call_id: int,
        response: Any,
        log_time_ns: int | None = None,
        publish_time_ns: int | None = None,
    ) -> bool:
        """Log the response to the request that :meth:`write_request` numbered ``call_id``."""
        type_name = type_name_of(response)
        data = serialize(response)
        with self._lock:
            self._check_open()
            entry = self._topics.entry(service_topics(service)[1], type_name)
            return self._queue_locked(entry, data, log_time_ns, publish_time_ns, int(call_id))

    def _queue_locked(
        self,
        entry: Topic,
        data: bytes,
        log_time_ns: int | None,
        publish_time_ns: int | None,
        sequence: int | None,
    ) -> bool:
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        publish_time = log_time if publish_time_ns is None else int(publish_time_ns)
        if log_time < 0 or publish_time < 0:
            raise ValueError("MCAP times are unsigned nanoseconds since the epoch")
        sequence = entry.sequence + 1 if sequence is None else sequence
        item = ("message", entry.key, bytes(data), log_time, publish_time, sequence)
        if not self._sink.put_message(item, len(data)):
            return False
        entry.sequence = max(entry.sequence, sequence)
        self._message_count += 1
        return True

    def add_design_metadata(self, **fields: Any) -> dict[str, str]:
        """Write the ``parerr`` metadata record that makes the log self-describing.

        ``fields``: the keyword arguments of :func:`.design_record.design_metadata` (the design's
        YAML text, method, edge points, eps, ROS distribution ...); returns the record written.
        """
        record = design_metadata(**fields)
        self.add_metadata(DESIGN_METADATA_NAME, record)
        return record

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write an MCAP metadata record (e.g. the design and method a log was made with)."""
        with self._lock:
            self._check_open()
            self._sink.put_control(("metadata", name, {str(k): str(v) for k, v in data.items()}))

    def flush(self, timeout_s: float | None = None) -> bool:
        """Write what is queued, finish the current chunk and hand it to the operating system.

        Waits for the writer thread (at most ``timeout_s``); returns False on a timeout.
        """
        done = threading.Event()
        with self._lock:
            self._check_open()
            self._sink.put_control(("flush", done))
        return done.wait(timeout_s)

    def close(self) -> BaseException | None:
        """Write what is queued, finalize the file (last chunk, summary, footer) and close it.

        Returns None when the file is complete on disk, else the exception that stopped the
        writer or failed the finalization (e.g. ``OSError(ENOSPC)`` when the disk fills while
        the summary is written at shutdown): the caller reports it, as this method never
        raises a write error. Idempotent: every call returns the same value (also
        :attr:`error` afterwards).
        """
        self._finalizer()
        return self._sink.error

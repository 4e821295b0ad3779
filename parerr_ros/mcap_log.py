"""Write and read ROS 2 MCAP logs the way rosbag2's MCAP storage plugin does.

One job: turn ROS 2 message instances into an ``.mcap`` file that ``ros2 bag info/play``,
Foxglove/Lichtblick, ``rosbags`` and ``mcap-ros2-support`` open, and read such files back
(including files whose writer was killed). No ROS graph is needed: messages are serialized with
``rclpy.serialization`` (the same CDR bytes a publisher sends), definitions come from the
installed ``.msg``/``.srv`` files.

File format (checked against rosbag2's ``rosbag2_storage_mcap/src/mcap_storage.cpp`` and
``rosbag2_cpp/.../local_message_definition_source.cpp``, Humble, Jazzy and rolling branches):

- MCAP header profile ``ros2``; message encoding ``cdr`` (ROS 2 CDR with its 4-byte
  encapsulation header, exactly what ``serialize_message`` returns).
- One schema per type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the ``.msg`` file text,
  then each dependency (recursively, depth first, sorted, each once) preceded by ``"\\n"``, a line
  of 80 ``=`` and ``MSG: pkg/Type`` spelled as the field names it -- rosbag2's concatenation.
- Channel metadata ``offered_qos_profiles`` (a YAML list of QoS dicts) and ``topic_type_hash``
  (the ``RIHS01_...`` hash from the installed type description ``.json``, ``""`` when unknown).
  The QoS YAML uses the integer enum form (rosbag2 metadata version <= 8): Humble's rosbag2 only
  parses integers, Jazzy/Kilted auto-detect both forms and ``rosbags`` reads both, so this one
  form replays everywhere.
- ``log_time`` = receive time, ``publish_time`` = send time, both ns since the Unix epoch
  (rosbag2's ``recv_timestamp``/``send_timestamp``). ``sequence`` is a per-channel counter from
  1 (rosbag2 writes 0, which MCAP defines as "unset"; a counter is allowed and lets readers see
  the write order of messages with equal times).
- Chunks are uncompressed by default, as rosbag2 writes them.
- No ``rosbag2`` metadata record: rosbag2 reads MCAP files without one (Humble bags have none)
  and a hand-written ``BagMetadata`` YAML could only get out of step with rosbag2's schema.

Services: each service is logged as two plain topics, ``<service>/request`` typed
``<pkg>/srv/<Srv>_Request`` and ``<service>/response`` typed ``<pkg>/srv/<Srv>_Response``; a request
and its response carry the same MCAP ``sequence`` number (a per-service call counter), which
:func:`iter_service_calls` uses to pair them. The request is written when it arrives, so a call
that crashes the node is still in the log. Why not rosbag2's own convention (Jazzy+: topic
``<service>/_service_event``, type ``<pkg>/srv/<Srv>_Event``)? It was tried and fails the "two
independent readers" test: ``mcap-ros2-support`` (0.6.0, and its main branch in 2026) rejects any
type named ``*_Event`` ("invalid message name"; its vendored rosidl parser only allows the
``_Request``/``_Response`` suffixes), and rosbag2 itself stores the raw ``.srv`` text as the
schema of such topics (ros2/rosbag2#2365), which neither reader parses. ``_Request``/``_Response``
are real ROS 2 message types, so ``ros2 bag play`` can republish them, Foxglove shows them, and
``mcap-ros2-support`` decodes them. ``rosbags`` (0.11.9) has no notion of ``/srv/`` types: it
registers them under the normalised name ``pkg/srv/msg/<Srv>_Request``, so with rosbags
deserialize with ``reader.typestore.deserialize_cdr(raw, normalize_msgtype(conn.msgtype))``
(``rosbags.typesys.msg.normalize_msgtype``); ``reader.deserialize(raw, conn.msgtype)`` raises a
KeyError for these two topics (it would for any convention carrying service types).

A log is never left unreadable:

- :meth:`McapLogWriter.close` (also on ``with`` exit, garbage collection and interpreter exit)
  writes the summary and footer, so every reader can seek in the file.
- While writing, chunks are small (``chunk_size``) and a background thread finishes the current
  chunk and hands it to the operating system every ``flush_interval_s`` seconds, so if the
  process is killed (SIGKILL, OOM killer, a crash in native code) at most the last
  ``flush_interval_s`` of messages is lost; everything before sits in complete, CRC-checked
  chunks. (Flushed data survives the process, not a power cut: there is no fsync.)
- Such a file has no summary/footer. :func:`iter_messages` and :func:`read_log_info` then read it
  sequentially, stop at the first incomplete record and report how much they recovered
  (:class:`TruncatedLogWarning`, ``info["complete"]``/``info["problem"]``). To get a file that
  every tool (``ros2 bag``, rosbags, Foxglove) opens, run :func:`recover` (``mcap recover`` from
  the MCAP CLI does the same).

Reading API: :func:`read_log_info` (topics, types, counts, time span), :func:`iter_messages`
(messages deserialized into the real ROS 2 Python types) and :func:`iter_service_calls`
(requests paired with their responses). Messages come in file order, which is
log-time order whenever ``log_time_ns`` was left to default.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import struct
import sys
import threading
import time
import warnings
import weakref
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as _McapWriter

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_FLUSH_INTERVAL_S",
    "LoggedMessage",
    "McapLogWriter",
    "TruncatedLogWarning",
    "iter_messages",
    "message_definition",
    "read_log_info",
    "recover",
    "ServiceCall",
    "iter_service_calls",
    "message_class",
    "service_topics",
    "type_hash",
    "type_name_of",
]

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
DEFAULT_CHUNK_SIZE = 64 * 1024  # bytes; small so a killed writer loses little (rosbag2: 768 KiB)
DEFAULT_FLUSH_INTERVAL_S = 1.0  # max age of unflushed data [s]

_SEPARATOR = "=" * 80
# rosbag2's PRIMITIVE_TYPES plus wstring (rosbag2 would look for a "pkg/wstring" definition).
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)
_SERVICE_PARTS = ("_Request", "_Response", "_Event")
_COMPRESSION = {
    "none": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}
# Integer enum values of rmw's QoS policies (the same in Humble, Jazzy, Kilted).
_RELIABLE, _BEST_EFFORT = 1, 2
_TRANSIENT_LOCAL, _VOLATILE = 1, 2
_KEEP_LAST, _AUTOMATIC = 1, 1


class TruncatedLogWarning(UserWarning):
    """A log had no summary/footer (writer killed); only the complete chunks were read."""


class LoggedMessage(NamedTuple):
    """One message read back from a log (unpacks as a 5-tuple)."""

    topic: str
    type_name: str  # e.g. "geometry_msgs/msg/PoseStamped"
    log_time_ns: int
    publish_time_ns: int
    message: Any  # instance of the ROS 2 Python message class


# --------------------------------------------------------------------------------------------
# Type names, classes and definitions
# --------------------------------------------------------------------------------------------


def _split_type(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/T``, ``pkg/srv/T`` or ``pkg/T`` -> (pkg, "msg"|"srv", T)."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] in ("msg", "srv") and all(parts):
        return parts[0], parts[1], parts[2]
    if len(parts) == 2 and all(parts):
        # Two-part names are how .msg files refer to types; they name messages, except the
        # generated service parts, which only exist under srv/.
        kind = "srv" if parts[1].endswith(_SERVICE_PARTS) else "msg"
        return parts[0], kind, parts[1]
    raise ValueError(f"not a ROS 2 message type name: {type_name!r} (want 'pkg/msg/Type')")


def _normalize(type_name: str) -> str:
    pkg, kind, name = _split_type(type_name)
    return f"{pkg}/{kind}/{name}"


def type_name_of(message_or_class: Any) -> str:
    """ROS 2 type name (``pkg/msg/Type``, ``pkg/srv/Srv_Request``) of a message class/instance."""
    cls = message_or_class if isinstance(message_or_class, type) else type(message_or_class)
    module = cls.__module__.split(".")  # e.g. geometry_msgs.msg._pose_stamped
    if len(module) < 2 or module[1] not in ("msg", "srv"):
        raise TypeError(f"{cls!r} is not a generated ROS 2 message class")
    return f"{module[0]}/{module[1]}/{cls.__name__}"


def message_class(type_name: str) -> type:
    """Import the ROS 2 Python class of a type (``pkg/msg/T``, ``pkg/srv/Srv_Request`` ...)."""
    pkg, kind, name = _split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError) as exc:
        raise LookupError(f"ROS 2 type {type_name!r} is not importable: {exc}") from exc


def _share_dirs(pkg: str) -> list[Path]:
    """Candidate ``share/<pkg>`` directories: AMENT_PREFIX_PATH first (a sourced ROS install),
    then this interpreter's prefix (a venv holding ROS wheels sets no AMENT_PREFIX_PATH)."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / "share" / pkg
        if share not in seen and share.is_dir():
            seen.append(share)
    return seen


def _find_interface_file(pkg: str, kind: str, name: str, suffix: str) -> Path:
    for share in _share_dirs(pkg):
        path = share / kind / f"{name}{suffix}"
        if path.is_file():
            return path
    raise LookupError(
        f"no {kind}/{name}{suffix} for package {pkg!r} in AMENT_PREFIX_PATH or {sys.prefix}/share"
    )


def _service_base(name: str) -> tuple[str, str]:
    for part in _SERVICE_PARTS:
        if name.endswith(part) and len(name) > len(part):
            return name[: -len(part)], part
    raise LookupError(f"service type {name!r} is not one of <Srv>_Request/_Response/_Event")


def _own_definition(type_name: str) -> str:
    """The text of one type's own definition, without its dependencies."""
    pkg, kind, name = _split_type(type_name)
    if kind == "msg":
        return _find_interface_file(pkg, "msg", name, ".msg").read_text(encoding="utf-8")
    base, part = _service_base(name)
    if part == "_Event":
        # The message rosidl generates for service introspection (see rosidl's service event
        # definition); two-part names because mcap-ros2-support only accepts those.
        return (
            "service_msgs/ServiceEventInfo info\n"
            f"{pkg}/{base}_Request[<=1] request\n"
            f"{pkg}/{base}_Response[<=1] response\n"
        )
    lines = _find_interface_file(pkg, "srv", base, ".srv").read_text(encoding="utf-8").split("\n")
    try:
        cut = next(i for i, line in enumerate(lines) if line.strip() == "---")
    except StopIteration:
        raise LookupError(f"{pkg}/srv/{base}.srv has no '---' separator") from None
    if part == "_Request":
        return "\n".join(lines[:cut]) + "\n"
    return "\n".join(lines[cut + 1 :])


def _dependencies(text: str, pkg: str) -> list[str]:
    """Non-primitive field types of a definition, sorted, spelled as rosbag2 spells them
    (``pkg/Type`` as written, bare ``Type`` prefixed with the owning package)."""
    deps: set[str] = set()
    for raw in text.split("\n"):
        line = raw.strip()
        if not line or line.startswith("#") or line == "---":
            continue
        field_type = line.split()[0].split("[")[0].split("<=")[0]
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{pkg}/{field_type}")
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of a type, with its dependencies appended rosbag2-style.

    ``type_name`` is ``pkg/msg/Type`` (or ``pkg/Type``), or a service part
    ``pkg/srv/Srv_Request``, ``_Response``, ``_Event`` (the introspection message, synthesized:
    no file defines it). Raises :class:`LookupError` when a definition file is not installed.
    """
    seen = {_normalize(type_name)}

    def with_dependencies(name: str, depth: int) -> str:
        if depth <= 0:  # a cycle cannot happen in valid interfaces; do not loop on broken ones
            raise LookupError(f"dependency depth exceeded resolving {type_name!r}")
        text = _own_definition(name)
        for dep in _dependencies(text, _split_type(name)[0]):
            key = _normalize(dep)
            if key in seen:
                continue
            seen.add(key)
            text += f"\n{_SEPARATOR}\nMSG: {dep}\n" + with_dependencies(dep, depth - 1)
        return text

    return with_dependencies(type_name, 50)


def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type hash from the installed type description, or ``""`` if unknown
    (ROS 2 Humble installs none; rosbag2 then writes an empty ``topic_type_hash`` too)."""
    pkg, kind, name = _split_type(type_name)
    file_name = name if kind == "msg" else _service_base(name)[0]
    try:
        path = _find_interface_file(pkg, kind, file_name, ".json")
        hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    except (LookupError, OSError, ValueError):
        return ""
    full = f"{pkg}/{kind}/{name}"
    return next((h["hash_string"] for h in hashes if h.get("type_name") == full), "")


def service_topics(service: str) -> tuple[str, str]:
    """The two topics a service is logged on: ``(<service>/request, <service>/response)``."""
    service = service.rstrip("/")
    return f"{service}/request", f"{service}/response"


def _qos_yaml(depth: int, reliable: bool, transient_local: bool) -> str:
    """``offered_qos_profiles`` value, formatted like yaml-cpp's dump in rosbag2 (v8 ints).

    Durations 0/0 mean "middleware default", which is what an rclpy publisher offers unless set.
    """
    zero = "\n    sec: 0\n    nsec: 0"
    return (
        f"- history: {_KEEP_LAST}\n"
        f"  depth: {depth}\n"
        f"  reliability: {_RELIABLE if reliable else _BEST_EFFORT}\n"
        f"  durability: {_TRANSIENT_LOCAL if transient_local else _VOLATILE}\n"
        f"  deadline:{zero}\n"
        f"  lifespan:{zero}\n"
        f"  liveliness: {_AUTOMATIC}\n"
        f"  liveliness_lease_duration:{zero}\n"
        "  avoid_ros_namespace_conventions: false"
    )


def _library_string() -> str:
    try:
        from importlib.metadata import version

        ours = version("parerr_ros")
    except Exception:  # not installed as a distribution (e.g. run from a source tree)
        ours = "unknown"
    return f"parerr_ros {ours} mcap_log; {LIBRARY_IDENTIFIER}"


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class _Topic:
    channel_id: int
    type_name: str
    cls: type
    sequence: int = 0


class _Sink:
    """The open file, the MCAP writer and the periodic flusher.

    Separate from :class:`McapLogWriter` so that ``weakref.finalize`` and the flusher thread can
    reach it without keeping the writer object alive (an unclosed writer is then still finalized
    on garbage collection or at interpreter exit).
    """

    def __init__(
        self, stream: BinaryIO, writer: _McapWriter, lock: threading.Lock, interval_s: float
    ) -> None:
        self.stream = stream
        self.writer = writer
        self.lock = lock
        self.closed = False
        self.pending = False  # messages added since the last flush
        self._stop = threading.Event()
        # A thread, not a check in write(): the last messages before a quiet period must reach
        # the file too, without waiting for the next message.
        self._flusher = threading.Thread(
            target=self._flush_periodically, args=(interval_s,), name="mcap-log-flush", daemon=True
        )
        self._flusher.start()

    def _flush_periodically(self, interval_s: float) -> None:
        while not self._stop.wait(interval_s):
            with self.lock:
                if self.closed:
                    return
                if self.pending:
                    self.flush_locked()

    def flush_locked(self) -> None:
        self.writer.flush()  # finishes the chunk (if it has messages), flushes the stream
        self.pending = False

    def close(self) -> None:
        self._stop.set()
        with self.lock:
            if self.closed:
                return
            self.closed = True
            try:
                self.writer.finish()  # last chunk, summary (schemas, channels, stats, indexes)
            finally:
                self.stream.close()


class McapLogWriter:
    """Thread-safe ROS 2 MCAP writer (rosbag2-compatible).

    ``path``: the ``.mcap`` file; parent directories are created. An existing file is an error
    (:class:`FileExistsError`) unless ``overwrite=True``: silently replacing a previous run's log
    loses data. ``chunk_size`` [bytes] and ``flush_interval_s`` bound what a killed process loses
    (see the module docstring); ``compression`` is ``"none"`` (rosbag2's default), ``"zstd"`` or
    ``"lz4"``.

    All methods may be called from several threads (one lock serializes them). Use as a context
    manager or call :meth:`close`; an unclosed writer is closed at interpreter exit.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        compression: str = "none",
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}: {compression!r}")
        if chunk_size <= 0 or not flush_interval_s > 0:
            raise ValueError("chunk_size and flush_interval_s must be positive")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # "xb" makes the existence check and the creation one atomic step.
        stream = self.path.open("wb" if overwrite else "xb")
        try:
            writer = _McapWriter(
                stream,
                chunk_size=chunk_size,
                compression=_COMPRESSION[compression],
                enable_crcs=True,  # lets recovery tell a complete chunk from a torn one
            )
            writer.start(profile=PROFILE, library=_library_string())
            stream.flush()
        except BaseException:
            stream.close()
            raise
        self._lock = threading.Lock()
        self._sink = _Sink(stream, writer, self._lock, flush_interval_s)
        self._finalizer = weakref.finalize(self, self._sink.close)
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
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
        """Messages written so far."""
        return self._message_count

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics -> type names."""
        with self._lock:
            return {name: t.type_name for name, t in self._topics.items()}

    def _check_open(self) -> None:
        if self._sink.closed:
            raise ValueError(f"MCAP log {self.path} is closed")

    # -- writing -----------------------------------------------------------------------------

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
        nothing; with another type it raises :class:`ValueError`.
        """
        name = type_name_of(type_name) if isinstance(type_name, type) else _normalize(type_name)
        with self._lock:
            self._check_open()
            self._add_topic_locked(topic, name, qos_depth, reliable, transient_local)

    def _add_topic_locked(
        self, topic: str, type_name: str, qos_depth: int, reliable: bool, transient_local: bool
    ) -> _Topic:
        if (known := self._topics.get(topic)) is not None:
            if known.type_name != type_name:
                raise ValueError(f"topic {topic!r} is already logged as {known.type_name}")
            return known
        if not topic.startswith("/"):
            raise ValueError(f"topic names in a log are absolute: {topic!r}")
        cls = message_class(type_name)  # fail before writing anything for an unknown type
        writer = self._sink.writer
        if (schema_id := self._schemas.get(type_name)) is None:
            text = message_definition(type_name)
            schema_id = writer.register_schema(type_name, SCHEMA_ENCODING, text.encode("utf-8"))
            self._schemas[type_name] = schema_id
        channel_id = writer.register_channel(
            topic,
            MESSAGE_ENCODING,
            schema_id,
            {
                "offered_qos_profiles": _qos_yaml(qos_depth, reliable, transient_local),
                "topic_type_hash": type_hash(type_name),
            },
        )
        entry = _Topic(channel_id, type_name, cls)
        self._topics[topic] = entry
        return entry

    def write(
        self,
        topic: str,
        message: Any,
        log_time_ns: int | None = None,
        publish_time_ns: int | None = None,
    ) -> None:
        """Write one ROS 2 message instance.

        An unregistered topic is registered with the message's type and default QoS.
        ``log_time_ns`` (receive time) defaults to now, taken under the lock so that file order
        is time order; ``publish_time_ns`` (send time) defaults to ``log_time_ns``.
        """
        from rclpy.serialization import serialize_message  # heavy import, only when writing

        data = serialize_message(message)  # outside the lock: the expensive part
        with self._lock:
            self._check_open()
            entry = self._entry_locked(topic, message)
            self._write_locked(entry, data, log_time_ns, publish_time_ns, entry.sequence + 1)

    def _entry_locked(self, topic: str, message: Any) -> _Topic:
        entry = self._topics.get(topic)
        if entry is None:
            entry = self._add_topic_locked(topic, type_name_of(message), 10, True, False)
        if not isinstance(message, entry.cls):
            raise TypeError(
                f"topic {topic!r} is logged as {entry.type_name}, got {type(message)!r}"
            )
        return entry

    def _write_locked(
        self,
        entry: _Topic,
        data: bytes,
        log_time_ns: int | None,
        publish_time_ns: int | None,
        sequence: int,
    ) -> None:
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        publish_time = log_time if publish_time_ns is None else int(publish_time_ns)
        if log_time < 0 or publish_time < 0:
            raise ValueError("MCAP times are unsigned nanoseconds since the epoch")
        entry.sequence = max(entry.sequence, sequence)
        self._sink.writer.add_message(
            channel_id=entry.channel_id,
            log_time=log_time,
            data=data,
            publish_time=publish_time,
            sequence=sequence & 0xFFFFFFFF,  # uint32 on disk
        )
        self._message_count += 1
        self._sink.pending = True

    def write_request(
        self,
        service: str,
        request: Any,
        log_time_ns: int | None = None,
        publish_time_ns: int | None = None,
    ) -> int:
        """Log a service request on ``<service>/request``; returns its call id.

        Call this when the request arrives, and :meth:`write_response` with the returned id when
        the response is sent: the id is the MCAP ``sequence`` of both records (a per-service
        counter from 1), which is how :func:`iter_service_calls` pairs them.
        """
        from rclpy.serialization import serialize_message

        request_topic, response_topic = service_topics(service)
        data = serialize_message(request)
        with self._lock:
            self._check_open()
            entry = self._entry_locked(request_topic, request)
            answered = self._topics.get(response_topic)
            call_id = max(entry.sequence, answered.sequence if answered else 0) + 1
            self._write_locked(entry, data, log_time_ns, publish_time_ns, call_id)
            return call_id

    def write_response(
        self,
        service: str,
        call_id: int,
        response: Any,
        log_time_ns: int | None = None,
        publish_time_ns: int | None = None,
    ) -> None:
        """Log the response to the request that :meth:`write_request` numbered ``call_id``."""
        from rclpy.serialization import serialize_message

        data = serialize_message(response)
        with self._lock:
            self._check_open()
            entry = self._entry_locked(service_topics(service)[1], response)
            self._write_locked(entry, data, log_time_ns, publish_time_ns, int(call_id))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write an MCAP metadata record (e.g. the design and method a log was made with)."""
        with self._lock:
            self._check_open()
            self._sink.writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
            self._sink.pending = True

    def flush(self) -> None:
        """Finish the current chunk and hand everything to the operating system now."""
        with self._lock:
            self._check_open()
            self._sink.flush_locked()

    def close(self) -> None:
        """Finalize the file (last chunk, summary, footer) and close it. Idempotent."""
        self._finalizer()


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class _ScanResult:
    """What a sequential read learnt besides the messages."""

    profile: str = ""
    library: str = ""
    complete: bool = False  # footer reached
    problem: str | None = None
    schemas: dict[int, Schema] = dataclasses.field(default_factory=dict)
    channels: dict[int, Channel] = dataclasses.field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    message_count: int = 0


# What a truncated or torn file raises inside the mcap stream reader: EndOfFile/CRC errors
# (McapError, ValueError), short reads that break struct unpacking, or garbage lengths.
_READ_ERRORS = (McapError, ValueError, struct.error, EOFError, MemoryError, IndexError)


def _scan(path: str | os.PathLike[str], result: _ScanResult) -> Iterator[Message]:
    """Yield every Message record readable from the start of the file, in file order.

    Sequential on purpose: it is the one read path that works both for finalized files and for
    files whose writer died (no summary, no footer, possibly half a chunk at the end). Chunk CRCs
    are checked, so a torn last chunk is dropped instead of yielding garbage.
    """
    with open(path, "rb") as stream:
        reader = StreamReader(stream, validate_crcs=True, record_size_limit=1 << 32)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except _READ_ERRORS as exc:
                detail = f"{type(exc).__name__}: {exc}".rstrip(": ")
                result.problem = (
                    f"log {os.fspath(path)} is incomplete (summary/footer missing: the writer did "
                    f"not close it; {detail}); recovered {result.message_count} messages from "
                    "its complete chunks -- run parerr_ros.mcap_log.recover() (or "
                    "'mcap recover') to write a finalized copy"
                )
                return
            if isinstance(record, Message):
                result.message_count += 1
                yield record
            elif isinstance(record, Schema):
                result.schemas[record.id] = record
            elif isinstance(record, Channel):
                result.channels[record.id] = record
            elif isinstance(record, Metadata):
                result.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Header):
                if record.profile != PROFILE:
                    raise ValueError(f"{path}: MCAP profile {record.profile!r}, not 'ros2'")
                result.profile, result.library = record.profile, record.library
            elif isinstance(record, Footer):
                result.complete = True


def read_log_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Summary of a log: what ``ros2 bag info`` shows, plus whether the file is complete.

    Returns ``{"path", "profile", "library", "complete", "problem", "message_count", "start_ns",
    "end_ns", "duration_s", "metadata": {name: {key: value}},
    "topics": [{"topic", "type", "count", "first_ns", "last_ns",
    "message_encoding", "schema_encoding", "offered_qos_profiles", "topic_type_hash"}]}``, topics
    sorted by name (topics without messages have count 0 and ``None`` times).
    ``start_ns``/``end_ns`` are the first/last log times (``None`` for an empty log). For a file
    whose writer died, ``complete`` is False and ``problem`` says what was recovered (and a
    :class:`TruncatedLogWarning` is issued).
    """
    result = _ScanResult()
    stats: dict[int, list[int]] = {}  # channel id -> [count, first, last]
    for msg in _scan(path, result):
        entry = stats.get(msg.channel_id)
        if entry is None:
            stats[msg.channel_id] = [1, msg.log_time, msg.log_time]
        else:
            entry[0] += 1
            entry[1] = min(entry[1], msg.log_time)
            entry[2] = max(entry[2], msg.log_time)
    if result.problem:
        warnings.warn(result.problem, TruncatedLogWarning, stacklevel=2)
    topics = []
    for channel in result.channels.values():
        schema = result.schemas.get(channel.schema_id)
        count, first, last = stats.get(channel.id, [0, None, None])
        topics.append(
            {
                "topic": channel.topic,
                "type": schema.name if schema else "",
                "count": count,
                "first_ns": first,
                "last_ns": last,
                "message_encoding": channel.message_encoding,
                "schema_encoding": schema.encoding if schema else "",
                "offered_qos_profiles": channel.metadata.get("offered_qos_profiles", ""),
                "topic_type_hash": channel.metadata.get("topic_type_hash", ""),
            }
        )
    topics.sort(key=lambda t: t["topic"])
    firsts = [s[1] for s in stats.values()]
    lasts = [s[2] for s in stats.values()]
    start = min(firsts) if firsts else None
    end = max(lasts) if lasts else None
    return {
        "path": os.fspath(path),
        "profile": result.profile,
        "library": result.library,
        "complete": result.complete,
        "problem": result.problem,
        "message_count": result.message_count,
        "start_ns": start,
        "end_ns": end,
        "duration_s": (end - start) / 1e9 if start is not None and end is not None else 0.0,
        "topics": topics,
        "metadata": result.metadata,
    }


def _iter_decoded(
    path: str | os.PathLike[str], topics: Iterable[str] | None
) -> Iterator[tuple[str, str, Message, Any]]:
    """(topic, type_name, raw record, deserialized message) in file order, then the warning."""
    from rclpy.serialization import deserialize_message

    wanted = None if topics is None else set(topics)
    result = _ScanResult()
    targets: dict[int, tuple[str, str, type] | None] = {}
    for msg in _scan(path, result):
        if msg.channel_id not in targets:
            channel = result.channels.get(msg.channel_id)
            if channel is None:
                raise ValueError(f"{path}: message on unknown channel {msg.channel_id}")
            target = None
            if wanted is None or channel.topic in wanted:
                schema = result.schemas.get(channel.schema_id)
                if schema is None or channel.message_encoding != MESSAGE_ENCODING:
                    raise ValueError(f"{path}: topic {channel.topic} is not ROS 2 CDR")
                target = (channel.topic, schema.name, message_class(schema.name))
            targets[msg.channel_id] = target
        target = targets[msg.channel_id]
        if target is not None:
            topic, type_name, cls = target
            yield topic, type_name, msg, deserialize_message(msg.data, cls)
    if result.problem:
        warnings.warn(result.problem, TruncatedLogWarning, stacklevel=3)


def iter_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[LoggedMessage]:
    """Yield :class:`LoggedMessage` ``(topic, type_name, log_time_ns, publish_time_ns, message)``
    for each message (of ``topics`` if given), deserialized into the real ROS 2 Python class.

    File order (log-time order for logs written with default times). A file whose writer died
    yields what its complete chunks hold and then issues a :class:`TruncatedLogWarning`.
    Raises :class:`LookupError` for a type whose Python module is not installed.
    """
    for topic, type_name, record, message in _iter_decoded(path, topics):
        yield LoggedMessage(topic, type_name, record.log_time, record.publish_time, message)


class ServiceCall(NamedTuple):
    """One logged service call; ``response`` is None if none was logged (e.g. the node died)."""

    call_id: int
    request_time_ns: int | None
    request: Any
    response_time_ns: int | None
    response: Any


def iter_service_calls(path: str | os.PathLike[str], service: str) -> Iterator[ServiceCall]:
    """Pair the requests and responses a :class:`McapLogWriter` logged for ``service``.

    Yields :class:`ServiceCall` in call-id order. A request without response has
    ``response=None``; a response whose request is missing has ``request=None``.
    """
    request_topic, response_topic = service_topics(service)
    calls: dict[int, list[Any]] = {}
    for topic, _, record, message in _iter_decoded(path, [request_topic, response_topic]):
        call = calls.setdefault(record.sequence, [None, None, None, None])
        if topic == request_topic:
            call[0], call[1] = record.log_time, message
        else:
            call[2], call[3] = record.log_time, message
    for call_id in sorted(calls):
        yield ServiceCall(call_id, *calls[call_id])


def recover(
    path_in: str | os.PathLike[str], path_out: str | os.PathLike[str], *, overwrite: bool = False
) -> dict[str, Any]:
    """Copy every readable message of ``path_in`` into a finalized log at ``path_out``.

    For a log whose writer was killed: the copy keeps schemas, channels (with their QoS
    metadata), times and sequence numbers byte for byte, and has a summary and footer, so every
    tool opens it. Works on complete files too (a plain re-write). Returns
    ``{"message_count", "complete", "problem"}`` of the input.
    """
    if Path(path_in).resolve() == Path(path_out).resolve():
        raise ValueError("recover() writes a new file; path_out must differ from path_in")
    out_path = Path(path_out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    result = _ScanResult()
    with out_path.open("wb" if overwrite else "xb") as stream:
        writer = _McapWriter(
            stream, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.NONE
        )
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        started = False
        for msg in _scan(path_in, result):
            if not started:
                writer.start(profile=PROFILE, library=result.library or _library_string())
                started = True
            if msg.channel_id not in channel_ids:
                channel = result.channels[msg.channel_id]
                schema = result.schemas.get(channel.schema_id)
                if schema is not None and schema.id not in schema_ids:
                    schema_ids[schema.id] = writer.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                channel_ids[msg.channel_id] = writer.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schema_ids[schema.id] if schema is not None else 0,
                    dict(channel.metadata),
                )
            writer.add_message(
                channel_id=channel_ids[msg.channel_id],
                log_time=msg.log_time,
                data=msg.data,
                publish_time=msg.publish_time,
                sequence=msg.sequence,
            )
        if not started:
            writer.start(profile=PROFILE, library=result.library or _library_string())
        # Channels that never got a message are still worth keeping (they document the setup).
        for old_id, channel in result.channels.items():
            if old_id in channel_ids:
                continue
            schema = result.schemas.get(channel.schema_id)
            if schema is not None and schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            channel_ids[old_id] = writer.register_channel(
                channel.topic,
                channel.message_encoding,
                schema_ids[schema.id] if schema is not None else 0,
                dict(channel.metadata),
            )
        writer.finish()
    return {
        "message_count": result.message_count,
        "complete": result.complete,
        "problem": result.problem,
    }

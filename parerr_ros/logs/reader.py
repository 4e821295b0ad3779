"""Read ROS 2 MCAP logs back, including files whose writer was killed.

:func:`read_log_info` (topics, types, counts, time span: what ``ros2 bag info`` shows),
:func:`iter_messages` (messages deserialized into the real ROS 2 Python types, with
``rclpy.serialization``, imported when called) and :func:`iter_service_calls` (requests paired
with their responses). Messages come in file order, which is log-time order whenever
``log_time_ns`` was left to default.

Every file is read sequentially (:func:`scan_log`, over the bounded reader of :mod:`._scan`), so a
file without summary/footer (writer killed, or stopped by a write error) reads like any other.
Damaged chunks are skipped and the read goes on at the next intact one; the readers report what
they skipped (:class:`TruncatedLogWarning`, ``info["complete"]``/``info["problem"]``, the
counts in :class:`LogScan`). A file that is not MCAP, or holds a record or a chunk whose
decompressed content is over :data:`MAX_RECORD_BYTES` (128 MiB), is refused with a
:class:`LogFormatError` (a ValueError) before anything large is read or allocated. To
get a file that every tool (``ros2 bag``, rosbags, Foxglove) opens, run
:func:`~parerr_ros.logs.recover` (``mcap recover`` from the MCAP CLI does the same).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Iterable, Iterator
from typing import Any, NamedTuple

from mcap.records import Channel, Header, Message, Metadata, Schema

from ._records import LogFormatError
from ._scan import ScanReport, scan_records
from .types import MESSAGE_ENCODING, PROFILE, deserialize, message_class, service_topics


class TruncatedLogWarning(UserWarning):
    """A log was incomplete (writer killed) or damaged: only its intact chunks were read."""


class LoggedMessage(NamedTuple):
    """One message read back from a log (unpacks as a 5-tuple)."""

    topic: str
    type_name: str  # e.g. "geometry_msgs/msg/PoseStamped"
    log_time_ns: int
    publish_time_ns: int
    message: Any  # instance of the ROS 2 Python message class


@dataclasses.dataclass
class LogScan:
    """What a sequential read (:func:`scan_log`) learnt besides the messages.

    ``undecodable`` counts messages whose bytes did not deserialize (e.g. a malformed pose the
    node answered INVALID and logged as it came), ``orphans`` messages on a channel the log
    never defined (both skipped, not yielded by :func:`iter_messages`); ``scan`` holds the
    damage the file reader skipped (:class:`ScanReport`).
    """

    profile: str = ""
    library: str = ""
    complete: bool = False  # footer reached
    problem: str | None = None
    schemas: dict[int, Schema] = dataclasses.field(default_factory=dict)
    channels: dict[int, Channel] = dataclasses.field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    message_count: int = 0
    undecodable: int = 0
    orphans: int = 0
    scan: ScanReport = dataclasses.field(default_factory=ScanReport)

    @property
    def skipped(self) -> int:
        """Messages read from the file but not yielded (undecodable, or on unknown channels)."""
        return self.undecodable + self.orphans

    @property
    def lost_data(self) -> bool:
        """Whether damage inside the file was skipped, or messages could not be used."""
        return self.scan.lost_data or self.skipped > 0


def problem_text(path, result: LogScan) -> str | None:
    """One honest sentence on what the read did not get, or None for an intact, closed log."""
    scan = result.scan
    parts = []
    if scan.damaged_chunks:
        parts.append(
            f"{scan.damaged_chunks} damaged chunk(s) skipped "
            f"({scan.bytes_skipped - scan.tail_bytes} bytes: {'; '.join(scan.damage[:3])})"
        )
    if not scan.complete:
        if scan.tail_bytes:
            parts.append(
                f"no footer: the writer did not close it; its last {scan.tail_bytes} bytes are "
                "an unfinished record"
            )
        else:
            parts.append("no footer: the writer did not close it")
    if result.orphans:
        parts.append(f"{result.orphans} message(s) on channels the log never defines")
    if result.undecodable:
        parts.append(f"{result.undecodable} message(s) whose bytes do not deserialize")
    if not parts:
        return None
    return (
        f"log {os.fspath(path)}: "
        + "; ".join(parts)
        + f"; recovered {result.message_count} messages from its intact chunks"
        + (" -- run 'parerr log-recover' to write a finalized copy" if not scan.complete else "")
    )


def scan_log(path: str | os.PathLike[str], result: LogScan) -> Iterator[Message]:
    """Yield every intact Message record of the file, in file order; fill ``result``.

    Sequential on purpose: it is the one read path that works both for finalized files and for
    files whose writer died (no summary, no footer, possibly half a chunk at the end). Chunk CRCs
    are checked; a damaged chunk is skipped and the read goes on at the next intact one
    (:mod:`._scan`). Raises :class:`LogFormatError` (a ValueError) for a file that is not MCAP,
    has another profile, or holds a record or chunk over :data:`MAX_RECORD_BYTES`.
    """
    for record in scan_records(path, result.scan):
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
                raise LogFormatError(
                    f"{os.fspath(path)}: MCAP profile {record.profile[:40]!r}, not 'ros2'"
                )
            result.profile, result.library = record.profile, record.library
    result.complete = result.scan.complete
    result.problem = problem_text(path, result)


def read_log_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Summary of a log: what ``ros2 bag info`` shows, plus whether the file is complete.

    Returns ``{"path", "profile", "library", "complete", "problem", "message_count", "start_ns",
    "end_ns", "duration_s", "metadata": {name: {key: value}},
    "topics": [{"topic", "type", "count", "first_ns", "last_ns",
    "message_encoding", "schema_encoding", "offered_qos_profiles", "topic_type_hash"}]}``, topics
    sorted by name (topics without messages have count 0 and ``None`` times).
    ``start_ns``/``end_ns`` are the first/last log times (``None`` for an empty log). For a file
    whose writer died, ``complete`` is False; for a damaged one ``damaged_chunks``,
    ``bytes_skipped`` and ``orphan_messages`` (on channels never defined) count what was
    skipped; ``problem`` says it in one sentence (and a :class:`TruncatedLogWarning` is issued).
    Raises :class:`LogFormatError` (a ValueError) for a file refused as a whole.
    """
    result = LogScan()
    stats: dict[int, list[int]] = {}  # channel id -> [count, first, last]
    for msg in scan_log(path, result):
        entry = stats.get(msg.channel_id)
        if entry is None:
            stats[msg.channel_id] = [1, msg.log_time, msg.log_time]
        else:
            entry[0] += 1
            entry[1] = min(entry[1], msg.log_time)
            entry[2] = max(entry[2], msg.log_time)
    result.orphans = sum(
        entry[0] for channel_id, entry in stats.items() if channel_id not in result.channels
    )
    result.problem = problem_text(path, result)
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
        "damaged_chunks": result.scan.damaged_chunks,
        "bytes_skipped": result.scan.bytes_skipped,
        "orphan_messages": result.orphans,
        "start_ns": start,
        "end_ns": end,
        "duration_s": (end - start) / 1e9 if start is not None and end is not None else 0.0,
        "topics": topics,
        "metadata": result.metadata,
    }


def _iter_decoded(
    path: str | os.PathLike[str], topics: Iterable[str] | None, result: LogScan | None = None
) -> Iterator[tuple[str, str, Message, Any]]:
    """(topic, type_name, raw record, deserialized message) in file order, then the warning.

    Messages that do not deserialize, or sit on a channel not defined before them, are counted
    in ``result`` (``undecodable``, ``orphans``) and skipped: one hostile message must not end
    the read of everything after it.
    """
    wanted = None if topics is None else set(topics)
    result = LogScan() if result is None else result
    targets: dict[int, tuple[str, str, type] | None] = {}
    for msg in scan_log(path, result):
        if msg.channel_id not in targets:
            channel = result.channels.get(msg.channel_id)
            if channel is None:
                result.orphans += 1
                continue
            target = None
            if wanted is None or channel.topic in wanted:
                schema = result.schemas.get(channel.schema_id)
                if schema is None or channel.message_encoding != MESSAGE_ENCODING:
                    raise LogFormatError(f"{path}: topic {channel.topic} is not ROS 2 CDR")
                target = (channel.topic, schema.name, message_class(schema.name))
            targets[msg.channel_id] = target
        target = targets[msg.channel_id]
        if target is not None:
            topic, type_name, cls = target
            try:
                message = deserialize(msg.data, cls)
            except Exception:  # noqa: BLE001 - rclpy raises RMWError (and others) on bad CDR
                result.undecodable += 1
                continue
            yield topic, type_name, msg, message
    result.problem = problem_text(path, result)
    if result.problem:
        warnings.warn(result.problem, TruncatedLogWarning, stacklevel=3)


def iter_messages(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
    *,
    result: LogScan | None = None,
) -> Iterator[LoggedMessage]:
    """Yield :class:`LoggedMessage` ``(topic, type_name, log_time_ns, publish_time_ns, message)``
    for each message (of ``topics`` if given), deserialized into the real ROS 2 Python class.

    File order (log-time order for logs written with default times). A file whose writer died
    or that is damaged yields what its intact chunks hold and then issues a
    :class:`TruncatedLogWarning`. Messages whose bytes do not deserialize, or whose channel is
    not defined before them, are skipped and counted: pass a :class:`LogScan` as ``result`` to
    read the counts (``undecodable``, ``orphans``, ``scan``) afterwards.
    Raises :class:`LookupError` for a type whose Python module is not installed, and
    :class:`LogFormatError` (a ValueError) for a file refused as a whole.
    """
    for topic, type_name, record, message in _iter_decoded(path, topics, result):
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

"""Recovery: a finalized copy of a log whose writer was killed, or that is damaged.

:func:`recover` copies every intact message (and the schemas, channels and metadata records,
the design record included) into a new file with a summary and footer. The reader under it
(:mod:`._scan`) skips a damaged chunk and goes on at the next intact one, so one flipped bit
loses one chunk; what was lost is counted in the result.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from ._scan import scan_records
from .reader import LogScan, problem_text
from .types import PROFILE
from .writer import DEFAULT_CHUNK_SIZE, library_string


def recover(
    path_in: str | os.PathLike[str], path_out: str | os.PathLike[str], *, overwrite: bool = False
) -> dict[str, Any]:
    """Copy every intact message of ``path_in`` into a finalized log at ``path_out``.

    The copy keeps schemas, channels (with their QoS metadata), metadata records (the design
    record that ``parerr replay --verify`` uses), times and sequence numbers byte for byte, and
    has a summary and footer, so every tool opens it. Works on complete files too (a plain
    re-write). An existing ``path_out`` is an error unless ``overwrite``.

    Returns ``{"message_count", "complete", "problem", "damaged_chunks", "bytes_skipped",
    "tail_bytes", "orphan_messages", "lost"}`` of the input: messages copied, whether it had its
    footer, one sentence on what was not copied, damaged regions skipped, bytes skipped (of
    which ``tail_bytes`` are an unfinished record at the end of an unclosed log), messages on
    channels never defined before them (not copied), and ``lost`` = something inside the file
    (not only an unfinished tail) was not copied.

    Raises:
        LogFormatError (a ValueError): ``path_in`` is not MCAP, or holds a record or chunk over
            :data:`~parerr_ros.logs.MAX_RECORD_BYTES`; nothing is written then except an empty
            ``path_out`` that the caller removes (the CLI writes through a temporary file).
        OSError: ``path_out`` cannot be written (full or read-only disk).
    """
    if Path(path_in).resolve() == Path(path_out).resolve():
        raise ValueError("recover() writes a new file; path_out must differ from path_in")
    out_path = Path(path_out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    result = LogScan()
    with out_path.open("wb" if overwrite else "xb") as stream:
        copier = _Copier(
            McapWriter(
                stream,
                chunk_size=DEFAULT_CHUNK_SIZE,
                compression=CompressionType.NONE,
                enable_crcs=True,
            )
        )
        for record in scan_records(path_in, result.scan):
            if isinstance(record, Message):
                result.message_count += 1
                if not copier.message(record, result):
                    result.message_count -= 1
                    result.orphans += 1
            elif isinstance(record, Schema):
                result.schemas[record.id] = record
            elif isinstance(record, Channel):
                result.channels[record.id] = record
            elif isinstance(record, Metadata):
                copier.start(result)
                copier.writer.add_metadata(record.name, dict(record.metadata))
                result.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Header):
                result.profile, result.library = record.profile, record.library
        copier.start(result)
        # Channels that never got a message are still worth keeping (they document the setup).
        for old_id in result.channels:
            copier.channel(old_id, result)
        copier.writer.finish()
    result.complete = result.scan.complete
    scan = result.scan
    return {
        "message_count": result.message_count,
        "complete": result.complete,
        "problem": problem_text(path_in, result),
        "damaged_chunks": scan.damaged_chunks,
        "bytes_skipped": scan.bytes_skipped,
        "tail_bytes": scan.tail_bytes,
        "orphan_messages": result.orphans,
        "lost": scan.lost_data or result.orphans > 0,
    }


class _Copier:
    """The output writer, and the mapping of the input's schema/channel ids to the output's."""

    def __init__(self, writer: McapWriter) -> None:
        self.writer = writer
        self.started = False
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}

    def start(self, result: LogScan) -> None:
        if not self.started:
            self.writer.start(profile=PROFILE, library=result.library or library_string())
            self.started = True

    def channel(self, old_id: int, result: LogScan) -> int | None:
        """The output id of input channel ``old_id`` (registered on first use), None if unknown."""
        if old_id in self.channel_ids:
            return self.channel_ids[old_id]
        channel = result.channels.get(old_id)
        if channel is None:
            return None
        self.start(result)
        schema = result.schemas.get(channel.schema_id)
        if schema is not None and schema.id not in self.schema_ids:
            self.schema_ids[schema.id] = self.writer.register_schema(
                schema.name, schema.encoding, schema.data
            )
        self.channel_ids[old_id] = self.writer.register_channel(
            channel.topic,
            channel.message_encoding,
            self.schema_ids[schema.id] if schema is not None else 0,
            dict(channel.metadata),
        )
        return self.channel_ids[old_id]

    def message(self, record: Message, result: LogScan) -> bool:
        """Copy one message; False (not copied) when its channel is not defined before it."""
        channel_id = self.channel(record.channel_id, result)
        if channel_id is None:
            return False
        self.writer.add_message(
            channel_id=channel_id,
            log_time=record.log_time,
            data=record.data,
            publish_time=record.publish_time,
            sequence=record.sequence,
        )
        return True

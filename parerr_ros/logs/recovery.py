"""Recovery: a finalized copy of a log whose writer was killed (or stopped by a write error)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from .reader import LogScan, scan_log
from .types import PROFILE
from .writer import DEFAULT_CHUNK_SIZE, library_string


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
    result = LogScan()
    with out_path.open("wb" if overwrite else "xb") as stream:
        writer = McapWriter(stream, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.NONE)
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        started = False
        for msg in scan_log(path_in, result):
            if not started:
                writer.start(profile=PROFILE, library=result.library or library_string())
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
            writer.start(profile=PROFILE, library=result.library or library_string())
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

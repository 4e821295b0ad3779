"""MCAP records read from bytes, every length checked first (under :mod:`._scan`).

One record at a time: :class:`FieldReader` reads little-endian fields and refuses any length
beyond the bytes left (:class:`DamagedRecordError`); :func:`parse_record` turns a record's
content into the ``mcap.records`` object the readers use (Header, Schema, Channel, Message,
Metadata, Footer); :func:`chunk_records` checks a chunk (declared size within
:data:`MAX_RECORD_BYTES`, else :class:`LogLimitError`; lengths; CRC) and returns its records,
decompressing with an output bound of the declared size + 1 byte, in pieces. Where in the file
records are, and what to do with a damaged one, is :mod:`._scan`'s job.
"""

from __future__ import annotations

import io
import struct
import zlib

from mcap.records import Channel, Footer, Header, Message, Metadata, Schema

#: The largest record, and the largest decompressed chunk, that the readers accept [bytes]:
#: 128 MiB. The largest message the node logs is an ``ErrorMap`` of ``MAX_MAP_NODES``
#: (4,000,000) cells, about 68 MB; anything beyond the bound is refused
#: (:class:`LogLimitError`) before it is read or decompressed, so a hostile file costs at
#: most about twice this bound in memory.
MAX_RECORD_BYTES = 128 * 1024 * 1024

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = (
    0x01,
    0x02,
    0x03,
    0x04,
    0x05,
    0x06,
)
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
KNOWN_OPCODES = frozenset(range(0x01, 0x10))
FOOTER_LENGTH = 20
_PIECE = 1 << 20  # bytes decompressed per step


class LogFormatError(ValueError):
    """A log refused as a whole (not MCAP, wrong profile, a record over the size bound)."""


class NotMcapError(LogFormatError):
    """The file does not start with the MCAP magic."""


class LogLimitError(LogFormatError):
    """A record or a chunk's decompressed content is larger than :data:`MAX_RECORD_BYTES`."""


class DamagedRecordError(Exception):
    """A record that fails a check: the scan (:mod:`._scan`) skips it and resynchronizes."""


class FieldReader:
    """Little-endian fields from a bytes object, every length checked against what is left."""

    def __init__(self, data: bytes | memoryview, start: int = 0, end: int | None = None):
        self.data = data
        self.pos = start
        self.end = len(data) if end is None else end

    def take(self, n: int) -> bytes:
        if n < 0 or n > self.end - self.pos:
            raise DamagedRecordError(f"a field claims {n} bytes, {self.end - self.pos} left")
        out = bytes(self.data[self.pos : self.pos + n])
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        try:
            return self.take(self.u32()).decode("utf-8")
        except UnicodeDecodeError as error:
            raise DamagedRecordError(f"a string is not UTF-8 ({error})") from None

    def string_map(self) -> dict[str, str]:
        length = self._length()  # before self.pos is read: it moves past the length field
        inner = FieldReader(self.data, self.pos, self.pos + length)
        self.pos = inner.end
        out = {}
        while inner.pos < inner.end:
            key = inner.string()
            out[key] = inner.string()
        return out

    def _length(self) -> int:
        n = self.u32()
        if n > self.end - self.pos:
            raise DamagedRecordError(f"a map claims {n} bytes, {self.end - self.pos} left")
        return n

    def left(self) -> int:
        return self.end - self.pos


def parse_record(opcode: int, body: FieldReader):
    """One record's content (its length already checked) -> an mcap.records object or None."""
    if opcode == OP_HEADER:
        return Header(profile=body.string(), library=body.string())
    if opcode == OP_SCHEMA:
        schema_id, name, encoding = body.u16(), body.string(), body.string()
        return Schema(id=schema_id, name=name, encoding=encoding, data=body.take(body.u32()))
    if opcode == OP_CHANNEL:
        channel_id, schema_id = body.u16(), body.u16()
        topic, encoding = body.string(), body.string()
        return Channel(
            id=channel_id,
            schema_id=schema_id,
            topic=topic,
            message_encoding=encoding,
            metadata=body.string_map(),
        )
    if opcode == OP_MESSAGE:
        channel_id, sequence, log_time, publish_time = (
            body.u16(),
            body.u32(),
            body.u64(),
            body.u64(),
        )
        return Message(
            channel_id=channel_id,
            sequence=sequence,
            log_time=log_time,
            publish_time=publish_time,
            data=body.take(body.left()),
        )
    if opcode == OP_METADATA:
        return Metadata(name=body.string(), metadata=body.string_map())
    if opcode == OP_FOOTER:
        return Footer(
            summary_start=body.u64(), summary_offset_start=body.u64(), summary_crc=body.u32()
        )
    return None  # indexes, statistics, attachments, data end: not needed by the readers


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """A chunk's records, decompressed with an output bound of ``size + 1`` bytes.

    Read in pieces of at most :data:`_PIECE` bytes, so memory follows what the data really
    expands to (a lying size costs nothing until the output is there), never the declared size.
    """
    try:
        if compression == "":
            out = data
        elif compression == "zstd":
            import zstandard

            pieces, left = [], size + 1
            with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data)) as stream:
                while left > 0 and (piece := stream.read(min(left, _PIECE))):
                    pieces.append(piece)
                    left -= len(piece)
            out = b"".join(pieces)
        elif compression == "lz4":
            import lz4.frame

            decompressor = lz4.frame.LZ4FrameDecompressor()
            pieces, left, feed = [], size + 1, data
            while left > 0 and not decompressor.eof:
                piece = decompressor.decompress(feed, max_length=min(left, _PIECE))
                feed = b""
                if not piece and decompressor.needs_input:
                    break
                pieces.append(piece)
                left -= len(piece)
            out = b"".join(pieces)
        else:
            raise DamagedRecordError(f"unknown chunk compression {compression[:40]!r}")
    except DamagedRecordError:
        raise
    except Exception as error:  # noqa: BLE001 - zstd/lz4 raise their own types on bad input
        raise DamagedRecordError(
            f"{compression} data does not decompress ({type(error).__name__})"
        ) from None
    if len(out) != size:
        got = "more" if len(out) > size else str(len(out))
        raise DamagedRecordError(f"chunk decompresses to {got} bytes, declares {size}")
    return out


def chunk_records(body: FieldReader, where: int) -> list:
    """The records of a chunk, after every check passed (else :class:`DamagedRecordError`)."""
    body.u64(), body.u64()  # message start/end times
    size, crc, compression = body.u64(), body.u32(), body.string()
    if size > MAX_RECORD_BYTES:
        raise LogLimitError(
            f"chunk at byte {where} declares {size} decompressed bytes, over the readers' bound "
            f"of {MAX_RECORD_BYTES} bytes ({MAX_RECORD_BYTES >> 20} MiB): refused (a damaged "
            "or hostile file)"
        )
    compressed_length = body.u64()
    if compressed_length != body.left():
        raise DamagedRecordError(
            f"chunk's records claim {compressed_length} bytes, the record holds {body.left()}"
        )
    data = _decompress(compression, body.take(compressed_length), size)
    if crc != 0 and zlib.crc32(data) != crc:
        raise DamagedRecordError("chunk CRC mismatch")
    records, inner = [], FieldReader(data)
    while inner.left():
        opcode, length = inner.take(1)[0], inner.u64()
        if length > inner.left():
            raise DamagedRecordError(
                f"a record in the chunk claims {length} bytes, {inner.left()} left"
            )
        start = inner.pos
        if opcode in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
            record = parse_record(opcode, FieldReader(data, start, start + length))
            records.append(record)
        inner.pos = start + length
    return records

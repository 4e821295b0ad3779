"""A bounded, resynchronizing reader of MCAP records (private to :mod:`parerr_ros.logs`).

Why not ``mcap.stream_reader.StreamReader``: it trusts the file. It decompresses a chunk to
whatever size the compressed bytes expand to (a 265 kB zstd chunk became 1.6 GB), passes
attacker-chosen lengths to allocations (``OverflowError`` on a 2^63 length), raises the
decompressors' own exceptions (``ZstdError``), and stops at the first damaged record. This
reader:

- refuses a file that does not start with the MCAP magic (:class:`NotMcapError`);
- checks every length against the bytes left in the file (or chunk) before reading anything;
- refuses a record, or a chunk's decompressed content, larger than :data:`MAX_RECORD_BYTES`
  (:class:`LogLimitError`) before allocating it, and decompresses with an output bound (the
  chunk's declared size + 1 byte), so a chunk that lies about its size costs at most that;
- checks chunk CRCs; a chunk that fails any check is skipped whole and counted, and the reader
  resynchronizes on the next intact chunk (a CRC-checked chunk header found by scanning), the
  data-end record or the footer, so one flipped bit loses one chunk, not the rest of the log;
- reports what it skipped in a :class:`ScanReport` (chunks damaged, bytes skipped, whether the
  file simply ends where an unclosed writer stopped).

Records are returned as ``mcap.records`` objects (Header, Schema, Channel, Message, Metadata,
Footer), as the mcap library's reader returns them.
"""

from __future__ import annotations

import dataclasses
import io
import os
import re
import struct
import zlib
from collections.abc import Iterator
from typing import BinaryIO

from mcap.records import Channel, Footer, Header, Message, Metadata, Schema

MAGIC = b"\x89MCAP0\r\n"

#: The largest record, and the largest decompressed chunk, that the readers accept [bytes]:
#: 128 MiB. The largest message the node logs is an ``ErrorMap`` of ``MAX_MAP_NODES``
#: (4,000,000) cells, about 68 MB; anything beyond the bound is refused
#: (:class:`LogLimitError`) before it is read or decompressed, so a hostile file costs at
#: most about twice this bound in memory.
MAX_RECORD_BYTES = 128 * 1024 * 1024

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_METADATA, _DATA_END = 0x0C, 0x0F
_KNOWN_OPCODES = frozenset(range(0x01, 0x10))
_FOOTER_LENGTH = 20
_PIECE = 1 << 20  # bytes decompressed per step
_RESYNC_WINDOW = 1 << 20  # bytes searched per read while resynchronizing
# A record header whose length fits in 32 bits: opcode, 4 low length bytes, 4 zero bytes.
_CANDIDATE = re.compile(rb"(?=[\x02\x06\x0c\x0f][\x00-\xff]{4}\x00\x00\x00\x00)")


class LogFormatError(ValueError):
    """A log refused as a whole (not MCAP, wrong profile, a record over the size bound)."""


class NotMcapError(LogFormatError):
    """The file does not start with the MCAP magic."""


class LogLimitError(LogFormatError):
    """A record or a chunk's decompressed content is larger than :data:`MAX_RECORD_BYTES`."""


class _DamagedError(Exception):
    """A record that fails a check (internal: the reader skips it and resynchronizes)."""


@dataclasses.dataclass
class ScanReport:
    """What the scan met besides the records it returned."""

    complete: bool = False  # the footer was reached
    damaged_chunks: int = 0  # chunks (or other records) skipped as damaged
    bytes_skipped: int = 0  # bytes not read into any record
    damage: list[str] = dataclasses.field(default_factory=list)  # one line per damaged region
    unclosed_tail: bool = False  # no footer: the file ends where an unclosed writer stopped
    tail_bytes: int = 0  # bytes of an unfinished record at the end (part of bytes_skipped)

    @property
    def lost_data(self) -> bool:
        """True when damage inside the file (not only an unfinished tail) was skipped."""
        return self.damaged_chunks > 0


class _Bytes:
    """Little-endian fields from a bytes object, every length checked against what is left."""

    def __init__(self, data: bytes | memoryview, start: int = 0, end: int | None = None):
        self.data = data
        self.pos = start
        self.end = len(data) if end is None else end

    def take(self, n: int) -> bytes:
        if n < 0 or n > self.end - self.pos:
            raise _DamagedError(f"a field claims {n} bytes, {self.end - self.pos} left")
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
            raise _DamagedError(f"a string is not UTF-8 ({error})") from None

    def string_map(self) -> dict[str, str]:
        length = self._length()  # before self.pos is read: it moves past the length field
        inner = _Bytes(self.data, self.pos, self.pos + length)
        self.pos = inner.end
        out = {}
        while inner.pos < inner.end:
            key = inner.string()
            out[key] = inner.string()
        return out

    def _length(self) -> int:
        n = self.u32()
        if n > self.end - self.pos:
            raise _DamagedError(f"a map claims {n} bytes, {self.end - self.pos} left")
        return n

    def left(self) -> int:
        return self.end - self.pos


def _parse(opcode: int, body: _Bytes):
    """One record's content (its length already checked) -> an mcap.records object or None."""
    if opcode == _HEADER:
        return Header(profile=body.string(), library=body.string())
    if opcode == _SCHEMA:
        schema_id, name, encoding = body.u16(), body.string(), body.string()
        return Schema(id=schema_id, name=name, encoding=encoding, data=body.take(body.u32()))
    if opcode == _CHANNEL:
        channel_id, schema_id = body.u16(), body.u16()
        topic, encoding = body.string(), body.string()
        return Channel(
            id=channel_id,
            schema_id=schema_id,
            topic=topic,
            message_encoding=encoding,
            metadata=body.string_map(),
        )
    if opcode == _MESSAGE:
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
    if opcode == _METADATA:
        return Metadata(name=body.string(), metadata=body.string_map())
    if opcode == _FOOTER:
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
            raise _DamagedError(f"unknown chunk compression {compression[:40]!r}")
    except _DamagedError:
        raise
    except Exception as error:  # noqa: BLE001 - zstd/lz4 raise their own types on bad input
        raise _DamagedError(
            f"{compression} data does not decompress ({type(error).__name__})"
        ) from None
    if len(out) != size:
        got = "more" if len(out) > size else str(len(out))
        raise _DamagedError(f"chunk decompresses to {got} bytes, declares {size}")
    return out


def _chunk_records(body: _Bytes, where: int) -> list:
    """The records of a chunk, after every check passed (else :class:`_DamagedError`)."""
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
        raise _DamagedError(
            f"chunk's records claim {compressed_length} bytes, the record holds {body.left()}"
        )
    data = _decompress(compression, body.take(compressed_length), size)
    if crc != 0 and zlib.crc32(data) != crc:
        raise _DamagedError("chunk CRC mismatch")
    records, inner = [], _Bytes(data)
    while inner.left():
        opcode, length = inner.take(1)[0], inner.u64()
        if length > inner.left():
            raise _DamagedError(f"a record in the chunk claims {length} bytes, {inner.left()} left")
        start = inner.pos
        if opcode in (_SCHEMA, _CHANNEL, _MESSAGE):
            record = _parse(opcode, _Bytes(data, start, start + length))
            records.append(record)
        inner.pos = start + length
    return records


class _File:
    """The log file with its size; reads are bounded by what is left."""

    def __init__(self, stream: BinaryIO, size: int):
        self.stream, self.size = stream, size

    def read_at(self, offset: int, n: int) -> bytes:
        self.stream.seek(offset)
        return self.stream.read(max(0, min(n, self.size - offset)))


def _record_at(file: _File, pos: int) -> tuple[int, int, _Bytes]:
    """(opcode, end offset, content) of the record at ``pos``; _DamagedError if implausible."""
    head = file.read_at(pos, 9)
    if len(head) < 9:
        raise _DamagedError(f"{len(head)} bytes left, too few for a record")
    opcode, length = head[0], struct.unpack("<Q", head[1:])[0]
    if opcode not in _KNOWN_OPCODES:
        raise _DamagedError(f"unknown record type 0x{opcode:02x}")
    left = file.size - pos - 9
    if length > left:
        raise _DamagedError(f"record claims {length} bytes, {left} left in the file")
    if length > MAX_RECORD_BYTES:
        raise LogLimitError(
            f"record at byte {pos} is {length} bytes, over the readers' bound of "
            f"{MAX_RECORD_BYTES} bytes ({MAX_RECORD_BYTES >> 20} MiB): refused"
        )
    return opcode, pos + 9 + length, _Bytes(file.read_at(pos + 9, length))


def _records_at(file: _File, pos: int) -> tuple[int, list]:
    """The records the top-level record at ``pos`` yields, and where the next one starts."""
    opcode, end, body = _record_at(file, pos)
    if opcode == _CHUNK:
        return end, _chunk_records(body, pos)
    if opcode == _FOOTER and body.left() != _FOOTER_LENGTH:
        raise _DamagedError("footer of the wrong length")
    record = _parse(opcode, body)  # extra bytes after the known fields are allowed (MCAP)
    return end, [] if record is None else [record]


def _plausible_header(file: _File, pos: int) -> bool:
    if pos == file.size:
        return True
    head = file.read_at(pos, 9)
    return (
        len(head) == 9
        and head[0] in _KNOWN_OPCODES
        and struct.unpack("<Q", head[1:])[0] <= file.size - pos - 9
    )


def _resync(file: _File, start: int) -> int | None:
    """The first offset >= ``start`` where an intact record starts (None: none is left).

    Accepted: a chunk that passes every check (its CRC included; a chunk without CRC could be
    a lookalike inside damaged data), a data-end record followed by a plausible record, a
    footer that ends the file with the magic, a metadata record that parses exactly and is
    followed by a plausible record.
    """
    offset = start
    while offset < file.size:
        window = file.read_at(offset, _RESYNC_WINDOW + 8)
        for match in _CANDIDATE.finditer(window):
            if match.start() >= _RESYNC_WINDOW:
                break
            candidate = offset + match.start()
            opcode = window[match.start()]
            try:
                if opcode == _CHUNK:
                    crc = file.read_at(candidate + 9 + 24, 4)
                    if len(crc) == 4 and crc != b"\0\0\0\0":
                        _records_at(file, candidate)
                        return candidate
                elif opcode == _DATA_END:
                    end, _ = _records_at(file, candidate)
                    if end - candidate == 13 and _plausible_header(file, end):
                        return candidate
                elif opcode == _FOOTER:
                    end, _ = _records_at(file, candidate)
                    if end + len(MAGIC) == file.size and file.read_at(end, 8) == MAGIC:
                        return candidate
                elif opcode == _METADATA:
                    end, records = _records_at(file, candidate)
                    if records and _plausible_header(file, end):
                        return candidate
            except (_DamagedError, LogLimitError):
                continue
        offset += _RESYNC_WINDOW
    return None


def _summary_definitions(file: _File) -> list:
    """Schemas and channels of the summary section, [] when there is no intact footer."""
    footer_at = file.size - len(MAGIC) - 9 - _FOOTER_LENGTH
    if footer_at < len(MAGIC) or file.read_at(file.size - len(MAGIC), 8) != MAGIC:
        return []
    try:
        opcode, _, body = _record_at(file, footer_at)
        if opcode != _FOOTER:
            return []
        footer = _parse(opcode, body)
        pos, found = footer.summary_start, []
        if not len(MAGIC) <= pos < footer_at:
            return []
        while pos < footer_at:
            opcode, end, body = _record_at(file, pos)
            if opcode in (_SCHEMA, _CHANNEL):
                found.append(_parse(opcode, body))
            pos = end
        return found
    except (_DamagedError, LogLimitError):
        return []  # a damaged summary: the data section alone is read


def scan_records(path: str | os.PathLike[str], report: ScanReport) -> Iterator:
    """Yield the records of the file in file order, chunks opened; fill ``report``.

    Raises :class:`NotMcapError` (bad magic) and :class:`LogLimitError` (a record or chunk over
    :data:`MAX_RECORD_BYTES`); damage is skipped and reported, never raised.
    """
    with open(path, "rb") as stream:
        file = _File(stream, os.fstat(stream.fileno()).st_size)
        if file.read_at(0, len(MAGIC)) != MAGIC:
            raise NotMcapError(
                f"{os.fspath(path)} is not an MCAP file (its first bytes are not the MCAP magic)"
            )
        # The summary's schemas and channels first (when the footer is intact): they let the
        # messages of intact chunks be read even when the chunk defining their channel is lost.
        yield from _summary_definitions(file)
        pos = len(MAGIC)
        while pos < file.size:
            try:
                end, records = _records_at(file, pos)
            except _DamagedError as problem:
                found = _resync(file, pos + 1)
                skipped = (file.size if found is None else found) - pos
                report.bytes_skipped += skipped
                if found is None:
                    report.tail_bytes = skipped
                    report.unclosed_tail = True
                    report.damage.append(
                        f"byte {pos}: {problem}; nothing intact after it ({skipped} bytes)"
                    )
                    return
                report.damaged_chunks += 1
                report.damage.append(f"bytes {pos}-{found}: {problem} ({skipped} bytes skipped)")
                pos = found
                continue
            yield from records
            if records and isinstance(records[-1], Footer):
                report.complete = True
                return
            pos = end
        report.unclosed_tail = True  # ended on a record boundary without a footer

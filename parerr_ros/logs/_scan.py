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
Footer), as the mcap library's reader returns them. This module walks the file (where records
are, resynchronizing, the summary, the report); :mod:`._records` reads the bytes of one
record, a chunk's included.
"""

from __future__ import annotations

import dataclasses
import os
import re
import struct
from collections.abc import Iterator
from typing import BinaryIO

from mcap.records import Footer

from ._records import (
    FOOTER_LENGTH,
    KNOWN_OPCODES,
    MAX_RECORD_BYTES,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_METADATA,
    OP_SCHEMA,
    DamagedRecordError,
    FieldReader,
    LogLimitError,
    NotMcapError,
    chunk_records,
    parse_record,
)

MAGIC = b"\x89MCAP0\r\n"

_RESYNC_WINDOW = 1 << 20  # bytes searched per read while resynchronizing
# A record header whose length fits in 32 bits: opcode, 4 low length bytes, 4 zero bytes.
_CANDIDATE = re.compile(rb"(?=[\x02\x06\x0c\x0f][\x00-\xff]{4}\x00\x00\x00\x00)")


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


class _File:
    """The log file with its size; reads are bounded by what is left."""

    def __init__(self, stream: BinaryIO, size: int):
        self.stream, self.size = stream, size

    def read_at(self, offset: int, n: int) -> bytes:
        self.stream.seek(offset)
        return self.stream.read(max(0, min(n, self.size - offset)))


def _record_at(file: _File, pos: int) -> tuple[int, int, FieldReader]:
    """(opcode, end offset, content) of the record at ``pos``; DamagedRecordError if implausible."""
    head = file.read_at(pos, 9)
    if len(head) < 9:
        raise DamagedRecordError(f"{len(head)} bytes left, too few for a record")
    opcode, length = head[0], struct.unpack("<Q", head[1:])[0]
    if opcode not in KNOWN_OPCODES:
        raise DamagedRecordError(f"unknown record type 0x{opcode:02x}")
    left = file.size - pos - 9
    if length > left:
        raise DamagedRecordError(f"record claims {length} bytes, {left} left in the file")
    if length > MAX_RECORD_BYTES:
        raise LogLimitError(
            f"record at byte {pos} is {length} bytes, over the readers' bound of "
            f"{MAX_RECORD_BYTES} bytes ({MAX_RECORD_BYTES >> 20} MiB): refused"
        )
    return opcode, pos + 9 + length, FieldReader(file.read_at(pos + 9, length))


def _records_at(file: _File, pos: int) -> tuple[int, list]:
    """The records the top-level record at ``pos`` yields, and where the next one starts."""
    opcode, end, body = _record_at(file, pos)
    if opcode == OP_CHUNK:
        return end, chunk_records(body, pos)
    if opcode == OP_FOOTER and body.left() != FOOTER_LENGTH:
        raise DamagedRecordError("footer of the wrong length")
    record = parse_record(opcode, body)  # extra bytes after the known fields are allowed (MCAP)
    return end, [] if record is None else [record]


def _plausible_header(file: _File, pos: int) -> bool:
    if pos == file.size:
        return True
    head = file.read_at(pos, 9)
    return (
        len(head) == 9
        and head[0] in KNOWN_OPCODES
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
                if opcode == OP_CHUNK:
                    crc = file.read_at(candidate + 9 + 24, 4)
                    if len(crc) == 4 and crc != b"\0\0\0\0":
                        _records_at(file, candidate)
                        return candidate
                elif opcode == OP_DATA_END:
                    end, _ = _records_at(file, candidate)
                    if end - candidate == 13 and _plausible_header(file, end):
                        return candidate
                elif opcode == OP_FOOTER:
                    end, _ = _records_at(file, candidate)
                    if end + len(MAGIC) == file.size and file.read_at(end, 8) == MAGIC:
                        return candidate
                elif opcode == OP_METADATA:
                    end, records = _records_at(file, candidate)
                    if records and _plausible_header(file, end):
                        return candidate
            except (DamagedRecordError, LogLimitError):
                continue
        offset += _RESYNC_WINDOW
    return None


def _summary_definitions(file: _File) -> list:
    """Schemas and channels of the summary section, [] when there is no intact footer."""
    footer_at = file.size - len(MAGIC) - 9 - FOOTER_LENGTH
    if footer_at < len(MAGIC) or file.read_at(file.size - len(MAGIC), 8) != MAGIC:
        return []
    try:
        opcode, _, body = _record_at(file, footer_at)
        if opcode != OP_FOOTER:
            return []
        footer = parse_record(opcode, body)
        pos, found = footer.summary_start, []
        if not len(MAGIC) <= pos < footer_at:
            return []
        while pos < footer_at:
            opcode, end, body = _record_at(file, pos)
            if opcode in (OP_SCHEMA, OP_CHANNEL):
                found.append(parse_record(opcode, body))
            pos = end
        return found
    except (DamagedRecordError, LogLimitError):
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
            except DamagedRecordError as problem:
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

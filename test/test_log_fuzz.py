"""Mutation fuzzing of the MCAP reader, read_log_info and recover (issue 24).

Hypothesis mutates a small real log (bit flips, overwritten bytes, truncations, inflated
lengths at record headers, inserted bomb chunks). The only exception allowed out is the
documented refusal (``LogFormatError``, a ValueError with one line); memory stays bounded
(tracemalloc peak, which sees the decompressors' output buffers), and what is recovered is
never more than what was written. Bounded in time: max_examples and a per-example deadline.
"""

from __future__ import annotations

import struct
import tracemalloc
import warnings
from pathlib import Path

import pytest

pytest.importorskip("parerr_msgs")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from parerr_ros.logs import (  # noqa: E402
    MAX_RECORD_BYTES,
    LogFormatError,
    McapLogWriter,
    read_log_info,
    recover,
)
from parerr_ros.logs.reader import LogScan, scan_log  # noqa: E402

N_MESSAGES = 60


def _reference_log(folder: Path, compression: str) -> bytes:
    path = folder / f"ref-{compression}.mcap"
    with McapLogWriter(path, chunk_size=512, compression=compression) as log:
        log.add_metadata("parerr", {"design_yaml": "name: x\n", "method": "auto"})
        log.add_topic("/poses", "geometry_msgs/msg/Pose2D")
        for i in range(N_MESSAGES):
            # Pose2D CDR: 4-byte encapsulation header, three float64.
            log.write_serialized("/poses", b"\x00\x01\x00\x00" + struct.pack("<3d", i, -i, 0.5))
    return path.read_bytes()


_REFERENCES: dict[str, bytes] = {}


@pytest.fixture(scope="module", autouse=True)
def references(tmp_path_factory) -> None:
    """The undamaged logs, kept in a module dict (not a test argument: Hypothesis would
    print 60 kB of bytes with every failing example)."""
    folder = tmp_path_factory.mktemp("fuzz")
    _REFERENCES.update({kind: _reference_log(folder, kind) for kind in ("none", "zstd", "lz4")})


def _bomb(size: int, compression: str) -> bytes:
    """A chunk record declaring ``size`` decompressed bytes, holding a small stream of zeros
    that decompresses to far more than it declares when ``size`` is small."""
    import lz4.frame
    import zstandard

    zeros = bytes(4 << 20)
    payload = (
        zstandard.ZstdCompressor().compress(zeros)
        if compression == "zstd"
        else lz4.frame.compress(zeros)
    )
    body = struct.pack("<QQQI", 0, 0, size, 1) + struct.pack("<I", len(compression))
    body += compression.encode() + struct.pack("<Q", len(payload)) + payload
    return b"\x06" + struct.pack("<Q", len(body)) + body


mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 1 << 20), st.integers(0, 7)),
    st.tuples(st.just("overwrite"), st.integers(0, 1 << 20), st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("truncate"), st.integers(0, 1 << 20), st.just(0)),
    st.tuples(
        st.just("length"),
        st.integers(0, 1 << 20),
        st.sampled_from([1 << 63, 2**64 - 1, MAX_RECORD_BYTES + 1, 1 << 31, 0]),
    ),
    st.tuples(
        st.just("bomb"),
        st.integers(0, 1 << 20),
        st.sampled_from([(100, "zstd"), (100, "lz4"), (1 << 40, "zstd"), (1 << 30, "lz4")]),
    ),
)


def _mutate(data: bytes, mutations) -> bytes:
    out = bytearray(data)
    for kind, where, what in mutations:
        if not out:
            break
        at = where % len(out)
        if kind == "flip":
            out[at] ^= 1 << what
        elif kind == "overwrite":
            out[at : at + len(what)] = what
        elif kind == "truncate":
            del out[at:]
        elif kind == "length" and at + 9 <= len(out):
            out[at + 1 : at + 9] = struct.pack("<Q", what)
        elif kind == "bomb":
            out[at:at] = _bomb(*what)
    return bytes(out)


@settings(
    max_examples=200,
    deadline=2000,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,
)
@given(
    kind=st.sampled_from(["none", "zstd", "lz4"]),
    mutations=st.lists(mutation, min_size=1, max_size=3),
)
def test_damaged_logs_never_raise_anything_but_the_refusal(tmp_path_factory, kind, mutations):
    folder = tmp_path_factory.mktemp("case")
    damaged = folder / "damaged.mcap"
    damaged.write_bytes(_mutate(_REFERENCES[kind], mutations))
    recovered = None
    tracemalloc.start()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for action in (
                lambda: sum(1 for _ in scan_log(damaged, LogScan())),
                lambda: read_log_info(damaged),
                lambda: recover(damaged, folder / "fixed.mcap", overwrite=True),
            ):
                try:
                    recovered = action()
                except LogFormatError as refusal:
                    assert "\n" not in str(refusal)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # Bombs expand to 4 MiB here and the reference logs are 10 kB: a reader that trusted a
    # declared size would try up to 1 TiB, one that allocated it up to the 128 MiB bound.
    assert peak < 24 * 1024 * 1024, peak
    if isinstance(recovered, dict) and "lost" in recovered:  # recover() returned: its copy
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fixed = read_log_info(folder / "fixed.mcap")
        assert fixed["complete"] and fixed["message_count"] <= N_MESSAGES
        assert fixed["damaged_chunks"] == 0  # the copy is intact

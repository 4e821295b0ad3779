"""The log tools on damaged and hostile files, and self-describing logs (issues 24 and 21).

Files are damaged by hand (bit flips, truncations, lengths, bombs) at offsets found with the
mcap library's own reader, and the expectations are counted from what was written, never from
the tools' output. The CLI runs as a real process where exit status, time or memory matter.
"""

from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import pytest
import support

pytest.importorskip("rclpy")
pytest.importorskip("parerr_msgs")

from geometry_msgs.msg import PoseStamped  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402

from parerr_ros.accuracy import SinglePoseEvaluator, builtin_robots, load_design  # noqa: E402
from parerr_ros.cli.main import main as parerr_main  # noqa: E402
from parerr_ros.logs import (  # noqa: E402
    MAX_RECORD_BYTES,
    LogScan,
    McapLogWriter,
    iter_messages,
    read_log_info,
    recover,
)
from parerr_ros.ros.conversions import pose_error_from_message  # noqa: E402

POSE_TOPIC, ERROR_TOPIC = "/commanded_pose", "/parerr/pose_error"
N_POSES = 40
ROBOT = "paper-3prr"
ENV = {**os.environ, "PARERR_NO_NUMBA": "1"}
PARERR = [sys.executable, "-c", "from parerr_ros.cli.main import run; run()"]


def stamped(i: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_750_000_000 + i, 1000 * i
    msg.header.frame_id = "world"
    msg.pose.position.x, msg.pose.position.y = 0.002 * (i % 10), -0.001 * (i % 7)
    phi = 0.001 * i
    msg.pose.orientation.z, msg.pose.orientation.w = math.sin(phi / 2), math.cos(phi / 2)
    return msg


def write_node_like_log(path: Path, *, compression="none", skip=(), bad_bytes_at=None) -> int:
    """A log as the node writes it: design record, poses and their real answers.

    ``skip``: indices whose pose is not logged (its answer is); ``bad_bytes_at``: an index
    whose logged pose bytes are malformed (as the node logs a hostile raw pose). Returns the
    number of poses whose pose and answer are both logged and decodable.
    """
    design = load_design(ROBOT)
    evaluator = SinglePoseEvaluator(design, "auto", 21)
    with McapLogWriter(path, chunk_size=2048, compression=compression) as log:
        log.add_design_metadata(
            design_yaml=builtin_robots()[ROBOT].read_text(),
            method="auto",
            edge_points=21,
            eps=[1e-5] * 3,
            ros_distro="jazzy",
            robot=ROBOT,
            design_name=design.name,
            pose_type="PoseStamped",
        )
        log.add_topic(POSE_TOPIC, PoseStamped)
        log.add_topic(ERROR_TOPIC, "parerr_msgs/msg/PoseError")
        for i in range(N_POSES):
            pose = stamped(i)
            answer = pose_error_from_message(evaluator, pose)
            answer.header = pose.header
            if i == bad_bytes_at:
                log.write_serialized(POSE_TOPIC, b"\x00\x01\x00\x00\xff\xff\xff\x7f")
            elif i not in skip:
                log.write(POSE_TOPIC, pose)
            log.write(ERROR_TOPIC, answer)
    return N_POSES - len(skip) - (bad_bytes_at is not None)


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record, from the mcap library's summary."""
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


def messages_per_chunk(path: Path) -> list[int]:
    """Messages in each chunk (file order), by the chunks' log time ranges (times are unique)."""
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    with path.open("rb") as stream:
        times = [m.log_time for _, _, m in make_reader(stream).iter_messages()]
    return [sum(c.message_start_time <= t <= c.message_end_time for t in times) for c in indexes]


def run_cli(*args: str, timeout: float = 60) -> tuple[int, str, str, float, int]:
    """(exit status, stdout, stderr, seconds, peak RSS [kB]) of ``parerr ARGS`` as a process."""
    started = time.monotonic()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        process = subprocess.Popen([*PARERR, *args], stdout=out, stderr=err, text=True, env=ENV)
        code, peak_kb = support.wait_measuring_peak(process, timeout)
        assert code is not None, f"parerr {' '.join(args)} still running after {timeout} s"
        out.seek(0)
        err.seek(0)
        return code, out.read(), err.read(), time.monotonic() - started, peak_kb


def chunk_record(payload: bytes, declared_size: int, compression: str, crc: int = 0) -> bytes:
    body = struct.pack("<QQQI", 0, 0, declared_size, crc)
    body += struct.pack("<I", len(compression)) + compression.encode()
    body += struct.pack("<Q", len(payload)) + payload
    return b"\x06" + struct.pack("<Q", len(body)) + body


def insert_before_first_chunk(log: Path, out: Path, record: bytes) -> None:
    data = log.read_bytes()
    first = chunk_offsets(log)[0][0]
    out.write_bytes(data[:first] + record + data[first:])


@pytest.fixture(scope="module")
def good_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "good.mcap"
    write_node_like_log(path)
    return path


# ---------------------------------------------------------------------------- bombs


@pytest.fixture(scope="module")
def bombs(tmp_path_factory, good_log) -> dict[str, Path]:
    """zstd and lz4 chunks of 1 GiB of zeros (declared honestly: refused by the bound), and a
    zstd chunk that declares 1 kB but expands to 1 GiB (a lie: cut at 1 kB + 1)."""
    import lz4.frame
    import zstandard

    folder = tmp_path_factory.mktemp("bombs")
    size = 1 << 30
    compressor = zstandard.ZstdCompressor(level=1).compressobj()
    block = bytes(1 << 22)
    zstd_data = b"".join(compressor.compress(block) for _ in range(size // len(block)))
    zstd_data += compressor.flush()
    lz4_data = lz4.frame.compress(
        bytes(1 << 27), compression_level=0
    )  # 128 MiB, then declared 1 GiB
    made = {}
    for name, record in (
        ("zstd", chunk_record(zstd_data, size, "zstd")),
        ("lz4", chunk_record(lz4_data, size, "lz4")),
        ("zstd-lie", chunk_record(zstd_data, 1000, "zstd", crc=1)),
    ):
        made[name] = folder / f"{name}.mcap"
        insert_before_first_chunk(good_log, made[name], record)
    return made


@pytest.mark.parametrize("kind", ["zstd", "lz4"])
@pytest.mark.parametrize("command", ["log-info", "replay-verify", "log-recover"])
def test_a_decompression_bomb_is_refused_fast_in_bounded_memory(bombs, kind, command, tmp_path):
    args = {
        "log-info": ["log-info", str(bombs[kind])],
        "replay-verify": ["replay", str(bombs[kind]), "--verify"],
        "log-recover": ["log-recover", str(bombs[kind]), str(tmp_path / "fixed.mcap")],
    }[command]
    code, out, err, seconds, peak_kb = run_cli(*args)
    assert code == 2, out + err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert f"{MAX_RECORD_BYTES}" in err and "refused" in err, err
    assert seconds < 20, seconds
    assert peak_kb < 600 * 1024, peak_kb  # the bomb would take > 1 GiB
    assert not (tmp_path / "fixed.mcap").exists()
    assert not list(tmp_path.iterdir())  # no partial output either


def test_a_chunk_that_lies_about_its_size_is_skipped_not_expanded(bombs, good_log):
    code, out, err, seconds, peak_kb = run_cli("log-info", str(bombs["zstd-lie"]))
    assert code == 1, out + err  # damage reported
    assert "1 damaged chunk" in out and "Traceback" not in err, out + err
    assert peak_kb < 600 * 1024 and seconds < 20
    # Every message of the intact log is still read.
    assert f"{2 * N_POSES} messages" in out, out


# ---------------------------------------------------------------------------- damage


def test_a_flipped_bit_in_chunk_0_loses_only_chunk_0(good_log, tmp_path):
    offsets = chunk_offsets(good_log)
    per_chunk = messages_per_chunk(good_log)
    assert len(offsets) >= 4 and per_chunk[0] > 0
    data = bytearray(good_log.read_bytes())
    start, length = offsets[0]
    data[start + length - 20] ^= 0x10  # inside chunk 0's records: its CRC fails
    damaged = tmp_path / "flipped.mcap"
    damaged.write_bytes(bytes(data))
    fixed = tmp_path / "fixed.mcap"
    assert parerr_main(["log-recover", str(damaged), str(fixed)]) == 1  # something was lost
    got = read_log_info(fixed)
    assert got["message_count"] == 2 * N_POSES - per_chunk[0]
    assert got["complete"] and got["metadata"]["parerr"]["design_yaml"]  # design record kept
    with pytest.warns(UserWarning) as caught:
        info = read_log_info(damaged)
    # Skipped: chunk 0 and its message indexes, up to chunk 1.
    assert info["damaged_chunks"] == 1 and info["bytes_skipped"] == offsets[1][0] - start
    text = str(caught[0].message)
    assert "did not close" not in text  # the footer is there: not the writer's fault


def test_bad_magic_is_not_an_mcap_file(tmp_path):
    bogus = tmp_path / "notes.mcap"
    bogus.write_bytes(b"hello, this is not a log\n" * 100)
    for args in (["log-info", str(bogus)], ["log-recover", str(bogus), str(tmp_path / "x.mcap")]):
        code, out, err, _, _ = run_cli(*args)
        assert code == 2 and "not an MCAP file" in err and "Traceback" not in err, out + err
    assert not (tmp_path / "x.mcap").exists()


def test_a_length_of_2_63_and_a_message_before_its_channel(good_log, tmp_path):
    data = good_log.read_bytes()
    start = chunk_offsets(good_log)[0][0]
    huge = data[:start] + b"\x06" + struct.pack("<Q", 1 << 63) + data[start + 9 :]
    (tmp_path / "huge.mcap").write_bytes(huge)
    # A top-level message on channel 7 (never defined) before everything else.
    orphan = b"\x05" + struct.pack("<QHIQQ", 22 + 3, 7, 1, 1, 1) + b"abc"
    (tmp_path / "orphan.mcap").write_bytes(data[:start] + orphan + data[start:])
    for name in ("huge", "orphan"):
        code, out, err, _, _ = run_cli(
            "log-recover", str(tmp_path / f"{name}.mcap"), str(tmp_path / f"{name}-fixed.mcap")
        )
        assert code == 1 and "Traceback" not in err, out + err
        assert "LOST" in out
    assert "1 message(s) on undefined channels" in out
    assert read_log_info(tmp_path / "orphan-fixed.mcap")["message_count"] == 2 * N_POSES


def test_truncations_at_every_chunk_boundary_keep_the_complete_chunks(good_log, tmp_path):
    per_chunk = messages_per_chunk(good_log)
    for k, (start, length) in enumerate(chunk_offsets(good_log)[:4]):
        cut = tmp_path / f"cut{k}.mcap"
        cut.write_bytes(good_log.read_bytes()[: start + length // 2])
        result = recover(cut, tmp_path / f"fixed{k}.mcap")
        assert result["message_count"] == sum(per_chunk[:k])
        assert not result["lost"] and result["tail_bytes"] == length // 2  # killed writer


def test_recover_refuses_an_existing_output_and_leaves_nothing_on_failure(good_log, tmp_path):
    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"precious")
    assert parerr_main(["log-recover", str(good_log), str(existing)]) == 2
    assert existing.read_bytes() == b"precious"
    assert parerr_main(["log-recover", str(good_log), str(existing), "--force"]) == 0
    assert read_log_info(existing)["message_count"] == 2 * N_POSES
    readonly = tmp_path / "ro"
    readonly.mkdir()
    readonly.chmod(0o500)
    try:
        if os.access(readonly, os.W_OK):
            pytest.skip("running as a user who can write a read-only folder (root)")
        code, out, err, _, _ = run_cli("log-recover", str(good_log), str(readonly / "f.mcap"))
        assert code != 0 and "Traceback" not in err and err.count("\n") == 1, err
    finally:
        readonly.chmod(0o700)


def test_recover_on_a_full_disk_says_so_and_leaves_no_partial_file(good_log, tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=8k", "tmpfs", str(disk)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        code, out, err, _, _ = run_cli("log-recover", str(good_log), str(disk / "f.mcap"))
        assert code != 0 and "Traceback" not in err and "cannot write" in err, out + err
        assert err.count("\n") == 1 and list(disk.iterdir()) == []
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


# ---------------------------------------------------------------------------- verify


def test_verify_uses_the_stored_design_and_pairs_by_stamp(tmp_path):
    log = tmp_path / "run.mcap"
    write_node_like_log(log, skip={5})
    # The design file the log names is irrelevant: verify reads the text stored in the log.
    code, out, err, _, _ = run_cli("replay", str(log), "--verify")
    assert "verified 39 poses" in out and "0 differ" in out, out + err
    assert code == 1 and "1 answers without a logged commanded pose" in err, err


def test_verify_skips_and_counts_a_malformed_logged_pose(tmp_path):
    log = tmp_path / "hostile.mcap"
    write_node_like_log(log, bad_bytes_at=3)
    code, out, err, _, _ = run_cli("replay", str(log), "--verify")
    assert "Traceback" not in err and "RMWError" not in err, err
    assert "verified 39 poses" in out and "0 differ" in out, out
    assert code == 1 and "1 messages whose bytes do not deserialize" in err, err
    scan = LogScan()
    with pytest.warns(UserWarning):
        got = list(iter_messages(log, [POSE_TOPIC], result=scan))
    assert len(got) == N_POSES - 1 and scan.undecodable == 1


def test_a_recovered_log_still_verifies(good_log, tmp_path):
    fixed = tmp_path / "fixed.mcap"
    assert parerr_main(["log-recover", str(good_log), str(fixed)]) == 0
    assert parerr_main(["replay", str(fixed), "--verify"]) == 0


def test_log_info_prints_the_design_record(good_log, capsys):
    assert parerr_main(["log-info", str(good_log)]) == 0
    out = capsys.readouterr().out
    assert "design paper-3prr" in out and "ROS jazzy" in out and "edge points 21" in out
    assert "[1e-05, 1e-05, 1e-05]" in out and "design text stored" in out


# ---------------------------------------------------------------------------- writer


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_both_readers_decode_every_channel(tmp_path, compression):
    log = tmp_path / f"{compression}.mcap"
    write_node_like_log(log, compression=compression)
    with log.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    chunk_kinds = {c.compression for c in summary.chunk_indexes}
    assert chunk_kinds == ({""} if compression == "none" else {"zstd"})
    with log.open("rb") as stream:
        decoded = [
            (channel.topic, m)
            for _, channel, _, m in make_reader(
                stream, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages()
        ]
    poses = [m for topic, m in decoded if topic == POSE_TOPIC]
    assert [p.pose.position.x for p in poses] == [
        stamped(i).pose.position.x for i in range(N_POSES)
    ]
    assert sum(topic == ERROR_TOPIC for topic, _ in decoded) == N_POSES
    with AnyReader([log]) as reader:
        got = [
            reader.deserialize(raw, conn.msgtype)
            for conn, _, raw in reader.messages(connections=reader.connections)
        ]
    stamps = [m.header.stamp.nanosec for m in got]
    assert stamps.count(1000 * 7) == 2 and len(got) == 2 * N_POSES


class FailingAtClose:
    """A file that takes the data while running and fails (ENOSPC) once the summary comes."""

    def __init__(self, path: Path, budget: int):
        self.file, self.budget, self.written = path.open("wb"), budget, 0

    def write(self, data):
        if self.written + len(data) > self.budget:
            raise OSError(28, "No space left on device")
        self.written += len(data)
        return self.file.write(data)

    def tell(self):
        return self.written

    def flush(self):
        self.file.flush()

    def close(self):
        self.file.close()


def test_close_returns_the_error_of_a_disk_that_fills_at_shutdown(tmp_path):
    stream = FailingAtClose(tmp_path / "full.mcap", budget=4000)
    log = McapLogWriter(tmp_path / "full.mcap", stream=stream, chunk_size=1 << 20)
    log.add_topic(POSE_TOPIC, PoseStamped)
    for i in range(40):  # ~ 3 kB, held in the open chunk until close
        log.write(POSE_TOPIC, stamped(i))
    error = log.close()
    assert isinstance(error, OSError) and error.errno == 28
    assert log.close() is error and log.error is error  # idempotent
    good = McapLogWriter(tmp_path / "good.mcap")
    assert good.close() is None


def test_design_record_round_trip(good_log):
    recorded = read_log_info(good_log)["metadata"]["parerr"]
    assert recorded["design_yaml"] == builtin_robots()[ROBOT].read_text()
    assert recorded["method"] == "auto" and recorded["edge_points"] == "21"
    assert recorded["ros_distro"] == "jazzy" and recorded["parerr_version"]


def test_the_crc_checks_the_resync_relies_on(good_log):
    """Sanity of the fixture the damage tests use: every chunk of the writer carries a CRC."""
    data = good_log.read_bytes()
    for start, _ in chunk_offsets(good_log):
        assert struct.unpack("<I", data[start + 9 + 24 : start + 9 + 28])[0] != 0
    assert zlib.crc32(b"") == 0

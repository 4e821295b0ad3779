"""Hostile design and study files, run as a user would meet them: a real ``parerr`` process.

Each must end within seconds with exit status 2 and one line on stderr naming the file and the
reason, in bounded memory (the process's own peak RSS, VmHWM).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import support

from parerr_ros.accuracy.yaml_bounds import (
    MAX_YAML_DEPTH,
    MAX_YAML_NODES,
    YamlBoundsError,
    load_bounded_yaml,
    parse_bounded_yaml,
)

PARERR = Path(sys.executable).parent / "parerr"
TIME_LIMIT = 30.0  # s, generous for a loaded 2-core machine; the bombs ran for minutes
RSS_LIMIT = 400 * 1024  # KiB; an idle parerr process is ~100 MB, the bomb reached ~1 GB

#: Nine levels of nine aliases: 9^9 = 387 million strings once expanded, 500 bytes on disk.
BILLION_LAUGHS = "\n".join(
    [
        'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]',
        *(
            f"{name}: &{name} [{','.join(['*' + previous] * 9)}]"
            for previous, name in zip("abcdefgh", "bcdefghi", strict=True)
        ),
        "name: *i",
    ]
)


def run_parerr(*args: str, cwd: Path) -> tuple[int, str, int, float]:
    """(exit code, stderr, peak RSS [KiB] of the process and its children, seconds)."""
    env = {**os.environ, "PARERR_NO_NUMBA": "1"}
    started = time.monotonic()
    with open(cwd / "stderr.txt", "w+b") as stderr:
        process = subprocess.Popen(
            [str(PARERR), *args],
            cwd=cwd,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            stdin=subprocess.DEVNULL,
        )
        code, peak = support.wait_measuring_peak(process, TIME_LIMIT)
        if code is None:
            pytest.fail(f"parerr {' '.join(args)} still running after {TIME_LIMIT} s")
        process.returncode = code
        stderr.seek(0)
        text = stderr.read().decode(errors="replace")
    return process.returncode, text, peak, time.monotonic() - started


def assert_one_clear_line(code: int, stderr: str, peak: int, path: Path, *words: str) -> None:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert code == 2, stderr
    assert len(lines) == 1, stderr[:2000]
    assert str(path) in lines[0] or path.name in lines[0], lines[0]
    for word in words:
        assert word in lines[0], lines[0]
    assert "Traceback" not in stderr
    assert peak < RSS_LIMIT, f"peak RSS {peak / 1024:.0f} MB"


@pytest.fixture
def hostile(tmp_path):
    """Files a careful attacker would hand to --robot or as a study spec."""
    files = {
        "laughs": BILLION_LAUGHS,
        "deep": "name: " + "[" * 10_000 + "]" * 10_000 + "\n",
        "deep_block": "name:\n" + "- " * 10_000 + "x\n",
        "recursive": "name: &a [*a]\nlegs: &b [*b, *b, *b]\n",
        "many": "name: [" + ",".join(["0"] * 300_000) + "]\n",  # 600 kB, no alias
    }
    paths = {}
    for name, text in files.items():
        paths[name] = tmp_path / f"{name}.yaml"
        paths[name].write_text(text)
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    paths["fifo"] = fifo
    big = tmp_path / "big.yaml"
    big.write_bytes(b"# " + b"x" * 2_000_000 + b"\n")
    paths["big"] = big
    return paths


REASONS = {
    "laughs": "aliases are expanded",
    "deep": "nested deeper",
    "deep_block": "nested deeper",
    "recursive": "contains it",
    "many": f"more than {MAX_YAML_NODES} nodes",
    "fifo": "FIFO",
    "big": "larger than",
}


def test_billion_laughs_is_small_on_disk():
    assert len(BILLION_LAUGHS) < 600


@pytest.mark.parametrize("kind", sorted(REASONS))
def test_pose_refuses_a_hostile_design_file(hostile, tmp_path, kind):
    path = hostile[kind]
    code, stderr, peak, _ = run_parerr(
        "pose", "--robot", str(path), "--x", "0", "--y", "0", "--phi", "0", cwd=tmp_path
    )
    assert_one_clear_line(code, stderr, peak, path, REASONS[kind])


@pytest.mark.parametrize("kind", sorted(REASONS))
def test_study_refuses_a_hostile_spec_file(hostile, tmp_path, kind):
    path = hostile[kind]
    code, stderr, peak, _ = run_parerr(
        "study", str(path), "--out", str(tmp_path / "o"), cwd=tmp_path
    )
    assert_one_clear_line(code, stderr, peak, path, REASONS[kind])
    assert not (tmp_path / "o").exists()


def test_study_refuses_a_device_as_spec(tmp_path):
    code, stderr, peak, _ = run_parerr(
        "study", "/dev/zero", "--out", str(tmp_path / "o"), cwd=tmp_path
    )
    assert_one_clear_line(code, stderr, peak, Path("/dev/zero"), "device")


def test_study_refuses_a_hostile_base_design(hostile, tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        f"base: {hostile['laughs']}\nworkspace: {{step: 0.01}}\n"
        "parameters: [{family: base_radius, range: [0.3, 0.4]}]\n"
    )
    code, stderr, peak, _ = run_parerr(
        "study", str(spec), "--out", str(tmp_path / "o"), cwd=tmp_path
    )
    assert code == 2, stderr
    assert len(stderr.strip().splitlines()) == 1, stderr[:2000]
    assert "aliases are expanded" in stderr and "base" in stderr
    assert peak < RSS_LIMIT


# ------------------------------------------------------------------ the loader itself


def test_loader_counts_expanded_aliases_not_only_aliases():
    # 20 aliases, but 1,000 leaves once expanded
    text = "a: &a [1,1,1,1,1,1,1,1,1,1]\n"
    text += "b: &b [" + ",".join(["*a"] * 10) + "]\n"
    text += "c: [" + ",".join(["*b"] * 10) + "]\n"
    assert len(parse_bounded_yaml(text)["c"]) == 10  # within the default bounds
    with pytest.raises(YamlBoundsError, match="aliases are expanded"):
        parse_bounded_yaml(text, max_nodes=1000)
    with pytest.raises(YamlBoundsError, match="more than 19 aliases"):
        parse_bounded_yaml(text, max_aliases=19)


def test_loader_depth_bound_is_exact():
    inside = "[" * MAX_YAML_DEPTH + "]" * MAX_YAML_DEPTH
    assert parse_bounded_yaml(inside) is not None
    with pytest.raises(YamlBoundsError, match=f"nested deeper than {MAX_YAML_DEPTH}"):
        parse_bounded_yaml("[" + inside + "]")


def test_loader_reads_an_ordinary_design_like_safe_load(tmp_path):
    import yaml

    from parerr_ros.accuracy import builtin_robots

    for path in builtin_robots().values():
        assert load_bounded_yaml(path) == yaml.safe_load(path.read_text())
    legs = "leg: &leg {type: RPR, base: [0, 0]}\nlegs: [*leg, *leg, *leg]\n"
    assert parse_bounded_yaml(legs)["legs"][2] == {"type": "RPR", "base": [0, 0]}


def test_loader_refuses_a_file_that_is_not_regular(tmp_path):
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    started = time.monotonic()
    with pytest.raises(YamlBoundsError, match="FIFO"):
        load_bounded_yaml(fifo)
    with pytest.raises(YamlBoundsError, match="folder"):
        load_bounded_yaml(tmp_path)
    with pytest.raises(YamlBoundsError, match="device"):
        load_bounded_yaml("/dev/null")
    assert time.monotonic() - started < 5.0


def test_messages_quote_a_huge_shared_structure_briefly():
    from parerr_ros.accuracy import DesignError, design_from_mapping

    leaf = ["lol"] * 9
    for _ in range(9):  # what the bomb builds: 9^10 strings if printed in full
        leaf = [leaf] * 9
    started = time.monotonic()
    with pytest.raises(DesignError) as caught:
        design_from_mapping({"name": leaf, "eps": leaf, "legs": [leaf] * 3, "orientations": leaf})
    assert time.monotonic() - started < 5.0
    assert len(str(caught.value)) < 2000
    assert "name: must be a non-empty string (got [[[" in str(caught.value)


@pytest.mark.parametrize("kind", ["laughs", "deep", "fifo"])
def test_node_refuses_a_hostile_design_file(hostile, tmp_path, kind):
    # the node loads its robot parameter with load_design, as the CLI does
    node = PARERR.parent / "parerr_node"
    env = {**os.environ, "PARERR_NO_NUMBA": "1", "ROS_DOMAIN_ID": str(40 + os.getpid() % 50)}
    with open(tmp_path / "node-stderr.txt", "w+b") as stderr:
        process = subprocess.Popen(
            [str(node), "--ros-args", "-p", f"robot:={hostile[kind]}"],
            cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=stderr,
        )  # fmt: skip
        code, peak = support.wait_measuring_peak(process, TIME_LIMIT)
        if code is None:
            pytest.fail(f"parerr_node on {kind} still running after {TIME_LIMIT} s")
        stderr.seek(0)
        text = stderr.read().decode(errors="replace")
    assert code == 2, text
    assert "Traceback" not in text and REASONS[kind] in text, text
    assert len(text.strip().splitlines()) <= 3, text
    assert peak < RSS_LIMIT

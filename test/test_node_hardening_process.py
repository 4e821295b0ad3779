"""parerr_node as a process under the hardening of issue 24: Ctrl-C at every moment of
start-up, dropped poses counted while the node is stopped (SIGSTOP), params files refused
before rclpy reads them, configuration mistakes refused by name, ``--help``."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from support import NODE, write_params

pytestmark = pytest.mark.process

INTERRUPTED_LINE = "parerr_node: interrupted during start-up"


def _node(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [str(NODE), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _start_up_seconds(params: Path) -> float:
    """Seconds from launch to the node's start-up INFO line (one run)."""
    started = time.monotonic()
    process = _node("--ros-args", "--params-file", str(params))
    try:
        for line in process.stderr:
            if "PoseStamped on" in line:
                return time.monotonic() - started
        raise AssertionError(f"node exited before its start-up line: {process.wait()}")
    finally:
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=30)


def test_every_sigint_during_and_right_after_start_up_ends_cleanly(tmp_path):
    """20 SIGINTs aimed over the whole start-up window and just after it: each ends in exit
    130 with the one documented line, or exit 0 (a clean shutdown), within a few seconds;
    never a traceback, never a lost signal."""
    params = write_params(tmp_path / "params.yaml", robot="paper-3prr")
    window = _start_up_seconds(params)
    outcomes = []
    for attempt in range(20):
        # 16 from 0.4 s (before that the interpreter is still starting: a SIGINT there is
        # Python's own "Fatal Python error", before any parerr code runs) to the end of the
        # measured start-up; 4 at 0-0.3 s after the INFO line itself (the start-up of one run
        # can differ from the measured one by more than that on a loaded machine).
        after_line = attempt >= 16
        process = _node("--ros-args", "--params-file", str(params))
        head = ""
        if after_line:
            for line in process.stderr:
                head += line
                if "PoseStamped on" in line:
                    break
            delay = 0.1 * (attempt - 16)
        else:
            delay = 0.4 + (window - 0.4) * attempt / 15
        when = f"{delay:.2f} s" + (" after the INFO line" if after_line else "")
        time.sleep(delay)
        process.send_signal(signal.SIGINT)
        try:
            _, stderr = process.communicate(timeout=10)
            stderr = head + stderr
        except subprocess.TimeoutExpired:
            process.kill()
            _, stderr = process.communicate()
            pytest.fail(f"SIGINT at {when} lost (no exit within 10 s): {stderr}")
        if "Fatal Python error" in stderr and "parerr_ros" not in stderr:
            # CPython's own initialisation interrupted (site import, the ROS wheels' .pth
            # re-exec), before any parerr code runs: what CPython does there is not ours
            outcomes.append(process.returncode)
            continue
        assert "Traceback" not in stderr, f"SIGINT at {when}:\n{stderr}"
        if process.returncode == -signal.SIGINT and not stderr:
            # On a loaded machine the interpreter itself may not be up yet (no handler of
            # Python's, let alone parerr's): the signal's default action ends the process,
            # status 130 in a shell, before it opened anything.
            outcomes.append(process.returncode)
            continue
        assert process.returncode in (0, 130), f"SIGINT at {when}:\n{stderr}"
        if process.returncode == 130:
            assert stderr.strip().splitlines()[-1] == INTERRUPTED_LINE, stderr
        outcomes.append(process.returncode)
    # The aim covered both phases (else the test proves less than it says).
    assert 130 in outcomes and 0 in outcomes, outcomes


@pytest.mark.parametrize("after_ms", [0, 0, 0, 1, 2, 3, 5, 8, 12, 20])
def test_sigint_at_the_end_of_start_up_ends_cleanly(tmp_path, after_ms):
    """SIGINT aimed at the end of start-up: ``after_ms`` after the node's start-up INFO line
    (its set-up done; the executor not yet spinning, or just started)."""
    params = write_params(tmp_path / "params.yaml", robot="paper-3prr")
    process = _node("--ros-args", "--params-file", str(params))
    lines = []
    for line in process.stderr:
        lines.append(line)
        if "PoseStamped on" in line:
            break
    time.sleep(after_ms / 1000)
    process.send_signal(signal.SIGINT)
    try:
        _, rest = process.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail(f"SIGINT {after_ms} ms after start-up lost: {process.communicate()[1]}")
    stderr = "".join(lines) + rest
    assert "Traceback" not in stderr, stderr
    assert process.returncode in (0, 130), stderr
    if process.returncode == 130:
        assert stderr.strip().splitlines()[-1] == INTERRUPTED_LINE, stderr


def _refused(*args: str, timeout: float = 20) -> str:
    """Run the node on ``args``; it must exit 2 within ``timeout`` s with one stderr line,
    no traceback: that line."""
    process = _node(*args)
    started = time.monotonic()
    try:
        _, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail(f"parerr_node {' '.join(args)} still running after {timeout} s")
    assert process.returncode == 2, stderr
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert time.monotonic() - started < timeout
    return lines[0]


def test_a_fifo_as_params_file_is_refused_in_seconds(tmp_path):
    fifo = tmp_path / "params.yaml"
    os.mkfifo(fifo)
    line = _refused("--ros-args", "--params-file", str(fifo), timeout=15)
    assert str(fifo) in line and "FIFO" in line


def test_hostile_params_files_are_refused_before_rcl_reads_them(tmp_path):
    laughs = tmp_path / "laughs.yaml"
    rows = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    rows += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    laughs.write_text("\n".join(rows) + "\nparerr:\n  ros__parameters:\n    robot: *a8\n")
    assert "alias" in _refused("--ros-args", "--params-file", str(laughs))
    large = tmp_path / "large.yaml"
    large.write_text("parerr:\n  ros__parameters:\n" + "    # padding\n" * 200_000)
    assert "larger than" in _refused("--ros-args", "--params-file", str(large))
    assert "/dev/zero" in _refused("--ros-args", "--params-file", "/dev/zero")


def test_a_params_file_with_no_entry_for_the_node_is_refused_by_name(tmp_path):
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("parerr_node:\n  ros__parameters:\n    robot: paper-3rpr\n")
    line = _refused("--ros-args", "--params-file", str(wrong))
    assert "no entry for node /parerr" in line and "parerr_node:" in line
    other_namespace = tmp_path / "other.yaml"
    other_namespace.write_text("/stage/parerr:\n  ros__parameters:\n    robot: paper-3rpr\n")
    assert "no entry" in _refused("--ros-args", "--params-file", str(other_namespace))


@pytest.mark.parametrize(
    "args",
    [
        ("--ros-args", "-p", "robt:=paper-3rpr", "-p", "mcap_pth:=x.mcap"),
        ("--ros-args", "--params-file", "{file}"),
    ],
)
def test_unknown_parameter_names_are_refused_by_name(tmp_path, args):
    typo = write_params(tmp_path / "typo.yaml", robt="paper-3rpr", mcap_pth="x.mcap")
    line = _refused(*(str(typo) if arg == "{file}" else arg for arg in args))
    assert "robt (did you mean robot?)" in line and "mcap_pth (did you mean mcap_path?)" in line


def test_strict_false_turns_the_refusals_into_warnings_and_the_node_starts(tmp_path):
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("parerr_node:\n  ros__parameters:\n    robot: paper-3rpr\n")
    process = _node("--ros-args", "--params-file", str(wrong), "-p", "strict:=false")
    lines = []
    for line in process.stderr:
        lines.append(line)
        if "PoseStamped on" in line:
            break
    process.send_signal(signal.SIGINT)
    _, rest = process.communicate(timeout=30)
    assert process.returncode in (0, 130), "".join(lines) + rest  # 130: SIGINT before the spin
    assert lines[0].startswith("parerr_node: warning: params file") and "no entry" in lines[0]
    assert "paper-3prr" in lines[-1]  # the defaults: the file's entry was not for this node
    # The name the checks match entries against is the node's real name.
    from parerr_ros.ros.parameters import NODE_NAME

    assert f"[{NODE_NAME}]:" in lines[-1]


def test_a_wildcard_entry_with_other_nodes_parameters_is_only_warned_about(tmp_path):
    shared = tmp_path / "shared.yaml"
    shared.write_text("/**:\n  ros__parameters:\n    use_sim_time: false\n    rate: 5\n")
    process = _node("--ros-args", "--params-file", str(shared))
    first = process.stderr.readline()
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=30)
    assert first.startswith("parerr_node: warning:") and "rate" in first, first


def test_ros_arguments_without_ros_args_are_refused_with_the_fix():
    line = _refused("-p", "robot:=paper-3rpr")
    assert "--ros-args -p robot:=paper-3rpr" in line


def test_help_prints_every_parameter_with_its_default_and_exits_0():
    from parerr_ros.ros.parameters import PARAMETERS

    done = subprocess.run([str(NODE), "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stderr == ""
    for name, (default, _) in PARAMETERS.items():
        assert f"  {name} ({default!r}" in done.stdout, name
    assert "[m]" in done.stdout and "[rad]" in done.stdout and "range" in done.stdout


def test_design_unit_warnings_are_logged_at_start_up_and_the_node_runs(tmp_path):
    """A design whose orientations look like degrees (10 > 2 pi): one WARN line naming the
    field, and the node starts on it."""
    source = Path(__file__).parent / "data" / "synthetic_edge_ori.yaml"
    lines = source.read_text().splitlines()
    at = lines.index("orientations:")
    design = tmp_path / "degrees.yaml"
    design.write_text("\n".join([*lines[: at + 1], "- 0.0", "- 10.0"]) + "\n")
    process = _node("--ros-args", "-p", f"robot:={design}")
    seen = []
    for line in process.stderr:
        seen.append(line)
        if "PoseStamped on" in line:
            break
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=30)
    warned = [line for line in seen if "WARN" in line and "orientations" in line]
    assert len(warned) == 1 and "robot:" in warned[0], "".join(seen)
    assert "PoseStamped on" in seen[-1], "".join(seen)


@pytest.mark.parametrize(
    ("pose_topic", "pose_type"), [("stage/commanded", "PoseStamped"), ("/cell/cmd", "Pose2D")]
)
def test_demo_publishes_on_the_params_files_pose_topic(tmp_path, pose_topic, pose_type):
    params = write_params(
        tmp_path / "remapped.yaml", robot="paper-3prr", pose_topic=pose_topic, pose_type=pose_type
    )
    log = tmp_path / "demo.mcap"
    command = [str(NODE.parent / "parerr"), "demo", "--params", str(params), "--log", str(log)]
    done = subprocess.run(
        [*command, "--map-resolution", "0.02"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "6 PoseError messages for 6 commanded poses" in done.stdout, done.stdout

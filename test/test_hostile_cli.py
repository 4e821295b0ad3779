"""The CLI as a careless or hostile user meets it: no file overwritten without --force, no
partial output, no traceback on a closed pipe or an unwritable --out, units that look wrong
warned, a pose out of reach explained (issue 24, items 7, 9 and 10)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from parerr_ros.accuracy import builtin_robots, load_design, local_max_errors
from parerr_ros.cli import main

PARERR = Path(sys.executable).parent / "parerr"
ENV = {**os.environ, "PARERR_NO_NUMBA": "1"}


def parerr(*args: str, cwd: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(PARERR), *args], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout
    )


def one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


# ------------------------------------------------------------------ item 7: no clobbering


def test_demo_refuses_an_existing_log_before_starting_the_node(tmp_path):
    log = tmp_path / "precious.mcap"
    log.write_bytes(b"809 messages of somebody's session")
    done = parerr("demo", "--log", str(log), "--params", str(Path.cwd() / "config/parerr.yaml"),
                  cwd=tmp_path, timeout=30)  # fmt: skip
    assert done.returncode == 2, done.stderr
    line = one_line(done.stderr)
    assert str(log) in line and "--force" in line
    assert log.read_bytes() == b"809 messages of somebody's session"
    assert "starting" not in done.stdout  # refused before the node was started


def test_map_refuses_to_overwrite_and_force_replaces(tmp_path):
    out = tmp_path / "map"
    out.mkdir()
    (out / "summary.json").write_text("mine")
    args = ["map", "--robot", "paper-3prr", "--phi", "0", "--step", "0.05", "--out", str(out)]
    done = parerr(*args, cwd=tmp_path)
    assert done.returncode == 2
    assert "summary.json" in one_line(done.stderr) and "--force" in done.stderr
    assert (out / "summary.json").read_text() == "mine"
    assert not (out / "errors.npz").exists()  # nothing computed, nothing written
    done = parerr(*args, "--force", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "summary.json").read_text())["n_poses"] > 0


@pytest.mark.slow
def test_compare_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "compare"
    out.mkdir()
    (out / "compare.png").write_bytes(b"mine")
    args = ["compare", "--robot", "paper-3prr", "--phi", "0", "--step", "0.05", "--out", str(out)]
    assert main(args) == 2
    assert "compare.png" in capsys.readouterr().err
    assert (out / "compare.png").read_bytes() == b"mine"
    assert sorted(p.name for p in out.iterdir()) == ["compare.png"]
    assert main([*args, "--force"]) == 0
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG"


def test_a_failed_map_leaves_no_partial_output(tmp_path, capsys, monkeypatch):
    import parerr_ros.plots

    def broken_picture(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(parerr_ros.plots, "save_map_png", broken_picture)
    out = tmp_path / "map"
    code = main(["map", "--phi", "0", "--step", "0.05", "--out", str(out), "--png"])
    assert code == 2
    assert "No space left on device" in capsys.readouterr().err
    assert list(out.iterdir()) == []  # not errors.npz and summary.json without map.png


def test_study_refuses_a_folder_with_foreign_outputs(tmp_path):
    out = tmp_path / "study"
    out.mkdir()
    (out / "summary.json").write_text("mine")
    spec = Path.cwd() / "config/studies/paper_3prr.yaml"
    done = parerr("study", str(spec), "--out", str(out), cwd=tmp_path)
    assert done.returncode == 2
    assert "summary.json" in one_line(done.stderr) and "--force" in done.stderr
    assert (out / "summary.json").read_text() == "mine"


def test_call_map_png_refuses_a_bad_robot_before_calling(tmp_path):
    # no node is running: with the old code this waited for the service, then failed
    out, robot = str(tmp_path / "m"), str(tmp_path / "none.yaml")
    done = parerr("call-map", "--phi", "0", "--out", out, "--png", "--robot", robot,
                  "--timeout", "30", cwd=tmp_path)  # fmt: skip
    assert done.returncode == 2
    assert "none.yaml" in one_line(done.stderr)


# ------------------------------------------------------------------ item 10: frictions


def test_json_into_a_closed_pipe_is_quiet(tmp_path):
    csv_path = tmp_path / "poses.csv"
    rows = "\n".join(f"{0.001 * k},0,0" for k in range(2000))
    csv_path.write_text("x,y,phi_deg\n" + rows + "\n")
    process = subprocess.Popen(
        [str(PARERR), "pose", "--poses", str(csv_path)],
        cwd=tmp_path,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    first = process.stdout.readline()
    process.stdout.close()  # what head does after its first line
    stderr = process.stderr.read().decode()
    code = process.wait(timeout=60)
    assert json.loads(first)["status"]
    assert "Traceback" not in stderr and "BrokenPipe" not in stderr, stderr
    assert code == 141


def test_unwritable_out_is_one_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    done = parerr("map", "--phi", "0", "--step", "0.05", "--out", str(blocker / "map"),
                  cwd=tmp_path)  # fmt: skip
    assert done.returncode == 2
    assert "a_file" in one_line(done.stderr)
    if not os.path.exists("/proc/version"):
        return
    done = parerr(
        "map", "--phi", "0", "--step", "0.05", "--out", "/proc/parerr_map", cwd=tmp_path
    )  # fmt: skip  (no file can be made in /proc, even by root)
    assert done.returncode == 2
    assert "/proc/parerr_map" in one_line(done.stderr)


def test_poses_csv_takes_phi_in_radians_or_degrees(tmp_path, capsys):
    radians = tmp_path / "rad.csv"
    radians.write_text("x,y,phi\n0.05,0.02,0.1745329\n0.0,0.0,-0.1\n")
    assert main(["pose", "--poses", str(radians)]) == 0
    got = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    expected = local_max_errors(
        load_design("paper-3prr"), np.array([[0.05, 0.02, 0.1745329], [0.0, 0.0, -0.1]])
    )
    assert [g["phi"] for g in got] == [0.1745329, -0.1]
    np.testing.assert_allclose(
        [g["max_position_error"] for g in got], expected.max_position_error, rtol=1e-12
    )
    both = tmp_path / "both.csv"
    both.write_text("x,y,phi,phi_deg\n0,0,0,0\n")
    neither = tmp_path / "neither.csv"
    neither.write_text("x,y\n0,0\n")
    for path, reason in ((both, "both phi and phi_deg"), (neither, "no orientation column")):
        with pytest.raises(SystemExit) as stop:
            main(["pose", "--poses", str(path)])
        assert stop.value.code == 2
        assert reason in capsys.readouterr().err


def test_design_messages_name_legs_from_one(tmp_path, capsys):
    mapping = yaml.safe_load(builtin_robots()["paper-3prr"].read_text())
    mapping["legs"][0]["link_length"] = -0.4
    mapping["legs"][2]["mode"] = 0
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(mapping))
    assert main(["pose", "--robot", str(path), "--x", "0", "--y", "0", "--phi", "0"]) == 2
    err = capsys.readouterr().err
    assert "legs[0].link_length (leg 1): must be positive" in err
    assert "legs[2].mode (leg 3)" in err


# ------------------------------------------------------------------ item 9: units


def test_design_with_implausible_units_is_warned(tmp_path, capsys):
    mapping = yaml.safe_load(builtin_robots()["paper-3prr"].read_text())
    mapping["orientations"] = [0, 10]
    mapping["legs"][1]["link_length"] = 400.0  # mm
    path = tmp_path / "mm.yaml"
    path.write_text(yaml.safe_dump(mapping))
    main(["pose", "--robot", str(path), "--x", "0", "--y", "0", "--phi", "0", "--json"])
    captured = capsys.readouterr()
    json.loads(captured.out)  # stdout stays clean JSON
    lines = captured.err.splitlines()
    assert any("orientations[1]" in line and "radians" in line for line in lines), lines
    assert any("legs[1].link_length (leg 2)" in line and "metres" in line for line in lines)
    assert sum(line.startswith("parerr: warning: ") for line in lines) == 2
    assert main(["pose", "--x", "0", "--y", "0", "--phi", "0", "--json"]) == 0
    assert capsys.readouterr().err == ""  # the built-in design warns about nothing


def test_pose_out_of_reach_says_where_the_design_works(capsys):
    assert main(["pose", "--robot", "paper-3prr", "--x", "50", "--y", "0", "--phi", "0"]) == 1
    err = capsys.readouterr().err
    assert "outside the region paper-3prr can reach" in err
    lower, upper = load_design("paper-3prr").workspace.bounds()
    assert f"x from {lower[0]:.4g} to {upper[0]:.4g} m" in err


def test_study_spec_orientations_in_degrees_are_warned_and_hinted():
    from parerr_ros.cli.study_command import format_summary
    from parerr_ros.studies import study_from_mapping

    spec = study_from_mapping(
        {
            "base": "paper-3prr",
            "workspace": {"orientations": [0, 10], "step": 0.01},
            "parameters": [{"family": "base_radius", "range": [0.3, 0.35]}],
        }
    )
    assert any(w.startswith("workspace.orientations[1]: ") for w in spec.warnings), spec.warnings
    summary = {
        "study": "s", "n_designs": 3, "n_evaluated": 3, "n_skipped": 0, "n_feasible": 0,
        "n_failed": 0, "seconds": 1.0, "designs_per_second": 3.0, "interrupted": False,
        "files": {},
    }  # fmt: skip
    text = format_summary(summary, spec.warnings)
    assert "orientations are in radians" in text
    assert math.isclose(math.radians(10), 0.174533, rel_tol=1e-5)
    assert "0.174533 rad" in text  # the value the user probably meant


@pytest.mark.process
def test_call_map_png_against_a_node_running_a_yaml_design(tmp_path):
    import signal

    mapping = yaml.safe_load(builtin_robots()["paper-3prr"].read_text())
    mapping["name"] = "my-mixed"  # a name that is no built-in: the old call-map failed on it
    design = tmp_path / "designs" / "mixed.yaml"
    design.parent.mkdir()
    design.write_text(yaml.safe_dump(mapping))
    node_dir = tmp_path / "node"
    node_dir.mkdir()
    env = {**ENV, "ROS_DOMAIN_ID": str(40 + os.getpid() % 50)}
    node = subprocess.Popen(
        [str(PARERR.parent / "parerr_node"), "--ros-args", "-p", "robot:=../designs/mixed.yaml"],
        cwd=node_dir,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        call = [str(PARERR), "call-map", "--service", "/parerr/compute_error_map", "--phi", "0",
                "--resolution", "0.02", "--png",
                "--timeout", "60"]  # fmt: skip
        # from another folder the node's relative path names no file: said before the call
        elsewhere = subprocess.run(
            [*call, "--out", str(tmp_path / "a")], cwd=tmp_path, env=env,
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert elsewhere.returncode == 2, elsewhere.stderr
        assert "--robot" in one_line(elsewhere.stderr)
        assert not (tmp_path / "a").exists()
        for cwd, extra, out in ((node_dir, [], "b"), (tmp_path, ["--robot", str(design)], "c")):
            done = subprocess.run(
                [*call, "--out", str(tmp_path / out), *extra], cwd=cwd, env=env,
                capture_output=True, text=True, timeout=120,
            )  # fmt: skip
            assert done.returncode == 0, done.stderr
            assert (tmp_path / out / "map.png").read_bytes()[:4] == b"\x89PNG"
            summary = json.loads((tmp_path / out / "summary.json").read_text())
            assert summary["robot"] == "my-mixed"
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(timeout=30)

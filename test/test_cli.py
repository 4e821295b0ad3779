"""The offline ``parerr`` commands, run in-process, checked against the core and the files."""

import json
import math

import numpy as np
import pytest

from parerr_ros.accuracy import load_design, local_max_errors
from parerr_ros.cli import main


def test_pose_json_matches_the_core(capsys, prr):
    assert (
        main(
            [
                "pose",
                "--robot",
                "paper-3prr",
                "--x",
                "0.05",
                "--y",
                "0.02",
                "--phi-deg",
                "10",
                "--json",
            ]
        )
        == 0
    )
    record = json.loads(capsys.readouterr().out)
    expected = local_max_errors(prr, np.array([0.05, 0.02, math.radians(10)]))
    assert record["status"] == "ok"
    assert record["phi"] == pytest.approx(math.radians(10), abs=1e-15)
    assert record["max_position_error"] == expected.max_position_error[0]
    assert record["max_orientation_error"] == expected.max_orientation_error[0]
    for key in (
        "method",
        "nominal_joints",
        "position_worst_joint_errors",
        "orientation_worst_joint_errors",
    ):
        assert key in record


def test_pose_text_is_labelled(capsys):
    assert main(["pose", "--robot", "paper-3rpr", "--x", "0", "--y", "0", "--phi-deg", "0"]) == 0
    out = capsys.readouterr().out
    assert "µm" in out and "deg" in out and "status: ok" in out


def test_poses_csv_one_json_per_line(tmp_path, capsys):
    csv_file = tmp_path / "poses.csv"
    csv_file.write_text("x,y,phi_deg\n0,0,0\n0.1,0.05,10\nnan,0,0\n0.5,0.5,0\n")
    assert main(["pose", "--robot", "paper-3prr", "--poses", str(csv_file)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    records = [json.loads(line) for line in lines]
    assert [r["status"] for r in records] == ["ok", "ok", "invalid", "unreachable"]
    assert records[1]["phi"] == pytest.approx(math.radians(10))


def test_map_writes_grids_and_summary(tmp_path, capsys):
    out = tmp_path / "map"
    assert (
        main(
            [
                "map",
                "--robot",
                "paper-3prr",
                "--phi-deg",
                "0",
                "--step",
                "0.02",
                "--out",
                str(out),
                "--json",
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    assert summary == json.loads((out / "summary.json").read_text())
    grids = np.load(out / "errors.npz")
    ok = grids["status"] == 0
    assert summary["n_poses"] == int((grids["status"] != 255).sum())
    assert summary["counts"]["ok"] == int(ok.sum())
    assert summary["position_error"]["max"] == pytest.approx(np.nanmax(grids["max_position_error"]))
    assert summary["orientation_error"]["mean"] == pytest.approx(
        grids["max_orientation_error"][ok].mean()
    )
    assert np.isnan(grids["max_position_error"][~ok]).all()
    # A node re-computed directly agrees with the map.
    row, col = np.argwhere(ok)[0]
    pose = np.array([grids["xs"][col], grids["ys"][row], 0.0])
    direct = local_max_errors(load_design("paper-3prr"), pose)
    assert grids["max_position_error"][row, col] == direct.max_position_error[0]


def test_bad_robot_is_a_readable_error(capsys):
    assert main(["pose", "--robot", "nope", "--x", "0", "--y", "0", "--phi-deg", "0"]) == 2
    assert "neither a built-in design" in capsys.readouterr().err


def test_robots_lists_both_builtins(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    assert "paper-3rpr" in out and "paper-3prr" in out


def test_map_refuses_a_grid_too_large_for_memory(tmp_path, capsys):
    code = main(
        ["map", "--robot", "paper-3prr", "--phi-deg", "0", "--step", "1e-5", "--out", str(tmp_path)]
    )
    assert code == 2
    assert "use a larger step" in capsys.readouterr().err
    assert not (tmp_path / "errors.npz").exists()


def test_kernel_build_says_what_it_does_before_each_stage(monkeypatch, capsys):
    # make setup's longest step (2-4 min) printed nothing until it was over
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "tools" / "build_kernel.py"
    spec = importlib.util.spec_from_file_location("build_kernel_under_test", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    seen = []

    def stage(name, result=None):
        def run():
            seen.append((name, capsys.readouterr().out))
            return result

        return run

    monkeypatch.setattr(module, "build_ahead", stage("ahead", True))
    monkeypatch.setattr(module, "warm_jit", stage("jit"))
    assert module.main() == 0
    (first, before_ahead), (second, before_jit) = seen
    assert (first, second) == ("ahead", "jit")
    assert "1/2" in before_ahead and "corner kernel" in before_ahead and "min" in before_ahead
    assert "2/2" in before_jit and "JIT" in before_jit and "min" in before_jit

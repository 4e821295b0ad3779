"""The corner kernel compiled ahead of time (``make setup``: tools/build_kernel.py): the same
output, to the bit, as the JIT kernel it is built from, and used only when it matches the
sources; a corners map in a fresh process then runs without importing numba."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_fast_paths import _grid_poses
from test_kinematics import actuated_prismatic_rpr, mixed_design

from parerr_ros.accuracy import Status, _kernel_ahead, compiled_available, load_design
from parerr_ros.accuracy._compiled_backend import _jit, decode
from parerr_ros.accuracy._kernel_layout import N_FLOAT_OUT, N_INT_OUT, pack_design

ROOT = Path(__file__).resolve().parents[1]

built = pytest.mark.skipif(
    not compiled_available() or _kernel_ahead.corner_poses() is None,
    reason="corner kernel not built ahead of time (make setup builds it)",
)


def _run(kernel, design, poses):
    prm, kinds = pack_design(design)
    poses = np.ascontiguousarray(poses)
    fout = np.empty((len(poses), N_FLOAT_OUT))
    iout = np.empty((len(poses), N_INT_OUT), dtype=np.uint8)
    stats = np.zeros(4, dtype=np.int64)
    kernel(prm, kinds, poses, fout, iout, stats)
    return fout, iout, stats


@built
@pytest.mark.parametrize("which", ["paper-3rpr", "paper-3prr", "mixed", "rpr-prismatic"])
def test_ahead_kernel_is_the_jit_kernel_to_the_bit(which):
    design = {"mixed": mixed_design, "rpr-prismatic": actuated_prismatic_rpr}.get(
        which, lambda: load_design(which)
    )()
    poses = _grid_poses(design, design.orientations[0], 0.004, stretch=1.15)
    poses[::53, 0] = np.nan  # invalid, unreachable and singular poses too
    extreme = [[1e308, 1e308, 1e308], [0.0, 0.0, 1e300], [-1e-300, 5e-324, 0.0], [0.0, 0.0, np.pi]]
    poses = np.vstack([poses, extreme])
    ahead = _run(_kernel_ahead.corner_poses(), design, poses)
    jit = _run(_jit().corner_poses, design, poses)
    for mine, theirs in zip(ahead, jit, strict=True):
        np.testing.assert_array_equal(mine, theirs)
    statuses = set(decode(design, poses, "corners", 2, ahead[0], ahead[1]).status.tolist())
    assert Status.OK in statuses and len(statuses) >= (3 if which.startswith("paper") else 2)


def test_ahead_kernel_is_not_used_once_a_source_changes(tmp_path, monkeypatch):
    for name in _kernel_ahead.SOURCES:
        (tmp_path / name).write_bytes((_kernel_ahead.HERE / name).read_bytes())
    monkeypatch.setattr(_kernel_ahead, "HERE", tmp_path)
    key = _kernel_ahead.build_key()
    (tmp_path / "_kernel_corners.py").write_text(
        (tmp_path / "_kernel_corners.py").read_text() + "\n# edited\n"
    )
    assert _kernel_ahead.build_key() != key
    # A key file that does not match: the loader says there is no module.
    monkeypatch.setattr(_kernel_ahead, "KEY_FILE", tmp_path / "stale.key")
    (tmp_path / "stale.key").write_text(key + "\n")
    monkeypatch.setattr(_kernel_ahead, "_tried", False)
    monkeypatch.setattr(_kernel_ahead, "_loaded", None)
    assert _kernel_ahead.corner_poses() is None


@built
def test_a_corners_map_process_does_not_import_numba(tmp_path):
    child = (
        "import sys; from parerr_ros.cli import main; "
        "code = main(sys.argv[1:]); print(code, 'numba' in sys.modules)"
    )
    arguments = ["map", "--robot", "paper-3prr", "--method", "corners", "--phi", "0"]
    output = subprocess.run(
        [sys.executable, "-c", child, *arguments, "--step", "0.01", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
        env={**os.environ, "PARERR_THREADS": "2"},
    )
    assert output.stdout.split()[-2:] == ["0", "False"], output.stdout + output.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n_poses"] > 1000 and summary["method"] == "corners"


_KERNEL_OUTPUT = """
import sys
import numpy as np
sys.path.insert(0, "test")
from test_kernel_ahead import _grid_poses, _run
from parerr_ros.accuracy import load_design
from parerr_ros.accuracy._compiled_backend import _jit
design = load_design("paper-3prr")
fout, iout, stats = _run(_jit().corner_poses, design, _grid_poses(design, 0.0, 0.004, 1.15))
np.savez(sys.argv[1], fout=fout, iout=iout, stats=stats)
"""


@pytest.mark.skipif(not compiled_available(), reason="numba missing or disabled")
def test_a_freshly_compiled_kernel_gives_the_bits_of_the_cached_one(tmp_path):
    """The JIT corner kernel compiled in a process and the same kernel loaded from numba's
    cache by the next one give the same bits. (They did not with FMA contraction: whether
    LLVM fuses a * b + c differed between the code a process compiled for itself and the
    object code numba caches, so results depended on which process compiled the kernel.)"""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    outputs = []
    for run in ("compiled", "cached"):
        path = tmp_path / f"{run}.npz"
        subprocess.run(
            [sys.executable, "-c", _KERNEL_OUTPUT, str(path)], check=True, cwd=ROOT, env=env
        )
        outputs.append(np.load(path))
    for name in ("fout", "iout", "stats"):
        np.testing.assert_array_equal(outputs[0][name], outputs[1][name])

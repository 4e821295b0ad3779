"""The corner kernel compiled ahead of time (``make setup``: tools/build_kernel.py): the same
output, to the bit, as the JIT kernel it is built from, and used only when it matches the
sources; a corners map in a fresh process then runs without importing numba."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import actuated_prismatic_rpr, grid_poses, mixed_design

from parerr_ros.accuracy import Status, compiled_available, kernel_build, load_design

ROOT = Path(__file__).resolve().parents[1]

built = pytest.mark.skipif(
    not compiled_available() or kernel_build.ahead_corner_kernel() is None,
    reason="corner kernel not built ahead of time (make setup builds it)",
)


@built
@pytest.mark.parametrize("which", ["paper-3rpr", "paper-3prr", "mixed", "rpr-prismatic"])
def test_ahead_kernel_is_the_jit_kernel_to_the_bit(which):
    design = {"mixed": mixed_design, "rpr-prismatic": actuated_prismatic_rpr}.get(
        which, lambda: load_design(which)
    )()
    poses = grid_poses(design, design.orientations[0], 0.004, stretch=1.15)
    poses[::53, 0] = np.nan  # invalid, unreachable and singular poses too
    extreme = [[1e308, 1e308, 1e308], [0.0, 0.0, 1e300], [-1e-300, 5e-324, 0.0], [0.0, 0.0, np.pi]]
    poses = np.vstack([poses, extreme])
    ahead = kernel_build.corner_kernel_outputs(kernel_build.ahead_corner_kernel(), design, poses)
    jit = kernel_build.corner_kernel_outputs(kernel_build.jit_kernels().corner_poses, design, poses)
    for mine, theirs in zip(ahead, jit, strict=True):
        np.testing.assert_array_equal(mine, theirs)
    decoded = kernel_build.decode_outputs(design, poses, "corners", 2, ahead[0], ahead[1])
    statuses = set(decoded.status.tolist())
    assert Status.OK in statuses and len(statuses) >= (3 if which.startswith("paper") else 2)


def _scratch_copy(tmp_path):
    """The kernel sources copied into a scratch package folder."""
    folder = tmp_path / "accuracy"
    (folder / "__pycache__").mkdir(parents=True)
    for path in kernel_build.source_paths():
        (folder / path.name).write_bytes(path.read_bytes())
    return folder


@pytest.mark.parametrize("edited", kernel_build.KERNEL_SOURCES)
def test_ahead_kernel_is_not_used_once_a_source_changes(tmp_path, edited):
    folder = _scratch_copy(tmp_path)
    kernel_build.ahead_key_file(folder).write_text(kernel_build.build_key(folder) + "\n")
    assert kernel_build.ahead_key_matches(folder)
    (folder / edited).write_text((folder / edited).read_text() + "\n# edited\n")
    assert not kernel_build.ahead_key_matches(folder)


def test_ahead_kernel_is_not_used_on_another_cpu(tmp_path, monkeypatch):
    """The module is compiled for the host CPU: on another CPU (a migrated VM) its key fails."""
    folder = _scratch_copy(tmp_path)
    kernel_build.ahead_key_file(folder).write_text(kernel_build.build_key(folder) + "\n")
    assert kernel_build.ahead_key_matches(folder)
    here = kernel_build.cpu_description()
    assert "flags" in here or "Features" in here or here.strip()
    monkeypatch.setattr(kernel_build, "cpu_description", lambda: here + " avx512f")
    assert not kernel_build.ahead_key_matches(folder)


def test_an_edited_enum_code_drops_the_cached_kernels(tmp_path):
    """The kernels freeze results.py's codes at compile time: a changed code must drop every
    cached kernel (numba alone would only watch each kernel function's own file)."""
    folder = _scratch_copy(tmp_path)
    cached = [
        folder / "__pycache__" / f"{path.stem}.analyse_poses-100.py311.nbi"
        for path in kernel_build.source_paths(folder)
    ]
    later = max(path.stat().st_mtime for path in kernel_build.source_paths(folder)) + 10.0
    for index in cached:
        index.write_bytes(b"index")
        os.utime(index, (later, later))
    assert kernel_build.drop_stale_cache(folder) == []  # cache newer than every source
    results = folder / "results.py"
    text = results.read_text()
    assert "    SINGULAR = 2\n" in text  # the code this test edits
    results.write_text(text.replace("    SINGULAR = 2\n", "    SINGULAR = 7\n"))
    os.utime(results, (later + 10.0, later + 10.0))
    assert sorted(kernel_build.drop_stale_cache(folder)) == sorted(cached)
    assert not any(index.exists() for index in cached)


def _imported_siblings(path):
    """Modules of this package that ``path`` imports (``from .x import`` / ``from . import x``)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                names.add(node.module.split(".")[0] + ".py")
            else:
                names.update(alias.name + ".py" for alias in node.names)
    return names


def test_the_source_list_holds_every_file_a_kernel_module_imports():
    """What a kernel module imports can be inlined or frozen into a kernel: it must be in
    KERNEL_SOURCES (cache guard, build key and Makefile stamp), and so must every kernel
    module that defines compiled functions."""
    folder = kernel_build.HERE
    kernel_modules = sorted(path.name for path in folder.glob("_kernel_*.py"))
    assert set(kernel_modules) <= set(kernel_build.KERNEL_SOURCES)
    for name in kernel_modules:
        missing = _imported_siblings(folder / name) - set(kernel_build.KERNEL_SOURCES)
        assert not missing, f"{name} imports {sorted(missing)}, not in KERNEL_SOURCES"


@pytest.mark.skipif(shutil.which("make") is None, reason="make not installed")
def test_the_makefile_stamp_reads_the_same_source_list():
    printed = subprocess.run(
        ["make", "-s", "--no-print-directory", "print-kernel-sources"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    ).stdout.split()
    assert printed == [f"parerr_ros/accuracy/{name}" for name in kernel_build.KERNEL_SOURCES]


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
from support import grid_poses
from parerr_ros.accuracy import kernel_build, load_design
design = load_design("paper-3prr")
poses = grid_poses(design, 0.0, 0.004, 1.15)
kernel = kernel_build.jit_kernels().corner_poses
fout, iout, stats = kernel_build.corner_kernel_outputs(kernel, design, poses)
np.savez(sys.argv[1], fout=fout, iout=iout, stats=stats)
"""


@pytest.mark.compile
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

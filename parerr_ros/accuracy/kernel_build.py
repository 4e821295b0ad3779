"""The compiled kernel's build, in one place: the files it is compiled from, whether numba may
be used, numba's on-disk cache guard, the JIT kernels, and the corner kernel built ahead of time.

This is the public face of the kernel build for ``tools/build_kernel.py`` (``make setup``),
``bench/`` and the tests; importing it imports neither numba nor the kernel modules.

- :data:`KERNEL_SOURCES` is the one list of the files a compiled kernel depends on. The
  Makefile reads it (the ``.stamp-kernel`` prerequisites: one quoted name per line below), the
  ahead-of-time build key hashes it (:func:`build_key`), and the stale-cache guard watches it
  (:func:`drop_stale_cache`). ``results.py`` is in it: the kernels freeze its ``Status``,
  ``MethodUsed`` and ``Reason`` codes as compile-time constants.
- :func:`numba_disabled` is the one reading of ``PARERR_NO_NUMBA``.
- The corner kernel compiled ahead of time (numba's ``pycc``, by ``tools/build_kernel.py``)
  is the same compiled code as the JIT kernel, for this machine's CPU (the JIT's target too):
  its output is bit-identical (tested), and it releases the GIL as the JIT kernel does. It
  lets a process that only needs the corners run without importing numba (about 0.6 s of
  imports and type registries before the first kernel call, measured). It is used only when
  it was built from the kernel sources as they are now: the build writes :func:`build_key` (a
  hash of those sources, of the numpy and Python it was built for, and of the CPU) next to the
  module, and :func:`ahead_corner_kernel` returns None when the key differs (a source edited
  since, another venv's numpy, another CPU) or the module is missing (colcon builds, a fresh
  checkout before ``make setup``).
"""

from __future__ import annotations

import hashlib
import importlib
import os
import platform
import sys
import types
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: The folder of the kernel sources (this package).
HERE = Path(__file__).resolve().parent

#: The files (in this package) a compiled kernel is compiled from or freezes values of: the
#: kernel modules, what they inline (kinematics.py's Newton step bound) and the enums whose
#: codes they read at compile time (results.py). This block is read by the Makefile: keep one
#: quoted name per line.
KERNEL_SOURCES = (
    "kernel_build.py",
    "_kernel_layout.py",
    "_kernel_legs.py",
    "_kernel_analysis.py",
    "_kernel_edges.py",
    "_kernel_lanes.py",
    "_kernel_corners.py",
    "kinematics.py",
    "results.py",
)

#: Name of the ahead-of-time extension module (in this package); its key file is beside it.
AHEAD_MODULE_NAME = "_corners_ahead"

#: numba types of ``corner_poses(params, kinds, poses, float_out, int_out, stats)``.
CORNER_SIGNATURE = (
    "void(float64[::1], int64[::1], float64[:, ::1], float64[:, ::1], uint8[:, ::1], int64[::1])"
)


def numba_disabled() -> bool:
    """True when ``PARERR_NO_NUMBA`` is set to anything but ``""`` or ``"0"``."""
    return os.environ.get("PARERR_NO_NUMBA", "").strip() not in ("", "0")


def source_paths(folder: Path = HERE) -> list[Path]:
    """The :data:`KERNEL_SOURCES` in ``folder``."""
    return [folder / name for name in KERNEL_SOURCES]


def cpu_description() -> str:
    """The CPU the process runs on, as the kernel's code depends on it: the model and the
    instruction-set flags (Linux's /proc/cpuinfo, first processor), else ``platform``'s
    names. Reading it costs a file read, not numba's import."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return f"{platform.machine()} {platform.processor()}"
    wanted = ("vendor_id", "model name", "flags", "Features", "CPU part")
    lines = []
    for line in text.split("\n\n", 1)[0].splitlines():
        name = line.split(":", 1)[0].strip()
        if name in wanted:
            lines.append(line.strip())
    return "; ".join(lines) or f"{platform.machine()} {platform.processor()}"


def build_key(folder: Path = HERE) -> str:
    """Hash of the kernel sources in ``folder``, the numpy version, the interpreter and the
    CPU (hex): the module is compiled for the host CPU, and a checkout may move to another
    one (a migrated VM, a shared home), where its instructions could be missing."""
    digest = hashlib.sha256()
    for path in source_paths(folder):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update(f"numpy {np.__version__}; {sys.version}; {platform.machine()}".encode())
    digest.update(cpu_description().encode())
    return digest.hexdigest()


def drop_stale_cache(folder: Path = HERE) -> list[Path]:
    """Delete numba's cached kernels (index files ``__pycache__/<source>.*.nbi``) that are
    older than the newest kernel source in ``folder``; returns the deleted files.

    numba's cache of a function watches only that function's own file, while a kernel inlines
    functions and freezes constants of the other sources: without this guard an edited
    ``results.py`` code or leg model would leave a cached kernel that computes the old one.
    Called by each kernel module when it is imported (before anything is compiled or loaded)."""
    deleted = []
    try:
        newest = max(path.stat().st_mtime for path in source_paths(folder))
        for path in source_paths(folder):
            for index in (folder / "__pycache__").glob(f"{path.stem}.*.nbi"):
                if index.stat().st_mtime < newest:
                    index.unlink(missing_ok=True)
                    deleted.append(index)
    except OSError:  # pragma: no cover - read-only install: nothing is edited there
        pass
    return deleted


_jit_kernels: types.SimpleNamespace | None = None


def jit_kernels() -> types.SimpleNamespace:
    """The JIT kernels, imported with numba on first use: ``analyse_poses(params, kinds,
    poses, method_code, interior, n_inner, float_out, int_out, stats)`` (every method) and
    ``corner_poses(params, kinds, poses, float_out, int_out, stats)`` (``corners``).

    Raises:
        ImportError: numba is missing, disabled (:func:`numba_disabled`) or fails to import.
    """
    global _jit_kernels
    if _jit_kernels is None:
        from . import _kernel_analysis, _kernel_corners, _kernel_legs

        if not _kernel_legs.AVAILABLE:
            raise ImportError("numba is missing, disabled or failed to import: no JIT kernel")
        _jit_kernels = types.SimpleNamespace(
            analyse_poses=_kernel_analysis.analyse_poses, corner_poses=_kernel_corners.corner_poses
        )
    return _jit_kernels


def ahead_key_file(folder: Path = HERE) -> Path:
    """The key file written beside the ahead-of-time module of ``folder``."""
    return folder / f"{AHEAD_MODULE_NAME}.key"


def ahead_key_matches(folder: Path = HERE) -> bool:
    """True when the key file in ``folder`` is :func:`build_key` of the sources there."""
    try:
        return ahead_key_file(folder).read_text().strip() == build_key(folder)
    except OSError:
        return False


_ahead_loaded: Callable | None = None
_ahead_tried = False


def ahead_corner_kernel() -> Callable | None:
    """The ``corner_poses`` compiled ahead of time, or None when the module is missing or was
    built from other sources (see the module docstring). Loaded once per process."""
    global _ahead_loaded, _ahead_tried
    if not _ahead_tried:
        _ahead_tried = True
        if ahead_key_matches():
            try:
                module = importlib.import_module(f"{__package__}.{AHEAD_MODULE_NAME}")
                _ahead_loaded = module.corner_poses
            except ImportError:  # built for another interpreter or numpy ABI
                _ahead_loaded = None
    return _ahead_loaded


def corner_kernel_outputs(kernel: Callable, design, poses: np.ndarray):
    """One call of a corner kernel (the JIT ``jit_kernels().corner_poses`` or
    :func:`ahead_corner_kernel`) on poses (N, 3) of a design, single-threaded: the raw output
    columns (float_out (N, 16), int_out (N, 11) uint8) and the Newton stats (4,)."""
    from ._kernel_layout import N_FLOAT_OUT, N_INT_OUT, pack_design

    params, kinds = pack_design(design)
    poses = np.ascontiguousarray(poses, dtype=float)
    float_out = np.empty((len(poses), N_FLOAT_OUT))
    int_out = np.empty((len(poses), N_INT_OUT), dtype=np.uint8)
    stats = np.zeros(4, dtype=np.int64)
    kernel(params, kinds, poses, float_out, int_out, stats)
    return float_out, int_out, stats


def decode_outputs(design, poses: np.ndarray, method: str, edge_points: int, float_out, int_out):
    """A kernel's raw output columns as :class:`.results.PoseErrors` (the backend's decoder)."""
    from ._compiled_backend import decode

    return decode(design, poses, method, edge_points, float_out, int_out)

"""The corner kernel compiled ahead of time: :func:`._kernel_corners.corner_poses` built into
an extension module by numba's ``pycc`` at set-up (``tools/build_kernel.py``, run by ``make
setup``), so that a process that only needs the corners does not import numba (about 0.6 s
of imports and type registries before the first kernel call, measured).

The module is the same compiled code as the JIT kernel, for this machine's CPU (the JIT's
target too): its output is bit-identical (tested), and it releases the GIL as the JIT kernel
does, so :mod:`._compiled_backend` runs it on the same threads.

It is used only when it was built from the kernel sources as they are now: the build writes
:func:`build_key` (a hash of those sources and of the numpy and Python it was built for) next
to the module, and :func:`corner_poses` returns None when the key differs (a source edited
since, another venv's numpy) or the module is missing (colcon builds, a fresh checkout before
``make setup``). Importing this module imports neither numba nor the extension.
"""

from __future__ import annotations

import hashlib
import importlib
import platform
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: Name of the extension module (in this package) and of its key file beside it.
MODULE_NAME = "_corners_ahead"
KEY_FILE = HERE / f"{MODULE_NAME}.key"

#: The sources the extension is compiled from (the kernel and what it inlines).
SOURCES = (
    "_kernel_layout.py",
    "_kernel_legs.py",
    "_kernel_analysis.py",
    "_kernel_corners.py",
    "kinematics.py",
    "results.py",
)

_loaded: Callable | None = None
_tried = False


def build_key() -> str:
    """Hash of the kernel sources, the numpy version and the interpreter (hex)."""
    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update(name.encode())
        digest.update((HERE / name).read_bytes())
    digest.update(f"numpy {np.__version__}; {sys.version}; {platform.machine()}".encode())
    return digest.hexdigest()


def corner_poses() -> Callable | None:
    """The compiled ``corner_poses(prm, kinds, poses, fout, iout, stats)``, or None when the
    module is missing or was built from other sources (see the module docstring)."""
    global _loaded, _tried
    if not _tried:
        _tried = True
        try:
            fresh = KEY_FILE.read_text().strip() == build_key()
        except OSError:
            fresh = False
        if fresh:
            try:
                module = importlib.import_module(f"{__package__}.{MODULE_NAME}")
                _loaded = module.corner_poses
            except ImportError:  # built for another interpreter or numpy ABI
                _loaded = None
    return _loaded

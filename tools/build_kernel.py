#!/usr/bin/env python3
"""Build the compiled kernel for this venv (``make setup``, stamp ``.stamp-kernel``).

1. The corner kernel ahead of time: numba's ``pycc`` compiles
   :func:`parerr_ros.accuracy._kernel_corners.corner_poses` for this machine's CPU into the
   extension module ``parerr_ros/accuracy/_corners_ahead*.so`` and writes its key file
   (:func:`parerr_ros.accuracy._kernel_ahead.build_key`); a process that only needs corners
   then runs without importing numba. Skipped, with a note, where it cannot be built (no C
   compiler): the JIT kernel is used then.
2. The JIT kernels into numba's on-disk cache, so that the node's first start and the first
   test do not compile them.

    python tools/build_kernel.py
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: numba types of corner_poses(prm, kinds, poses, fout, iout, stats).
CORNER_SIGNATURE = (
    "void(float64[::1], int64[::1], float64[:, ::1], float64[:, ::1], uint8[:, ::1], int64[::1])"
)


def build_ahead() -> bool:
    from parerr_ros.accuracy import _kernel_ahead, _kernel_corners

    package = Path(_kernel_ahead.__file__).parent
    _kernel_ahead.KEY_FILE.unlink(missing_ok=True)  # stale until the new module is in place
    with warnings.catch_warnings():
        # pycc is "pending deprecation" in numba 0.57+, with no replacement released yet.
        warnings.simplefilter("ignore")
        from numba.pycc import CC
        from numba.pycc import compiler as pycc_compiler

        # pycc takes no options: set the JIT kernel's own (_kernel_legs.jit: nogil=True,
        # error_model="numpy") in the flags it compiles with, for this build only. Without
        # them the wrapper would hold the GIL, and a division by zero (a singular 3x3 system)
        # would raise instead of giving inf/NaN as the JIT kernel does.
        class JitKernelFlags(pycc_compiler.Flags):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, **kwargs)
                self.release_gil = True
                self.error_model = "numpy"

        pycc_compiler.Flags = JitKernelFlags
        compiler = CC(_kernel_ahead.MODULE_NAME)
        compiler.output_dir = str(package)
        compiler.target_cpu = "host"  # the JIT kernel's target too: the same code
        compiler.verbose = False
        compiler.export("corner_poses", CORNER_SIGNATURE)(_kernel_corners.corner_poses.py_func)
        try:
            compiler.compile()
        except Exception as error:  # no C compiler or linker: the JIT kernel will do
            print(f"build_kernel: corner kernel not built ahead of time ({error})")
            return False
    _kernel_ahead.KEY_FILE.write_text(_kernel_ahead.build_key() + "\n")
    return True


def warm_jit() -> None:
    from parerr_ros.accuracy import SinglePoseEvaluator, load_design
    from parerr_ros.accuracy._compiled_backend import _jit

    _jit()
    for name in ("paper-3rpr", "paper-3prr"):
        for method in (None, "corners"):
            SinglePoseEvaluator(load_design(name), method)


def main() -> int:
    started = time.perf_counter()
    print(
        "build_kernel: 1/2 compiling the corner kernel ahead of time (numba pycc and the C "
        "compiler; roughly 1-2 min on 2 cores) ...",
        flush=True,
    )
    built = build_ahead()
    print(
        f"build_kernel: 2/2 compiling the JIT kernels into numba's cache "
        f"({time.perf_counter() - started:.0f} s so far; roughly 1-2 min more) ...",
        flush=True,
    )
    warm_jit()
    what = "corner kernel built ahead of time, " if built else ""
    print(f"build_kernel: {what}JIT kernels cached in {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Build the compiled kernel for this venv (``make setup``, stamp ``.stamp-kernel``).

1. The corner kernel ahead of time: numba's ``pycc`` compiles
   the JIT corner kernel (``kernel_build.jit_kernels().corner_poses``) for this machine's CPU
   into the extension module ``parerr_ros/accuracy/_corners_ahead*.so`` and writes its key file
   (:func:`parerr_ros.accuracy.kernel_build.build_key`); a process that only needs corners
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


def build_ahead() -> bool:
    from parerr_ros.accuracy import kernel_build

    package = kernel_build.HERE
    key_file = kernel_build.ahead_key_file()
    key_file.unlink(missing_ok=True)  # stale until the new module is in place
    corner_poses = kernel_build.jit_kernels().corner_poses
    with warnings.catch_warnings():
        # pycc is "pending deprecation" in numba 0.57+, with no replacement released yet.
        warnings.simplefilter("ignore")
        from numba.pycc import CC
        from numba.pycc import compiler as pycc_compiler

        # pycc takes no options: set the JIT kernel's own (kernel modules' jit: nogil=True,
        # error_model="numpy") in the flags it compiles with, for this build only. Without
        # them the wrapper would hold the GIL, and a division by zero (a singular 3x3 system)
        # would raise instead of giving inf/NaN as the JIT kernel does.
        class JitKernelFlags(pycc_compiler.Flags):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, **kwargs)
                self.release_gil = True
                self.error_model = "numpy"

        pycc_compiler.Flags = JitKernelFlags
        compiler = CC(kernel_build.AHEAD_MODULE_NAME)
        compiler.output_dir = str(package)
        compiler.target_cpu = "host"  # the JIT kernel's target too: the same code
        compiler.verbose = False
        signature = kernel_build.CORNER_SIGNATURE
        compiler.export("corner_poses", signature)(corner_poses.py_func)
        try:
            compiler.compile()
        except Exception as error:  # no C compiler or linker: the JIT kernel will do
            print(f"build_kernel: corner kernel not built ahead of time ({error})")
            return False
    key_file.write_text(kernel_build.build_key() + "\n")
    return True


def warm_jit() -> None:
    from parerr_ros.accuracy import SinglePoseEvaluator, kernel_build, load_design

    kernel_build.jit_kernels()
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

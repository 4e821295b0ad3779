"""A frozen copy of the compiled kernel as it was before issue #12 (commit e2f8b40), used only
by ``bench/run.py`` to measure the corner map against "today's figure" in the same run.

``kernel_analysis.py`` and ``kernel_legs.py`` are ``parerr_ros/accuracy/_kernel_analysis.py``
and ``_kernel_legs.py`` of that commit with their imports adjusted; :func:`run` feeds them
blocks of poses on threads exactly as ``_compiled_backend._run_kernel`` did. Do not edit.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .kernel_analysis import METHOD_CODES, N_FLOAT_OUT, N_INT_OUT, analyse_poses
from .kernel_legs import pack_design

THREAD_BLOCK_POSES = 512
_NO_POINTS = np.zeros((0, 3))


def run(design, poses: np.ndarray, threads: int, executor: ThreadPoolExecutor | None = None):
    """Kernel outputs (fout (N, 16), iout (N, 11)) of the 8-corner method at poses (N, 3)."""
    prm, kinds = pack_design(design)
    poses = np.ascontiguousarray(poses)
    count = len(poses)
    fout = np.empty((count, N_FLOAT_OUT))
    iout = np.empty((count, N_INT_OUT), dtype=np.uint8)
    code = METHOD_CODES["corners"]
    if threads == 1 or count < 2 * THREAD_BLOCK_POSES or executor is None:
        stats = np.zeros(4, dtype=np.int64)
        analyse_poses(prm, kinds, poses, code, _NO_POINTS, 0, fout, iout, stats)
        return fout, iout
    block = max(THREAD_BLOCK_POSES, -(-count // (8 * threads)))

    def work(start):
        rows = slice(start, start + block)
        stats = np.zeros(4, dtype=np.int64)
        analyse_poses(prm, kinds, poses[rows], code, _NO_POINTS, 0, fout[rows], iout[rows], stats)

    list(executor.map(work, range(0, count, block)))
    return fout, iout

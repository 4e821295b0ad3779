"""The compiled path of :func:`.analysis.local_max_errors`: packing, threads, result decoding.

The kernel itself (:mod:`._kernels`, numba) analyses a block of poses; this module feeds it
blocks on a thread pool (the kernel releases the GIL), and turns its flat outputs back into
:class:`.analysis.PoseErrors` with the same statuses, texts and method descriptions as the
numpy path.
"""

from __future__ import annotations

import functools
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import _kernels
from .analysis import (
    CORNER_NO_CONVERGENCE_TEXT,
    EDGE_NO_CONVERGENCE_TEXT,
    INVALID_TEXT,
    PoseErrors,
    _singular_text,
    _unreachable_text,
)
from .box import box_edge_interiors
from .design import RobotDesign


def compiled_kernel_used(method: str) -> bool:
    """True when ``method`` runs in the compiled kernel (numba present and not disabled)."""
    return _kernels.AVAILABLE and method in _kernels.METHOD_CODES


#: Poses per task when a call is split over threads (small enough to balance the load of
#: ``auto``, where edge poses cluster in the workspace; large enough to amortise a task).
THREAD_BLOCK_POSES = 512


def thread_count() -> int:
    text = os.environ.get("PARERR_THREADS", "").strip()
    if text:
        try:
            return max(1, int(text))
        except ValueError:
            pass
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_executor: ThreadPoolExecutor | None = None
_executor_key: tuple[int, int] | None = None  # (process id, threads)
_executor_lock = threading.Lock()


def _get_executor(threads: int) -> ThreadPoolExecutor:
    """The shared pool; a new one after a fork (a forked child has none of the threads)."""
    global _executor, _executor_key
    with _executor_lock:
        key = (os.getpid(), threads)
        if _executor is None or _executor_key != key:
            if _executor is not None and _executor_key[0] == key[0]:
                _executor.shutdown(wait=False)
            _executor = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="parerr")
            _executor_key = key
        return _executor


_NO_POINTS = np.zeros((0, 3))


def edge_interiors(method: str, edge_points: int) -> np.ndarray:
    """Interior edge points for the kernel (cached; the kernel only reads them)."""
    if method == "corners":
        return _NO_POINTS
    return _cached_edge_interiors(edge_points)


@functools.lru_cache(maxsize=16)
def _cached_edge_interiors(edge_points: int) -> np.ndarray:
    return np.ascontiguousarray(box_edge_interiors(edge_points))


_packed: dict[int, tuple[RobotDesign, np.ndarray, np.ndarray]] = {}


def pack(design: RobotDesign) -> tuple[np.ndarray, np.ndarray]:
    """Kernel parameters of a design, cached per design object (designs are frozen)."""
    entry = _packed.get(id(design))
    if entry is None or entry[0] is not design:
        if len(_packed) >= 32:
            _packed.clear()
        entry = (design, *_kernels.pack_design(design))
        _packed[id(design)] = entry
    return entry[1], entry[2]


def _run_kernel(prm, kinds, poses, method_code, interior, n_inner):
    """Kernel outputs (fout, iout) for poses (N, 3), split over threads when worth it."""
    count = len(poses)
    fout = np.empty((count, _kernels.N_FLOAT_OUT))
    iout = np.empty((count, _kernels.N_INT_OUT), dtype=np.uint8)
    threads = thread_count()
    if threads == 1 or count < 2 * THREAD_BLOCK_POSES:
        stats = np.zeros(4, dtype=np.int64)
        _kernels.analyse_poses(prm, kinds, poses, method_code, interior, n_inner, fout, iout, stats)
        _add_newton_stats(stats)
        return fout, iout
    block = max(THREAD_BLOCK_POSES, -(-count // (8 * threads)))

    def work(start):
        rows = slice(start, start + block)
        stats = np.zeros(4, dtype=np.int64)
        _kernels.analyse_poses(
            prm, kinds, poses[rows], method_code, interior, n_inner, fout[rows], iout[rows], stats
        )
        return stats

    # list() re-raises any exception of a task.
    _add_newton_stats(sum(_get_executor(threads).map(work, range(0, count, block))))
    return fout, iout


#: Newton steps and solves of the compiled kernel so far in this process, at corners and at
#: edge points: [corner steps, corner solves, edge steps, edge solves] (diagnostics/benchmark).
NEWTON_STATS = np.zeros(4, dtype=np.int64)


def _add_newton_stats(stats: np.ndarray) -> None:
    with _executor_lock:
        NEWTON_STATS[:] += stats


def local_max_errors_compiled(
    design: RobotDesign, poses: np.ndarray, method: str, edge_points: int
) -> PoseErrors:
    prm, kinds = pack(design)
    interior = edge_interiors(method, edge_points)
    poses = np.ascontiguousarray(poses)
    fout, iout = _run_kernel(
        prm, kinds, poses, _kernels.METHOD_CODES[method], interior, max(0, edge_points - 2)
    )
    return _result_from_kernel(design, poses, method, edge_points, fout, iout)


def detail_from_kernel(design: RobotDesign, reason: int, leg: int, value: float, q0) -> str:
    k = _kernels
    thresholds = design.analysis
    if reason == k.R_INVALID:
        return INVALID_TEXT
    if reason in (k.R_LEG_CANNOT_REACH, k.R_JOINT_LIMITS):
        return _unreachable_text(design, leg, q0[leg])
    if reason in (k.R_TYPE2_FLIP, k.R_TYPE2_MEASURE):
        return _singular_text(2, reason == k.R_TYPE2_FLIP, value, thresholds.type2_threshold)
    if reason in (k.R_TYPE1_FLIP, k.R_TYPE1_MEASURE):
        return _singular_text(1, reason == k.R_TYPE1_FLIP, value, thresholds.type1_threshold)
    if reason == k.R_CORNER_NO_CONVERGENCE:
        return CORNER_NO_CONVERGENCE_TEXT
    return EDGE_NO_CONVERGENCE_TEXT


def _result_from_kernel(design, poses, method, edge_points, fout, iout) -> PoseErrors:
    k = _kernels
    status = np.ascontiguousarray(iout[:, k.I_STATUS])
    details: dict[int, str] = {}
    for index in np.flatnonzero(iout[:, k.I_REASON]):
        details[int(index)] = detail_from_kernel(
            design,
            int(iout[index, k.I_REASON]),
            int(iout[index, k.I_REASON_LEG]),
            float(fout[index, k.F_REASON_VALUE]),
            fout[index, k.F_Q0 : k.F_Q0 + 3],
        )
    return PoseErrors(
        poses=poses,
        status=status,
        details=details,
        nominal_joints=fout[:, k.F_Q0 : k.F_Q0 + 3].copy(),
        max_position_error=fout[:, k.F_MAXPOS].copy(),
        max_orientation_error=fout[:, k.F_MAXORI].copy(),
        position_worst_joint_errors=fout[:, k.F_POSDQ : k.F_POSDQ + 3].copy(),
        orientation_worst_joint_errors=fout[:, k.F_ORIDQ : k.F_ORIDQ + 3].copy(),
        position_method=iout[:, k.I_POSMETHOD].copy(),
        orientation_method=iout[:, k.I_ORIMETHOD].copy(),
        parallel_wrenches=iout[:, k.I_PARALLEL : k.I_PARALLEL + 3].astype(bool),
        wrenches_meet_centre=iout[:, k.I_MEET : k.I_MEET + 3].astype(bool),
        direction_variation=fout[:, k.F_DIRVAR : k.F_DIRVAR + 3].copy(),
        min_type2_measure=fout[:, k.F_MINT2].copy(),
        method=method,
        edge_points=edge_points,
        direction_threshold=design.analysis.direction_threshold,
    )

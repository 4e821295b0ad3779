"""The compiled backend (numba kernel): packing, threads, and the decoders of its output.

The kernel (:mod:`._kernel_analysis` on :mod:`._kernel_legs`; :mod:`._kernel_corners` for
``corners``) analyses a block of poses; this module feeds it blocks on a thread pool (the kernel
releases the GIL), and :func:`decode` turns its flat output columns into
:class:`.results.PoseErrors`, with the same statuses, texts and method descriptions as the numpy
backend; :func:`decode_pose` turns one pose's output row into the :class:`.results.PoseResult`
the single-pose path returns (the same values as that pose's :class:`.results.PoseErrors` row,
without building one). Same function names as :mod:`._numpy_backend`; chosen by
:func:`.methods.select_backend` (``corners``, ``edges`` and ``auto`` only). ``PARERR_THREADS=n``
limits the threads.

numba is imported with the JIT kernels, on first use: ``corners`` runs the same kernel
compiled ahead of time (:mod:`.kernel_build`) when ``make setup`` built it, without numba.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ._kernel_layout import (
    F_DIRVAR,
    F_MAXORI,
    F_MAXPOS,
    F_MINT2,
    F_ORIDQ,
    F_POSDQ,
    F_Q0,
    F_REASON_VALUE,
    I_MEET,
    I_ORIMETHOD,
    I_PARALLEL,
    I_POSMETHOD,
    I_REASON,
    I_REASON_LEG,
    I_STATUS,
    METHOD_CODES,
    N_FLOAT_OUT,
    N_INT_OUT,
    pack_design,
)
from .box import box_edge_interiors
from .design import RobotDesign
from .edge_maxima import refine_edge_values
from .kernel_build import ahead_corner_kernel, jit_kernels, numba_disabled
from .results import (
    METHOD_USED_BY_CODE,
    STATUS_BY_CODE,
    MethodUsed,
    PoseErrors,
    PoseResult,
    Status,
    detail_text,
    method_description,
)

NAME = "compiled"

#: Methods the kernel runs.
METHODS = tuple(METHOD_CODES)

#: numba installed and not disabled by ``PARERR_NO_NUMBA`` (checked without importing it).
AVAILABLE = not numba_disabled() and importlib.util.find_spec("numba") is not None


def _corner_kernel():
    """The ``corners`` kernel: the one compiled ahead of time when it was built from these
    sources (no numba import), else the JIT one. Both are the same compiled code."""
    return ahead_corner_kernel() or jit_kernels().corner_poses


def prepare(method: str) -> None:
    """Load the kernel ``method`` needs now (numba and the JIT kernels unless the corner
    kernel compiled ahead of time does), so that the first call does not pay for it."""
    if method == "corners":
        _corner_kernel()
    else:
        jit_kernels()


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


def _edge_interiors(method: str, edge_points: int) -> np.ndarray:
    """Interior edge points for the kernel (cached; the kernel only reads them)."""
    if method == "corners":
        return _NO_POINTS
    return _cached_edge_interiors(edge_points)


@functools.lru_cache(maxsize=16)
def _cached_edge_interiors(edge_points: int) -> np.ndarray:
    return np.ascontiguousarray(box_edge_interiors(edge_points))


_packed: dict[int, tuple[RobotDesign, np.ndarray, np.ndarray]] = {}


def _pack(design: RobotDesign) -> tuple[np.ndarray, np.ndarray]:
    """Kernel parameters of a design, cached per design object (designs are frozen)."""
    entry = _packed.get(id(design))
    if entry is None or entry[0] is not design:
        if len(_packed) >= 32:
            _packed.clear()
        entry = (design, *pack_design(design))
        _packed[id(design)] = entry
    return entry[1], entry[2]


def _kernel(params, kinds, poses, method_code, interior, n_inner, fout, iout, stats) -> None:
    """One kernel call on a block: the corners-only kernel for ``corners``, else the full
    analysis."""
    if method_code == METHOD_CODES["corners"]:
        _corner_kernel()(params, kinds, poses, fout, iout, stats)
    else:
        jit_kernels().analyse_poses(
            params, kinds, poses, method_code, interior, n_inner, fout, iout, stats
        )


def _run_kernel(params, kinds, poses, method_code, interior, n_inner):
    """Kernel outputs (fout, iout) for poses (N, 3), split over threads when worth it."""
    count = len(poses)
    fout = np.empty((count, N_FLOAT_OUT))
    iout = np.empty((count, N_INT_OUT), dtype=np.uint8)
    threads = thread_count()
    if threads == 1 or count < 2 * THREAD_BLOCK_POSES:
        stats = np.zeros(4, dtype=np.int64)
        _kernel(params, kinds, poses, method_code, interior, n_inner, fout, iout, stats)
        _add_newton_stats(stats)
        return fout, iout
    block = max(THREAD_BLOCK_POSES, -(-count // (8 * threads)))

    def work(start):
        rows = slice(start, start + block)
        stats = np.zeros(4, dtype=np.int64)
        _kernel(
            params,
            kinds,
            poses[rows],
            method_code,
            interior,
            n_inner,
            fout[rows],
            iout[rows],
            stats,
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


def local_max_errors(
    design: RobotDesign, poses: np.ndarray, method: str, edge_points: int
) -> PoseErrors:
    """Local maximum errors at poses (N, 3), method in :data:`METHODS`; arguments validated."""
    params, kinds = _pack(design)
    interior = _edge_interiors(method, edge_points)
    poses = np.ascontiguousarray(poses)
    fout, iout = _run_kernel(
        params, kinds, poses, METHOD_CODES[method], interior, max(0, edge_points - 2)
    )
    return decode(design, poses, method, edge_points, fout, iout)


#: Codes the single-pose path compares the kernel's row with (plain ints: cheaper than enums).
_OK = int(Status.OK)
_EDGES = int(MethodUsed.EDGES)


def pose_evaluator(design: RobotDesign, method: str, edge_points: int):
    """A function (x, y, phi) -> :class:`PoseResult` of that one pose, at the lowest latency
    (no threads; the design is packed once here): the kernel's row decoded by
    :func:`decode_pose`, ``auto``'s edge values first refined on that row
    (:func:`.edge_maxima.refine_edge_values`), as :func:`.methods.local_max_errors` refines
    them. Thread-safe."""
    params, kinds = pack_design(design)
    interior = _edge_interiors(method, edge_points)
    n_inner = max(0, edge_points - 2)
    code = METHOD_CODES[method]
    refines = method == "auto"

    def evaluate(x: float, y: float, phi: float) -> PoseResult:
        poses = np.array([[x, y, phi]], dtype=float)
        fout = np.empty((1, N_FLOAT_OUT))
        iout = np.empty((1, N_INT_OUT), dtype=np.uint8)
        stats = np.zeros(4, dtype=np.int64)
        _kernel(params, kinds, poses, code, interior, n_inner, fout, iout, stats)
        ints = iout[0].tolist()
        if (
            refines
            and ints[I_STATUS] == _OK
            and (ints[I_POSMETHOD] == _EDGES or ints[I_ORIMETHOD] == _EDGES)
        ):
            refine_edge_values(
                design,
                poses,
                fout[:, F_Q0 : F_Q0 + 3],
                iout[:, I_STATUS],
                edge_points,
                (fout[:, F_MAXPOS], fout[:, F_POSDQ : F_POSDQ + 3], iout[:, I_POSMETHOD]),
                (fout[:, F_MAXORI], fout[:, F_ORIDQ : F_ORIDQ + 3], iout[:, I_ORIMETHOD]),
            )
            ints = iout[0].tolist()
        return decode_pose(design, poses[0].tolist(), method, fout[0].tolist(), ints)

    return evaluate


def decode_pose(
    design: RobotDesign, pose: list[float], method: str, floats: list[float], ints: list[int]
) -> PoseResult:
    """One pose's kernel output row as :class:`PoseResult`: ``pose`` [x, y, phi], ``floats``
    and ``ints`` its rows of the float and integer columns as lists (``fout[i].tolist()``,
    ``iout[i].tolist()``). The same values, bit for bit, as ``decode(...).pose_result(i)``."""
    status = ints[I_STATUS]
    reason = ints[I_REASON]
    position_method = ints[I_POSMETHOD]
    orientation_method = ints[I_ORIMETHOD]
    nominal_joints = floats[F_Q0 : F_Q0 + 3]
    return PoseResult(
        x=pose[0],
        y=pose[1],
        phi=pose[2],
        status=STATUS_BY_CODE[status],
        status_detail=(
            detail_text(design, reason, ints[I_REASON_LEG], floats[F_REASON_VALUE], nominal_joints)
            if reason
            else ""
        ),
        method=method_description(
            method,
            status,
            position_method,
            orientation_method,
            ints[I_MEET : I_MEET + 3],
            floats[F_DIRVAR : F_DIRVAR + 3],
            ints[I_PARALLEL : I_PARALLEL + 3],
            design.analysis.direction_threshold,
        ),
        position_method=METHOD_USED_BY_CODE[position_method],
        orientation_method=METHOD_USED_BY_CODE[orientation_method],
        max_position_error=floats[F_MAXPOS],
        max_orientation_error=floats[F_MAXORI],
        nominal_joints=tuple(nominal_joints),
        position_worst_joint_errors=tuple(floats[F_POSDQ : F_POSDQ + 3]),
        orientation_worst_joint_errors=tuple(floats[F_ORIDQ : F_ORIDQ + 3]),
        min_singularity_measure=floats[F_MINT2],
    )


def decode(
    design: RobotDesign,
    poses: np.ndarray,
    method: str,
    edge_points: int,
    fout: np.ndarray,
    iout: np.ndarray,
) -> PoseErrors:
    """The kernel's output columns (fout, iout) for poses (N, 3) as :class:`PoseErrors`.

    The arrays of the result are views of the columns (no copies; fout and iout are the
    result's storage from here on)."""
    status = iout[:, I_STATUS]
    details: dict[int, str] = {}
    for index in np.flatnonzero(iout[:, I_REASON]).tolist():
        details[index] = detail_text(
            design,
            int(iout[index, I_REASON]),
            int(iout[index, I_REASON_LEG]),
            float(fout[index, F_REASON_VALUE]),
            fout[index, F_Q0 : F_Q0 + 3],
        )
    return PoseErrors(
        poses=poses,
        status=status,
        details=details,
        nominal_joints=fout[:, F_Q0 : F_Q0 + 3],
        max_position_error=fout[:, F_MAXPOS],
        max_orientation_error=fout[:, F_MAXORI],
        position_worst_joint_errors=fout[:, F_POSDQ : F_POSDQ + 3],
        orientation_worst_joint_errors=fout[:, F_ORIDQ : F_ORIDQ + 3],
        position_method=iout[:, I_POSMETHOD],
        orientation_method=iout[:, I_ORIMETHOD],
        # The kernel writes 0 or 1: the same bytes read as bool.
        parallel_wrenches=iout[:, I_PARALLEL : I_PARALLEL + 3].view(np.bool_),
        wrenches_meet_centre=iout[:, I_MEET : I_MEET + 3].view(np.bool_),
        direction_variation=fout[:, F_DIRVAR : F_DIRVAR + 3],
        min_type2_measure=fout[:, F_MINT2],
        method=method,
        edge_points=edge_points,
        direction_threshold=design.analysis.direction_threshold,
    )

#!/usr/bin/env python3
"""Benchmark of the numerical core (``make bench``), issue #12: speed against two fair
baselines measured in the same run, the corner kernel against a frozen copy of the previous
one, end-to-end ``parerr map`` and ``parerr pose`` processes, latency and memory.

Both paper robots, phi = 0, 0.5 mm grid (the edge map: 1 mm). Every timed figure is repeated N
times, interleaved (the machine is shared): min / median / max over the N runs; ratios are
medians of the per-run ratios. Baselines (bench/baseline.py):

- fsolve: per pose, 8 ``scipy.optimize.fsolve`` solves from the nominal pose on a scalar
  closure residual per leg type (Python floats, math module), xtol 1e-14;
- numpy: a plain vectorized numpy implementation of the 8 corners (Newton over poses x
  corners, ``np.linalg.solve``), written from the paper's equations.

Targets (exit status 1 when one is missed, or when an answer check fails, <= 1e-9 relative):
compiled corner kernel >= 3x the frozen previous kernel (bench/reference_kernel/) on the same
poses and threads; numpy fallback >= 1x the numpy baseline; ``parerr map --method corners``
(0.5 mm) >= 8x the plain-numpy reference process (bench/e2e.py numpy), with the process's
seconds broken down; ``parerr pose`` (one pose) <= 0.7 s wall, without importing numba; edge
map >= 10x the fsolve baseline's corner throughput; single-pose latency <= 50 us; a map of
>= 1,000,000 poses under 1 GB.

    .venv-jazzy/bin/python bench/run.py [--quick] [--runs N]

``--quick`` (``make bench-quick``, the edit-measure loop): 2 runs per figure, smaller samples,
the edge maps at 2 mm, and the end-to-end figure as the ``parerr map`` process alone (the
plain-numpy reference process and the instrumented phases, about 30 s, only in the full
bench, which alone checks the end-to-end ratio).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # the checkout's parerr_ros, installed or not

import reference_kernel  # noqa: E402
import scaling  # noqa: E402
from baseline import fsolve_max_errors, numpy_max_errors  # noqa: E402
from figures import (  # noqa: E402
    agreement,
    best_time,
    failures,
    kernel_threads,
    relative_difference,
    report,
    spread,
    timed,
)
from processes import bench_end_to_end, bench_memory, bench_startup, memory_child  # noqa: E402

from parerr_ros.accuracy import (  # noqa: E402
    SinglePoseEvaluator,
    Status,
    compiled_available,
    load_design,
    local_max_errors,
    select_backend,
)
from parerr_ros.accuracy.box import box_edge_points  # noqa: E402
from parerr_ros.accuracy.workspace import grid_points  # noqa: E402
from parerr_ros.maps import compute_error_map  # noqa: E402

ROBOTS = ("paper-3rpr", "paper-3prr")
PHI = 0.0
STEP = 0.5e-3  # [m], corner maps
EDGE_STEP = 1e-3  # [m], edge maps
QUICK_EDGE_STEP = 2e-3  # [m], edge maps with --quick
EDGE_POINTS = 21

KERNEL_RATIO_TARGET = 3.0  # compiled corners vs the frozen previous kernel
FALLBACK_RATIO_TARGET = 1.0  # numpy fallback vs the plain numpy baseline
EDGE_RATIO_TARGET = 10.0
THREAD_SCALING_TARGET = 1.8  # 2 threads / 1 thread, corner kernel
THREAD_SHORTFALL = 0.10  # or at most this far below 2 separate processes at the same rounds
LATENCY_TARGET_US = 50.0
RELATIVE_TOLERANCE = 1e-9


def machine_line() -> str:
    model = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    versions = f"python {platform.python_version()}, numpy {np.__version__}"
    import scipy

    versions += f", scipy {scipy.__version__}"
    threads = 1
    if compiled_available():
        import numba

        versions += f", numba {numba.__version__} (kernel on)"
        threads = select_backend("corners").thread_count()
    else:
        versions += ", numba off (numpy fallback)"
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return f"{model}, {cores} cores usable, threads {threads}; {versions}; load average {load}"


def map_nodes(error_map, count: int, seed: int) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Random OK nodes of a map: their poses (count, 3) and (rows, cols) indices."""
    rows, cols = np.nonzero(error_map.status == Status.OK)
    pick = np.random.default_rng(seed).choice(rows.size, size=min(count, rows.size), replace=False)
    rows, cols = rows[pick], cols[pick]
    poses = np.column_stack([error_map.xs[cols], error_map.ys[rows], np.full(rows.size, PHI)])
    return poses, (rows, cols)


def grid_poses(design, step: float) -> np.ndarray:
    """The map's poses (M, 3): grid nodes inside the workspace at phi = PHI."""
    xs, ys, inside = grid_points(design.workspace, step)
    rows, cols = np.nonzero(inside)
    return np.column_stack([xs[cols], ys[rows], np.full(rows.size, PHI)])


def bench_corners(name: str, design, runs: int, quick: bool, executor) -> tuple[float, object]:
    """Corner figures of one robot; returns the fsolve baseline's median rate and the map."""
    threads = select_backend("corners", "compiled").thread_count() if compiled_available() else 1
    poses = grid_poses(design, STEP)
    rng = np.random.default_rng(7)
    sample = poses[rng.choice(len(poses), size=min(len(poses), 20_000 if quick else 100_000))]
    # Warm up every path (kernel cache loads, first-call costs), untimed.
    corner_map = compute_error_map(design, PHI, STEP, "corners")
    ok_rows, ok_cols = np.nonzero(corner_map.status == Status.OK)
    pick = rng.choice(ok_rows.size, size=(runs, 30 if quick else 60), replace=False)
    if compiled_available():
        reference_kernel.run(design, poses[:100], threads, executor)
    numpy_max_errors(design, sample[:100])
    local_max_errors(design, sample[:100], "corners", backend="numpy")

    rates = {key: [] for key in ("map", "kernel", "reference", "numpy", "fallback", "fsolve")}
    fsolve_checks, seconds_map = [], []
    for run in range(runs):
        seconds, corner_map = timed(lambda: compute_error_map(design, PHI, STEP, "corners"))
        seconds_map.append(seconds)
        rates["map"].append(len(poses) / seconds)
        if compiled_available():
            seconds, kernel_result = timed(
                lambda: local_max_errors(design, poses, "corners", backend="compiled")
            )
            rates["kernel"].append(len(poses) / seconds)
            seconds, (fout, iout) = timed(
                lambda: reference_kernel.run(design, poses, threads, executor)
            )
            rates["reference"].append(len(poses) / seconds)
        seconds, plain = timed(lambda: numpy_max_errors(design, sample))
        rates["numpy"].append(len(sample) / seconds)
        seconds, fallback = timed(
            lambda: local_max_errors(design, sample, "corners", backend="numpy")
        )
        rates["fallback"].append(len(sample) / seconds)
        where = (ok_rows[pick[run]], ok_cols[pick[run]])
        subset = np.column_stack([corner_map.xs[where[1]], corner_map.ys[where[0]]])
        subset = np.column_stack([subset, np.full(len(subset), PHI)])
        seconds, naive = timed(lambda subset=subset: fsolve_max_errors(design, subset))
        rates["fsolve"].append(len(subset) / seconds)
        fsolve_checks.append(agreement(corner_map, naive, where))
    median = {key: float(np.median(value)) for key, value in rates.items() if value}

    report(
        "baseline",
        f"{name}: fsolve (scalar residual, xtol 1e-14) {spread(rates['fsolve'])} poses/s "
        f"({pick.shape[1]} poses per run)",
    )
    report(
        "baseline",
        f"{name}: plain numpy corners {spread(rates['numpy'])} poses/s ({len(sample):,} poses)",
    )
    ok = fallback.status == Status.OK
    diff = agreement(fallback, plain[ok], ok)
    report(
        "check",
        f"{name}: answers: fsolve vs corner map {max(fsolve_checks):.1e}, plain numpy vs numpy "
        f"fallback {diff:.1e} max relative difference (target <= {RELATIVE_TOLERANCE:g})",
        max(fsolve_checks) <= RELATIVE_TOLERANCE and diff <= RELATIVE_TOLERANCE,
    )
    inside = int((corner_map.status != 255).sum())
    report(
        "corners",
        f"{name}: corner map (compute_error_map, {inside:,} poses, {threads} threads) "
        f"{spread(rates['map'])} poses/s in {spread(seconds_map, '.3f', ' s')} = "
        f"{median['map'] / median['numpy']:.1f}x plain numpy, "
        f"{median['map'] / median['fsolve']:.0f}x fsolve",
    )
    ratios = np.array(rates["fallback"]) / np.array(rates["numpy"])
    report(
        "fallback",
        f"{name}: numpy fallback corners {spread(rates['fallback'])} poses/s = "
        f"{spread(ratios, '.2f', 'x')} plain numpy (target >= {FALLBACK_RATIO_TARGET:g}x)",
        float(np.median(ratios)) >= FALLBACK_RATIO_TARGET,
    )
    if compiled_available():
        ok = kernel_result.status == Status.OK
        diff = max(
            relative_difference(kernel_result.max_position_error[ok], fout[ok, 3]),
            relative_difference(kernel_result.max_orientation_error[ok], fout[ok, 4]),
        )
        same = bool(np.array_equal(kernel_result.status, iout[:, 0]))
        ratios = np.array(rates["kernel"]) / np.array(rates["reference"])
        report(
            "kernel",
            f"{name}: compiled corners {spread(rates['kernel'])} poses/s vs the frozen previous "
            f"kernel {spread(rates['reference'])} poses/s on the same {len(poses):,} poses and "
            f"{threads} threads = {spread(ratios, '.2f', 'x')} (target >= "
            f"{KERNEL_RATIO_TARGET:g}x); same statuses {same}, maxima within {diff:.1e}",
            float(np.median(ratios)) >= KERNEL_RATIO_TARGET and same and diff <= RELATIVE_TOLERANCE,
        )
        kernel_bounds(name, design, poses, median["kernel"], threads, 4 if quick else 8)
    return median["fsolve"], corner_map


def kernel_bounds(
    name: str, design, poses: np.ndarray, rate: float, threads: int, rounds: int
) -> None:
    """What bounds the compiled corner kernel: Newton steps, thread scaling (against the
    machine's own, :mod:`scaling`), memory traffic."""
    backend = select_backend("corners", "compiled")
    backend.NEWTON_STATS[:] = 0
    with kernel_threads(1):
        one = min(timed(lambda: local_max_errors(design, poses, "corners"))[0] for _ in range(2))
    steps = backend.NEWTON_STATS[0] / max(1, backend.NEWTON_STATS[1])
    per_pose_ns = one / len(poses) * 1e9
    cores = len(os.sched_getaffinity(0))
    # Per pose: 3 inputs + 16 + 11 bytes of output columns, ~160 B; a few MB/s per thread.
    traffic = rate * (3 * 8 + 16 * 8 + 11) / 1e6
    from parerr_ros.accuracy import kernel_build

    which = "built ahead of time" if kernel_build.ahead_corner_kernel() is not None else "JIT"
    report(
        "bound",
        f"{name}: corner kernel ({which}) bound by its arithmetic: Newton at the corners in "
        f"vectorized lanes (16 poses x 4 corners per phase, 4 lanes per AVX2 instruction), "
        f"{steps:.2f} Newton steps per corner solve (1 is the floor: one step, whose bound "
        f"shows the next one below 1e-15; then one closure evaluation at the solution for the "
        f"singularity checks), 8 solves per pose; the per-pose stages around them in scalar "
        f"code (inverse kinematics, with libm's atan2 for revolute actuators, nominal "
        f"Jacobian and measures, reductions over the corners); {per_pose_ns:.0f} ns per pose "
        f"on 1 thread; memory traffic {traffic:.0f} MB/s, far below the memory bandwidth",
    )
    if cores < 2:
        return
    paired = scaling.paired_rounds(name, design, poses, rounds)
    if not paired["threads"]:
        report("scaling", f"{name}: no round ran its two helper processes at once")
        return
    threads_gain = statistics.median(paired["threads"])
    machine_gain = statistics.median(paired["processes"])
    report(
        "scaling",
        f"{name}: corner kernel on {len(poses):,} poses, {len(paired['threads'])} paired rounds: "
        f"2 threads give {spread(paired['threads'], '.2f', 'x')} of 1 thread; 2 independent "
        f"1-thread processes at the same rounds give {spread(paired['processes'], '.2f', 'x')} "
        f"(the machine's own scaling; target: 2 threads >= {THREAD_SCALING_TARGET:g}x, or "
        f"within {THREAD_SHORTFALL:.0%} of the processes' where the machine gives less)",
        threads_gain >= THREAD_SCALING_TARGET
        or threads_gain >= (1.0 - THREAD_SHORTFALL) * machine_gain,
    )


def bench_robot(name: str, quick: bool, runs: int, executor) -> None:
    design = load_design(name)
    repeats = 1 if quick else 2
    baseline_rate, corner_map = bench_corners(name, design, runs, quick, executor)

    # The edge map (the numpy fallback would need many minutes: timed on a subset there).
    solves = 8 + 12 * (EDGE_POINTS - 2)
    if compiled_available():
        seconds, edge_map = best_time(
            lambda: compute_error_map(
                design, PHI, QUICK_EDGE_STEP if quick else EDGE_STEP, "edges", EDGE_POINTS
            ),
            repeats,
        )
        inside = int((edge_map.status != 255).sum())
        edge_rate, what = inside / seconds, f"map of {inside:,} poses in {seconds:.3f} s (best)"
    else:
        part, part_where = map_nodes(corner_map, 2000, seed=6)
        seconds, part_result = best_time(
            lambda: local_max_errors(design, part, "edges", EDGE_POINTS), 1
        )
        # An edge "map" holding the subset only (its OK nodes are sampled below).
        edge_map = type(corner_map)(**corner_map.__dict__)
        edge_map.max_position_error = np.full_like(corner_map.max_position_error, np.nan)
        edge_map.max_orientation_error = np.full_like(corner_map.max_orientation_error, np.nan)
        edge_map.status = np.full_like(corner_map.status, 255)
        edge_map.max_position_error[part_where] = part_result.max_position_error
        edge_map.max_orientation_error[part_where] = part_result.max_orientation_error
        edge_map.status[part_where] = part_result.status
        edge_rate, what = len(part) / seconds, f"subset of {len(part)} poses in {seconds:.3f} s"
    ratio = edge_rate / baseline_rate  # the fsolve baseline's corner throughput
    report(
        "edges",
        f"{name}: n={EDGE_POINTS} ({solves} solves/pose) {what} = "
        f"{edge_rate:,.0f} poses/s = {ratio:.1f}x fsolve corners (target >= "
        f"{EDGE_RATIO_TARGET:.0f}x)",
        ratio >= EDGE_RATIO_TARGET,
    )
    few, few_where = map_nodes(edge_map, 2 if quick else 4, seed=2)
    naive_edges = fsolve_max_errors(design, few, box_edge_points(EDGE_POINTS))
    diff = max(
        relative_difference(edge_map.max_position_error[few_where], naive_edges[:, 0]),
        relative_difference(edge_map.max_orientation_error[few_where], naive_edges[:, 1]),
    )
    report(
        "edges",
        f"{name}: answers vs fsolve at all {solves} edge points of {len(few)} poses: max "
        f"relative difference {diff:.1e} (target <= {RELATIVE_TOLERANCE:g})",
        diff <= RELATIVE_TOLERANCE,
    )
    some, some_where = map_nodes(edge_map, 50 if quick else 200, seed=3)
    reference = local_max_errors(design, some, "edges", EDGE_POINTS, backend="numpy")
    diff = max(
        relative_difference(edge_map.max_position_error[some_where], reference.max_position_error),
        relative_difference(
            edge_map.max_orientation_error[some_where], reference.max_orientation_error
        ),
    )
    report(
        "edges",
        f"{name}: answers vs the numpy path on {len(some)} poses: max relative difference "
        f"{diff:.1e} (target <= {RELATIVE_TOLERANCE:g})",
        diff <= RELATIVE_TOLERANCE,
    )

    # Single-pose latency of the node's compute path.
    evaluator = SinglePoseEvaluator(design)
    poses, _ = map_nodes(corner_map, 2000, seed=4)
    for pose in poses[:50]:
        evaluator.evaluate(*pose)
    latencies = []
    for x, y, phi in poses:
        started = time.perf_counter_ns()
        result = evaluator.evaluate(x, y, phi)
        latencies.append(time.perf_counter_ns() - started)
        assert result.status == Status.OK
    latencies = np.array(latencies) / 1e3
    median = float(np.median(latencies))
    path = "compiled" if evaluator.compiled else "numpy"
    report(
        "latency",
        f"{name}: SinglePoseEvaluator({evaluator.method}, n={evaluator.edge_points}, {path})"
        f".evaluate over {len(poses)} poses: median {median:.1f} us, p90 "
        f"{np.percentile(latencies, 90):.1f} us, p99 {np.percentile(latencies, 99):.1f} us "
        f"(target median <= {LATENCY_TARGET_US:.0f} us)",
        median <= LATENCY_TARGET_US,
    )

    # Informational: the Newton step counts of the full analysis.
    if compiled_available():
        sample, _ = map_nodes(corner_map, 2000, seed=5)
        backend = select_backend("edges", "compiled")
        backend.NEWTON_STATS[:] = 0
        local_max_errors(design, sample, "edges", EDGE_POINTS, backend="compiled")
        steps = backend.NEWTON_STATS
        report(
            "info",
            f"{name}: Newton steps per solve: corners {steps[0] / steps[1]:.2f} (from X0 + J dq),"
            f" edge points {steps[2] / steps[3]:.2f} (warm start from the previous edge points)",
        )


def quick_map_process(name: str, scratch: Path) -> None:
    """--quick: the wall time of one ``parerr map --method corners`` (0.5 mm) process alone."""
    from processes import parerr_command, process_seconds

    command = [*parerr_command(), "map", "--robot", name, "--phi-deg", "0", "--method"]
    command += ["corners", "--step", str(STEP), "--out", str(scratch / name), "--json"]
    seconds, _ = process_seconds(command)
    report(
        "e2e",
        f"{name}: parerr map --method corners --step {STEP * 1e3:g} mm: {seconds:.2f} s wall "
        f"(1 run; --quick: no reference process, the ratio is checked by the full bench)",
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer runs and samples")
    parser.add_argument("--runs", type=int, default=None, help="runs per figure (default 5)")
    parser.add_argument("--memory-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        memory_child()
        return 0
    runs = args.runs or (2 if args.quick else 5)
    started = time.perf_counter()
    report("machine", machine_line())
    report("info", f"every timed figure: N = {runs} runs, median (min, max)")
    bench_startup(max(runs, 5))
    load_started = time.perf_counter()
    SinglePoseEvaluator(load_design(ROBOTS[0]), "edges")  # compile or load the kernel
    if compiled_available():
        ready = time.perf_counter() - load_started
        report("info", f"compiled kernel ready in {ready:.1f} s (first call: cache load/compile)")
    else:
        report("info", "numba missing or PARERR_NO_NUMBA set: numpy fallback, targets not expected")
    threads = select_backend("corners", "compiled").thread_count() if compiled_available() else 1
    with ThreadPoolExecutor(max_workers=threads) as executor:
        for name in ROBOTS:
            bench_robot(name, args.quick, runs, executor)
    with tempfile.TemporaryDirectory(prefix="parerr-bench-") as scratch:
        for name in ROBOTS:
            if args.quick:
                quick_map_process(name, Path(scratch))
            else:
                bench_end_to_end(name, max(1, runs // 2 + 1), Path(scratch))
    bench_memory()
    total = time.perf_counter() - started
    if failures:
        report("summary", f"{len(failures)} target(s) missed in {total:.0f} s:")
        for failure in failures:
            print(f"  - {failure}")
        return 1
    report("summary", f"all targets met in {total:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

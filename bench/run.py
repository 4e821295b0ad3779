#!/usr/bin/env python3
"""Benchmark of the numerical core (``make bench``): speed as ratios against a naive baseline
measured in the same run, plus latency and memory, each against its target.

Figures (both paper robots, phi = 0, 1 mm grid):

- baseline: the naive implementation (bench/baseline.py: per pose, 8 corner solves with
  scipy's fsolve from the nominal pose, in a Python loop) on a random subset of map nodes;
- corners: throughput of ``compute_error_map(method="corners")``, >= 300x the baseline, same
  answers as the baseline on its subset to 1e-9 relative;
- edges: throughput of the n = 21 edge map, >= 10x the baseline's corner throughput; answers
  checked against fsolve at all 236 edge points of a few poses, and against the numpy path;
- latency: median of ``SinglePoseEvaluator.evaluate`` (the node's compute path: one pose in,
  both errors out), design default method, <= 50 us;
- memory: a map of >= 1,000,000 poses (3-PRR, finer grid) in a child process, peak RSS < 1 GB.

Timings are the best of a few repeats (the machine may be shared); the baseline gets the same
treatment. One line per figure; the exit status is 1 when a target or an answer check fails.
Informational lines (no target) show the numpy fallback and the Newton step counts.

    .venv/bin/python bench/run.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # the checkout's parerr_ros, installed or not

from baseline import naive_edge_max_errors, naive_max_errors  # noqa: E402

from parerr_ros.accuracy import (  # noqa: E402
    SinglePoseEvaluator,
    Status,
    compiled_available,
    load_design,
    local_max_errors,
    select_backend,
)
from parerr_ros.accuracy.workspace import polygon_area  # noqa: E402
from parerr_ros.maps import compute_error_map  # noqa: E402

ROBOTS = ("paper-3rpr", "paper-3prr")
PHI = 0.0
STEP = 1e-3  # [m]
EDGE_POINTS = 21

CORNER_RATIO_TARGET = 300.0
EDGE_RATIO_TARGET = 10.0
LATENCY_TARGET_US = 50.0
MEMORY_TARGET_MB = 1024.0
MEMORY_POSES = 1_000_000
RELATIVE_TOLERANCE = 1e-9

failures: list[str] = []


def report(kind: str, text: str, passed: bool | None = None) -> None:
    """One figure per line; passed=None: informational."""
    verdict = "" if passed is None else ("  PASS" if passed else "  MISS")
    print(f"[{kind}] {text}{verdict}", flush=True)
    if passed is False:
        failures.append(f"{kind}: {text}")


def best_time(function, repeats: int):
    """Smallest wall time of ``repeats`` runs, and the last result."""
    best, result = float("inf"), None
    for _ in range(repeats):
        started = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - started)
    return best, result


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.abs(b)))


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


def bench_robot(name: str, quick: bool) -> None:
    design = load_design(name)
    repeats = 1 if quick else 3

    # The corner map (also gives the nodes for the baseline subset).
    seconds, corner_map = best_time(
        lambda: compute_error_map(design, PHI, STEP, "corners"), repeats
    )
    inside = int((corner_map.status != 255).sum())
    ok = int((corner_map.status == Status.OK).sum())
    corner_rate = inside / seconds

    # Baseline on a random subset of OK nodes, in rounds; best round.
    rounds, per_round = (2, 20) if quick else (3, 40)
    subset, where = map_nodes(corner_map, rounds * per_round, seed=1)
    values, times = [], []
    for r in range(rounds):
        chunk = subset[r * per_round : (r + 1) * per_round]
        started = time.perf_counter()
        values.append(naive_max_errors(design, chunk))
        times.append((time.perf_counter() - started) / len(chunk))
    naive = np.vstack(values)
    baseline_rate = 1.0 / min(times)
    report(
        "baseline",
        f"{name}: naive fsolve corners {baseline_rate:.0f} poses/s ({min(times) * 1e3:.2f} ms/pose,"
        f" {len(subset)} poses, best of {rounds} rounds)",
    )
    ratio = corner_rate / baseline_rate
    report(
        "corners",
        f"{name}: map of {inside} poses ({ok} OK) in {seconds:.3f} s = {corner_rate:,.0f} poses/s"
        f" = {ratio:.0f}x baseline (target >= {CORNER_RATIO_TARGET:.0f}x)",
        ratio >= CORNER_RATIO_TARGET,
    )
    diff = max(
        relative_difference(corner_map.max_position_error[where], naive[:, 0]),
        relative_difference(corner_map.max_orientation_error[where], naive[:, 1]),
    )
    report(
        "corners",
        f"{name}: answers vs baseline on its {len(subset)} poses: max relative difference "
        f"{diff:.1e} (target <= {RELATIVE_TOLERANCE:g})",
        diff <= RELATIVE_TOLERANCE,
    )

    # The edge map (the numpy fallback would need many minutes: timed on a subset there).
    solves = 8 + 12 * (EDGE_POINTS - 2)
    if compiled_available():
        seconds, edge_map = best_time(
            lambda: compute_error_map(design, PHI, STEP, "edges", EDGE_POINTS),
            max(1, repeats - 1),
        )
        edge_rate, what = inside / seconds, f"map in {seconds:.3f} s"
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
    ratio = edge_rate / baseline_rate
    report(
        "edges",
        f"{name}: n={EDGE_POINTS} ({solves} solves/pose) {what} = "
        f"{edge_rate:,.0f} poses/s = {ratio:.1f}x baseline corners (target >= "
        f"{EDGE_RATIO_TARGET:.0f}x)",
        ratio >= EDGE_RATIO_TARGET,
    )
    few, few_where = map_nodes(edge_map, 2 if quick else 4, seed=2)
    naive_edges = naive_edge_max_errors(design, few, EDGE_POINTS)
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

    # Informational: the numpy fallback and the Newton step counts.
    sample, _ = map_nodes(corner_map, 5000 if quick else 20000, seed=5)
    seconds, _ = best_time(
        lambda: local_max_errors(design, sample, "corners", EDGE_POINTS, backend="numpy"), 1
    )
    report(
        "info",
        f"{name}: numpy fallback corners {len(sample) / seconds:,.0f} poses/s = "
        f"{len(sample) / seconds / baseline_rate:.0f}x baseline ({len(sample)} poses)",
    )
    if compiled_available():
        backend = select_backend("edges")
        backend.NEWTON_STATS[:] = 0
        local_max_errors(design, sample[:2000], "edges", EDGE_POINTS)
        steps = backend.NEWTON_STATS
        report(
            "info",
            f"{name}: Newton steps per solve: corners {steps[0] / steps[1]:.2f} (from X0 + J dq),"
            f" edge points {steps[2] / steps[3]:.2f} (warm start from the previous edge points)",
        )


def peak_rss_mb() -> float:
    """Peak resident set size of this process [MB]: VmHWM (starts afresh at exec, unlike
    getrusage's ru_maxrss, which a child inherits from the parent it was forked from)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def memory_child() -> None:
    """Map of >= MEMORY_POSES poses of the 3-PRR; prints JSON with the peak RSS."""
    design = load_design("paper-3prr")
    area = abs(polygon_area(design.workspace.vertices))
    step = float(np.sqrt(area / MEMORY_POSES)) * 0.995
    SinglePoseEvaluator(design)  # load the kernel before "after imports"
    before = peak_rss_mb()
    started = time.perf_counter()
    error_map = compute_error_map(design, PHI, step)
    seconds = time.perf_counter() - started
    peak = peak_rss_mb()
    print(
        json.dumps(
            {
                "step": step,
                "method": error_map.method,
                "poses": int((error_map.status != 255).sum()),
                "grid": list(error_map.status.shape),
                "seconds": seconds,
                "rss_before_mb": before,
                "peak_rss_mb": peak,
            }
        )
    )


def bench_memory() -> None:
    output = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--memory-child"],
        capture_output=True,
        text=True,
        check=True,
    )
    child = json.loads(output.stdout.strip().splitlines()[-1])
    passed = child["poses"] >= MEMORY_POSES and child["peak_rss_mb"] < MEMORY_TARGET_MB
    report(
        "memory",
        f"paper-3prr map ({child['method']}, step {child['step'] * 1e3:.3f} mm, grid "
        f"{child['grid'][0]}x{child['grid'][1]}): {child['poses']:,} poses in "
        f"{child['seconds']:.1f} s, peak RSS {child['peak_rss_mb']:.0f} MB "
        f"(after imports and kernel load {child['rss_before_mb']:.0f} MB; "
        f"target >= {MEMORY_POSES:,} poses under {MEMORY_TARGET_MB:.0f} MB)",
        passed,
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and samples")
    parser.add_argument("--memory-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        memory_child()
        return 0
    started = time.perf_counter()
    report("machine", machine_line())
    load_started = time.perf_counter()
    SinglePoseEvaluator(load_design(ROBOTS[0]), "edges")  # compile or load the kernel
    if compiled_available():
        ready = time.perf_counter() - load_started
        report("info", f"compiled kernel ready in {ready:.1f} s (first call: cache load/compile)")
    else:
        report("info", "numba missing or PARERR_NO_NUMBA set: numpy fallback, targets not expected")
    for name in ROBOTS:
        bench_robot(name, args.quick)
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

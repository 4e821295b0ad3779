#!/usr/bin/env python3
"""Benchmark of design studies (issue #23): where one design's time goes, designs per second
in-process and on Dask with 1 and 2 workers, and the shipped study end to end against one
0.5 mm corners map process of paper-3prr measured in the same run.

Workload: the shipped study config/studies/paper_3prr.yaml (3-PRR, triangle of circumradius
0.3 m at phi = 0 and 10 deg, 5 mm grid: 9250 poses per design, method auto).

Section 3 runs first (its table provides the designs of 1 and 2).

1. One design of the study, stage by stage (thread CPU time, so a loaded machine disturbs it
   less than the wall), in this process and inside a Dask worker: the grid and mask (once per
   workspace now), the corner kernel (inverse kinematics and the 8 corner solves of every
   node), ``auto`` on the decisive nodes (its conditions, edges and edge refinement where they
   fire), the reductions, the task's transfer (pickled sizes and times), and for comparison
   ``auto`` on every node (the scoring before #23). Dask's overhead: a no-op task's round trip.
2. Designs/s on --designs designs drawn from the study's own table (what the optimizer really
   scores, seed 0): in this process (score_batch, one thread) and through
   StudyRunner.evaluate (tasks of several designs spread over the workers, rows streamed to
   the table) on a running LocalCluster of 1 and 2 single-threaded worker processes. Every
   figure --repeats times: median (min, max).
3. ``parerr study config/studies/paper_3prr.yaml`` as a process (default LocalCluster, cluster
   start and outputs included), each after 3 ``parerr map --robot paper-3prr --method
   corners --step 0.0005`` processes (their median is the run's unit). Targets: <= 30 s
   wall, >= 128 designs/s, <= 40x the map process (median of the per-run ratios); the
   table's error columns equal to ``auto`` on every node, bit for bit, on --check designs
   (and every column within 1e-12 relative).

Exit status 1 when a target is missed or a check fails. ``--quick`` (``make bench-quick``):
fewer designs and repeats, one study run.

    .venv-jazzy/bin/python bench/study_bench.py [--quick] [--designs 128] [--repeats 3]
        [--study-runs 3] [--check 20]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import numpy as np  # noqa: E402
from figures import failures, report, spread  # noqa: E402

from parerr_ros.accuracy import design_from_mapping, local_max_errors  # noqa: E402
from parerr_ros.studies import corners_first, load_study, scoring, tasks  # noqa: E402
from parerr_ros.studies.params import candidate_mapping  # noqa: E402
from parerr_ros.studies.runner import SPREAD, StudyRunner, dask_client  # noqa: E402
from parerr_ros.studies.table import ResultsTable  # noqa: E402

SPEC = HERE.parent / "config" / "studies" / "paper_3prr.yaml"
STUDY_WALL_TARGET = 30.0  # [s]
STUDY_RATE_TARGET = 128.0  # designs/s
STUDY_MAP_RATIO_TARGET = 40.0  # study wall / one 0.5 mm corners map process
MAPS_PER_RUN = 3  # map processes timed before each study run (their median is the unit)
RELATIVE_TOLERANCE = 1e-12


def load_text() -> str:
    return "load average " + ", ".join(f"{v:.2f}" for v in os.getloadavg())


def no_op(index: int) -> int:
    return index


def stages(batch, settings, repeats: int) -> dict[str, list[float]]:
    """Thread CPU time [ms] of each stage of scoring, per design (min over repeats)."""
    times: dict[str, list[float]] = {}

    def cpu(key, function):
        best, result = math.inf, None
        for _ in range(repeats):
            started = time.thread_time()
            result = function()
            best = min(best, time.thread_time() - started)
        times.setdefault(key, []).append(best * 1e3)
        return result

    for _identifier, _values, mapping in batch:
        design = cpu("design from mapping", lambda m=mapping: design_from_mapping(m))
        poses = cpu(
            "grid and mask (uncached)", lambda d=design: scoring.required_poses(d, settings)
        )
        count = len(settings.orientations)
        per = len(poses) // count
        blocks = [slice(k * per, (k + 1) * per) for k in range(count)]
        corners = cpu(
            "corner kernel (IK + 8 corners, every node)",
            lambda d=design, p=poses: local_max_errors(d, p, "corners", backend="compiled"),
        )
        values = corners_first.node_values_of(corners)
        nodes = cpu(
            "decisive nodes (selection)",
            lambda v=values, b=blocks: corners_first.decisive_nodes(v, b),
        )
        cpu(
            "auto on the decisive nodes (conditions, edges)",
            lambda d=design, p=poses, n=nodes: local_max_errors(
                d, p[n], "auto", backend="compiled"
            ),
        )
        times.setdefault("decisive nodes [count]", []).append(float(nodes.size))
        cpu("whole score_mapping", lambda m=mapping: scoring.score_mapping(m, settings))
        cpu(
            "before #23: auto on every node",
            lambda d=design, p=poses: local_max_errors(d, p, "auto", backend="compiled"),
        )
    whole = np.array(times["whole score_mapping"])
    parts = sum(
        np.array(times[key])
        for key in (
            "design from mapping",
            "corner kernel (IK + 8 corners, every node)",
            "decisive nodes (selection)",
            "auto on the decisive nodes (conditions, edges)",
        )
    )
    times["reductions and the rest (whole minus parts)"] = list(whole - parts)
    return times


def stage_lines(where: str, times: dict[str, list[float]]) -> None:
    for key, values in times.items():
        unit = "" if "[count]" in key else " ms"
        report(
            "stages",
            f"{where}: {key}: median {statistics.median(values):.3g}{unit} "
            f"(min {min(values):.3g}, max {max(values):.3g}; {len(values)} designs)",
        )


def bench_stages(batch, settings, repeats: int, client) -> None:
    """Section 1: in this process and in a worker; transfer; the no-op round trip."""
    client.run(tasks.keep_freed_memory)  # as score_batch does on a worker's first task
    report("stages", f"one design, thread CPU time, min of {repeats} repeats; {load_text()}")
    stage_lines("in-process", stages(batch, settings, repeats))
    worker_times = list(client.run(stages, batch, settings, repeats).values())[0]
    stage_lines("inside a Dask worker", worker_times)
    arguments = pickle.dumps((batch, settings))
    started = time.perf_counter()
    rows = tasks.score_batch(batch, settings)
    scored = time.perf_counter() - started
    result = pickle.dumps(rows)
    started = time.perf_counter()
    for _ in range(20):
        pickle.loads(pickle.dumps((batch, settings)))
        pickle.loads(pickle.dumps(rows))
    pickling = (time.perf_counter() - started) / 20
    report(
        "transfer",
        f"a task of {len(batch)} designs: {len(arguments) / 1e3:.1f} kB of arguments, "
        f"{len(result) / 1e3:.1f} kB of rows; pickle + unpickle both {pickling * 1e3:.2f} ms "
        f"({pickling / scored * 100:.2f} % of its scoring)",
    )
    trips = []
    for _ in range(3):
        started = time.perf_counter()
        futures = [client.submit(no_op, i, pure=False) for i in range(200)]
        client.gather(futures)
        trips.append((time.perf_counter() - started) / 200 * 1e3)
    report("dask", f"no-op task, 200 in flight, 1 worker: {spread(trips, '.2f', ' ms')} per task")


def bench_rates(spec, batch, settings, value_sets, repeats: int) -> None:
    """Section 2: designs/s in-process and with 1 and 2 workers."""
    rates, cpu = [], []
    for _ in range(repeats):
        started, started_cpu = time.perf_counter(), time.thread_time()
        tasks.score_batch(batch, settings)
        rates.append(len(batch) / (time.perf_counter() - started))
        cpu.append((time.thread_time() - started_cpu) / len(batch) * 1e3)
    report(
        "rate",
        f"in-process (1 thread): {spread(rates, '.1f')} designs/s; CPU "
        f"{spread(cpu, '.2f', ' ms')} per design ({repeats} runs of {len(batch)} designs; "
        f"{load_text()})",
    )
    for workers in (1, 2):
        with dask_client(workers=workers) as client:
            client.run(tasks.score_batch, batch[:2], settings)  # warm every worker
            rates, inside = [], []
            for _ in range(repeats):
                with tempfile.TemporaryDirectory() as folder:
                    table = ResultsTable(
                        Path(folder), spec.labels, len(spec.orientations), spec.study_hash()
                    )
                    runner = StudyRunner(spec, table, client)
                    started = time.perf_counter()
                    runner.evaluate(value_sets, SPREAD)
                    rates.append(runner.evaluated / (time.perf_counter() - started))
                    inside.append(statistics.mean(r["seconds"] for r in table.rows.values()))
            report(
                "rate",
                f"Dask, {workers} worker(s): {spread(rates, '.1f')} designs/s ({repeats} runs of "
                f"{len(value_sets)} designs, spread {runner.spread_batch(len(value_sets))} per "
                f"task); wall inside the worker {spread(np.array(inside) * 1e3, '.2f', ' ms')} "
                f"per design; {load_text()}",
            )


def parerr_command() -> list[str]:
    return [sys.executable, "-c", "from parerr_ros.cli import run; run()"]


def bench_study(runs: int, check: int, scratch: Path) -> Path:
    """Section 3: the shipped study as a process against a 0.5 mm corners map process.
    Returns the last run's output folder."""
    study_walls, map_walls, rates, loads = [], [], [], []
    out = None
    for run in range(runs):
        # The map process is short (0.3-0.6 s on this VM) and its wall time varies with the
        # machine's moment: each study run is set against the median of MAPS_PER_RUN of them,
        # made just before it.
        walls = []
        for index in range(MAPS_PER_RUN):
            map_out = scratch / f"map-{run}-{index}"
            started = time.perf_counter()
            subprocess.run(
                [
                    *parerr_command(),
                    *("map", "--robot", "paper-3prr", "--phi-deg", "0", "--method", "corners"),
                    *("--step", "0.0005", "--out", str(map_out), "--json"),
                ],
                check=True,
                capture_output=True,
            )
            walls.append(time.perf_counter() - started)
        map_walls.append(statistics.median(walls))
        out = scratch / f"study-{run}"
        loads.append(os.getloadavg()[0])
        started = time.perf_counter()
        done = subprocess.run(
            [*parerr_command(), "study", str(SPEC), "--out", str(out), "--json"],
            check=True,
            capture_output=True,
            text=True,
        )
        study_walls.append(time.perf_counter() - started)
        summary = json.loads(done.stdout)
        rates.append(summary["n_designs"] / study_walls[-1])
    ratios = np.array(study_walls) / np.array(map_walls)
    where = f"{runs} run(s), 1-minute load average at the starts {spread(loads, '.1f')}"
    report(
        "study",
        f"parerr study {SPEC.name}: {summary['n_designs']} designs, {summary['n_feasible']} "
        f"feasible, {spread(study_walls, '.1f', ' s')} wall (target <= {STUDY_WALL_TARGET:g} s); "
        f"{where}",
        float(np.median(study_walls)) <= STUDY_WALL_TARGET,
    )
    report(
        "study",
        f"{spread(rates, '.0f')} designs/s over the whole command (target >= "
        f"{STUDY_RATE_TARGET:g})",
        float(np.median(rates)) >= STUDY_RATE_TARGET,
    )
    report(
        "study",
        f"one 0.5 mm corners map process of paper-3prr (median of {MAPS_PER_RUN} before each "
        f"study run) {spread(map_walls, '.2f', ' s')}; study / "
        f"map {spread(ratios, '.1f', 'x')} (target <= {STUDY_MAP_RATIO_TARGET:g}x)",
        float(np.median(ratios)) <= STUDY_MAP_RATIO_TARGET,
    )
    check_table(out, check)
    return out


def check_table(out: Path, count: int) -> None:
    """Rows of the study table against auto on every node (the scoring before #23)."""
    import pyarrow.parquet as pq

    spec = load_study(SPEC)
    settings = scoring.ScoringSettings(
        spec.orientations, spec.step, spec.method, corners_first=False
    )
    rows = [r for r in pq.read_table(out / "results.parquet").to_pylist() if r["status"] == "ok"]
    pick = np.random.default_rng(0).choice(len(rows), size=min(count, len(rows)), replace=False)
    # The worst designs of the table first: they decide the answer.
    rows.sort(key=lambda r: r["worst_position_error"])
    chosen = [rows[0], *(rows[i] for i in pick)]
    names = scoring.metric_names(len(spec.orientations)) + scoring.count_names()
    worst, identical = 0.0, True
    for row in chosen:
        mapping = candidate_mapping(spec, {label: row[label] for label in spec.labels})
        expected = scoring.score_mapping(mapping, settings)
        for name in names:
            a, b = row[name], expected[name]
            if isinstance(b, float) and math.isnan(b) and math.isnan(a):
                continue
            worst = max(worst, abs(a - b) / max(abs(b), 1e-300))
            identical &= "error" not in name or a == b
    report(
        "check",
        f"{len(chosen)} rows of the study's table (its best and random ones) against auto on "
        f"every node: error columns bit-identical {identical}, every column within "
        f"{worst:.1e} relative (target <= {RELATIVE_TOLERANCE:g})",
        identical and worst <= RELATIVE_TOLERANCE,
    )


def study_designs(out: Path, count: int) -> list[dict[str, float]]:
    """``count`` designs drawn (seed 0) from the shipped study's own table: the designs a study
    really scores (the optimizer's population), not uniform samples of the box."""
    import pyarrow.parquet as pq

    spec = load_study(SPEC)
    rows = pq.read_table(out / "results.parquet").to_pylist()
    pick = np.random.default_rng(0).choice(len(rows), size=min(count, len(rows)), replace=False)
    return [{label: rows[i][label] for label in spec.labels} for i in sorted(pick)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer designs, repeats, runs")
    parser.add_argument("--designs", type=int, default=None, help="designs per rate run")
    parser.add_argument("--repeats", type=int, default=None, help="runs per rate figure")
    parser.add_argument("--study-runs", type=int, default=None, help="shipped-study processes")
    parser.add_argument("--check", type=int, default=None, help="table rows checked")
    args = parser.parse_args()
    designs = args.designs or (32 if args.quick else 128)
    repeats = args.repeats or (2 if args.quick else 3)
    study_runs = args.study_runs or (1 if args.quick else 3)
    check = args.check or (5 if args.quick else 20)

    os.environ["PARERR_THREADS"] = "1"
    started = time.perf_counter()
    spec = load_study(SPEC)
    settings = scoring.ScoringSettings(spec.orientations, spec.step, spec.method)
    report(
        "machine",
        f"{len(os.sched_getaffinity(0))} cores usable; workload {spec.name}, 5 mm grid, 9250 "
        f"poses per design, method {spec.method}; {load_text()}",
    )
    with tempfile.TemporaryDirectory(prefix="parerr-study-bench-") as scratch:
        out = bench_study(study_runs, check, Path(scratch))
        value_sets = study_designs(out, designs)
    batch = [(f"d{i}", v, candidate_mapping(spec, v)) for i, v in enumerate(value_sets)]
    tasks.score_batch(batch[:2], settings)  # warm-up (kernel cache loads)
    with dask_client(workers=1) as client:
        bench_stages(batch[: 4 if args.quick else 8], settings, 2 if args.quick else 3, client)
    bench_rates(spec, batch, settings, value_sets, repeats)
    total = time.perf_counter() - started
    if failures:
        report("summary", f"{len(failures)} target(s) missed in {total:.0f} s:")
        for failure in failures:
            print(f"  - {failure}")
        return 1
    report("summary", f"all study targets met in {total:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

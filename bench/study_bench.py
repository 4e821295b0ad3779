#!/usr/bin/env python3
"""Benchmark of design studies on Dask: designs per second with 1 and 2 local workers, and the
scheduling overhead per task.

Workload: the shipped study config/studies/paper_3prr.yaml (3-PRR, triangle of circumradius
0.3 m at phi = 0 and 10 deg, method auto) at the grid step given by --step (default 5 mm:
4625 nodes per orientation, 9250 poses per design), scoring --designs Sobol designs of its five
family parameters. Each run scores the same designs into a fresh output folder on an already
running LocalCluster (worker processes, one thread each, PARERR_THREADS=1) through
StudyRunner.evaluate (Dask tasks, rows streamed into a Parquet table), so the figure is the
study's steady throughput, not cluster start-up or the final outputs (timed separately: a
resumed run_study, which only rewrites the table, best.yaml, pareto.png and summary.json).

Also measured:
- in-process scoring time per design (scoring.score_batch in this process, one thread), the
  work a task does;
- scheduling overhead per task: the mean round trip of --tasks no-op tasks submitted one by
  one, all in flight, on 1 worker (client.submit + as_completed);
- scoring time per design measured inside the workers (the rows' ``seconds``);
- time per design with 1 worker minus the in-process time: what Dask and the table add.

Every figure is repeated --repeats times; min / median / max and the run count are printed.

    .venv-jazzy/bin/python bench/study_bench.py [--step 0.005] [--designs 64] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from parerr_ros.studies import load_study, run_study  # noqa: E402
from parerr_ros.studies.params import candidate_mapping  # noqa: E402
from parerr_ros.studies.runner import StudyRunner, dask_client  # noqa: E402
from parerr_ros.studies.scoring import ScoringSettings, score_batch  # noqa: E402
from parerr_ros.studies.search import qmc_value_sets  # noqa: E402
from parerr_ros.studies.table import ResultsTable  # noqa: E402

SPEC = HERE.parent / "config" / "studies" / "paper_3prr.yaml"


def spread(values: list[float]) -> str:
    return (
        f"min {min(values):.3g}  median {statistics.median(values):.3g}  "
        f"max {max(values):.3g}  ({len(values)} runs)"
    )


def no_op(index: int) -> int:
    return index


def study_spec(step: float, designs: int, batch_size: int):
    """The shipped study with its step, a Sobol search of ``designs`` and no base design."""
    import dataclasses

    spec = load_study(SPEC)
    search = dataclasses.replace(
        spec.search, strategy="sobol", samples=designs, include_base=False, seed=7
    )
    return dataclasses.replace(spec, step=step, search=search, batch_size=batch_size)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--step", type=float, default=0.005, help="grid step [m]")
    parser.add_argument("--designs", type=int, default=64, help="designs per run")
    parser.add_argument("--batch-size", type=int, default=1, help="designs per Dask task")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure")
    parser.add_argument("--tasks", type=int, default=300, help="no-op tasks for the overhead")
    args = parser.parse_args()

    os.environ["PARERR_THREADS"] = "1"
    spec = study_spec(args.step, args.designs, args.batch_size)
    settings = ScoringSettings(spec.orientations, spec.step, spec.method, spec.edge_points)
    value_sets = qmc_value_sets(spec)
    batch = [(f"d{i}", v, candidate_mapping(spec, v)) for i, v in enumerate(value_sets)]
    rows = score_batch(batch[:2], settings)  # warm-up (numba cache load)
    nodes = rows[0].get("n_nodes", 0)
    print(
        f"machine: {platform.node()} {platform.processor() or platform.machine()}, "
        f"{len(os.sched_getaffinity(0))} cores usable; python {platform.python_version()}"
    )
    print(
        f"workload: {spec.name}, step {spec.step * 1e3:g} mm, {nodes} poses per design "
        f"({len(spec.orientations)} orientations), method {spec.method}, "
        f"{len(value_sets)} Sobol designs per run, {args.batch_size} design(s) per task"
    )

    direct = []
    for _ in range(args.repeats):
        started = time.perf_counter()
        score_batch(batch, settings)
        direct.append((time.perf_counter() - started) / len(batch) * 1e3)
    print(f"in-process scoring [ms/design]:          {spread(direct)}")

    per_design_1 = []
    for workers in (1, 2):
        with dask_client(workers=workers) as client:  # the cluster `parerr study` starts
            per_design_1 += bench_workers(client, workers, spec, settings, batch, value_sets, args)
    extra = [p - statistics.median(direct) for p in per_design_1]
    print(f"Dask + table overhead per design, 1 worker [ms]: {spread(extra)}")
    return 0


def bench_workers(client, workers, spec, settings, batch, value_sets, args) -> list[float]:
    """Designs/s, scoring time inside the worker and (1 worker) the no-op task round trip,
    (2 workers) the outputs of a resumed run. Returns the ms per design of each run with 1
    worker (none with 2)."""
    from distributed import as_completed

    client.run(score_batch, batch[:1], settings)  # warm every worker
    rates, inside = [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as folder:
            table = ResultsTable(
                Path(folder), spec.labels, len(spec.orientations), spec.study_hash()
            )
            runner = StudyRunner(spec, table, client)
            started = time.perf_counter()
            runner.evaluate(value_sets, args.batch_size)
            rates.append(runner.evaluated / (time.perf_counter() - started))
            inside.append(statistics.mean(r["seconds"] for r in table.rows.values()) * 1e3)
    print(f"designs/s with {workers} worker(s):            {spread(rates)}")
    print(f"  scoring inside the worker [ms/design]:  {spread(inside)}")
    if workers == 1:
        overhead = []
        for _ in range(args.repeats):
            started = time.perf_counter()
            futures = [client.submit(no_op, i, pure=False) for i in range(args.tasks)]
            for _future in as_completed(futures):
                pass
            overhead.append((time.perf_counter() - started) / args.tasks * 1e3)
        print(f"no-op task round trip, 1 worker [ms/task]: {spread(overhead)}")
    if workers == 2:
        outputs = []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as folder:
                run_study(spec, Path(folder), client)  # scores, then writes the outputs
                started = time.perf_counter()
                run_study(spec, Path(folder), client)  # all resumed: outputs only
                outputs.append(time.perf_counter() - started)
        print(f"outputs per run (table, best.yaml, png) [s]: {spread(outputs)}")
    return [1e3 / rate for rate in rates] if workers == 1 else []


if __name__ == "__main__":
    sys.exit(main())

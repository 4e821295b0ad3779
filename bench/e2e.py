#!/usr/bin/env python3
"""End-to-end map processes for ``bench/run.py`` (issue #12), each run as its own process.

    e2e.py numpy --robot NAME --step S --out DIR     the plain-numpy reference process
    e2e.py phases --robot NAME --step S --out DIR    what ``parerr map --method corners`` does,
                                                     phase by phase, with a timer on each

``numpy``: load the design, mask the grid (the library's ``grid_points``: the same poses),
:func:`baseline.numpy_max_errors` at every node, save the grids with ``np.savez``.
``phases``: the calls of ``parerr map`` (``cli/offline.py``) in order; prints one JSON line of
seconds: imports, design, kernel load (first kernel call on one pose), mask, compute, save.
The interpreter's own start and exit are the process's wall time minus their sum (measured
outside).
"""

from __future__ import annotations

import time

STARTED = time.perf_counter()

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent


def run_numpy(robot: str, step: float, out: Path) -> dict:
    import numpy as np

    sys.path.insert(0, str(HERE))
    from baseline import numpy_max_errors

    from parerr_ros.accuracy import load_design
    from parerr_ros.accuracy.workspace import grid_points

    design = load_design(robot)
    xs, ys, inside = grid_points(design.workspace, step)
    rows, cols = np.nonzero(inside)
    poses = np.stack([xs[cols], ys[rows], np.zeros(rows.size)], axis=1)
    errors = numpy_max_errors(design, poses)
    position = np.full(inside.shape, np.nan)
    orientation = np.full(inside.shape, np.nan)
    position[rows, cols] = errors[:, 0]
    orientation[rows, cols] = errors[:, 1]
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / "errors.npz", xs=xs, ys=ys, pos=position, ori=orientation)
    return {"poses": int(rows.size)}


def run_phases(robot: str, step: float, out: Path) -> dict:
    marks = {}
    last = STARTED

    def mark(name):
        nonlocal last
        now = time.perf_counter()
        marks[name] = now - last
        last = now

    from parerr_ros.accuracy import load_design, local_max_errors
    from parerr_ros.accuracy.workspace import grid_points
    from parerr_ros.cli.output import save_map_outputs
    from parerr_ros.maps import compute_error_map

    mark("imports")
    design = load_design(robot)
    mark("design")
    # The map's first kernel call pays for loading the kernel: the one built ahead of time, or
    # (not built) importing numba and loading the JIT kernel from its cache.
    centre = [[*(sum(b) / 2 for b in zip(*design.workspace.bounds(), strict=True)), 0.0]]
    local_max_errors(design, centre, "corners", backend="compiled")
    mark("kernel load")
    grid_points(design.workspace, step)
    mark("mask")
    error_map = compute_error_map(design, 0.0, step, "corners")
    marks["compute"] = time.perf_counter() - last - 0.0
    compute_total = time.perf_counter() - last
    last = time.perf_counter()
    summary = error_map.summary()
    save_map_outputs(error_map, summary, design, out, png=False)
    mark("save")
    # compute_error_map masks the grid again: count that in "mask", not in "compute".
    marks["compute"] = compute_total - marks["mask"]
    return {"phases": marks, "poses": summary["n_poses"]}


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=("numpy", "phases"))
    parser.add_argument("--robot", required=True)
    parser.add_argument("--step", type=float, required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    run = run_numpy if args.mode == "numpy" else run_phases
    result = run(args.robot, args.step, args.out)
    result["in_process"] = time.perf_counter() - STARTED
    print(json.dumps(result), flush=True)
    if args.mode == "phases":
        gc.freeze()  # as the parerr console script does before it exits (cli.main.run)
    return 0


if __name__ == "__main__":
    sys.exit(main())

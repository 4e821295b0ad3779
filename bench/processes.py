"""The end-to-end figures of ``bench/run.py``: ``parerr map`` against the plain-numpy reference
process with the phase breakdown (children in bench/e2e.py), and ``parerr pose`` start-up."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from figures import report, spread

HERE = Path(__file__).resolve().parent
STEP = 0.5e-3  # [m]
END_TO_END_TARGET = 8.0  # parerr map vs the plain-numpy reference process
POSE_WALL_TARGET = 0.7  # [s], parerr pose, one pose
MEMORY_TARGET_MB = 1024.0
MEMORY_POSES = 1_000_000
PHI = 0.0


def process_seconds(command: list[str]) -> tuple[float, str]:
    """Wall time of a child process [s] and its stdout."""
    started = time.perf_counter()
    output = subprocess.run(command, capture_output=True, text=True, check=True)
    return time.perf_counter() - started, output.stdout


def parerr_command() -> list[str]:
    """The ``parerr`` console script, as this interpreter runs it (installed or not)."""
    return [sys.executable, "-c", "from parerr_ros.cli import run; run()"]


def bench_end_to_end(name: str, runs: int, scratch: Path) -> None:
    """parerr map --method corners (0.5 mm) against the plain-numpy reference process, and
    the phase breakdown of the same work."""
    parerr, reference, phases = [], [], []
    cli = [*parerr_command(), "map", "--robot", name, "--phi-deg", "0", "--method", "corners"]
    e2e = [sys.executable, str(HERE / "e2e.py")]
    for run in range(runs):
        out = scratch / f"{name}-{run}"
        seconds, _ = process_seconds([*cli, "--step", str(STEP), "--out", str(out), "--json"])
        parerr.append(seconds)
        seconds, _ = process_seconds(
            [*e2e, "numpy", "--robot", name, "--step", str(STEP), "--out", str(out / "ref")]
        )
        reference.append(seconds)
        seconds, text = process_seconds(
            [*e2e, "phases", "--robot", name, "--step", str(STEP), "--out", str(out / "ph")]
        )
        child = json.loads(text.strip().splitlines()[-1])
        start_and_exit = seconds - child["in_process"]
        child["phases"] = {"interpreter start and exit": start_and_exit, **child["phases"]}
        child["wall"] = seconds
        phases.append(child)
    ratios = np.array(reference) / np.array(parerr)
    report(
        "e2e",
        f"{name}: parerr map --method corners --step {STEP * 1e3:g} mm "
        f"({phases[0]['poses']:,} poses): {spread(parerr, '.2f', ' s')} wall; plain-numpy "
        f"reference process {spread(reference, '.2f', ' s')}; ratio {spread(ratios, '.1f', 'x')}"
        f" (target >= {END_TO_END_TARGET:g}x)",
        float(np.median(ratios)) >= END_TO_END_TARGET,
    )
    keys = list(phases[0]["phases"])
    parts = ", ".join(f"{key} {np.median([p['phases'][key] for p in phases]):.2f}" for key in keys)
    report(
        "e2e",
        f"{name}: where the seconds go (median of {runs} instrumented runs, "
        f"{np.median([p['wall'] for p in phases]):.2f} s wall) [s]: {parts}",
    )


def bench_startup(runs: int) -> None:
    """parerr pose for one pose: wall time, and numba not imported."""
    pose = ["pose", "--robot", "paper-3prr", "--x", "0.05", "--y", "0.02", "--phi-deg", "10"]
    walls = [process_seconds([*parerr_command(), *pose])[0] for _ in range(runs)]
    _, text = process_seconds(
        [
            sys.executable,
            "-c",
            "import sys; from parerr_ros.cli import main; main(sys.argv[1:]); "
            "print('numba' in sys.modules, 'scipy.optimize' in sys.modules)",
            *pose,
        ]
    )
    numba_loaded, scipy_loaded = text.strip().splitlines()[-1].split()
    median = float(np.median(walls))
    report(
        "startup",
        f"parerr pose (one pose, paper-3prr): {spread(walls, '.2f', ' s')} wall over {runs} "
        f"runs (target median <= {POSE_WALL_TARGET:g} s); numba imported: {numba_loaded}, "
        f"scipy.optimize imported: {scipy_loaded}",
        median <= POSE_WALL_TARGET and numba_loaded == "False",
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
    from parerr_ros.accuracy import SinglePoseEvaluator, load_design
    from parerr_ros.accuracy.workspace import polygon_area
    from parerr_ros.maps import compute_error_map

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
        [sys.executable, str(HERE / "run.py"), "--memory-child"],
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

"""``parerr certify`` wall time for the two paper robots, as a ratio to one 0.5 mm corners map
process of the same robot measured in the same run (issue #20's targets):

- paper-3rpr, disk r = 0.245 m, phi 0 to 10 deg: gap <= 1 %, no flagged cell;
- paper-3prr, its triangle at phi = 0 (edges Type 1): gap <= 1 %, at most 1 % of the area
  flagged;
- each in at most 60x the map process.

Each certify run gets a budget of 60x the slowest map run measured before it (so a miss
costs bounded time); its answer (gaps, flagged fraction) is printed whatever it is. Exit 1
when a target is missed.

    python bench/certify_bench.py [--runs N]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

RATIO_TARGET = 60.0
GAP = 0.01
CASES = (
    ("paper-3rpr", ["--phi-range-deg", "0", "10"], 0.0),
    ("paper-3prr", ["--phi-deg", "0"], 0.01),
)


def parerr() -> list[str]:
    return [sys.executable, "-c", "from parerr_ros.cli import run; run()"]


def timed(command: list[str]) -> tuple[float, subprocess.CompletedProcess]:
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    return time.perf_counter() - started, done


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3, help="map runs per robot (default 3)")
    args = parser.parse_args()
    missed = False
    with tempfile.TemporaryDirectory() as scratch:
        for robot, phi, flagged_target in CASES:
            maps = []
            for run in range(args.runs):
                seconds, done = timed(
                    [
                        *parerr(),
                        "map",
                        "--robot",
                        robot,
                        "--phi-deg",
                        "0",
                        "--method",
                        "corners",
                        "--step",
                        "0.0005",
                        "--out",
                        f"{scratch}/{robot}-{run}",
                        "--json",
                    ]
                )
                if done.returncode:
                    print(done.stderr, file=sys.stderr)
                    return 2
                maps.append(seconds)
            budget = RATIO_TARGET * max(maps)
            seconds, done = timed(
                [
                    *parerr(),
                    "certify",
                    "--robot",
                    robot,
                    *phi,
                    "--gap",
                    str(GAP),
                    "--json",
                    "--max-seconds",
                    f"{budget:.1f}",
                ]
            )
            if done.returncode == 2:
                print(done.stderr, file=sys.stderr)
                return 2
            answer = json.loads(done.stdout)
            gaps = [answer[k]["relative_gap"] for k in ("position_error", "orientation_error")]
            flagged = answer["cells"]["flagged_area_fraction"]
            ratio = seconds / min(maps)
            gap_ok = all(g is not None and g <= GAP for g in gaps)
            flagged_ok = (
                flagged <= flagged_target if flagged_target else answer["cells"]["flagged"] == 0
            )
            met = gap_ok and flagged_ok and ratio <= RATIO_TARGET
            missed |= not met
            print(
                f"certify {robot} {' '.join(phi)}: {seconds:.1f} s = {ratio:.1f}x the 0.5 mm "
                f"corners map ({min(maps):.2f}-{max(maps):.2f} s, {args.runs} runs); gaps "
                f"position {gaps[0] if gaps[0] is None else f'{gaps[0]:.3%}'}, orientation "
                f"{gaps[1] if gaps[1] is None else f'{gaps[1]:.3%}'}; flagged "
                f"{answer['cells']['flagged']} cells, {flagged:.3%} of the area; "
                f"complete {answer['complete']}: {'met' if met else 'MISSED'} (targets: gap <= "
                f"{GAP:.0%}, flagged {'none' if not flagged_target else f'<= {flagged_target:.0%}'}"
                f", <= {RATIO_TARGET:.0f}x)"
            )
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())

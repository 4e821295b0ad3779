"""``parerr study SPEC.yaml --out DIR``: score and optimise designs over a required workspace."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..accuracy import units

DESCRIPTION = """\
Score candidate designs over a required workspace with the exact local maximum errors, on Dask
distributed, and pick the best feasible one. SPEC.yaml names the base design, the required
workspace (region [m], orientations [rad], grid step [m]), the parameters to vary (field paths
such as legs[*].link_length, or family parameters such as base_radius [m]), the objective,
the constraints and the search (grid, sobol, lhs or optimize); see config/studies/ and
docs/studies.md.

Per design: worst and 95th-percentile max position error [m], worst max orientation error
[rad], fraction of nodes OK, smallest Type 2 singularity measure [1], joint stroke [m or rad].
Feasible: every node OK and the stroke (plus ±eps) within joints.max_stroke, and the spec's
constraints.

Writes DIR/results.parquet (one row per design: parameters, metrics [SI], status, reason),
DIR/best.yaml (best feasible design; use with parerr map --robot DIR/best.yaml),
DIR/pareto.png and DIR/summary.json. A rerun with the same DIR skips designs already in the
table; Ctrl-C keeps every finished design. Exit status: 0 done (also when no design is
feasible), 2 bad spec or arguments, 1 study failure, 130 interrupted.
"""


def add_commands(commands) -> dict:
    """Add study to the ``parerr`` sub-parsers."""
    add_arguments(commands.add_parser("study", help="score and optimise designs (Dask)"))
    return {"study": lambda args, parser: run(args)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``study`` arguments to ``parser``."""
    parser.description = DESCRIPTION
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("spec", type=Path, metavar="SPEC.yaml", help="study spec (YAML)")
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="output folder (resumable)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="address of a running Dask scheduler (e.g. tcp://10.0.0.5:8786); "
        "default: a LocalCluster on this machine",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="LocalCluster worker processes, one thread each (default: one per core; "
        "ignored with --scheduler)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print summary.json (SI units) instead of text"
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into a DIR that holds best.yaml, pareto.png or summary.json but no "
        "results.parquet of a study (default: refuse; a DIR with this study's table resumes)",
    )


def run(args) -> int:
    """Run the ``study`` command; returns the exit status."""
    from ..studies import StudyError, load_study
    from ..studies.runner import Progress, dask_client
    from ..studies.study import import_in_background, run_study
    from ..studies.table import TableMismatchError

    try:
        spec = load_study(args.spec)
    except StudyError as error:
        print(f"parerr study: {error.source}: {error.one_line()}", file=sys.stderr)
        return 2
    for warning in spec.warnings:
        print(f"parerr study: warning: {spec.source}: {warning}", file=sys.stderr)
    if args.workers is not None and args.workers < 1:
        print(f"parerr study: --workers must be >= 1 (got {args.workers})", file=sys.stderr)
        return 2
    refusal = _out_refusal(args.out, args.force)
    if refusal:
        print(f"parerr study: --out: {refusal}", file=sys.stderr)
        return 2
    import_in_background()  # while the cluster starts
    try:
        with dask_client(args.scheduler, args.workers) as client:
            summary = run_study(spec, args.out, client, progress=Progress())
    except TableMismatchError as error:
        print(f"parerr study: --out: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("parerr study: interrupted; finished designs are in the table", file=sys.stderr)
        return 130
    except Exception as error:  # noqa: BLE001 - e.g. no scheduler at ADDRESS: one line, exit 1
        print(f"parerr study: failed: {type(error).__name__}: {error}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary, spec.warnings))
    return 130 if summary["interrupted"] else 0


#: What a study writes besides its table; rewritten from the table on every run.
DERIVED_FILES = ("best.yaml", "pareto.png", "summary.json")


def _out_refusal(out: Path, force: bool) -> str | None:
    """Why the study may not write into ``out`` (None: it may). A folder with a results table
    is a study to resume (the table's own check refuses another study's); derived files
    without a table are someone else's, replaced only with ``force``; a file is no folder."""
    if out.exists() and not out.is_dir():
        return f"{out} is not a folder"
    if not out.is_dir() or (out / "results.parquet").exists() or force:
        return None
    found = [str(out / name) for name in DERIVED_FILES if (out / name).exists()]
    if found:
        return (
            f"would overwrite {', '.join(found)} (no results.parquet there to resume): "
            "choose another folder or pass --force"
        )
    return None


def format_summary(summary: dict, warnings: tuple[str, ...] = ()) -> str:
    """Human text: counts, the best and the base design (µm, degrees); with no feasible
    design, the spec's ``warnings`` (implausible units) again, as the likely reason."""
    lines = [
        f"study {summary['study']}: {summary['n_designs']} designs "
        f"({summary['n_evaluated']} evaluated now, {summary['n_skipped']} resumed from the table), "
        f"{summary['n_feasible']} feasible, {summary['n_failed']} failed; "
        f"{summary['seconds']:.1f} s, {summary['designs_per_second']:.2f} designs/s"
    ]
    for key, title in (("base", "base design"), ("best", "best feasible")):
        entry = summary.get(key)
        if entry is None:
            lines.append(f"{title}: none")
            continue
        objectives = entry["objectives"]
        worst = objectives["worst_position_error"]
        orientation = objectives["worst_orientation_error"]
        stroke = objectives["stroke"]
        text = ", ".join(f"{k} = {v:.6g}" for k, v in entry["parameters"].items())
        lines.append(f"{title}: {text}")
        lines.append(
            "    worst max position error "
            + (f"{units.micrometres(worst):.3f} µm" if worst is not None else "n/a")
            + ", worst max orientation error "
            + (f"{units.degrees(orientation):.3g} deg" if orientation is not None else "n/a")
            + f", nodes OK {objectives['fraction_ok']:.4f}, stroke "
            + (f"{stroke:.4g}" if stroke is not None else "n/a")
            + (f"  [{entry['reason']}]" if entry["reason"] else "")
        )
    if summary["interrupted"]:
        lines.append("interrupted: the outputs cover the finished designs")
    if not summary["n_feasible"] and warnings:
        lines.append("no feasible design; the spec has implausible values (SI units: m, rad):")
        lines += [f"    {warning}" for warning in warnings]
    lines.append("wrote " + ", ".join(summary["files"].values()))
    return "\n".join(lines)

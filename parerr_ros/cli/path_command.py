"""``parerr check-path``: a whole motion checked offline, as the node's ``~/check_path`` does.

The waypoints (CSV columns x, y [m] and phi [rad] or phi_deg [degrees]) are densified by linear
interpolation so that consecutive samples are at most ``--max-step`` [m] apart in (x, y) and
``--max-step-orientation`` [rad] in phi (default: ``--max-step`` divided by the design's
largest platform lever, so that the rotation between two samples moves no attachment point
more than ``--max-step``); the local maximum errors are computed at every sample. Text output
in µm and degrees (labelled); ``--json`` prints SI units with the per-sample columns.

Exit status: 0 every sample OK and within the limits given; 1 a sample not OK (unreachable,
singular, ...) or above ``--limit-position`` / ``--limit-orientation``; 2 bad input.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..accuracy import Status
from ..accuracy.units import degrees_text, micrometres_text
from .arguments import add_robot_options


def add_commands(commands) -> dict:
    """Add ``check-path`` to the ``parerr`` sub-parsers."""
    check = commands.add_parser(
        "check-path",
        help="errors at every pose along a waypoint path (densified by linear interpolation)",
        description="Densify the waypoint path so that consecutive samples are at most "
        "--max-step [m] apart in (x, y) and --max-step-orientation [rad] in phi (waypoints "
        "kept), and compute the local maximum errors at every sample. Exit status 1 when a "
        "sample is not OK or above a limit given.",
    )
    add_robot_options(check)
    check.add_argument(
        "--poses",
        type=Path,
        metavar="CSV",
        required=True,
        help="waypoints: CSV with header columns x, y [m] and one of phi [rad] or phi_deg "
        "[degrees], in path order",
    )
    check.add_argument(
        "--max-step",
        type=float,
        required=True,
        metavar="STEP_M",
        help="largest (x, y) distance between consecutive samples [m]",
    )
    check.add_argument(
        "--max-step-orientation",
        type=float,
        metavar="RAD",
        help="largest phi change between consecutive samples [rad] (default: --max-step / "
        "the design's largest platform lever)",
    )
    check.add_argument(
        "--limit-position",
        type=float,
        default=0.0,
        metavar="M",
        help="exit 1 if a sample's position error is above this [m] (default 0: no limit)",
    )
    check.add_argument(
        "--limit-orientation",
        type=float,
        default=0.0,
        metavar="RAD",
        help="exit 1 if a sample's orientation error is above this [rad] (default 0: no limit)",
    )
    check.add_argument(
        "--json", action="store_true", help="print JSON (SI units) with per-sample columns"
    )
    return {"check-path": cmd_check_path}


def cmd_check_path(args, parser) -> int:
    from ..accuracy.trajectory import (
        PathError,
        analyse_path,
        densify_path,
        summarize_path,
        waypoints_from_columns,
    )
    from . import progress
    from .offline import read_poses_csv
    from .output import load_design_warned

    for name in ("max_step", "max_step_orientation"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0.0):
            option = "--" + name.replace("_", "-")
            parser.error(f"{option} must be a positive finite number (got {value})")
    for name in ("limit_position", "limit_orientation"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value >= 0.0):
            option = "--" + name.replace("_", "-")
            parser.error(f"{option} must be a finite number >= 0 (0 = no limit; got {value})")
    design = load_design_warned(args.robot)
    step_orientation = args.max_step_orientation
    if step_orientation is None:
        step_orientation = args.max_step / design.platform_lever
    poses = read_poses_csv(args.poses, parser)
    try:
        waypoints = waypoints_from_columns(poses[:, 0], poses[:, 1], poses[:, 2])
        path = densify_path(waypoints, args.max_step, step_orientation)
    except PathError as error:  # waypoint k is on line k + 2 of the CSV (after the header)
        parser.exit(2, f"parerr: {args.poses}: {error}\n")
    show = not args.json and progress.interactive()
    with progress.ProgressBar(f"{design.name} path", enabled=show) as bar:
        errors = analyse_path(design, path.samples, args.method, args.edge_points, progress=bar)
    summary = summarize_path(errors, args.limit_position, args.limit_orientation)
    record = path_record(design, path, errors, summary, args, step_orientation)
    if args.json:
        print(json.dumps(record, indent=2))
    else:
        print(path_text(record, path.samples))
    bad = summary.first_not_ok_sample >= 0 or summary.first_over_limit_sample >= 0
    return 1 if bad else 0


def _numbers(values) -> list:
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=float)]


def _number(value: float):
    return float(value) if math.isfinite(value) else None


def path_record(design, path, errors, summary, args, step_orientation) -> dict:
    """The check as a JSON-ready dict, SI units (NaN as null)."""
    status_names = [member.name.lower() for member in Status]
    return {
        "robot": design.name,
        "method": errors.method,
        "max_step_position": args.max_step,
        "max_step_orientation": step_orientation,
        "n_waypoints": len(path.waypoint_samples),
        "n_samples": len(path),
        "waypoint_samples": path.waypoint_samples.tolist(),
        "n_ok": summary.n_ok,
        "worst_position_error": _number(summary.worst_position_error),
        "worst_position_sample": summary.worst_position_sample,
        "worst_orientation_error": _number(summary.worst_orientation_error),
        "worst_orientation_sample": summary.worst_orientation_sample,
        "position_error_limit": args.limit_position,
        "orientation_error_limit": args.limit_orientation,
        "first_over_limit_sample": summary.first_over_limit_sample,
        "first_not_ok_sample": summary.first_not_ok_sample,
        "samples": {
            "x": _numbers(path.samples[:, 0]),
            "y": _numbers(path.samples[:, 1]),
            "phi": _numbers(path.samples[:, 2]),
            "max_position_error": _numbers(errors.max_position_error),
            "max_orientation_error": _numbers(errors.max_orientation_error),
            "status": [status_names[code] for code in errors.status.tolist()],
        },
        "details": {str(index): text for index, text in sorted(errors.details.items())},
    }


def _where(samples: np.ndarray, index: int) -> str:
    x, y, phi = samples[index]
    return f"sample {index} (x = {x:.6g} m, y = {y:.6g} m, phi = {degrees_text(phi, '.4g')})"


def path_text(record: dict, samples: np.ndarray) -> str:
    """The check for humans: errors in µm and degrees, labelled."""
    lines = [
        f"{record['robot']}, method {record['method']}: {record['n_samples']} samples between "
        f"{record['n_waypoints']} waypoints (steps at most "
        f"{micrometres_text(record['max_step_position'])} and "
        f"{degrees_text(record['max_step_orientation'], '.4g')})",
        f"samples OK: {record['n_ok']} of {record['n_samples']}",
    ]
    if record["worst_position_sample"] >= 0:
        lines.append(
            f"worst position error: {micrometres_text(record['worst_position_error'])} at "
            + _where(samples, record["worst_position_sample"])
        )
        lines.append(
            f"worst orientation error: {degrees_text(record['worst_orientation_error'], '.4g')} "
            "at " + _where(samples, record["worst_orientation_sample"])
        )
    first_bad = record["first_not_ok_sample"]
    if first_bad >= 0:
        lines.append(
            f"first sample not OK: {_where(samples, first_bad)}: "
            f"{record['details'].get(str(first_bad), '')}"
        )
    position_limit, orientation_limit = (
        record["position_error_limit"],
        record["orientation_error_limit"],
    )
    if position_limit or orientation_limit:
        limits = ", ".join(
            text
            for text in (
                position_limit and f"position {micrometres_text(position_limit)}",
                orientation_limit and f"orientation {degrees_text(orientation_limit, '.4g')}",
            )
            if text
        )
        first_over = record["first_over_limit_sample"]
        over = _where(samples, first_over) if first_over >= 0 else "none"
        lines.append(f"limits: {limits}; first sample over them: {over}")
    return "\n".join(lines)

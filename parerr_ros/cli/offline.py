"""Offline ``parerr`` commands (no ROS needed): robots, pose, map, compare."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from ..accuracy import Status, builtin_robots, load_design, local_max_errors
from ..maps import compute_error_map
from .arguments import (
    DEFAULT_MAP_STEP,
    add_force_option,
    add_phi_options,
    add_robot_options,
    phi_of,
)
from .output import (
    check_new_outputs,
    format_map_summary,
    format_pose_text,
    joint_text,
    load_design_warned,
    map_output_paths,
    new_outputs,
    print_summary,
    save_map_outputs,
)


def add_commands(commands) -> dict:
    """Add robots, pose, map and compare to the ``parerr`` sub-parsers."""
    commands.add_parser("robots", help="list the built-in robot designs")

    pose = commands.add_parser("pose", help="errors at one pose, or at many poses from a CSV file")
    add_robot_options(pose)
    pose.add_argument("--x", type=float, help="platform centre x [m]")
    pose.add_argument("--y", type=float, help="platform centre y [m]")
    add_phi_options(pose, required=False)
    pose.add_argument(
        "--poses",
        type=Path,
        metavar="CSV",
        help="CSV file with header columns x, y [m] and one of phi [rad] or phi_deg [degrees]; "
        "writes one JSON object per line",
    )
    pose.add_argument("--json", action="store_true", help="print JSON (SI units) instead of text")

    error_map = commands.add_parser("map", help="error map over the workspace at one orientation")
    add_robot_options(error_map)
    add_phi_options(error_map, required=True)
    error_map.add_argument(
        "--step",
        type=float,
        default=DEFAULT_MAP_STEP,
        help=f"grid step [m] (default {DEFAULT_MAP_STEP})",
    )
    error_map.add_argument(
        "--out", type=Path, required=True, help="output folder (errors.npz, summary.json)"
    )
    error_map.add_argument(
        "--json", action="store_true", help="print the summary as JSON (SI units)"
    )
    error_map.add_argument(
        "--png",
        action="store_true",
        help="also draw OUT/map.png: contour maps of both errors with the workspace boundary "
        "and singular loci",
    )
    add_force_option(error_map)

    compare = commands.add_parser(
        "compare",
        help="first-order estimate (eq. 1) and dexterity next to the exact maxima",
        description="Map the first-order error estimate (max over the box of |J dq|), the "
        "condition number / dexterity of the homogenised Jacobian and the exact local maxima "
        "at one orientation, and summarise where the classic indices mislead.",
    )
    add_robot_options(compare)
    add_phi_options(compare, required=True)
    compare.add_argument(
        "--step",
        type=float,
        default=DEFAULT_MAP_STEP,
        help=f"grid step [m] (default {DEFAULT_MAP_STEP})",
    )
    compare.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder for compare.png, compare.json and compare.npz (grids, SI units)",
    )
    compare.add_argument(
        "--json", action="store_true", help="print the comparison as JSON (SI units)"
    )
    add_force_option(compare)

    return {"robots": cmd_robots, "pose": cmd_pose, "map": cmd_map, "compare": cmd_compare}


def cmd_robots(args, parser) -> int:
    for name, path in sorted(builtin_robots().items()):
        design = load_design(path)
        units = "/".join(sorted(set(design.joint_units)))
        print(
            f"{name:14s} {design.kind_label:6s} "
            f"eps={joint_text(design.eps[0], design.joint_units[0])}  "
            f"workspace: {design.workspace.describe()}  ({path})"
        )
        if design.description:
            print(f"{'':14s} {design.description} [joint units: {units}]")
    return 0


def cmd_pose(args, parser) -> int:
    design = load_design_warned(args.robot)
    if args.poses is not None:
        poses = read_poses_csv(args.poses, parser)
        result = local_max_errors(design, poses, args.method, args.edge_points)
        for index in range(len(result)):
            print(json.dumps(result.record(index)))
        return 0
    phi = phi_of(args)
    if args.x is None or args.y is None or phi is None:
        parser.error("pose needs --x, --y and --phi-deg (or --phi), or --poses CSV")
    result = local_max_errors(
        design, np.array([[args.x, args.y, phi]]), args.method, args.edge_points
    )
    if args.json:
        print(json.dumps(result.record(0), indent=2))
    else:
        print(format_pose_text(design, result, 0))
    if result.status[0] == Status.UNREACHABLE:
        print(f"parerr: {reach_hint(design, args.x, args.y)}", file=sys.stderr)
    return 0 if result.status[0] == Status.OK else 1


def reach_hint(design, x: float, y: float) -> str:
    """Where the design works, for a pose it cannot reach: its workspace's extent [m]."""
    lower, upper = design.workspace.bounds()
    inside = bool(design.workspace.contains(np.array([[x, y]]))[0])
    where = "inside the design's workspace" if inside else "outside the design's workspace"
    return (
        f"the pose (x = {x:.6g} m, y = {y:.6g} m) is outside the region {design.name} can "
        f"reach ({where}: {design.workspace.describe()}, x from {lower[0]:.4g} to "
        f"{upper[0]:.4g} m, y from {lower[1]:.4g} to {upper[1]:.4g} m; positions are in metres)"
    )


def cmd_map(args, parser) -> int:
    design, phi = _map_arguments(args, parser)
    check_new_outputs(map_output_paths(args.out, args.png), args.force)  # before the work
    error_map = _compute_map(args, design, phi)
    summary = error_map.summary()
    written = save_map_outputs(error_map, summary, design, args.out, args.png, args.force)
    print_summary(summary, args.json, format_map_summary(summary), written)
    return 0


def _map_arguments(args, parser):
    """The design and phi [rad] of a map command, with its --step checked."""
    if not (math.isfinite(args.step) and args.step > 0):
        parser.error(f"--step must be a positive number of metres (got {args.step})")
    return load_design_warned(args.robot), phi_of(args)


def cmd_compare(args, parser) -> int:
    from ..maps import compare_summary, format_comparison, index_map

    design, phi = _map_arguments(args, parser)
    written = []
    if args.out is not None:
        written = [args.out / name for name in ("compare.png", "compare.json", "compare.npz")]
        check_new_outputs(written, args.force)  # before the work
    error_map = _compute_map(args, design, phi)
    indices = index_map(error_map, design)
    summary = compare_summary(indices)
    summary["method"] = error_map.method
    if args.out is not None:
        from ..plots import save_compare_png

        with new_outputs(written, args.force) as (png, summary_json, grids):
            summary_json.write_text(json.dumps(summary, indent=2) + "\n")
            indices.save(grids)
            save_compare_png(indices, design, png)
    print_summary(summary, args.json, format_comparison(summary), written)
    return 0


def _compute_map(args, design, phi):
    """compute_error_map with a progress bar on stderr when the terminal is interactive.

    Quiet under ``--json`` or when stdout/stderr is not a terminal. For a bar that moves, the
    map is computed in chunks of about 1 % of the poses; each pose's result does not depend on
    the chunking.
    """
    from ..accuracy.workspace import grid_points
    from ..maps import CHUNK_POSES
    from . import progress

    if args.json or not progress.interactive():
        return compute_error_map(design, phi, args.step, args.method, args.edge_points)
    _, _, inside = grid_points(design.workspace, args.step)
    chunk = int(min(CHUNK_POSES, max(500, int(inside.sum()) // 100)))
    label = f"{design.name} phi={math.degrees(phi):.4g} deg"
    with progress.ProgressBar(label, enabled=True) as bar:
        return compute_error_map(
            design, phi, args.step, args.method, args.edge_points, progress=bar, chunk_poses=chunk
        )


def read_poses_csv(path: Path, parser) -> np.ndarray:
    """Poses (N, 3) [m, m, rad] from a CSV with columns x [m], y [m] and exactly one of
    phi [rad] or phi_deg [degrees]."""
    try:
        with path.open(newline="") as handle:
            reader = csv.DictReader(handle)
            columns = set(reader.fieldnames or [])
            angles = sorted({"phi", "phi_deg"} & columns)
            missing = {"x", "y"} - columns
            if missing or len(angles) != 1:
                need = "need x, y and one of phi [rad] or phi_deg [degrees]"
                found = ", ".join(reader.fieldnames or []) or "none"
                what = (
                    f"missing column(s) {', '.join(sorted(missing))}"
                    if missing
                    else "both phi and phi_deg given"
                    if angles
                    else "no orientation column"
                )
                parser.error(f"{path}: {what} ({need}; columns found: {found})")
            keys = ("x", "y", angles[0])
            rows = []
            for line, row in enumerate(reader, start=2):
                rows.append([_csv_float(row[key], path, line, key, parser) for key in keys])
    except OSError as error:
        parser.error(f"cannot read {path}: {error}")
    poses = np.array(rows, dtype=float).reshape(-1, 3)
    if angles[0] == "phi_deg":
        poses[:, 2] = np.radians(poses[:, 2])
    return poses


def _csv_float(text: str, path: Path, line: int, column: str, parser) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        # A non-number is kept as NaN so the pose gets status "invalid" instead of aborting.
        print(f"parerr: {path}:{line}: column {column}: {text!r} is not a number", file=sys.stderr)
        return math.nan

"""The ``parerr`` command line: offline analysis, and tools around the ROS 2 node.

Offline commands (no ROS needed): ``robots``, ``pose``, ``map``, ``compare``. Commands that talk
to a running node or read its logs (``call-map``, ``replay``, ``log-info``) import ROS or MCAP
lazily.

Interfaces are SI (m, rad); human-readable output shows µm and degrees, labelled.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from .accuracy import METHODS, DesignError, Status, builtin_robots, load_design, local_max_errors
from .accuracy.errormap import compute_error_map

DEFAULT_MAP_STEP = 0.005  # m


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="parerr",
        description="Exact local maximum position/orientation errors of 3-DOF planar parallel "
        "robots under bounded active-joint errors (Briot & Bonev). SI units on every interface "
        "(m, rad); human output in µm and degrees.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    commands.add_parser("robots", help="list the built-in robot designs")

    pose = commands.add_parser("pose", help="errors at one pose, or at many poses from a CSV file")
    _add_robot_options(pose)
    pose.add_argument("--x", type=float, help="platform centre x [m]")
    pose.add_argument("--y", type=float, help="platform centre y [m]")
    _add_phi_options(pose, required=False)
    pose.add_argument(
        "--poses",
        type=Path,
        metavar="CSV",
        help="CSV file with header columns x,y,phi_deg (x, y in m, phi in degrees); "
        "writes one JSON object per line",
    )
    pose.add_argument("--json", action="store_true", help="print JSON (SI units) instead of text")

    error_map = commands.add_parser("map", help="error map over the workspace at one orientation")
    _add_robot_options(error_map)
    _add_phi_options(error_map, required=True)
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

    compare = commands.add_parser(
        "compare",
        help="first-order estimate (eq. 1) and dexterity next to the exact maxima",
        description="Map the first-order error estimate (max over the box of |J dq|), the "
        "condition number / dexterity of the homogenised Jacobian and the exact local maxima "
        "at one orientation, and summarise where the classic indices mislead.",
    )
    _add_robot_options(compare)
    _add_phi_options(compare, required=True)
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

    from .ros_cli import add_ros_commands  # call-map, replay, log-info (ROS/MCAP, lazily)

    add_ros_commands(commands, register_command)

    from .studies import command as study_command  # design studies (Dask, lazily at run time)

    study_command.add_arguments(commands.add_parser("study", help="score/optimise designs"))
    register_command("study", lambda args, parser: study_command.run(args))
    return parser


def _add_robot_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--robot",
        default="paper-3prr",
        help="built-in design name or YAML file (default paper-3prr)",
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default=None,
        help="error method (default: the design's, normally auto)",
    )
    parser.add_argument(
        "--edge-points",
        type=int,
        default=None,
        help="points per box edge incl. corners (default 21)",
    )


def _add_phi_options(parser: argparse.ArgumentParser, required: bool) -> None:
    group = parser.add_mutually_exclusive_group(required=required)
    group.add_argument("--phi-deg", type=float, help="platform orientation [degrees]")
    group.add_argument("--phi", type=float, help="platform orientation [rad]")


def _phi_of(args) -> float | None:
    if args.phi is not None:
        return args.phi
    return math.radians(args.phi_deg) if args.phi_deg is not None else None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args, parser)
    except DesignError as error:
        print(f"parerr: {error}", file=sys.stderr)
        return 2
    except ValueError as error:  # the core's refusals of bad arguments, e.g. a huge grid
        print(f"parerr: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


# ---------------------------------------------------------------------------- commands


def cmd_robots(args, parser) -> int:
    for name, path in sorted(builtin_robots().items()):
        design = load_design(path)
        units = "/".join(sorted(set(design.joint_units)))
        print(
            f"{name:14s} {design.kind_label:6s} "
            f"eps={_joint_text(design.eps[0], design.joint_units[0])}  "
            f"workspace: {design.workspace.describe()}  ({path})"
        )
        if design.description:
            print(f"{'':14s} {design.description} [joint units: {units}]")
    return 0


def cmd_pose(args, parser) -> int:
    design = load_design(args.robot)
    if args.poses is not None:
        poses = _read_poses_csv(args.poses, parser)
        result = local_max_errors(design, poses, args.method, args.edge_points)
        for index in range(len(result)):
            print(json.dumps(result.record(index)))
        return 0
    phi = _phi_of(args)
    if args.x is None or args.y is None or phi is None:
        parser.error("pose needs --x, --y and --phi-deg (or --phi), or --poses CSV")
    result = local_max_errors(
        design, np.array([[args.x, args.y, phi]]), args.method, args.edge_points
    )
    if args.json:
        print(json.dumps(result.record(0), indent=2))
    else:
        print(format_pose_text(design, result, 0))
    return 0 if result.status[0] == Status.OK else 1


def cmd_map(args, parser) -> int:
    design, phi = _map_arguments(args, parser)
    error_map = _compute_map(args, design, phi)
    summary = error_map.summary()
    written = save_map_outputs(error_map, summary, design, args.out, args.png)
    print_summary(summary, args.json, format_map_summary(summary), written)
    return 0


def _map_arguments(args, parser):
    """The design and phi [rad] of a map command, with its --step checked."""
    if not (math.isfinite(args.step) and args.step > 0):
        parser.error(f"--step must be a positive number of metres (got {args.step})")
    return load_design(args.robot), _phi_of(args)


def print_summary(summary: dict, as_json: bool, text: str, written: list[Path]) -> None:
    """The summary as JSON (SI units) or as human text, then which files were written."""
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    print(text)
    if written:
        print("wrote " + ", ".join(str(path) for path in written))


def save_map_outputs(error_map, summary: dict, design, out: Path, png: bool) -> list[Path]:
    """Write ``errors.npz``, ``summary.json`` and, with ``png``, ``map.png`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    error_map.save(out / "errors.npz")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    written = [out / "errors.npz", out / "summary.json"]
    if png:
        from .plotting import save_map_png  # matplotlib only when a picture is wanted

        save_map_png(error_map, design, out / "map.png")
        written.append(out / "map.png")
    return written


def cmd_compare(args, parser) -> int:
    from .accuracy.indices import compare_summary, format_comparison, index_map

    design, phi = _map_arguments(args, parser)
    error_map = _compute_map(args, design, phi)
    indices = index_map(error_map, design)
    summary = compare_summary(indices)
    summary["method"] = error_map.method
    written = []
    if args.out is not None:
        from .plotting import save_compare_png

        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "compare.json").write_text(json.dumps(summary, indent=2) + "\n")
        indices.save(args.out / "compare.npz")
        save_compare_png(indices, design, args.out / "compare.png")
        written = [args.out / name for name in ("compare.png", "compare.json", "compare.npz")]
    print_summary(summary, args.json, format_comparison(summary), written)
    return 0


def _compute_map(args, design, phi):
    """compute_error_map with a progress bar on stderr when the terminal is interactive.

    Quiet under ``--json`` or when stdout/stderr is not a terminal. For a bar that moves, the
    map is computed in chunks of about 1 % of the poses instead of errormap.CHUNK_POSES; each
    pose's result does not depend on the chunking.
    """
    from . import progress
    from .accuracy import errormap

    if args.json or not progress.interactive():
        return compute_error_map(design, phi, args.step, args.method, args.edge_points)
    _, _, inside = errormap.grid_points(design.workspace, args.step)
    total = int(inside.sum())
    default_chunk = errormap.CHUNK_POSES
    errormap.CHUNK_POSES = int(min(default_chunk, max(500, total // 100)))
    label = f"{design.name} phi={math.degrees(phi):.4g} deg"
    try:
        with progress.ProgressBar(label, enabled=True) as bar:
            return compute_error_map(
                design, phi, args.step, args.method, args.edge_points, progress=bar
            )
    finally:
        errormap.CHUNK_POSES = default_chunk


# ---------------------------------------------------------------------------- helpers


def _read_poses_csv(path: Path, parser) -> np.ndarray:
    """Poses (N, 3) from a CSV with columns x [m], y [m], phi_deg [degrees]."""
    try:
        with path.open(newline="") as handle:
            reader = csv.DictReader(handle)
            missing = {"x", "y", "phi_deg"} - set(reader.fieldnames or [])
            if missing:
                parser.error(
                    f"{path}: missing column(s) {', '.join(sorted(missing))} (need x,y,phi_deg)"
                )
            rows = []
            for line, row in enumerate(reader, start=2):
                rows.append(
                    [_csv_float(row[key], path, line, key, parser) for key in ("x", "y", "phi_deg")]
                )
    except OSError as error:
        parser.error(f"cannot read {path}: {error}")
    poses = np.array(rows, dtype=float).reshape(-1, 3)
    poses[:, 2] = np.radians(poses[:, 2])
    return poses


def _csv_float(text: str, path: Path, line: int, column: str, parser) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        # A non-number is kept as NaN so the pose gets status "invalid" instead of aborting.
        print(f"parerr: {path}:{line}: column {column}: {text!r} is not a number", file=sys.stderr)
        return math.nan


def _joint_text(value: float, unit: str) -> str:
    if not np.isfinite(value):
        return "nan"
    if unit == "m":
        return f"{value * 1e6:.3f} µm"
    return f"{value:.3e} rad"


def format_pose_text(design, result, index: int) -> str:
    """Human-readable report of one pose (µm, degrees)."""
    record = result.record(index)
    x, y, phi = result.poses[index]
    lines = [
        f"{design.name}: pose x = {x:.6g} m, y = {y:.6g} m, phi = {math.degrees(phi):.6g} deg",
        f"  status: {record['status']}"
        + (f" ({record['status_detail']})" if record["status_detail"] else ""),
    ]
    if result.status[index] == Status.OK:
        units = design.joint_units
        joints = ", ".join(
            f"{v:.9g} {u}" for v, u in zip(result.nominal_joints[index], units, strict=True)
        )
        pos_dq = ", ".join(
            _joint_text(v, u)
            for v, u in zip(result.position_worst_joint_errors[index], units, strict=True)
        )
        ori_dq = ", ".join(
            _joint_text(v, u)
            for v, u in zip(result.orientation_worst_joint_errors[index], units, strict=True)
        )
        lines += [
            f"  method: {record['method']}",
            f"  nominal joints: {joints}",
            f"  max position error:    {result.max_position_error[index] * 1e6:.4f} µm  "
            f"at dq = ({pos_dq})",
            f"  max orientation error: {math.degrees(result.max_orientation_error[index]):.6f} deg "
            f"({result.max_orientation_error[index]:.4e} rad)  at dq = ({ori_dq})",
        ]
    return "\n".join(lines)


def format_map_summary(summary: dict) -> str:
    """Human-readable map summary (µm, degrees)."""
    counts = ", ".join(f"{name} {count}" for name, count in summary["counts"].items() if count)
    pos, ori = summary["position_error"], summary["orientation_error"]
    lines = [
        f"{summary['robot']} at phi = {math.degrees(summary['phi']):.4g} deg, "
        f"method {summary['method']}, "
        f"step {summary['resolution'] * 1e3:.4g} mm: {summary['n_poses']} poses ({counts}) "
        f"in {summary['seconds']:.2f} s",
    ]
    if pos["min"] is not None:
        lines.append(
            f"  max position error [µm]:     min {pos['min'] * 1e6:.3f}  "
            f"max {pos['max'] * 1e6:.3f}  "
            f"mean {pos['mean'] * 1e6:.3f}"
        )
        lines.append(
            f"  max orientation error [deg]: min {math.degrees(ori['min']):.6f}  "
            f"max {math.degrees(ori['max']):.6f}  "
            f"mean {math.degrees(ori['mean']):.6f}"
        )
    edges = summary["edges_used"]
    if edges["position"] or edges["orientation"]:
        lines.append(
            f"  edges evaluated for position at {edges['position']} poses, "
            f"for orientation at {edges['orientation']} poses"
        )
    return "\n".join(lines)


COMMANDS = {"robots": cmd_robots, "pose": cmd_pose, "map": cmd_map, "compare": cmd_compare}


def register_command(name: str, function) -> None:
    """Used by :mod:`.ros_cli` to add the commands that need ROS or MCAP."""
    COMMANDS[name] = function


if __name__ == "__main__":
    sys.exit(main())

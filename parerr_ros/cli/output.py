"""Printing and saving shared by the ``parerr`` commands (human text in µm and degrees)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

from ..accuracy import Status, units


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
        from ..plots import save_map_png  # matplotlib only when a picture is wanted

        save_map_png(error_map, design, out / "map.png")
        written.append(out / "map.png")
    return written


def joint_text(value: float, unit: str) -> str:
    """A joint value or error in its unit: µm for prismatic joints, rad for revolute ones."""
    return units.joint_text(value, unit, metre_spec=".3f", radian_spec=".3e")


def format_pose_text(design, result, index: int) -> str:
    """Human-readable report of one pose (µm, degrees)."""
    record = result.record(index)
    x, y, phi = result.poses[index]
    lines = [
        f"{design.name}: pose x = {x:.6g} m, y = {y:.6g} m, phi = {units.degrees(phi):.6g} deg",
        f"  status: {record['status']}"
        + (f" ({record['status_detail']})" if record["status_detail"] else ""),
    ]
    if result.status[index] == Status.OK:
        joint_units = design.joint_units
        max_position = result.max_position_error[index]
        max_orientation = result.max_orientation_error[index]
        joints = ", ".join(
            f"{v:.9g} {u}" for v, u in zip(result.nominal_joints[index], joint_units, strict=True)
        )
        pos_dq = ", ".join(
            joint_text(v, u)
            for v, u in zip(result.position_worst_joint_errors[index], joint_units, strict=True)
        )
        ori_dq = ", ".join(
            joint_text(v, u)
            for v, u in zip(result.orientation_worst_joint_errors[index], joint_units, strict=True)
        )
        lines += [
            f"  method: {record['method']}",
            f"  nominal joints: {joints}",
            f"  max position error:    {units.micrometres(max_position):.4f} µm  "
            f"at dq = ({pos_dq})",
            f"  max orientation error: {units.degrees(max_orientation):.6f} deg "
            f"({max_orientation:.4e} rad)  at dq = ({ori_dq})",
        ]
    return "\n".join(lines)


def format_map_summary(summary: dict) -> str:
    """Human-readable map summary (µm, degrees)."""
    counts = ", ".join(f"{name} {count}" for name, count in summary["counts"].items() if count)
    pos, ori = summary["position_error"], summary["orientation_error"]
    lines = [
        f"{summary['robot']} at phi = {units.degrees(summary['phi']):.4g} deg, "
        f"method {summary['method']}, "
        f"step {summary['resolution'] * 1e3:.4g} mm: {summary['n_poses']} poses ({counts}) "
        f"in {summary['seconds']:.2f} s",
    ]
    if pos["min"] is not None:
        lines.append(
            f"  max position error [µm]:     min {units.micrometres(pos['min']):.3f}  "
            f"max {units.micrometres(pos['max']):.3f}  "
            f"mean {units.micrometres(pos['mean']):.3f}"
        )
        lines.append(
            f"  max orientation error [deg]: min {units.degrees(ori['min']):.6f}  "
            f"max {units.degrees(ori['max']):.6f}  "
            f"mean {units.degrees(ori['mean']):.6f}"
        )
    edges = summary["edges_used"]
    if edges["position"] or edges["orientation"]:
        lines.append(
            f"  edges evaluated for position at {edges['position']} poses, "
            f"for orientation at {edges['orientation']} poses"
        )
    return "\n".join(lines)


class OutputExistsError(ValueError):
    """A command would overwrite a user's file; raised before anything is computed or written."""


def check_new_outputs(paths, force: bool) -> None:
    """Refuse (``OutputExistsError``, naming the files) when any of ``paths`` exists and
    ``force`` is not set; called before the work, so a refusal costs the user nothing."""
    existing = [str(path) for path in paths if Path(path).exists()]
    if existing and not force:
        raise OutputExistsError(
            f"would overwrite {', '.join(existing)}: choose another path or pass --force"
        )


@contextlib.contextmanager
def new_output(path: Path, force: bool = False):
    """Write a file completely or not at all: yields a temporary path beside ``path``; on
    success it is moved into place (refused if ``path`` appeared meanwhile and ``force`` is
    not set), on any failure it is removed, so no partial output is left behind."""
    path = Path(path)
    check_new_outputs([path], force)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(handle)
    temporary = Path(temporary)
    try:
        yield temporary
        if force:
            os.replace(temporary, path)
        else:
            try:
                os.link(temporary, path)  # atomic, and fails if the name exists
            except FileExistsError:
                raise OutputExistsError(f"would overwrite {path}: pass --force") from None
    finally:
        temporary.unlink(missing_ok=True)

"""Printing and saving shared by the ``parerr`` commands (human text in µm and degrees)."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import warnings
from pathlib import Path

from ..accuracy import Status, units


def load_design_warned(name_or_path):
    """:func:`~parerr_ros.accuracy.load_design`, with each implausible value it warns about
    (:class:`~parerr_ros.accuracy.DesignWarning`) printed on stderr as one line."""
    from ..accuracy import DesignWarning, load_design

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DesignWarning)
        design = load_design(name_or_path)
    for warning in caught:
        if isinstance(warning.message, DesignWarning):
            print(f"parerr: warning: {warning.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(
                warning.message, warning.category, warning.filename, warning.lineno
            )
    return design


def print_summary(summary: dict, as_json: bool, text: str, written: list[Path]) -> None:
    """The summary as JSON (SI units) or as human text, then which files were written."""
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    print(text)
    if written:
        print("wrote " + ", ".join(str(path) for path in written))


#: Files a map command writes into its --out folder (map.png only with --png).
MAP_FILES = ("errors.npz", "summary.json")


def map_output_paths(out: Path, png: bool) -> list[Path]:
    """The files :func:`save_map_outputs` writes into ``out``, to check before computing."""
    return [out / name for name in (*MAP_FILES, *(("map.png",) if png else ()))]


def save_map_outputs(
    error_map, summary: dict, design, out: Path, png: bool, force: bool = False
) -> list[Path]:
    """Write ``errors.npz``, ``summary.json`` and, with ``png``, ``map.png`` into ``out``: all
    of them or none (:func:`new_outputs`); an existing file only with ``force``."""
    paths = map_output_paths(out, png)
    with new_outputs(paths, force) as temporary:
        error_map.save(temporary[0])
        temporary[1].write_text(json.dumps(summary, indent=2) + "\n")
        if png:
            from ..plots import save_map_png  # matplotlib only when a picture is wanted

            save_map_png(error_map, design, temporary[2])
    return paths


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


class OutputWriteError(ValueError):
    """An output cannot be written (a folder that is a file, no permission, disk full): one
    line naming the path and the reason; nothing partial is left behind."""


def check_new_outputs(paths, force: bool) -> None:
    """Refuse when any of ``paths`` exists and ``force`` is not set (``OutputExistsError``,
    naming the files), or when a path cannot be a file (``OutputWriteError``: an existing
    folder in its place, or a parent that is a file). Called before the work, so a refusal
    costs the user nothing."""
    existing = [str(path) for path in paths if Path(path).exists()]
    for path in map(Path, paths):
        if path.is_dir():
            raise OutputWriteError(f"cannot write {path}: it is a folder")
        parent = path.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise OutputWriteError(f"cannot write {path}: {parent} is not a folder")
    if existing and not force:
        raise OutputExistsError(
            f"would overwrite {', '.join(existing)}: choose another path or pass --force"
        )


@contextlib.contextmanager
def new_output(path: Path, force: bool = False):
    """Write a file completely or not at all: yields a temporary path beside ``path`` (with
    the same extension, for writers that go by it); on success it is moved into place
    (refused if ``path`` appeared meanwhile and ``force`` is not set), on any failure it is
    removed, so no partial output is left behind."""
    with new_outputs([path], force) as temporary:
        yield temporary[0]


@contextlib.contextmanager
def new_outputs(paths, force: bool = False):
    """:func:`new_output` for several files that belong together: yields their temporary
    paths (in order); all are moved into place only when the block succeeds, none otherwise.

    Raises:
        OutputExistsError: a path exists (checked first, again when moving) and not ``force``.
        OutputWriteError: a folder cannot be created or a file cannot be written (the
            ``OSError``'s reason, one line).
    """
    paths = [Path(path) for path in paths]
    check_new_outputs(paths, force)
    temporary: list[Path] = []
    placed: list[Path] = []
    try:
        for path in paths:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                handle, name = tempfile.mkstemp(
                    prefix=f".{path.name}.", suffix=f".part{path.suffix}", dir=path.parent
                )
            except OSError as error:
                raise OutputWriteError(f"cannot write {path}: {error.strerror or error}") from None
            os.close(handle)
            temporary.append(Path(name))
        try:
            yield temporary
        except OSError as error:
            real = {str(t): p for t, p in zip(temporary, paths, strict=True)}
            where = real.get(str(error.filename), error.filename or paths[0])
            raise OutputWriteError(f"cannot write {where}: {error.strerror or error}") from None
        for source, path in zip(temporary, paths, strict=True):
            if force:
                os.replace(source, path)
            else:
                try:
                    os.link(source, path)  # atomic, and fails if the name exists
                except FileExistsError:
                    for done in placed:  # all or nothing
                        done.unlink(missing_ok=True)
                    raise OutputExistsError(f"would overwrite {path}: pass --force") from None
            placed.append(path)
    finally:
        for source in temporary:
            source.unlink(missing_ok=True)

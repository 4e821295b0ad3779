"""Robot designs: the validated description of a 3-DOF planar parallel robot.

A design is read from a mapping (normally parsed from YAML, see ``config/robots/``) and checked
field by field; every problem is collected and reported together with its field path, so a
user fixes a config in one pass. All values are SI: m for lengths, rad for angles.

YAML layout::

    name: paper-3rpr
    description: free text
    eps: 2.0e-4                 # joint-error bound, scalar or one per leg [rad or m]
    legs:                       # exactly three
      - type: RPR               # joint sequence base -> platform: RPR, PRR or RRR
        actuated: 0             # index of the actuated joint in that sequence
        base: [x, y]            # A_i, base joint [m]
        platform: [x, y]        # C_i in the platform frame [m]
        mode: 1                 # working mode, +1 or -1
        joint_limits: [lo, hi]  # optional, actuated joint range [rad or m]
        guide: [ux, uy]         # PRR: guide direction (normalised on load)
        link_length: 0.4        # PRR: passive link B_i C_i [m]
        proximal_length: 0.3    # RRR: actuated link [m]
        distal_length: 0.3      # RRR: passive link [m]
    workspace:                  # region of the platform centre
      type: disk                # disk | polygon | rectangle
      center: [0, 0]            # disk [m]
      radius: 0.245             # disk [m]
      vertices: [[x, y], ...]   # polygon [m]
      lower: [x, y]             # rectangle [m]
      upper: [x, y]             # rectangle [m]
    orientations: [0.0, 0.1745] # orientations of interest [rad]
    analysis:                   # optional, defaults shown
      method: auto              # corners | edges | auto | exhaustive
      edge_points: 21           # points per box edge, corners included
      direction_threshold: 0.017453292519943295  # rad: paper's 1 degree
      type2_threshold: 1.0e-3   # smallest normalised |det A| that is not singular [1]
      type1_threshold: 1.0e-3   # smallest normalised |df/dq| that is not singular [1]
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._design_parser import (
    parse_analysis,
    parse_eps,
    parse_legs,
    parse_orientations,
    parse_workspace,
    unit_warnings,
)
from .field_check import FieldCheck, FieldProblemsError, key_text, leg_note, short_repr
from .legs import LegGeometry
from .workspace import Workspace

METHODS = ("corners", "edges", "auto", "exhaustive")

#: Most points per box edge accepted (``analysis.edge_points``, :func:`.methods.resolve_method`,
#: the node's ``edge_points`` parameter): 201 is 200 intervals, ten times the paper's 20.
MAX_EDGE_POINTS = 201

#: Largest design file :func:`load_design` reads [bytes]; larger files are refused unread.
MAX_DESIGN_FILE_BYTES = 1_000_000


class DesignWarning(UserWarning):
    """A design value that is valid but implausible in SI units (an orientation over 2π, a
    length over 10 m), issued with :func:`warnings.warn` by :func:`design_from_mapping`:
    ``path`` is the field path, ``reason`` says why, ``source`` names the design."""

    def __init__(self, path: str, reason: str, source: str = "design"):
        self.path, self.reason, self.source = path, reason, source
        self.where = leg_note(path)  # the field as a caller names it (a study: base: ...)
        super().__init__(f"{source}: {leg_note(path)}: {reason}")


class DesignError(FieldProblemsError):
    """A design that cannot be used; ``problems`` lists ``(field path, reason)`` pairs."""

    WHAT = "robot design"
    DEFAULT_SOURCE = "design"


@dataclass(frozen=True)
class AnalysisSettings:
    """Defaults of the error analysis. Thresholds are dimensionless unless noted."""

    method: str = "auto"
    edge_points: int = 21
    direction_threshold: float = math.radians(1.0)  # rad
    type2_threshold: float = 1e-3
    type1_threshold: float = 1e-3


@dataclass(frozen=True)
class RobotDesign:
    """A validated design: three legs, joint-error bounds, workspace and analysis defaults."""

    name: str
    legs: tuple[LegGeometry, LegGeometry, LegGeometry]
    eps: np.ndarray  # (3,) [rad or m per joint]
    workspace: Workspace
    orientations: tuple[float, ...] = (0.0,)
    analysis: AnalysisSettings = field(default_factory=AnalysisSettings)
    description: str = ""

    @property
    def platform_points(self) -> np.ndarray:
        """Attachment points in the platform frame, (3, 2) [m]."""
        return np.stack([leg.platform for leg in self.legs])

    @property
    def platform_scale(self) -> float:
        """RMS distance of the attachment points from the platform centre [m].

        Used to make the moment column of A dimensionless in the singularity measure.
        """
        return float(np.sqrt(np.mean(np.sum(self.platform_points**2, axis=1)))) or 1.0

    @property
    def platform_lever(self) -> float:
        """Largest distance of an attachment point from the platform centre [m] (the lever of
        the rotation in the Newton step bound, :func:`.kinematics.newton_next_step_bound`)."""
        return float(np.sqrt(np.sum(self.platform_points**2, axis=1)).max())

    @property
    def base_scale(self) -> float:
        """RMS distance of the base joints from their centroid [m]; the Type 1 length scale."""
        bases = np.stack([leg.base for leg in self.legs])
        spread = bases - bases.mean(axis=0)
        return float(np.sqrt(np.mean(np.sum(spread**2, axis=1)))) or 1.0

    @property
    def joint_units(self) -> tuple[str, str, str]:
        """Unit of each actuated joint: "m" or "rad"."""
        return tuple("m" if leg.actuated_is_prismatic else "rad" for leg in self.legs)

    @property
    def kind_label(self) -> str:
        """Conventional name such as "3-RPR" (actuated joint not marked)."""
        types = {leg.kind[0] for leg in self.legs}
        if len(types) == 1:
            return "3-" + types.pop()
        return "-".join(leg.kind[0] for leg in self.legs)


# ---------------------------------------------------------------------------- parsing


def design_from_mapping(data: Any, source: str = "design") -> RobotDesign:
    """Validate a parsed design mapping and build a :class:`RobotDesign`.

    Values that are valid but implausible in SI units (orientations beyond
    ``PLAUSIBLE_ANGLE`` = 2π rad, lengths beyond ``PLAUSIBLE_LENGTH`` = 10 m) are issued as
    :class:`DesignWarning` (``warnings.warn``), one per field; the design is still built.

    Raises:
        DesignError: listing every problem found (field path and reason).
    """
    check = FieldCheck()
    if not isinstance(data, Mapping):
        raise DesignError([("<root>", f"must be a mapping (got {type(data).__name__})")], source)

    known = {"name", "description", "eps", "legs", "workspace", "orientations", "analysis"}
    for key in data:
        if key not in known:
            check.fail(key_text(key), f"unknown field (expected one of {', '.join(sorted(known))})")

    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        check.fail("name", f"must be a non-empty string (got {short_repr(name)})")
        name = "unnamed"
    description = data.get("description", "")
    if not isinstance(description, str):
        check.fail("description", "must be a string")
        description = ""

    legs = parse_legs(data.get("legs"), check)
    eps = parse_eps(data.get("eps"), check)
    workspace = parse_workspace(data.get("workspace"), check)
    orientations = parse_orientations(data.get("orientations", [0.0]), check)
    analysis = AnalysisSettings(
        **parse_analysis(data.get("analysis", {}), check, METHODS, MAX_EDGE_POINTS)
    )

    if check.problems:
        raise DesignError(check.problems, source)
    for path, reason in unit_warnings(data):
        warnings.warn(DesignWarning(path, reason, source), stacklevel=2)
    return RobotDesign(
        name=name,
        legs=tuple(legs),
        eps=eps,
        workspace=workspace,
        orientations=orientations,
        analysis=analysis,
        description=description,
    )


# ---------------------------------------------------------------------------- loading


def builtin_robot_dirs() -> list[Path]:
    """Folders searched for built-in designs, in order: source tree, then installed share/."""
    here = Path(__file__).resolve()
    candidates = [here.parents[2] / "config" / "robots"]
    candidates.append(Path(sys.prefix) / "share" / "parerr_ros" / "config" / "robots")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "parerr_ros" / "config" / "robots")
    return [path for path in candidates if path.is_dir()]


def builtin_robots() -> dict[str, Path]:
    """Built-in design names mapped to their YAML files (first folder wins)."""
    found: dict[str, Path] = {}
    for folder in builtin_robot_dirs():
        for path in sorted(folder.glob("*.yaml")):
            found.setdefault(path.stem.replace("_", "-"), path)
    return found


def design_source(name_or_path: str | Path, folder: Path | None = None) -> Path:
    """The one design-name lookup: the YAML file of a built-in design name, else the path
    (a relative one taken in ``folder`` when given). The file may not exist: see
    :func:`unknown_design_text`."""
    text = str(name_or_path)
    builtin = builtin_robots().get(text)
    if builtin is not None:
        return builtin
    path = Path(text)
    return folder / path if folder is not None and not path.is_absolute() else path


def unknown_design_text(name_or_path: str | Path) -> str:
    """Why ``name_or_path`` names no design (for an error naming the built-in ones)."""
    names = ", ".join(sorted(builtin_robots())) or "none found"
    return f"{short_repr(str(name_or_path))} is neither a built-in design ({names}) nor a file"


def load_design(name_or_path: str | Path) -> RobotDesign:
    """Load a built-in design by name (e.g. ``paper-3prr``) or a YAML file by path.

    The file is read within the bounds of :func:`.yaml_bounds.load_bounded_yaml`: a regular
    file (no FIFO or device) of at most :data:`MAX_DESIGN_FILE_BYTES` bytes, at most
    :data:`.yaml_bounds.MAX_YAML_DEPTH` nested collections, :data:`.yaml_bounds.MAX_YAML_ALIASES`
    aliases and :data:`.yaml_bounds.MAX_YAML_NODES` nodes with aliases expanded. Values quoted
    in messages are shortened (:func:`.field_check.short_repr`).

    Raises:
        DesignError: unknown name, unreadable or refused file, bad YAML or invalid content;
            a refused file is one problem, at field ``<file>``, so its message is one line.
    """
    from .yaml_bounds import YamlBoundsError, load_bounded_yaml

    text = str(name_or_path)
    path = design_source(text)
    if not path.exists() and not path.is_symlink():
        raise DesignError([("robot", unknown_design_text(text))], text)
    try:
        data = load_bounded_yaml(path, max_bytes=MAX_DESIGN_FILE_BYTES)
    except YamlBoundsError as error:
        raise DesignError([("<file>", error.reason)], str(path)) from None
    return design_from_mapping(data, source=str(path))


def load_region(path: str | Path) -> Workspace:
    """A region of the platform centre from a YAML file whose ``workspace`` entry follows the
    design schema (disk, polygon or rectangle; m). Bounded like a design file.

    Raises:
        DesignError: an unreadable or hostile file, no ``workspace`` entry, or a bad one.
    """
    from .yaml_bounds import YamlBoundsError, load_bounded_yaml

    try:
        data = load_bounded_yaml(path)
    except YamlBoundsError as error:
        raise DesignError([("<file>", error.reason)], str(path)) from None
    check = FieldCheck()
    if not isinstance(data, Mapping) or "workspace" not in data:
        raise DesignError(
            [("workspace", "required: a region file holds a workspace entry")], str(path)
        )
    region = parse_workspace(data["workspace"], check)
    if check.problems or region is None:
        raise DesignError(check.problems or [("workspace", "invalid")], str(path))
    return region

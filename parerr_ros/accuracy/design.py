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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .legs import SUPPORTED_LEG_KINDS, LegGeometry
from .workspace import (
    DiskWorkspace,
    PolygonWorkspace,
    RectangleWorkspace,
    Workspace,
    polygon_area,
)

METHODS = ("corners", "edges", "auto", "exhaustive")


class DesignError(ValueError):
    """A design that cannot be used; ``problems`` lists ``(field path, reason)`` pairs."""

    def __init__(self, problems: list[tuple[str, str]], source: str = "design"):
        self.problems = problems
        self.source = source
        lines = "\n".join(f"  - {path}: {reason}" for path, reason in problems)
        super().__init__(f"invalid robot design ({source}), {len(problems)} problem(s):\n{lines}")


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


class _Checker:
    """Collects problems while reading a nested mapping."""

    def __init__(self) -> None:
        self.problems: list[tuple[str, str]] = []

    def fail(self, path: str, reason: str) -> None:
        self.problems.append((path, reason))

    def number(self, value: Any, path: str, *, positive: bool = False) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(path, f"must be a number (got {value!r})")
            return None
        value = float(value)
        if not math.isfinite(value):
            self.fail(path, f"must be finite (got {value!r})")
            return None
        if positive and value <= 0.0:
            self.fail(path, f"must be positive (got {value!r})")
            return None
        return value

    def vector(self, value: Any, path: str, length: int = 2) -> np.ndarray | None:
        if not isinstance(value, list | tuple) or len(value) != length:
            self.fail(path, f"must be a list of {length} numbers (got {value!r})")
            return None
        items = [self.number(v, f"{path}[{k}]") for k, v in enumerate(value)]
        if any(item is None for item in items):
            return None
        return np.array(items, dtype=float)


def design_from_mapping(data: Any, source: str = "design") -> RobotDesign:
    """Validate a parsed design mapping and build a :class:`RobotDesign`.

    Raises:
        DesignError: listing every problem found (field path and reason).
    """
    check = _Checker()
    if not isinstance(data, Mapping):
        raise DesignError([("<root>", f"must be a mapping (got {type(data).__name__})")], source)

    known = {"name", "description", "eps", "legs", "workspace", "orientations", "analysis"}
    for key in data:
        if key not in known:
            check.fail(str(key), f"unknown field (expected one of {', '.join(sorted(known))})")

    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        check.fail("name", f"must be a non-empty string (got {name!r})")
        name = "unnamed"
    description = data.get("description", "")
    if not isinstance(description, str):
        check.fail("description", "must be a string")
        description = ""

    legs = _parse_legs(data.get("legs"), check)
    eps = _parse_eps(data.get("eps"), check)
    workspace = _parse_workspace(data.get("workspace"), check)
    orientations = _parse_orientations(data.get("orientations", [0.0]), check)
    analysis = _parse_analysis(data.get("analysis", {}), check)

    if check.problems:
        raise DesignError(check.problems, source)
    return RobotDesign(
        name=name,
        legs=tuple(legs),
        eps=eps,
        workspace=workspace,
        orientations=orientations,
        analysis=analysis,
        description=description,
    )


def _parse_legs(value: Any, check: _Checker) -> list[LegGeometry]:
    if not isinstance(value, list) or len(value) != 3:
        count = len(value) if isinstance(value, list) else type(value).__name__
        check.fail("legs", f"must be a list of exactly 3 legs (got {count})")
        return []
    legs = []
    for index, item in enumerate(value):
        leg = _parse_leg(item, f"legs[{index}]", check)
        if leg is not None:
            legs.append(leg)
    return legs


_LEG_FIELDS = {
    ("RPR", 0): set(),
    ("RPR", 1): set(),
    ("PRR", 0): {"guide", "link_length"},
    ("RRR", 0): {"proximal_length", "distal_length"},
}
_COMMON_LEG_FIELDS = {"type", "actuated", "base", "platform", "mode", "joint_limits"}


def _parse_leg(item: Any, path: str, check: _Checker) -> LegGeometry | None:
    if not isinstance(item, Mapping):
        check.fail(path, "must be a mapping")
        return None
    leg_type = item.get("type")
    actuated = item.get("actuated", 0)
    kind = (leg_type, actuated)
    if kind not in SUPPORTED_LEG_KINDS:
        supported = ", ".join(f"{t} (actuated {a})" for t, a in SUPPORTED_LEG_KINDS)
        check.fail(
            f"{path}.type",
            f"unsupported leg {leg_type!r} actuated {actuated!r}; supported: {supported}",
        )
        return None
    allowed = _COMMON_LEG_FIELDS | _LEG_FIELDS[kind]
    for key in item:
        if key not in allowed:
            check.fail(
                f"{path}.{key}",
                f"not a field of a {leg_type} leg (allowed: {', '.join(sorted(allowed))})",
            )
    for key in sorted(_LEG_FIELDS[kind]):
        if key not in item:
            check.fail(f"{path}.{key}", f"required for a {leg_type} leg")

    base = check.vector(item.get("base"), f"{path}.base")
    platform = check.vector(item.get("platform"), f"{path}.platform")
    mode = item.get("mode", 1)
    if mode not in (1, -1) or isinstance(mode, bool):
        check.fail(f"{path}.mode", f"must be 1 or -1 (got {mode!r})")
        mode = 1
    limits = (-math.inf, math.inf)
    if "joint_limits" in item:
        parsed = check.vector(item["joint_limits"], f"{path}.joint_limits")
        if parsed is not None:
            if parsed[0] >= parsed[1]:
                check.fail(
                    f"{path}.joint_limits", f"lower must be below upper (got {parsed.tolist()})"
                )
            else:
                limits = (float(parsed[0]), float(parsed[1]))

    extra: dict[str, Any] = {}
    if kind == ("PRR", 0):
        guide = check.vector(item.get("guide"), f"{path}.guide") if "guide" in item else None
        if guide is not None:
            norm = float(np.hypot(*guide))
            if norm < 1e-12:
                check.fail(f"{path}.guide", "must be a non-zero direction")
            else:
                extra["guide"] = guide / norm
        if "link_length" in item:
            length = check.number(item["link_length"], f"{path}.link_length", positive=True)
            extra["link_length"] = length or 0.0
    if kind == ("RRR", 0):
        for key in ("proximal_length", "distal_length"):
            if key in item:
                extra[key] = check.number(item[key], f"{path}.{key}", positive=True) or 0.0
    if kind == ("RPR", 1) and limits[0] < 0.0 and math.isfinite(limits[0]):
        check.fail(f"{path}.joint_limits", "an actuated leg length cannot be negative")

    if base is None or platform is None:
        return None
    return LegGeometry(
        kind=kind, base=base, platform=platform, mode=mode, joint_limits=limits, **extra
    )


def _parse_eps(value: Any, check: _Checker) -> np.ndarray:
    if isinstance(value, list | tuple):
        if len(value) != 3:
            check.fail("eps", f"must be one number or a list of 3 (got {len(value)} values)")
            return np.zeros(3)
        items = [check.number(v, f"eps[{k}]", positive=True) for k, v in enumerate(value)]
        return np.array([item or 0.0 for item in items])
    if value is None:
        check.fail("eps", "required: the joint-error bound [rad or m]")
        return np.zeros(3)
    number = check.number(value, "eps", positive=True)
    return np.full(3, number or 0.0)


def _parse_workspace(value: Any, check: _Checker) -> Workspace | None:
    if not isinstance(value, Mapping):
        check.fail("workspace", "required mapping with a 'type' (disk, polygon or rectangle)")
        return None
    kind = value.get("type")
    expected = {
        "disk": {"type", "center", "radius"},
        "polygon": {"type", "vertices"},
        "rectangle": {"type", "lower", "upper"},
    }
    if kind not in expected:
        check.fail("workspace.type", f"must be disk, polygon or rectangle (got {kind!r})")
        return None
    for key in value:
        if key not in expected[kind]:
            check.fail(f"workspace.{key}", f"not a field of a {kind} workspace")
    if kind == "disk":
        center = check.vector(value.get("center", [0.0, 0.0]), "workspace.center")
        radius = check.number(value.get("radius"), "workspace.radius", positive=True)
        if center is None or radius is None:
            return None
        return DiskWorkspace(center=center, radius=radius)
    if kind == "rectangle":
        lower = check.vector(value.get("lower"), "workspace.lower")
        upper = check.vector(value.get("upper"), "workspace.upper")
        if lower is None or upper is None:
            return None
        if np.any(lower >= upper):
            check.fail(
                "workspace",
                f"lower {lower.tolist()} must be below upper {upper.tolist()} in x and y",
            )
            return None
        return RectangleWorkspace(lower=lower, upper=upper)
    vertices = value.get("vertices")
    if not isinstance(vertices, list) or len(vertices) < 3:
        check.fail("workspace.vertices", "must be a list of at least 3 [x, y] points")
        return None
    points = [check.vector(v, f"workspace.vertices[{k}]") for k, v in enumerate(vertices)]
    if any(p is None for p in points):
        return None
    array = np.stack(points)
    if abs(polygon_area(array)) < 1e-12:
        check.fail("workspace.vertices", "polygon has zero area")
        return None
    return PolygonWorkspace(vertices=array)


def _parse_orientations(value: Any, check: _Checker) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        check.fail("orientations", "must be a non-empty list of angles [rad]")
        return (0.0,)
    items = [check.number(v, f"orientations[{k}]") for k, v in enumerate(value)]
    return tuple(item for item in items if item is not None)


def _parse_analysis(value: Any, check: _Checker) -> AnalysisSettings:
    if not isinstance(value, Mapping):
        check.fail("analysis", "must be a mapping")
        return AnalysisSettings()
    defaults = AnalysisSettings()
    fields = {}
    for key, item in value.items():
        path = f"analysis.{key}"
        if key == "method":
            if item not in METHODS:
                check.fail(path, f"must be one of {', '.join(METHODS)} (got {item!r})")
            else:
                fields[key] = item
        elif key == "edge_points":
            if isinstance(item, bool) or not isinstance(item, int) or item < 2:
                check.fail(path, f"must be an integer >= 2 (got {item!r})")
            else:
                fields[key] = item
        elif key in ("direction_threshold", "type2_threshold", "type1_threshold"):
            number = check.number(item, path, positive=True)
            if number is not None:
                fields[key] = number
        else:
            check.fail(path, "unknown analysis setting")
    return AnalysisSettings(**{**defaults.__dict__, **fields})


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


def load_design(name_or_path: str | Path) -> RobotDesign:
    """Load a built-in design by name (e.g. ``paper-3prr``) or a YAML file by path.

    Raises:
        DesignError: unknown name, unreadable file, bad YAML or invalid content.
    """
    import yaml  # Only this loader needs YAML; the numerics stay numpy-only.

    text = str(name_or_path)
    builtins = builtin_robots()
    path = builtins.get(text, Path(text))
    if not path.is_file():
        names = ", ".join(sorted(builtins)) or "none found"
        raise DesignError(
            [("robot", f"{text!r} is neither a built-in design ({names}) nor a file")], text
        )
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise DesignError([("<file>", f"cannot read YAML: {error}")], str(path)) from error
    return design_from_mapping(data, source=str(path))

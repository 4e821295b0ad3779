"""Reading a design mapping: field-by-field checks that collect every problem.

Used by :func:`.design.design_from_mapping`; each ``parse_*`` function reads one part of the
mapping, records problems (field path and reason) on a :class:`FieldCheck` and returns what it
could build. A new leg type adds its YAML fields and checks here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .field_check import FieldCheck, key_text, short_repr
from .legs import SUPPORTED_LEG_KINDS, LegGeometry
from .workspace import (
    DiskWorkspace,
    PolygonWorkspace,
    RectangleWorkspace,
    Workspace,
    polygon_area,
)


def parse_legs(value: Any, check: FieldCheck) -> list[LegGeometry]:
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


def _parse_leg(item: Any, path: str, check: FieldCheck) -> LegGeometry | None:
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
            f"unsupported leg {short_repr(leg_type)} actuated {short_repr(actuated)}; "
            f"supported: {supported}",
        )
        return None
    allowed = _COMMON_LEG_FIELDS | _LEG_FIELDS[kind]
    for key in item:
        if key not in allowed:
            check.fail(
                f"{path}.{key_text(key)}",
                f"not a field of a {leg_type} leg (allowed: {', '.join(sorted(allowed))})",
            )
    for key in sorted(_LEG_FIELDS[kind]):
        if key not in item:
            check.fail(f"{path}.{key}", f"required for a {leg_type} leg")

    base = check.vector(item.get("base"), f"{path}.base")
    platform = check.vector(item.get("platform"), f"{path}.platform")
    mode = item.get("mode", 1)
    if mode not in (1, -1) or isinstance(mode, bool):
        check.fail(f"{path}.mode", f"must be 1 or -1 (got {short_repr(mode)})")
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


def parse_eps(value: Any, check: FieldCheck) -> np.ndarray:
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


def parse_workspace(value: Any, check: FieldCheck) -> Workspace | None:
    if not isinstance(value, Mapping):
        check.fail("workspace", "required mapping with a 'type' (disk, polygon or rectangle)")
        return None
    kind = value.get("type")
    expected = {
        "disk": {"type", "center", "radius"},
        "polygon": {"type", "vertices"},
        "rectangle": {"type", "lower", "upper"},
    }
    if not isinstance(kind, str) or kind not in expected:  # a list would not even hash
        check.fail("workspace.type", f"must be disk, polygon or rectangle (got {short_repr(kind)})")
        return None
    for key in value:
        if key not in expected[kind]:
            check.fail(f"workspace.{key_text(key)}", f"not a field of a {kind} workspace")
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


def parse_orientations(value: Any, check: FieldCheck) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        check.fail("orientations", "must be a non-empty list of angles [rad]")
        return (0.0,)
    items = [check.number(v, f"orientations[{k}]") for k, v in enumerate(value)]
    return tuple(item for item in items if item is not None)


def parse_analysis(
    value: Any, check: FieldCheck, methods: tuple[str, ...], max_edge_points: int
) -> dict[str, Any]:
    """The analysis settings given (field name to value); ``methods``: the valid methods,
    ``max_edge_points``: the most points per edge."""
    if not isinstance(value, Mapping):
        check.fail("analysis", "must be a mapping")
        return {}
    fields = {}
    for key, item in value.items():
        path = f"analysis.{key_text(key)}"
        if key == "method":
            if item not in methods:
                check.fail(path, f"must be one of {', '.join(methods)} (got {short_repr(item)})")
            else:
                fields[key] = item
        elif key == "edge_points":
            if (
                isinstance(item, bool)
                or not isinstance(item, int)
                or not 2 <= item <= max_edge_points
            ):
                check.fail(
                    path,
                    f"must be an integer >= 2 and <= {max_edge_points} (got {short_repr(item)})",
                )
            else:
                fields[key] = item
        elif key in ("direction_threshold", "type2_threshold", "type1_threshold"):
            number = check.number(item, path, positive=True)
            if number is not None:
                fields[key] = number
        else:
            check.fail(path, "unknown analysis setting")
    return fields


# ---------------------------------------------------------------------------- plausibility

#: Largest plausible length in a design [m]: a planar stage this big is more likely a design
#: written in mm.
PLAUSIBLE_LENGTH = 10.0
#: Largest plausible orientation magnitude [rad]: a value beyond one turn is more likely degrees.
PLAUSIBLE_ANGLE = 2.0 * math.pi


def unit_warnings(data: Any) -> list[tuple[str, str]]:
    """Values of a design mapping that are valid but implausible in SI units, as
    ``(field path, reason)``: orientations beyond 2π (degrees given as radians?) and lengths
    beyond :data:`PLAUSIBLE_LENGTH` (millimetres given as metres?). Never raises; fields that
    are missing or malformed are left to the checks above."""
    found: list[tuple[str, str]] = []
    if not isinstance(data, Mapping):
        return found

    def numbers(value, path):
        if isinstance(value, bool):
            return
        if isinstance(value, int | float):
            if math.isfinite(value):
                yield path, float(value)
        elif isinstance(value, list) and len(value) <= 64:
            for index, item in enumerate(value):
                yield from numbers(item, f"{path}[{index}]")

    def lengths(path, value):
        for where, number in numbers(value, path):
            if abs(number) > PLAUSIBLE_LENGTH:
                found.append(
                    (
                        where,
                        f"{number:g} m is over {PLAUSIBLE_LENGTH:g} m: lengths are in metres "
                        "(was the design written in mm?)",
                    )
                )

    orientations = data.get("orientations")
    for where, number in numbers(orientations if isinstance(orientations, list) else [], ""):
        if abs(number) > PLAUSIBLE_ANGLE:
            found.append(
                (
                    f"orientations{where}",
                    f"{number:g} rad is over 2π: orientations are in radians "
                    f"({number:g} degrees is {math.radians(number):.6g} rad)",
                )
            )
    legs = data.get("legs")
    for index, leg in enumerate(legs if isinstance(legs, list) else []):
        if isinstance(leg, Mapping):
            for key in ("base", "platform", "link_length", "proximal_length", "distal_length"):
                lengths(f"legs[{index}].{key}", leg.get(key))
    workspace = data.get("workspace")
    if isinstance(workspace, Mapping):
        for key in ("center", "radius", "lower", "upper", "vertices"):
            lengths(f"workspace.{key}", workspace.get(key))
    return found

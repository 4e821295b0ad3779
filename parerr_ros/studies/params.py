"""Candidate designs from parameter values: field paths and symmetric family parameters.

A candidate is the base design's YAML mapping with overrides, so it can be validated by the
core (``design_from_mapping``) and written back out as YAML unchanged in layout.

Field paths address the mapping: ``eps``, ``eps[1]``, ``legs[1].link_length``,
``legs[*].platform[0]`` (``[*]``: every element of the list).

Family parameters regenerate all three legs 120° apart, as in ``shared/docs/robots.md``: leg i
sits at alpha_i = 210°, 330°, 90° with e_i = (cos alpha_i, sin alpha_i) and the tangent
t_i = (-sin alpha_i, cos alpha_i):

* ``base_radius`` R [m]: A_i = R e_i;
* ``platform_radius`` r [m] and ``platform_angle`` delta [rad]: c_i = r (cos, sin)(alpha_i + delta);
* ``guide_angle`` gamma [rad] (PRR): u_i = t_i rotated by gamma;
* ``link_length`` [m] (PRR), ``proximal_length`` and ``distal_length`` [m] (RRR).

A family value that is not varied keeps the base design's value read from its first leg.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from typing import Any

LEG_ANGLES = tuple(math.radians(a) for a in (210.0, 330.0, 90.0))
FAMILY = (
    "base_radius",
    "platform_radius",
    "platform_angle",
    "guide_angle",
    "link_length",
    "proximal_length",
    "distal_length",
)
#: Leg type a family parameter applies to (None: every type).
FAMILY_LEG_TYPES = {
    "guide_angle": "PRR",
    "link_length": "PRR",
    "proximal_length": "RRR",
    "distal_length": "RRR",
}

_TOKEN = re.compile(r"\.?([A-Za-z_][A-Za-z0-9_]*)|\[(\*|\d+)\]")


class PathError(ValueError):
    """A field path that cannot be parsed or does not exist in the mapping."""


def parse_path(text: Any) -> list[str | int]:
    """Tokens of a field path: names (str), indices (int) and ``"*"`` for every element.

    Raises:
        PathError: not a string or not of the form ``name(.name|[i]|[*])*``.
    """
    if not isinstance(text, str) or not text:
        raise PathError(f"must be a field path such as legs[*].link_length (got {text!r})")
    tokens: list[str | int] = []
    position = 0
    while position < len(text):
        match = _TOKEN.match(text, position)
        if match is None or (position == 0 and text.startswith((".", "["))):
            raise PathError(f"cannot parse {text!r} at character {position + 1}")
        name, index = match.groups()
        tokens.append(name if name is not None else ("*" if index == "*" else int(index)))
        position = match.end()
    return tokens


def _walk(node: Any, tokens: list[str | int], done: str) -> list[tuple[Any, str | int]]:
    """(container, key) pairs the path ends on."""
    token, rest = tokens[0], tokens[1:]
    if token == "*":
        if not isinstance(node, list):
            raise PathError(f"{done or '<root>'} is not a list")
        keys: list[str | int] = list(range(len(node)))
    elif isinstance(token, int):
        if not isinstance(node, list) or not 0 <= token < len(node):
            raise PathError(f"{done}[{token}] does not exist in the base design")
        keys = [token]
    else:
        if not isinstance(node, dict) or token not in node:
            raise PathError(
                f"{(done + '.') if done else ''}{token} does not exist in the base design"
            )
        keys = [token]
    found = []
    for key in keys:
        label = f"{done}[{key}]" if isinstance(key, int) else (f"{done}.{key}" if done else key)
        if rest:
            found.extend(_walk(node[key], rest, label))
        else:
            found.append((node, key))
    return found


def get_path(mapping: dict, tokens: list[str | int]) -> list[Any]:
    """Values at a path (several with ``[*]``). Raises PathError if it does not exist."""
    return [container[key] for container, key in _walk(mapping, tokens, "")]


def set_path(mapping: dict, tokens: list[str | int], value: float) -> None:
    """Set every field the path addresses to ``value`` (in place)."""
    for container, key in _walk(mapping, tokens, ""):
        container[key] = value


def family_defaults(base: dict) -> dict[str, float]:
    """Family parameter values of the base design, read from its first leg (SI)."""
    leg = base["legs"][0]
    alpha = LEG_ANGLES[0]
    bx, by = leg["base"]
    px, py = leg["platform"]
    values = {
        "base_radius": math.hypot(bx, by),
        "platform_radius": math.hypot(px, py),
        "platform_angle": _wrap(math.atan2(py, px) - alpha),
        "guide_angle": 0.0,
    }
    if "guide" in leg:
        gx, gy = leg["guide"]
        values["guide_angle"] = _wrap(math.atan2(gy, gx) - (alpha + math.pi / 2))
    for key in ("link_length", "proximal_length", "distal_length"):
        if key in leg:
            values[key] = float(leg[key])
    return values


def _wrap(angle: float) -> float:
    """Angle in (-pi, pi] [rad], rounded so that a base design's exact 0 stays 0."""
    wrapped = math.atan2(math.sin(angle), math.cos(angle))
    return 0.0 if abs(wrapped) < 1e-12 else wrapped


def apply_family(mapping: dict, values: dict[str, float]) -> None:
    """Regenerate the three legs of ``mapping`` (in place) from family values (SI)."""
    for index, leg in enumerate(mapping["legs"]):
        alpha = LEG_ANGLES[index]
        radius, platform = values["base_radius"], values["platform_radius"]
        turn = alpha + values["platform_angle"]
        leg["base"] = [radius * math.cos(alpha), radius * math.sin(alpha)]
        leg["platform"] = [platform * math.cos(turn), platform * math.sin(turn)]
        if leg.get("type") == "PRR":
            guide = alpha + math.pi / 2 + values["guide_angle"]
            leg["guide"] = [math.cos(guide), math.sin(guide)]
            leg["link_length"] = values["link_length"]
        if leg.get("type") == "RRR":
            leg["proximal_length"] = values["proximal_length"]
            leg["distal_length"] = values["distal_length"]


def base_values(spec) -> dict[str, float]:
    """The base design's own value of every parameter (the first element for a ``[*]`` path)."""
    defaults = family_defaults(spec.base_mapping)
    values = {}
    for parameter in spec.parameters:
        if parameter.kind == "family":
            values[parameter.label] = defaults[parameter.target]
        else:
            found = get_path(spec.base_mapping, parse_path(parameter.target))
            values[parameter.label] = float(found[0])
    return values


def candidate_mapping(spec, values: dict[str, float]) -> dict:
    """The design mapping of one candidate, to be checked by ``design_from_mapping``.

    The required workspace and orientations replace the base design's; with the ``placed``
    joint window the legs' ``joint_limits`` are removed (see :func:`place_window`).

    Args:
        spec: the :class:`~.spec.StudySpec`; values: parameter label -> value [SI].
    """
    mapping = copy.deepcopy(spec.base_mapping)
    mapping["workspace"] = copy.deepcopy(spec.region)
    mapping["orientations"] = [float(v) for v in spec.orientations]
    family = [p for p in spec.parameters if p.kind == "family"]
    if family:
        merged = family_defaults(spec.base_mapping)
        merged.update({p.target: float(values[p.label]) for p in family})
        apply_family(mapping, merged)
    for parameter in spec.parameters:
        if parameter.kind == "path":
            set_path(mapping, parse_path(parameter.target), float(values[parameter.label]))
    if spec.window == "placed":
        for leg in mapping["legs"]:
            leg.pop("joint_limits", None)
    analysis = dict(mapping.get("analysis") or {})
    analysis["method"] = spec.method
    if spec.edge_points is not None:
        analysis["edge_points"] = spec.edge_points
    mapping["analysis"] = analysis
    return mapping


def place_window(mapping: dict, lows, highs, max_stroke, eps) -> dict:
    """A copy of ``mapping`` with each leg's joint window where the design needs it.

    The window of leg i is centred on the joint range [lows[i], highs[i]] the workspace needs,
    and is max_stroke[i] long (or the range plus ±eps[i] when max_stroke[i] is infinite).
    Units: m (prismatic) or rad (revolute), per leg.
    """
    placed = copy.deepcopy(mapping)
    for index, leg in enumerate(placed["legs"]):
        low, high = float(lows[index]), float(highs[index])
        if not (math.isfinite(low) and math.isfinite(high)):
            continue
        centre = 0.5 * (low + high)
        half = 0.5 * max_stroke[index] if math.isfinite(max_stroke[index]) else None
        if half is None:
            half = 0.5 * (high - low) + float(eps[index]) * 1.001
        leg["joint_limits"] = [centre - half, centre + half]
    return placed


def design_id(study_hash: str, values: dict[str, float]) -> str:
    """Stable id of a candidate: a hash of the study and its parameter values."""
    text = json.dumps({k: float(f"{v:.12g}") for k, v in sorted(values.items())})
    return hashlib.sha1(f"{study_hash}:{text}".encode()).hexdigest()[:16]

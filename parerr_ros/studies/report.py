"""Study outputs: the best feasible design as a design YAML, and the summary mapping."""

from __future__ import annotations

import math
from pathlib import Path

from .params import candidate_mapping, place_window
from .scoring import CERTIFIED_BOOL, CERTIFIED_FLOATS, metric_names


def best_row(rows: list[dict], objective: str) -> dict | None:
    """The feasible row with the smallest objective (ties: smaller design id), or None."""
    feasible = [r for r in rows if r["feasible"] and math.isfinite(r[objective])]
    return min(feasible, key=lambda r: (r[objective], r["design_id"])) if feasible else None


def design_of(spec, row: dict) -> dict:
    """The design mapping of a scored row; with the ``placed`` window its joint limits are a
    ``max_stroke``-long window centred on the joint range the workspace needs."""
    values = {label: row[label] for label in spec.labels}
    mapping = candidate_mapping(spec, values)
    if spec.window == "placed":
        lows = [row[f"joint_low_{leg}"] for leg in (1, 2, 3)]
        highs = [row[f"joint_high_{leg}"] for leg in (1, 2, 3)]
        eps = [row[f"eps_{leg}"] for leg in (1, 2, 3)]
        mapping = place_window(mapping, lows, highs, spec.constraints.max_stroke, eps)
    return mapping


def write_best_yaml(spec, row: dict, path: Path) -> Path:
    """Write the row's design as a design YAML loadable by ``load_design`` (``parerr map``)."""
    import yaml

    mapping = design_of(spec, row)
    mapping["name"] = f"{spec.name}-best"
    mapping["description"] = (
        f"best design of study {spec.name} ({spec.objective} = {row[spec.objective]:.6g} "
        f"SI), design {row['design_id']}"
    )
    header = (
        f"# Best feasible design of study {spec.name!r} ({spec.source}).\n"
        f"# Parameters [SI]: "
        + ", ".join(f"{label} = {row[label]:.6g}" for label in spec.labels)
        + f"\n# worst max position error {row['worst_position_error'] * 1e6:.3f} µm, "
        f"stroke {row['stroke']:.4g} (joint units).\n"
    )
    path.write_text(header + yaml.safe_dump(_plain(mapping), sort_keys=False))
    return path


def _plain(value):
    """Python floats/ints/lists only, so YAML carries no numpy tags."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    if isinstance(value, bool | str | int) or value is None:
        return value
    return float(value)


def row_summary(spec, row: dict | None) -> dict | None:
    """Parameters and objectives of one row (SI), for ``summary.json``."""
    if row is None:
        return None
    names = metric_names(len(spec.orientations))  # every objective column (SI units)
    if spec.certified:
        names += list(CERTIFIED_FLOATS)
    summary = {
        "design_id": row["design_id"],
        "parameters": {label: row[label] for label in spec.labels},
        "objectives": {name: _number(row[name]) for name in names},
        "feasible": bool(row["feasible"]),
        "status": row["status"],
        "reason": row["reason"],
    }
    if spec.certified:
        summary["certified_reached"] = bool(row[CERTIFIED_BOOL])
    return summary


def _number(value) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None

"""The base design of a study spec and what is read against it: ``base`` (a built-in name or
a design file, loaded and validated as a design), the required ``workspace`` (region,
orientations and grid step, checked by building the base design with them) and the candidates'
``joints`` window (its default stroke: the span of the base's joint limits).

Problems are collected in the spec's :class:`~.spec_model.FieldCheck` with their field paths;
design warnings are re-issued named as fields of the spec (:func:`.spec.study_from_mapping`
collects them).
"""

from __future__ import annotations

import copy
import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from parerr_ros.accuracy import (
    MAX_DESIGN_FILE_BYTES,
    DesignError,
    DesignWarning,
    design_from_mapping,
)
from parerr_ros.accuracy.design import design_source, unknown_design_text
from parerr_ros.accuracy.field_check import short_repr
from parerr_ros.accuracy.yaml_bounds import YamlBoundsError, load_bounded_yaml

from .spec_model import MAX_NODES, WINDOWS, FieldCheck


def read_base(value: Any, folder: Path | None, check: FieldCheck) -> tuple[str, dict]:
    if not isinstance(value, str) or not value.strip():
        check.fail(
            "base", f"required: a built-in design name or a design file (got {short_repr(value)})"
        )
        return "", {}
    path = design_source(value, folder)
    if not path.exists():
        check.fail("base", unknown_design_text(value))
        return value, {}
    try:
        mapping = load_bounded_yaml(path, max_bytes=MAX_DESIGN_FILE_BYTES)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DesignWarning)
            design_from_mapping(mapping, source=str(path))
        for warning in caught:  # reported by the caller, named as fields of the base
            if isinstance(warning.message, DesignWarning):
                warning.message.where = f"base ({value}): {warning.message.path}"
                warnings.warn(warning.message, stacklevel=1)
    except YamlBoundsError as error:
        check.fail("base", f"cannot read {path}: {error.reason}")
        return value, {}
    except DesignError as error:
        for where, reason in error.problems:
            check.fail(f"base: {where}", reason)
        return value, {}
    return value, mapping


def read_workspace(
    value: Any, base: dict, check: FieldCheck
) -> tuple[dict, tuple[float, ...], float]:
    if not isinstance(value, Mapping):
        check.fail("workspace", "must be a mapping with region, orientations and step")
        return {}, (0.0,), 1.0
    check.keys(value, "workspace", {"region", "orientations", "step"})
    region = value.get("region", base.get("workspace"))
    orientations = value.get("orientations", base.get("orientations", [0.0]))
    step = check.number(value.get("step"), "workspace.step", positive=True) or 1.0
    if base:
        trial = {**base, "workspace": region, "orientations": orientations}
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", DesignWarning)
                design = design_from_mapping(trial)
            for warning in caught:  # only what the spec itself sets: the base's came above
                path = getattr(warning.message, "path", "")
                if path.startswith("orientations") and "orientations" in value:
                    warning.message.where = f"workspace.{path}"
                    warnings.warn(warning.message, stacklevel=1)
                elif path.startswith("workspace") and "region" in value:
                    warning.message.where = path.replace("workspace", "workspace.region", 1)
                    warnings.warn(warning.message, stacklevel=1)
        except DesignError as error:
            for where, reason in error.problems:
                if where.startswith("workspace"):
                    check.fail(where.replace("workspace", "workspace.region", 1), reason)
                elif where.startswith("orientations"):
                    check.fail(f"workspace.{where}", reason)
        else:
            from parerr_ros.accuracy.workspace import grid_shape

            height, width = grid_shape(design.workspace, step)
            if height * width > MAX_NODES:
                check.fail("workspace.step", f"{width} x {height} grid: more than {MAX_NODES}")
    if not isinstance(orientations, list):
        orientations = [0.0]
    numbers = tuple(float(v) for v in orientations if isinstance(v, int | float))
    return copy.deepcopy(region) if isinstance(region, Mapping) else {}, numbers, step


def read_joints(value: Any, base: dict, check: FieldCheck) -> tuple[str, tuple[float, ...]]:
    inf3 = (math.inf,) * 3
    if not isinstance(value, Mapping):
        check.fail("joints", "must be a mapping")
        return "placed", inf3
    check.keys(value, "joints", {"window", "max_stroke"})
    window = value.get("window", "placed")
    if window not in WINDOWS:
        check.fail("joints.window", f"must be placed or fixed (got {short_repr(window)})")
    if "max_stroke" not in value:
        if window != "placed" or not base:
            return window, inf3
        spans = []
        for leg in base.get("legs", []):
            low, high = leg.get("joint_limits", [-math.inf, math.inf])
            spans.append(float(high - low))
        return window, tuple(spans) if len(spans) == 3 else inf3
    stroke = value["max_stroke"]
    if isinstance(stroke, list):
        if len(stroke) != 3:
            check.fail("joints.max_stroke", f"must be one number or 3 (got {len(stroke)})")
            return window, inf3
        items = [
            check.number(s, f"joints.max_stroke[{k}]", positive=True) for k, s in enumerate(stroke)
        ]
        return window, tuple(s or math.inf for s in items)
    number = check.number(stroke, "joints.max_stroke", positive=True)
    return window, (number or math.inf,) * 3

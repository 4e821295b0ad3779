"""The ``parameters`` of a study spec: what varies between candidates.

Each parameter names a design field path (``legs[*].link_length``, checked against the base
design) or a symmetric family parameter (:data:`.params.FAMILY`), and either a range
``[low, high]`` (with optional grid ``points``) or a list of ``values``. Column names are
checked against the results table's own columns and against each other.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from parerr_ros.accuracy.field_check import short_repr

from .params import FAMILY, FAMILY_LEG_TYPES, PathError, get_path, parse_path
from .spec_model import RESERVED_COLUMNS, RESERVED_PREFIXES, FieldCheck, Parameter


def read_parameters(value: Any, base: dict, check: FieldCheck) -> tuple[Parameter, ...]:
    if not isinstance(value, list) or not value:
        check.fail("parameters", "must be a non-empty list of parameters")
        return ()
    parameters: list[Parameter] = []
    leg_types = {leg.get("type") for leg in base.get("legs", [])} if base else set()
    for index, item in enumerate(value):
        where = f"parameters[{index}]"
        if not isinstance(item, Mapping):
            check.fail(where, "must be a mapping with path or family, and range or values")
            continue
        check.keys(item, where, {"path", "family", "range", "values", "points", "name"})
        parameter = _read_parameter(item, where, base, leg_types, check)
        if parameter is None:
            continue
        if parameter.label in RESERVED_COLUMNS or parameter.label.startswith(RESERVED_PREFIXES):
            check.fail(
                f"{where}.name", f"{short_repr(parameter.label)} is a results column; rename it"
            )
            continue
        if parameter.label in {p.label for p in parameters}:
            check.fail(where, f"{short_repr(parameter.label)} is already a parameter")
            continue
        parameters.append(parameter)
    return tuple(parameters)


def _read_parameter(item, where, base, leg_types, check: FieldCheck) -> Parameter | None:
    if ("path" in item) == ("family" in item):
        check.fail(where, "needs exactly one of path (a design field) or family")
        return None
    kind = "path" if "path" in item else "family"
    target = item[kind]
    if kind == "family":
        if target not in FAMILY:
            check.fail(
                f"{where}.family", f"must be one of {', '.join(FAMILY)} (got {short_repr(target)})"
            )
            return None
        needs = FAMILY_LEG_TYPES.get(target)
        if base and len(leg_types) != 1:
            check.fail(f"{where}.family", "family parameters need three legs of one type")
            return None
        if base and needs is not None and leg_types != {needs}:
            check.fail(f"{where}.family", f"{target} applies to {needs} legs only")
            return None
    else:
        try:
            tokens = parse_path(target)
            if base:
                found = get_path(base, tokens)
                if any(isinstance(v, bool) or not isinstance(v, int | float) for v in found):
                    raise PathError(f"{target} is not a number in the base design ({found})")
        except PathError as error:
            check.fail(f"{where}.path", str(error))
            return None
    label = item.get("name", target)
    if not isinstance(label, str) or not label:
        check.fail(f"{where}.name", "must be a non-empty string")
        return None
    points = None
    if "points" in item:
        points = check.integer(item["points"], f"{where}.points", 1)
    if ("range" in item) == ("values" in item):
        check.fail(where, "needs exactly one of range: [low, high] or values: [...]")
        return None
    if "range" in item:
        pair = item["range"]
        if not isinstance(pair, list) or len(pair) != 2:
            check.fail(f"{where}.range", f"must be [low, high] (got {short_repr(pair)})")
            return None
        low = check.number(pair[0], f"{where}.range[0]")
        high = check.number(pair[1], f"{where}.range[1]")
        if low is None or high is None:
            return None
        if low >= high:
            check.fail(f"{where}.range", f"low must be below high (got {short_repr(pair)})")
            return None
        return Parameter(label, kind, target, low=low, high=high, points=points)
    values = item["values"]
    if not isinstance(values, list) or not values:
        check.fail(f"{where}.values", "must be a non-empty list of numbers")
        return None
    numbers = [check.number(v, f"{where}.values[{k}]") for k, v in enumerate(values)]
    if any(n is None for n in numbers):
        return None
    return Parameter(label, kind, target, values=tuple(numbers))

"""Study specs: read and validate the YAML that describes a design study.

This module reads the file and assembles the :class:`~.spec_model.StudySpec` section by
section: the base design, the required workspace and the joints window in :mod:`.spec_design`,
the parameters in :mod:`.spec_parameters`, the analysis, objective, certify, constraints and
search settings here. Every problem is collected with its field path
(``parameters[2].range: ...``) and reported together, like design files. All values are SI:
m for lengths, rad for angles.

YAML layout (``config/studies/paper_3prr.yaml`` is a full example)::

    name: my-study                  # optional, default: the file name
    base: paper-3prr                # built-in design name, or a design YAML path (relative to
                                    # this file); candidates are this design plus overrides
    workspace:                      # the required workspace every candidate must serve
      region: {type: disk, radius: 0.2}   # a design workspace mapping; default: the base's
      orientations: [0.0, 0.1745]   # [rad]; default: the base design's
      step: 0.005                   # grid step [m] (grid aligned so that (0, 0) is a node)
    analysis:
      method: auto                  # corners | edges | auto | exhaustive (default auto)
      edge_points: 21               # optional; default: the base design's
    joints:
      window: placed                # placed: each candidate's joint window is put where its
                                    # joints need it (limits ignored while scoring);
                                    # fixed: the candidate's own joint_limits apply
      max_stroke: 0.76              # longest joint window [m or rad], one value or one per leg;
                                    # default (placed): the span of the base's joint limits
    parameters:                     # what varies; each: one of path/family, one of range/values
      - family: base_radius         # symmetric family parameter (see params.FAMILY)
        range: [0.25, 0.35]         # [low, high] (SI)
        points: 5                   # optional: grid values for this parameter
      - path: legs[*].link_length   # any field path of the design mapping
        values: [0.40, 0.43]
        name: link                  # optional column name (default: the path or family)
    objective: worst_position_error # minimised by the optimizer; ranks "best" (see OBJECTIVES,
                                    # and certified_worst_position_error: a certified bound,
                                    # 10-60 s per design, for the final ranking of a short list)
    certify:                        # only with objective certified_worst_position_error
      gap: 0.05                     # relative gap (U - L) / L of each design's bound
      max_seconds: 120              # time budget per design [s]; the row says if it was reached
    constraints:                    # a design is feasible only if all of these hold
      min_fraction_ok: 1.0          # fraction of nodes with status OK (default 1: all)
      max: {worst_orientation_error: 1.0e-4}   # upper bounds on metrics (SI)
      min: {min_singularity_measure: 0.01}     # lower bounds on metrics
    search:
      strategy: grid                # grid | sobol | lhs | optimize
      points: 5                     # grid: values per range parameter (default 5)
      samples: 64                   # sobol / lhs: number of designs (default 64)
      seed: 0                       # sobol / lhs / optimize
      maxiter: 30                   # optimize: differential-evolution generations
      popsize: 10                   # optimize: population = popsize * number of parameters
      tol: 0.01                     # optimize: relative convergence tolerance
      include_base: true            # also score the base design itself (default true)
    batch_size: 4                   # designs per Dask task for grid / sobol / lhs (the optimizer
                                    # spreads each generation: ~3 tasks per worker thread)
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from parerr_ros.accuracy import DesignWarning
from parerr_ros.accuracy.field_check import short_repr
from parerr_ros.accuracy.yaml_bounds import YamlBoundsError, load_bounded_yaml

from .spec_design import read_base, read_joints, read_workspace
from .spec_model import (
    CERTIFIED_OBJECTIVE,
    CERTIFY_GAP,
    CERTIFY_SECONDS,
    METHODS,
    METRICS,
    OBJECTIVES,
    STRATEGIES,
    Constraints,
    FieldCheck,
    Search,
    StudyError,
    StudySpec,
)
from .spec_parameters import read_parameters

__all__ = ["StudyError", "StudySpec", "load_study", "study_from_mapping"]


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study YAML file.

    The file (and a base design file) is read within the bounds of
    :func:`parerr_ros.accuracy.yaml_bounds.load_bounded_yaml`: a regular file of at most
    :data:`~parerr_ros.accuracy.yaml_bounds.MAX_YAML_FILE_BYTES` bytes, bounded nesting,
    aliases and expanded size.

    Raises:
        StudyError: unreadable or refused file (one problem at ``<file>``) or any invalid field
            (all problems, with field paths).
    """
    path = Path(path)
    try:
        data = load_bounded_yaml(path)
    except YamlBoundsError as error:
        raise StudyError([("<file>", error.reason)], str(path)) from None
    return study_from_mapping(data, source=str(path), folder=path.parent, default_name=path.stem)


def study_from_mapping(
    data: Any, source: str = "study", folder: Path | None = None, default_name: str = "study"
) -> StudySpec:
    """Validate a parsed study mapping; ``folder`` resolves a relative ``base`` path.

    Values that are valid but implausible in SI units (the base design's, and the required
    workspace's orientations over 2π or lengths over 10 m) are kept in ``StudySpec.warnings``
    (field path and reason, one text each), not raised.

    Raises:
        StudyError: listing every problem with its field path.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DesignWarning)
        spec = _study_from_mapping(data, source, folder, default_name)
    found: list[str] = []
    for warning in caught:
        if not isinstance(warning.message, DesignWarning):
            warnings.warn_explicit(
                warning.message, warning.category, warning.filename, warning.lineno
            )
            continue
        text = warning.message.where + ": " + warning.message.reason
        if text not in found:
            found.append(text)
    return dataclasses.replace(spec, warnings=tuple(found))


def _study_from_mapping(data, source, folder, default_name) -> StudySpec:
    check = FieldCheck()
    if not isinstance(data, Mapping):
        raise StudyError([("<root>", "must be a mapping")], source)
    known = {"name", "base", "workspace", "analysis", "joints", "parameters", "objective"}
    check.keys(data, "", known | {"constraints", "search", "batch_size", "description", "certify"})
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name.strip():
        check.fail("name", f"must be a non-empty string (got {short_repr(name)})")
        name = default_name
    base_text, base = read_base(data.get("base"), folder, check)
    region, orientations, step = read_workspace(data.get("workspace", {}), base, check)
    method, edge_points = _read_analysis(data.get("analysis", {}), check)
    window, max_stroke = read_joints(data.get("joints", {}), base, check)
    parameters = read_parameters(data.get("parameters"), base, check)
    objective = data.get("objective", "worst_position_error")
    if objective not in (*OBJECTIVES, CERTIFIED_OBJECTIVE):
        check.fail(
            "objective",
            f"must be one of {', '.join((*OBJECTIVES, CERTIFIED_OBJECTIVE))} "
            f"(got {short_repr(objective)})",
        )
    certify_gap, certify_seconds = _read_certify(data, objective, check)
    constraints = _read_constraints(data.get("constraints", {}), max_stroke, check)
    search = _read_search(data.get("search", {}), parameters, check)
    batch_size = check.integer(data.get("batch_size", 4), "batch_size", 1) or 4
    if check.problems:
        raise StudyError(check.problems, source)
    return StudySpec(
        name=name,
        source=source,
        base=base_text,
        base_mapping=base,
        region=region,
        orientations=orientations,
        step=step,
        method=method,
        edge_points=edge_points,
        window=window,
        parameters=parameters,
        objective=objective,
        constraints=constraints,
        search=search,
        batch_size=batch_size,
        certify_gap=certify_gap,
        certify_seconds=certify_seconds,
    )


def _read_certify(data: Mapping, objective: Any, check: FieldCheck) -> tuple[float, float]:
    """``certify.gap`` and ``certify.max_seconds`` (defaults when absent)."""
    if "certify" not in data:
        return CERTIFY_GAP, CERTIFY_SECONDS
    value = data["certify"]
    if objective != CERTIFIED_OBJECTIVE:
        check.fail("certify", f"only with objective: {CERTIFIED_OBJECTIVE}")
        return CERTIFY_GAP, CERTIFY_SECONDS
    if not isinstance(value, Mapping):
        check.fail("certify", "must be a mapping with gap and max_seconds")
        return CERTIFY_GAP, CERTIFY_SECONDS
    check.keys(value, "certify", {"gap", "max_seconds"})
    gap = check.number(value.get("gap", CERTIFY_GAP), "certify.gap", positive=True)
    seconds = check.number(
        value.get("max_seconds", CERTIFY_SECONDS), "certify.max_seconds", positive=True
    )
    return gap or CERTIFY_GAP, seconds or CERTIFY_SECONDS


def _read_analysis(value: Any, check: FieldCheck) -> tuple[str, int | None]:
    if not isinstance(value, Mapping):
        check.fail("analysis", "must be a mapping")
        return "auto", None
    check.keys(value, "analysis", {"method", "edge_points"})
    method = value.get("method", "auto")
    if method not in METHODS:
        check.fail(
            "analysis.method", f"must be one of {', '.join(METHODS)} (got {short_repr(method)})"
        )
    edge_points = None
    if "edge_points" in value:
        edge_points = check.integer(value["edge_points"], "analysis.edge_points", 2)
    return method, edge_points


def _read_constraints(value: Any, max_stroke, check: FieldCheck) -> Constraints:
    if not isinstance(value, Mapping):
        check.fail("constraints", "must be a mapping")
        return Constraints(max_stroke=max_stroke)
    check.keys(value, "constraints", {"min_fraction_ok", "max", "min"})
    fraction = check.number(value.get("min_fraction_ok", 1.0), "constraints.min_fraction_ok")
    if fraction is not None and not 0.0 <= fraction <= 1.0:
        check.fail("constraints.min_fraction_ok", f"must be within [0, 1] (got {fraction})")
    bounds: dict[str, dict[str, float]] = {}
    for side in ("max", "min"):
        bounds[side] = {}
        entries = value.get(side, {})
        if not isinstance(entries, Mapping):
            check.fail(f"constraints.{side}", "must be a mapping of metric: bound")
            continue
        for metric, bound in entries.items():
            path = f"constraints.{side}.{metric}"
            if metric not in METRICS:
                check.fail(path, f"unknown metric (expected one of {', '.join(METRICS)})")
                continue
            number = check.number(bound, path)
            if number is not None:
                bounds[side][metric] = number
    return Constraints(
        min_fraction_ok=1.0 if fraction is None else fraction,
        max_stroke=max_stroke,
        upper=bounds["max"],
        lower=bounds["min"],
    )


def _read_search(value: Any, parameters, check: FieldCheck) -> Search:
    if not isinstance(value, Mapping):
        check.fail("search", "must be a mapping")
        return Search()
    allowed = {"strategy", "points", "samples", "seed", "maxiter", "popsize", "tol"}
    check.keys(value, "search", allowed | {"include_base"})
    strategy = value.get("strategy", "grid")
    if strategy not in STRATEGIES:
        check.fail(
            "search.strategy",
            f"must be one of {', '.join(STRATEGIES)} (got {short_repr(strategy)})",
        )
    fields: dict[str, Any] = {"strategy": strategy}
    for key, minimum in (
        ("points", 1),
        ("samples", 1),
        ("seed", 0),
        ("maxiter", 1),
        ("popsize", 2),
    ):
        if key in value:
            fields[key] = check.integer(value[key], f"search.{key}", minimum) or minimum
    if "tol" in value:
        fields["tol"] = check.number(value["tol"], "search.tol", positive=True) or 0.01
    include = value.get("include_base", True)
    if not isinstance(include, bool):
        check.fail("search.include_base", f"must be true or false (got {short_repr(include)})")
    fields["include_base"] = bool(include)
    search = Search(**fields)
    if strategy == "grid":
        sizes = [len(p.values) if p.values else (p.points or search.points) for p in parameters]
        if sizes and int(np.prod(sizes, dtype=float)) > 1_000_000:
            check.fail(
                "search.points", f"the full grid has {int(np.prod(sizes, dtype=float))} designs"
            )
    return search

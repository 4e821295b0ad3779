"""The data model of study specs: validated settings, the error type, a field checker."""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..accuracy.design import METHODS  # noqa: F401 - spec.py's, from the one list
from ..accuracy.field_check import FieldCheck as CoreFieldCheck
from ..accuracy.field_check import FieldProblemsError, key_text, short_repr
from .scoring import CERTIFIED_BOOL, CERTIFIED_FLOATS, count_names, metric_names

STRATEGIES = ("grid", "sobol", "lhs", "optimize")
WINDOWS = ("placed", "fixed")
#: Metrics that can be minimised (``objective``), all [m] or [rad].
OBJECTIVES = (
    "worst_position_error",
    "p95_position_error",
    "worst_orientation_error",
    "stroke",
    "required_stroke",
)
#: The objective scored by a certified bound (``maps.certify``): 10-60 s per design.
CERTIFIED_OBJECTIVE = "certified_worst_position_error"
#: Metrics that can be bounded in ``constraints.max`` / ``constraints.min``.
METRICS = (*OBJECTIVES, "fraction_ok", "min_singularity_measure")
#: Default relative gap (U - L) / L and time budget [s] per design of the certified bound.
CERTIFY_GAP = 0.05
CERTIFY_SECONDS = 120.0
#: Largest number of required-workspace nodes per orientation.
MAX_NODES = 2_000_000


#: Column names a parameter may not take (per-orientation metrics by prefix).
RESERVED_COLUMNS = {
    *metric_names(0),
    *count_names(),
    *CERTIFIED_FLOATS,
    CERTIFIED_BOOL,
    *("design_id", "study_hash", "status", "feasible", "reason", "seconds", "worker"),
}
RESERVED_PREFIXES = ("worst_position_error_o", "worst_orientation_error_o")


class StudyError(FieldProblemsError):
    """An unusable study spec; ``problems`` lists ``(field path, reason)`` pairs."""

    WHAT = "study spec"
    DEFAULT_SOURCE = "study"


@dataclass(frozen=True)
class Parameter:
    """One varied quantity: a family parameter or a design field path.

    Attributes:
        label: column name in the results table.
        kind: ``"family"`` or ``"path"``; target: family name or path text.
        low, high: range [SI] (None for a list); values: the list (None for a range).
        points: grid values for a range (None = ``search.points``).
    """

    label: str
    kind: str
    target: str
    low: float | None = None
    high: float | None = None
    values: tuple[float, ...] | None = None
    points: int | None = None


@dataclass(frozen=True)
class Constraints:
    """Feasibility rules; ``max_stroke`` is per leg [m or rad] (inf: no limit)."""

    min_fraction_ok: float = 1.0
    max_stroke: tuple[float, float, float] = (math.inf, math.inf, math.inf)
    upper: dict[str, float] = field(default_factory=dict)
    lower: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Search:
    """Search settings (see the module docstring)."""

    strategy: str = "grid"
    points: int = 5
    samples: int = 64
    seed: int = 0
    maxiter: int = 30
    popsize: int = 10
    tol: float = 0.01
    include_base: bool = True


@dataclass(frozen=True)
class StudySpec:
    """A validated study. ``base_mapping`` is the base design's YAML mapping."""

    name: str
    source: str
    base: str
    base_mapping: dict
    region: dict
    orientations: tuple[float, ...]
    step: float
    method: str
    edge_points: int | None
    window: str
    parameters: tuple[Parameter, ...]
    objective: str
    constraints: Constraints
    search: Search
    batch_size: int
    #: Certified objective only: relative gap and time budget [s] of each design's bound.
    certify_gap: float = CERTIFY_GAP
    certify_seconds: float = CERTIFY_SECONDS
    #: Implausible values (field path: reason), e.g. orientations over 2π; see
    #: :func:`.spec.study_from_mapping`.
    warnings: tuple[str, ...] = ()

    @property
    def labels(self) -> list[str]:
        """Parameter column names, in spec order."""
        return [p.label for p in self.parameters]

    @property
    def certified(self) -> bool:
        """The objective is the certified bound: each design is also certified."""
        return self.objective == CERTIFIED_OBJECTIVE

    def study_hash(self) -> str:
        """Fingerprint of everything that changes a design's score (not the search or rules)."""
        payload = {
            "base": self.base_mapping,
            "region": self.region,
            "orientations": list(self.orientations),
            "step": self.step,
            "method": self.method,
            "edge_points": self.edge_points,
            "window": self.window,
            "parameters": [(p.label, p.kind, p.target) for p in self.parameters],
        }
        if self.certified:  # only then: the hash (and design ids) of other studies unchanged
            payload["certify"] = [self.certify_gap, self.certify_seconds]
        text = json.dumps(payload, sort_keys=True, default=float)
        return hashlib.sha1(text.encode()).hexdigest()[:12]


class FieldCheck(CoreFieldCheck):
    """The core's field checker, plus the integer and key checks a study spec needs."""

    def integer(self, value: Any, path: str, minimum: int) -> int | None:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            self.fail(path, f"must be an integer >= {minimum} (got {short_repr(value)})")
            return None
        return value

    def keys(self, data: Mapping, path: str, allowed: set[str]) -> None:
        for key in data:
            if key not in allowed:
                where = f"{path}.{key_text(key)}" if path else key_text(key)
                self.fail(where, f"unknown field (expected one of {', '.join(sorted(allowed))})")

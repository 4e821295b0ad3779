"""Reading nested mappings (YAML) with every problem recorded by its field path."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class FieldProblemsError(ValueError):
    """Problems found by a :class:`FieldCheck`: ``problems`` lists ``(field path, reason)``
    pairs, ``source`` names the input. Subclasses name what was read (:attr:`WHAT`)."""

    #: What was read, for the message ("robot design", "study spec").
    WHAT = "input"
    #: ``source`` when none is given.
    DEFAULT_SOURCE = "input"

    def __init__(self, problems: list[tuple[str, str]], source: str | None = None):
        self.problems = problems
        self.source = self.DEFAULT_SOURCE if source is None else source
        lines = "\n".join(f"  - {path}: {reason}" for path, reason in problems)
        count = len(problems)
        super().__init__(f"invalid {self.WHAT} ({self.source}), {count} problem(s):\n{lines}")

    def one_line(self) -> str:
        """All problems on one line, each led by its field path."""
        return "; ".join(f"{path}: {reason}" for path, reason in self.problems)


class FieldCheck:
    """Collects (field path, reason) problems while reading a nested mapping (a design, a study
    spec), so that every problem is reported at once."""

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

"""Reading nested mappings (YAML) with every problem recorded by its field path."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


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

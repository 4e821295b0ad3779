"""Reading nested mappings (YAML) with every problem recorded by its field path."""

from __future__ import annotations

import math
import re
import reprlib
from typing import Any

import numpy as np

#: Longest text :func:`short_repr` returns [characters].
MAX_REPR_CHARS = 80

_REPR = reprlib.Repr()  # Python 3.11's takes no keyword arguments
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother = 3, 40, 40
_REPR.maxdict = _REPR.maxlist = _REPR.maxtuple = _REPR.maxset = _REPR.maxfrozenset = 4


def short_repr(value: Any) -> str:
    """``repr(value)``, bounded: a few items per level, three levels, at most
    :data:`MAX_REPR_CHARS` characters. A user's structure may be huge (YAML aliases share one
    object many times over) or contain itself; a message must never print all of it."""
    text = _REPR.repr(value)
    return text if len(text) <= MAX_REPR_CHARS else text[: MAX_REPR_CHARS - 3] + "..."


def key_text(key: Any) -> str:
    """A mapping key as it appears in a field path: short strings as they are, anything else
    (a number, a long string, a structure) bounded like :func:`short_repr`."""
    if isinstance(key, str) and len(key) <= 40 and key.isprintable():
        return key
    return short_repr(key)


_LEG_PATH = re.compile(r"legs\[(\d+)\]")


def leg_note(path: str) -> str:
    """A field path as printed: ``legs[0].base`` becomes ``legs[0].base (leg 1)``. Field paths
    index lists from 0, as in the YAML; people and the results' messages count legs from 1."""
    found = _LEG_PATH.search(path)
    return f"{path} (leg {int(found.group(1)) + 1})" if found else path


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
        count = len(problems)
        if count == 1:  # one line, e.g. a file refused before it was parsed
            super().__init__(f"invalid {self.WHAT} ({self.source}): {self.one_line()}")
            return
        lines = "\n".join(f"  - {leg_note(path)}: {reason}" for path, reason in problems)
        super().__init__(f"invalid {self.WHAT} ({self.source}), {count} problem(s):\n{lines}")

    def one_line(self) -> str:
        """All problems on one line, each led by its field path."""
        return "; ".join(f"{leg_note(path)}: {reason}" for path, reason in self.problems)


class FieldCheck:
    """Collects (field path, reason) problems while reading a nested mapping (a design, a study
    spec), so that every problem is reported at once."""

    def __init__(self) -> None:
        self.problems: list[tuple[str, str]] = []

    def fail(self, path: str, reason: str) -> None:
        self.problems.append((path, reason))

    def number(self, value: Any, path: str, *, positive: bool = False) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(path, f"must be a number (got {short_repr(value)})")
            return None
        value = float(value)
        if not math.isfinite(value):
            self.fail(path, f"must be finite (got {short_repr(value)})")
            return None
        if positive and value <= 0.0:
            self.fail(path, f"must be positive (got {short_repr(value)})")
            return None
        return value

    def vector(self, value: Any, path: str, length: int = 2) -> np.ndarray | None:
        if not isinstance(value, list | tuple) or len(value) != length:
            self.fail(path, f"must be a list of {length} numbers (got {short_repr(value)})")
            return None
        items = [self.number(v, f"{path}[{k}]") for k, v in enumerate(value)]
        if any(item is None for item in items):
            return None
        return np.array(items, dtype=float)

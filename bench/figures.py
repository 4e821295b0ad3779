"""Shared by the bench scripts: one line per figure, timing and spreads over N runs."""

from __future__ import annotations

import contextlib
import os
import time

import numpy as np

failures: list[str] = []


def report(kind: str, text: str, passed: bool | None = None) -> None:
    """One figure per line; passed=None: informational."""
    verdict = "" if passed is None else ("  PASS" if passed else "  MISS")
    print(f"[{kind}] {text}{verdict}", flush=True)
    if passed is False:
        failures.append(f"{kind}: {text}")


def best_time(function, repeats: int):
    """Smallest wall time of ``repeats`` runs, and the last result."""
    best, result = float("inf"), None
    for _ in range(repeats):
        started = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - started)
    return best, result


def timed(function):
    """(wall time [s], result) of one call."""
    started = time.perf_counter()
    result = function()
    return time.perf_counter() - started, result


@contextlib.contextmanager
def kernel_threads(count: int):
    """The compiled kernel on ``count`` threads inside the block (``PARERR_THREADS``), as it
    was after it."""
    previous = os.environ.get("PARERR_THREADS")
    os.environ["PARERR_THREADS"] = str(count)
    try:
        yield
    finally:
        if previous is None:
            del os.environ["PARERR_THREADS"]
        else:
            os.environ["PARERR_THREADS"] = previous


def spread(values, spec: str = ",.0f", unit: str = "") -> str:
    """min / median / max of values."""
    values = np.asarray(values, dtype=float)
    low, mid, high = values.min(), float(np.median(values)), values.max()
    return f"{mid:{spec}}{unit} (min {low:{spec}}, max {high:{spec}})"


def agreement(result, reference: np.ndarray, where) -> float:
    """Largest relative difference of both maxima of ``result`` at ``where`` from
    ``reference`` (n, 2)."""
    return max(
        relative_difference(result.max_position_error[where], reference[:, 0]),
        relative_difference(result.max_orientation_error[where], reference[:, 1]),
    )


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.abs(b)))

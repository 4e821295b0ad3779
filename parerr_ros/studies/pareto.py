"""Pareto front of worst position error vs worst orientation error, and its picture."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def pareto_front(position: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points when minimising both, sorted by position.

    Args:
        position: (N,) [m]; orientation: (N,) [rad]. Non-finite points are never on the front.
    Returns:
        (K,) indices into the inputs. A point is dominated if another is no worse in both and
        better in one; of exact duplicates only the first is kept.
    """
    position = np.asarray(position, dtype=float)
    orientation = np.asarray(orientation, dtype=float)
    finite = np.flatnonzero(np.isfinite(position) & np.isfinite(orientation))
    order = finite[np.lexsort((orientation[finite], position[finite]))]
    front, best = [], math.inf
    for index in order:
        if orientation[index] < best:
            front.append(int(index))
            best = orientation[index]
    return np.array(front, dtype=int)


def front_rows(rows: list[dict]) -> list[dict]:
    """The Pareto-optimal rows among feasible rows (among all scored rows if none is)."""
    pool = [row for row in rows if row["feasible"]] or [r for r in rows if r["status"] == "ok"]
    if not pool:
        return []
    indices = pareto_front(
        np.array([row["worst_position_error"] for row in pool]),
        np.array([row["worst_orientation_error"] for row in pool]),
    )
    return [pool[i] for i in indices]


def save_pareto_png(
    rows: list[dict], path: Path, title: str, best_id: str | None, base_id: str | None
) -> Path:
    """Scatter of every scored design, feasible ones highlighted, the front as a line.

    Axes: worst max position error [µm] and worst max orientation error [10⁻³ deg], framed
    on the Pareto front and the base design.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def xy(selection: list[dict]) -> tuple[np.ndarray, np.ndarray]:
        x = np.array([row["worst_position_error"] for row in selection], dtype=float) * 1e6
        y = np.degrees([row["worst_orientation_error"] for row in selection]) * 1e3
        return x, np.asarray(y, dtype=float)

    scored = [row for row in rows if row["status"] == "ok"]
    feasible = [row for row in scored if row["feasible"]]
    front = front_rows(rows)
    figure, axes = plt.subplots(figsize=(7.0, 5.0), dpi=120)
    if scored:
        axes.scatter(
            *xy(scored), s=10, color="0.75", label=f"infeasible ({len(scored) - len(feasible)})"
        )
    if feasible:
        axes.scatter(*xy(feasible), s=14, color="tab:blue", label=f"feasible ({len(feasible)})")
    if front:
        axes.plot(
            *xy(front), "-o", color="tab:red", ms=4, lw=1.2, label=f"Pareto front ({len(front)})"
        )
    for identifier, marker, text in ((base_id, "s", "base design"), (best_id, "*", "best")):
        match = [row for row in scored if row["design_id"] == identifier]
        if match:
            axes.scatter(
                *xy(match), s=140, marker=marker, facecolor="none", edgecolor="k", label=text
            )
    focus = front + [row for row in scored if row["design_id"] == base_id]
    if focus:  # frame the front and the base design; far-off designs would squash them
        x, y = xy(focus)
        outside = np.zeros(len(scored), dtype=bool)
        for limits, values, every in (
            (axes.set_xlim, x, xy(scored)[0]),
            (axes.set_ylim, y, xy(scored)[1]),
        ):
            low, high = float(np.nanmin(values)), float(np.nanmax(values))
            pad = 0.25 * (high - low) or 0.05 * abs(high) or 1.0
            limits(low - pad, high + pad)
            outside |= (every < low - pad) | (every > high + pad)
        title = f"{title} ({int(outside.sum())} outside this frame)"
    axes.set_xlabel("worst max position error over the workspace [µm]")
    axes.set_ylabel("worst max orientation error [10⁻³ deg]")
    axes.set_title(title)
    axes.grid(True, alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
    return path

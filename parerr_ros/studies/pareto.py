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


#: Ratio of the largest to the smallest value of an objective beyond which its axis is
#: logarithmic: a few far-off designs would otherwise squash the front into a corner.
LOG_SPAN = 10.0


def save_pareto_png(
    rows: list[dict], path: Path, title: str, best_id: str | None, base_id: str | None
) -> Path:
    """:func:`pareto_figure` written to ``path`` (PNG)."""
    figure = pareto_figure(rows, title, best_id, base_id)
    figure.savefig(path)
    return path


def pareto_figure(rows: list[dict], title: str, best_id: str | None, base_id: str | None):
    """Every scored design, the Pareto front, dominated feasible and infeasible designs apart.

    Axes: worst max position error [µm] and worst max orientation error [10⁻³ deg], framed on
    every scored design (none is left outside; an axis is logarithmic when its values span
    more than :data:`LOG_SPAN` times), with no offset on the tick labels (an offset
    such as "+5.729" made a constant look like a spread); an objective that is the same for
    every design is said so on the picture. Designs whose objectives coincide are drawn once,
    with their count ("×3") beside the marker.

    Returns:
        a matplotlib ``Figure`` (no pyplot state): ``figure.axes[0]`` is the plot.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter

    def xy(selection: list[dict]) -> tuple[np.ndarray, np.ndarray]:
        x = np.array([row["worst_position_error"] for row in selection], dtype=float) * 1e6
        y = np.degrees(np.array([row["worst_orientation_error"] for row in selection], float))
        return x, y * 1e3

    scored = [row for row in rows if row["status"] == "ok"]
    front = front_rows(rows)
    on_front = {row["design_id"] for row in front}
    feasible = [row for row in scored if row["feasible"] and row["design_id"] not in on_front]
    infeasible = [row for row in scored if not row["feasible"] and row["design_id"] not in on_front]
    figure = Figure(figsize=(7.0, 5.0), dpi=120, layout="constrained")
    axes = figure.subplots()
    if infeasible:
        axes.scatter(
            *xy(infeasible), s=22, color="0.72", edgecolor="0.35", linewidth=0.5, zorder=2,
            label=f"infeasible ({len(infeasible)})",
        )  # fmt: skip
    if feasible:
        axes.scatter(
            *xy(feasible), s=30, color="tab:blue", edgecolor="k", linewidth=0.5, zorder=3,
            label=f"dominated, feasible ({len(feasible)})",
        )  # fmt: skip
    if front:
        what = "feasible" if any(row["feasible"] for row in front) else "none feasible: all"
        axes.plot(
            *xy(front), "-o", color="tab:red", ms=6, mec="k", mew=0.5, lw=1.2, zorder=4,
            label=f"Pareto front ({len(front)}, {what})",
        )  # fmt: skip
    for identifier, marker, text in ((base_id, "s", "base design"), (best_id, "*", "best")):
        match = [row for row in scored if row["design_id"] == identifier]
        if match:
            axes.scatter(
                *xy(match), s=160, marker=marker, facecolor="none", edgecolor="k", zorder=5,
                label=text,
            )  # fmt: skip
    notes = []
    if scored:
        x, y = xy(scored)
        _label_coincident(axes, x, y)
        for name, values, set_limits, set_scale, axis in (
            ("position", x, axes.set_xlim, axes.set_xscale, "x"),
            ("orientation", y, axes.set_ylim, axes.set_yscale, "y"),
        ):
            low, high = float(np.nanmin(values)), float(np.nanmax(values))
            if low > 0.0 and high > LOG_SPAN * low:  # far-off designs would squash the front
                set_scale("log")
                set_limits(low / 1.25, high * 1.25)
                plain = FuncFormatter(lambda value, _position: f"{value:g}")
                getattr(axes, f"{axis}axis").set_major_formatter(plain)
                getattr(axes, f"{axis}axis").set_minor_formatter(plain)
                continue
            axes.ticklabel_format(axis=axis, useOffset=False)
            if high - low <= 1e-9 * max(abs(high), 1e-300):
                pad = 0.05 * abs(high) or 1.0
                unit = "µm" if name == "position" else "10⁻³ deg"
                notes.append(
                    f"worst max {name} error is the same for every design ({high:.6g} {unit})"
                )
            else:
                pad = 0.08 * (high - low)
            set_limits(low - pad, high + pad)
    for k, note in enumerate(notes):
        axes.text(
            0.02, 0.02 + 0.06 * k, note, transform=axes.transAxes, fontsize=8, va="bottom",
            bbox=dict(boxstyle="round", facecolor="white", alpha=0.85),
        )  # fmt: skip
    axes.set_xlabel("worst max position error over the workspace [µm]")
    axes.set_ylabel("worst max orientation error [10⁻³ deg]")
    axes.set_title(f"{title} (all {len(scored)} scored designs shown)", fontsize=10)
    axes.grid(True, alpha=0.3)
    figure.legend(fontsize=8, loc="outside lower center", ncol=3)  # never over a design
    return figure


def _label_coincident(axes, x: np.ndarray, y: np.ndarray) -> None:
    """Write "×n" beside each point that n > 1 designs share (to 1e-9 relative)."""
    finite = np.isfinite(x) & np.isfinite(y)
    keys = np.column_stack([x[finite], y[finite]])
    scale = np.maximum(np.abs(keys).max(axis=0), 1e-300) if len(keys) else 1.0
    rounded = np.round(keys / scale, 9)
    groups, first, counts = np.unique(rounded, axis=0, return_index=True, return_counts=True)
    for index, count in zip(first, counts, strict=True):
        if count > 1:
            axes.annotate(
                f"×{count}", (keys[index, 0], keys[index, 1]), xytext=(5, 4),
                textcoords="offset points", fontsize=8, zorder=6,
            )  # fmt: skip

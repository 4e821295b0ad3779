"""The exact maxima beside the first-order estimate (eq. 1), its relative error and dexterity."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib import colors, ticker
from matplotlib.figure import Figure

from parerr_ros.accuracy import RobotDesign, units
from parerr_ros.maps import IndexMap

from . import _style as style
from .layout import FigureLayout, save_figure


def save_compare_png(
    imap: IndexMap, design: RobotDesign, path: str | Path, *, dpi: int = 90
) -> FigureLayout:
    """Exact maxima, first-order estimate (eq. 1), its relative error and dexterity.

    Row 1: position error (exact, first order, relative error) and the dexterity map; row 2:
    the same for the orientation error, and a scatter plot of the exact maximum position error
    against dexterity over all analysable poses. Exact and first-order panels share levels.
    Panels in the layout: ``exact_position``, ``first_order_position``, ``relative_position``,
    ``dexterity``, ``exact_orientation``, ``first_order_orientation``,
    ``relative_orientation``, ``scatter``.
    """
    fig = Figure(figsize=(22.0, 10.5), dpi=dpi, layout="constrained")
    grid_axes = fig.subplots(2, 4)
    loci = style.singular_loci(design, imap.phi)
    ok = imap.ok
    axes, bars = {}, {}

    def masked(grid):
        return np.where(ok, grid, np.nan)

    rows = (
        (
            "position",
            units.micrometres(masked(imap.max_position_error)),
            units.micrometres(masked(imap.first_order_position)),
            masked(imap.relative_position_error) * 100.0,
            style.POSITION_CMAP,
            "µm",
        ),
        (
            "orientation",
            units.degrees(masked(imap.max_orientation_error)),
            units.degrees(masked(imap.first_order_orientation)),
            masked(imap.relative_orientation_error) * 100.0,
            style.ORIENTATION_CMAP,
            "deg",
        ),
    )
    for row, (name, exact, first, relative, cmap, unit) in enumerate(rows):
        shared = style.contour_levels(
            np.concatenate([exact[np.isfinite(exact)], first[np.isfinite(first)]])
        )
        rel_grid, rel_levels, rel_cmap, rel_label = _relative_panel(relative)
        label = f"max {name} error [{unit}]"
        panels = (
            (f"exact_{name}", exact, f"exact max {name} error", label, shared, cmap),
            (f"first_order_{name}", first, "first-order estimate (eq. 1)", label, shared, cmap),
            (
                f"relative_{name}",
                rel_grid,
                f"relative error of eq. 1, {name}",
                rel_label,
                rel_levels,
                rel_cmap,
            ),
        )
        for col, (key, grid, title, label, levels, colormap) in enumerate(panels):
            ax = grid_axes[row, col]
            style.setup_axes(ax, design, title)
            bar = style.filled_map(fig, ax, imap.xs, imap.ys, grid, colormap, label, levels)
            if bar is not None:
                bars[key] = bar
            style.draw_loci(ax, loci)
            style.draw_status(ax, imap.xs, imap.ys, imap.status)
            axes[key] = ax

    ax = grid_axes[0, 3]
    style.setup_axes(ax, design, "dexterity 1/cond(J_h)")
    dexterity = masked(imap.dexterity)
    bar = style.filled_map(
        fig,
        ax,
        imap.xs,
        imap.ys,
        dexterity,
        style.DEXTERITY_CMAP,
        "dexterity [1]",
        style.contour_levels(dexterity, allow_log=False),  # dexterity lives in [0, 1]: linear bands
    )
    if bar is not None:
        bars["dexterity"] = bar
    style.draw_loci(ax, loci)
    axes["dexterity"] = ax
    axes["scatter"] = _scatter(grid_axes[1, 3], imap)

    proxies = style.legend_proxies(loci)
    fig.legend(handles=proxies, loc="outside lower center", ncol=len(proxies), fontsize=9)
    subtitle = (
        f"classic indices vs exact local maxima (J homogenised with L = "
        f"{units.millimetres_text(imap.characteristic_length, '.3g')})"
    )
    fig.suptitle(style.figure_title(design, imap.phi, subtitle), fontsize=13)
    return save_figure(fig, path, axes, bars)


def _relative_panel(relative: np.ndarray):
    """What to draw for a relative error (first order - exact) / exact given in %.

    When eq. 1 errs in one direction only (the usual case), the magnitude is drawn on a
    sequential colour map, logarithmic when it spans more than a decade, so the small errors
    in the middle of the workspace are not washed out by the large ones near singularities;
    with both signs present, a symmetric diverging map centred on 0.
    Returns (grid, (levels, norm, log), colour map, colour-bar label).
    """
    finite = relative[np.isfinite(relative)]
    top = float(np.max(np.abs(finite))) if finite.size else 0.0
    noise = 1e-6 * top  # relative differences this small are rounding, not a sign
    under, over = bool(np.any(finite < -noise)), bool(np.any(finite > noise))
    if top > 0.0 and under != over:
        magnitude = np.abs(relative)
        floor = top * 1e-4
        magnitude = np.where(np.isfinite(relative), np.maximum(magnitude, floor), np.nan)
        direction = "under" if under else "over"
        cmap = _truncated("Blues" if under else "Reds")
        return (
            magnitude,
            style.contour_levels(magnitude),
            cmap,
            f"eq. 1 {direction}-estimates by [%]",
        )
    top = top or 1e-12
    norm = colors.Normalize(vmin=-top, vmax=top)
    levels = style.with_ends(
        ticker.MaxNLocator(nbins=10, symmetric=True).tick_values(-top, top), norm
    )
    spec = (levels, norm, False)
    return relative, spec, style.RELATIVE_CMAP, "(first order − exact) / exact [%]"


def _truncated(name: str, start: float = 0.2) -> colors.Colormap:
    """A sequential colour map without its near-white end, so the smallest values stay
    distinguishable from the white background outside the workspace."""
    base = matplotlib.colormaps[name]
    return colors.LinearSegmentedColormap.from_list(
        f"{name}_from_{start:g}", base(np.linspace(start, 1.0, 256))
    )


def _scatter(ax, imap: IndexMap):
    ok = imap.ok & np.isfinite(imap.dexterity) & np.isfinite(imap.max_position_error)
    dexterity = imap.dexterity[ok]
    position = units.micrometres(imap.max_position_error[ok])
    orientation = units.degrees(imap.max_orientation_error[ok])
    if dexterity.size:
        points = ax.scatter(
            dexterity, position, c=orientation, cmap=style.ORIENTATION_CMAP, s=6, linewidths=0
        )
        bar = ax.figure.colorbar(points, ax=ax, shrink=0.85, pad=0.02)
        bar.set_label("max orientation error [deg]", fontsize=10)
        if position.min() > 0 and position.max() / position.min() > 10.0:
            ax.set_yscale("log")
    ax.set_xlabel("dexterity 1/cond(J_h) [1]")
    ax.set_ylabel("exact max position error [µm]")
    ax.set_title("does dexterity predict accuracy? (one dot per pose)", fontsize=11)
    ax.grid(True, linewidth=0.3, alpha=0.5)
    return ax

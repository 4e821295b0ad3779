"""Contour maps of the local maximum errors (the paper's Figs. 10, 11, 15, 16)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from parerr_ros.accuracy import RobotDesign, Status, units
from parerr_ros.maps import OUTSIDE, ErrorMap

from . import _style as style
from .layout import FigureLayout, save_figure


def save_map_png(
    error_map: ErrorMap, design: RobotDesign, path: str | Path, *, dpi: int = 110
) -> FigureLayout:
    """Contour maps of both local maximum errors side by side (paper Figs. 10, 11, 15, 16).

    Args:
        error_map: the grids (SI units); only xs, ys, phi, status and the two error grids are
            used, so a map rebuilt from a ROS response works as well.
        design: the robot (workspace, singular loci, eps for the title).
        path: PNG file to write.
    Returns:
        the picture's size and the pixel boxes of the ``position`` and ``orientation`` panels.
    """
    fig = Figure(figsize=(14.0, 6.6), dpi=dpi, layout="constrained")
    axes = fig.subplots(1, 2)
    loci = style.singular_loci(design, error_map.phi)
    ok = error_map.status == Status.OK
    position = units.micrometres(np.where(ok, error_map.max_position_error, np.nan))
    orientation = units.degrees(np.where(ok, error_map.max_orientation_error, np.nan))
    bars = {}
    for ax, name, grid, cmap, label, title in (
        (axes[0], "position", position, style.POSITION_CMAP, "max position error [µm]", "position"),
        (
            axes[1],
            "orientation",
            orientation,
            style.ORIENTATION_CMAP,
            "max orientation error [deg]",
            "orientation",
        ),
    ):
        style.setup_axes(ax, design, f"local maximum {title} error")
        bar = style.filled_map(fig, ax, error_map.xs, error_map.ys, grid, cmap, label)
        if bar is not None:
            bars[name] = bar
        style.draw_loci(ax, loci)
        status_proxies = style.draw_status(ax, error_map.xs, error_map.ys, error_map.status)
    proxies = style.legend_proxies(loci) + status_proxies
    fig.legend(handles=proxies, loc="outside lower center", ncol=min(len(proxies), 5), fontsize=9)
    fig.suptitle(style.figure_title(design, error_map.phi, _map_subtitle(error_map)), fontsize=12)
    return save_figure(fig, path, dict(zip(("position", "orientation"), axes, strict=True)), bars)


def _map_subtitle(error_map: ErrorMap) -> str:
    inside = error_map.status != OUTSIDE
    ok = error_map.status == Status.OK
    step = (
        f", grid step {units.millimetres_text(error_map.xs[1] - error_map.xs[0], '.3g')}"
        if len(error_map.xs) > 1
        else ""
    )
    return (
        f"exact local maximum errors (method {error_map.method}{step}, "
        f"{int(ok.sum())} of {int(inside.sum())} poses analysable)"
    )

"""Pictures of error maps and of the classic-index comparison (matplotlib, Agg backend).

The only module that imports matplotlib. Figures are built with :class:`matplotlib.figure.Figure`
directly (no pyplot state), so the functions are safe to call from a long-running process such
as the ROS node's CLI client.

* :func:`save_map_png` draws the paper's Figs. 10, 11, 15, 16: contour maps of the local
  maximum position error [µm] and orientation error [deg], with the workspace boundary, the
  Type 2 singular loci, Type 1 loci/points and the poses that could not be analysed.
* :func:`save_compare_png` draws the exact maxima next to the first-order estimate (eq. 1), its
  relative error, and the dexterity map with a dexterity-vs-error scatter plot.

Both return a :class:`FigureLayout` (pixel boxes of the panels) so tests and callers can find
regions of the picture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib import colors, ticker  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from .accuracy.analysis import Status  # noqa: E402
from .accuracy.design import RobotDesign  # noqa: E402
from .accuracy.errormap import OUTSIDE, ErrorMap  # noqa: E402
from .accuracy.indices import IndexMap, singularity_grids, type1_points  # noqa: E402

#: Grid points per axis of the field whose zero contours are the singular loci.
LOCI_RESOLUTION = 501
#: Fraction of the workspace size added on each side of the plotted area.
MARGIN = 0.12
#: Level of the Type 1 contours on the |measure| field (0 where the leg cannot reach).
TYPE1_LEVEL = 1e-6

POSITION_CMAP = "viridis"
ORIENTATION_CMAP = "magma"
DEXTERITY_CMAP = "cividis"
RELATIVE_CMAP = "RdBu_r"

_STATUS_STYLE = {
    Status.UNREACHABLE: dict(marker="x", color="0.45", label="unreachable pose"),
    Status.SINGULAR: dict(marker="x", color="crimson", label="too close to a singularity"),
    Status.NO_CONVERGENCE: dict(marker="+", color="black", label="no convergence"),
    Status.INVALID: dict(marker="+", color="0.3", label="invalid pose"),
}
_TYPE2_STYLE = dict(colors="red", linewidths=1.8, linestyles="solid")
_TYPE1_STYLE = dict(colors="darkorange", linewidths=1.6, linestyles="dashed")


# ---------------------------------------------------------------------------- layout info


@dataclass
class PanelLayout:
    """Where one map panel is in the PNG. Pixels, origin top-left; limits in mm."""

    bbox: tuple[float, float, float, float]  # left, top, right, bottom [px]
    xlim: tuple[float, float]
    ylim: tuple[float, float]

    def pixel(self, x: float, y: float) -> tuple[int, int]:
        """(column, row) of the data point (x, y) given in m."""
        left, top, right, bottom = self.bbox
        fx = (x * 1e3 - self.xlim[0]) / (self.xlim[1] - self.xlim[0])
        fy = (y * 1e3 - self.ylim[0]) / (self.ylim[1] - self.ylim[0])
        return int(round(left + fx * (right - left))), int(round(bottom - fy * (bottom - top)))


@dataclass
class FigureLayout:
    """Size of a written PNG and the pixel boxes of its panels and colour bars."""

    path: Path
    width: int
    height: int
    panels: dict[str, PanelLayout] = field(default_factory=dict)
    colorbars: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)


def _pixel_box(fig: Figure, artist) -> tuple[float, float, float, float]:
    box = artist.get_window_extent()
    height = fig.bbox.height
    return (box.x0, height - box.y1, box.x1, height - box.y0)


def _layout(fig: Figure, path: Path, axes: dict, colorbars: dict) -> FigureLayout:
    width, height = (int(round(v)) for v in fig.bbox.size)
    layout = FigureLayout(path=Path(path), width=width, height=height)
    for name, ax in axes.items():
        layout.panels[name] = PanelLayout(
            bbox=_pixel_box(fig, ax), xlim=tuple(ax.get_xlim()), ylim=tuple(ax.get_ylim())
        )
    for name, bar in colorbars.items():
        layout.colorbars[name] = _pixel_box(fig, bar.ax)
    return layout


# ---------------------------------------------------------------------------- text


def eps_text(design: RobotDesign) -> str:
    """The joint-error bound with its unit, e.g. ``10 µm`` or ``200 µrad (0.0115°)``."""
    parts = []
    for eps, unit in zip(design.eps, design.joint_units, strict=True):
        if unit == "m":
            parts.append(f"{eps * 1e6:.4g} µm")
        else:
            parts.append(f"{eps * 1e6:.4g} µrad ({math.degrees(eps):.3g}°)")
    return parts[0] if len(set(parts)) == 1 else ", ".join(parts)


def _title(design: RobotDesign, phi: float, what: str) -> str:
    return (
        f"{design.name} ({design.kind_label}): {what}\n"
        f"φ = {math.degrees(phi):.4g}°,  ε = {eps_text(design)} on each actuated joint"
    )


# ---------------------------------------------------------------------------- pieces


def _view_limits(design: RobotDesign) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left and upper-right corners of the plotted area [m]."""
    lower, upper = design.workspace.bounds()
    pad = MARGIN * float(np.max(upper - lower))
    return lower - pad, upper + pad


def _workspace_patch(design: RobotDesign):
    workspace = design.workspace
    style = dict(fill=False, edgecolor="black", linewidth=1.4, zorder=5)
    if workspace.kind == "disk":
        return Circle(tuple(workspace.center * 1e3), workspace.radius * 1e3, **style)
    if workspace.kind == "rectangle":
        size = (workspace.upper - workspace.lower) * 1e3
        return Rectangle(tuple(workspace.lower * 1e3), size[0], size[1], **style)
    return Polygon(workspace.vertices * 1e3, closed=True, **style)


@dataclass
class _Loci:
    xs: np.ndarray  # mm
    ys: np.ndarray  # mm
    type2: np.ndarray
    type1: np.ndarray
    points: np.ndarray  # mm, (K, 2)

    @property
    def has_type2(self) -> bool:
        finite = self.type2[np.isfinite(self.type2)]
        return finite.size > 0 and finite.min() < 0.0 < finite.max()

    def type1_legs(self) -> list[int]:
        return [
            leg
            for leg in range(self.type1.shape[-1])
            if (self.type1[..., leg] <= TYPE1_LEVEL).any()
            and (self.type1[..., leg] > TYPE1_LEVEL).any()
        ]


def _loci(design: RobotDesign, phi: float) -> _Loci:
    lower, upper = _view_limits(design)
    xs = np.linspace(lower[0], upper[0], LOCI_RESOLUTION)
    ys = np.linspace(lower[1], upper[1], LOCI_RESOLUTION)
    type2, type1 = singularity_grids(design, phi, xs, ys)
    points = type1_points(design, phi)
    inside_view = np.all((points >= lower) & (points <= upper), axis=1)
    return _Loci(xs * 1e3, ys * 1e3, type2, type1, points[inside_view] * 1e3)


def _draw_loci(ax, loci: _Loci) -> None:
    if loci.has_type2:
        ax.contour(loci.xs, loci.ys, loci.type2, levels=[0.0], zorder=6, **_TYPE2_STYLE)
    for leg in loci.type1_legs():
        ax.contour(
            loci.xs, loci.ys, loci.type1[..., leg], levels=[TYPE1_LEVEL], zorder=6, **_TYPE1_STYLE
        )
    if len(loci.points):
        ax.plot(
            loci.points[:, 0],
            loci.points[:, 1],
            linestyle="none",
            marker="*",
            markersize=13,
            markerfacecolor="yellow",
            markeredgecolor="black",
            zorder=8,
        )


def _draw_status(ax, xs: np.ndarray, ys: np.ndarray, status: np.ndarray) -> list:
    """Marks the nodes inside the workspace that could not be analysed; returns legend proxies."""
    proxies = []
    for value, style in _STATUS_STYLE.items():
        rows, cols = np.nonzero(status == value)
        if not rows.size:
            continue
        ax.plot(
            xs[cols] * 1e3,
            ys[rows] * 1e3,
            linestyle="none",
            marker=style["marker"],
            color=style["color"],
            markersize=4,
            markeredgewidth=1.0,
            zorder=7,
        )
        proxies.append(
            Line2D(
                [],
                [],
                linestyle="none",
                marker=style["marker"],
                color=style["color"],
                label=f"{style['label']} ({rows.size})",
            )
        )
    return proxies


def _legend_proxies(loci: _Loci) -> list:
    proxies = [Line2D([], [], color="black", linewidth=1.4, label="workspace boundary")]
    type2_label = "Type 2 singularity" + ("" if loci.has_type2 else " (none in view)")
    proxies.append(Line2D([], [], color="red", linewidth=1.8, label=type2_label))
    legs = loci.type1_legs()
    if legs:
        label = "Type 1 singularity (leg " + ", ".join(str(leg + 1) for leg in legs) + ")"
        proxies.append(Line2D([], [], color="darkorange", linestyle="--", label=label))
    if len(loci.points):
        proxies.append(
            Line2D(
                [],
                [],
                linestyle="none",
                marker="*",
                markersize=11,
                markerfacecolor="yellow",
                markeredgecolor="black",
                label="Type 1 points (A_i = B_i)",
            )
        )
    if not legs and not len(loci.points):
        proxies.append(
            Line2D([], [], color="darkorange", linestyle="--", label="Type 1 (none in view)")
        )
    return proxies


def _levels(
    values: np.ndarray, count: int = 12, allow_log: bool = True
) -> tuple[np.ndarray, colors.Normalize, bool]:
    """Contour levels and a norm: logarithmic when the values span more than a decade."""
    finite = values[np.isfinite(values)]
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if high <= low:
        pad = abs(low) * 1e-3 or 1e-12
        low, high = low - pad, high + pad
    if allow_log and low > 0.0 and high / low > 10.0:
        subs = (1.0, 1.5, 2.0, 3.0, 5.0, 7.0) if high / low <= 100.0 else (1.0, 2.0, 5.0)
        locator = ticker.LogLocator(base=10.0, subs=subs)
        norm = colors.LogNorm(vmin=low, vmax=high)
        return _with_ends(locator.tick_values(low, high), norm), norm, True
    norm = colors.Normalize(vmin=low, vmax=high)
    return _with_ends(ticker.MaxNLocator(nbins=count).tick_values(low, high), norm), norm, False


def _with_ends(levels: np.ndarray, norm: colors.Normalize, gap: float = 0.05) -> np.ndarray:
    """Inner levels plus the data's min and max; inner levels closer than ``gap`` (fraction of
    the colour scale) to an end are dropped so end labels do not collide."""
    fraction = np.asarray(norm(levels), dtype=float)
    inner = levels[(fraction > gap) & (fraction < 1.0 - gap)]
    return np.unique(np.concatenate([[norm.vmin], inner, [norm.vmax]]))


def _filled_map(fig, ax, xs, ys, grid, cmap, label, levels=None):
    """Filled contours, labelled contour lines and a labelled colour bar; returns the bar."""
    x_mm, y_mm = xs * 1e3, ys * 1e3
    if levels is None:
        levels, norm, log = _levels(grid)
    else:
        levels, norm, log = levels
        # A norm shared by two colour bars would reset the other bar's ticks when it changes.
        norm = type(norm)(vmin=norm.vmin, vmax=norm.vmax)
    finite = np.isfinite(grid)
    bar = None
    if finite.sum() >= 4 and len(x_mm) > 1 and len(y_mm) > 1:
        filled = ax.contourf(x_mm, y_mm, grid, levels=levels, norm=norm, cmap=cmap, zorder=1)
        inner = levels[1:-1]
        if inner.size:
            lines = ax.contour(
                x_mm, y_mm, grid, levels=inner, colors="black", linewidths=0.5, alpha=0.7, zorder=2
            )
            ax.clabel(lines, lines.levels[::2], inline=True, fontsize=7, fmt=_label_format(inner))
        bar = fig.colorbar(filled, ax=ax, shrink=0.85, pad=0.02)
        if log or len(levels) <= 16:
            bar.ax.yaxis.set_major_locator(ticker.FixedLocator(levels))
        bar.ax.yaxis.set_major_formatter(ticker.FuncFormatter(_label_format(levels)))
        bar.ax.yaxis.set_minor_locator(ticker.NullLocator())
        bar.set_label(label, fontsize=10)
    elif finite.any():
        # Too few nodes for contours: show the values as coloured points.
        rows, cols = np.nonzero(finite)
        points = ax.scatter(
            x_mm[cols], y_mm[rows], c=grid[rows, cols], cmap=cmap, norm=norm, s=30, zorder=3
        )
        bar = fig.colorbar(points, ax=ax, shrink=0.85, pad=0.02)
        bar.set_label(label, fontsize=10)
    else:
        ax.text(0.5, 0.5, "no analysable pose", transform=ax.transAxes, ha="center", va="center")
    return bar


def _label_format(levels: np.ndarray):
    """A formatter with enough significant digits to tell neighbouring levels apart.

    Plain decimals (no exponent) between 1e-4 and 1e5, e.g. 2953, 66.7, 0.0286.
    """
    levels = np.asarray(levels, dtype=float)
    digits = 3
    if levels.size > 1:
        gaps = np.diff(np.sort(levels))
        spread = np.min(gaps / np.maximum(np.abs(np.sort(levels)[1:]), 1e-300))
        if spread > 0:
            digits = int(np.clip(math.ceil(-math.log10(spread)) + 1, 2, 7))

    def format_value(value, _position=None):
        magnitude = abs(value)
        if value == 0 or not 1e-4 <= magnitude < 1e5:
            return f"{value:.{digits}g}"
        decimals = max(0, digits - 1 - math.floor(math.log10(magnitude)))
        return f"{value:.{decimals}f}"

    return format_value


def _setup_axes(ax, design: RobotDesign, title: str) -> None:
    lower, upper = _view_limits(design)
    ax.set_xlim(lower[0] * 1e3, upper[0] * 1e3)
    ax.set_ylim(lower[1] * 1e3, upper[1] * 1e3)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title, fontsize=11)
    ax.add_patch(_workspace_patch(design))
    ax.grid(True, linewidth=0.3, alpha=0.4, zorder=0)


# ---------------------------------------------------------------------------- figures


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
    loci = _loci(design, error_map.phi)
    ok = error_map.status == Status.OK
    position = np.where(ok, error_map.max_position_error, np.nan) * 1e6
    orientation = np.degrees(np.where(ok, error_map.max_orientation_error, np.nan))
    bars = {}
    for ax, name, grid, cmap, label, title in (
        (axes[0], "position", position, POSITION_CMAP, "max position error [µm]", "position"),
        (
            axes[1],
            "orientation",
            orientation,
            ORIENTATION_CMAP,
            "max orientation error [deg]",
            "orientation",
        ),
    ):
        _setup_axes(ax, design, f"local maximum {title} error")
        bar = _filled_map(fig, ax, error_map.xs, error_map.ys, grid, cmap, label)
        if bar is not None:
            bars[name] = bar
        _draw_loci(ax, loci)
        status_proxies = _draw_status(ax, error_map.xs, error_map.ys, error_map.status)
    proxies = _legend_proxies(loci) + status_proxies
    fig.legend(handles=proxies, loc="outside lower center", ncol=min(len(proxies), 5), fontsize=9)
    fig.suptitle(_title(design, error_map.phi, _map_subtitle(error_map)), fontsize=12)
    return _save(fig, path, dict(zip(("position", "orientation"), axes, strict=True)), bars)


def _map_subtitle(error_map: ErrorMap) -> str:
    inside = error_map.status != OUTSIDE
    ok = error_map.status == Status.OK
    step = (
        f", grid step {(error_map.xs[1] - error_map.xs[0]) * 1e3:.3g} mm"
        if len(error_map.xs) > 1
        else ""
    )
    return (
        f"exact local maximum errors (method {error_map.method}{step}, "
        f"{int(ok.sum())} of {int(inside.sum())} poses analysable)"
    )


def _save(fig: Figure, path, axes: dict, bars: dict) -> FigureLayout:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=fig.dpi, format="png")
    return _layout(fig, path, axes, bars)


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
    loci = _loci(design, imap.phi)
    ok = imap.ok
    axes, bars = {}, {}

    def masked(grid, scale=1.0):
        return np.where(ok, grid, np.nan) * scale

    rows = (
        (
            "position",
            masked(imap.max_position_error, 1e6),
            masked(imap.first_order_position, 1e6),
            masked(imap.relative_position_error, 100.0),
            POSITION_CMAP,
            "µm",
        ),
        (
            "orientation",
            np.degrees(masked(imap.max_orientation_error)),
            np.degrees(masked(imap.first_order_orientation)),
            masked(imap.relative_orientation_error, 100.0),
            ORIENTATION_CMAP,
            "deg",
        ),
    )
    for row, (name, exact, first, relative, cmap, unit) in enumerate(rows):
        shared = _levels(np.concatenate([exact[np.isfinite(exact)], first[np.isfinite(first)]]))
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
            _setup_axes(ax, design, title)
            bar = _filled_map(fig, ax, imap.xs, imap.ys, grid, colormap, label, levels)
            if bar is not None:
                bars[key] = bar
            _draw_loci(ax, loci)
            _draw_status(ax, imap.xs, imap.ys, imap.status)
            axes[key] = ax

    ax = grid_axes[0, 3]
    _setup_axes(ax, design, "dexterity 1/cond(J_h)")
    dexterity = masked(imap.dexterity)
    bar = _filled_map(
        fig,
        ax,
        imap.xs,
        imap.ys,
        dexterity,
        DEXTERITY_CMAP,
        "dexterity [1]",
        _levels(dexterity, allow_log=False),  # dexterity lives in [0, 1]: linear bands
    )
    if bar is not None:
        bars["dexterity"] = bar
    _draw_loci(ax, loci)
    axes["dexterity"] = ax
    axes["scatter"] = _scatter(grid_axes[1, 3], imap)

    proxies = _legend_proxies(loci)
    fig.legend(handles=proxies, loc="outside lower center", ncol=len(proxies), fontsize=9)
    subtitle = (
        f"classic indices vs exact local maxima (J homogenised with L = "
        f"{imap.characteristic_length * 1e3:.3g} mm)"
    )
    fig.suptitle(_title(design, imap.phi, subtitle), fontsize=13)
    return _save(fig, path, axes, bars)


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
        return magnitude, _levels(magnitude), cmap, f"eq. 1 {direction}-estimates by [%]"
    top = top or 1e-12
    norm = colors.Normalize(vmin=-top, vmax=top)
    levels = _with_ends(ticker.MaxNLocator(nbins=10, symmetric=True).tick_values(-top, top), norm)
    spec = (levels, norm, False)
    return relative, spec, RELATIVE_CMAP, "(first order − exact) / exact [%]"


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
    position = imap.max_position_error[ok] * 1e6
    orientation = np.degrees(imap.max_orientation_error[ok])
    if dexterity.size:
        points = ax.scatter(
            dexterity, position, c=orientation, cmap=ORIENTATION_CMAP, s=6, linewidths=0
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


def colour_image(grid: np.ndarray, cmap_name: str = "viridis") -> np.ndarray:
    """Colour-map a grid (H, W) to an RGB image (H, W, 3) uint8 with north up.

    Row 0 of ``grid`` is the lowest y; row 0 of an image is its top, so rows are flipped. The
    colour scale spans the finite values; NaN (no valid pose) becomes black.
    """
    finite = np.isfinite(grid)
    image = np.zeros(grid.shape + (3,), dtype=np.uint8)
    if finite.any():
        low, high = float(grid[finite].min()), float(grid[finite].max())
        scaled = (grid - low) / (high - low) if high > low else np.zeros_like(grid)
        rgba = matplotlib.colormaps[cmap_name](np.where(finite, scaled, 0.0))
        image[finite] = (rgba[finite][:, :3] * 255.0 + 0.5).astype(np.uint8)
    return image[::-1].copy()

"""Drawing pieces shared by the map and comparison pictures (matplotlib, Agg backend).

Workspace outline, singular loci, markers of poses that could not be analysed, contour levels
and labelled colour bars, titles. Private to :mod:`parerr_ros.plots`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib import colors, ticker  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from parerr_ros.accuracy import RobotDesign, Status, units  # noqa: E402
from parerr_ros.accuracy.units import millimetres as mm  # noqa: E402
from parerr_ros.maps import singularity_grids, type1_points  # noqa: E402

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

STATUS_STYLE = {
    Status.UNREACHABLE: dict(marker="x", color="0.45", label="unreachable pose"),
    Status.SINGULAR: dict(marker="x", color="crimson", label="too close to a singularity"),
    Status.NO_CONVERGENCE: dict(marker="+", color="black", label="no convergence"),
    Status.INVALID: dict(marker="+", color="0.3", label="invalid pose"),
}
TYPE2_STYLE = dict(colors="red", linewidths=1.8, linestyles="solid")
TYPE1_STYLE = dict(colors="darkorange", linewidths=1.6, linestyles="dashed")


# ---------------------------------------------------------------------------- text


def eps_text(design: RobotDesign) -> str:
    """The joint-error bound with its unit, e.g. ``10 µm`` or ``200 µrad (0.0115°)``."""
    return units.joint_bounds_text(
        design.eps, design.joint_units, microradians=True, radian_spec=".4g"
    )


def figure_title(design: RobotDesign, phi: float, what: str) -> str:
    return (
        f"{design.name} ({design.kind_label}): {what}\n"
        f"φ = {units.degrees_text(phi, '.4g', '°')},  ε = {eps_text(design)} on each actuated joint"
    )


# ---------------------------------------------------------------------------- pieces


def view_limits(design: RobotDesign) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left and upper-right corners of the plotted area [m]."""
    lower, upper = design.workspace.bounds()
    pad = MARGIN * float(np.max(upper - lower))
    return lower - pad, upper + pad


def workspace_patch(design: RobotDesign):
    workspace = design.workspace
    style = dict(fill=False, edgecolor="black", linewidth=1.4, zorder=5)
    if workspace.kind == "disk":
        return Circle(tuple(mm(workspace.center)), mm(workspace.radius), **style)
    if workspace.kind == "rectangle":
        size = mm(workspace.upper - workspace.lower)
        return Rectangle(tuple(mm(workspace.lower)), size[0], size[1], **style)
    return Polygon(mm(workspace.vertices), closed=True, **style)


@dataclass
class Loci:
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


def singular_loci(design: RobotDesign, phi: float) -> Loci:
    lower, upper = view_limits(design)
    xs = np.linspace(lower[0], upper[0], LOCI_RESOLUTION)
    ys = np.linspace(lower[1], upper[1], LOCI_RESOLUTION)
    type2, type1 = singularity_grids(design, phi, xs, ys)
    points = type1_points(design, phi)
    inside_view = np.all((points >= lower) & (points <= upper), axis=1)
    return Loci(mm(xs), mm(ys), type2, type1, mm(points[inside_view]))


def draw_loci(ax, loci: Loci) -> None:
    if loci.has_type2:
        ax.contour(loci.xs, loci.ys, loci.type2, levels=[0.0], zorder=6, **TYPE2_STYLE)
    for leg in loci.type1_legs():
        ax.contour(
            loci.xs, loci.ys, loci.type1[..., leg], levels=[TYPE1_LEVEL], zorder=6, **TYPE1_STYLE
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


def draw_status(ax, xs: np.ndarray, ys: np.ndarray, status: np.ndarray) -> list:
    """Marks the nodes inside the workspace that could not be analysed; returns legend proxies."""
    proxies = []
    for value, style in STATUS_STYLE.items():
        rows, cols = np.nonzero(status == value)
        if not rows.size:
            continue
        ax.plot(
            mm(xs[cols]),
            mm(ys[rows]),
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


def legend_proxies(loci: Loci) -> list:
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


def contour_levels(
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
        return with_ends(locator.tick_values(low, high), norm), norm, True
    norm = colors.Normalize(vmin=low, vmax=high)
    return with_ends(ticker.MaxNLocator(nbins=count).tick_values(low, high), norm), norm, False


def with_ends(levels: np.ndarray, norm: colors.Normalize, gap: float = 0.05) -> np.ndarray:
    """Inner levels plus the data's min and max; inner levels closer than ``gap`` (fraction of
    the colour scale) to an end are dropped so end labels do not collide."""
    fraction = np.asarray(norm(levels), dtype=float)
    inner = levels[(fraction > gap) & (fraction < 1.0 - gap)]
    return np.unique(np.concatenate([[norm.vmin], inner, [norm.vmax]]))


def filled_map(fig, ax, xs, ys, grid, cmap, label, levels=None):
    """Filled contours, labelled contour lines and a labelled colour bar; returns the bar."""
    x_mm, y_mm = mm(xs), mm(ys)
    if levels is None:
        levels, norm, log = contour_levels(grid)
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
            ax.clabel(lines, lines.levels[::2], inline=True, fontsize=7, fmt=label_format(inner))
        bar = fig.colorbar(filled, ax=ax, shrink=0.85, pad=0.02)
        if log or len(levels) <= 16:
            bar.ax.yaxis.set_major_locator(ticker.FixedLocator(levels))
        bar.ax.yaxis.set_major_formatter(ticker.FuncFormatter(label_format(levels)))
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


def label_format(levels: np.ndarray):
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


def setup_axes(ax, design: RobotDesign, title: str) -> None:
    lower, upper = view_limits(design)
    ax.set_xlim(mm(lower[0]), mm(upper[0]))
    ax.set_ylim(mm(lower[1]), mm(upper[1]))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title, fontsize=11)
    ax.add_patch(workspace_patch(design))
    ax.grid(True, linewidth=0.3, alpha=0.4, zorder=0)

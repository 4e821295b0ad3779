"""Where the panels of a written picture are: pixel boxes, so tests and callers can find regions."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from matplotlib.figure import Figure

from parerr_ros.accuracy.units import millimetres


@dataclass
class PanelLayout:
    """Where one map panel is in the PNG. Pixels, origin top-left; limits in mm."""

    bbox: tuple[float, float, float, float]  # left, top, right, bottom [px]
    xlim: tuple[float, float]
    ylim: tuple[float, float]

    def pixel(self, x: float, y: float) -> tuple[int, int]:
        """(column, row) of the data point (x, y) given in m."""
        left, top, right, bottom = self.bbox
        fx = (millimetres(x) - self.xlim[0]) / (self.xlim[1] - self.xlim[0])
        fy = (millimetres(y) - self.ylim[0]) / (self.ylim[1] - self.ylim[0])
        return int(round(left + fx * (right - left))), int(round(bottom - fy * (bottom - top)))


@dataclass
class FigureLayout:
    """Size of a written PNG and the pixel boxes of its panels and colour bars."""

    path: Path
    width: int
    height: int
    panels: dict[str, PanelLayout] = field(default_factory=dict)
    colorbars: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)


def pixel_box(fig: Figure, artist) -> tuple[float, float, float, float]:
    """(left, top, right, bottom) of an artist in pixels, origin top-left."""
    box = artist.get_window_extent()
    height = fig.bbox.height
    return (box.x0, height - box.y1, box.x1, height - box.y0)


def figure_layout(fig: Figure, path: Path, axes: dict, colorbars: dict) -> FigureLayout:
    """The :class:`FigureLayout` of a drawn figure: named axes and colour bars."""
    width, height = (int(round(v)) for v in fig.bbox.size)
    layout = FigureLayout(path=Path(path), width=width, height=height)
    for name, ax in axes.items():
        layout.panels[name] = PanelLayout(
            bbox=pixel_box(fig, ax), xlim=tuple(ax.get_xlim()), ylim=tuple(ax.get_ylim())
        )
    for name, bar in colorbars.items():
        layout.colorbars[name] = pixel_box(fig, bar.ax)
    return layout


def save_figure(fig: Figure, path, axes: dict, bars: dict) -> FigureLayout:
    """Write ``fig`` as PNG (parent directories created); returns its :class:`FigureLayout`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=fig.dpi, format="png")
    return figure_layout(fig, path, axes, bars)

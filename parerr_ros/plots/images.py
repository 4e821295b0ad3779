"""Colour images of map grids for the node's latched image topics, and their colour bars.

An image keeps one pixel per grid node (no figure, no axes), so a viewer can overlay it on the
map's grid; its legend is a second, small image (:func:`colour_bar_image`): the colour bar
with the value range in human units (µm, degrees), drawn with the same scale.
"""

from __future__ import annotations

import matplotlib
import numpy as np

#: Colour scales: ``linear``, ``log`` (values <= 0 are shown as the lowest colour), or
#: ``auto``: log when the finite positive values span more than :data:`LOG_SPAN` times (a
#: 3-RPR map runs from ~70 µm at the centre to ~3 mm near the singular circle, where a linear
#: scale leaves most of the map one colour), linear otherwise.
SCALES = ("auto", "linear", "log")
LOG_SPAN = 10.0


def colour_scale(grid: np.ndarray, scale: str = "auto") -> tuple[float, float, str] | None:
    """The value range and the scale (``linear`` or ``log``) an image of ``grid`` uses; None
    when the grid has no finite value. Same units as ``grid``."""
    if scale not in SCALES:
        raise ValueError(f"scale must be one of {', '.join(SCALES)} (got {scale!r})")
    finite = grid[np.isfinite(grid)]
    if finite.size == 0:
        return None
    positive = finite[finite > 0.0]
    if scale != "linear" and positive.size:
        low, high = float(positive.min()), float(positive.max())
        if scale == "log" or high > LOG_SPAN * low:
            return low, high, "log"
    return float(finite.min()), float(finite.max()), "linear"


def colour_image(grid: np.ndarray, cmap_name: str = "viridis", scale: str = "auto") -> np.ndarray:
    """Colour-map a grid (H, W) to an RGB image (H, W, 3) uint8 with north up.

    Row 0 of ``grid`` is the lowest y; row 0 of an image is its top, so rows are flipped. The
    colour scale spans the finite values (``scale``: see :data:`SCALES`; :func:`colour_scale`
    gives the range, :func:`colour_bar_image` the legend); NaN (no valid pose) becomes black.
    """
    finite = np.isfinite(grid)
    image = np.zeros(grid.shape + (3,), dtype=np.uint8)
    chosen = colour_scale(grid, scale)
    if chosen is not None:
        low, high, kind = chosen
        with np.errstate(divide="ignore", invalid="ignore"):
            if kind == "log":
                values = np.log(np.clip(np.where(finite, grid, low), low, None) / low)
                span = np.log(high / low)
            else:
                values, span = grid - low, high - low
            scaled = np.clip(values / span, 0.0, 1.0) if span > 0 else np.zeros_like(grid)
        rgba = matplotlib.colormaps[cmap_name](np.where(finite, scaled, 0.0))
        image[finite] = (rgba[finite][:, :3] * 255.0 + 0.5).astype(np.uint8)
    return image[::-1].copy()


def colour_bar_figure(
    low: float, high: float, label: str, kind: str = "linear", cmap_name="viridis"
):
    """A small figure holding only the colour bar of an image: ``low`` .. ``high`` in the
    units of ``label`` (e.g. ``"max position error [µm]"``), ``kind`` ``linear`` or ``log``
    (from :func:`colour_scale`). Returns a matplotlib ``Figure`` (no pyplot state)."""
    from matplotlib import cm, colors
    from matplotlib.figure import Figure

    if kind == "log":
        norm = colors.LogNorm(vmin=low, vmax=high if high > low else low * 1.0001)
    else:
        norm = colors.Normalize(vmin=low, vmax=high if high > low else low + 1e-12)
    figure = Figure(figsize=(1.6, 4.0), dpi=100, layout="constrained")
    axes = figure.subplots()
    bar = figure.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap_name), cax=axes)
    bar.set_label(label + (" (log scale)" if kind == "log" else ""))
    return figure


def colour_bar_image(
    low: float, high: float, label: str, kind: str = "linear", cmap_name="viridis"
):
    """:func:`colour_bar_figure` rendered to an RGB image (H, W, 3) uint8, for a latched
    ``sensor_msgs/Image`` beside the map image."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    figure = colour_bar_figure(low, high, label, kind, cmap_name)
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()

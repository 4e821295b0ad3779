"""Pictures of error maps and of the classic-index comparison (matplotlib, Agg backend).

Figures are built with :class:`matplotlib.figure.Figure` directly (no pyplot state), so the
functions are safe to call from a long-running process such as the ROS node's CLI client.

- :func:`save_map_png` (:mod:`.maps`) draws the paper's Figs. 10, 11, 15, 16: contour maps of
  the local maximum position error [µm] and orientation error [deg], with the workspace
  boundary, the Type 2 singular loci, Type 1 loci/points and the poses that could not be
  analysed.
- :func:`save_compare_png` (:mod:`.compare`) draws the exact maxima next to the first-order
  estimate (eq. 1), its relative error, and the dexterity map with a dexterity-vs-error scatter
  plot.
- :func:`colour_image` (:mod:`.images`) colour-maps a grid into an RGB image for the node's
  image topics (one pixel per node; ``scale`` auto/linear/log, :func:`colour_scale`), and
  :func:`colour_bar_image` draws its legend: the colour bar with units.

Both pictures return a :class:`FigureLayout` (:mod:`.layout`: pixel boxes of the panels) so
tests and callers can find regions of the picture.
"""

from .compare import save_compare_png
from .images import colour_bar_image, colour_image, colour_scale
from .layout import FigureLayout, PanelLayout
from .maps import save_map_png

__all__ = [
    "FigureLayout",
    "PanelLayout",
    "colour_bar_image",
    "colour_image",
    "colour_scale",
    "save_compare_png",
    "save_map_png",
]

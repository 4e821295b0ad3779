"""Colour images of map grids for the node's latched image topics (no figure, no axes)."""

from __future__ import annotations

import matplotlib
import numpy as np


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

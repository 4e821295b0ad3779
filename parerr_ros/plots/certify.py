"""The picture of a certified region bound: cells coloured by their upper bounds, flagged
cells marked (``parerr certify --out``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from parerr_ros.accuracy import units
from parerr_ros.maps.certify import CertifiedBound, region_polygon


def save_certify_png(bound: CertifiedBound, region, title: str, path: str | Path) -> None:
    """Two panels (position [µm], orientation [deg]): each certified cell's largest upper
    bound over its items and orientations, flagged cells hatched in black, the region's
    boundary, and L's pose marked."""
    cells = bound.cell_map["cells"]
    flagged = bound.cell_map["flagged"]
    fig = Figure(figsize=(13.0, 6.0), dpi=110, layout="constrained")
    axes = fig.subplots(1, 2)
    outline = region_polygon(region)
    panels = (
        (
            axes[0],
            units.micrometres(bound.cell_map["position_upper"]),
            "upper bound of the max position error [µm]",
            bound.position_lower,
        ),
        (
            axes[1],
            units.degrees(bound.cell_map["orientation_upper"]),
            "upper bound of the max orientation error [deg]",
            bound.orientation_lower,
        ),
    )
    for ax, values, label, lower in panels:
        order = np.argsort(values)  # largest drawn last, on top
        rectangles = [Rectangle((c[0], c[2]), c[1] - c[0], c[3] - c[2]) for c in cells[order]]
        finite = values[np.isfinite(values)]
        norm = Normalize(vmin=finite.min(), vmax=finite.max()) if finite.size else None
        patches = PatchCollection(rectangles, cmap="viridis", norm=norm, linewidths=0)
        patches.set_array(values[order])
        ax.add_collection(patches)
        fig.colorbar(patches, ax=ax, label=label)
        if len(flagged):
            marks = [Rectangle((c[0], c[2]), c[1] - c[0], c[3] - c[2]) for c in flagged]
            ax.add_collection(
                PatchCollection(marks, facecolor="black", edgecolor="black", linewidths=0.3)
            )
        closed = np.vstack([outline, outline[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="white", linewidth=1.0)
        ax.plot(closed[:, 0], closed[:, 1], color="black", linewidth=0.5, linestyle="--")
        if lower.pose is not None:
            ax.plot(
                lower.pose[0],
                lower.pose[1],
                marker="*",
                color="red",
                markersize=12,
                label="lower bound attained",
            )
            ax.legend(loc="upper right", fontsize=8)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.suptitle(
        f"{title}: position {units.micrometres(bound.position_lower.value):.4f} to "
        f"{units.micrometres(bound.position_upper):.4f} µm, orientation "
        f"{units.degrees(bound.orientation_lower.value):.6f} to "
        f"{units.degrees(bound.orientation_upper):.6f} deg; "
        f"{bound.flagged_cells} flagged cells (black, {bound.flagged_fraction:.3%} of the region)"
    )
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=fig.dpi, format="png")

"""Error maps: local maximum errors on a regular grid over the workspace at one orientation."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from parerr_ros.accuracy import (
    MethodUsed,
    PoseErrors,
    RobotDesign,
    Status,
    local_max_errors,
    select_backend,
)
from parerr_ros.accuracy.workspace import grid_points, grid_shape

#: Largest grid (nodes of the bounding box) a map may have: 50 million nodes already need
#: about 2.4 GB for the result grids alone.
MAX_GRID_NODES = 50_000_000

#: Status value of grid nodes outside the workspace (never analysed).
OUTSIDE = 255

#: Poses analysed per call of the core, so memory stays bounded for large maps (~30 MB of
#: kernel output per call); large enough that the threads rarely wait for each other at the
#: end of a call.
CHUNK_POSES = 200_000


#: Methods whose values come from the box edges.
_FROM_EDGES = (MethodUsed.EDGES, MethodUsed.EDGES_REFINED)


@dataclass
class ErrorMap:
    """Grids of shape (H, W): row r is y = ys[r], column c is x = xs[c]. SI units.

    ``max_position_error`` [m] and ``max_orientation_error`` [rad] are NaN where the node is
    outside the workspace or its status is not OK; ``status`` is a :class:`Status` value or
    :data:`OUTSIDE`.
    """

    robot: str
    phi: float
    method: str
    edge_points: int
    xs: np.ndarray
    ys: np.ndarray
    max_position_error: np.ndarray
    max_orientation_error: np.ndarray
    status: np.ndarray
    position_method: np.ndarray
    orientation_method: np.ndarray
    seconds: float

    @property
    def resolution(self) -> float:
        return float(self.xs[1] - self.xs[0]) if len(self.xs) > 1 else float("nan")

    def summary(self) -> dict:
        """Counts by status and min/max/mean of both errors over OK nodes (SI units)."""
        inside = self.status != OUTSIDE
        ok = self.status == Status.OK
        summary = {
            "robot": self.robot,
            "phi": self.phi,
            "method": self.method,
            "edge_points": self.edge_points,
            "resolution": self.resolution,
            "width": int(len(self.xs)),
            "height": int(len(self.ys)),
            "n_poses": int(inside.sum()),
            "counts": {
                status.name.lower(): int((self.status == status).sum()) for status in Status
            },
            "seconds": self.seconds,
        }
        for name, grid in (
            ("position_error", self.max_position_error),
            ("orientation_error", self.max_orientation_error),
        ):
            values = grid[ok]
            summary[name] = {
                "min": float(values.min()) if values.size else None,
                "max": float(values.max()) if values.size else None,
                "mean": float(values.mean()) if values.size else None,
            }
        summary["edges_used"] = {
            "position": int(np.isin(self.position_method, _FROM_EDGES).sum()),
            "orientation": int(np.isin(self.orientation_method, _FROM_EDGES).sum()),
        }
        return summary

    def save(self, path: Path) -> None:
        """Write the grids to an (uncompressed) ``.npz`` file: compressing a 0.5 mm map's
        grids takes longer than computing them; read it with ``np.load`` as before."""
        np.savez(
            path,
            robot=self.robot,
            phi=self.phi,
            method=self.method,
            edge_points=self.edge_points,
            xs=self.xs,
            ys=self.ys,
            max_position_error=self.max_position_error,
            max_orientation_error=self.max_orientation_error,
            status=self.status,
            position_method=self.position_method,
            orientation_method=self.orientation_method,
            seconds=self.seconds,
        )


def compute_error_map(
    design: RobotDesign,
    phi: float,
    step: float,
    method: str | None = None,
    edge_points: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    chunk_poses: int | None = None,
    on_chunk: Callable[[PoseErrors, int, int], int | None] | None = None,
) -> ErrorMap:
    """Local maximum errors at every grid node strictly inside the workspace.

    Args:
        phi: platform orientation [rad]; step: grid spacing [m] (> 0).
        progress: called as ``progress(done, total)`` after each chunk of poses.
        chunk_poses: poses per call of the core (default :data:`CHUNK_POSES`); smaller chunks
            call ``progress`` more often and give the same numbers.
        on_chunk: called as ``on_chunk(result, done, total)`` after each chunk with that
            chunk's :class:`PoseErrors` (for running maxima, say); it may return the number of
            poses of the next chunk (None: unchanged), or raise to abandon the map (a cancel).
    """
    if not (np.isfinite(step) and step > 0.0):
        raise ValueError(f"step must be a positive number of metres (got {step})")
    if not np.isfinite(phi):
        raise ValueError(f"phi must be finite (got {phi})")
    started = time.perf_counter()
    height, width = grid_shape(design.workspace, step)
    if height * width > MAX_GRID_NODES:
        raise ValueError(
            f"step {step} m gives a {width} x {height} grid, more than {MAX_GRID_NODES} nodes; "
            "use a larger step"
        )
    xs, ys, inside = grid_points(design.workspace, step)
    shape = inside.shape
    flat = np.flatnonzero(inside)

    position = np.full(shape, np.nan)
    orientation = np.full(shape, np.nan)
    status = np.full(shape, OUTSIDE, dtype=np.uint8)
    position_method = np.zeros(shape, dtype=np.uint8)
    orientation_method = np.zeros(shape, dtype=np.uint8)
    method_used = method or design.analysis.method
    edge_points_used = edge_points or design.analysis.edge_points
    size = CHUNK_POSES if chunk_poses is None else int(chunk_poses)
    if size < 1:
        raise ValueError(f"chunk_poses must be at least 1 (got {chunk_poses})")
    # One backend for the whole map, chosen on its whole work (not per chunk).
    backend = select_backend(method_used, poses=len(flat), edge_points=edge_points_used).NAME
    start = 0
    while start < len(flat):
        # Poses and results chunk by chunk: the same few MB are used again for every chunk
        # (fresh memory costs the kernel its page faults: 14 % of a map's time, measured).
        where = flat[start : start + size]  # the grids are C-ordered: reshape(-1) is a view
        rows, cols = np.divmod(where, shape[1])
        poses = np.stack([xs[cols], ys[rows], np.full(rows.size, phi)], axis=1)
        result: PoseErrors = local_max_errors(
            design, poses, method_used, edge_points_used, backend=backend
        )
        position.reshape(-1)[where] = result.max_position_error
        orientation.reshape(-1)[where] = result.max_orientation_error
        status.reshape(-1)[where] = result.status
        position_method.reshape(-1)[where] = result.position_method
        orientation_method.reshape(-1)[where] = result.orientation_method
        start += len(where)
        if progress is not None:
            progress(start, len(flat))
        if on_chunk is not None:
            size = max(1, int(on_chunk(result, start, len(flat)) or size))
    return ErrorMap(
        robot=design.name,
        phi=float(phi),
        method=method_used,
        edge_points=edge_points_used,
        xs=xs,
        ys=ys,
        max_position_error=position,
        max_orientation_error=orientation,
        status=status,
        position_method=position_method,
        orientation_method=orientation_method,
        seconds=time.perf_counter() - started,
    )

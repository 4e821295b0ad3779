"""What runs inside the worker process: error maps (with progress and cancel) and pose batches.

No rclpy here: the worker only computes. Replies are built as flat ``array.array`` columns,
which pickle as one block each and which rclpy's generated setters and converters take as they
are (a buffer copy, no per-element work), so the node's executor thread never touches a
per-pose Python object.

A map may come with its certified bound (``certify_gap`` not None): :func:`.maps.certify.certify`
over the design's workspace at the map's orientation, after the grid, within
:data:`CERTIFY_MAX_SECONDS`; its figures are :attr:`MapReply.certificate`.

A map job numbered ``job_id > 0`` reports its progress through the worker's job channel (see
:func:`.workers.report_progress`) and stops between chunks once the node asks to cancel it
(:func:`.workers.cancel_requested`), raising :class:`MapCanceledError`. Chunks are sized so that one
takes about :data:`CHUNK_SECONDS`, whatever the method costs per pose: that bounds how long a
cancel waits.
"""

from __future__ import annotations

import array
import math
import time
from dataclasses import dataclass

import numpy as np

from ..accuracy import PoseErrors, RobotDesign, local_max_errors
from ..maps import compute_error_map
from ..maps.error_map import CHUNK_POSES
from . import workers

#: Target duration of one map chunk [s]: the longest a cancel waits for the next check.
CHUNK_SECONDS = 0.05
#: Size of a map's first chunk per method [poses], before its rate is known: small enough to
#: take well under CHUNK_SECONDS on this machine's slowest case of that method.
FIRST_CHUNK_POSES = {"corners": 5_000, "edges": 200, "auto": 200, "exhaustive": 4}
#: Least time between two progress reports of a map job [s] (the node forwards at 5 Hz).
REPORT_PERIOD = 0.1
#: Relative gap (U - L) / L a certification aims at when the request says 0.
DEFAULT_CERTIFY_GAP = 0.01
#: Time budget of one certification [s]: past it the bound is returned as it stands (still an
#: upper bound, with a wider gap; certify_status says so).
CERTIFY_MAX_SECONDS = 120.0
#: Most poses of one ``exhaustive`` map or batch: the independent check runs at about 47 ms per
#: pose on this project's 2-core machine, so this is about 1.5 min of one worker (larger
#: requests would hold it for hours; the map action can be cancelled, a service call cannot).
MAX_EXHAUSTIVE_POSES = 2_000
#: The response fields a certification fills, each NaN (certify_status "") when not asked.
CERTIFY_FIELDS = (
    "certified_position_upper",
    "certified_orientation_upper",
    "certified_position_lower",
    "certified_orientation_lower",
    "certified_flagged_fraction",
)


class MapCanceledError(Exception):
    """The node canceled this map job; raised between two chunks."""


def exhaustive_refusal(count: int, what: str) -> str:
    """Why an ``exhaustive`` request of ``count`` poses or nodes (``what``) is refused."""
    return (
        f"method exhaustive on {count} {what}, more than {MAX_EXHAUSTIVE_POSES} (about "
        f"47 ms each); use auto, or a coarser resolution / fewer poses"
    )


def certify_gap_of(request) -> float | None:
    """The certification gap a map request or goal asks for; None when it asks for none."""
    if not request.certify:
        return None
    return request.certify_gap or DEFAULT_CERTIFY_GAP


def certify_gap_problems(request) -> list[str]:
    """Why a request's ``certify_gap`` is refused (empty when it is accepted)."""
    gap = request.certify_gap
    if not (math.isfinite(gap) and gap >= 0.0):
        return [
            f"certify_gap must be a finite relative gap >= 0, or 0 for "
            f"{DEFAULT_CERTIFY_GAP} (got {gap})"
        ]
    return []


@dataclass
class MapReply:
    """A map as the worker hands it over: the ``ComputeErrorMap`` response's fields (grids as
    ``array.array``, the summary), its two colour images (rgb8 rows, north up) and its
    certified bound when one was asked for (response field name -> value, SI units). All of
    it is built in the worker, so the executor thread only assigns it."""

    fields: dict
    images: dict[str, tuple[int, int, bytes]]  # name -> (height, width, rgb8 bytes)
    certificate: dict | None = None

    def fill(self, response):
        """Assign the map and certification fields to a ``ComputeErrorMap`` response or
        result (``array.array`` values are taken as they are)."""
        for name, value in self.fields.items():
            setattr(response, name, value)
        return fill_certificate(response, self.certificate)


def fill_certificate(response, certificate: dict | None):
    """The certification fields of ``response`` from ``certificate`` (NaN and "" when None)."""
    certificate = certificate or {}
    for name in CERTIFY_FIELDS:
        setattr(response, name, float(certificate.get(name, math.nan)))
    response.certify_status = str(certificate.get("certify_status", ""))
    return response


def certificate_of(bound) -> dict:
    """A :class:`~.maps.certify.CertifiedBound` as the response's certification fields."""
    gaps_reached = max(bound.position_gap, bound.orientation_gap) <= bound.gap
    if bound.reached:
        status = f"gap {bound.gap:g} reached"
    elif gaps_reached:  # the flagged cells (singular, unreachable...) are outside the bound
        status = (
            f"gap {bound.gap:g} reached outside the flagged cells "
            f"({bound.flagged_fraction:.3%} of the area, not covered by the bound)"
        )
    elif not bound.complete:
        status = f"budget spent before the gap {bound.gap:g} was reached"
    else:
        status = f"gap {bound.gap:g} not reached"
    status += (
        f" (position gap {bound.position_gap:.3g}, orientation gap {bound.orientation_gap:.3g}"
        f", {bound.certified_cells} cells certified, {bound.flagged_cells} flagged"
        f", {bound.seconds:.1f} s)"
    )
    return {
        "certified_position_upper": bound.position_upper,
        "certified_orientation_upper": bound.orientation_upper,
        "certified_position_lower": bound.position_lower.value,
        "certified_orientation_lower": bound.orientation_lower.value,
        "certified_flagged_fraction": bound.flagged_fraction,
        "certify_status": status,
    }


@dataclass
class MapProgress:
    """One progress report of a map job (SI units)."""

    poses_done: int
    n_poses: int
    worst_position_error: float  # [m] over the OK poses so far, NaN if none
    worst_orientation_error: float  # [rad]
    seconds_elapsed: float
    seconds_left: float  # NaN while unknown


class _MapTracker:
    """``on_chunk`` of :func:`compute_error_map`: running maxima, reports, cancel, chunk sizes."""

    def __init__(self, job_id: int) -> None:
        self.job_id = job_id
        self.started = self.chunk_started = time.perf_counter()
        self.last_report = -float("inf")
        self.worst_position = self.worst_orientation = float("nan")

    def __call__(self, result: PoseErrors, done: int, total: int) -> int:
        now = time.perf_counter()
        chunk_seconds, self.chunk_started = now - self.chunk_started, now
        # fmax ignores NaN (not-OK poses) and gives NaN only when everything is NaN.
        self.worst_position = float(
            np.fmax.reduce(result.max_position_error, initial=self.worst_position)
        )
        self.worst_orientation = float(
            np.fmax.reduce(result.max_orientation_error, initial=self.worst_orientation)
        )
        if now - self.last_report >= REPORT_PERIOD or done >= total:
            self.last_report = now
            elapsed = now - self.started
            left = elapsed * (total - done) / done if done else float("nan")
            workers.report_progress(
                self.job_id,
                MapProgress(
                    done, total, self.worst_position, self.worst_orientation, elapsed, left
                ),
            )
        if workers.cancel_requested(self.job_id):
            raise MapCanceledError(f"map job {self.job_id} canceled after {done} of {total} poses")
        rate = len(result) / max(chunk_seconds, 1e-6)
        return int(min(max(rate * CHUNK_SECONDS, 1), CHUNK_POSES))


def map_in_worker(
    design: RobotDesign,
    phi: float,
    step: float,
    method: str,
    edge_points: int,
    job_id: int = 0,
    certify_gap: float | None = None,
) -> MapReply:
    """The error map and its images, and its certified bound when ``certify_gap`` is given.
    ``job_id > 0``: with progress reports and cancel checks (chunks of about
    :data:`CHUNK_SECONDS`; the certification checks at each of its progress steps); 0: in the
    map's default chunks, no reports."""
    from ..plots import colour_bar_image, colour_image, colour_scale

    if job_id:
        tracker = _MapTracker(job_id)
        if workers.cancel_requested(job_id):
            raise MapCanceledError(f"map job {job_id} canceled before it started")
        error_map = compute_error_map(
            design,
            phi,
            step,
            method,
            edge_points,
            chunk_poses=FIRST_CHUNK_POSES.get(method, 16),
            on_chunk=tracker,
        )
    else:
        error_map = compute_error_map(design, phi, step, method, edge_points)
    from types import SimpleNamespace

    from . import conversions  # here: message packages only in a worker that makes maps

    fields = SimpleNamespace()
    conversions.fill_map_response(fields, error_map)
    images = {}
    for name, grid, cmap, unit, to_unit in (
        ("position", error_map.max_position_error, "viridis", "µm", 1e6),
        ("orientation", error_map.max_orientation_error, "magma", "deg", 180.0 / np.pi),
    ):
        pixels = colour_image(grid, cmap)
        images[name] = (pixels.shape[0], pixels.shape[1], pixels.tobytes())
        # the image's legend: its colour bar with the values in human units, same scale
        scale = colour_scale(grid)
        if scale is not None:
            low, high, kind = scale
            legend = colour_bar_image(
                low * to_unit, high * to_unit, f"max {name} error [{unit}]", kind, cmap
            )
            images[f"{name}_legend"] = (legend.shape[0], legend.shape[1], legend.tobytes())
    certificate = None
    if certify_gap is not None:
        certificate = certificate_of(_certify(design, phi, certify_gap, job_id))
    return MapReply(vars(fields), images, certificate)


def _certify(design: RobotDesign, phi: float, gap: float, job_id: int):
    """The certified bound over the design's workspace at ``phi``; a job's cancel stops it."""
    from ..maps.certify import certify

    def check_cancel(_fraction: float, _text: str) -> None:
        if job_id and workers.cancel_requested(job_id):
            raise MapCanceledError(f"map job {job_id} canceled during its certification")

    return certify(
        design,
        design.workspace,
        (phi, phi),
        gap=gap,
        max_seconds=CERTIFY_MAX_SECONDS,
        progress=check_cancel,
    )


def _column(values: np.ndarray, typecode: str) -> array.array:
    """``values`` flattened into an ``array.array`` of ``typecode`` (one buffer copy)."""
    column = array.array(typecode)
    column.frombytes(np.ascontiguousarray(values, dtype=_DTYPES[typecode]).tobytes())
    return column


_DTYPES = {"d": np.float64, "B": np.uint8, "I": np.uint32}


@dataclass
class BatchColumns:
    """The columns of a ``ComputePoseErrors`` reply, field name -> value, ready to assign."""

    fields: dict
    n_poses: int

    def fill(self, response, stamp, elapsed: float):
        """Assign the columns to a ``ComputePoseErrors.Response`` (success, header stamp,
        total time); ``array.array`` values are taken as they are, no per-pose work."""
        for name, value in self.fields.items():
            setattr(response, name, value)
        response.header.stamp = stamp
        response.computation_time = elapsed
        response.success = True
        response.message = f"{self.n_poses} poses in {elapsed:.3f} s"
        return response


def batch_in_worker(
    design: RobotDesign, poses: np.ndarray, method: str, edge_points: int
) -> BatchColumns:
    """The core's result for ``poses`` (N, 3) as the reply's columns (see ComputePoseErrors)."""
    errors = local_max_errors(design, poses, method, edge_points)
    detail_poses = np.array(sorted(errors.details), dtype=np.uint32)
    fields = {
        "method": errors.method,
        "x": _column(errors.poses[:, 0], "d"),
        "y": _column(errors.poses[:, 1], "d"),
        "phi": _column(errors.poses[:, 2], "d"),
        "max_position_error": _column(errors.max_position_error, "d"),
        "max_orientation_error": _column(errors.max_orientation_error, "d"),
        "status": _column(errors.status, "B"),
        "detail_poses": _column(detail_poses, "I"),
        "details": [errors.details[int(index)] for index in detail_poses],
        "position_method": _column(errors.position_method, "B"),
        "orientation_method": _column(errors.orientation_method, "B"),
        "nominal_joints": _column(errors.nominal_joints, "d"),
        "position_worst_joint_errors": _column(errors.position_worst_joint_errors, "d"),
        "orientation_worst_joint_errors": _column(errors.orientation_worst_joint_errors, "d"),
        "min_singularity_measure": _column(errors.min_type2_measure, "d"),
    }
    return BatchColumns(fields, len(errors))


def warm_up(design: RobotDesign, edge_points: int) -> None:
    """Load in the worker what a map's first chunk would otherwise wait for (the compiled
    kernels, matplotlib), so that a goal's first chunk is as short as the others and a cancel
    is never stuck behind seconds of imports."""
    from ..accuracy import select_backend
    from ..accuracy.methods import COMPILED_METHODS
    from ..plots import colour_image

    colour_image(np.zeros((2, 2)), "viridis")
    poses = np.zeros((4, 3))
    for method in COMPILED_METHODS:
        backend = select_backend(method).NAME  # poses unknown: the compiled one, if any
        local_max_errors(design, poses, method, edge_points, backend=backend)

"""Whole motions: a waypoint path densified by linear interpolation, its errors, their summary.

"Will this trajectory stay within 5 µm?" is a question about every pose between the waypoints,
not only about the waypoints. :func:`densify_path` puts samples on the straight segments
between consecutive waypoints (x, y and phi interpolated linearly, phi as given: a path from
3.1 to -3.1 rad turns through 0, as the stage would) so that consecutive samples are at most
``max_step_position`` apart in (x, y) and ``max_step_orientation`` in phi. Segment k gets

    n_k = max(1, ceil(max(|(dx, dy)_k| / max_step_position, |dphi_k| / max_step_orientation)))

pieces of equal length: the fewest equal pieces that keep both steps (n pieces have steps
d / n, which is at most s exactly when n >= d / s), and every waypoint is a sample, bit for
bit (a repeated waypoint too: its zero-length segment is one piece).

:func:`analyse_path` computes the local maximum errors at the samples in chunks (for progress
reports and cancellation), :class:`ChunkSizer` sizes those chunks from the time they take, and
:func:`summarize_path` finds the worst errors, where they occur and the first sample over the
error limits. All arrays, SI units (m, rad).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .design import RobotDesign
from .methods import local_max_errors, resolve_method
from .results import Status

#: Most samples of a densified path: about 1 s of the compiled corner kernel per 50,000-1M
#: samples, and 40 bytes of result per sample; a longer path is refused before it is built.
MAX_PATH_SAMPLES = 1_000_000


class PathError(ValueError):
    """A path or step that cannot be densified; the message names the field and the reason."""


@dataclass(frozen=True)
class DensePath:
    """A densified path.

    Attributes:
        samples: (M, 3) poses [m, m, rad], the waypoints among them.
        waypoint_samples: (N,) index in ``samples`` of each waypoint, ascending.
    """

    samples: np.ndarray
    waypoint_samples: np.ndarray

    def __len__(self) -> int:
        return len(self.samples)


def waypoints_from_columns(x, y, phi) -> np.ndarray:
    """(N, 3) waypoints from three columns of equal length, checked.

    Raises:
        PathError: columns of different lengths, no waypoint, or a non-finite value (the first
            one is named by column and index).
    """
    named = zip(("x", "y", "phi"), (x, y, phi), strict=True)
    columns = {name: np.asarray(values, dtype=float) for name, values in named}
    lengths = {name: column.shape for name, column in columns.items()}
    if any(len(shape) != 1 for shape in lengths.values()) or len(set(lengths.values())) != 1:
        raise PathError(f"x, y and phi must be 1-D and of the same length (got {lengths})")
    if not len(columns["x"]):
        raise PathError("x, y, phi: the path needs at least one waypoint")
    for name, column in columns.items():
        bad = np.flatnonzero(~np.isfinite(column))
        if bad.size:
            raise PathError(
                f"{name}[{bad[0]}] = {column[bad[0]]}: waypoints must be finite "
                f"({bad.size} non-finite value(s) in {name})"
            )
    return np.column_stack([columns["x"], columns["y"], columns["phi"]])


def _check_step(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise PathError(f"{name} must be a positive finite number (got {value})")
    return value


def segment_pieces(
    waypoints: np.ndarray, max_step_position: float, max_step_orientation: float
) -> np.ndarray:
    """Pieces per segment as floats, (N - 1,): see the module docstring for the rule.

    Floats, not integers, so that an absurd path (1e300 pieces) is counted and refused by the
    caller instead of overflowing an integer type.
    """
    offsets = np.diff(waypoints, axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        ratio = np.maximum(
            np.hypot(offsets[:, 0], offsets[:, 1]) / max_step_position,
            np.abs(offsets[:, 2]) / max_step_orientation,
        )
    return np.maximum(np.ceil(ratio), 1.0)


def path_sample_count(
    waypoints: np.ndarray, max_step_position: float, max_step_orientation: float
) -> float:
    """Samples the densified path would have (a float: inf for an absurd path)."""
    return 1.0 + float(segment_pieces(waypoints, max_step_position, max_step_orientation).sum())


def densify_path(
    waypoints: np.ndarray,
    max_step_position: float,
    max_step_orientation: float,
    max_samples: int = MAX_PATH_SAMPLES,
) -> DensePath:
    """Samples along the straight segments between waypoints (see the module docstring).

    Args:
        waypoints: (N, 3) finite poses [m, m, rad] (:func:`waypoints_from_columns` checks them).
        max_step_position: largest (x, y) distance between consecutive samples [m], > 0.
        max_step_orientation: largest |phi| change between consecutive samples [rad], > 0.
        max_samples: a path with more samples is refused.
    Returns:
        :class:`DensePath` with M = 1 + sum of the segments' pieces samples.
    Raises:
        PathError: a step that is not positive and finite, or more than ``max_samples`` samples.
    """
    waypoints = np.asarray(waypoints, dtype=float)
    step_position = _check_step("max_step_position", max_step_position)
    step_orientation = _check_step("max_step_orientation", max_step_orientation)
    pieces_float = segment_pieces(waypoints, step_position, step_orientation)
    count = 1.0 + float(pieces_float.sum())
    if not count <= max_samples:  # also catches inf/NaN
        raise PathError(
            f"the path densified at {step_position:g} m / {step_orientation:g} rad has "
            f"{count:.6g} samples, more than {max_samples}: give larger steps or a shorter path"
        )
    pieces = pieces_float.astype(np.int64)
    waypoint_samples = np.concatenate([[0], np.cumsum(pieces)])
    total = int(waypoint_samples[-1]) + 1
    segment = np.repeat(np.arange(len(pieces)), pieces)  # segment of each sample but the last
    fraction = (np.arange(total - 1) - waypoint_samples[segment]) / pieces[segment]
    offsets = np.diff(waypoints, axis=0)
    samples = np.empty((total, 3))
    samples[:-1] = waypoints[segment] + fraction[:, None] * offsets[segment]
    samples[waypoint_samples] = waypoints  # the waypoints themselves, bit for bit
    return DensePath(samples, waypoint_samples)


@dataclass
class PathErrors:
    """Errors at every sample of a path (columns, SI units).

    Attributes:
        max_position_error: (M,) [m], NaN unless OK.
        max_orientation_error: (M,) [rad], NaN unless OK.
        status: (M,) :class:`~.results.Status` values, uint8.
        details: the reason of each sample whose status is not OK, by sample index.
        method: the method used (resolved).
    """

    max_position_error: np.ndarray
    max_orientation_error: np.ndarray
    status: np.ndarray
    details: dict[int, str]
    method: str

    @classmethod
    def allocate(cls, count: int, method: str) -> PathErrors:
        """NaN errors and INVALID statuses, to be filled chunk by chunk (:meth:`fill`)."""
        return cls(
            max_position_error=np.full(count, np.nan),
            max_orientation_error=np.full(count, np.nan),
            status=np.full(count, int(Status.INVALID), dtype=np.uint8),
            details={},
            method=method,
        )

    def fill(self, start: int, chunk: ChunkErrors) -> None:
        """Store the errors of samples ``start .. start + len(chunk)``."""
        stop = start + len(chunk.status)
        self.max_position_error[start:stop] = chunk.max_position_error
        self.max_orientation_error[start:stop] = chunk.max_orientation_error
        self.status[start:stop] = chunk.status
        self.details.update({start + index: text for index, text in chunk.details.items()})


@dataclass(frozen=True)
class ChunkErrors:
    """The columns of a chunk of samples that a path check keeps (small to pickle)."""

    max_position_error: np.ndarray
    max_orientation_error: np.ndarray
    status: np.ndarray
    details: dict[int, str]


def chunk_errors(
    design: RobotDesign, poses: np.ndarray, method: str, edge_points: int
) -> ChunkErrors:
    """The local maximum errors of a chunk of samples, (K, 3) poses: the core's batch call."""
    errors = local_max_errors(design, poses, method, edge_points)
    return ChunkErrors(
        errors.max_position_error,
        errors.max_orientation_error,
        np.asarray(errors.status, dtype=np.uint8),
        dict(errors.details),
    )


class ChunkSizer:
    """Chunk sizes that take about ``target_s`` each, from the rate of the last chunk.

    The first chunk is small (``first``), so the first progress report comes soon whatever the
    method costs; each next one is the last rate times ``target_s``, at most 4x the last size
    (a fast first chunk does not jump to a huge second one) and within ``minimum ..
    maximum``.
    """

    def __init__(
        self, target_s: float = 0.2, first: int = 64, minimum: int = 1, maximum: int = 65_536
    ) -> None:
        self.target_s = target_s
        self.size = first
        self.minimum = minimum
        self.maximum = maximum

    def update(self, size: int, seconds: float) -> int:
        """The next chunk size after a chunk of ``size`` samples took ``seconds``."""
        wanted = size * self.target_s / max(seconds, 1e-6)
        self.size = int(min(self.maximum, 4 * size, max(self.minimum, wanted)))
        return self.size


class PathCanceledError(Exception):
    """``should_stop`` asked :func:`analyse_path` to stop; ``done`` samples were analysed."""

    def __init__(self, done: int) -> None:
        super().__init__(f"stopped after {done} samples")
        self.done = done


def analyse_path(
    design: RobotDesign,
    samples: np.ndarray,
    method: str | None = None,
    edge_points: int | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    sizer: ChunkSizer | None = None,
) -> PathErrors:
    """The local maximum errors at every sample, (M, 3) poses, computed chunk by chunk.

    ``progress(done, total)`` is called after each chunk; ``should_stop()`` before each one
    (True: :class:`PathCanceledError` is raised). The numbers are those of
    :func:`.methods.local_max_errors` at the same poses.
    """
    method, edge_points = resolve_method(design, method, edge_points)
    samples = np.asarray(samples, dtype=float)
    total = len(samples)
    errors = PathErrors.allocate(total, method)
    sizer = sizer or ChunkSizer()
    done = 0
    while done < total:
        if should_stop is not None and should_stop():
            raise PathCanceledError(done)
        size = min(sizer.size, total - done)
        started = time.perf_counter()
        errors.fill(done, chunk_errors(design, samples[done : done + size], method, edge_points))
        sizer.update(size, time.perf_counter() - started)
        done += size
        if progress is not None:
            progress(done, total)
    return errors


@dataclass(frozen=True)
class PathSummary:
    """The worst errors along a path and the samples that matter (-1: none).

    Attributes:
        n_ok: samples with status OK.
        worst_position_error: largest position error over OK samples [m], NaN if none is OK;
            worst_position_sample: the first sample where it occurs.
        worst_orientation_error, worst_orientation_sample: the same for orientation [rad].
        first_over_limit_sample: the first OK sample with an error above a limit that is on
            (a limit of 0 is off, as the node's diagnostics have it).
        first_not_ok_sample: the first sample whose status is not OK.
    """

    n_ok: int
    worst_position_error: float
    worst_position_sample: int
    worst_orientation_error: float
    worst_orientation_sample: int
    first_over_limit_sample: int
    first_not_ok_sample: int


def _worst(values: np.ndarray, ok: np.ndarray) -> tuple[float, int]:
    if not ok.any():
        return math.nan, -1
    masked = np.where(ok, values, -np.inf)
    index = int(np.argmax(masked))  # argmax: the first of equal maxima
    return float(values[index]), index


def _first(mask: np.ndarray) -> int:
    indices = np.flatnonzero(mask)
    return int(indices[0]) if indices.size else -1


def summarize_path(
    errors: PathErrors, position_limit: float = 0.0, orientation_limit: float = 0.0
) -> PathSummary:
    """Worst errors, where they occur, and the first samples over the limits / not OK.

    Args:
        position_limit: [m]; 0 = off. orientation_limit: [rad]; 0 = off.
    """
    ok = errors.status == int(Status.OK)
    position, orientation = errors.max_position_error, errors.max_orientation_error
    worst_position, position_sample = _worst(position, ok)
    worst_orientation, orientation_sample = _worst(orientation, ok)
    over = np.zeros(len(ok), dtype=bool)
    if position_limit > 0.0:
        over |= ok & (position > position_limit)
    if orientation_limit > 0.0:
        over |= ok & (orientation > orientation_limit)
    return PathSummary(
        n_ok=int(ok.sum()),
        worst_position_error=worst_position,
        worst_position_sample=position_sample,
        worst_orientation_error=worst_orientation,
        worst_orientation_sample=orientation_sample,
        first_over_limit_sample=_first(over),
        first_not_ok_sample=_first(~ok),
    )

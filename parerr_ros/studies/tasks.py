"""The Dask tasks of a study: score a batch of candidate designs, one row each.

:func:`score_candidates` (on a :class:`CandidateBatch`) and :func:`score_batch` are what a
task runs: they never raise for a bad design, they return rows whose ``status`` says what
happened (``ok``, ``invalid`` or ``failed``) and why. The scores themselves come from
:func:`.scoring.score_mapping`; this module adds the row's bookkeeping (design id, seconds,
worker) and the worker's process settings (one core thread per task, glibc's memory reuse).
"""

from __future__ import annotations

import os
import socket
import time
import traceback

from parerr_ros.accuracy import DesignError

from .scoring import ScoringSettings, score_mapping

#: glibc's mallopt parameters (malloc.h) and the values a scoring process sets.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_TRIM_THRESHOLD = 256 << 20  # [bytes]: keep freed memory for the next design
_MMAP_THRESHOLD = 32 << 20  # [bytes]: glibc's largest; a design's arrays come from the heap
_malloc_tuned = False


def keep_freed_memory() -> bool:
    """Let this process reuse the memory of the last design's arrays (glibc only).

    Dask starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also freezes glibc's
    mmap threshold at 128 kB: each design's arrays of a few hundred kB (9250 nodes) were then
    mapped and unmapped anew, about 360 page faults per design inside a worker against 4 in a
    plain process. Set on the first task, so it holds on any cluster (``--scheduler`` too).
    Returns whether the settings were applied.
    """
    global _malloc_tuned
    if _malloc_tuned:
        return True
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        applied = libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD) == 1
        applied &= libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD) == 1
    except (OSError, AttributeError):  # not glibc: its defaults stand
        applied = False
    _malloc_tuned = True
    return applied


def score_batch(batch: list[tuple[str, dict, dict]], settings: ScoringSettings) -> list[dict]:
    """Score designs ``(design_id, parameter values, mapping)``; one row each, never raises.

    Runs on a Dask worker. The core's own threads are limited to one per task
    (``PARERR_THREADS=1`` unless the worker's environment sets it), since Dask already runs
    one task per worker thread.
    """
    os.environ.setdefault("PARERR_THREADS", "1")
    keep_freed_memory()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows = []
    for identifier, values, mapping in batch:
        started = time.perf_counter()
        row = {"design_id": identifier, **values, "status": "ok", "reason": ""}
        try:
            row.update(score_mapping(mapping, settings))
        except DesignError as error:
            reasons = "; ".join(f"{path}: {why}" for path, why in error.problems)
            row.update(status="invalid", reason=f"invalid design: {reasons}")
        except Exception as error:  # noqa: BLE001 - any failure is recorded, not raised
            last = traceback.extract_tb(error.__traceback__)[-1]
            row.update(status="failed", reason=f"{type(error).__name__}: {error} ({last.name})")
        row["seconds"] = time.perf_counter() - started
        row["worker"] = worker
        rows.append(row)
    return rows


class CandidateBatch:
    """One task's designs as ``(design_id, parameter values)`` with their study spec; the task
    builds the design mappings itself (:func:`score_candidates`).

    An opaque object rather than a list of mappings: Dask walks every list, tuple and dict of a
    task's arguments looking for futures (about 280,000 objects over the shipped study), and
    the main process no longer deep-copies the base design for every candidate.
    """

    __slots__ = ("items", "spec")

    def __init__(self, spec, items: list[tuple[str, dict[str, float]]]) -> None:
        self.spec = spec
        self.items = items

    def __getstate__(self):
        return self.spec, self.items

    def __setstate__(self, state) -> None:
        self.spec, self.items = state


def score_candidates(batch: CandidateBatch, settings: ScoringSettings) -> list[dict]:
    """:func:`score_batch` of a :class:`CandidateBatch`; one row each, never raises."""
    from .params import candidate_mapping

    rows = []
    for identifier, values in batch.items:
        try:
            mapping = candidate_mapping(batch.spec, values)
        except Exception as error:  # noqa: BLE001 - recorded, as score_batch does
            rows.append(
                {
                    "design_id": identifier,
                    **values,
                    "status": "failed",
                    "reason": f"candidate mapping: {type(error).__name__}: {error}",
                    "seconds": 0.0,
                    "worker": f"{socket.gethostname()}:{os.getpid()}",
                }
            )
            continue
        rows.extend(score_batch([(identifier, values, mapping)], settings))
    return rows


def warm_up(settings: ScoringSettings) -> None:
    """Load the backend the scoring of ``settings`` uses (on a worker, before its first task)."""
    from parerr_ros.accuracy import select_backend

    os.environ.setdefault("PARERR_THREADS", "1")
    for method in {"corners", settings.method}:
        select_backend(method)  # the choice of a caller of unknown work: what scoring gets

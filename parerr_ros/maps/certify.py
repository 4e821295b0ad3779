"""The certified worst case over a region: bounds L <= max <= U of the local maximum errors over
every nominal pose of a region, every orientation of a range and every joint-error vector of
the input-error box.

Branch and bound over items, an item being a cell of nominal poses (x, y, phi) times a sub-box
of joint errors; each item's upper bound comes from :func:`.accuracy.cell_bounds.item_bounds`
(interval enclosures with outward rounding, Krawczyk's test, a certified remainder; see
``docs/certified-bound.md``). The lower bound L is the largest local maximum the exact method
(``auto``, exact edge maxima) finds at poses of the region: attained, with its pose and joint
errors.

1. Certification. Each cell's joint-error box is split as an octree where Krawczyk's test
   fails (down to 1/16 per axis, and only where the test's box is the joint box's image more
   than the cell's width; otherwise the cell is halved). A
   cell is certified when every leaf passes the test and the solutions of face-adjacent
   leaves are proven to be the same branch (the enclosure of one lies in the other's
   uniqueness box), the branch through the nominal pose at dq = 0: then the actual pose of
   every (p0, dq) is the one reached continuously from p0. A cell that fails is halved; at
   the smallest cell size it is flagged with its reason (Type 1 or Type 2 singularity,
   unreachable pose, joint limits crossed, uniqueness not provable), and the bound covers
   the rest.
2. Refinement. Items whose upper bound exceeds (1 + gap) L are halved (the cell or the joint
   sub-box, whichever is larger in pose space) until the relative gap (U - L) / L is reached,
   or the budget of items or time is spent.
3. Resume. Cells that step 1's share of the budget stopped are certified again if step 2 left
   time, and their items refined.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..accuracy import Status, local_max_errors
from ..accuracy.cell_bounds import CellReason, item_bounds
from ..accuracy.design import RobotDesign
from ..accuracy.methods import select_backend
from ..accuracy.workspace import Workspace
from .cell_sets import (
    ITEM_SHAPES,
    branch_needs,
    cell_centres,
    cell_sizes,
    half_sizes,
    merge_columns,
    same_branch,
    select_leaves,
    split_cells,
    split_leaves,
    uniform_leaves,
    unproven_leaves,
)
from .certified_bound import Attained, CertifiedBound
from .refinement import refine
from .regions import (
    cells_meet_region,
    clipped_area,
    clipped_areas,
    project_into_region,
    region_polygon,
    trim_cells_to_region,
)

#: Octree levels of a cell's joint box in the certification (4: down to 1/16 per axis).
MAX_JOINT_LEVEL = 4
#: Cells per axis of the starting grid over the region's bounding box.
START_CELLS = 16
#: Cell halvings below the starting size before a failing cell is flagged.
MAX_CELL_DEPTH = 9
#: Items evaluated in one vectorized batch.
BATCH = 40_000
#: The share of the time budget the certification of cells may use: the rest is the
#: refinement's, so that a budget spent on a hard band still leaves a tight bound over the
#: certified rest (the band is flagged).
CERTIFICATION_SHARE = 0.6
#: Cells the certification's share stopped are taken up again, after the refinement reached
#: the gap, up to this share of the budget (the rest is for refining their items).
RESUME_SHARE = 0.9
#: The branch check's second try asks each leaf for a uniqueness box this much larger than
#: what its neighbours' enclosures need (their enclosures grow with the box).
BRANCH_MARGIN = 1.25
#: Where every leaf passes but the branch check does not, the joint box is split finer up to
#: this octree level (64 leaves); further, the check's pairs (quadratic in the leaves) cost
#: more than halving the cell.
BRANCH_LEVEL = 2
#: Starting joint leaves per run of cells in the certification (memory).
CHUNK_LEAVES = 400_000
#: Poses per batch of cell centres (the largest corner values of each error) that get the
#: exact method for L.
EXACT_CANDIDATES = 16
#: ... and only those whose corner value is within this share of L so far: a centre further
#: below would raise L only where its edges beat its corners by more than that. L is attained
#: whatever is chosen, so this only decides where the exact method is spent: its edge maxima
#: cost ~1.5 ms per pose at the 3-RPR's rim, and at 256, then 64 per batch they took 20 %,
#: then 7 % of a certification there.
EXACT_MARGIN = 0.05


# ---------------------------------------------------------------------------- the driver


def certify(
    design: RobotDesign,
    region: Workspace,
    phi_range: tuple[float, float],
    *,
    gap: float = 0.01,
    max_items: int = 50_000_000,
    max_seconds: float = 600.0,
    progress: Callable[[float, str], None] | None = None,
) -> CertifiedBound:
    """Certified bounds of the local maximum position and orientation errors over ``region``
    (the platform centre) x ``phi_range`` [rad] (equal ends: one orientation) x the joint box.

    Raises:
        ValueError: a gap that is not positive, or an empty orientation range.
    """
    if not (gap > 0.0 and math.isfinite(gap)):
        raise ValueError(f"gap must be a positive number (got {gap!r})")
    phi_lo, phi_hi = float(phi_range[0]), float(phi_range[1])
    if not (math.isfinite(phi_lo) and math.isfinite(phi_hi) and phi_lo <= phi_hi):
        raise ValueError(f"orientation range must be finite with lo <= hi (got {phi_range!r})")
    search = _Search(design, region, (phi_lo, phi_hi), gap, max_items, max_seconds, progress)
    items, flagged, stopped = search.certification(search.starting_cells())
    items, complete = refine(search, items)
    # the cells the certification's share of the budget stopped: taken up again where the
    # refinement left time (it stops at the gap, or at the whole budget), then refined in turn
    while any(stopped) and not search.out_of_budget(RESUME_SHARE):
        resumed = np.array([cell for (cell, _), stop in zip(flagged, stopped, strict=True) if stop])
        flagged = [entry for entry, stop in zip(flagged, stopped, strict=True) if not stop]
        more, more_flagged, more_stopped = search.certification(resumed, RESUME_SHARE)
        items = {name: np.concatenate([items[name], more[name]]) for name in ITEM_SHAPES}
        stopped = [False] * len(flagged) + more_stopped
        flagged = flagged + more_flagged
        items, complete = refine(search, items)
    return search.answer(items, flagged, complete)


class _Search:
    """One certification's state: the design, region, budget, the lower bounds found so far."""

    def __init__(self, design, region, phi_range, gap, max_items, max_seconds, progress):
        self.design, self.region = design, region
        self.phi_lo, self.phi_hi = phi_range
        self.gap, self.max_items, self.max_seconds = gap, max_items, max_seconds
        self.progress = progress
        self.started = time.monotonic()
        self.share = CERTIFICATION_SHARE  # of the budget the certification of cells may use
        self.eps = np.asarray(design.eps, dtype=float)
        self.lever = max(design.platform_lever, 1e-3)
        # many calls of a few thousand poses: the compiled backend, if any (the numpy one,
        # which each call's size alone would choose, spent ~15 us per corner pose here)
        self.backend = select_backend("auto").NAME
        lower, upper = region.bounds()
        self.side = float(max(upper - lower)) / START_CELLS
        self.min_side = self.side / 2**MAX_CELL_DEPTH
        self.evaluated = 0
        self.certified_cells = 0
        self.position_lower = Attained()
        self.orientation_lower = Attained()

    def out_of_budget(self, share: float = 1.0) -> bool:
        """True once ``share`` of the time budget, or the item budget, is spent."""
        elapsed = time.monotonic() - self.started
        return elapsed > share * self.max_seconds or self.evaluated > self.max_items

    def report(self, fraction: float, text: str) -> None:
        if self.progress is not None:
            self.progress(min(max(fraction, 0.0), 1.0), text)

    def starting_cells(self) -> np.ndarray:
        """The starting grid over the region's bounding box (cells meeting the region), (N, 6)."""
        lower, upper = self.region.bounds()
        side = self.side
        nx = max(1, math.ceil((upper[0] - lower[0]) / side))
        ny = max(1, math.ceil((upper[1] - lower[1]) / side))
        width = self.phi_hi - self.phi_lo
        nphi = 1 if width == 0.0 else max(1, math.ceil(width * self.lever / side))
        xs = lower[0] + side * np.arange(nx + 1)
        ys = lower[1] + side * np.arange(ny + 1)
        ps = np.linspace(self.phi_lo, self.phi_hi, nphi + 1)
        grid = np.stack(
            np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nphi), indexing="ij"), -1
        )
        i, j, k = grid.reshape(-1, 3).T
        cells = np.stack([xs[i], xs[i + 1], ys[j], ys[j + 1], ps[k], ps[k + 1]], axis=1)
        return trim_cells_to_region(self.region, cells[cells_meet_region(self.region, cells)])

    def raise_lower_bounds(self, points: np.ndarray) -> None:
        """Raise L by local maxima at these nominal poses (N, 3), moved into the region: the
        corners' values at all, the exact method's at the top :data:`EXACT_CANDIDATES`."""
        if not len(points):
            return
        points = points.copy()
        points[:, :2] = project_into_region(self.region, points[:, :2])
        points[:, 2] = np.clip(points[:, 2], self.phi_lo, self.phi_hi)
        # corners everywhere (a value attained at a corner is a lower bound); the exact method
        # (auto: edges where the paper's conditions ask) where the corners come near the top
        corners = local_max_errors(self.design, points, method="corners", backend=self.backend)
        self._raise_from(corners, points)
        ok = corners.status == Status.OK
        chosen = set()
        for values, attained in (
            (corners.max_position_error, self.position_lower),
            (corners.max_orientation_error, self.orientation_lower),
        ):
            near_top = ok & (values >= (1.0 - EXACT_MARGIN) * attained.value)
            ranked = np.argsort(-np.where(near_top, values, -np.inf))[:EXACT_CANDIDATES]
            chosen.update(ranked[near_top[ranked]].tolist())
        if chosen:
            rows = np.array(sorted(chosen))
            self._raise_from(
                local_max_errors(self.design, points[rows], method="auto", backend=self.backend),
                points[rows],
            )

    def _raise_from(self, result, points: np.ndarray) -> None:
        ok = result.status == Status.OK
        for values, joints, attained in (
            (result.max_position_error, result.position_worst_joint_errors, self.position_lower),
            (
                result.max_orientation_error,
                result.orientation_worst_joint_errors,
                self.orientation_lower,
            ),
        ):
            candidates = np.where(ok, values, -np.inf)
            best = int(np.argmax(candidates))
            if candidates[best] > attained.value:
                attained.value = float(candidates[best])
                attained.pose = tuple(float(v) for v in points[best])
                attained.joint_errors = tuple(float(v) for v in joints[best])

    # ------------------------------------------------------------------- 1. certification

    def certification(
        self, cells: np.ndarray, share: float | None = None
    ) -> tuple[dict, list, list]:
        """Certify the cells, halving the failing ones down to the smallest size, where they
        are flagged, or until ``share`` of the time budget is spent: (the certified items by
        field, [(cell, reason code), ...] flagged, [bool, ...] whether each was flagged by the
        budget, not at the smallest size). ``share`` defaults to :data:`CERTIFICATION_SHARE`."""
        self.share = CERTIFICATION_SHARE if share is None else share
        flagged: list = []
        stopped: list = []
        parts: dict[str, list] = {name: [] for name in ITEM_SHAPES}
        pending = cells
        levels = np.zeros(len(cells), dtype=int)  # each cell's starting joint octree level
        depth = 0
        while len(pending):
            # L from every cell centre in the region: a lower bound of the region's worst case
            # wherever it is; U covers the certified cells (the flagged ones are reported)
            self.raise_lower_bounds(cell_centres(pending))
            status, halted = self._certify_in_chunks(pending, levels, parts)
            failing = status > 0
            small = cell_sizes(pending, self.lever) <= 2.0 * self.min_side * 1.000001
            final = failing & (small | self.out_of_budget(self.share))
            flagged.extend(zip(pending[final], status[final].tolist(), strict=True))
            stopped.extend((~small[final]).tolist())
            children = split_cells(pending[failing & ~final], self.lever)
            # a half starts one joint level coarser than where its cell gave up: the levels
            # below failed on the whole cell, and half a cell asks for about as fine a box
            levels = np.tile(np.maximum(halted[failing & ~final] - 1, 0), 2)
            meets = cells_meet_region(self.region, children)
            pending, levels = trim_cells_to_region(self.region, children[meets]), levels[meets]
            depth += 1
            self.report(
                0.4 * min(depth / MAX_CELL_DEPTH, 1.0),
                f"certifying: {self.certified_cells} cells certified, {len(flagged)} flagged, "
                f"{len(pending)} being halved",
            )
        items = {
            name: np.concatenate(v) if v else np.empty((0,) + ITEM_SHAPES[name])
            for name, v in parts.items()
        }
        return items, flagged, stopped

    def _certify_in_chunks(self, pending: np.ndarray, levels: np.ndarray, parts: dict):
        """:meth:`_certify_level` over runs of cells of at most :data:`CHUNK_LEAVES` starting
        leaves (a fine octree over many cells would not fit in memory at once)."""
        status = np.empty(len(pending), dtype=int)
        halted = np.empty(len(pending), dtype=int)
        ends = np.cumsum(8 ** levels.astype(np.int64))
        first = 0
        while first < len(pending):
            last = max(
                int(np.searchsorted(ends, ends[first] - 8 ** levels[first] + CHUNK_LEAVES)),
                first + 1,
            )
            part = slice(first, last)
            status[part], halted[part] = self._certify_level(pending[part], levels[part], parts)
            first = last
        return status, halted

    def _certify_level(self, pending: np.ndarray, levels: np.ndarray, parts: dict):
        """Try each cell with its joint box as an octree from level ``levels`` (N,) on; the
        certified cells' items go into ``parts``. Returns each cell's status (0 certified, else
        a :class:`CellReason`) and the octree level at which it stopped (N,)."""
        design, eps = self.design, self.eps
        status = np.full(len(pending), -1)
        last_reason = np.full(len(pending), int(CellReason.NOT_PROVEN))
        # a failing leaf asks for a finer joint box where its test's box is the joint box's
        # image more than the cell's width; otherwise its cell is halved at once
        cell_half = half_sizes(pending, self.lever).max(axis=1)
        weights = np.array([1.0, 1.0, self.lever])
        # joint leaves of every cell, in units of eps: each failing leaf is split in 8
        leaf_cell, leaf_lo, leaf_hi, leaf_level = uniform_leaves(levels)
        halted = np.minimum(levels, MAX_JOINT_LEVEL)
        deepest = halted.copy()  # each cell's finest leaves so far
        proven_leaves: list[tuple] = []
        for _ in range(MAX_JOINT_LEVEL + 1):
            if not leaf_cell.size or self.out_of_budget(self.share):
                break
            reason = np.empty(leaf_cell.size, dtype=np.int8)
            results = []
            for start in range(0, leaf_cell.size, BATCH):
                if self.out_of_budget(self.share):
                    reason[start:] = CellReason.NOT_PROVEN  # not evaluated: not proven
                    break
                part = slice(start, start + BATCH)
                bounds = item_bounds(
                    design, pending[leaf_cell[part]], leaf_lo[part] * eps, leaf_hi[part] * eps
                )
                reason[part] = bounds.reason
                results.append(bounds)
            solved = sum(len(b.reason) for b in results)
            if solved < leaf_cell.size:  # stopped by the budget: the rest is not proven
                results.append(unproven_leaves(leaf_cell.size - solved))
            self.evaluated += leaf_cell.size
            good = reason == 0
            joint_reach = np.concatenate([b.joint_reach for b in results])
            cell_limited = np.concatenate([_cell_limited(b) for b in results])
            cell_bound = np.where(
                np.isnan(cell_limited),
                cell_half[leaf_cell] > (joint_reach * weights).max(axis=1),
                cell_limited > 0.5,
            )
            proven_leaves.append(
                (leaf_cell[good], leaf_lo[good], leaf_hi[good], select_leaves(results, good))
            )
            bad_cells = np.unique(leaf_cell[~good])
            worst = np.zeros(len(pending), dtype=np.int8)
            np.maximum.at(worst, leaf_cell[~good], reason[~good])
            hard = np.isin(worst, _HARD_REASONS)
            give_up = np.zeros(len(pending), dtype=bool)
            halve = np.zeros(len(pending), dtype=bool)
            halve[leaf_cell[~good & (cell_bound | (leaf_level >= MAX_JOINT_LEVEL))]] = True
            np.maximum.at(halted, leaf_cell[~good], leaf_level[~good])
            give_up[bad_cells] = hard[bad_cells] | halve[bad_cells]
            last_reason[bad_cells] = worst[bad_cells]
            status[give_up] = np.where(hard[give_up], worst[give_up], last_reason[give_up])
            split = ~good & ~give_up[leaf_cell]
            leaf_cell, leaf_lo, leaf_hi = split_leaves(
                leaf_cell[split], leaf_lo[split], leaf_hi[split]
            )
            leaf_level = np.tile(leaf_level[split] + 1, 8)
            np.maximum.at(deepest, leaf_cell, leaf_level)
        status[np.isin(np.arange(len(pending)), leaf_cell) & (status < 0)] = CellReason.NOT_PROVEN
        done = np.flatnonzero(status < 0)  # every leaf proven: the branch check decides
        if done.size and proven_leaves:
            self._check_branches(pending, done, proven_leaves, status, parts)
            # every leaf passed but the branch check did not: a finer uniform octree of the
            # joint box (the neighbours' solutions come closer), not a halved cell, which
            # would start over from the coarse level (at the 3-RPR's rim a 0.1 mm cell fails
            # the check with 8 leaves at every size and passes with 64)
            again = done[(status[done] == CellReason.NOT_PROVEN) & (deepest[done] < BRANCH_LEVEL)]
            if again.size and not self.out_of_budget(self.share):
                status[again], halted[again] = self._certify_level(
                    pending[again], deepest[again] + 1, parts
                )
        return np.where(status < 0, last_reason, status), halted

    def _check_branches(self, pending, done, proven_leaves, status, parts) -> None:
        """The branch check over each done cell's leaves; certified cells' items into
        ``parts``, ``status`` set for every done cell."""
        cell_of = np.concatenate([p[0] for p in proven_leaves])
        lo_all = np.concatenate([p[1] for p in proven_leaves])
        hi_all = np.concatenate([p[2] for p in proven_leaves])
        merged = merge_columns([p[3] for p in proven_leaves])
        order = np.argsort(cell_of, kind="stable")
        cell_of, lo_all, hi_all = cell_of[order], lo_all[order], hi_all[order]
        merged = {name: values[order] for name, values in merged.items()}
        starts = np.searchsorted(cell_of, done, side="left")
        ends = np.searchsorted(cell_of, done, side="right")
        failed = []
        for cell, first, last in zip(done, starts, ends, strict=True):
            rows = slice(first, last)
            if not same_branch(
                lo_all[rows],
                hi_all[rows],
                merged["centre"][rows],
                merged["box"][rows],
                merged["enclosure"][rows],
            ):
                failed.append((cell, first, last))
                continue
            self._take_cell(pending, cell, rows, lo_all, hi_all, merged, status, parts)
        if failed:
            self._retry_branches(pending, failed, lo_all, hi_all, merged, status, parts)

    def _retry_branches(self, pending, failed, lo_all, hi_all, merged, status, parts) -> None:
        """The cells whose leaves passed but not the branch check, once more with each leaf's
        uniqueness box at least what its neighbours' enclosures need (Krawczyk's test passes
        in a box the smallest passing one does not show): certified where the check then
        holds, NOT_PROVEN elsewhere."""
        needs = [
            branch_needs(
                lo_all[first:last],
                hi_all[first:last],
                merged["centre"][first:last],
                merged["enclosure"][first:last],
            )
            for _, first, last in failed
        ]
        rows = np.concatenate([np.arange(first, last) for _, first, last in failed])
        cell_rows = np.concatenate([np.full(last - first, cell) for cell, first, last in failed])
        least = np.maximum(np.concatenate(needs) * BRANCH_MARGIN, merged["box"][rows])
        bounds = item_bounds(
            self.design,
            pending[cell_rows],
            lo_all[rows] * self.eps,
            hi_all[rows] * self.eps,
            least_box=least,
        )
        self.evaluated += len(rows)
        retried = select_leaves([bounds], slice(None))
        start = 0
        for cell, first, last in failed:
            part = slice(start, start + last - first)
            start += last - first
            again = {name: values[part] for name, values in retried.items()}
            if (bounds.reason[part] != 0).any() or not same_branch(
                lo_all[first:last],
                hi_all[first:last],
                again["centre"],
                again["box"],
                again["enclosure"],
            ):
                status[cell] = CellReason.NOT_PROVEN
                continue
            self._take_cell(
                pending,
                cell,
                slice(0, last - first),
                lo_all[first:last],
                hi_all[first:last],
                again,
                status,
                parts,
            )

    def _take_cell(self, pending, cell, rows, lo_all, hi_all, merged, status, parts) -> None:
        """Certify ``cell``: its leaves ``rows`` (with their bounds ``merged``) into ``parts``."""
        status[cell] = 0
        self.certified_cells += 1
        count = len(lo_all[rows])
        parts["cells"].append(np.repeat(pending[cell][None], count, axis=0))
        parts["lo"].append(lo_all[rows] * self.eps)
        parts["hi"].append(hi_all[rows] * self.eps)
        for name, key in (
            ("pos", "position"),
            ("ori", "orientation"),
            ("centre", "centre"),
            ("box", "box"),
        ):
            parts[name].append(merged[key][rows])

    # --------------------------------------------------------------------------- answer

    def answer(self, items: dict, flagged: list, complete: bool) -> CertifiedBound:
        """The :class:`CertifiedBound`: U over the items, flagged areas clipped to the region."""
        polygon = region_polygon(self.region)
        lower, upper = self.region.bounds()
        region_area = clipped_area(polygon, np.array([lower[0], upper[0], lower[1], upper[1]]))
        phi_width = self.phi_hi - self.phi_lo
        total = region_area * (phi_width if phi_width > 0 else 1.0)
        flagged_cells = np.array([cell for cell, _ in flagged]).reshape(-1, 6)
        codes = np.array([code for _, code in flagged], dtype=int)
        measures = clipped_areas(polygon, flagged_cells) * (
            (flagged_cells[:, 5] - flagged_cells[:, 4]) if phi_width > 0 else 1.0
        )
        flagged_measure = float(measures.sum())
        flagged_reasons: dict[str, dict] = {}
        for code in np.unique(codes):
            chosen = codes == code
            flagged_reasons[CellReason(int(code)).label] = {
                "cells": int(chosen.sum()),
                "area_fraction": float(measures[chosen].sum()) / total,
            }
        bounded = len(items["pos"]) > 0
        return CertifiedBound(
            position_lower=self.position_lower,
            orientation_lower=self.orientation_lower,
            position_upper=float(np.max(items["pos"])) if bounded else math.inf,
            orientation_upper=float(np.max(items["ori"])) if bounded else math.inf,
            certified_cells=self.certified_cells,
            flagged_cells=len(flagged),
            # the clipped areas add up to the region's up to rounding: never more than all
            flagged_fraction=min(flagged_measure / total, 1.0) if total > 0 else 0.0,
            flagged_reasons=flagged_reasons,
            seconds=time.monotonic() - self.started,
            items=self.evaluated,
            gap=self.gap,
            complete=complete and bounded,
            cell_map={
                "cells": items["cells"],
                "position_upper": items["pos"],
                "orientation_upper": items["ori"],
                "flagged": flagged_cells,
            },
        )


def _cell_limited(bounds) -> np.ndarray:
    """The items' ``cell_limited`` (NaN where the bounds do not say)."""
    said = getattr(bounds, "cell_limited", None)
    return np.full(len(bounds.reason), np.nan) if said is None else said


_HARD_REASONS = (CellReason.UNREACHABLE, CellReason.JOINT_LIMITS, CellReason.TYPE1)

"""The certifier's refinement (:mod:`.certify`, step 2): items whose upper bound exceeds
(1 + gap) L are halved, the cell or the joint sub-box, whichever is larger in pose space, until
the relative gap is reached on both errors or the budget is spent. A half is used only when its
enclosure lies in the uniqueness box of the certified item (its anchor) that holds it; an item
whose halves fail is halved the other way (joint sub-box instead of cell, or the reverse) the
next time, and kept as it is only when both fail."""

from __future__ import annotations

import numpy as np

from ..accuracy.cell_bounds import item_bounds
from .cell_sets import ITEM_SHAPES, cell_centres, cell_sizes, half_sizes, joint_images, split_cells
from .certified_bound import CertifiedBound
from .regions import cells_meet_region, trim_cells_to_region

#: Cell halvings in the refinement beyond the smallest certified cell.
REFINE_EXTRA_DEPTH = 8
#: Joint sub-box halvings below the full box in the refinement.
MAX_JOINT_DEPTH = 12
#: Items halved per step.
STEP_ITEMS = 20_000


def refine(search, items: dict) -> tuple[dict, bool]:
    """Halve the items above (1 + gap) L until the gap is reached (or the budget is
    spent: then ``complete`` is False)."""
    anchors = (items["centre"].copy(), items["box"].copy())
    failed = np.zeros(len(items["pos"]), dtype=np.int8)  # bits: _CELL_FAILED, _JOINT_FAILED
    gap = search.gap
    while len(items["pos"]):
        gaps = (
            CertifiedBound.relative_gap(search.position_lower.value, float(np.max(items["pos"]))),
            CertifiedBound.relative_gap(
                search.orientation_lower.value, float(np.max(items["ori"]))
            ),
        )
        search.report(
            0.4 + 0.6 * min(1.0, gap / max(max(gaps), 1e-300)),
            f"refining: gaps {gaps[0]:.3%} (position), {gaps[1]:.3%} (orientation), "
            f"{len(items['pos'])} items",
        )
        if max(gaps) <= gap:
            break
        if search.out_of_budget():
            return items, False
        excess = np.maximum(
            items["pos"] / max(search.position_lower.value, 1e-300),
            items["ori"] / max(search.orientation_lower.value, 1e-300),
        )
        index = np.flatnonzero((failed != _BOTH_FAILED) & (excess > 1.0 + 0.98 * gap))
        if not index.size:
            break
        index = index[np.argsort(-excess[index])][:STEP_ITEMS]
        items, anchors, failed = _halve(search, items, anchors, failed, index)
    return items, bool(len(items["pos"]))


def _halve(search, items, anchors, failed, index):
    """Replace items ``index`` by their halves (cell or joint sub-box, whichever is larger
    in pose space, unless that way failed before); an item whose halves cannot all be bounded
    inside its anchor's uniqueness box is kept as it is, and its ``failed`` bits say which
    way failed."""
    design, lever = search.design, search.lever
    anchor_centre, anchor_box = anchors
    half = half_sizes(items["cells"][index], lever)
    joint_half = 0.5 * (items["hi"][index] - items["lo"][index])
    image = joint_images(design, items, index, joint_half)
    split_cell = half.max(axis=1) >= image.max(axis=1)
    can_cell = cell_sizes(items["cells"][index], lever) > search.min_side / 2**REFINE_EXTRA_DEPTH
    can_joint = (joint_half > 0.5 * search.eps / 2**MAX_JOINT_DEPTH).any(axis=1)
    tried = failed[index]
    can_cell &= (tried & _CELL_FAILED) == 0
    can_joint &= (tried & _JOINT_FAILED) == 0
    split_cell = np.where(
        can_cell & ~can_joint, True, np.where(can_joint & ~can_cell, False, split_cell)
    )
    stuck = ~(can_cell | can_joint)
    failed[index[stuck]] = _BOTH_FAILED
    index, split_cell, image = index[~stuck], split_cell[~stuck], image[~stuck]
    if not index.size:
        return items, anchors, failed
    child_cells, child_lo, child_hi, parent = [], [], [], []
    cell_rows = index[split_cell]
    if cell_rows.size:
        child_cells.append(split_cells(items["cells"][cell_rows], lever))
        child_lo.append(np.tile(items["lo"][cell_rows], (2, 1)))
        child_hi.append(np.tile(items["hi"][cell_rows], (2, 1)))
        parent.append(np.tile(cell_rows, 2))
    joint_rows = index[~split_cell]
    if joint_rows.size:
        axis = np.argmax(image[~split_cell], axis=1)
        lo, hi = items["lo"][joint_rows], items["hi"][joint_rows]
        rows = np.arange(joint_rows.size)
        middle = 0.5 * (lo[rows, axis] + hi[rows, axis])
        first_hi, second_lo = hi.copy(), lo.copy()
        first_hi[rows, axis] = middle
        second_lo[rows, axis] = middle
        child_cells.append(np.tile(items["cells"][joint_rows], (2, 1)))
        child_lo.append(np.concatenate([lo, second_lo]))
        child_hi.append(np.concatenate([first_hi, hi]))
        parent.append(np.tile(joint_rows, 2))
    child_cells = np.concatenate(child_cells)
    child_lo, child_hi = np.concatenate(child_lo), np.concatenate(child_hi)
    parent = np.concatenate(parent)
    # children outside the region are dropped, not bounded; the others are trimmed to it
    meets = cells_meet_region(search.region, child_cells)
    child_cells = trim_cells_to_region(search.region, child_cells)
    bounds = item_bounds(design, child_cells, child_lo, child_hi)
    search.evaluated += len(parent)
    # the child's solution (in its enclosure) is the anchor's, unique in the anchor's box
    inside = (
        np.abs(bounds.centre_error - anchor_centre[parent]) + bounds.enclosure_radius
        <= anchor_box[parent]
    ).all(axis=1)
    valid = (bounds.reason == 0) & inside
    # a parent is replaced only when all its children in the region are valid
    parent_ok = np.ones(len(items["pos"]), dtype=bool)
    np.logical_and.at(parent_ok, parent, valid | ~meets)
    replaced = np.zeros(len(items["pos"]), dtype=bool)
    replaced[index] = parent_ok[index]
    refused = ~parent_ok[index]
    failed[index[refused]] |= np.where(split_cell[refused], _CELL_FAILED, _JOINT_FAILED).astype(
        np.int8
    )
    take = parent_ok[parent] & meets
    if cell_rows.size:
        new_cells = child_cells[: 2 * cell_rows.size][take[: 2 * cell_rows.size]]
        search.raise_lower_bounds(cell_centres(new_cells))
    keep = ~replaced
    fresh = {
        "cells": child_cells[take],
        "lo": child_lo[take],
        "hi": child_hi[take],
        # the parent's bound holds over the child too: the smaller of the two
        "pos": np.minimum(bounds.position, items["pos"][parent])[take],
        "ori": np.minimum(bounds.orientation, items["ori"][parent])[take],
        "centre": bounds.centre_error[take],
        "box": bounds.box_radius[take],
    }
    items = {name: np.concatenate([items[name][keep], fresh[name]]) for name in ITEM_SHAPES}
    anchors = (
        np.concatenate([anchor_centre[keep], anchor_centre[parent[take]]]),
        np.concatenate([anchor_box[keep], anchor_box[parent[take]]]),
    )
    failed = np.concatenate([failed[keep], np.zeros(int(take.sum()), dtype=np.int8)])
    return items, anchors, failed


_CELL_FAILED, _JOINT_FAILED = np.int8(1), np.int8(2)
_BOTH_FAILED = _CELL_FAILED | _JOINT_FAILED

"""The answer of a certification (:func:`.certify.certify`): the bounds L <= max <= U of both
errors, where L is attained, the cells certified and flagged, and the JSON form ``parerr
certify --json`` prints (SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class Attained:
    """A lower bound with where it is attained: pose (x, y, phi) [m, rad], joint errors."""

    value: float = 0.0
    pose: tuple[float, float, float] | None = None
    joint_errors: tuple[float, float, float] | None = None


@dataclass
class CertifiedBound:
    """The answer of :func:`certify` (SI units)."""

    position_lower: Attained
    orientation_lower: Attained
    position_upper: float
    orientation_upper: float
    certified_cells: int
    flagged_cells: int
    flagged_fraction: float
    flagged_reasons: dict[str, dict]
    seconds: float
    items: int
    gap: float
    complete: bool  # False when a budget stopped the refinement
    cell_map: dict = field(default_factory=dict)  # cells and their bounds, for the picture

    @staticmethod
    def relative_gap(lower: float, upper: float) -> float:
        if not (lower > 0.0 and math.isfinite(upper)):
            return math.inf
        return (upper - lower) / lower

    @property
    def position_gap(self) -> float:
        return self.relative_gap(self.position_lower.value, self.position_upper)

    @property
    def orientation_gap(self) -> float:
        return self.relative_gap(self.orientation_lower.value, self.orientation_upper)

    @property
    def reached(self) -> bool:
        """The gap is reached on both errors with no flagged cell."""
        return (
            self.flagged_cells == 0
            and self.position_gap <= self.gap
            and self.orientation_gap <= self.gap
        )

    def summary(self) -> dict:
        """The JSON answer of ``parerr certify --json`` (SI units)."""

        def one(lower: Attained, upper: float) -> dict:
            attained = None
            if lower.pose is not None:
                attained = {
                    "x": lower.pose[0],
                    "y": lower.pose[1],
                    "phi": lower.pose[2],
                    "joint_errors": list(lower.joint_errors),
                }
            gap = self.relative_gap(lower.value, upper)
            return {
                "lower": lower.value if lower.pose is not None else None,
                "upper": upper if math.isfinite(upper) else None,
                "relative_gap": gap if math.isfinite(gap) else None,
                "attained_at": attained,
            }

        return {
            "position_error": one(self.position_lower, self.position_upper),
            "orientation_error": one(self.orientation_lower, self.orientation_upper),
            "cells": {
                "certified": self.certified_cells,
                "flagged": self.flagged_cells,
                "flagged_area_fraction": self.flagged_fraction,
                "flagged_reasons": self.flagged_reasons,
            },
            "gap_target": self.gap,
            "gap_reached": self.reached,
            "complete": self.complete,
            "items": self.items,
            "seconds": self.seconds,
        }

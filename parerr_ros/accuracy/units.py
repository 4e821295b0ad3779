"""The one place values are formatted for humans: µm, mm, degrees, joint values by unit.

The library and its interfaces are SI (m, rad); these helpers convert and label values for
text and pictures only. Each ``*_text`` function takes a format ``spec`` (as in
``format(value, spec)``) so that every caller keeps its own precision.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

MICRO = 1e6  # m -> µm, rad -> µrad
MILLI = 1e3  # m -> mm


def micrometres(value):
    """m -> µm (scalars or arrays)."""
    return value * MICRO


def millimetres(value):
    """m -> mm (scalars or arrays)."""
    return value * MILLI


def degrees(value):
    """rad -> degrees (scalars or arrays)."""
    return np.degrees(value) if isinstance(value, np.ndarray) else math.degrees(value)


def micrometres_text(value: float, spec: str = ".4g") -> str:
    """A length in m as e.g. ``12.34 µm``."""
    return f"{value * MICRO:{spec}} µm"


def millimetres_text(value: float, spec: str = ".4g") -> str:
    """A length in m as e.g. ``12.3 mm``."""
    return f"{value * MILLI:{spec}} mm"


def degrees_text(value: float, spec: str = ".3g", unit: str = " deg") -> str:
    """An angle in rad as e.g. ``1.2 deg`` (``unit="°"`` for ``1.2°``)."""
    return f"{math.degrees(value):{spec}}{unit}"


def joint_text(
    value: float,
    unit: str,
    *,
    metre_spec: str = ".4g",
    radian_spec: str = ".3g",
    microradians: bool = False,
) -> str:
    """A joint value of unit ``"m"`` (shown in µm) or ``"rad"``; ``"nan"`` when not finite.

    radians are shown as e.g. ``0.0002 rad``, or with ``microradians=True`` as
    ``200 µrad (0.0115°)`` (``radian_spec`` then formats the µrad figure).
    """
    if not math.isfinite(value):
        return "nan"
    if unit == "m":
        return micrometres_text(value, metre_spec)
    if microradians:
        return f"{value * MICRO:{radian_spec}} µrad ({degrees_text(value, '.3g', '°')})"
    return f"{value:{radian_spec}} rad"


def joint_bounds_text(eps: Iterable[float], units: Iterable[str], **options) -> str:
    """Joint-error bounds, one per joint with its unit (:func:`joint_text` options); a single
    value when all three read the same, e.g. ``10 µm`` or ``10 µm, 200 µrad (0.0115°)``."""
    parts = [joint_text(e, u, **options) for e, u in zip(eps, units, strict=True)]
    return parts[0] if len(set(parts)) == 1 else ", ".join(parts)

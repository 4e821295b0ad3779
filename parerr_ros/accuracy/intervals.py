"""Outward-rounded interval arithmetic on numpy arrays, for certified bounds.

An :class:`Interval` holds arrays ``lo`` and ``hi`` of one shape; every operation returns an
interval that contains the exact result for every choice of exact values inside its operands
(the inclusion property). Rounding is covered without switching the FPU's rounding mode:

- ``+``, ``-``, ``*``, ``/`` and ``sqrt`` are correctly rounded in IEEE 754 (round to
  nearest), so the exact result lies within one ulp of the computed one; each computed bound is
  moved one ulp outwards with ``np.nextafter``;
- ``sin``, ``cos``, ``arctan2`` and ``arccos`` come from numpy's libm or SIMD routines, which are
  not correctly rounded; their documented errors are at most 4 ulp (numpy's SIMD float64
  routines) and below 1 ulp (glibc). Their bounds are moved outwards by
  :data:`TRANSCENDENTAL_ULPS` ulps of the result plus the smallest subnormal, and their
  arguments' monotone pieces are found with an inflated pi. The test suite checks these
  margins against mpmath at many random arguments.

Arrays broadcast as numpy's do. Only what the certified cell bounds need is here; it is not a
general interval library (python-flint's arb balls are, but one Python object per number is
three orders of magnitude slower than these whole-array operations over 10^5 cells).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Outward margin of the transcendental functions, in ulps of their results.
TRANSCENDENTAL_ULPS = 16

_TINY = np.nextafter(0.0, 1.0)
_PI_HI = np.nextafter(np.pi, np.inf)  # > pi (np.pi is below the real pi)
_HALF_PI_LO = np.nextafter(0.5 * np.pi, -np.inf)
_HALF_PI_HI = np.nextafter(0.5 * np.pi, np.inf)
_INVERSE_PI = 1.0 / np.pi
_COS_MARGIN = (TRANSCENDENTAL_ULPS + 1) * np.finfo(float).eps


#: Outward step of a correctly rounded result: 4 units of its last place relative (2^-51,
#: twice what covers the operation's own rounding and that of the step), plus an absolute
#: 1e-300 for results in the subnormal range. Cheaper than np.nextafter, and wider.
_RELATIVE_STEP = 2.0**-51
_ABSOLUTE_STEP = 1e-300


def _down(values: np.ndarray) -> np.ndarray:
    return values - (np.abs(values) * _RELATIVE_STEP + _ABSOLUTE_STEP)


def _up(values: np.ndarray) -> np.ndarray:
    return values + (np.abs(values) * _RELATIVE_STEP + _ABSOLUTE_STEP)


def _widen_transcendental(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    eps = np.finfo(float).eps
    margin_lo = np.abs(lo) * (TRANSCENDENTAL_ULPS * eps) + _TINY
    margin_hi = np.abs(hi) * (TRANSCENDENTAL_ULPS * eps) + _TINY
    return _down(lo - margin_lo), _up(hi + margin_hi)


@dataclass(frozen=True)
class Interval:
    """Arrays of closed intervals ``[lo, hi]`` (same shape). Empty or NaN bounds propagate as
    NaN, which every comparison treats as "not proven"."""

    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def point(cls, values) -> Interval:
        """Degenerate intervals at exactly representable values."""
        values = np.asarray(values, dtype=float)
        return cls(values, values)

    @classmethod
    def hull(cls, lo, hi) -> Interval:
        return cls(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))

    # ------------------------------------------------------------------ shape helpers

    @property
    def mid(self) -> np.ndarray:
        """A point inside each interval (rounded midpoint)."""
        return 0.5 * self.lo + 0.5 * self.hi

    @property
    def magnitude(self) -> np.ndarray:
        """max |v| over the interval, exact (max of |lo|, |hi|)."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def excludes_zero(self) -> np.ndarray:
        """True where 0 is provably outside the interval."""
        return (self.lo > 0.0) | (self.hi < 0.0)

    def __getitem__(self, index) -> Interval:
        return Interval(self.lo[index], self.hi[index])

    # ------------------------------------------------------------------ arithmetic

    def __add__(self, other) -> Interval:
        other = _as_interval(other)
        if other is NotImplemented:
            return NotImplemented
        return Interval(_down(self.lo + other.lo), _up(self.hi + other.hi))

    __radd__ = __add__

    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __sub__(self, other) -> Interval:
        other = _as_interval(other)
        if other is NotImplemented:
            return NotImplemented
        return Interval(_down(self.lo - other.hi), _up(self.hi - other.lo))

    def __rsub__(self, other) -> Interval:
        other = _as_interval(other)
        return NotImplemented if other is NotImplemented else other - self

    def __mul__(self, other) -> Interval:
        other = _as_interval(other)
        if other is NotImplemented:
            return NotImplemented
        a, b = self.lo * other.lo, self.lo * other.hi
        c, d = self.hi * other.lo, self.hi * other.hi
        low = np.minimum(np.minimum(a, b), np.minimum(c, d))
        high = np.maximum(np.maximum(a, b), np.maximum(c, d))
        return Interval(_down(low), _up(high))

    __rmul__ = __mul__

    def __truediv__(self, other) -> Interval:
        """Division; NaN bounds where the divisor's interval contains 0."""
        other = _as_interval(other)
        if other is NotImplemented:
            return NotImplemented
        with np.errstate(divide="ignore", invalid="ignore"):
            inverse_lo = _down(1.0 / other.hi)
            inverse_hi = _up(1.0 / other.lo)
        bad = ~other.excludes_zero()
        inverse = Interval(np.where(bad, np.nan, inverse_lo), np.where(bad, np.nan, inverse_hi))
        return self * inverse

    def __rtruediv__(self, other) -> Interval:
        other = _as_interval(other)
        return NotImplemented if other is NotImplemented else other / self

    def square(self) -> Interval:
        """x^2 (tighter than x * x: never negative)."""
        low_sq, high_sq = self.lo * self.lo, self.hi * self.hi
        straddles = (self.lo <= 0.0) & (self.hi >= 0.0)
        lo = np.where(straddles, 0.0, _down(np.minimum(low_sq, high_sq)))
        return Interval(np.maximum(lo, 0.0), _up(np.maximum(low_sq, high_sq)))

    def sqrt(self) -> Interval:
        """Square root; NaN bounds where the interval reaches below 0."""
        with np.errstate(invalid="ignore"):
            lo = np.where(self.lo >= 0.0, np.maximum(_down(np.sqrt(self.lo)), 0.0), np.nan)
            hi = _up(np.sqrt(self.hi))
        return Interval(lo, np.where(self.lo >= 0.0, hi, np.nan))

    # ------------------------------------------------------------------ transcendental

    def sin(self) -> Interval:
        """sin over intervals shorter than pi (longer ones give [-1, 1])."""
        # sin x = cos(x - pi/2), with pi/2 as an interval that contains the real one
        return (self - Interval.hull(_HALF_PI_LO, _HALF_PI_HI)).cos_shifted()

    def cos(self) -> Interval:
        """cos over intervals (exact extremes where a multiple of pi lies inside)."""
        return self.cos_shifted()

    def cos_shifted(self) -> Interval:
        # The extremes of cos are at the multiples of pi. Over an interval shorter than 3 rad,
        # the only multiple that can lie inside is the one nearest to its middle, m pi: a
        # maximum if m is even, a minimum if odd. It is taken as inside when it may lie inside:
        # the 1e-12 of slack dominates the rounding of lo / pi for |lo| < 1e3 rad, and taking an
        # extremum as inside only widens the result. The margin is TRANSCENDENTAL_ULPS ulps of
        # the value for the routine's error, one more for the rounding of the margin's own
        # subtraction or addition, and 1e-300 for values in the subnormal range.
        lo, hi = self.lo, self.hi
        value_lo, value_hi = np.cos(lo), np.cos(hi)
        low = np.minimum(value_lo, value_hi)
        high = np.maximum(value_lo, value_hi)
        low = low - (np.abs(low) * _COS_MARGIN + _ABSOLUTE_STEP)
        high = high + (np.abs(high) * _COS_MARGIN + _ABSOLUTE_STEP)
        turns_lo, turns_hi = lo * _INVERSE_PI, hi * _INVERSE_PI
        nearest = np.rint(0.5 * (turns_lo + turns_hi))
        inside = (nearest >= turns_lo - 1e-12) & (nearest <= turns_hi + 1e-12)
        even = np.rint(0.5 * nearest) == 0.5 * nearest
        # NaN bounds compare False throughout, so they stay NaN through np.minimum/maximum
        wide = (hi - lo >= 3.0) | (np.abs(nearest) >= 300.0)
        high = np.where((inside & even) | wide, 1.0, np.minimum(high, 1.0))
        low = np.where((inside & ~even) | wide, -1.0, np.maximum(low, -1.0))
        return Interval(low, high)

    def arccos(self) -> Interval:
        """arccos (decreasing); NaN bounds where the interval leaves [-1, 1]."""
        inside = (self.lo >= -1.0) & (self.hi <= 1.0)
        with np.errstate(invalid="ignore"):
            low, high = _widen_transcendental(np.arccos(self.hi), np.arccos(self.lo))
        low = np.maximum(low, 0.0)
        high = np.minimum(high, _PI_HI)
        return Interval(np.where(inside, low, np.nan), np.where(inside, high, np.nan))


def arctan2(y: Interval, x: Interval) -> Interval:
    """The direction angle of the boxes [x] x [y], as an interval about the angle of the box's
    centre (so that it never wraps); NaN where the box may contain the origin.

    The angle over a convex set that excludes the origin spans the angles of its extreme
    points, here the box's four corners.
    """
    centre = np.arctan2(y.mid, x.mid)
    if np.array_equal(x.lo, x.hi) and np.array_equal(y.lo, y.hi):  # points: one evaluation
        corners = [np.arctan2(y.lo, x.lo)]
    else:
        corners = [np.arctan2(cy, cx) for cy in (y.lo, y.hi) for cx in (x.lo, x.hi)]
    offsets = np.stack([np.mod(angle - centre + np.pi, 2.0 * np.pi) - np.pi for angle in corners])
    low, high = _widen_transcendental(centre + offsets.min(axis=0), centre + offsets.max(axis=0))
    # the subtraction, mod and addition above each add an error below 4 ulp of 2 pi
    slack = 16.0 * np.finfo(float).eps * 2.0 * np.pi
    low, high = low - slack, high + slack
    may_contain_origin = ~(x.excludes_zero() | y.excludes_zero())
    return Interval(
        np.where(may_contain_origin, np.nan, low), np.where(may_contain_origin, np.nan, high)
    )


def _as_interval(value):
    """An Interval for a number or array; NotImplemented for other operands (jets of
    :mod:`.interval_jets`), so that Python asks their reflected operation."""
    if isinstance(value, Interval):
        return value
    if isinstance(value, int | float | np.ndarray | np.number):
        return Interval.point(value)
    return NotImplemented


#: The outward steps, for the callers that round their own float results outwards.
outward_down = _down
outward_up = _up

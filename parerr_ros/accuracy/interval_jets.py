"""First-order interval jets: an enclosure of a function's value and of its derivatives with
respect to the pose (x, y, phi) over a box, by forward-mode differentiation in interval
arithmetic (:mod:`.intervals`).

Each operation applies the exact derivative rule ((a b)' = a' b + a b', sqrt(a)' =
a' / (2 sqrt a), ...) to enclosures over the box, so the derivative part encloses the true
derivative at every point of the box (the inclusion property of each interval operation). Run
through a gradient's formula (:func:`.interval_kinematics.hessian_enclosure`), the jets enclose
the second derivatives of the inverse kinematics: the mean-value forms of
:mod:`.cell_bounds` use them where the plain interval enclosure of dg/dp loses the correlation
between its entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .intervals import Interval
from .intervals import arctan2 as interval_arctan2

#: The jet's variables, in order.
VARIABLES = 3


@dataclass(frozen=True)
class Jet:
    """A value enclosure and the enclosures of its partial derivatives (x, y, phi)."""

    value: Interval
    derivatives: tuple[Interval, ...]

    @classmethod
    def variable(cls, value: Interval, index: int, count: int = VARIABLES) -> Jet:
        """The variable ``index`` of ``count`` over its box (by default the pose coordinates,
        0 x, 1 y, 2 phi)."""
        zero, one = Interval.point(0.0), Interval.point(1.0)
        return cls(value, tuple(one if k == index else zero for k in range(count)))

    @property
    def lo(self) -> np.ndarray:
        return self.value.lo

    @property
    def hi(self) -> np.ndarray:
        return self.value.hi

    @property
    def mid(self) -> np.ndarray:
        return self.value.mid

    # ------------------------------------------------------------------ arithmetic

    def __add__(self, other) -> Jet:
        if isinstance(other, Jet):
            return Jet(
                self.value + other.value,
                tuple(a + b for a, b in zip(self.derivatives, other.derivatives, strict=True)),
            )
        return Jet(self.value + other, self.derivatives)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(-self.value, tuple(-a for a in self.derivatives))

    def __sub__(self, other) -> Jet:
        return self + (-other)

    def __rsub__(self, other) -> Jet:
        return (-self) + other

    def __mul__(self, other) -> Jet:
        if isinstance(other, Jet):
            return Jet(
                self.value * other.value,
                tuple(
                    a * other.value + self.value * b
                    for a, b in zip(self.derivatives, other.derivatives, strict=True)
                ),
            )
        return Jet(self.value * other, tuple(a * other for a in self.derivatives))

    __rmul__ = __mul__

    def __truediv__(self, other) -> Jet:
        if isinstance(other, Jet):
            quotient = self.value / other.value
            return Jet(
                quotient,
                tuple(
                    (a - quotient * b) / other.value
                    for a, b in zip(self.derivatives, other.derivatives, strict=True)
                ),
            )
        return Jet(self.value / other, tuple(a / other for a in self.derivatives))

    def __rtruediv__(self, other) -> Jet:
        # other / self, other constant: derivative -other self' / self^2
        quotient = other / self.value
        return Jet(quotient, tuple(-(quotient * a) / self.value for a in self.derivatives))

    def _chain(self, value: Interval, slope: Interval) -> Jet:
        """f(self) with f(self) in ``value`` and f'(self) in ``slope``."""
        return Jet(value, tuple(slope * a for a in self.derivatives))

    def square(self) -> Jet:
        return self._chain(self.value.square(), 2.0 * self.value)

    def sqrt(self) -> Jet:
        root = self.value.sqrt()
        return self._chain(root, 0.5 / root)

    def cos(self) -> Jet:
        return self._chain(self.value.cos(), -self.value.sin())

    def sin(self) -> Jet:
        return self._chain(self.value.sin(), self.value.cos())

    def arccos(self) -> Jet:
        return self._chain(self.value.arccos(), -1.0 / (1.0 - self.value.square()).sqrt())


def arctan2(y, x):
    """The direction angle, for intervals (:func:`.intervals.arctan2`) or jets:
    d atan2(y, x) = (x dy - y dx) / (x^2 + y^2)."""
    if not (isinstance(y, Jet) or isinstance(x, Jet)):
        return interval_arctan2(y, x)
    count = len((y if isinstance(y, Jet) else x).derivatives)
    y, x = _as_jet(y, count), _as_jet(x, count)
    value = interval_arctan2(y.value, x.value)
    norm = x.value.square() + y.value.square()
    return Jet(
        value,
        tuple(
            (x.value * dy - y.value * dx) / norm
            for dy, dx in zip(y.derivatives, x.derivatives, strict=True)
        ),
    )


def _as_jet(value, count: int) -> Jet:
    if isinstance(value, Jet):
        return value
    zero = Interval.point(0.0)
    return Jet(value, (zero,) * count)

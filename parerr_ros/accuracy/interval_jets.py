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


#: The derivative of a variable with respect to itself. Multiplying by it is exact, so it is
#: skipped; a derivative that is structurally zero (a variable's with respect to another, or a
#: constant's) is None, which saves the operations on intervals of zeros.
ONE = Interval.point(1.0)


def _times(derivative, factor):
    """derivative * factor, with None for zero and :data:`ONE` for one."""
    if derivative is None:
        return None
    if derivative is ONE:
        return factor if isinstance(factor, Interval) else Interval.point(factor)
    return derivative * factor


def _plus(first, second):
    """first + second, with None for zero."""
    if first is None:
        return second
    if second is None:
        return first
    return first + second


def _negative(derivative):
    return None if derivative is None else -derivative


def derivative_side(derivative, side: str, shape) -> np.ndarray:
    """``lo`` or ``hi`` of a jet's derivative as an array of ``shape`` (zeros for None)."""
    if derivative is None:
        return np.zeros(shape)
    return np.broadcast_to(getattr(derivative, side), shape)


@dataclass(frozen=True)
class Jet:
    """A value enclosure and the enclosures of its partial derivatives (x, y, phi); None for a
    derivative that is exactly zero."""

    value: Interval
    derivatives: tuple

    @classmethod
    def variable(cls, value: Interval, index: int, count: int = VARIABLES) -> Jet:
        """The variable ``index`` of ``count`` over its box (by default the pose coordinates,
        0 x, 1 y, 2 phi)."""
        return cls(value, tuple(ONE if k == index else None for k in range(count)))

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
                tuple(
                    _plus(a, b) for a, b in zip(self.derivatives, other.derivatives, strict=True)
                ),
            )
        return Jet(self.value + other, self.derivatives)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(-self.value, tuple(_negative(a) for a in self.derivatives))

    def __sub__(self, other) -> Jet:
        return self + (-other)

    def __rsub__(self, other) -> Jet:
        return (-self) + other

    def __mul__(self, other) -> Jet:
        if isinstance(other, Jet):
            return Jet(
                self.value * other.value,
                tuple(
                    _plus(_times(a, other.value), _times(b, self.value))
                    for a, b in zip(self.derivatives, other.derivatives, strict=True)
                ),
            )
        return Jet(self.value * other, tuple(_times(a, other) for a in self.derivatives))

    __rmul__ = __mul__

    def __truediv__(self, other) -> Jet:
        if isinstance(other, Jet):
            quotient = self.value / other.value
            return Jet(
                quotient,
                tuple(
                    _quotient(_plus(a, _negative(_times(b, quotient))), other.value)
                    for a, b in zip(self.derivatives, other.derivatives, strict=True)
                ),
            )
        return Jet(self.value / other, tuple(_quotient(a, other) for a in self.derivatives))

    def __rtruediv__(self, other) -> Jet:
        # other / self, other constant: derivative -other self' / self^2
        quotient = other / self.value
        return Jet(
            quotient,
            tuple(_quotient(_negative(_times(a, quotient)), self.value) for a in self.derivatives),
        )

    def _chain(self, value: Interval, slope: Interval) -> Jet:
        """f(self) with f(self) in ``value`` and f'(self) in ``slope``."""
        return Jet(value, tuple(_times(a, slope) for a in self.derivatives))

    def square(self) -> Jet:
        return self._chain(self.value.square(), 2.0 * self.value)

    def sqrt(self) -> Jet:
        root = self.value.sqrt()
        return self._chain(root, 0.5 / root)

    def cos(self) -> Jet:
        return self._chain(self.value.cos(), -self.value.sin())

    def sin(self) -> Jet:
        return self._chain(self.value.sin(), self.value.cos())

    def sin_cos(self) -> tuple[Jet, Jet]:
        """(sin, cos) from one enclosure of each of sin and cos."""
        sine, cosine = self.value.sin(), self.value.cos()
        return self._chain(sine, cosine), self._chain(cosine, -sine)

    def arccos(self) -> Jet:
        return self._chain(self.value.arccos(), -1.0 / (1.0 - self.value.square()).sqrt())


def _quotient(derivative, divisor):
    """derivative / divisor, with None for zero."""
    return None if derivative is None else derivative / divisor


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
            _quotient(_plus(_times(dy, x.value), _negative(_times(dx, y.value))), norm)
            for dy, dx in zip(y.derivatives, x.derivatives, strict=True)
        ),
    )


def _as_jet(value, count: int) -> Jet:
    if isinstance(value, Jet):
        return value
    return Jet(value, (None,) * count)

"""The numeric backend and the angle helper shared by the controllers, the simulator and the tools.

The two backends of the one control law (and of the motor model): ``math`` on Python floats (one truck: the
controller service, a PLC emulator) and numpy element-wise on arrays (a batch of trucks, the simulator and Monte
Carlo).

The law is written once against the few operations below plus Python's operators (``+ - * / % < &``, which
mean the same on floats and arrays); :func:`backend` picks by the inputs' type. On floats, ``math`` is ~10×
faster than numpy's 0-d arrays, which matters on the pose → command path (and more so in a process that sleeps
between poses, where numpy's larger code path runs with cold caches).
"""

from __future__ import annotations

import math
from typing import Any, Protocol, TypeAlias

import numpy as np
from numpy.typing import NDArray

Real: TypeAlias = float | NDArray[np.float64]
Flag: TypeAlias = bool | NDArray[np.bool_]


class Ops(Protocol):
    """What the law needs beyond Python's operators."""

    def hypot(self, dx: Any, dy: Any) -> Real: ...
    def atan2(self, y: Any, x: Any) -> Real: ...
    def cos(self, angle: Any) -> Real: ...
    def sin(self, angle: Any) -> Real: ...
    def abs(self, value: Any) -> Real: ...
    def where(self, condition: Any, if_true: Any, if_false: Any) -> Any:
        """``if_true`` where ``condition`` holds, else ``if_false`` (both are evaluated)."""

    def clip(self, value: Any, low: Any, high: Any) -> Real: ...
    def sinc(self, value: Any) -> Real:
        """sin(x) / x, 1 at 0 (unnormalised, unlike ``np.sinc``)."""

    def logical_not(self, value: Any) -> Flag: ...
    def sqrt(self, value: Any) -> Real: ...
    def sign(self, value: Any) -> Real: ...
    def minimum(self, a: Any, b: Any) -> Real: ...
    def maximum(self, a: Any, b: Any) -> Real: ...
    def atan(self, value: Any) -> Real: ...


class ScalarOps:
    """Python floats and bools, with ``math``."""

    hypot = staticmethod(math.hypot)
    atan2 = staticmethod(math.atan2)
    cos = staticmethod(math.cos)
    sin = staticmethod(math.sin)
    abs = staticmethod(abs)

    @staticmethod
    def where(condition: Any, if_true: Any, if_false: Any) -> Any:
        return if_true if condition else if_false

    @staticmethod
    def clip(value: Any, low: Any, high: Any) -> Any:
        return low if value < low else high if value > high else value

    @staticmethod
    def sinc(value: Any) -> Any:
        return math.sin(value) / value if value != 0.0 else 1.0

    @staticmethod
    def logical_not(value: Any) -> Any:
        return not value

    sqrt = staticmethod(math.sqrt)
    atan = staticmethod(math.atan)

    @staticmethod
    def minimum(a: Any, b: Any) -> Any:
        return b if b < a else a  # what np.minimum returns for numbers (min() would keep a on ties as well)

    @staticmethod
    def maximum(a: Any, b: Any) -> Any:
        return b if b > a else a

    @staticmethod
    def sign(value: Any) -> Any:
        return 1.0 if value > 0.0 else -1.0 if value < 0.0 else 0.0


class ArrayOps:
    """numpy arrays, element-wise (0-d arrays included). The ufuncs are bound directly: a batch step calls these
    hundreds of times, and a Python wrapper around each (or ``np.clip``'s own) costs more than the arithmetic."""

    hypot = staticmethod(np.hypot)
    atan2 = staticmethod(np.arctan2)
    cos = staticmethod(np.cos)
    sin = staticmethod(np.sin)
    abs = staticmethod(np.abs)
    where = staticmethod(np.where)

    @staticmethod
    def clip(value: Any, low: Any, high: Any) -> Any:
        return np.minimum(np.maximum(value, low), high)  # what np.clip computes, without its Python layers

    @staticmethod
    def sinc(value: Any) -> Any:
        return np.sinc(np.divide(value, np.pi))

    logical_not = staticmethod(np.logical_not)
    sqrt = staticmethod(np.sqrt)
    sign = staticmethod(np.sign)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    atan = staticmethod(np.arctan)


SCALAR: Ops = ScalarOps()
ARRAY: Ops = ArrayOps()


_NUMBERS = (float, int)


def backend(*values: Any) -> Ops:
    """``SCALAR`` when every value is a Python number (numpy scalars are floats too), else ``ARRAY``."""
    for value in values:
        if type(value) is not float and not isinstance(value, _NUMBERS):  # a float is the common case: one test
            return ARRAY
    return SCALAR


_PI = math.pi
_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: Real) -> Real:
    """Wrap to (−π, π] (the same arithmetic on floats and arrays: Python's % and numpy's are both floor-mod)."""
    if type(angle) is float or isinstance(angle, _NUMBERS):
        wrapped = _PI - (_PI - float(angle)) % _TWO_PI
        # % may round up to 2π for inputs just above −π; fold that case back to π.
        return wrapped + _TWO_PI if wrapped <= -_PI else wrapped
    array = _PI - (_PI - np.asarray(angle, dtype=float)) % _TWO_PI
    result: Real = np.where(array <= -_PI, array + _TWO_PI, array)
    return result

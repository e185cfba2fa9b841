"""The two backends of the one control law (and of the motor model): ``math`` on Python floats (one truck: the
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
    minimum = staticmethod(min)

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


SCALAR: Ops = ScalarOps()
ARRAY: Ops = ArrayOps()


_NUMBERS = (float, int)


def backend(*values: Any) -> Ops:
    """``SCALAR`` when every value is a Python number (numpy scalars are floats too), else ``ARRAY``."""
    for value in values:
        if type(value) is not float and not isinstance(value, _NUMBERS):  # a float is the common case: one test
            return ARRAY
    return SCALAR

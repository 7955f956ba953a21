"""Kernels: the per-sample equations as plain functions over floats, tuples and float arrays.

Every equation of the drive, the friction model, the filters and the controller is written once, as
a function in the subset of Python that numba compiles (floats, ints, bools, tuples of floats and
float64 arrays; no objects). The classes of :mod:`dc_servo_friction.core` (``DcDrive``,
``PositionController``, ...) keep their state in floats and lists and call these functions as plain
Python, so the ROS nodes never compile anything and do not import numba. The offline engine's
compiled loop (:mod:`dc_servo_friction.core.compiled`) calls the same functions compiled: the
:func:`kernel` decorator only records them here, and :mod:`dc_servo_friction.core.jit` registers
them with numba when the engine first asks for the compiled loop.

Also the one check of a sample period, shared by every module that takes ``dt_s``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, MutableSequence, Sequence
from typing import Any, TypeAlias, TypeVar

import numpy as np
import numpy.typing as npt

#: A mutable float vector: a list on the Python path, a float64 array in the compiled loop.
State: TypeAlias = "MutableSequence[float] | npt.NDArray[np.float64]"
#: A read-only float vector (filter coefficients): a list or tuple, or a float64 array.
Coefficients: TypeAlias = "Sequence[float] | npt.NDArray[np.float64]"

F = TypeVar("F", bound=Callable[..., Any])

_KERNELS: list[Callable[..., Any]] = []


def kernel(fn: F) -> F:
    """Record ``fn`` as a kernel and return it unchanged (plain Python until the engine compiles it)."""
    _KERNELS.append(fn)
    return fn


def kernels() -> tuple[Callable[..., Any], ...]:
    """Return every recorded kernel, in definition order."""
    return tuple(_KERNELS)


def check_period(dt_s: float) -> None:
    """Raise ``ValueError`` unless dt_s [s] is a finite sample period > 0."""
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        msg = f"dt_s = {dt_s!r} is out of range: expected a finite period > 0 s"
        raise ValueError(msg)

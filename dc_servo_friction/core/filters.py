"""Discrete linear filters used by the controller, in pure Python floats for the 1 kHz loop.

All filters here are discretized with the bilinear (Tustin) transform at the control period:
it maps the stable continuous filters of eqs. 6-7 to stable discrete ones and keeps their DC
gain. Coefficients are computed once with scipy; the per-sample updates are kernels
(:mod:`dc_servo_friction.core.kernel`) over floats and float vectors.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from dc_servo_friction.core.kernel import Coefficients, State, check_period, kernel


def tustin_tf(num: Sequence[float], den: Sequence[float], dt_s: float) -> tuple[list[float], list[float]]:
    """Return (b, a) of the Tustin discretization of num(s)/den(s), normalised so a[0] = 1."""
    check_period(dt_s)
    from scipy import signal  # here, not at import: scipy.signal costs 0.7 s of every node's start-up

    bd, ad, _ = signal.cont2discrete((np.asarray(num, float), np.asarray(den, float)), dt_s, method="bilinear")
    b = np.atleast_1d(np.squeeze(bd)).astype(float)
    a = np.atleast_1d(np.squeeze(ad)).astype(float)
    b = np.concatenate([np.zeros(len(a) - len(b)), b]) if len(b) < len(a) else b
    return [float(x) / a[0] for x in b], [float(x) / a[0] for x in a]


class DiscreteTF:
    """A discrete transfer function b(z)/a(z) in transposed direct form II."""

    def __init__(self, b: Sequence[float], a: Sequence[float]) -> None:
        """Create the filter at rest; ``a[0]`` must be 1 and len(b) == len(a)."""
        if len(b) != len(a) or not a or a[0] != 1.0:
            msg = "DiscreteTF needs len(b) == len(a) and a[0] == 1"
            raise ValueError(msg)
        self.b = [float(x) for x in b]
        self.a = [float(x) for x in a]
        self.state = [0.0] * (len(a) - 1)

    def reset(self, value: float = 0.0) -> None:
        """Set the state to the steady state for a constant input ``value``."""
        n = len(self.state)
        if n == 0:
            return
        dc = sum(self.b) / sum(self.a)
        y = dc * value
        # Steady state of the transposed form: s_k = sum_{j>k} (b_j x - a_j y).
        for k in range(n):
            self.state[k] = sum(self.b[j] * value - self.a[j] * y for j in range(k + 1, n + 1))

    def update(self, x: float) -> float:
        """Filter one sample."""
        return tf_update(self.b, self.a, self.state, x)

    def dc_gain(self) -> float:
        """Return b(1)/a(1)."""
        return sum(self.b) / sum(self.a)


@kernel
def tf_update(b: Coefficients, a: Coefficients, s: State, x: float) -> float:
    """Filter one sample x through b(z)/a(z) (transposed direct form II, a[0] = 1); update s in place."""
    n = len(s)
    if n == 3:  # the controller's H_R * H_inv: unrolled, it runs twice per period
        y = b[0] * x + s[0]
        s[0] = s[1] + b[1] * x - a[1] * y
        s[1] = s[2] + b[2] * x - a[2] * y
        s[2] = b[3] * x - a[3] * y
        return y
    y = b[0] * x + (s[0] if n > 0 else 0.0)
    for k in range(n - 1):
        s[k] = s[k + 1] + b[k + 1] * x - a[k + 1] * y
    if n > 0:
        s[n - 1] = b[n] * x - a[n] * y
    return y


@kernel
def qfilter_update(k: tuple[float, ...], x0: float, x1: float, x: float) -> tuple[float, float, float, float, float]:
    """One sample of :class:`QFilter` from its coefficients k and state (x0, x1).

    Returns:
        (next x0, next x1, Q x, s Q x, s^2 Q x).
    """
    c00, c01, c10, c11, c20, c21, d0, d1, d2, a00, a01, a10, a11, b0, b1 = k
    return (
        a00 * x0 + a01 * x1 + b0 * x,
        a10 * x0 + a11 * x1 + b1 * x,
        c00 * x0 + c01 * x1 + d0 * x,
        c10 * x0 + c11 * x1 + d1 * x,
        c20 * x0 + c21 * x1 + d2 * x,
    )


Rows = tuple[tuple[float, ...], ...]


# The scipy discretisation costs more than a compiled run; each controller builds Q filters of the
# same few time constants, so each is discretised once per process.
@functools.lru_cache(maxsize=256)
def _q_matrices(tau_s: float, dt_s: float) -> tuple[Rows, tuple[float, ...], Rows, tuple[float, ...]]:
    """(A, B, C, D) of Q(s) = 1/(tau s + 1)^2 with outputs (Q, s Q, s^2 Q), Tustin at dt_s, as floats."""
    wq = 1.0 / tau_s
    a = np.array([[0.0, 1.0], [-wq * wq, -2.0 * wq]])
    b = np.array([[0.0], [wq * wq]])
    c = np.vstack([np.eye(2), a[1:2, :]])
    d = np.array([[0.0], [0.0], [wq * wq]])
    from scipy import signal

    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), dt_s, method="bilinear")
    return (
        tuple(tuple(float(v) for v in row) for row in ad),
        tuple(float(v) for v in bd[:, 0]),
        tuple(tuple(float(v) for v in row) for row in cd),
        tuple(float(v) for v in dd[:, 0]),
    )


class QFilter:
    """Second-order low-pass Q(s) = 1/(tau s + 1)^2 with its first and second derivatives.

    For input x it returns (Q x, s Q x, s^2 Q x): the filtered signal and its filtered first and
    second derivatives, all proper, so eq. 9 can be evaluated on measured signals without
    differentiating noise. State-space (phase-variable form), discretized with Tustin at dt_s.
    """

    def __init__(self, tau_s: float, dt_s: float) -> None:
        """Create the filter at rest with time constant tau_s [s] at period dt_s [s]."""
        check_period(dt_s)
        if not (tau_s > 0.0 and math.isfinite(tau_s)):
            msg = f"compensation.tau_q = {tau_s!r} is out of range: expected a finite time constant > 0 s"
            raise ValueError(msg)
        ad, bd, cd, dd = _q_matrices(tau_s, dt_s)
        self._a = [list(row) for row in ad]
        self._b = list(bd)
        self._c = [list(row) for row in cd]
        self._d = list(dd)
        #: The same coefficients flat, for :func:`qfilter_update`: one tuple unpack instead of 25 subscripts.
        self.coefficients = (*self._c[0], *self._c[1], *self._c[2], *self._d, *self._a[0], *self._a[1], *self._b)
        self.x0 = 0.0
        self.x1 = 0.0

    def reset(self, value: float = 0.0) -> None:
        """Set the state to the steady state for a constant input ``value`` (derivatives zero)."""
        # Steady state of x[k+1] = A x + B u: x = (I - A)^-1 B u.
        a, b = self._a, self._b
        det = (1.0 - a[0][0]) * (1.0 - a[1][1]) - a[0][1] * a[1][0]
        self.x0 = ((1.0 - a[1][1]) * b[0] + a[0][1] * b[1]) / det * value
        self.x1 = (a[1][0] * b[0] + (1.0 - a[0][0]) * b[1]) / det * value

    def update(self, x: float) -> tuple[float, float, float]:
        """Filter one sample; return (Q x, s Q x, s^2 Q x) in the input's units per s^0, s^1, s^2."""
        self.x0, self.x1, y, dy, ddy = qfilter_update(self.coefficients, self.x0, self.x1, x)
        return y, dy, ddy

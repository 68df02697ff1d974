"""Linear time-invariant filters on the fine grid: the trapezoidal rule, state carried.

    ẋ = A·x + B·u      →   x[j+1] = M·x[j] + N·(u[j] + u[j+1])
    M = (I − hA/2)⁻¹(I + hA/2),  N = (I − hA/2)⁻¹·B·h/2

Second order and free of the half-step delay a zero-order hold would add. Used for the coil
driver, the coil's field, the eddy-current lag and the LVDT conditioner. A run over a chunk of
m + 1 points (the first being the previous chunk's last) returns the states at all of them, so
chunks joined end to end give the same numbers as one run.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _run(M, N, u, x0):
    n = x0.shape[0]
    m = u.shape[0]
    out = np.empty((m, n))
    x = x0.copy()
    for i in range(n):
        out[0, i] = x[i]
    nxt = np.empty(n)
    for j in range(m - 1):
        s = u[j] + u[j + 1]
        for i in range(n):
            acc = N[i] * s
            for k in range(n):
                acc += M[i, k] * x[k]
            nxt[i] = acc
        for i in range(n):
            x[i] = nxt[i]
            out[j + 1, i] = x[i]
    return out


@dataclass(frozen=True)
class LinearSystem:
    """ẋ = A·x + B·u with one input, discretised for step h."""

    A: np.ndarray
    B: np.ndarray
    h: float

    def __post_init__(self):
        a = np.atleast_2d(np.asarray(self.A, dtype=np.float64))
        b = np.asarray(self.B, dtype=np.float64).reshape(-1)
        eye = np.eye(a.shape[0])
        left = np.linalg.inv(eye - 0.5 * self.h * a)
        object.__setattr__(self, "A", a)
        object.__setattr__(self, "B", b)
        object.__setattr__(self, "_M", left @ (eye + 0.5 * self.h * a))
        object.__setattr__(self, "_N", left @ b * (0.5 * self.h))

    @property
    def order(self) -> int:
        return self.A.shape[0]

    def rest(self, u0: float = 0.0) -> np.ndarray:
        """The steady state for a constant input u0."""
        return np.linalg.solve(self.A, -self.B * u0)

    def run(self, u: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """States (len(u), order) for the input u at the grid points, x0 the state at u[0]."""
        return _run(self._M, self._N, np.ascontiguousarray(u, dtype=np.float64),
                    np.ascontiguousarray(x0, dtype=np.float64))


def first_order(tau_s: float, h: float) -> LinearSystem:
    """ẋ = (u − x)/τ."""
    return LinearSystem(np.array([[-1.0 / tau_s]]), np.array([1.0 / tau_s]), h)


def second_order(omega: float, zeta: float, h: float) -> LinearSystem:
    """ẍ = ω²(u − x) − 2ζω·ẋ, states (x, ẋ)."""
    return LinearSystem(np.array([[0.0, 1.0], [-omega ** 2, -2.0 * zeta * omega]]),
                        np.array([0.0, omega ** 2]), h)


def cascade(*systems: LinearSystem) -> LinearSystem:
    """Systems in series, each driven by the first state of the one before: one system whose
    states are theirs stacked, input the first one's."""
    h = systems[0].h
    n = sum(s.order for s in systems)
    A = np.zeros((n, n))
    B = np.zeros(n)
    at = 0
    prev = None
    for s in systems:
        k = s.order
        A[at:at + k, at:at + k] = s.A
        if prev is None:
            B[at:at + k] = s.B
        else:
            A[at:at + k, prev] = s.B        # driven by the previous system's output state
        prev = at
        at += k
    return LinearSystem(A, B, h)

"""A Jacobian for the engine's least-squares call that costs less than one simulation per
parameter and iteration: the diagnosis's trick, as an option of the one optimiser.

`SharedJacobian` is handed to `engine.least_squares` as its `jac`. At each iterate it returns
- the columns given as `frozen` unchanged (the candidates share the base fit's Spencer columns;
  only each effect's own columns are differenced), and
- the other columns by forward differences in threads (the compiled kernel releases the GIL)
  every `full_every` iterates, updated by Broyden's rank-one formula in between;
- a column given in `local` (a block's initial state: it moves only that block's residual)
  from a simulation of its own rows alone, so all the blocks' state columns together cost
  about one simulation of the record.

The residual at the iterate is the one the optimiser has just evaluated (`Evaluations` keeps
it), so a Broyden iterate costs no simulation at all. `iterations` counts the iterates (the
optimiser evaluates the Jacobian once at each accepted point) and ends the fit, by
`BudgetSpent`, when it passes `max_iter`.
"""
from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np


class BudgetSpent(Exception):
    """Raised from the Jacobian when the iteration budget is used up (the best point so far
    stands)."""


class Evaluations:
    """The residual as a function of the coordinate vector q, remembering the last point and
    the best one (what a fit stopped early returns)."""

    def __init__(self, residual_of_q: Callable[[np.ndarray], tuple[np.ndarray, object]]):
        self._residual_of_q = residual_of_q     # q -> (residual, anything to keep with it)
        self.last: tuple[np.ndarray, np.ndarray] | None = None
        self.best: tuple[float, np.ndarray, object] | None = None
        self._lock = threading.Lock()          # difference columns evaluate in threads

    def __call__(self, q: np.ndarray) -> np.ndarray:
        q = np.array(q, dtype=float)
        r, kept = self._residual_of_q(q)
        cost = float(r @ r)
        with self._lock:
            self.last = (q, r)
            if np.isfinite(cost) and (self.best is None or cost < self.best[0]):
                self.best = (cost, q, kept)
        return r

    def at(self, q: np.ndarray) -> np.ndarray:
        """The residual at q, from the last evaluation when it was there."""
        if self.last is not None and np.array_equal(self.last[0], q):
            return self.last[1]
        return self(q)


class SharedJacobian:
    def __init__(self, evaluations: Evaluations, steps: Sequence[float],
                 upper: Sequence[float], *, frozen: np.ndarray | None = None,
                 full_every: int = 3, max_iter: int | None = None,
                 pool: ThreadPoolExecutor | None = None,
                 on_iter: Callable[[int], None] | None = None,
                 local: dict[int, tuple[slice, Callable[[np.ndarray], np.ndarray]]]
                 | None = None):
        """`local[j] = (rows, residual_rows)`: column j is zero outside `rows`, and
        `residual_rows(q)` gives the residual's `rows` at q."""
        self.evaluations = evaluations
        self.local = local or {}
        self.steps = np.asarray(steps, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.frozen = frozen
        self.live = (list(range(len(self.steps))) if frozen is None else
                     [j for j in range(len(self.steps)) if np.isnan(frozen[0, j])])
        self.full_every = max(int(full_every), 1)
        self.max_iter = max_iter
        self.pool = pool
        self.on_iter = on_iter
        self.iterations = -1            # the first call is at the start, not an iterate
        self.J: np.ndarray | None = None
        self.fresh = False              # J is a finite-difference Jacobian at the last point
        self._difference_next = True
        self._previous: tuple[np.ndarray, np.ndarray] | None = None

    def __call__(self, q: np.ndarray) -> np.ndarray:
        q = np.array(q, dtype=float)
        r = self.evaluations.at(q)
        self.iterations += 1
        if self.iterations > 0:
            if self.on_iter is not None:
                self.on_iter(self.iterations)
            if self.max_iter is not None and self.iterations >= self.max_iter:
                raise BudgetSpent
        if self.J is None:
            self.J = np.empty((len(r), len(self.steps)))
            if self.frozen is not None:
                self.J[:] = self.frozen
        broyden = (self.frozen is None and not self._difference_next
                   and self.iterations % self.full_every != 0)
        if broyden:
            qp, rp = self._previous
            dq = q - qp
            self.J += np.outer(r - rp - self.J @ dq, dq) / max(float(dq @ dq), 1e-300)
            self.fresh = False
        else:
            self.difference(q, r)
        self._previous = (q, r)
        return self.J

    def difference_next(self) -> None:
        """Difference every live column at the next iterate, whatever `full_every` says."""
        self._difference_next = True

    def difference(self, q: np.ndarray, r: np.ndarray) -> None:
        """Forward-difference the live columns at q (stepping down at an upper bound)."""
        def column(j: int):
            h = self.steps[j]
            qj = q.copy()
            if qj[j] + h > self.upper[j]:
                h = -h
            qj[j] += h
            if j in self.local:
                rows, residual_rows = self.local[j]
                col = np.zeros_like(r)
                col[rows] = (residual_rows(qj) - r[rows]) / h
                return j, col
            return j, (self.evaluations(qj) - r) / h

        columns = (self.pool.map(column, self.live) if self.pool is not None
                   else map(column, self.live))
        for j, col in columns:
            self.J[:, j] = col
        self.fresh = True
        self._difference_next = False

"""Independent starts of one fit, raced: a start that is behind the lowest cost another start
has found stops early when, even at `PACE_MARGIN` times its pace, it could not end more than
`CLOSE` below that cost within `HORIZON` times the iterations it has run, nor before its
iteration budget runs out (`Race`). Its pace is the faster of its recent one (over `WINDOW`
iterations) and its average since its first iteration, so a start resting on a plateau between
two falls keeps the pace of its falls. The starts keep their own numbers; only those that
cannot win are cut short.

Which start is ahead at a given moment depends on how fast the starts run side by side, so a
start could in principle be stopped on one run and not on another; stopping one that would have
won needs it to speed up past the margin after the stop. On the sessions this was set on (both
generators, free play and current lag, short and standard records) no start that won was
stopped (see the README's diagnosis section).

`SlowFall` stops a single refit whose cost no longer falls (the diagnosis's base)."""
from __future__ import annotations

import math
import threading

WINDOW = 10          # iterations over which a start's recent pace is measured; none stops before
PACE_MARGIN = 2.0    # how much faster than its pace so far a start may yet become
CLOSE = 0.05         # a win by less than 5 % of the cost is not worth running on for
#: a start is judged over at most this many times the iterations it has run (and never beyond
#: its budget): a fit's pace falls as it converges, so a long budget at today's pace promises
#: what no start delivered (the centred start of the standard free-play session fell 5 % an
#: iteration from 153x to 91x the leader's cost in 11 iterations, then 0.2 % an iteration)
HORIZON = 2.0


class Race:
    """The lowest cost each start has reached; `entrant(max_iter)` for each start."""

    def __init__(self, close: float = CLOSE):
        self._lock = threading.Lock()
        self._best: list[float] = []
        self.close = close           # a win by less than this fraction is not worth running on

    def post(self, cost: float) -> None:
        """A cost reached elsewhere, to be beaten (a fit already done)."""
        with self._lock:
            self._best.append(cost)

    def entrant(self, max_iter: int) -> Entrant:
        with self._lock:
            self._best.append(math.inf)
            return Entrant(self, len(self._best) - 1, max_iter)

    def _report(self, index: int, cost: float) -> float:
        """Record a start's cost; the lowest cost of the others."""
        with self._lock:
            self._best[index] = min(self._best[index], cost)
            return min((c for k, c in enumerate(self._best) if k != index), default=math.inf)


class Entrant:
    """One start of a `Race`: `at(k, cost)` after each iteration (a refit's `on_cost`),
    `should_stop()` for its optimiser."""

    def __init__(self, race: Race, index: int, max_iter: int):
        self._race, self._index, self._max_iter = race, index, max_iter
        self._costs: dict[int, float] = {}
        self._first: tuple[int, float] | None = None
        self.stopped_at: int | None = None          # the iteration it was stopped at

    def at(self, iteration: int, cost: float) -> None:
        leader = self._race._report(self._index, cost)
        self._first = self._first or (iteration, cost)
        self._costs[iteration] = cost
        earlier = self._costs.get(iteration - WINDOW)
        if earlier is None or cost <= leader or self.stopped_at is not None:
            return
        k0, first = self._first
        pace = max(math.log(earlier / cost) / WINDOW,                  # log cost per iteration
                   math.log(first / cost) / max(iteration - k0, 1))
        left = min(max(self._max_iter - iteration, 0), HORIZON * (iteration - k0 + 1))
        if math.log(cost / ((1.0 - self._race.close) * leader)) > PACE_MARGIN * pace * left:
            self.stopped_at = iteration

    def should_stop(self) -> bool:
        return self.stopped_at is not None


class SlowFall:
    """A refit that has stopped paying: `at(k, cost)` (its `on_cost`) and `should_stop()`, true
    once the cost fell by less than `fraction` over the last `window` iterations. The base
    refit of the standard free-play session crept 0.35 % in its last 30 of 40 iterations; the
    ranking refits its reference with the candidates' effort anyway."""

    def __init__(self, window: int, fraction: float):
        self._window, self._fraction = window, fraction
        self._costs: dict[int, float] = {}
        self.stopped_at: int | None = None

    def at(self, iteration: int, cost: float) -> None:
        self._costs[iteration] = cost
        earlier = self._costs.get(iteration - self._window)
        if self.stopped_at is None and earlier is not None and \
                cost > (1.0 - self._fraction) * earlier:
            self.stopped_at = iteration

    def should_stop(self) -> bool:
        return self.stopped_at is not None

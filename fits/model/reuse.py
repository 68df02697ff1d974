"""A memo of Spencer runs over one record (`DamperModel.simulate`'s `reuse`).

A refit differences each parameter of a force or output effect (friction, a gas spring,
a channel skew, ...) at an unchanged Spencer part, and a series effect's first pass sees the
raw stroke whatever its compliance: without the memo each of those costs a whole simulation
(a quarter of a diagnosis ranking's runs, measured on the standard session). The runs are
deterministic, so a hit returns what the run would have: the same numbers to the bit.

The caller promises that every run it hands one memo sees the same record (a diagnosis keeps
one per block of its data). Kept arrays are read-only, so that no caller can change a result
another will be given.
"""
from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

#: bytes of kept runs per record (a diagnosis shares them out among its blocks by length):
#: 32 runs of the standard session's 105,000 samples
MAX_BYTES = 160 * 2**20
MAX_RUNS = 32


class SpencerRuns:
    def __init__(self, max_bytes: int = MAX_BYTES, max_runs: int = MAX_RUNS):
        self.max_bytes, self.max_runs = max_bytes, max_runs
        self._runs: OrderedDict[tuple, tuple] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()      # candidates refit side by side in threads
        self.hits = self.misses = 0

    def get(self, key: tuple) -> tuple | None:
        with self._lock:
            run = self._runs.get(key)
            if run is None:
                self.misses += 1
                return None
            self._runs.move_to_end(key)
            self.hits += 1
            return run

    def put(self, key: tuple, run: tuple) -> tuple:
        """Keep `run` (its arrays made read-only) under `key`, dropping the least recently
        used beyond the bounds (a run larger than them all is not kept); returns it."""
        size = 0
        for part in run:
            if isinstance(part, np.ndarray):
                part.flags.writeable = False
                size += part.nbytes
        with self._lock:
            if key not in self._runs:
                self._runs[key] = run
                self._bytes += size
            while self._runs and (len(self._runs) > self.max_runs
                                  or self._bytes > self.max_bytes):
                _, old = self._runs.popitem(last=False)
                self._bytes -= sum(p.nbytes for p in old if isinstance(p, np.ndarray))
        return run

    def __getstate__(self):
        # a memo travels empty (to a batch worker, say): the lock cannot, the runs need not
        return {"max_bytes": self.max_bytes, "max_runs": self.max_runs}

    def __setstate__(self, state):
        self.__init__(state["max_bytes"], state["max_runs"])

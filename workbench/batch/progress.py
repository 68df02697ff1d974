"""The batch's progress line on stderr: done, failed and remaining sessions, with an ETA.

    batch fit  37%|███████             | 74/200 [01:12<02:03 ETA] ok 71 · failed 3 · remaining 126

The ETA is tqdm's, from the rate of finished sessions so far (rows arrive as they finish).
"""
from __future__ import annotations

import sys

from tqdm import tqdm


def bar_format(label: str) -> str:
    label = label.replace("{", "{{").replace("}", "}}")
    return (label + " {percentage:3.0f}%|{bar:20}| {n_fmt}/{total_fmt} "
            "[{elapsed}<{remaining} ETA] {desc}")


class BatchProgress:
    def __init__(self, total: int, *, desc: str = "batch", enabled: bool = True, file=None):
        self.total = int(total)
        self.ok = 0
        self.failed = 0
        self._file = file or sys.stderr
        self._bar = tqdm(total=self.total, desc=self.counts, bar_format=bar_format(desc), file=self._file,
                         disable=not enabled, mininterval=0.5, dynamic_ncols=True, leave=True)
        self._show()

    @property
    def remaining(self) -> int:
        return self.total - self.ok - self.failed

    @property
    def counts(self) -> str:
        return f"ok {self.ok} · failed {self.failed} · remaining {self.remaining}"

    def update(self, row: dict) -> None:
        if row.get("status") == "ok":
            self.ok += 1
        else:
            self.failed += 1
        self._show()
        self._bar.update(1)

    def _show(self) -> None:
        self._bar.set_description_str(self.counts, refresh=False)

    def close(self) -> None:
        self._bar.close()

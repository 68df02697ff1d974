"""The batch's progress line on stderr: done, failed and remaining sessions, with an ETA.

    batch fit  37%|███▋      | 74/200 [01:12<02:03] ok 71 · failed 3 · remaining 126

The ETA is tqdm's, from the rate of finished sessions so far (rows arrive as they finish).
"""
from __future__ import annotations

import sys

from tqdm import tqdm

BAR_FORMAT = "{desc} {percentage:3.0f}%|{bar:20}| {n_fmt}/{total_fmt} [{elapsed}<{remaining} ETA] {postfix}"


class BatchProgress:
    def __init__(self, total: int, *, desc: str = "batch", enabled: bool = True, file=None):
        self.total = int(total)
        self.ok = 0
        self.failed = 0
        self._bar = tqdm(total=self.total, desc=desc, bar_format=BAR_FORMAT, file=file or sys.stderr,
                         disable=not enabled, mininterval=0.5, dynamic_ncols=True, leave=True)
        self._show()

    @property
    def remaining(self) -> int:
        return self.total - self.ok - self.failed

    def update(self, row: dict) -> None:
        if row.get("status") == "ok":
            self.ok += 1
        else:
            self.failed += 1
        self._show()
        self._bar.update(1)

    def _show(self) -> None:
        self._bar.set_postfix_str(f"ok {self.ok} · failed {self.failed} · remaining {self.remaining}",
                                  refresh=False)

    def write(self, line: str) -> None:
        """A line above the bar (the bar is redrawn below it)."""
        self._bar.write(line, file=self._bar.fp)

    def close(self) -> None:
        self._bar.close()

"""Replay backend: plays a recorded session back through the backend interface, at real time
(speed 1), faster (speed > 1) or as fast as possible (speed 0). Commands are ignored (the
record already holds what the rig did); reading past the end raises `EndOfRecord` once the
last (possibly short) block has been delivered."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from drivers.base import Backend, Block, ChannelCalibration, DaqFault, EndOfRecord


class ReplayBackend(Backend):
    name = "replay"
    provides_velocity = True

    def __init__(self, session_path: str | Path, *, speed: float = 0.0):
        from sessions import open_session

        self.session = open_session(session_path)
        super().__init__(float(self.session.metadata.get("sample_rate_Hz") or 1000.0))
        df = self.session.samples
        self._cols = {c: df[c].to_numpy() for c in ("time_s", "displacement_m", "velocity_m_s",
                                                     "force_N", "current_A")}
        self._cols["command_A"] = (df["command_A"].to_numpy() if "command_A" in df.columns
                                   else self._cols["current_A"])
        self.speed = float(speed)
        self._t0_wall: float | None = None
        self.commands: list[tuple[float, str, tuple]] = []   # what the loop asked for (ignored)

    @property
    def n_total(self) -> int:
        return len(self._cols["time_s"])

    def configure(self) -> None:
        pass

    def start(self) -> None:
        self.started = True
        self._t0_wall = time.monotonic()

    def read(self, n_samples: int, timeout_s: float = 10.0) -> Block:
        if not self.started:
            raise DaqFault("the replay was read before it was started")
        a = self.samples_read
        if a >= self.n_total:
            raise EndOfRecord()
        b = min(a + n_samples, self.n_total)
        if self.speed > 0:
            t = self._cols["time_s"]
            due = self._t0_wall + (t[b - 1] - t[0]) / self.speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        self.samples_read = b
        data = {k: v[a:b] for k, v in self._cols.items() if k != "time_s"}
        # replayed time restarts at zero so it lines up with the new session's clock
        return Block(a, self._cols["time_s"][a:b] - self._cols["time_s"][0], data)

    def next_time(self, n: int) -> np.ndarray:
        """The recorded clock (re-based to zero), which may have gaps (pauses); continued at
        the sample rate past the end of the record."""
        t = self._cols["time_s"]
        known = t[self.samples_read:self.samples_read + n] - t[0]
        extra = n - len(known)
        if extra > 0:
            last = t[-1] - t[0]
            known = np.concatenate((known, last + np.arange(1, extra + 1) / self.sample_rate_Hz))
        return known

    def set_current(self, current_A: float) -> None:
        self.commands.append((time.monotonic(), "current", (current_A,)))

    def set_motion(self, frequency_Hz: float, amplitude_m: float, ramp_s: float) -> None:
        self.commands.append((time.monotonic(), "motion", (frequency_Hz, amplitude_m, ramp_s)))

    def stop_motion(self) -> None:
        self.commands.append((time.monotonic(), "stop", ()))

    def safe_state(self) -> None:
        pass

    def channels(self) -> dict[str, ChannelCalibration]:
        chans = self.session.metadata.get("channels") or {}
        return {name: ChannelCalibration(name=name, physical=f"replay:{self.session.path}",
                                         kind="replay", units=str(d.get("units", "")))
                for name, d in chans.items() if isinstance(d, dict)}

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "source_session": str(self.session.path),
                "source_session_id": self.session.session_id, "speed": self.speed}

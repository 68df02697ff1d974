"""The simulated rig as a streaming backend (real time for the GUI, or as fast as possible).

Wraps `drivers.simrig.SimRigEngine`, the same physics as `simulate_session`; a command takes
effect at the next sample, so an acquisition that issues the protocol's commands at the step
boundaries records exactly what the fast path computes.
"""
from __future__ import annotations

import time
from typing import Any

from drivers.base import Backend, Block, ChannelCalibration, DaqFault
from drivers.simrig import TEMPERATURE, SimRigEngine, sim_channels


class SimBackend(Backend):
    name = "sim"
    provides_velocity = True

    def __init__(self, sample_rate_Hz: float = 1000.0, *, realtime: bool = False,
                 effects=None, seed: int = 0, damper=None, signal_chain=None,
                 fail_after_samples: int | None = None, thermal="default"):
        super().__init__(sample_rate_Hz)
        self.realtime = realtime
        kw = {} if thermal == "default" else {"thermal": thermal}
        self.engine = SimRigEngine(sample_rate_Hz=self.sample_rate_Hz, damper=damper,
                                   effects=effects, seed=seed, signal_chain=signal_chain, **kw)
        self.optional_columns = (TEMPERATURE,) if self.engine.heat is not None else ()
        self._t0_wall: float | None = None
        self.fail_after_samples = fail_after_samples   # fault injection for tests
        self.current_A = 0.0
        self.moving = False
        self.truth: dict[str, Any] = {}

    def configure(self) -> None:
        self.engine.warm_up()

    def start(self) -> None:
        self.started = True
        self._t0_wall = time.monotonic()

    def read(self, n_samples: int, timeout_s: float = 10.0) -> Block:
        if not self.started:
            raise DaqFault("the simulated rig was read before it was started")
        if self.fail_after_samples is not None and self.samples_read >= self.fail_after_samples:
            raise DaqFault("simulated device fault: the rig stopped answering")
        if self.realtime:
            # hardware timing: the block is complete when its last sample has been clocked in
            due = self._t0_wall + (self.samples_read + n_samples) / self.sample_rate_Hz
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        first = self.samples_read
        out = self.engine.read(n_samples)
        self.samples_read += n_samples
        self.truth = {k: out[k] for k in out if k.startswith("true_") or k == "end_stop"}
        data = {k: out[k] for k in ("displacement_m", "velocity_m_s", "force_N", "current_A",
                                    "command_A") + self.optional_columns}
        return Block(first, out["time_s"], data)

    def set_current(self, current_A: float) -> None:
        self.current_A = float(current_A)
        self.engine.set_current(current_A)

    def set_motion(self, frequency_Hz: float, amplitude_m: float, ramp_s: float) -> None:
        self.moving = frequency_Hz > 0
        self.engine.set_motion(frequency_Hz, amplitude_m, ramp_s)

    def stop_motion(self) -> None:
        self.moving = False
        self.engine.stop_motion()

    def safe_state(self) -> None:
        try:
            if self.current_A != 0.0:
                self.set_current(0.0)
            if self.moving:
                self.stop_motion()
        except Exception:   # safe_state never raises
            pass

    def channels(self) -> dict[str, ChannelCalibration]:
        return sim_channels(self.engine.signal_chain)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "realtime": self.realtime,
                "simulation": self.engine.describe()}

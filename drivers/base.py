"""The one interface every rig backend implements (NI-DAQmx, simulated rig, replay).

A backend owns the hardware: channels with their calibration, the coil-current output, the
shaker (where the rig lets software drive it) and hardware-timed continuous acquisition.
`workbench.acquire` drives it; nothing above this layer knows which backend it talks to.

Contract:
* `configure()` before `start()`; `start()` begins continuous acquisition at `sample_rate_Hz`.
* `read(n)` returns the next `n` samples per channel as a `Block` (fewer only at the end of a
  replayed record), timestamps from the sample clock: time = index / rate.
* Faults (overrun, vanished device, missing driver) raise `DaqFault` with one sentence for the
  user; the caller then calls `safe_state()`.
* `safe_state()` sets the coil current to zero and stops the shaker; it never raises and may be
  called at any time, any number of times (also before `start`, after a fault, after `close`).
"""
from __future__ import annotations

import abc
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

#: Channels the workbench records (schema columns); velocity is optional (derived if absent).
CHANNELS = ("displacement_m", "force_N", "current_A")


class DaqFault(RuntimeError):
    """A hardware or driver fault; `str()` is one sentence for the user."""

    kind = "fault"


class DriverMissing(DaqFault):
    kind = "driver_missing"


class BufferOverrun(DaqFault):
    kind = "overrun"


class DeviceLost(DaqFault):
    kind = "device_lost"


class EndOfRecord(Exception):
    """A replayed record has no more samples."""


@dataclass
class ChannelCalibration:
    """What a channel measures and how it is scaled: value = sensitivity·raw + offset."""

    name: str                         # schema column: force_N, displacement_m, current_A
    physical: str = ""                # e.g. cDAQ1Mod1/ai0
    kind: str = ""                    # force_bridge, lvdt, dc_lvdt, voltage, simulated, replay
    units: str = ""
    sensitivity: float = 1.0
    offset: float = 0.0
    range: tuple[float, float] | None = None
    calibration_date: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["range"] = list(self.range) if self.range else None
        return d


@dataclass
class Block:
    """Samples of every channel from sample index `first_index` on."""

    first_index: int
    time_s: np.ndarray
    data: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.time_s)


class Backend(abc.ABC):
    """Base class of rig backends; see the module docstring for the contract."""

    name = "backend"
    #: True when `read` returns a velocity channel (else it is derived from displacement).
    provides_velocity = False
    #: optional schema columns `read` returns in every block (e.g. "temperature_C"); the
    #: session records them beside the required ones
    optional_columns: tuple[str, ...] = ()
    #: The fastest sample clock the backend runs (Hz); faster protocols are refused.
    max_sample_rate_Hz = 100_000.0

    def __init__(self, sample_rate_Hz: float = 1000.0):
        self.sample_rate_Hz = float(sample_rate_Hz)
        self.samples_read = 0
        self.started = False

    @abc.abstractmethod
    def configure(self) -> None:
        """Create channels and timing (idempotent before `start`)."""

    @abc.abstractmethod
    def start(self) -> None:
        """Start hardware-timed continuous acquisition."""

    @abc.abstractmethod
    def read(self, n_samples: int, timeout_s: float = 10.0) -> Block:
        """The next `n_samples` of every channel (blocking)."""

    @abc.abstractmethod
    def set_current(self, current_A: float) -> None:
        """Command the coil current (A)."""

    @abc.abstractmethod
    def set_motion(self, frequency_Hz: float, amplitude_m: float, ramp_s: float) -> None:
        """Command the shaker: stroke frequency and amplitude, reached over `ramp_s`."""

    @abc.abstractmethod
    def stop_motion(self) -> None:
        """Stop the shaker as quickly as is safe."""

    @abc.abstractmethod
    def safe_state(self) -> None:
        """Current to zero and shaker stopped; never raises."""

    def stop(self) -> None:
        """Stop acquisition (the rig stays powered; call `safe_state` first)."""
        self.started = False

    def close(self) -> None:
        """Release the hardware."""
        self.safe_state()

    def channels(self) -> dict[str, ChannelCalibration]:
        """Channel descriptions with calibration (for the session metadata)."""
        return {}

    def rig_limits(self) -> dict[str, float]:
        """Safety limits the rig's own configuration sets (names of `workbench.safety.Limits`);
        with the built-ins they form the ceiling a protocol may only tighten. Empty: the
        built-in limits."""
        return {}

    def hardware_limits(self) -> dict[str, tuple[float, str]]:
        """The most the rig can measure or drive of a limited quantity, with what sets it,
        e.g. {"force_N": (10000.0, "the load cell's capacity")}: no limit may lie beyond it
        (an interlock on a saturated sensor never trips)."""
        return {}

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "sample_rate_Hz": self.sample_rate_Hz}

    def next_time(self, n: int) -> np.ndarray:
        """Sample-clock times of the next n samples (hardware timing: index / rate)."""
        return (self.samples_read + np.arange(n)) / self.sample_rate_Hz

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        try:
            self.safe_state()
        finally:
            self.close()
        return False

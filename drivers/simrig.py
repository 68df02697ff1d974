"""The simulated rig: shaker kinematics + damper physics + measuring chain, sample by sample.

`SimRigEngine` is the one implementation of the physics. It produces the record block by
block (any block sizes give the same numbers), and takes commands (coil current, shaker
motion) at sample-exact times. Two front ends use it:

* `simulate_session(protocol, ...)` — the fast path: runs a whole protocol as fast as the
  damper integrator allows and returns (samples, metadata) in the session format;
* `drivers.simbackend.SimBackend` — the streaming `Backend` for acquisition (real time or as
  fast as possible), driven by `workbench.acquire`.

Damper: `fits.spencer.parameters.sim_rig_damper()` unless given (current-dependent, field lag η), simulated
by the composite model `fits.model.damper.DamperModel` with any effects of the diagnosis catalogue
(`fits.model.effects`) switched on by name, `{"thermal_fade": {"fade_per_kJ": 0.05}}`.
`channel_skew` (`delay_s`) is a property of the measuring chain, not of the damper: it is
handled here, exactly, by sampling the force physics at t − delay (see signal_chain.py).

Temperature: a thermocouple on the damper body (`temperature_C`) reads a lumped thermal model
heated by the damper's dissipated power and the coil's I²R (drivers/thermal.py); `thermal=None`
leaves the channel out. It is a sensor only: the damper's own thermal fade, when injected, is
the `thermal_fade` effect's, driven by the heat the model dissipates.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from drivers.base import ChannelCalibration
from drivers.shaker import SliderCrank
from drivers.signal_chain import NoiseSource, SignalChain
from drivers.thermal import ThermalModel, ThermalState
from fits.spencer import parameters as spencer

SKEW_EFFECT = "channel_skew"
SKEW_PARAM_NAMES = ("delay_s", "tau_s")      # the catalogue calls it delay_s
MEASURED = ("displacement_m", "velocity_m_s", "force_N", "current_A")
TEMPERATURE = "temperature_C"
#: noise streams, one per channel; the temperature's comes last so that adding it left the
#: other channels' noise (and every recorded session's numbers) unchanged
NOISE_STREAMS = MEASURED + (TEMPERATURE,)


def _split_effects(effects: Mapping[str, Mapping[str, float]] | None):
    """(force delay from channel_skew, the damper effects proper)."""
    effects = {k: dict(v or {}) for k, v in (effects or {}).items()}
    tau = 0.0
    if SKEW_EFFECT in effects:
        params = effects.pop(SKEW_EFFECT)
        found = [params[k] for k in SKEW_PARAM_NAMES if k in params]
        if len(found) != 1 or len(params) != 1:
            raise ValueError(f"{SKEW_EFFECT} takes one parameter, delay_s (force delay in s)")
        tau = float(found[0])
    return tau, effects


class DamperPhysics:
    """Damper force with its internal state carried from block to block.

    The composite model `fits.model.damper.DamperModel` (Spencer + catalogue effects) integrates each
    block continuing from the previous block's last sample, so any block sizes give the same
    force to rounding. The very first call gets one extra sample in front (the rig at rest,
    command 0 A, one sample before t = 0) so the coil field starts from zero.
    """

    def __init__(self, damper: spencer.SpencerParams, effects: Mapping[str, Mapping] | None):
        from fits.model.damper import DamperModel

        self.damper = damper
        self.effects = {k: dict(v) for k, v in (effects or {}).items()}
        try:
            self.model = DamperModel(damper, self.effects)
        except KeyError as exc:
            raise ValueError(str(exc.args[0]) if exc.args else str(exc)) from None
        self.needs_acceleration = "fluid_inertia" in self.effects
        self.state = None

    def step(self, t: np.ndarray, x: np.ndarray, v: np.ndarray, cmd: np.ndarray,
             a: np.ndarray | None = None, *, prefix: bool = False) -> np.ndarray:
        """Force at the samples; with `prefix` the first sample is the rest sample (dropped)."""
        out, self.state = self.model.simulate(t, x, v, cmd, acceleration_m_s2=a,
                                              state=self.state, components=False)
        return out.force_N[1:] if prefix else out.force_N


@dataclass
class SimRigEngine:
    """The whole simulated rig. Time is the sample count over the rate (hardware timing)."""

    sample_rate_Hz: float = 1000.0
    damper: spencer.SpencerParams | None = None
    effects: Mapping[str, Mapping[str, float]] | None = None
    seed: int = 0
    signal_chain: SignalChain | None = None
    shaker: SliderCrank = field(default_factory=SliderCrank)
    thermal: ThermalModel | None = field(default_factory=ThermalModel)

    def __post_init__(self):
        self.damper = self.damper or spencer.sim_rig_damper()
        tau, damper_effects = _split_effects(self.effects)
        chain = self.signal_chain or SignalChain()
        if tau:
            chain = chain.with_delay(tau)
        self.signal_chain = chain
        self.physics = DamperPhysics(self.damper, damper_effects)
        self.noise = NoiseSource(self.seed, NOISE_STREAMS)
        self.heat = None if self.thermal is None else ThermalState(self.thermal,
                                                                   1.0 / self.sample_rate_Hz)
        self.n_done = 0
        self._cmd_t = [-math.inf]
        self._cmd_A = [0.0]

    # --- commands, applied from the next sample on -----------------------------------------
    @property
    def now_s(self) -> float:
        """Time of the next sample to be produced."""
        return self.n_done / self.sample_rate_Hz

    def set_current(self, current_A: float) -> None:
        self._cmd_t.append(self.now_s)
        self._cmd_A.append(float(current_A))

    def set_motion(self, frequency_Hz: float, amplitude_m: float, ramp_s: float) -> None:
        self.shaker.command(self.now_s, frequency_Hz, amplitude_m, ramp_s)

    def stop_motion(self, ramp_s: float = 0.1) -> None:
        self.shaker.stop(self.now_s, ramp_s)

    def command_at(self, t: np.ndarray) -> np.ndarray:
        idx = np.searchsorted(np.asarray(self._cmd_t), t, side="right") - 1
        return np.asarray(self._cmd_A)[np.clip(idx, 0, None)]

    # --- the record ---------------------------------------------------------------------------
    def read(self, n: int) -> dict[str, np.ndarray]:
        """The next n samples: measured channels plus `command_A`, `end_stop` and the truth
        (`true_*`, for tests and the safety model; the session keeps only measured channels)."""
        rate = self.sample_rate_Hz
        t = (self.n_done + np.arange(n)) / rate
        tau = self.signal_chain.force_delay_s
        x, v, hit = self.shaker.motion(t)
        if tau:
            tp = t - tau
            xp, vp, _ = self.shaker.motion(tp)
        else:
            tp, xp, vp = t, x, v
        cmd_p = self.command_at(tp)
        first = self.n_done == 0
        if first:   # the rest sample one interval before t = 0 (command 0 A)
            t_rest = np.array([tp[0] - 1.0 / rate])
            x_rest, v_rest, _ = self.shaker.motion(t_rest)
            tp, xp, vp = (np.concatenate((t_rest, tp)), np.concatenate((x_rest, xp)),
                          np.concatenate((v_rest, vp)))
            cmd_p = np.concatenate(([0.0], cmd_p))
        acc = self._acceleration(tp) if self.physics.needs_acceleration else None
        force = self.physics.step(tp, xp, vp, cmd_p, acc, prefix=first)
        if first:
            cmd_p = cmd_p[1:]
        cmd = self.command_at(t) if tau else cmd_p
        chans = self.signal_chain.channels
        true = {"displacement_m": x, "velocity_m_s": v, "force_N": force, "current_A": cmd}
        out = {"time_s": t, "command_A": cmd.copy(), "end_stop": hit}
        for name in MEASURED:
            out[name] = chans[name].convert(true[name], self.noise.draw(name, n))
            out[f"true_{name}"] = true[name]
        if self.heat is not None:
            temp = self.heat.advance(force, vp[-n:], cmd_p)
            noise = self.noise.draw(TEMPERATURE, n)
            out[TEMPERATURE] = chans[TEMPERATURE].convert(temp, noise) \
                if TEMPERATURE in chans else temp
            out[f"true_{TEMPERATURE}"] = temp
        self.n_done += n
        return out

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the damper kernels on a throwaway copy, so the
        first real block is not seconds late (matters in real time)."""
        probe = DamperPhysics(self.damper, self.physics.effects)
        t = np.arange(4) / self.sample_rate_Hz
        probe.step(t, 1e-3 * t, np.full(4, 1e-3), np.zeros(4),
                   np.zeros(4) if probe.needs_acceleration else None)

    def _acceleration(self, t: np.ndarray, h: float = 1e-5) -> np.ndarray:
        """Piston acceleration by a central difference of the analytic velocity (error ~h²)."""
        _, v_plus, _ = self.shaker.motion(t + h)
        _, v_minus, _ = self.shaker.motion(t - h)
        return (v_plus - v_minus) / (2.0 * h)

    def describe(self) -> dict[str, Any]:
        return {"damper": _describe_damper(self.damper), "effects": {k: dict(v) for k, v in
                                                              (self.effects or {}).items()},
                "seed": int(self.seed), "signal_chain": self.signal_chain.to_dict(),
                "shaker": {"rod_length_m": self.shaker.rod_length_m,
                           "end_stop_m": self.shaker.end_stop_m},
                "thermal": None if self.thermal is None else self.thermal.to_dict()}


def sim_channels(chain: SignalChain) -> dict[str, ChannelCalibration]:
    """Channel descriptions (with calibration) of the simulated rig, for session metadata."""
    units = {"displacement_m": "m", "velocity_m_s": "m/s", "force_N": "N", "current_A": "A",
             TEMPERATURE: "°C"}
    sensors = {"displacement_m": "simulated LVDT", "velocity_m_s": "simulated crank encoder",
               "force_N": "simulated load cell", "current_A": "simulated coil current monitor",
               TEMPERATURE: "simulated thermocouple on the damper body"}
    out = {}
    for name, ch in chain.channels.items():
        if name not in units:
            continue
        extra = {"sensor": sensors.get(name, name), "bits": ch.bits, "lsb": ch.lsb,
                 "noise_sigma": ch.noise_sigma}
        if name == "force_N":
            extra["delay_s"] = chain.force_delay_s
        out[name] = ChannelCalibration(name=name, physical="sim", kind="simulated",
                                       units=units.get(name, ""), sensitivity=1.0,
                                       offset=ch.offset, range=(ch.range_min, ch.range_max),
                                       extra=extra)
    return out


def segment_record(protocol, k: int, times: tuple[float, float, float], n_samples: int,
                   dt_s: float) -> dict[str, Any]:
    """Segment metadata of protocol step k (settle interval flagged)."""
    step = protocol.steps[k]
    start, record_start, stop = times
    return {"segment": k, "current_A": step.current_A, "frequency_Hz": step.frequency_Hz,
            "amplitude_m": step.amplitude_m, "record_s": step.record_s, "settle_s": step.settle_s,
            "start_s": start, "stop_s": stop - dt_s, "settle_start_s": start,
            "settle_stop_s": record_start, "record_start_s": record_start,
            "n_samples": n_samples, **step_extras(step)}


def step_extras(step) -> dict[str, Any]:
    """The step's lab keys (test, warm-up cycles, target peak velocity) for its segment."""
    extras = getattr(step, "segment_extras", None)
    return extras() if extras else {}


def simulate_session(protocol, *, effects: Mapping[str, Mapping[str, float]] | None = None,
                     seed: int = 0, damper: spencer.SpencerParams | None = None,
                     signal_chain: SignalChain | None = None,
                     block_samples: int | None = None,
                     thermal: ThermalModel | None | str = "default",
                     ) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Run a protocol on the simulated rig as fast as possible.

    Returns the sample table (sessions/schema.py columns plus `command_A`) and the session
    metadata (protocol, channels, segments with settle intervals, events). The injected truth
    (damper, effects, seed) is under metadata["simulation"]; a diagnosis must not read it.
    `thermal` is the temperature channel's model (default `ThermalModel()`; None: no channel).
    """
    engine = SimRigEngine(sample_rate_Hz=protocol.sample_rate_Hz, damper=damper,
                          effects=effects, seed=seed, signal_chain=signal_chain,
                          thermal=ThermalModel() if thermal == "default" else thermal)
    dt = 1.0 / protocol.sample_rate_Hz
    parts, segments, events = [], [], []
    for k, (step, times) in enumerate(zip(protocol.steps, protocol.step_times())):
        n = int(round((times[2] - times[0]) * protocol.sample_rate_Hz))
        engine.set_current(step.current_A)
        engine.set_motion(step.frequency_Hz, step.amplitude_m, protocol.step_ramp_s(k))
        events.append({"time_s": times[0], "kind": "current_step",
                       "message": f"step {k + 1}: {step.current_A:g} A, {step.frequency_Hz:g} Hz, "
                                  f"{step.amplitude_m * 1e3:g} mm"})
        chunk = n if not block_samples else block_samples
        done = 0
        while done < n:
            m = min(chunk, n - done)
            block = engine.read(m)
            block["segment"] = np.full(m, k, dtype=np.int32)
            parts.append(block)
            done += m
        segments.append(segment_record(protocol, k, times, n, dt))
    cols = ("time_s", "displacement_m", "velocity_m_s", "force_N", "current_A", "segment",
            "command_A") + ((TEMPERATURE,) if engine.heat is not None else ())
    samples = pd.DataFrame({c: np.concatenate([p[c] for p in parts]) for c in cols})
    samples["segment"] = samples["segment"].astype("int32")
    metadata = {
        "source": "sim", "protocol": protocol.to_dict(), "sample_rate_Hz": protocol.sample_rate_Hz,
        "channels": {k: c.to_dict() for k, c in sim_channels(engine.signal_chain).items()},
        "segments": segments, "events": events,
        "simulation": engine.describe(), "status": "complete",
    }
    return samples, metadata


def _describe_damper(damper) -> dict[str, Any]:
    """JSON-able description of any damper the composite model accepts."""
    if hasattr(damper, "to_dict"):
        return {"type": type(damper).__name__, **damper.to_dict()}
    if isinstance(damper, spencer.CurrentTable):
        return {"type": "CurrentTable", "levels": damper.levels.tolist(),
                "rows": damper.rows.tolist(), "columns": list(spencer.LEVEL_PARAM_NAMES),
                "extrapolate": bool(damper.extrapolate)}
    return {"type": type(damper).__name__, "repr": repr(damper)}

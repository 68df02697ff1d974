"""Test protocols of generator B: what the rig strokes and which current it commands, when.

One recording per protocol, the rig stroking throughout: it rests for `rest_s`, ramps the
stroke up from mid-stroke (a raised cosine of the amplitude over `ramp_s`), runs the steps back
to back — the coil current steps between them while the rig keeps stroking — then ramps the
stroke down over `stop_s` and rests for `post_s`. Stroke: x = −X·e(t)·cos φ(t), phase
continuous; a step that changes the frequency must begin at a reversal (sin φ = 0), which the
durations below are chosen for, so the velocity is continuous and only the acceleration jumps.

Steps are ordered so that the current changes at every step boundary (frequency the outer loop,
current the inner): an importer that splits a file where the current steps then finds every step.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

STANDARD_RATE_HZ = 2000.0
SHORT_RATE_HZ = 800.0


@dataclass(frozen=True)
class Step:
    current_A: float
    frequency_Hz: float
    duration_s: float
    amplitude_m: float = 0.010


@dataclass(frozen=True)
class Protocol:
    name: str
    steps: tuple[Step, ...]
    sample_rate_Hz: float
    rest_s: float = 0.4
    ramp_s: float = 1.0
    stop_s: float = 0.6
    post_s: float = 0.3

    def __post_init__(self):
        amps = {s.amplitude_m for s in self.steps}
        if len(amps) != 1:
            raise ValueError("generator B's protocols stroke at one amplitude")
        phase = self._phases()
        for k in range(1, len(self.steps)):
            if self.steps[k].frequency_Hz != self.steps[k - 1].frequency_Hz and \
                    abs(math.sin(phase[k])) > 1e-9:
                raise ValueError(f"step {k} changes the frequency away from a reversal")

    # --- timeline ---------------------------------------------------------------------------
    @property
    def amplitude_m(self) -> float:
        return self.steps[0].amplitude_m

    @property
    def motion_start_s(self) -> float:
        return self.rest_s

    def boundaries(self) -> np.ndarray:
        """Start time of each step and the end of the recording (len = steps + 1). The first
        step holds the rest and the ramp up, the last the ramp down and the rest after it."""
        t = [0.0, self.rest_s + self.ramp_s + self.steps[0].duration_s]
        for s in self.steps[1:]:
            t.append(t[-1] + s.duration_s)
        t[-1] += self.stop_s + self.post_s
        return np.array(t)

    @property
    def stop_start_s(self) -> float:
        """When the stroke starts to ramp down."""
        return float(self.boundaries()[-1] - self.stop_s - self.post_s)

    @property
    def total_s(self) -> float:
        return float(self.boundaries()[-1])

    def _phases(self) -> np.ndarray:
        """Stroke phase at each step's start (the first: at the start of motion)."""
        ph = [0.0]
        first = self.ramp_s + self.steps[0].duration_s
        durations = [first] + [s.duration_s for s in self.steps[1:]]
        for s, d in zip(self.steps[:-1], durations[:-1]):
            ph.append(ph[-1] + 2.0 * math.pi * s.frequency_Hz * d)
        return np.array(ph)

    def step_of(self, t: np.ndarray) -> np.ndarray:
        b = self.boundaries()
        return np.clip(np.searchsorted(b, t, side="right") - 1, 0, len(self.steps) - 1)

    # --- the rig's stroke -------------------------------------------------------------------
    def _envelope(self, t):
        """e, ė, ë of the amplitude: raised-cosine ramps up and down."""
        e = np.zeros_like(t)
        de = np.zeros_like(t)
        dde = np.zeros_like(t)
        t_up, t_dn = self.motion_start_s, self.stop_start_s
        for a, dur, sign in ((t_up, self.ramp_s, 1.0), (t_dn, self.stop_s, -1.0)):
            s = (t - a) / dur
            inside = (s >= 0) & (s < 1)
            e[inside] = (0.5 * (1 - np.cos(np.pi * s[inside])) if sign > 0
                         else 0.5 * (1 + np.cos(np.pi * s[inside])))
            de[inside] = sign * 0.5 * np.pi / dur * np.sin(np.pi * s[inside])
            dde[inside] = sign * 0.5 * (np.pi / dur) ** 2 * np.cos(np.pi * s[inside])
        e[(t >= t_up + self.ramp_s) & (t < t_dn)] = 1.0
        return e, de, dde

    def stroke(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rig stroke x (m), velocity and acceleration at times t (analytic)."""
        t = np.asarray(t, dtype=np.float64)
        k = self.step_of(t)
        b = self.boundaries()
        freq = np.array([s.frequency_Hz for s in self.steps])[k]
        omega = 2.0 * np.pi * freq
        start = np.where(k == 0, self.motion_start_s, b[k])
        phi = self._phases()[k] + omega * (t - start)
        e, de, dde = self._envelope(t)
        X = self.amplitude_m
        c, s = np.cos(phi), np.sin(phi)
        x = -X * e * c
        v = -X * (de * c - e * omega * s)
        a = -X * (dde * c - 2.0 * de * omega * s - e * omega ** 2 * c)
        return x, v, a

    def command(self, t) -> np.ndarray:
        """Commanded coil current: the step's level from its start (0 before t = 0)."""
        t = np.asarray(t, dtype=np.float64)
        cur = np.array([s.current_A for s in self.steps])[self.step_of(t)]
        return np.where(t < 0.0, 0.0, cur)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["steps"] = [asdict(s) for s in self.steps]
        return d


# --- the protocols -----------------------------------------------------------------------------

def standard(short: bool = False) -> Protocol:
    """5 currents × 1, 2, 4 Hz × ±10 mm, 7 s per step at 2 kHz; short: 0, 0.5, 1 A × 1, 4 Hz ×
    2.5 s at 800 Hz."""
    if short:
        steps = [Step(c, f, 2.5) for f in (1.0, 4.0) for c in (0.0, 0.5, 1.0)]
        return Protocol("b-standard-short", tuple(steps), SHORT_RATE_HZ)
    steps = [Step(c, f, 7.0) for f in (1.0, 2.0, 4.0) for c in (0.0, 0.25, 0.5, 0.75, 1.0)]
    return Protocol("b-standard", tuple(steps), STANDARD_RATE_HZ)


#: current sequence of the current-step protocol (every change at least 0.25 A)
STEP_SEQUENCE = (0.0, 0.75, 0.25, 1.0, 0.5, 0.0, 1.0, 0.5)


def current_steps(short: bool = False, dwell_s: float = 0.75) -> Protocol:
    """Current steps every `dwell_s` while stroking at 1, 2, 4 Hz (short: 1, 4 Hz)."""
    freqs = (1.0, 4.0) if short else (1.0, 2.0, 4.0)
    steps = [Step(c, f, dwell_s) for f in freqs for c in STEP_SEQUENCE]
    return Protocol("b-current-steps" + ("-short" if short else ""), tuple(steps),
                    SHORT_RATE_HZ if short else STANDARD_RATE_HZ)


def hot_run(short: bool = False) -> Protocol:
    """A brief characterisation, a long hot run at 1 A, 4 Hz (≥ 60 s; short: 25 s), a tail."""
    d = 2.0 if short else 3.0
    base = [Step(c, 1.0, d) for c in (0.0, 0.5, 1.0)] + [Step(c, 4.0, d) for c in (0.5, 1.0, 0.0)]
    hot = Step(1.0, 4.0, 25.0 if short else 60.0)
    tail = Step(0.5, 2.0, 4.0 if short else 6.0)
    return Protocol("b-hot-run" + ("-short" if short else ""), tuple(base + [hot, tail]),
                    SHORT_RATE_HZ if short else STANDARD_RATE_HZ)


def protocol_for(case: str, short: bool = False) -> Protocol:
    if case == "current_lag":
        return current_steps(short)
    if case == "thermal_fade":
        return hot_run(short)
    return standard(short)

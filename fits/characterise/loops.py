"""Force–displacement loops: the energy each cycle dissipates and the equivalent damping.

    E     = ∮ F dx           (J; the loop's area, positive for a damper that dissipates)
    c_eq  = E / (π·ω·X²)     (N·s/m; the linear damper that dissipates E on the same sine)

For F = c·v on x = X·sin ωt, E = π·c·ω·X², so c_eq = c. ∮ F dx is the closed-polygon
trapezoid sum over one cycle's samples, the loop closed from its last sample back to its
first. X is half the cycle's stroke and ω = 2π/period, both of that cycle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fits.characterise.curves import StepCycles, plain

LOOP_POINTS = 400          # a kept loop is thinned to at most this many samples


def closed(x, y):
    """A loop's arrays with the first point repeated at the end (drawn closed)."""
    return np.concatenate((x, x[:1])), np.concatenate((y, y[:1]))


def loop_energy(displacement_m: np.ndarray, force_N: np.ndarray) -> float:
    """∮ F dx of one closed loop (J): trapezoids between samples, closed back to the first."""
    xc, fc = closed(np.asarray(displacement_m, dtype=float), np.asarray(force_N, dtype=float))
    return float(np.sum(0.5 * (fc[1:] + fc[:-1]) * np.diff(xc)))


def equivalent_damping(energy_J: float, omega_rad_s: float, amplitude_m: float) -> float:
    """c_eq = E / (π·ω·X²) in N·s/m."""
    if not (omega_rad_s > 0 and amplitude_m > 0):
        return float("nan")
    return energy_J / (math.pi * omega_rad_s * amplitude_m ** 2)


@dataclass
class Loop:
    segment: int
    label: str
    test: str
    current_A: float
    frequency_Hz: float
    amplitude_m: float
    peak_velocity_m_s: float     # ω·X
    energy_J: float              # mean over the evaluated cycles
    energy_per_cycle_J: np.ndarray
    c_eq_Ns_m: float
    power_W: float               # E·f: the mean power the damper takes from the stroke
    x_m: np.ndarray              # the last evaluated cycle (thinned), for plots
    force_N: np.ndarray
    temperature_C: float | None = None
    fullness: float | None = None     # set by quality: E / (stroke × force swing)

    def to_dict(self) -> dict:
        return plain(self, skip=("x_m", "force_N"))


def loop_of(sc: StepCycles) -> Loop | None:
    s = sc.step
    if not len(sc.evaluated):
        return None
    rows = [sc.cycles.rows(k) for k in sc.evaluated]
    e = np.array([loop_energy(s.displacement_m[sl], s.force_N[sl]) for sl in rows])
    amps = [0.5 * float(np.ptp(s.displacement_m[sl])) for sl in rows]
    omegas = [2.0 * math.pi / sc.cycles.period_s(k) for k in sc.evaluated]
    cs = [equivalent_damping(*c) for c in zip(e, omegas, amps)]
    last = rows[-1]
    step = max(1, int(math.ceil((last.stop - last.start) / LOOP_POINTS)))
    f_hz = float(np.mean(omegas) / (2.0 * math.pi))
    temp = None if s.temperature_C is None else float(np.mean(s.temperature_C[sc.evaluated_rows]))
    return Loop(s.segment, s.label, s.test, s.current_A, f_hz, float(np.mean(amps)),
                float(np.mean(omegas) * np.mean(amps)), float(e.mean()), e,
                float(np.mean(cs)), float(e.mean() * f_hz),
                s.displacement_m[last][::step].copy(), s.force_N[last][::step].copy(), temp)

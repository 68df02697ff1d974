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

from fits.characterise.curves import StepCycles

LOOP_POINTS = 400          # a kept loop is thinned to at most this many samples


def loop_energy(displacement_m: np.ndarray, force_N: np.ndarray) -> float:
    """∮ F dx of one closed loop (J): trapezoids between samples, closed back to the first."""
    x = np.asarray(displacement_m, dtype=float)
    f = np.asarray(force_N, dtype=float)
    xc = np.concatenate((x, x[:1]))
    fc = np.concatenate((f, f[:1]))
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
        return {"segment": self.segment, "label": self.label, "test": self.test,
                "current_A": self.current_A, "frequency_Hz": self.frequency_Hz,
                "amplitude_m": self.amplitude_m, "peak_velocity_m_s": self.peak_velocity_m_s,
                "energy_J": self.energy_J, "energy_per_cycle_J": self.energy_per_cycle_J.tolist(),
                "c_eq_Ns_m": self.c_eq_Ns_m, "power_W": self.power_W,
                "temperature_C": self.temperature_C, "fullness": self.fullness}


def loop_of(sc: StepCycles) -> Loop | None:
    s = sc.step
    if not len(sc.evaluated):
        return None
    energies, cs, amps, omegas = [], [], [], []
    for k in sc.evaluated:
        sl = sc.cycles.rows(k)
        e = loop_energy(s.displacement_m[sl], s.force_N[sl])
        x = s.displacement_m[sl]
        amp = 0.5 * float(np.max(x) - np.min(x))
        omega = 2.0 * math.pi / sc.cycles.period_s(k)
        energies.append(e)
        cs.append(equivalent_damping(e, omega, amp))
        amps.append(amp)
        omegas.append(omega)
    last = sc.cycles.rows(sc.evaluated[-1])
    step = max(1, int(math.ceil((last.stop - last.start) / LOOP_POINTS)))
    e = np.array(energies)
    f_hz = float(np.mean(omegas) / (2.0 * math.pi))
    temp = None
    if s.temperature_C is not None:
        first = sc.cycles.rows(sc.evaluated[0])
        temp = float(np.mean(s.temperature_C[first.start:last.stop]))
    return Loop(s.segment, s.label, s.test, s.current_A, f_hz, float(np.mean(amps)),
                float(np.mean(omegas) * np.mean(amps)), float(e.mean()), e,
                float(np.mean(cs)), float(e.mean() * f_hz),
                s.displacement_m[last][::step].copy(), s.force_N[last][::step].copy(), temp)

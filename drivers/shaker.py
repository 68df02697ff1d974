"""Slider-crank shaker kinematics with smooth amplitude and speed ramps and mechanical end stops.

The crank (radius r = stroke amplitude, connecting rod L) turns at ω(t); the piston position is

    x(θ, r) = r·sin θ + (√(L² − r²·cos²θ) − L) + r²/(4L)

(the last term centres the mean; the rod adds a second harmonic of relative size r/(4L)).
Amplitude (a variable-eccentric crank) and speed change along raised-cosine ramps, so position
and velocity stay continuous across protocol steps. The rig's end stops clip the stroke.
Everything is vectorised over time: any block of sample times can be evaluated independently,
which is what makes the streaming and the fast simulation paths identical.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _smooth(tau: np.ndarray) -> np.ndarray:
    """Raised-cosine-like smoothstep 3τ² − 2τ³ on [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau * tau * (3.0 - 2.0 * tau)


def _smooth_rate(tau: np.ndarray) -> np.ndarray:
    inside = (tau > 0.0) & (tau < 1.0)
    return np.where(inside, 6.0 * tau * (1.0 - tau), 0.0)


def _smooth_integral(tau: np.ndarray) -> np.ndarray:
    """∫₀^τ smoothstep = τ³ − τ⁴/2 (τ ≤ 1), continued linearly after the ramp."""
    t = np.clip(tau, 0.0, 1.0)
    return t**3 - 0.5 * t**4 + np.maximum(tau - 1.0, 0.0)


@dataclass(frozen=True)
class _Leg:
    """Motion from t0 on: speed and amplitude ramp from (ω0, r0) to (ω1, r1) over ramp_s."""

    t0: float
    theta0: float
    omega0: float
    omega1: float
    r0: float
    r1: float
    ramp_s: float


@dataclass
class SliderCrank:
    """The shaker: a motion schedule built from commands, evaluated at any times."""

    rod_length_m: float = 0.25
    end_stop_m: float = 0.030            # mechanical travel limit of the rig (± about centre)
    legs: list[_Leg] = field(default_factory=lambda: [_Leg(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)])

    def command(self, t_s: float, frequency_Hz: float, amplitude_m: float, ramp_s: float) -> None:
        """From t_s on, ramp to a new crank speed and amplitude over ramp_s (smoothly)."""
        last = self.legs[-1]
        if t_s < last.t0:
            raise ValueError("shaker commands must come in time order")
        theta, omega, r, _ = self._state(np.array([t_s]))
        self.legs.append(_Leg(float(t_s), float(theta[0]), float(omega[0]),
                              2.0 * math.pi * float(frequency_Hz), float(r[0]),
                              float(amplitude_m), max(float(ramp_s), 0.0)))

    def stop(self, t_s: float, ramp_s: float = 0.1) -> None:
        """Brake the crank to standstill (amplitude kept: the piston stays where it stops)."""
        _, _, r, _ = self._state(np.array([t_s]))
        self.command(t_s, 0.0, float(r[0]), ramp_s)

    def _state(self, t: np.ndarray):
        """θ, ω, r, ṙ at times t."""
        t = np.asarray(t, dtype=np.float64)
        starts = np.array([leg.t0 for leg in self.legs])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, None)
        theta = np.empty_like(t)
        omega = np.empty_like(t)
        r = np.empty_like(t)
        rdot = np.empty_like(t)
        for k in np.unique(idx):
            leg = self.legs[k]
            m = idx == k
            dt = t[m] - leg.t0
            if leg.ramp_s > 0:
                tau = dt / leg.ramp_s
                s, ds = _smooth(tau), _smooth_rate(tau) / leg.ramp_s
                theta[m] = leg.theta0 + leg.omega0 * dt + (leg.omega1 - leg.omega0) * leg.ramp_s \
                    * _smooth_integral(tau)
            else:
                s, ds = np.ones_like(dt), np.zeros_like(dt)
                theta[m] = leg.theta0 + leg.omega1 * dt
            omega[m] = leg.omega0 + (leg.omega1 - leg.omega0) * s
            r[m] = leg.r0 + (leg.r1 - leg.r0) * s
            rdot[m] = (leg.r1 - leg.r0) * ds
        return theta, omega, r, rdot

    def motion(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Piston displacement (m), velocity (m/s) and an end-stop flag at times t."""
        theta, omega, r, rdot = self._state(t)
        L = self.rod_length_m
        c, s = np.cos(theta), np.sin(theta)
        root = np.sqrt(L * L - (r * c) ** 2)
        x = r * s + (root - L) + r * r / (4.0 * L)
        dx_dtheta = r * c + (r * r * c * s) / root
        dx_dr = s - r * c * c / root + r / (2.0 * L)
        v = dx_dtheta * omega + dx_dr * rdot
        hit = np.abs(x) >= self.end_stop_m
        if hit.any():
            x = np.clip(x, -self.end_stop_m, self.end_stop_m)
            v = np.where(hit, 0.0, v)
        return x, v, hit

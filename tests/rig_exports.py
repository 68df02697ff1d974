"""Files as other rigs export them, written independently of the simulated rig's code: one file
for a whole protocol, a measured current channel stepping through levels (first-order coil
rise and noise), a start from rest and a stop at the end, and optional rounded time stamps."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.signal import lfilter

from fits.spencer import parameters as spencer

LEVELS_A = (0.0, 0.25, 0.5, 0.75, 1.0)


def protocol_record(*, levels=LEVELS_A, level_s: float = 6.0, frequency_Hz: float = 2.0,
                    amplitude_m: float = 0.010, rate_Hz: float = 1000.0, ramp_s: float = 1.0,
                    rest_s: float = 0.5, coil_tau_s: float = 0.02, noise_N: float = 3.0,
                    seed: int = 0) -> dict[str, np.ndarray]:
    """A sine stroke at constant frequency and amplitude, the current stepping through
    `levels` (each held `level_s`); the press starts from rest, ramps the amplitude up over
    `ramp_s` and down again at the end, then rests."""
    rng = np.random.default_rng(seed)
    duration = rest_s + len(levels) * level_s + rest_s
    t = np.arange(int(round(duration * rate_Hz))) / rate_Hz
    moving = np.clip((t - rest_s) / ramp_s, 0, 1) * np.clip((duration - rest_s - t) / ramp_s, 0, 1)
    envelope = 0.5 - 0.5 * np.cos(np.pi * moving)             # smooth start and stop
    phase = 2 * np.pi * frequency_Hz * np.maximum(t - rest_s, 0.0)
    x = amplitude_m * envelope * np.sin(phase)
    v = np.gradient(x, t)
    command = np.array(levels)[np.clip(((t - rest_s) // level_s).astype(int), 0, len(levels) - 1)]
    alpha = np.exp(-1.0 / (coil_tau_s * rate_Hz))             # first-order coil rise
    measured = lfilter([1 - alpha], [1, -alpha], command, zi=[alpha * command[0]])[0]
    force = spencer.simulate(t, x, v, measured, spencer.sim_rig_damper()).force_N
    return {"time_s": t, "displacement_m": x + rng.normal(0, 5e-6, t.size),
            "force_N": force + rng.normal(0, noise_N, t.size),
            "current_A": measured + rng.normal(0, 0.004, t.size)}


def write_csv(path: Path, record: dict[str, np.ndarray], rows=slice(None), *,
              time_decimals: int = 6) -> Path:
    """time_s, displacement_mm, force_N, current_A; time rounded to `time_decimals`."""
    t = np.round(record["time_s"][rows], time_decimals)
    cols = np.column_stack([t, 1e3 * record["displacement_m"][rows], record["force_N"][rows],
                            record["current_A"][rows]])
    np.savetxt(path, cols, delimiter=",", fmt=[f"%.{time_decimals}f", "%.6f", "%.3f", "%.5f"],
               header="time_s,displacement_mm,force_N,current_A", comments="")
    return path

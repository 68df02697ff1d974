"""One recording of generator B: protocol → fine-grid physics → measuring chain → session.

    gen = generate("gas_spring", seed=3)            # GeneratedSession
    gen.samples, gen.metadata                      # what a diagnosis may see
    gen.true_force_N, gen.clean_force_N, gen.truth # what it may not

The fine grid (40 kHz) runs from 5 ms before the recording to just after it, in chunks whose
state (coil drive, LVDT conditioner, damper) carries over, so a whole protocol is one
continuous integration. Recorded instants are every `fine / rate`-th fine point (the force
channel's); the displacement channel is taken at the same points, or — channel skew — at points
offset by the delay. The samples' time is that clock, k / rate (as a session has it); the rig's
time stamps, rounded to 0.1 ms, are `internals["time_stamp_s"]` and go into the export file.

`clean_force_N` is what the damper without the effect gives for the recorded inputs: for the
damper, field and force effects the damper run without the effect; for the chain effects
(skew, phase lead) the effect-free damper driven by the stroke as recorded (delayed or
low-passed), so `true − clean` is the residual the effect leaves. `clean_noise_N` is measured
minus true force of the same seed's recording without the effect: what no model can fit.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from benchmarks.generator_b import chain as chain_mod
from benchmarks.generator_b import lti
from benchmarks.generator_b.damper import FINE_RATE_HZ, DamperRun, SpencerB, coil_drive
from benchmarks.generator_b.effects import CASES, CHAIN_CASES, Injected, injected
from benchmarks.generator_b.protocols import Protocol, protocol_for
from sessions import schema

PAD_S = 0.005                 # fine grid before t = 0 (offset sampling looks back)
CHUNK = 1 << 16               # fine steps per chunk
FILE_NAME = "generator_b_export.csv"


@dataclass
class GeneratedSession:
    samples: pd.DataFrame
    metadata: dict
    true_force_N: np.ndarray
    clean_force_N: np.ndarray
    truth: dict
    clean_noise_N: np.ndarray
    protocol: Protocol
    internals: dict[str, np.ndarray] = field(default_factory=dict)


def generate(case: str, seed: int, short: bool = False, *, damper: SpencerB | None = None,
             chain: chain_mod.Chain | None = None, inject: Injected | None = None,
             protocol: Protocol | None = None,
             fine_rate_Hz: float = FINE_RATE_HZ) -> GeneratedSession:
    """A recording of `case` (an effect of `effects.CASES`, or "none") for `seed`."""
    tic = time.perf_counter()
    if case not in CASES:
        raise ValueError(f"unknown case {case!r}; generator B has {', '.join(CASES)}")
    damper = damper or SpencerB()
    chain = chain or chain_mod.Chain()
    inj = inject or injected(case, seed)
    proto = protocol or protocol_for(case, short)
    rate = proto.sample_rate_Hz
    decim = int(round(fine_rate_Hz / rate))
    if abs(decim * rate - fine_rate_Hz) > 1e-6 * fine_rate_Hz:
        raise ValueError(f"fine rate {fine_rate_Hz:g} Hz is not a multiple of {rate:g} Hz")
    h = 1.0 / fine_rate_Hz
    pad = int(round(PAD_S * fine_rate_Hz))
    n_rec = int(math.floor(proto.total_s * rate))
    last_fine = pad + (n_rec - 1) * decim + 1           # one point past the last output

    shift = 0
    if inj.skew is not None:
        shift = int(round(inj.skew.delay_s * fine_rate_Hz))
        if abs(shift * h - inj.skew.delay_s) > 1e-9 or abs(shift) >= pad:
            raise ValueError("the skew must be a whole number of fine steps, under 5 ms")
    eddy = inj.eddy.omega if inj.eddy is not None else 0.0
    drive = coil_drive(damper, h, eddy)
    drive_state = drive.rest(0.0)
    lvdt = lti.second_order(inj.lvdt.omega, inj.lvdt.zeta, h) if inj.lvdt is not None else None
    lvdt_state = np.zeros(2)

    chain_case = inj.case in CHAIN_CASES
    second_run = inj.inside is not None or inj.eddy is not None or chain_case
    run_e = DamperRun(damper, inj.inside_effects(), h)
    run_c = DamperRun(damper, None, h) if second_run else None

    parts: dict[str, list] = {k: [] for k in (
        "F_e", "F_c", "x_true", "v_true", "a_true", "x_seen", "coil", "cmd", "field", "u",
        "piston", "piston_v", "temperature", "z")}
    j0 = 0
    while j0 < last_fine:
        m = min(CHUNK, last_fine - j0)
        jj = j0 + np.arange(m + 1)
        t = (jj - pad) * h
        x, v, a = proto.stroke(t)
        cmd = proto.command(t)
        S = drive.run(cmd, drive_state)
        drive_state = S[-1].copy()
        coil, u = S[:, 0], S[:, 1]
        w = S[:, 2] if eddy else u
        if inj.skew is not None:
            xs, vs, _ = proto.stroke(t - shift * h)
        elif lvdt is not None:
            L = lvdt.run(x, lvdt_state)
            lvdt_state = L[-1].copy()
            xs, vs = L[:, 0], L[:, 1]
        else:
            xs, vs = x, v
        k_lo = max(0, -(-(j0 - pad) // decim))
        k_hi = min(n_rec, -(-(j0 + m - pad) // decim))
        local = pad + np.arange(k_lo, k_hi) * decim - j0
        out = run_e.advance(x, v, w, coil, local)
        parts["F_e"].append(out["force_N"])
        parts["piston"].append(out["piston_m"])
        parts["piston_v"].append(out["piston_m_s"])
        parts["temperature"].append(out["temperature_C"])
        parts["z"].append(out["z_m"])
        if run_c is not None:
            if chain_case:
                parts["F_c"].append(run_c.advance(xs, vs, u, coil, local)["force_N"])
            else:
                parts["F_c"].append(run_c.advance(x, v, u, coil, local)["force_N"])
        for key, arr in (("x_true", x), ("v_true", v), ("a_true", a), ("x_seen", xs),
                         ("coil", coil), ("cmd", cmd), ("field", w), ("u", u)):
            parts[key].append(arr[local])
        j0 += m
    cat = {k: np.concatenate(v) if v else None for k, v in parts.items()}
    if len(cat["F_e"]) != n_rec:
        raise RuntimeError(f"{len(cat['F_e'])} of {n_rec} samples produced")

    spencer_e = cat["F_e"]
    if inj.force is not None:
        added = inj.force.force(cat["x_true"], cat["v_true"], cat["a_true"])
        true_force = spencer_e + added
        clean_force = spencer_e.copy()
    elif run_c is not None:
        true_force = spencer_e
        clean_force = cat["F_c"]
    else:
        true_force = spencer_e
        clean_force = spencer_e.copy()

    rng = np.random.default_rng([int(seed), 0xB])
    noise = chain_mod.draw_noise(chain, n_rec, rate, rng)
    rec = chain_mod.record(chain, noise, rate, true_force, cat["x_seen"], cat["coil"], cat["cmd"])
    no_effect = true_force if chain_case else clean_force
    clean_noise = chain_mod.recorded_force(chain, noise, no_effect) - no_effect

    t_nominal = np.arange(n_rec) / rate
    seg = proto.step_of(t_nominal).astype(np.int32)
    samples = pd.DataFrame({
        schema.TIME: t_nominal, schema.DISPLACEMENT: rec["displacement_m"],
        schema.VELOCITY: rec["velocity_m_s"], schema.FORCE: rec["force_N"],
        schema.CURRENT: rec["current_A"], schema.SEGMENT: seg, schema.COMMAND: rec["command_A"]})
    samples = schema.validate_samples(samples)
    meta = metadata_of(proto, samples, damper, chain)
    truth = {"case": inj.case, "seed": int(seed), "short": bool(short),
             "effect": inj.describe(), "damper": damper.to_dict(), "chain": chain.to_dict(),
             "protocol": proto.to_dict(),
             "fine_rate_Hz": fine_rate_Hz, "seconds": time.perf_counter() - tic}
    internals = {"time_s": t_nominal, "time_stamp_s": rec["time_stamp_s"],
                 "stroke_m": cat["x_true"], "stroke_m_s": cat["v_true"],
                 "stroke_m_s2": cat["a_true"], "stroke_recorded_m": cat["x_seen"],
                 "piston_m": cat["piston"], "piston_m_s": cat["piston_v"],
                 "field_A": cat["field"], "coil_field_A": cat["u"], "coil_A": cat["coil"],
                 "z_m": cat["z"],
                 "temperature_C": cat["temperature"]}
    return GeneratedSession(samples, meta, true_force, clean_force, truth, clean_noise, proto,
                            internals)


def _settle_s(damper: SpencerB, step_A: float) -> float:
    """Time for the driver's current to come within 10 mA of a step of `step_A`."""
    return damper.driver_tau_s * math.log(max(abs(step_A) / 0.01, 1.0))


def metadata_of(proto: Protocol, samples: pd.DataFrame, damper: SpencerB,
                chain: chain_mod.Chain) -> dict:
    """Metadata shaped like an imported session's (one file, one segment per step)."""
    t = samples[schema.TIME].to_numpy()
    seg = samples[schema.SEGMENT].to_numpy()
    b = proto.boundaries()
    rate = proto.sample_rate_Hz
    segments = []
    for k, step in enumerate(proto.steps):
        rows = np.flatnonzero(seg == k)
        a, z = int(rows[0]), int(rows[-1]) + 1
        tr = []
        if k == 0:
            tr.append({"kind": "run_in", "start_s": float(t[a]),
                       "stop_s": float(proto.motion_start_s + proto.ramp_s + 0.5)})
        else:
            rise = _settle_s(damper, step.current_A - proto.steps[k - 1].current_A)
            tr.append({"kind": "current_step", "start_s": float(b[k]),
                       "stop_s": float(b[k] + 2.0 * rise)})
        if k == len(proto.steps) - 1:
            tr.append({"kind": "stop", "start_s": proto.stop_start_s, "stop_s": float(t[-1])})
        segments.append({
            "segment": k, "file": FILE_NAME, "source_path": FILE_NAME,
            "rows_in_file": [a, z], "current_A": step.current_A, "current_source": "command",
            "excitation": "sine", "frequency_Hz": step.frequency_Hz,
            "amplitude_m": step.amplitude_m, "frequency_source": "protocol",
            "amplitude_source": "protocol", "transients": tr,
            "start_s": float(t[a]), "stop_s": float(t[z - 1]), "n_samples": z - a,
            "sample_interval_s": 1.0 / rate})
    return {
        "source": "generator_b", "protocol": proto.name, "sample_rate_Hz": rate,
        "channels": {
            "time_s": {"units": "s"},
            "displacement_m": {"units": "m", "sensor": "LVDT", "lsb": chain.lvdt_adc.lsb},
            "velocity_m_s": {"units": "m/s", "sensor": "derived: zero-phase differentiator"},
            "force_N": {"units": "N", "sensor": "load cell", "lsb": chain.force_adc.lsb},
            "current_A": {"units": "A", "sensor": "coil current monitor"},
            "command_A": {"units": "A", "sensor": "current command"}},
        "segments": segments,
        "events": [{"time_s": s["start_s"], "kind": "segment_start",
                    "message": f"segment {s['segment']} at {s['current_A']:g} A, "
                               f"{s['frequency_Hz']:g} Hz"} for s in segments],
        "status": "complete",
    }


def steady_rows(gen: GeneratedSession) -> np.ndarray:
    """Rows after the ramp up and before the ramp down."""
    p = gen.protocol
    t = gen.internals["time_s"]
    return (t >= p.motion_start_s + p.ramp_s) & (t < p.stop_start_s)


def effect_size(gen: GeneratedSession) -> dict[str, float]:
    """|true − clean| over the steady rows, as fractions of the clean force's peak-to-peak:
    RMS, 99th percentile, maximum."""
    rows = steady_rows(gen)
    diff = np.abs(gen.true_force_N - gen.clean_force_N)[rows]
    ptp = float(np.ptp(gen.clean_force_N[rows]))
    return {"rms": float(np.sqrt(np.mean(diff ** 2))) / ptp,
            "p99": float(np.percentile(diff, 99)) / ptp, "max": float(diff.max()) / ptp,
            "ptp_N": ptp}

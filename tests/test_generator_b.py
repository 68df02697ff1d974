"""Generator B (benchmarks/generator_b): the second, independent hidden-effect generator.

Short recordings (800 Hz, about 15 s) unless a test needs the standard protocol; sessions are
generated once per test run and shared (`_gen`)."""
from __future__ import annotations

import ast
import functools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks import generator_b
from benchmarks.generator_b import CASES, effect_size, generate, write_csv
from benchmarks.generator_b import session as session_mod
from benchmarks.generator_b.damper import DamperRun, SpencerB
from benchmarks.generator_b.effects import (
    SKEW_BY_PARITY,
    FluidInertia,
    GasSpring,
    Injected,
    LvdtLowPass,
    MountPlay,
    SealFriction,
)
from benchmarks.generator_b.protocols import Protocol, Step

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "benchmarks" / "generator_b"


@functools.cache
def _gen(case: str, seed: int = 0, short: bool = True):
    return generate(case, seed, short=short)


def _delay_of(recorded: np.ndarray, true: np.ndarray, rate: np.ndarray) -> float:
    """τ in recorded(t) ≈ true(t − τ), to first order: −Σ(rec − true)·ṫrue / Σ ṫrue²."""
    return float(-np.sum((recorded - true) * rate) / np.sum(rate * rate))


def _steady(gen) -> np.ndarray:
    return session_mod.steady_rows(gen)


# --- determinism ---------------------------------------------------------------------------------

def test_a_seed_gives_the_same_recording_and_another_seed_other_noise():
    a = generate("gas_spring", 2, short=True)
    b = generate("gas_spring", 2, short=True)
    c = _gen("gas_spring", 3)
    assert a.samples.equals(b.samples)
    np.testing.assert_array_equal(a.true_force_N, b.true_force_N)
    # the physics is the same, the measuring chain's noise is not
    np.testing.assert_array_equal(a.true_force_N, c.true_force_N)
    diff = a.samples["force_N"].to_numpy() - c.samples["force_N"].to_numpy()
    assert np.std(diff) > 1.0
    assert not np.array_equal(a.samples["displacement_m"], c.samples["displacement_m"])


def test_chunks_of_the_fine_grid_join_into_one_integration(monkeypatch):
    whole = _gen("thermal_fade")
    monkeypatch.setattr(session_mod, "CHUNK", 7919)       # a prime: chunks end anywhere
    pieces = generate("thermal_fade", 0, short=True)
    np.testing.assert_allclose(pieces.true_force_N, whole.true_force_N, rtol=0, atol=1e-6)
    np.testing.assert_allclose(pieces.internals["temperature_C"],
                               whole.internals["temperature_C"], rtol=0, atol=1e-9)


# --- the effects' sizes --------------------------------------------------------------------------

def test_none_has_the_clean_force():
    g = _gen("none")
    np.testing.assert_array_equal(g.true_force_N, g.clean_force_N)
    assert effect_size(g)["rms"] == 0.0
    # the clean recording's noise is the recording's own measured − true force
    np.testing.assert_allclose(g.clean_noise_N, g.samples["force_N"].to_numpy() - g.true_force_N)


@pytest.mark.parametrize("case,seed", [(c, 0) for c in CASES if c != "none"]
                         + [("channel_skew", 1)])
def test_each_effect_changes_the_force_by_1_to_3_percent_of_its_range(case, seed):
    size = effect_size(_gen(case, seed))
    assert 0.008 < size["rms"] < 0.035, size


# --- independence ------------------------------------------------------------------------------

def test_the_generator_imports_nothing_of_drivers_fits_or_workbench():
    code = ("import sys, benchmarks.generator_b; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('drivers', 'fits', 'workbench', 'sessions')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out == "['sessions', 'sessions.schema']", out


def test_the_generator_sources_import_only_numpy_scipy_numba_pandas_and_the_schema():
    allowed = {"numpy", "scipy", "numba", "pandas"} | set(sys.stdlib_module_names)
    offenders = []
    for path in sorted(PACKAGE.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                mod = node.module or ""
                names = [f"{mod}.{a.name}" if mod == "sessions" else mod for a in node.names]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if name.startswith("benchmarks.generator_b") or name == "sessions.schema" \
                        or top in allowed:
                    continue
                offenders.append(f"{path.name}: {name}")
    assert not offenders


# --- the rig's file through the project's importer ------------------------------------------------

def test_the_csv_imports_into_one_segment_per_protocol_step(tmp_path):
    from sessions.importers import import_files
    g = _gen("none", 0, short=False)
    path = write_csv(g, tmp_path / "rig.csv")
    assert path.read_text().splitlines()[2].startswith("time_s,displacement_mm,velocity_mm_s")
    s = import_files([path], tmp_path / "session")
    steps = g.protocol.steps
    segs = s.metadata["segments"]
    assert len(segs) == len(steps) == 15
    for seg, step in zip(segs, steps):
        assert seg["current_A"] == pytest.approx(step.current_A, abs=0.01)
        assert seg["frequency_Hz"] == pytest.approx(step.frequency_Hz, rel=0.01)
        assert seg["amplitude_m"] == pytest.approx(step.amplitude_m, rel=0.02)
    rows = generator_b.align_rows(s.samples["time_s"].to_numpy(), g)
    np.testing.assert_array_equal(rows, np.arange(len(g.samples)))
    np.testing.assert_allclose(s.samples["force_N"].to_numpy(), g.samples["force_N"].to_numpy(),
                               atol=1e-3)
    np.testing.assert_allclose(s.samples["displacement_m"].to_numpy(),
                               g.samples["displacement_m"].to_numpy(), atol=1e-8)


# --- the laws ----------------------------------------------------------------------------------

def test_the_integrator_agrees_with_scipy_radau_on_a_stroke():
    from scipy.integrate import solve_ivp
    d, X, w, cur, rate = SpencerB(), 0.01, 2 * np.pi * 4.0, 1.0, 40_000.0
    t = np.arange(int(0.25 * rate) + 1) / rate
    x, v = X * np.sin(w * t), X * w * np.cos(w * t)
    idx = np.arange(0, len(t) - 1, 40)
    force = DamperRun(d, None, 1 / rate).advance(x, v, np.full_like(t, cur), np.full_like(t, cur),
                                                 idx)["force_N"]
    al, c0, c1 = d.alpha_a + d.alpha_b * cur, d.c0a + d.c0b * cur, d.c1a + d.c1b * cur

    def rhs(tt, s):
        y, z = s
        xx, vv = X * np.sin(w * tt), X * w * np.cos(w * tt)
        yd = (al * z + c0 * vv + d.k0 * (xx - y)) / (c0 + c1)
        r = vv - yd
        return [yd, -d.gamma * abs(r) * z * abs(z) - d.beta * r * z * z + d.A * r]

    sol = solve_ivp(rhs, (0, t[idx[-1]]), [0.0, 0.0], method="Radau", rtol=1e-10, atol=1e-13,
                    t_eval=t[idx], max_step=2e-4)
    y, z = sol.y
    ref = c1 * (al * z + c0 * v[idx] + d.k0 * (x[idx] - y)) / (c0 + c1) + d.k1 * (x[idx] - d.x0)
    assert np.ptp(ref) > 4000.0
    assert np.abs(ref - force).max() < 0.05


def _play_run(gap_m):
    proto = Protocol("play", (Step(1.0, 2.0, 3.0),), 800.0, ramp_s=0.5)
    g = generate("free_play", 0, protocol=proto, inject=Injected("free_play",
                                                                 inside=MountPlay(gap_m)))
    t = g.internals["time_s"]
    rows = (t > 1.5) & (t < 3.5)
    lost = np.ptp((g.internals["stroke_m"] - g.internals["piston_m"])[rows])
    flat = np.mean(np.abs(g.true_force_N[rows]) < 40.0)
    return lost, flat, g


def test_free_play_loses_the_gap_and_its_flat_force_after_reversal_grows_with_it():
    k_c = MountPlay().contact_N_m
    results = {gap: _play_run(gap) for gap in (0.0, 1e-4, 3e-4)}
    for gap, (lost, _, g) in results.items():
        # the rig's stroke the piston does not follow: the gap plus the mount's deflection
        f = g.true_force_N[(g.internals["time_s"] > 1.5) & (g.internals["time_s"] < 3.5)]
        assert lost == pytest.approx(gap + np.ptp(f) / k_c, abs=5e-6)
    flats = [results[gap][1] for gap in (0.0, 1e-4, 3e-4)]
    assert flats[0] < flats[1] < flats[2]
    assert flats[2] > 3 * flats[0]


def test_the_gas_spring_is_convex_in_the_stroke_and_zero_at_mid_stroke():
    law = GasSpring()
    x = np.linspace(-0.012, 0.012, 241)
    f = law.force(x, None, None)
    assert law.force(np.array(0.0), None, None) == 0.0
    assert np.all(np.diff(f, 2) > 0)
    assert f[-1] > -f[0] > 0                       # compression pushes back harder
    g = _gen("gas_spring")
    np.testing.assert_allclose(g.true_force_N - g.clean_force_N,
                               law.force(g.internals["stroke_m"], None, None), atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_skew_records_the_true_stroke_shifted_by_the_delay(seed):
    g = _gen("channel_skew", seed)
    tau = SKEW_BY_PARITY[seed % 2]
    it = g.internals
    rows = _steady(g)
    t = it["time_s"]
    shifted, _, _ = g.protocol.stroke(t - tau)
    np.testing.assert_allclose(it["stroke_recorded_m"], shifted, atol=1e-12)
    x_rec = g.samples["displacement_m"].to_numpy()
    est = _delay_of(x_rec[rows], it["stroke_m"][rows], it["stroke_m_s"][rows])
    assert est == pytest.approx(tau, rel=0.05)
    # the force channel is not shifted: the damper saw the true stroke
    np.testing.assert_array_equal(g.true_force_N, _gen("none", seed).true_force_N)


def test_phase_lead_the_lvdt_low_pass_delays_the_recorded_stroke():
    g = _gen("phase_lead")
    law = LvdtLowPass()
    rows = _steady(g)
    it = g.internals
    est = _delay_of(g.samples["displacement_m"].to_numpy()[rows], it["stroke_m"][rows],
                    it["stroke_m_s"][rows])
    assert est == pytest.approx(2 * law.zeta / law.omega, rel=0.15)
    assert est > 0.001


def test_the_velocity_column_is_derived_without_phase_lag():
    g = _gen("none")
    rows = _steady(g)
    it = g.internals
    v = g.samples["velocity_m_s"].to_numpy()[rows]
    est = _delay_of(v, it["stroke_m_s"][rows], it["stroke_m_s2"][rows])
    assert abs(est) < 2e-5
    assert np.sqrt(np.mean((v - it["stroke_m_s"][rows]) ** 2)) < 2e-3


def test_the_eddy_lag_delays_the_field_by_two_over_omega_after_each_current_step():
    g = _gen("current_lag")
    it = g.internals
    cmd = g.samples["command_A"].to_numpy()
    dt = 1.0 / g.protocol.sample_rate_Hz
    steps = np.flatnonzero(np.abs(np.diff(cmd)) > 0.1) + 1
    assert len(steps) >= 12
    delays = []
    for k in steps:
        jump = cmd[k] - cmd[k - 1]
        window = slice(k - 1, k + int(0.7 / dt))
        delays.append(np.sum(it["coil_field_A"][window] - it["field_A"][window]) * dt / jump)
    assert np.median(delays) == pytest.approx(0.030, rel=0.05)
    none = _gen("none")
    np.testing.assert_array_equal(none.internals["field_A"], none.internals["coil_field_A"])


def test_thermal_fade_heats_the_damper_and_weakens_its_viscous_force_as_it_does():
    g = _gen("thermal_fade")
    it = g.internals
    t = it["time_s"]
    b = g.protocol.boundaries()
    hot = len(g.protocol.steps) - 2
    temp = it["temperature_C"]
    assert temp[np.searchsorted(t, b[hot + 1]) - 1] > temp[np.searchsorted(t, b[hot])] + 8.0
    loss = np.abs(g.clean_force_N) - np.abs(g.true_force_N)
    fast = np.abs(it["stroke_m_s"]) > 0.2
    early = fast & (t > b[hot]) & (t < b[hot] + 3.0)
    late = fast & (t > b[hot + 1] - 3.0) & (t < b[hot + 1])
    assert loss[late].mean() > 2.0 * loss[early].mean() > 0.0


def test_the_valve_asymmetry_makes_rebound_stronger_and_compression_weaker():
    g = _gen("asymmetric_damping")
    v = g.internals["stroke_m_s"]
    diff = g.true_force_N - g.clean_force_N
    comp, reb = v > 0.1, v < -0.1
    # compression (positive force) smaller, rebound (negative force) larger: both negative
    assert diff[comp].mean() < -20.0 and diff[reb].mean() < -20.0
    assert g.true_force_N[comp].mean() < g.clean_force_N[comp].mean()
    assert g.true_force_N[reb].mean() < g.clean_force_N[reb].mean()


def test_fluid_inertia_is_the_oil_columns_inertance_times_the_acceleration():
    law = FluidInertia()
    assert 15.0 < law.inertance_kg < 40.0
    g = _gen("fluid_inertia")
    it = g.internals
    diff = g.true_force_N - g.clean_force_N
    np.testing.assert_allclose(diff, law.inertance_kg * it["stroke_m_s2"], atol=1e-9)
    seg = g.samples["segment"].to_numpy()
    rows = _steady(g)
    rms = {f: np.sqrt(np.mean(diff[rows & np.isin(seg, [k for k, s in
                                                         enumerate(g.protocol.steps)
                                                         if s.frequency_Hz == f])] ** 2))
           for f in (1.0, 4.0)}
    assert rms[4.0] / rms[1.0] == pytest.approx(16.0, rel=0.1)


def test_seal_friction_has_a_stribeck_peak_above_its_kinetic_level():
    law = SealFriction()
    v = np.linspace(1e-5, 0.3, 30001)
    f = law.force(None, v, None)
    assert f.max() > law.kinetic_N + 0.6 * (law.static_N - law.kinetic_N)
    assert f[-1] == pytest.approx(law.kinetic_N, rel=1e-3)
    np.testing.assert_allclose(law.force(None, -v, None), -f)


# --- the measuring chain -----------------------------------------------------------------------

def test_the_load_cell_noise_is_coloured_and_carries_mains_hum():
    g = _gen("none")
    e = g.samples["force_N"].to_numpy() - g.true_force_N
    e = e - e.mean()
    lag1 = np.corrcoef(e[:-1], e[1:])[0, 1]
    assert lag1 > 0.5                              # white noise: about 0
    t = np.arange(len(e)) / g.protocol.sample_rate_Hz
    hum = 2 * np.abs(np.mean(e * np.exp(-2j * np.pi * 50.0 * t)))
    off = 2 * np.abs(np.mean(e * np.exp(-2j * np.pi * 43.0 * t)))
    assert hum == pytest.approx(0.8, abs=0.2)
    assert off < 0.2


def test_the_exported_time_stamps_are_rounded_to_a_tenth_of_a_millisecond(tmp_path):
    g = _gen("none")
    t = np.loadtxt(write_csv(g, tmp_path / "rig.csv"), delimiter=",", skiprows=3, usecols=0)
    np.testing.assert_allclose(t * 1e4, np.round(t * 1e4), atol=1e-6)
    assert np.abs(t - np.arange(len(t)) / 800.0).max() <= 0.5e-4 + 1e-9
    assert len(set(np.round(np.diff(t), 6))) == 2         # 1.2 and 1.3 ms at 800 Hz
    # the session's own time axis is the clock the stamps were taken on
    np.testing.assert_array_equal(g.samples["time_s"].to_numpy(), np.arange(len(t)) / 800.0)

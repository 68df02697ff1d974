"""The composite damper model: Spencer plus any catalogue effects, simulated in chunks or whole.

    model = DamperModel(sim_rig_damper(), {"fluid_inertia": {"mass_kg": 3.0}})
    out, state = model.simulate(t, x, v, current)        # out.force_N, out.components
    out2, state = model.simulate(t2, x2, v2, c2, state=state)   # the next block, seamless

Effects compose in the order fits.model.effects gives (inputs → Spencer → + forces → outputs,
all inside a series effect). `components` holds each part's contribution, as lmfit's
eval_components, summing to `force_N`: "spencer" is the Spencer force on the raw inputs; an
input or parameter effect's entry is the change it makes to that force (found by a second,
reference run); a force effect's entry is its force; an output or series effect's, the change
it makes to what it wraps.

Chunking: the state carries the kernel's integration state *including its adaptive step*,
the heat, the filters' last samples and each effect's own state, and the next chunk starts
by advancing from the previous chunk's last sample, so chunked and whole simulation take the
same steps and agree to rounding. Exception: an acceleration derived here (when not given)
is filtered per chunk, so pass `acceleration_m_s2` when streaming with fluid inertia.

For fitting, every number of the model has a flat name (`flat_values()`), and
`with_values({...})` returns a model with some of them changed: Spencer parameters by their
field name (tables: `alpha_L2` for level 2), effect parameters as `<effect>__<param>`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace

import numpy as np
from numba import njit

from fits.model import SEP
from fits.model.effects import EFFECTS, Effect, Signals, get_effect
from fits.model.reuse import SpencerRuns
from fits.spencer import jit_cache
from fits.spencer import kernel as _k
from fits.spencer.parameters import (
    LEVEL_PARAM_NAMES,
    CurrentTable,
    SpencerLevel,
    SpencerParams,
    as_table,
    lag_continuing,
)
from sessions.signals import derivative

jit_cache.drop_if_changed(__file__, _k)      # _spencer_loop inlines the kernel's `advance`

_K1, _X0 = LEVEL_PARAM_NAMES.index("k1"), LEVEL_PARAM_NAMES.index("x0")
#: the compliant mount's three states take a looser tolerance: at 10 × rtol it runs at 1.6×
#: Spencer's cost per sample and is within 0.08 N RMS of rtol = 1e-8 (at 1 × rtol: 3.4×)
MOUNT_RTOL_FACTOR = 10.0
_SPENCER_PARAMS_NUMERIC = tuple(f.name for f in fields(SpencerParams)
                                if f.name not in ("command_unit", "source"))


# ------------------------------------------------------------------------------------- kernel


@njit(cache=True, nogil=True)
def _spencer_loop(t, x, v, u, levels, rows, extrap, y, z, h, rtol, z_scale, heat, power,
                  heat_rate, cooling_time_s, v_asym, v_smooth, has_prev, t_p, x_p, v_p, u_p,
                  g2, cm, xd, side, f_p):
    """Spencer force with scaled parameters; continues from the previous sample if given.

    Heat Q follows dQ/dt = F·v − Q/τc with F the Spencer force (explicit in the power, which
    moves slowly); column c is multiplied by exp(−heat_rate[c]·Q) and by
    (1 − v_asym[c]·tanh(v/v_smooth)) over each sample interval (v at its middle: the direction
    of the flow through the valves). Constant within an interval, so the adaptive integrator
    sees no switch inside a step. With g2 > 0 the rod drives the piston through a mount with
    play of that half-width (`spencer.kernel.advance_with_play`): `xd` the piston's position,
    `side` its contact, `f_p` the previous sample's force; with a compliance cm > 0 the mount
    is a spring beyond the gap (`spencer.kernel.advance_mount`, the field at the interval's
    start). The rate coefficients are recomputed only where the field or the scaling changes
    (most samples of a constant-current segment reuse them: 2-3× faster than per sample)."""
    n = t.shape[0]
    force = np.empty(n)
    ys = np.empty(n)
    zs = np.empty(n)
    qs = np.empty(n)
    p = np.empty(_k.N_PARAMS)
    scaled = rows.copy()
    factor = np.ones(_k.N_PARAMS)
    fade = np.any(heat_rate > 0.0)
    directional = np.any(v_asym != 0.0)
    many = levels.shape[0] > 1
    u_before = u_p if has_prev else u[0]
    c_start = _k.coefficients_at(u_before, levels, scaled, extrap, p)
    for i in range(n):
        stepping = i > 0 or has_prev     # from the previous sample (else: the record's first)
        t0, x0, v0 = (t[i - 1], x[i - 1], v[i - 1]) if i > 0 else (t_p, x_p, v_p)
        v_mid = 0.5 * (v0 + v[i]) if stepping else v[0]
        if stepping:
            dt = t[i] - t0
            heat = heat * math.exp(-dt / cooling_time_s) + power * dt
        rescaled = False
        if fade or directional:
            sv = math.tanh(v_mid / v_smooth)
            for col in range(_k.N_PARAMS):
                f = 1.0
                if heat_rate[col] > 0.0:
                    f = math.exp(-heat_rate[col] * heat)
                f *= 1.0 - v_asym[col] * sv
                if f != factor[col]:
                    factor[col] = f
                    rescaled = True
            if rescaled:
                for r in range(rows.shape[0]):
                    for col in range(_k.N_PARAMS):
                        scaled[r, col] = rows[r, col] * factor[col]
                c_start = _k.coefficients_at(u_before, levels, scaled, extrap, p)
        if stepping:
            varying = many and u[i] != u_before
            if cm > 0.0:
                xd, y, z, h, f_p = _k.advance_mount(t0, t[i], x0, x[i], v0, v[i], xd, y, z, h,
                                                    MOUNT_RTOL_FACTOR * rtol, z_scale,
                                                    c_start, g2, cm)
            elif g2 > 0.0:
                y, z, h, xd, side, f_p = _k.advance_with_play(
                    t0, t[i], x0, x[i], v0, v[i], u_before, u[i], levels, scaled, extrap, y, z,
                    h, rtol, z_scale, p, c_start, varying, g2, xd, side, f_p)
            else:
                y, z, h = _k.advance_c(t0, t[i], x0, x[i], v0, v[i], u_before, u[i], levels,
                                       scaled, extrap, y, z, h, rtol, z_scale, p, c_start,
                                       varying)
        if u[i] != u_before or i == 0:
            c_start = _k.coefficients_at(u[i], levels, scaled, extrap, p)
        if g2 <= 0.0 and cm <= 0.0:
            f_i = _k.force_c(x[i], v[i], y, z, c_start)
        elif stepping:
            f_i = f_p
        elif cm > 0.0:
            f_i = 0.0          # at rest against the end of the gap: the mount unloaded
        else:
            f_i = 0.0 if side == 0 else _k.force_c(x[i] - side * g2, v[i], y, z, c_start)
        f_p = f_i
        force[i] = f_i
        ys[i] = y
        zs[i] = z
        qs[i] = heat
        power = f_i * v[i]
        u_before = u[i]
    return force, ys, zs, qs, y, z, h, heat, power, xd, side, f_p


@dataclass
class _KernelState:
    """Where the Spencer integration stopped: last sample's inputs and the integrator state."""

    t: float
    x: float
    v: float
    command: float
    field: float
    y: float
    z: float
    h: float
    heat: float
    power: float
    piston: float = math.nan         # the piston's position behind a mount with play
    side: int = 0                    # its contact (±1; 0: the gap is open)
    force: float = 0.0               # the last sample's Spencer force


@dataclass
class ModelState:
    """Opaque carry-over between chunks (pass back as `state=`)."""

    kernel: _KernelState
    effects: dict[str, object] = field(default_factory=dict)
    reference: _KernelState | None = None      # for components of input/parameter effects
    components: bool = True


@dataclass
class ModelOutput:
    force_N: np.ndarray
    components: dict[str, np.ndarray]
    y_m: np.ndarray                   # Spencer internal states (of the effect-modified run)
    z_m: np.ndarray
    field: np.ndarray                 # lagged field level seen by the Spencer parameters
    heat_J: np.ndarray                # heat stored in the damper (thermal fade's driver)


# --------------------------------------------------------------------------------- the model


class DamperModel:
    """Spencer model + effects. `effects` maps catalogue names to (partial) parameter dicts."""

    def __init__(self, spencer: SpencerParams | SpencerLevel | CurrentTable,
                 effects: Mapping[str, Mapping[str, float]] | None = None, *,
                 eta: float | None = None, rtol: float = 1e-6):
        self.spencer = spencer
        self.effects: dict[str, dict[str, float]] = {
            name: get_effect(name).resolve(values) for name, values in (effects or {}).items()}
        self._table, self._own_eta = as_table(spencer)
        self.eta = self._own_eta if eta is None else float(eta)
        self.rtol = float(rtol)

    def __repr__(self) -> str:
        return f"DamperModel({type(self.spencer).__name__}, effects={self.effects})"

    # -- parameters by flat name -------------------------------------------------------------

    def spencer_values(self) -> dict[str, float]:
        s = self.spencer
        if isinstance(s, SpencerParams):
            return {k: float(getattr(s, k)) for k in _SPENCER_PARAMS_NUMERIC}
        if isinstance(s, SpencerLevel):
            return s.to_dict()
        out = {f"{name}_L{k}": float(s.rows[k, j]) for k in range(len(s.levels))
               for j, name in enumerate(LEVEL_PARAM_NAMES)}
        if math.isfinite(self.eta):
            out["eta"] = self.eta
        return out

    def flat_values(self) -> dict[str, float]:
        out = self.spencer_values()
        for name, p in self.effects.items():
            out.update({f"{name}{SEP}{k}": v for k, v in p.items()})
        return out

    def with_values(self, values: Mapping[str, float]) -> DamperModel:
        """A copy with some flat-named values changed; `<effect>__<param>` adds the effect."""
        spencer_kw: dict[str, float] = {}
        effects = {n: dict(p) for n, p in self.effects.items()}
        eta = self._eta_override()
        for key, val in values.items():
            if SEP in key:
                name, pname = key.split(SEP, 1)
                effects.setdefault(name, {})[pname] = float(val)
            elif key == "eta" and not isinstance(self.spencer, SpencerParams):
                eta = float(val)
            else:
                spencer_kw[key] = float(val)
                if key == "eta":             # the Spencer object's own η, set: it holds
                    eta = None
        return DamperModel(self._spencer_with(spencer_kw), effects, eta=eta, rtol=self.rtol)

    def _spencer_with(self, kw: dict[str, float]):
        s = self.spencer
        if not kw:
            return s
        # (with_values keeps a table's or level's η out of kw: it is the model's)
        unknown = set(kw) - set(self.spencer_values())
        if unknown:
            raise KeyError(f"unknown model parameter(s) {', '.join(sorted(unknown))}")
        if isinstance(s, (SpencerParams, SpencerLevel)):
            return replace(s, **kw)
        rows = s.rows.copy()
        for key, val in kw.items():
            name, lev = key.rsplit("_L", 1)
            rows[int(lev), LEVEL_PARAM_NAMES.index(name)] = val
        return CurrentTable(s.levels, rows, s.extrapolate)

    def without(self, *names: str) -> DamperModel:
        return DamperModel(self.spencer, {n: p for n, p in self.effects.items() if n not in names},
                           eta=self._eta_override(), rtol=self.rtol)

    def _eta_override(self) -> float | None:
        """The η a copy must be given: this model's, where it overrides the Spencer object's
        own (None: the copy takes the Spencer object's)."""
        same = self.eta == self._own_eta or not (math.isfinite(self.eta)
                                                 or math.isfinite(self._own_eta))
        return None if same else self.eta

    # -- simulation --------------------------------------------------------------------------

    def _by_kind(self, kind: str) -> list[tuple[Effect, dict[str, float]]]:
        items = [(EFFECTS[n], p) for n, p in self.effects.items() if EFFECTS[n].kind == kind]
        return sorted(items, key=lambda e: (e[0].order, e[0].name))

    def simulate(self, time_s, displacement_m, velocity_m_s, current_A, *,
                 acceleration_m_s2=None, state: ModelState | None = None,
                 initial_state: tuple[float, float] = (0.0, 0.0),
                 components: bool = True, reuse: SpencerRuns | None = None
                 ) -> tuple[ModelOutput, ModelState]:
        """Simulate one record or the next chunk of one. Returns (output, state for next chunk).

        With no `state` the damper starts at rest (y = x(0), z = 0, no heat) with its field at
        the first command, or `initial_state` = (dy_m, z) away from it: y(0) = rest + dy_m,
        z(0) = z (a record that starts mid-motion). `components=False` skips the reference run
        (faster, for fitting). `reuse`: a memo of this record's Spencer runs
        (`fits.model.reuse`), used for a whole record (no `state`)."""
        t = np.ascontiguousarray(time_s, dtype=np.float64)
        x = np.ascontiguousarray(displacement_m, dtype=np.float64)
        v = np.ascontiguousarray(velocity_m_s, dtype=np.float64)
        c = np.ascontiguousarray(np.broadcast_to(np.asarray(current_A, dtype=np.float64),
                                                 t.shape))
        if not (t.shape == x.shape == v.shape) or t.ndim != 1 or len(t) < 1:
            raise ValueError("time, displacement and velocity must be 1-D arrays of equal length")
        if state is None and len(t) < 2:
            raise ValueError("a record needs at least 2 samples")
        if np.any(np.diff(t) <= 0) or (state is not None and t[0] <= state.kernel.t):
            raise ValueError("time must be strictly increasing (also across chunks)")
        if state is not None and components and not state.components:
            raise ValueError("components were off for the earlier chunks of this record")
        acc = None if acceleration_m_s2 is None else np.ascontiguousarray(acceleration_m_s2,
                                                                          dtype=np.float64)
        if acc is None and "fluid_inertia" in self.effects:
            acc = derivative(t, v, order=1, window_s=0.03)
        raw = Signals(t, x, v, c, acc)
        series = self._by_kind("series")
        if series:
            return self._simulate_in_series(*series[0], raw, state, initial_state, components,
                                            reuse)

        effect_states = {} if state is None else dict(state.effects)
        sig = raw
        inputs, parameters = self._by_kind("input"), self._by_kind("parameter")
        for eff, p in inputs:
            sig, effect_states[eff.name] = eff.transform(p, sig, effect_states.get(eff.name))

        scaling = [eff.scaling(p) for eff, p in parameters]
        # what the inputs make of the record: the rest of a kept run's key is the kernel's
        inputs_key = () if reuse is None else tuple(
            (eff.name, tuple(sorted(p.items()))) for eff, p in inputs)
        f_sp, y, z, u, heat, kstate = self._run_spencer(
            sig, scaling, None if state is None else state.kernel, initial_state,
            reuse, inputs_key)

        comps: dict[str, np.ndarray] = {}
        ref_state = None
        if components and (inputs or parameters):
            f_ref, *_, ref_state = self._run_spencer(
                raw, [], None if state is None else state.reference, initial_state)
            comps["spencer"] = f_ref
            # the whole change of the Spencer force goes to the inside effects, split evenly
            # between several (their interaction cannot be attributed uniquely)
            inside = [e.name for e, _ in inputs + parameters]
            for name in inside:
                comps[name] = (f_sp - f_ref) / len(inside)
        elif components:
            comps["spencer"] = f_sp

        total = f_sp.copy()
        for eff, p in parameters:               # the load cell's zero, seen where no force passes
            zero = eff.zero_N(p)
            if zero:
                total = total + zero
                if components:
                    comps[eff.name] = comps.get(eff.name, 0.0) + zero
        for eff, p in self._by_kind("force"):
            f_e = eff.force(p, sig)
            total = total + f_e
            if components:
                comps[eff.name] = f_e
        for eff, p in self._by_kind("output"):
            new, effect_states[eff.name] = eff.apply(p, total, sig, effect_states.get(eff.name))
            if components:
                comps[eff.name] = new - total
            total = new
        out = ModelOutput(total, comps, y, z, u, heat)
        return out, ModelState(kstate, effect_states, ref_state, components)

    def _simulate_in_series(self, eff: Effect, p: dict[str, float], raw: Signals,
                            state: ModelState | None, initial_state: tuple[float, float],
                            components: bool, reuse: SpencerRuns | None):
        """The damper behind a compliant load path: it strokes x − δ(F). One fixed-point pass
        (the force on the rod's own motion gives δ; the damper runs again on x − δ): the
        error is of order (damper stiffness × compliance)², under 1 % for mounts ten times
        stiffer than the damper. Components: those of the first pass, plus this effect's
        change. The first pass and the last force sample carry to the next chunk. The first
        pass strokes the raw record (`reuse` may know it), the second does not."""
        inner = self.without(eff.name)
        first_state, second_state, last = (None, None, None) if state is None else \
            state.effects[eff.name]
        first, first_state = inner.simulate(
            raw.time_s, raw.displacement_m, raw.velocity_m_s, raw.current_A,
            acceleration_m_s2=raw.acceleration_m_s2, state=first_state,
            initial_state=initial_state, components=components, reuse=reuse)
        t, f = raw.time_s, first.force_N
        # backward differences, the previous chunk's last sample in front: chunks take the
        # same differences as the whole record (a record's first sample: the forward one)
        t_prev = np.r_[t[0] - (t[1] - t[0]) if last is None else last[0], t[:-1]]
        f_prev = np.r_[2.0 * f[0] - f[1] if last is None else last[1], f[:-1]]
        rate = (f - f_prev) / (t - t_prev)
        d = eff.deflection_m(p, f)
        d_rate = eff.deflection_m(p, rate)
        second, second_state = inner.simulate(
            t, raw.displacement_m - d, raw.velocity_m_s - d_rate, raw.current_A,
            acceleration_m_s2=raw.acceleration_m_s2, state=second_state,
            initial_state=initial_state, components=False)
        comps = dict(first.components)
        if components:
            comps[eff.name] = second.force_N - f
        out = replace(second, components=comps)
        carried = (first_state, second_state, (float(t[-1]), float(f[-1])))
        return out, ModelState(second_state.kernel, {eff.name: carried}, None, components)

    def _run_spencer(self, sig: Signals, scaling, prev: _KernelState | None,
                     initial_state: tuple[float, float], reuse: SpencerRuns | None = None,
                     inputs_key: tuple = ()):
        t, x, v, cmd = sig.time_s, sig.displacement_m, sig.velocity_m_s, sig.current_A
        table = self._table
        heat_rate, v_asym = np.zeros(_k.N_PARAMS), np.zeros(_k.N_PARAMS)
        cooling, v_smooth = math.inf, 1.0
        for sc in scaling:
            for col, rate in sc.heat_per_joule.items():
                heat_rate[LEVEL_PARAM_NAMES.index(col)] += rate
            for col, a in sc.velocity_sign.items():
                v_asym[LEVEL_PARAM_NAMES.index(col)] += a
            v_smooth = min(v_smooth, sc.velocity_smoothing_m_s)
            # several heat effects add their rates; the fastest cooling wins (rarely > 1)
            cooling = min(cooling, sc.cooling_time_s)
        g2 = max([sc.play_half_gap_m for sc in scaling], default=0.0)
        cm = max([sc.play_compliance_m_N for sc in scaling], default=0.0)
        key = None
        if reuse is not None and prev is None:
            key = (inputs_key, table.levels.tobytes(), table.rows.tobytes(),
                   bool(table.extrapolate), self.eta, self.rtol, heat_rate.tobytes(), cooling,
                   v_asym.tobytes(), v_smooth, g2, cm, tuple(initial_state))
            run = reuse.get(key)
            if run is not None:
                return run
        # the field follows the command through Spencer's η filter
        u = lag_continuing(t, cmd, self.eta,
                           None if prev is None else (prev.t, prev.command, prev.field))
        # at rest, the piston is pressed against the end of the gap its gas force pushes it to
        side0 = 0 if g2 <= 0.0 else (1 if table.rows[0][_K1] * (
            float(x[0]) - table.rows[0][_X0]) >= 0.0 else -1)
        xd0, f0 = float(x[0]) - side0 * g2, 0.0
        if prev is None:
            y0, z0, h0, q0, p0 = xd0 + initial_state[0], initial_state[1], 0.0, 0.0, 0.0
            has_prev, tp, xp, vp, upv = False, 0.0, 0.0, 0.0, 0.0
        else:
            y0, z0, h0, q0, p0 = prev.y, prev.z, prev.h, prev.heat, prev.power
            has_prev, tp, xp, vp, upv = True, prev.t, prev.x, prev.v, prev.field
            if math.isfinite(prev.piston):
                xd0, side0, f0 = prev.piston, prev.side, prev.force
        z_scale = _k.z_scale_of(table.rows)
        force, ys, zs, qs, y, z, h, q, pw, xd, side, f_last = _spencer_loop(
            t, x, v, u, table.levels, table.rows, bool(table.extrapolate), y0, z0, h0,
            self.rtol, z_scale, q0, p0, heat_rate, cooling, v_asym, v_smooth, has_prev, tp, xp,
            vp, upv, g2, cm, xd0, side0, f0)
        ks = _KernelState(float(t[-1]), float(x[-1]), float(v[-1]), float(cmd[-1]),
                          float(u[-1]), y, z, h, q, pw, xd, int(side), f_last)
        if key is not None:
            return reuse.put(key, (force, ys, zs, u, qs, ks))
        return force, ys, zs, u, qs, ks


__all__ = ["DamperModel", "ModelOutput", "ModelState"]

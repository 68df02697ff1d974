"""The fit's parameterisation: lmfit Parameters ⇄ Spencer objects, and the residual.

The fitted numbers are `fits.estimation.parameters.FreeParam`s, so that one finite-difference
step suits every parameter:
- c0, c1, k0 (and η) are fitted as natural logarithms (positive, many decades);
- the Bouc-Wen part is fitted in the knee coordinates (`parameters.YIELD`, `Z_S`, `KNEE`:
  the yield force α·z_s, z_s and β/γ, as logarithms): in α, β, γ the per-level fits of the
  standard protocol at 1 A landed at 2.6 N or 3.0–3.6 N by the last bit of the start;
- k1 and the force offset f0 = −k1·x0 are fitted linearly in units of the force peak-to-peak
  and the stroke amplitude (x0 = −f0/k1 is reported);
- A (= 1) and n (= 2) are fixed: the Bouc-Wen scale redundancy makes A degenerate with α, β, γ;
- each block's initial state is fitted (`parameters.block_state_params`: the k0 spring's force
  and z(0)/z_s, as in the diagnosis), so no segment starts from an arbitrary state.

Global mode makes α, c0, c1 linear in the (lagged) current between their values at the lowest and
highest fitted current (both fitted as logs, so the law stays positive over the tested range).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import lmfit
import numpy as np

from fits.estimation.parameters import (
    KNEE,
    SEP,
    YIELD,
    Z_S,
    FreeParam,
    block_state_params,
    knee_of,
    positive,
    q_value,
    spencer_from_knee,
    state_offset,
    to_lmfit,
    values_of,
)
from fits.estimation.starts import A_FIXED, N_FIXED
from fits.spencer import parameters as spencer

CURRENT_LAW = ("alpha", "c0", "c1")
#: the fitted name of each current-law parameter (α is fitted as the yield force α·z_s)
LAW_FITTED = {"alpha": YIELD, "c0": "c0", "c1": "c1"}
#: each law's intercept and slope in SpencerParams (value = a + b·i)
LAW_COEFFICIENTS = {"alpha": ("alpha_a", "alpha_b"), "c0": ("c0a", "c0b"), "c1": ("c1a", "c1b")}
BAD_RESIDUAL = 10.0      # in force peak-to-peaks: what a diverged simulation scores per sample
#: what a simulation at unphysical parameters may raise: it then scores as diverged
SIMULATION_FAILURES = (ValueError, ZeroDivisionError, FloatingPointError, OverflowError, KeyError)


@dataclass
class Block:
    """A run of samples over which state carries; `train` marks the samples scored in the fit."""

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    i: np.ndarray
    f: np.ndarray
    train: np.ndarray
    index: np.ndarray            # positions in the original record
    valid: np.ndarray | None = None     # held-out samples scored as validation

    def decimated(self, k: int) -> Block:
        return Block(*(None if a is None else a[::k].copy()
                       for a in (getattr(self, f.name) for f in fields(self))))


@dataclass
class Problem:
    blocks: list[Block]
    mode: str                                  # "per_level" | "global"
    force_scale: float                         # peak-to-peak force, N
    x_scale: float                             # stroke amplitude, m
    i_lo: float = 0.0
    i_hi: float = 0.0
    fit_eta: bool = False
    effects: dict = field(default_factory=dict)   # {name: Effect} from fits.model.effects, if any

    def decimated(self, k: int) -> Problem:
        return self if k <= 1 else replace(self, blocks=[b.decimated(k) for b in self.blocks])

    # ---- parameters (fits.estimation.parameters) ------------------------------------------
    def make_params(self, start: dict[str, float]) -> lmfit.Parameters:
        """lmfit Parameters (in the coordinates q) at an SI start (per-level dict, or global
        dict with _lo/_hi keys)."""
        pairs = self._starting(start)
        return to_lmfit([fp for fp, _ in pairs], {fp.name: v for fp, v in pairs})

    def _starting(self, start: dict[str, float]) -> list[tuple[FreeParam, float]]:
        """(FreeParam, SI start value) of every fitted number; a log parameter's bounds sit
        e^±14 around its start."""
        def log(name, value, **kw):
            return positive(name, value, **kw), value

        z_s, knee = knee_of(start.get("beta", 1.0), start.get("gamma", 1.0), A_FIXED, N_FIXED)
        fitted = {YIELD: start.get("alpha", 1.0) * z_s, "c0": start.get("c0", 1.0),
                  "c1": start.get("c1", 1.0)}
        out: list[tuple[FreeParam, float]] = []
        if self.mode == "per_level":
            out += [log(name, value, unit="N" if name == YIELD else "N·s/m")
                    for name, value in fitted.items()]
        else:
            for name in CURRENT_LAW:
                key = LAW_FITTED[name]
                scale = z_s if name == "alpha" else 1.0
                lo = start.get(f"{name}_lo", fitted[key] / scale) * scale
                out.append(log(f"{key}_lo", lo))
                if self.i_hi > self.i_lo:
                    out.append(log(f"{key}_hi", start.get(f"{name}_hi", lo / scale) * scale))
        out.append(log("k0", start.get("k0", 1.0), unit="N/m"))
        out.append(log(Z_S, z_s, unit="m"))
        out.append(log(KNEE, knee, span=28.0))
        if self.mode == "global" and self.fit_eta:
            out.append(log("eta", start.get("eta", 50.0), lower=0.5, upper=5e4, unit="1/s"))
        k1_unit = self.force_scale / self.x_scale
        k1, x0 = start.get("k1", 0.0), start.get("x0", 0.0)
        out.append((FreeParam("k1", -5.0 * k1_unit, 50.0 * k1_unit, False, k1_unit, "N/m"), k1))
        out.append((FreeParam("f0", -5.0 * self.force_scale, 5.0 * self.force_scale, False,
                              self.force_scale, "N"), -k1 * x0))
        for b in range(len(self.blocks)):
            out += [(p, 0.0) for p in block_state_params(b, self.force_scale)]
        for name, eff in self.effects.items():
            for ep in [p for p in eff.params if p.name in eff.fitted]:
                key = f"{name}{SEP}{ep.name}"
                val = start.get(key, ep.default)
                if ep.name == eff.magnitude and val == ep.lower:
                    val = ep.lower + 0.02 * (ep.upper - ep.lower)   # a zero gradient at 0
                if ep.log and ep.lower > 0:
                    out.append(log(key, val, lower=ep.lower, upper=ep.upper, unit=ep.unit))
                else:
                    out.append((FreeParam(key, ep.lower, ep.upper, False, 1.0, ep.unit), val))
        return out

    def coordinate(self, name: str) -> FreeParam:
        """The FreeParam of a fitted name (its log/scale: bounds, here around a default start,
        are not needed to decode)."""
        return self._coordinates[name]

    @cached_property
    def _coordinates(self) -> dict[str, FreeParam]:
        return {fp.name: fp for fp, _ in self._starting({})}

    def si(self, p: lmfit.Parameters | dict) -> dict[str, float]:
        """SI parameter dict from fitted values (the model's numbers: no states, no effects)."""
        coords = self._coordinates
        val = values_of([coords[k] for k in p if k in coords], p)
        out = spencer_from_knee({k: v for k, v in val.items() if not (k == "f0" or SEP in k)})
        k1 = val["k1"]
        if abs(k1) < 1e-9:          # keep x0 finite: F depends only on k1·x0 here
            k1 = 1e-9 if k1 >= 0 else -1e-9
        out.update(k1=k1, x0=-val["f0"] / k1, A=A_FIXED, n=N_FIXED)
        if self.mode == "global" and not self.i_hi > self.i_lo:
            for name in CURRENT_LAW:
                out[f"{name}_hi"] = out[f"{name}_lo"]
        return out

    def effect_values(self, p) -> dict[str, dict[str, float]]:
        coords = self._coordinates
        out: dict[str, dict[str, float]] = {}
        for name, eff in self.effects.items():
            out[name] = {}
            for ep in eff.params:
                key = f"{name}{SEP}{ep.name}"
                out[name][ep.name] = (coords[key].from_q(q_value(p, key)) if key in p
                                      else float(ep.default))
        return out

    def label(self, name: str) -> str:
        """The name a user reads of a fitted name; the force offset f0 = −k1·x0 is reported
        as x0."""
        return "x0" if name == "f0" else self.coordinate(name).label

    def stderr_per_q(self, name: str, q: float, k1: float) -> float:
        """SI units of the reported number per unit of q at q; σ(x0) = σ(f0)/|k1| to first
        order (k1's own spread is in its own stderr)."""
        fp = self.coordinate(name)
        if name == "f0":
            return fp.scale / max(abs(k1), 1e-300)
        return fp.stderr_si(fp.from_q(q), 1.0)

    def spencer_object(self, si: dict[str, float]):
        """SpencerLevel (per level) or SpencerParams (global) from an SI dict."""
        common = dict(k0=si["k0"], k1=si["k1"], x0=si["x0"], beta=si["beta"], gamma=si["gamma"],
                      A=si["A"], n=si["n"])
        if self.mode == "per_level":
            return spencer.SpencerLevel(alpha=si["alpha"], c0=si["c0"], c1=si["c1"], **common)
        span = self.i_hi - self.i_lo
        law = {}
        for name, (a, b) in LAW_COEFFICIENTS.items():
            lo, hi = si[f"{name}_lo"], si[f"{name}_hi"]
            slope = (hi - lo) / span if span > 0 else 0.0
            law[a], law[b] = lo - slope * self.i_lo, slope
        return spencer.SpencerParams(**law, **common, eta=si.get("eta", float("inf")),
                                     command_unit="A", source="workbench global fit")

    def model_errors(self, p, covar: np.ndarray | None, var_names: list[str]
                     ) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
        """Standard errors and correlations of the model's numbers that are not fitted as they
        stand (α, β, γ; a current law's intercepts and slopes), to first order from the
        covariance of the fitted coordinates (central differences in q)."""
        if covar is None:
            return {}, {}
        q0 = {k: q_value(p, k) for k in p}

        def numbers(name: str | None = None, step: float = 0.0) -> dict[str, float]:
            si = self.si(q0 if name is None else {**q0, name: q0[name] + step})
            model = self.spencer_object(si).to_dict()
            keys = ("alpha", "beta", "gamma") if self.mode == "per_level" else (
                "beta", "gamma", *(k for pair in LAW_COEFFICIENTS.values() for k in pair))
            return {k: float(model[k]) for k in keys}

        h = 1e-6
        names = list(numbers())
        g = np.empty((len(names), len(var_names)))
        for j, v in enumerate(var_names):
            up, down = numbers(v, h), numbers(v, -h)
            g[:, j] = [(up[k] - down[k]) / (2 * h) for k in names]
        cov = g @ np.asarray(covar) @ g.T
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        stderr = {name: float(sd[k]) for k, name in enumerate(names)}
        corr = {a: {b: float(cov[i, j] / (sd[i] * sd[j])) for j, b in enumerate(names)
                    if j != i and sd[i] > 0 and sd[j] > 0} for i, a in enumerate(names)}
        return stderr, corr

    def block_state(self, p, b: int, model) -> tuple[float, float]:
        """Block b's fitted initial state (y(0), z(0)) under `model` (`spencer_object`)."""
        blk = self.blocks[b]
        force, z = (self.coordinate(name).from_q(q_value(p, name))
                    for name in (f"state{SEP}k0_force{b}", f"state{SEP}z{b}"))
        dy, z0 = state_offset(model.at(float(blk.i[0])), force, z)
        return float(blk.x[0]) + dy, z0

    # ---- simulation ---------------------------------------------------------------------------
    def simulate(self, p, rtol: float = 1e-5) -> list[np.ndarray]:
        model = self.spencer_object(self.si(p))
        effects = self.effect_values(p)
        return [simulate_block(model, effects, blk, self.block_state(p, b, model), rtol)
                for b, blk in enumerate(self.blocks)]

    def residual(self, p, rtol: float = 1e-5) -> np.ndarray:
        parts = []
        for blk, force in zip(self.blocks, self.simulate(p, rtol)):
            e = (force[blk.train] - blk.f[blk.train]) / self.force_scale
            e[~np.isfinite(e)] = BAD_RESIDUAL
            parts.append(e)
        return np.concatenate(parts) if parts else np.zeros(1)


def simulate_block(model, effects: dict, blk: Block, state0, rtol: float,
                   eta: float | None = None) -> np.ndarray:
    """Force over one block from state0 = (y0, z0); with effects or a field lag `eta` (1/s) of
    a per-level table, fits.model.damper.DamperModel (its initial state y0 taken as an offset
    from rest)."""
    try:
        if effects or (eta is not None and math.isfinite(eta)):
            from fits.model.damper import DamperModel
            force = DamperModel(model, effects=effects, eta=eta, rtol=rtol).simulate(
                blk.t, blk.x, blk.v, blk.i, components=False,
                initial_state=(float(state0[0]) - float(blk.x[0]), float(state0[1])))[0].force_N
        else:
            force = spencer.simulate(blk.t, blk.x, blk.v, blk.i, model, state0=state0,
                                     field0=float(blk.i[0]), rtol=rtol).force_N
    except SIMULATION_FAILURES:
        force = np.full(len(blk.t), np.nan)
    return np.asarray(force, dtype=float)

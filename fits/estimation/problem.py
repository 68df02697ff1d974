"""The fit's parameterisation: lmfit Parameters ⇄ Spencer objects, and the residual.

Scaling, so that one finite-difference step suits every parameter:
- α, c0, c1, k0, β, γ (and η) are fitted as natural logarithms (positive, many decades);
- k1 and the force offset f0 = −k1·x0 are fitted linearly in units of the force peak-to-peak
  and the stroke amplitude (x0 = −f0/k1 is reported);
- A (= 1) and n (= 2) are fixed: the Bouc-Wen scale redundancy makes A degenerate with α, β, γ;
- each block's initial state is fitted: y(0) − x(0) in amplitudes, z(0) in units of the saturated
  z_s, so no segment starts from an arbitrary state.

Global mode makes α, c0, c1 linear in the (lagged) current between their values at the lowest and
highest fitted current (both fitted as logs, so the law stays positive over the tested range).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import lmfit
import numpy as np

from fits.estimation.starts import A_FIXED, N_FIXED
from fits.spencer import parameters as spencer

LOG_NAMES = ("alpha", "c0", "c1", "k0", "beta", "gamma")
CURRENT_LAW = ("alpha", "c0", "c1")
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
        sl = slice(None, None, k)
        return Block(self.t[sl].copy(), self.x[sl].copy(), self.v[sl].copy(), self.i[sl].copy(),
                     self.f[sl].copy(), self.train[sl].copy(), self.index[sl].copy(),
                     None if self.valid is None else self.valid[sl].copy())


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
    fit_n: bool = False

    def decimated(self, k: int) -> Problem:
        if k <= 1:
            return self
        return Problem([b.decimated(k) for b in self.blocks], self.mode, self.force_scale,
                       self.x_scale, self.i_lo, self.i_hi, self.fit_eta, self.effects, self.fit_n)

    @property
    def n_samples(self) -> int:
        return int(sum(len(b.t) for b in self.blocks))

    @property
    def n_train(self) -> int:
        return int(sum(b.train.sum() for b in self.blocks))

    # ---- parameters -------------------------------------------------------------------------
    def make_params(self, start: dict[str, float], *, eta0: float = 50.0) -> lmfit.Parameters:
        """lmfit Parameters from an SI start (per-level dict, or global dict with _lo/_hi keys)."""
        p = lmfit.Parameters()
        if self.mode == "per_level":
            for name in LOG_NAMES:
                _add_log(p, name, start[name])
        else:
            for name in CURRENT_LAW:
                lo = start.get(f"{name}_lo", start.get(name))
                hi = start.get(f"{name}_hi", lo)
                _add_log(p, f"{name}_lo", lo)
                if self.i_hi > self.i_lo:
                    _add_log(p, f"{name}_hi", hi)
            for name in ("k0", "beta", "gamma"):
                _add_log(p, name, start[name])
            if self.fit_eta:
                _add_log(p, "eta", start.get("eta", eta0), lo=math.log(0.5), hi=math.log(5e4))
        k1_n = start["k1"] * self.x_scale / self.force_scale
        f0_n = -start["k1"] * start["x0"] / self.force_scale
        p.add("k1_n", value=float(np.clip(k1_n, -5.0, 50.0)), min=-5.0, max=50.0)
        p.add("f0_n", value=float(np.clip(f0_n, -5, 5)), min=-5.0, max=5.0)
        if self.fit_n:
            p.add("n", value=float(start.get("n", N_FIXED)), min=1.0, max=4.0)
        for b in range(len(self.blocks)):
            p.add(f"dy{b}_n", value=float(np.clip(start.get(f"dy{b}_n", 0.0), -20, 20)),
                  min=-20.0, max=20.0)
            p.add(f"z{b}_n", value=float(np.clip(start.get(f"z{b}_n", 0.0), -1.2, 1.2)),
                  min=-1.2, max=1.2)
        for name, eff in self.effects.items():
            for ep in eff.params:
                key = f"fx_{name}__{ep.name}"
                val = start.get(key, ep.default)
                if ep.name not in getattr(eff, "fitted", (ep.name,)):
                    continue
                if ep.name == getattr(eff, "magnitude", None) and val == ep.lower:
                    val = ep.lower + 0.02 * (ep.upper - ep.lower)   # a zero gradient at 0
                if ep.log and ep.lower > 0:
                    _add_log(p, key, val, lo=math.log(ep.lower), hi=math.log(ep.upper))
                else:
                    p.add(key, value=float(np.clip(val, ep.lower, ep.upper)), min=ep.lower,
                          max=ep.upper)
        return p

    def si(self, p: lmfit.Parameters | dict) -> dict[str, float]:
        """SI parameter dict from fitted values (log names exponentiated, scales undone)."""
        val = {k: (v.value if hasattr(v, "value") else float(v)) for k, v in p.items()}
        out: dict[str, float] = {}
        for k, v in val.items():
            if k.startswith("log_"):
                out[k[4:]] = math.exp(min(v, 700.0))
            elif not (k.endswith("_n") or k.startswith("fx_")):
                out[k] = v
        k1 = val["k1_n"] * self.force_scale / self.x_scale
        if abs(k1) < 1e-9:          # keep x0 finite: F depends only on k1·x0 here
            k1 = 1e-9 if k1 >= 0 else -1e-9
        out["k1"] = k1
        out["x0"] = -val["f0_n"] * self.force_scale / k1
        out["A"] = A_FIXED
        out["n"] = val.get("n", N_FIXED)
        if self.mode == "global" and not self.i_hi > self.i_lo:
            for name in CURRENT_LAW:
                out[f"{name}_hi"] = out[f"{name}_lo"]
        return out

    def effect_values(self, p) -> dict[str, dict[str, float]]:
        out: dict[str, dict[str, float]] = {}
        for name, eff in self.effects.items():
            out[name] = {}
            for ep in eff.params:
                key = f"fx_{name}__{ep.name}"
                if f"log_{key}" in p:
                    out[name][ep.name] = math.exp(_value(p, f"log_{key}"))
                elif key in p:
                    out[name][ep.name] = _value(p, key)
                else:
                    out[name][ep.name] = float(ep.default)
        return out

    def label(self, name: str, si: dict) -> tuple[str, float]:
        """(the name a user reads, its SI value) of a fitted Parameter's name: the decoding of
        `make_params`' names (`log_c0` → c0, `k1_n` → k1, `f0_n` → x0, `fx_eff__p` → eff.p,
        `dy0_n` → state.dy0)."""
        if name.startswith("log_"):
            key = name[4:]
            if key.startswith("fx_"):
                return key[3:].replace("__", "."), math.exp(0.0)
            return key, si.get(key, float("nan"))
        if name == "k1_n":
            return "k1", si["k1"]
        if name == "f0_n":
            return "x0", si["x0"]
        if name.startswith("fx_"):
            return name[3:].replace("__", "."), float("nan")
        if name.startswith(("dy", "z")) and name.endswith("_n"):
            return f"state.{name[:-2]}", float("nan")
        return name, si.get(name, float("nan"))

    def stderr_scale(self, name: str, k1: float) -> float:
        """What a linear Parameter's standard error is multiplied by to be in SI units."""
        if name == "k1_n":
            return self.force_scale / self.x_scale
        if name == "f0_n":
            # σ(x0) = σ(f0)/k1 to first order (k1's own spread is in its own stderr)
            return self.force_scale / max(abs(k1), 1e-300)
        if name.startswith("dy"):
            return self.x_scale
        return 1.0

    def spencer_object(self, si: dict[str, float]):
        """SpencerLevel (per level) or SpencerParams (global) from an SI dict."""
        common = dict(k0=si["k0"], k1=si["k1"], x0=si["x0"], beta=si["beta"], gamma=si["gamma"],
                      A=si["A"], n=si["n"])
        if self.mode == "per_level":
            return spencer.SpencerLevel(alpha=si["alpha"], c0=si["c0"], c1=si["c1"], **common)
        span = self.i_hi - self.i_lo
        law = {}
        for name, (a, b) in {"alpha": ("alpha_a", "alpha_b"), "c0": ("c0a", "c0b"),
                             "c1": ("c1a", "c1b")}.items():
            lo, hi = si[f"{name}_lo"], si[f"{name}_hi"]
            slope = (hi - lo) / span if span > 0 else 0.0
            law[a], law[b] = lo - slope * self.i_lo, slope
        return spencer.SpencerParams(**law, **common, eta=si.get("eta", float("inf")),
                                     command_unit="A", source="workbench global fit")

    def block_state(self, p, b: int, si: dict[str, float]) -> tuple[float, float]:
        blk = self.blocks[b]
        lvl = self._z_level(si, float(blk.i[0]))
        z_s = (lvl["A"] / max(lvl["beta"] + lvl["gamma"], 1e-300)) ** (1.0 / lvl["n"])
        return (float(blk.x[0]) + _value(p, f"dy{b}_n") * self.x_scale,
                _value(p, f"z{b}_n") * z_s)

    def _z_level(self, si, u):
        return si if self.mode == "per_level" else {"A": si["A"], "beta": si["beta"],
                                                     "gamma": si["gamma"], "n": si["n"]}

    # ---- simulation ---------------------------------------------------------------------------
    def simulate(self, p, rtol: float = 1e-5) -> list[np.ndarray]:
        si = self.si(p)
        model = self.spencer_object(si)
        effects = self.effect_values(p)
        out = []
        for b, blk in enumerate(self.blocks):
            state0 = self.block_state(p, b, si)
            out.append(simulate_block(model, effects, blk, state0, rtol))
        return out

    def residual(self, p, rtol: float = 1e-5) -> np.ndarray:
        parts = []
        for blk, force in zip(self.blocks, self.simulate(p, rtol)):
            e = (force[blk.train] - blk.f[blk.train]) / self.force_scale
            bad = ~np.isfinite(e)
            if bad.any():
                e[bad] = BAD_RESIDUAL
            parts.append(e)
        return np.concatenate(parts) if parts else np.zeros(1)


def simulate_block(model, effects: dict, blk: Block, state0, rtol: float) -> np.ndarray:
    """Force over one block from state0 = (y0, z0); with effects, fits.model.damper.DamperModel."""
    try:
        if effects:
            force = _simulate_composite(model, effects, blk, state0, rtol)
        else:
            force = spencer.simulate(blk.t, blk.x, blk.v, blk.i, model, state0=state0,
                                     field0=float(blk.i[0]), rtol=rtol).force_N
    except SIMULATION_FAILURES:
        force = np.full(len(blk.t), np.nan)
    return np.asarray(force, dtype=float)


def _simulate_composite(model, effects: dict, blk: Block, state0, rtol: float) -> np.ndarray:
    """DamperModel from the block's initial state (y0, z0), bridged in 1e-6 of a sample
    interval (`ModelState.starting_at`)."""
    from fits.model.damper import DamperModel, ModelState
    dm = DamperModel(model, effects=effects, rtol=rtol)
    start = ModelState.starting_at(float(blk.t[0]), float(blk.x[0]), float(blk.v[0]),
                                   float(blk.i[0]), float(state0[0]), float(state0[1]),
                                   1e-6 * float(blk.t[1] - blk.t[0]))
    out, _ = dm.simulate(blk.t, blk.x, blk.v, blk.i, state=start, components=False)
    return out.force_N


def _add_log(p: lmfit.Parameters, name: str, value: float, lo: float | None = None,
             hi: float | None = None) -> None:
    v = math.log(max(float(value), 1e-300)) if np.isfinite(value) and value > 0 else 0.0
    lo = v - 14.0 if lo is None else lo
    hi = v + 14.0 if hi is None else hi
    p.add(f"log_{name}", value=float(np.clip(v, lo, hi)), min=lo, max=hi)


def _value(p, key: str) -> float:
    v = p[key]
    return float(v.value if hasattr(v, "value") else v)

"""Catalogue of physical effects the Spencer model leaves out (REFERENCE §6).

Each effect is a small class with its parameters (bounds, units), a sentence a technician
understands, the signature it leaves in the residual, and exactly one hook, chosen by its kind:

    "input"      transform(p, sig, state) -> (sig, state)    changes what the damper sees
                 (its stroke, velocity or field command) before the Spencer model runs;
    "parameter"  scaling(p) -> ParameterScaling               acts inside the compiled loop:
                 scales Spencer parameters by the heat the model itself has dissipated or by
                 the stroke's direction, or puts a mount with play between rod and piston;
    "force"      force(p, sig) -> array                       an additive force beside Spencer's;
    "output"     apply(p, force, sig, state) -> (force, state) changes the force as recorded;
    "series"     deflection_m(p, force) -> array              how far the load path gives under
                 the force, so that the damper strokes less than the rig (solved by one
                 fixed-point pass in `fits.model.damper`).

lmfit composes outputs only (op(left, right)); effects that act on the model's insides are the
"input" and "parameter" kinds, and `fits.model.damper.DamperModel` runs them in this order:
inputs → Spencer (with parameter scaling) → + forces → outputs, and a series effect wraps
that whole chain. Every effect is neutral when its `magnitudes` are zero, so the base model is
the augmented one at zero magnitude.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np
from scipy.interpolate import Akima1DInterpolator

from fits.spencer.parameters import lag_continuing


@dataclass(frozen=True)
class EffectParam:
    """One parameter of an effect: default, fitting bounds, unit; `log` = fit on a log scale."""

    name: str
    default: float
    lower: float
    upper: float
    unit: str
    log: bool = False


@dataclass
class Signals:
    """What the damper sees over one record (or chunk). Input effects return modified copies."""

    time_s: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    current_A: np.ndarray
    acceleration_m_s2: np.ndarray | None = None


@dataclass(frozen=True)
class ParameterScaling:
    """How a parameter effect acts inside the compiled loop. It scales Spencer columns ("c0",
    "alpha", ...):

    × exp(−heat_per_joule[c]·Q), Q the heat stored in the damper (J): it integrates the
      Spencer force times velocity and leaks with `cooling_time_s` (a lumped temperature);
    × (1 − velocity_sign[c]·tanh(ẋ/velocity_smoothing_m_s)): valve asymmetry, by the direction
      of the flow (ẋ > 0 compresses the damper)."""

    heat_per_joule: Mapping[str, float] = field(default_factory=dict)
    cooling_time_s: float = math.inf
    velocity_sign: Mapping[str, float] = field(default_factory=dict)
    velocity_smoothing_m_s: float = 1.0
    #: half the gap of a mount with play between the rod and the piston: no force passes
    #: while it is open (the piston then moves so that the damper's own force is zero)
    play_half_gap_m: float = 0.0
    #: the mount's compliance beyond the gap (m/N); 0: a rigid contact
    play_compliance_m_N: float = 0.0


class Effect:
    """Base class. Subclasses set the class attributes and implement their kind's hook."""

    name: ClassVar[str]
    kind: ClassVar[str]                 # "force" | "input" | "parameter" | "output" | "series"
    explanation: ClassVar[str]
    signature: ClassVar[str]
    params: ClassVar[tuple[EffectParam, ...]]
    #: the parameters whose zero together makes the effect neutral
    magnitudes: ClassVar[tuple[str, ...]]
    magnitude: ClassVar[str]            # the first of them (set from `magnitudes`)
    #: parameters a fit frees, the others staying at their value (default: all of them)
    fitted: ClassVar[tuple[str, ...]]
    order: ClassVar[int] = 0            # order among effects of the same kind
    #: extra starting magnitudes for a fit (besides zero) where the force is far from linear
    #: in the magnitude, so that a fit from zero alone can stall
    trial_magnitudes: ClassVar[tuple[float, ...]] = ()
    #: parameters freed only by the last refit of `Diagnosis.add`, from its best start (free
    #: play's load-cell zero): freed in the ranking's short refits they trade against the
    #: Spencer numbers and lead them into the wrong valley
    polished: ClassVar[tuple[str, ...]] = ()
    #: parameters shown beside the magnitudes where a fitted size is reported
    size_params: ClassVar[tuple[str, ...]] = ()
    #: a local refit from the base model often stalls (free play, current lag): the diagnosis
    #: polishes it longer and tries fresh starts
    stalls_from_zero: ClassVar[bool] = False
    #: whether those fresh starts include the fitting engine's multi-start fit with the effect
    #: (its data-driven starts land in the right valley for a lag, not for a gap)
    engine_start: ClassVar[bool] = True
    #: the effect leaves no trace unless the current changes inside scored, continuous data
    #: (a lag of the field behind the command): without such steps it is not ranked
    needs_current_steps: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        cls.magnitude = cls.magnitudes[0]
        if "fitted" not in vars(cls):
            cls.fitted = tuple(p.name for p in cls.params)

    def param(self, name: str) -> EffectParam:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(f"effect {self.name!r} has no parameter {name!r}; "
                       f"it has {', '.join(q.name for q in self.params)}")

    def resolve(self, values: dict[str, float] | None) -> dict[str, float]:
        """Full parameter dict: given values over defaults; unknown names fail with a message."""
        values = dict(values or {})
        known = {p.name for p in self.params}
        extra = set(values) - known
        if extra:
            raise KeyError(f"effect {self.name!r} has no parameter(s) {', '.join(sorted(extra))}; "
                           f"it has {', '.join(sorted(known))}")
        return {p.name: float(values.get(p.name, p.default)) for p in self.params}

    def magnitude_names(self) -> tuple[str, ...]:
        return self.magnitudes

    def is_neutral(self, p: dict[str, float]) -> bool:
        return all(p[m] == 0.0 for m in self.magnitude_names())

    def zero_N(self, p: dict[str, float]) -> float:
        """What the load cell reads on top of the force the damper passes: its zero offset.
        Only an effect that can stop the force from passing (free play) makes it visible;
        without one the Spencer spring's k1·x0 carries any offset."""
        return 0.0


# ---------------------------------------------------------------------------------- force kind


class FluidInertia(Effect):
    name = "fluid_inertia"
    kind = "force"
    explanation = ("The oil pushed through the piston has mass and must be accelerated, so the "
                   "damper pushes back in proportion to the stroke's acceleration, more at high "
                   "frequency.")
    signature = ("residual in phase with acceleration (proportional to it), growing with the "
                 "square of the frequency, the same at every current")
    params = (EffectParam("mass_kg", 0.0, 0.0, 500.0, "kg"),)
    magnitudes = ("mass_kg",)

    def force(self, p, sig: Signals) -> np.ndarray:
        if sig.acceleration_m_s2 is None:
            raise ValueError("fluid_inertia needs the acceleration")
        return p["mass_kg"] * sig.acceleration_m_s2


class CoulombFriction(Effect):
    name = "coulomb_friction"
    kind = "force"
    explanation = ("The seals rub on the rod with a nearly constant force that flips direction "
                   "whenever the stroke reverses, whatever the coil current; seals that stick "
                   "break away with a little more force than they slide with.")
    signature = ("a step of the residual at zero velocity, the same height at every current and "
                 "frequency (residual vs velocity looks like a sign function, with a peak just "
                 "after the reversal when the seals stick)")
    # F = [F_c + F_b·exp(−(v/v_s)²)]·tanh(v/ε): sliding force F_c, breakaway excess F_b that
    # dies out above the Stribeck velocity v_s, ε the seal's compliance as a smoothing.
    params = (EffectParam("force_N", 0.0, 0.0, 2000.0, "N"),
              EffectParam("breakaway_N", 0.0, 0.0, 2000.0, "N"),
              EffectParam("stribeck_m_s", 0.005, 5e-4, 0.1, "m/s", log=True),
              EffectParam("smoothing_m_s", 0.002, 1e-4, 0.05, "m/s", log=True))
    magnitudes = ("force_N", "breakaway_N")

    def force(self, p, sig: Signals) -> np.ndarray:
        v = sig.velocity_m_s
        level = p["force_N"]
        if p["breakaway_N"] != 0.0:
            level = level + p["breakaway_N"] * np.exp(-(v / p["stribeck_m_s"]) ** 2)
        return level * np.tanh(v / p["smoothing_m_s"])


class GasSpring(Effect):
    name = "gas_spring"
    kind = "force"
    explanation = ("The gas accumulator that makes room for the rod is compressed as the rod "
                   "goes in, so it pushes back harder and harder the further the damper is "
                   "compressed (a spring that stiffens, not a straight line).")
    signature = ("residual a curved function of displacement only: the same at every frequency "
                 "and current, not symmetric about mid-stroke")
    # F = k·L/κ·[(1 − x/L)^(−κ) − 1]: polytropic gas of equivalent column length L; its slope at
    # x = 0 is k. The linear part trades with Spencer's k1; the curvature is what betrays it.
    POLYTROPIC_INDEX = 1.3
    MIN_RATIO = 0.05        # the column never collapses below this fraction of its length
    params = (EffectParam("stiffness_N_m", 0.0, 0.0, 2.0e6, "N/m"),
              EffectParam("gas_length_m", 0.03, 0.012, 1.0, "m", log=True))
    magnitudes = ("stiffness_N_m",)

    def force(self, p, sig: Signals) -> np.ndarray:
        kappa = self.POLYTROPIC_INDEX
        length = p["gas_length_m"]
        # positive displacement compresses the gas; keep the column from collapsing
        ratio = np.maximum(1.0 - sig.displacement_m / length, self.MIN_RATIO)
        return p["stiffness_N_m"] * length / kappa * (ratio ** (-kappa) - 1.0)


# ---------------------------------------------------------------------------------- input kind


class CurrentLag(Effect):
    name = "current_lag"
    kind = "input"
    explanation = ("The coil's inductance and eddy currents in the steel make the magnetic field "
                   "build up and decay more slowly than the current command, so the force "
                   "catches up late after each current step.")
    signature = ("transients in the residual just after current steps, decaying within tens of "
                 "milliseconds; nothing in constant-current segments")
    # Up to three first-order lags of the command in series with Spencer's own η filter: the
    # current driver's closed loop, the coil and the eddy currents in the steel, which a
    # critically damped pair of poles describes (generator B's recordings: η and three stages
    # came to 15, 15, 7.4 and 2.0 ms against its 15, 15, 7.7 and 1.2; with two stages the
    # missing one bent the others to 13, 13 and 13 ms and left 6.2 N after each step). A stage
    # at zero is off.
    stalls_from_zero = True
    needs_current_steps = True
    params = (EffectParam("tau_s", 0.0, 0.0, 0.3, "s"),
              EffectParam("second_tau_s", 0.0, 0.0, 0.3, "s"),
              EffectParam("third_tau_s", 0.0, 0.0, 0.3, "s"))
    magnitudes = ("tau_s", "second_tau_s", "third_tau_s")
    trial_magnitudes = (0.01, 0.04)

    def transform(self, p, sig: Signals, state):
        t = np.ascontiguousarray(sig.time_s, dtype=np.float64)
        c = np.ascontiguousarray(sig.current_A, dtype=np.float64)
        taus = [p[stage] for stage in self.magnitudes if p[stage] > 0.0]
        # carried: the previous chunk's last time, command and each stage's output
        t_prev, c_prev, outs_prev = (None, None, None) if state is None else state
        out, outs = c, []
        for k, tau in enumerate(taus):
            before = None if t_prev is None else (
                t_prev, c_prev if k == 0 else outs_prev[k - 1], outs_prev[k])
            out = lag_continuing(t, out, 1.0 / tau, before)
            outs.append(float(out[-1]))
        carried = (float(t[-1]), float(c[-1]), tuple(outs))
        return (sig if not taus else replace(sig, current_A=out)), carried


# ------------------------------------------------------------------------------ parameter kind


class ThermalFade(Effect):
    name = "thermal_fade"
    kind = "parameter"
    explanation = ("The work the damper does turns into heat; the warmer oil is thinner, so the "
                   "viscous part of the force slowly falls over a long run (the field-dependent "
                   "yield force less so), and recovers as the damper cools.")
    signature = ("a slow downward trend of the force over the session (per-cycle residual "
                 "drifts with the dissipated energy), largest where the velocity is highest")
    # A lumped temperature: Q (J) integrates the dissipated power and leaks with the cooling
    # time, so Q/C is the temperature rise; c0, c1 fall as exp(−k·Q), α as exp(−k_y·Q).
    params = (EffectParam("fade_per_kJ", 0.0, 0.0, 0.2, "1/kJ"),
              EffectParam("yield_fade_per_kJ", 0.0, 0.0, 0.2, "1/kJ"),
              EffectParam("cooling_time_s", 1800.0, 30.0, 1.0e5, "s", log=True))
    magnitudes = ("fade_per_kJ", "yield_fade_per_kJ")

    def scaling(self, p) -> ParameterScaling:
        viscous = p["fade_per_kJ"] / 1000.0
        return ParameterScaling(
            heat_per_joule={"c0": viscous, "c1": viscous, "alpha": p["yield_fade_per_kJ"] / 1000.0},
            cooling_time_s=p["cooling_time_s"])


class ValveAsymmetry(Effect):
    name = "valve_asymmetry"
    kind = "parameter"
    explanation = ("The valves and the gap around the piston pass oil more easily one way than "
                   "the other, so the viscous force (and the field's yield force) differ between "
                   "compression and rebound at the same speed.")
    signature = ("residual even in velocity and growing with it (viscous part) or a step at "
                 "each reversal of the same sign on both strokes (yield part); the loop is "
                 "taller on one side")
    # c0 (the high-speed viscous term) is c0·(1 + a) in rebound and c0·(1 − a) in
    # compression, α likewise with b: the flow's direction picks the valve path, switching
    # smoothly over a few mm/s around each reversal. (Scaling α by the sign of z instead,
    # the yield force's own direction, left 2.0× the floor on generator B's valves; 1.4× so.)
    FLOW_SMOOTHING_M_S = 0.005
    params = (EffectParam("viscous_asymmetry", 0.0, -0.6, 0.6, "1"),
              EffectParam("yield_asymmetry", 0.0, -0.6, 0.6, "1"))
    magnitudes = ("viscous_asymmetry", "yield_asymmetry")

    def scaling(self, p) -> ParameterScaling:
        # compression is ẋ > 0: the factor (1 − a·tanh) lowers it for a > 0
        return ParameterScaling(velocity_sign={"c0": p["viscous_asymmetry"],
                                               "alpha": p["yield_asymmetry"]},
                                velocity_smoothing_m_s=self.FLOW_SMOOTHING_M_S)


class FreePlay(Effect):
    name = "free_play"
    kind = "parameter"
    explanation = ("A loose mount or worn bush leaves a gap between the rig and the damper: "
                   "after every reversal the rig crosses it before the damper is taken up, "
                   "and while it does no force passes, so the force sits at the load cell's "
                   "zero for a moment.")
    signature = ("the force stays near zero for a short stretch after each reversal; the "
                 "residual sits at the loop's ends and is relatively strongest at small stroke "
                 "amplitude")
    # Evaluated inside the compiled loop (spencer.kernel.advance_with_play; a contact that
    # gives beyond the gap, a rubber bush, in advance_mount: generator B's worn mount, 0.2 mm
    # and 5 MN/m, fits as 0.199 mm and 0.197 mm/kN).
    # sensor_zero_N: while the gap is open the load cell reads its own zero, not 0 N (generator
    # B's load cell sits 4.9 N off in seed 2, where a fit that must read 0 N there stopped at
    # 1.57x the noise floor; with the force tared, 1.25x)
    params = (EffectParam("gap_m", 0.0, 0.0, 0.004, "m"),
              EffectParam("contact_compliance_m_N", 0.0, 0.0, 2.0e-6, "m/N"),
              EffectParam("sensor_zero_N", 0.0, -500.0, 500.0, "N"))
    magnitudes = ("gap_m",)
    fitted = ("gap_m", "contact_compliance_m_N")
    polished = ("sensor_zero_N",)
    trial_magnitudes = (0.0001, 0.0004)
    stalls_from_zero = True
    # in all 19 recorded adds (both generators, short and standard records) the engine's fit
    # with a gap ended 1.6 to 900 times the best start's cost, never the best
    engine_start = False
    size_params = ("contact_compliance_m_N",)

    #: below these the gap is none and the contact rigid: an optimiser that keeps its points
    #: strictly inside the bounds puts 2e-14 m and 1e-17 m/N there, and a contact that stiff
    #: makes the mount's stiff ODE crawl (0.4 s per simulation instead of 5 ms). A contact
    #: stiffer than 2 GN/m gives under 1 µm at 2 kN, below an LVDT's noise; the refit's first
    #: difference step (1e-9 m/N) stays above it, so a rigid contact still sees the gradient.
    NO_GAP_M = 1e-9
    RIGID_M_N = 5e-10

    def zero_N(self, p) -> float:
        return p["sensor_zero_N"] if p["gap_m"] > self.NO_GAP_M else 0.0

    def scaling(self, p) -> ParameterScaling:
        # without a gap it is no free play (a load path's compliance alone is
        # series_compliance): neutral, so that a fit of it to zero gap means "not there"
        if p["gap_m"] <= self.NO_GAP_M:
            return ParameterScaling()
        compliance = p["contact_compliance_m_N"]
        return ParameterScaling(play_half_gap_m=0.5 * p["gap_m"],
                                play_compliance_m_N=compliance if compliance > self.RIGID_M_N
                                else 0.0)


# ------------------------------------------------------------------------------- series kind


class SeriesCompliance(Effect):
    name = "series_compliance"
    kind = "series"
    explanation = ("The mounts, the load cell's fixture or the oil itself give a little under "
                   "load, so the piston strokes less than the rig does: the force lags the "
                   "stroke, most at small strokes and high frequency, where the force is large "
                   "for the motion.")
    signature = ("residual ≈ −compliance·(dF/dt)·(∂F/∂x): like a force delay at the reversals, "
                 "but one that grows with the force over the stroke (small amplitude, high "
                 "current) instead of staying the same time everywhere")
    # The load path is a spring of compliance C (m/N) in series with the damper: the piston
    # strokes x − C·F. Stiff mounts are 2–20 MN/m: C of 0.05–0.5 mm/kN.
    params = (EffectParam("compliance_m_N", 0.0, 0.0, 2.0e-6, "m/N"),)
    magnitudes = ("compliance_m_N",)
    trial_magnitudes = (3.0e-7,)

    def deflection_m(self, p, force: np.ndarray) -> np.ndarray:
        return p["compliance_m_N"] * force


# --------------------------------------------------------------------------------- output kind


class AsymmetricDamping(Effect):
    name = "asymmetric_damping"
    kind = "output"
    explanation = ("The valves let oil through more easily one way than the other, so the damper "
                   "is stronger in rebound than in compression (or the reverse).")
    signature = ("residual even in velocity: the same sign on both strokes, growing with the "
                 "force; shifts the loop up or down on one side only")
    # F → F·(1 + r·sign F): compression/rebound force ratio (1 + r)/(1 − r) (x > 0 is
    # compression and the damping force has the sign of ẋ, as in valve_asymmetry)
    params = (EffectParam("asymmetry", 0.0, -0.5, 0.5, "1"),)
    magnitudes = ("asymmetry",)

    def apply(self, p, force, sig: Signals, state):
        return force + p["asymmetry"] * np.abs(force), state


class ChannelSkew(Effect):
    name = "channel_skew"
    kind = "output"
    order = 100          # last: it is the recording chain, not the damper
    explanation = ("The force and displacement channels are not sampled at the same instant "
                   "(different filters or modules), so the recorded force is shifted in time "
                   "against the stroke.")
    signature = ("residual ≈ −τ·dF/dt: large where the force changes fast (at reversals), "
                 "growing with frequency, anti-symmetric about the loop")
    # recorded force(t) = damper force(t − τ); τ > 0: force channel late (the physical case,
    # exact in chunks); τ < 0 needs future samples and holds the chunk's last value.
    MAX_DELAY_S = 0.02
    params = (EffectParam("delay_s", 0.0, -MAX_DELAY_S, MAX_DELAY_S, "s"),)
    magnitudes = ("delay_s",)
    # from zero delay alone the first stage can stay there (generator B's 2.25 ms phase lead,
    # seed 5: no gain, and fluid inertia was named); a millisecond either way puts it on slope
    trial_magnitudes = (-0.001, 0.001)

    def apply(self, p, force, sig: Signals, state):
        tau = p["delay_s"]
        t = np.asarray(sig.time_s, dtype=np.float64)
        if state is not None:
            t_hist, f_hist = state
            t_ext = np.concatenate((t_hist, t))
            f_ext = np.concatenate((f_hist, force))
        else:
            t_ext, f_ext = t, force
        out = force if tau == 0.0 else _resampled(t - tau, t_ext, f_ext)
        # keep enough history for the largest delay the bounds allow
        dt = float(t[-1] - t[0]) / (len(t) - 1) if len(t) > 1 else 1e-3
        keep = int(math.ceil(self.MAX_DELAY_S / max(dt, 1e-9))) + 2
        return out, (t_ext[-keep:].copy(), f_ext[-keep:].copy())


def _resampled(t_query, t, f):
    """f at t_query by Akima's local cubic, held at the ends. Linear interpolation misses
    the sharp bend of the force at reversals by a whole noise floor at 500 Hz (0.5 sample of
    delay: 5.7 N against 2.7 N), and a global spline overshoots there."""
    if len(t) < 3:
        return np.interp(t_query, t, f)
    return Akima1DInterpolator(t, f)(np.clip(t_query, t[0], t[-1]))


#: The catalogue, by name. Instances are stateless: parameters and chunk state are passed in.
EFFECTS: dict[str, Effect] = {cls.name: cls() for cls in (
    FluidInertia, CoulombFriction, GasSpring, AsymmetricDamping, ValveAsymmetry, FreePlay,
    CurrentLag, ThermalFade, SeriesCompliance, ChannelSkew)}

KINDS = ("input", "parameter", "force", "output", "series")


def get_effect(name: str) -> Effect:
    try:
        return EFFECTS[name]
    except KeyError:
        raise KeyError(f"unknown effect {name!r}; the catalogue has {', '.join(EFFECTS)}") from None

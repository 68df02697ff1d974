"""The hidden effects of generator B: one physical law each, written apart from the
diagnosis's catalogue (other laws for the same physics), with the magnitudes the benchmark
injects.

Where each acts:

    force     fluid_inertia, coulomb_friction, gas_spring   added to the damper's force
    damper    asymmetric_damping, free_play, thermal_fade   inside the integration (damper.py)
    field     current_lag                                   between the coil current and field
    chain     channel_skew, phase_lead                      in the displacement channel

Magnitudes were chosen so that each effect moves the force by about 1–3 % of the force's
peak-to-peak (RMS over the recording; `session.effect_size` measures it).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from benchmarks.generator_b.damper import InsideEffects


@dataclass(frozen=True)
class Passage:
    """One flow passage the oil column runs through: length and cross-section."""

    length_m: float
    area_m2: float


@dataclass(frozen=True)
class FluidInertia:
    """Inertance of the oil column: F = I·p̈, I = ρ·A_p²·Σ L_i/A_i (the piston's swept area
    A_p pushes the oil through passages of area A_i, so the oil there moves A_p/A_i times as
    fast). Passages: the annular valve gap in the piston and an external bypass line."""

    density_kg_m3: float = 3100.0                   # MR fluid
    piston_d_m: float = 0.040
    rod_d_m: float = 0.012
    passages: tuple[Passage, ...] = (
        Passage(0.028, math.pi * 0.037 * 0.8e-3),   # annulus: D 37 mm, gap 0.8 mm, 28 mm long
        Passage(0.24, math.pi / 4 * 0.0065 ** 2),   # bypass line: 6.5 mm bore, 240 mm long
    )

    @property
    def swept_area_m2(self) -> float:
        return math.pi / 4 * (self.piston_d_m ** 2 - self.rod_d_m ** 2)

    @property
    def inertance_kg(self) -> float:
        return self.density_kg_m3 * self.swept_area_m2 ** 2 * sum(
            p.length_m / p.area_m2 for p in self.passages)

    def force(self, x, v, a) -> np.ndarray:
        return self.inertance_kg * np.asarray(a)


@dataclass(frozen=True)
class SealFriction:
    """Seal friction with a Stribeck peak: F = [F_c + (F_s − F_c)·exp(−(|v|/v_s)²)]·v/√(v² + ε²)
    (static F_s > kinetic F_c; the algebraic sign is the seal's own compliance)."""

    kinetic_N: float = 60.0
    static_N: float = 100.0
    stribeck_m_s: float = 0.004
    smoothing_m_s: float = 0.0005

    def force(self, x, v, a) -> np.ndarray:
        v = np.asarray(v)
        level = self.kinetic_N + (self.static_N - self.kinetic_N) * np.exp(
            -(np.abs(v) / self.stribeck_m_s) ** 2)
        return level * v / np.sqrt(v * v + self.smoothing_m_s ** 2)


@dataclass(frozen=True)
class GasSpring:
    """Accumulator gas compressed adiabatically by the rod entering (x > 0: compression):
    F = p0·A_r·[(V0/(V0 − A_r·x))^γ − 1], γ = 1.4. The −1 takes out the preload p0·A_r, as
    a load cell tared at mid-stroke does: F(0) = 0."""

    preload_Pa: float = 3.8e6
    gas_volume_m3: float = 8.0e-6
    rod_d_m: float = 0.012
    gamma: float = 1.4

    @property
    def rod_area_m2(self) -> float:
        return math.pi / 4 * self.rod_d_m ** 2

    def force(self, x, v, a) -> np.ndarray:
        ar = self.rod_area_m2
        vol = self.gas_volume_m3 - ar * np.asarray(x)
        return self.preload_Pa * ar * ((self.gas_volume_m3 / vol) ** self.gamma - 1.0)


@dataclass(frozen=True)
class ValveAsymmetry:
    """Different compression and rebound valving: c0 → c0·(1 − a_c·s), α → α·(1 − a_α·s),
    s = v/√(v² + v_s²) the smoothed sign of the piston velocity (v > 0 compression), so
    rebound is the stronger stroke. Acts inside the Bouc-Wen integration."""

    c0: float = 0.14
    alpha: float = 0.08
    smoothing_m_s: float = 0.005

    def inside(self) -> InsideEffects:
        return InsideEffects(asym_c0=self.c0, asym_alpha=self.alpha,
                             asym_v_m_s=self.smoothing_m_s)


@dataclass(frozen=True)
class MountPlay:
    """A worn mount: a dead band of `gap_m` (total) then a contact stiffness k_c, in series
    with the damper; the piston's stroke follows from the force balance (massless piston)."""

    gap_m: float = 0.00020
    contact_N_m: float = 5.0e6
    corner_m: float = 2e-6

    def inside(self) -> InsideEffects:
        return InsideEffects(gap_m=self.gap_m, contact_N_m=self.contact_N_m,
                             contact_eps_m=self.corner_m)


@dataclass(frozen=True)
class EddyLag:
    """Eddy currents in the piston's steel: the field follows the coil's own field through a
    critically damped second-order lag, w̃'' = ω²(w − w̃) − 2ω·w̃', whose delay is 2/ω."""

    delay_s: float = 0.030

    @property
    def omega(self) -> float:
        return 2.0 / self.delay_s


@dataclass(frozen=True)
class HeatFade:
    """A lumped temperature, C·dT/dt = P − (T − T_amb)/R (P: the damper's dissipated power
    plus the coil's I²R); c0 and c1 fall linearly with T, α less."""

    heat_capacity_J_K: float = 600.0
    thermal_resistance_K_W: float = 0.35
    ambient_C: float = 25.0
    c0_per_K: float = 0.0045
    c1_per_K: float = 0.0045
    alpha_per_K: float = 0.0015
    coil_ohm: float = 3.5

    def inside(self) -> InsideEffects:
        return InsideEffects(fade_c0_per_K=self.c0_per_K, fade_c1_per_K=self.c1_per_K,
                             fade_alpha_per_K=self.alpha_per_K,
                             heat_capacity_J_K=self.heat_capacity_J_K,
                             thermal_resistance_K_W=self.thermal_resistance_K_W,
                             ambient_C=self.ambient_C, coil_ohm=self.coil_ohm)


@dataclass(frozen=True)
class DisplacementSkew:
    """The displacement channel sampled `delay_s` before the force channel (> 0: the stroke
    recorded late); taken from the fine-grid simulation at the offset instants."""

    delay_s: float = 0.0020


@dataclass(frozen=True)
class LvdtLowPass:
    """The LVDT conditioner's demodulation low-pass on the displacement channel: second
    order, cutoff f_c, damping ζ (0.707: Butterworth), group delay ≈ 2ζ/(2π f_c)."""

    cutoff_Hz: float = 100.0
    zeta: float = 0.707

    @property
    def omega(self) -> float:
        return 2.0 * math.pi * self.cutoff_Hz


FORCE_CASES = ("fluid_inertia", "coulomb_friction", "gas_spring")
DAMPER_CASES = ("asymmetric_damping", "free_play", "thermal_fade")
CHAIN_CASES = ("channel_skew", "phase_lead")
CASES = ("none",) + FORCE_CASES + DAMPER_CASES + ("current_lag",) + CHAIN_CASES

#: skew alternates its sign over seeds: even seeds +2.0 ms (stroke late), odd −1.6 ms
SKEW_BY_PARITY = (0.0020, -0.0016)


@dataclass(frozen=True)
class Injected:
    """What one case injects: at most one of these is set."""

    case: str
    force: FluidInertia | SealFriction | GasSpring | None = None
    inside: ValveAsymmetry | MountPlay | HeatFade | None = None
    eddy: EddyLag | None = None
    skew: DisplacementSkew | None = None
    lvdt: LvdtLowPass | None = None
    extra: dict = field(default_factory=dict)

    def inside_effects(self) -> InsideEffects:
        return self.inside.inside() if self.inside is not None else InsideEffects()

    def law(self):
        for part in (self.force, self.inside, self.eddy, self.skew, self.lvdt):
            if part is not None:
                return part
        return None

    def describe(self) -> dict:
        law = self.law()
        out = {"case": self.case, "law": None if law is None else type(law).__name__,
               "params": {} if law is None else _plain(asdict(law))}
        if isinstance(law, FluidInertia):
            out["params"]["inertance_kg"] = law.inertance_kg
        if isinstance(law, EddyLag):
            out["params"]["omega_1_s"] = law.omega
        return out


def _plain(d):
    if isinstance(d, dict):
        return {k: _plain(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [_plain(v) for v in d]
    return d


def injected(case: str, seed: int = 0) -> Injected:
    """The effect of `case` as generator B injects it for `seed`."""
    if case == "none":
        return Injected(case)
    if case == "fluid_inertia":
        return Injected(case, force=FluidInertia())
    if case == "coulomb_friction":
        return Injected(case, force=SealFriction())
    if case == "gas_spring":
        return Injected(case, force=GasSpring())
    if case == "asymmetric_damping":
        return Injected(case, inside=ValveAsymmetry())
    if case == "free_play":
        return Injected(case, inside=MountPlay())
    if case == "thermal_fade":
        return Injected(case, inside=HeatFade())
    if case == "current_lag":
        return Injected(case, eddy=EddyLag())
    if case == "channel_skew":
        return Injected(case, skew=DisplacementSkew(SKEW_BY_PARITY[seed % 2]))
    if case == "phase_lead":
        return Injected(case, lvdt=LvdtLowPass())
    raise ValueError(f"unknown case {case!r}; generator B has {', '.join(CASES)}")

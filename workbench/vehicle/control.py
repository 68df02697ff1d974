"""Semi-active control laws and the MR damper as the vehicle sees it.

Each law picks the coil command once per substep, clipped to the damper's range [i_min, i_max];
the field then follows through u̇ = −η·(u − command) (η from the damper's parameters).

- constant:I      — a fixed command I.
- skyhook-onoff   — i_max when the sprung mass moves the same way as the suspension extends or
                    compresses (vs·(vs − vu) > 0), else i_min.
- skyhook         — continuous: the desired link force c_sky·vs (where it can be dissipated) is
                    realised by the current at which the damper model's instantaneous force equals
                    it (linear between the forces at i_min and i_max, clipped).
- groundhook(-onoff) — the same with the unsprung mass: desired force −c_ground·vu when −vu·vrel>0.
- hybrid          — α·c_sky·(skyhook term) + (1 − α)·c_ground·(groundhook term), then as skyhook.

Gains are in N·s/m. Defaults: c_sky 4000 (≈ critical damping of the sprung mass on ks,
2·√(ks·ms) = 7350, times 0.55), c_ground 2000, α 0.5.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from workbench.vehicle import kernel

CONTROL_CODES = {"constant": kernel.CONSTANT, "skyhook-onoff": kernel.SKYHOOK_ONOFF,
                 "skyhook": kernel.SKYHOOK, "groundhook-onoff": kernel.GROUNDHOOK_ONOFF,
                 "groundhook": kernel.GROUNDHOOK, "hybrid": kernel.HYBRID}
CONTROL_SPEC_HELP = ("constant:0.4 | skyhook[:gain=4000] | skyhook-onoff | groundhook[:gain=2000] | "
                     "groundhook-onoff | hybrid[:sky=4000,ground=2000,alpha=0.5]")


@dataclass(frozen=True)
class Control:
    """A semi-active law and its gains; `current` is used by `constant` only."""

    law: str = "constant"
    current: float = 0.4
    c_sky_Ns_m: float = 4000.0
    c_ground_Ns_m: float = 2000.0
    hybrid_alpha: float = 0.5

    def __post_init__(self):
        if self.law not in CONTROL_CODES:
            raise ValueError(f"unknown control law {self.law!r}; use {CONTROL_SPEC_HELP}")
        for name in ("current", "c_sky_Ns_m", "c_ground_Ns_m", "hybrid_alpha"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"control {name} must be a finite number, got "
                                 f"{getattr(self, name)!r}")
        if not 0.0 <= self.hybrid_alpha <= 1.0:
            raise ValueError("hybrid alpha must lie in [0, 1]")
        if self.c_sky_Ns_m < 0 or self.c_ground_Ns_m < 0:
            raise ValueError("control gains must be non-negative")

    @property
    def code(self) -> int:
        return CONTROL_CODES[self.law]

    def vector(self, i_min: float, i_max: float) -> np.ndarray:
        return np.array([self.current, i_min, i_max, self.c_sky_Ns_m, self.c_ground_Ns_m,
                         self.hybrid_alpha], dtype=np.float64)

    def describe(self) -> str:
        if self.law == "constant":
            return f"constant {self.current:g}"
        if self.law in ("skyhook", "hybrid"):
            extra = f" c_sky {self.c_sky_Ns_m:g} N·s/m"
            if self.law == "hybrid":
                extra += f", c_ground {self.c_ground_Ns_m:g} N·s/m, α {self.hybrid_alpha:g}"
            return self.law + extra
        if self.law == "groundhook":
            return f"groundhook c_ground {self.c_ground_Ns_m:g} N·s/m"
        return self.law


def parse_control(spec: str) -> Control:
    """`constant:0.4`, `skyhook`, `skyhook:gain=3000`, `hybrid:sky=4000,ground=2000,alpha=0.3`."""
    law, _, rest = spec.strip().partition(":")
    law = law.strip().lower()
    if law not in CONTROL_CODES:
        raise ValueError(f"unknown control law {law!r}; use {CONTROL_SPEC_HELP}")
    kw: dict = {"law": law}
    items = [p.strip() for p in rest.split(",") if p.strip()]
    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip().lower()
        try:
            if not eq:
                if law != "constant":
                    raise ValueError(f"control option {item!r} in {spec!r} is not key=value")
                kw["current"] = float(key)
                continue
            number = float(value)
        except ValueError as exc:
            if "key=value" in str(exc):
                raise
            raise ValueError(f"control option {item!r} in {spec!r} is not a number") from None
        if key in ("current", "i") and law == "constant":
            kw["current"] = number
        elif key == "gain":
            kw["c_ground_Ns_m" if law.startswith("groundhook") else "c_sky_Ns_m"] = number
        elif key in ("sky", "c_sky"):
            kw["c_sky_Ns_m"] = number
        elif key in ("ground", "c_ground"):
            kw["c_ground_Ns_m"] = number
        elif key == "alpha":
            kw["hybrid_alpha"] = number
        else:
            raise ValueError(f"unknown option {key!r} for control {law!r}; use {CONTROL_SPEC_HELP}")
    return Control(**kw)


#: Command ranges of the presets (command unit of each): the sim-rig coil is driven 0–1 A;
#: Spencer 1997 characterised its prototype 0–2.25 V. Table 2 is constant in current.
PRESET_RANGES = {"sim-rig": (0.0, 1.0), "spencer1997": (0.0, 2.25), "paper-table2": (0.0, 1.0)}


@dataclass(frozen=True)
class MRDamper:
    """A Spencer damper for the vehicle: parameter table in the command, lag and range, and the
    fitted effects it runs (`effects`: the kernel's vector, None for none; see `effect_vector`)."""

    levels: np.ndarray
    rows: np.ndarray
    extrapolate: bool
    eta_1_s: float = float("inf")
    i_min: float = 0.0
    i_max: float = 1.0
    unit: str = "A"
    name: str = "MR"
    notes: tuple[str, ...] = field(default=())
    effects: np.ndarray | None = None
    effect_names: tuple[str, ...] = ()

    def __post_init__(self):
        if not self.i_max >= self.i_min:
            raise ValueError("damper range needs i_max ≥ i_min")

    @classmethod
    def from_spencer(cls, params, *, name: str = "MR", i_range=None, notes=()) -> MRDamper:
        """From `fits.spencer.parameters.SpencerParams` (linear law) or `CurrentTable` (per-level)."""
        from fits.spencer.parameters import CurrentTable, SpencerParams

        if isinstance(params, SpencerParams):
            table = params.table()
            eta, unit = params.eta, params.command_unit
        elif isinstance(params, CurrentTable):
            table, eta, unit = params, float("inf"), "A"
        else:
            raise TypeError(f"cannot build an MR damper from {type(params).__name__}")
        if i_range is None:
            lv = table.levels
            i_range = (float(lv[0]), float(lv[-1])) if len(lv) > 1 and not table.extrapolate \
                else (0.0, 1.0)
        return cls(np.ascontiguousarray(table.levels, dtype=np.float64),
                   np.ascontiguousarray(table.rows, dtype=np.float64), bool(table.extrapolate),
                   float(eta), float(i_range[0]), float(i_range[1]), unit, name, tuple(notes))

    def with_range(self, i_min: float, i_max: float) -> MRDamper:
        return replace(self, i_min=float(i_min), i_max=float(i_max))

    def describe(self) -> str:
        lag = "no lag" if not np.isfinite(self.eta_1_s) else f"η {self.eta_1_s:g} 1/s"
        runs = f"; runs {', '.join(self.effect_names)}" if self.effect_names else ""
        return f"{self.name} ({self.i_min:g}–{self.i_max:g} {self.unit}, {lag}{runs})"


def damper_from_preset(name: str) -> MRDamper:
    from fits.spencer.parameters import preset

    return MRDamper.from_spencer(preset(name), name=name, i_range=PRESET_RANGES.get(name))


def damper_from_fit(path) -> MRDamper:
    """A fitted damper JSON (`fits.estimation.fitfile.load_damper`).

    The command range is the span of fitted current levels (0–1 A when none are listed). The
    field lag is the fit's η; the fitted effects run in the vehicle's kernel with the fitting
    library's laws (`effect_vector`), except those `why_left_out` explains. `notes` says which
    run, which are neutral (zero magnitude) and which are left out, and why.
    """
    try:
        from fits.estimation.fitfile import load_damper, read_dict
    except ImportError:
        raise ValueError("fitted damper files need fits.estimation.fitfile.load_damper, which this "
                         "installation does not have yet; use a preset "
                         f"({', '.join(PRESET_RANGES)})") from None
    spencer, effects = load_damper(path)
    data = read_dict(path)
    currents = sorted(float(lv["current_A"]) for lv in data.get("levels") or []
                      if lv.get("current_A") is not None)
    i_range = (currents[0], currents[-1]) if len(currents) > 1 else (0.0, 1.0)
    damper = MRDamper.from_spencer(spencer, name=str(path), i_range=i_range)
    eta = damper.eta_1_s
    if not np.isfinite(eta) and data.get("eta_1_s"):
        eta = float(data["eta_1_s"])
    vector, runs, neutral = effect_vector(effects)
    notes = []
    if runs:
        notes.append(f"the vehicle runs the fitted {', '.join(runs)} with the fitting "
                     "library's laws")
    notes += [f"{name} is fitted at zero magnitude: the damper without it" for name in neutral]
    notes += [f"{name} is left out of the vehicle: {why_left_out(name)}"
              for name in sorted(effects) if name not in runs and name not in neutral]
    return replace(damper, eta_1_s=float(eta), notes=tuple(notes), effects=vector,
                   effect_names=runs)


def damper_from_spec(spec: str):
    """The damper `workbench simulate --damper SPEC` and the Simulator tab run: None for
    "passive", a preset by name, a damper table (.csv) or a fit file (.json). ValueError
    with one sentence for anything else, or for a file it cannot use."""
    from pathlib import Path

    from fits.spencer.parameters import PRESETS
    spec = spec.strip()
    if spec == "passive":
        return None
    if spec in PRESETS:
        return damper_from_preset(spec)
    if spec.lower().endswith(".csv"):
        from workbench.vehicle.table_damper import load_table_damper
        return load_table_damper(spec)
    if spec.lower().endswith(".json") or Path(spec).exists():
        if not Path(spec).is_file():
            raise ValueError(f"fit file {spec} not found")
        try:
            return damper_from_fit(spec)
        except (KeyError, OSError) as exc:
            raise ValueError(f"{spec}: {exc}") from None
    raise ValueError(f"{spec!r} is not 'passive', a .json fit file, a .csv damper table or a "
                     f"preset ({', '.join(PRESETS)})")


#: the effects the vehicle runs (kernel.simulate_mr_effects), by name
RUN_EFFECTS = ("current_lag", "fluid_inertia", "coulomb_friction", "gas_spring",
               "asymmetric_damping", "valve_asymmetry", "thermal_fade", "free_play",
               "series_compliance")


def effect_vector(effects: Mapping[str, Mapping[str, float]]
                  ) -> tuple[np.ndarray | None, tuple[str, ...], tuple[str, ...]]:
    """(kernel vector or None, effects it runs, effects neutral at zero magnitude) from
    `load_damper`'s effects dict; parameters a fit leaves out take the catalogue's defaults.
    None when no effect changes the damper: the vehicle then runs the plain kernel."""
    from fits.model.effects import GasSpring, ValveAsymmetry, get_effect

    k = kernel
    vec = np.zeros(k.N_EFFECT_PARAMS)
    runs, neutral = [], []
    for name in sorted(effects):
        if name not in RUN_EFFECTS:
            continue
        eff = get_effect(name)
        p = eff.resolve(effects[name])
        if eff.is_neutral(p):
            neutral.append(name)
            continue
        runs.append(name)
        if name == "current_lag":
            vec[k.LAG_TAU_S], vec[k.LAG_SECOND_TAU_S] = p["tau_s"], p["second_tau_s"]
            vec[k.LAG_THIRD_TAU_S] = p["third_tau_s"]
        elif name == "fluid_inertia":
            vec[k.INERTIA_KG] = p["mass_kg"]
        elif name == "coulomb_friction":
            vec[k.FRICTION_N], vec[k.BREAKAWAY_N] = p["force_N"], p["breakaway_N"]
            vec[k.STRIBECK_M_S], vec[k.FRICTION_SMOOTHING_M_S] = (p["stribeck_m_s"],
                                                                  p["smoothing_m_s"])
        elif name == "gas_spring":
            vec[k.GAS_STIFFNESS_N_M], vec[k.GAS_LENGTH_M] = p["stiffness_N_m"], p["gas_length_m"]
            vec[k.GAS_INDEX] = GasSpring.POLYTROPIC_INDEX
        elif name == "asymmetric_damping":
            vec[k.OUTPUT_ASYMMETRY] = p["asymmetry"]
        elif name == "valve_asymmetry":
            vec[k.VALVE_VISCOUS], vec[k.VALVE_YIELD] = (p["viscous_asymmetry"],
                                                        p["yield_asymmetry"])
            vec[k.VALVE_SMOOTHING_M_S] = ValveAsymmetry.FLOW_SMOOTHING_M_S
        elif name == "thermal_fade":
            vec[k.FADE_PER_J] = p["fade_per_kJ"] / 1000.0
            vec[k.YIELD_FADE_PER_J] = p["yield_fade_per_kJ"] / 1000.0
            vec[k.COOLING_TIME_S] = p["cooling_time_s"]
        elif name == "free_play":
            # the library's rule: a contact stiffer than FreePlay.RIGID_M_N is rigid
            play = eff.scaling(p)
            vec[k.PLAY_HALF_GAP_M] = play.play_half_gap_m
            vec[k.PLAY_COMPLIANCE_M_N] = play.play_compliance_m_N
        elif name == "series_compliance":
            vec[k.SERIES_COMPLIANCE_M_N] = p["compliance_m_N"]
    return (vec if runs else None), tuple(runs), tuple(neutral)


#: why the vehicle leaves a fitted effect out
_NOT_THE_DAMPER = {
    "channel_skew": "it is a timing error of the test rig's recording chain, not a property "
                    "of the damper",
}


def why_left_out(effect: str) -> str:
    return _NOT_THE_DAMPER.get(effect, "the vehicle's kernel has no law for this effect of the "
                               "catalogue, so the ride is that of the damper without it")

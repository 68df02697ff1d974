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
    """A Spencer damper for the vehicle: parameter table in the command, lag and range."""

    levels: np.ndarray
    rows: np.ndarray
    extrapolate: bool
    eta_1_s: float = float("inf")
    i_min: float = 0.0
    i_max: float = 1.0
    unit: str = "A"
    name: str = "MR"
    notes: tuple[str, ...] = field(default=())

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
        return f"{self.name} ({self.i_min:g}–{self.i_max:g} {self.unit}, {lag})"


def damper_from_preset(name: str) -> MRDamper:
    from fits.spencer.parameters import preset

    return MRDamper.from_spencer(preset(name), name=name, i_range=PRESET_RANGES.get(name))


def damper_from_fit(path) -> MRDamper:
    """A fitted damper JSON (`fits.estimation.fitfile.load_damper`).

    The command range is the span of fitted current levels (0–1 A when none are listed). The
    field lag is the fit's η; a fitted `current_lag` effect (time constant τ) is folded in as one
    first-order lag with time constant 1/η + τ (the two lags in series, to first order). Other
    fitted effects (friction, inertia, …) are not modelled in the vehicle: `notes` names each
    and says why.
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
    tau = float((effects.get("current_lag") or {}).get("tau_s") or 0.0)
    if tau > 0.0:
        eta = 1.0 / ((1.0 / eta if np.isfinite(eta) else 0.0) + tau)
    notes = tuple(f"{name} is left out of the vehicle: {why_left_out(name)}"
                  for name in sorted(effects) if name != "current_lag")
    return replace(damper, eta_1_s=float(eta), notes=notes)


#: why the vehicle leaves a fitted effect out (the rest: its compiled damper has no such term)
_NOT_THE_DAMPER = {
    "channel_skew": "it is a timing error of the test rig's recording chain, not a property "
                    "of the damper",
}


def why_left_out(effect: str) -> str:
    return _NOT_THE_DAMPER.get(effect, "the vehicle's compiled damper (Spencer with its field "
                               "lag) has no term for it yet, so the ride is that of the damper "
                               "without it")

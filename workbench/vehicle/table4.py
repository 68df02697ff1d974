"""The paper's Table 4 (peak accelerations, passive vs semi-active) beside the simulator's.

Conditions: Table 3 vehicle (k1 = 10000 N/m as printed), passive suspension ks = 30000 N/m,
cs = 750 N·s/m; the MR case replaces cs with the paper's Table 2 Spencer damper at 0.4 A
(constant: Table 2 has no current law). The paper gives no bump shape, height or speed; the
ASSUMED bump is a half-sine 0.1 m high and 1 m long crossed at 10 m/s (`BUMP`). Nothing is
tuned to match the paper. Extra rows show the other presets at 0.4 command and k1 = 310000.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fits.spencer.parameters import SpencerLevel, SpencerParams
from workbench.vehicle.control import Control, MRDamper, damper_from_preset
from workbench.vehicle.model import BODIES, BODY_LABELS, VehicleParams, boileau_rakheja, paper
from workbench.vehicle.roads import HalfSineBump
from workbench.vehicle.simulator import simulate

#: Table 4 of the paper: body → (passive, semi-active) peak acceleration, m/s².
PAPER_TABLE4 = {"head": (8.82, 4.5), "upper_torso": (8.82, 4.5), "lower_torso": (8.225, 5.6668),
                "pelvis": (8.008, 7.195)}
BUMP = HalfSineBump(height_m=0.1, length_m=1.0, speed_m_s=10.0)
CURRENT_A = 0.4


@dataclass
class Table4:
    bump: str
    vehicle: str
    passive: dict                   # body → peak m/s²
    mr: dict                        # body → peak m/s² (Table 2 damper at 0.4 A)
    mr_force_peak_N: float
    passive_force_peak_N: float
    extra: dict = field(default_factory=dict)   # label → {body: peak}

    def reduction_pct(self, body: str) -> float:
        return 100.0 * (1.0 - self.mr[body] / self.passive[body])

    @property
    def reproduces(self) -> bool:
        """True if every body's simulated reduction is within 10 points of the paper's."""
        return all(abs(self.reduction_pct(b) - _paper_red(b)) <= 10.0 for b in PAPER_TABLE4)

    def verdict(self) -> str:
        head = self.reduction_pct("head")
        if self.reproduces:
            return (f"Table 2 reproduces Table 4 within 10 points of reduction (head "
                    f"{head:+.0f} % vs the paper's {_paper_red('head'):.0f} %).")
        worst = max(PAPER_TABLE4, key=lambda b: abs(self.reduction_pct(b) - _paper_red(b)))
        ratio = self.mr["head"] / PAPER_TABLE4["head"][1]
        return (f"Table 2 does NOT reproduce Table 4: with the Table 2 damper the head peak is "
                f"{self.mr['head']:.2f} m/s² ({ratio:.1f}× the paper's {PAPER_TABLE4['head'][1]}), "
                f"a reduction of {head:+.0f} % against passive where the paper reports "
                f"{_paper_red('head'):.0f} %; worst body {BODY_LABELS[worst]} "
                f"({self.reduction_pct(worst):+.0f} % vs {_paper_red(worst):.0f} %). The damper "
                f"reaches {self.mr_force_peak_N / 1e3:.1f} kN (passive {self.passive_force_peak_N:.0f} N): "
                f"at face value Table 2 nearly locks the suspension.")

    def markdown(self) -> str:
        lines = [f"Bump (assumed; the paper gives none): {self.bump}. Vehicle: {self.vehicle}.",
                 "",
                 "| peak acceleration m/s² | paper passive | sim passive | paper semi-active | "
                 "sim MR (Table 2, 0.4 A) | paper reduction % | sim reduction % |",
                 "|---|---|---|---|---|---|---|"]
        for b, (pp, pm) in PAPER_TABLE4.items():
            lines.append(f"| {BODY_LABELS[b]} | {pp:g} | {self.passive[b]:.2f} | {pm:g} | "
                         f"{self.mr[b]:.2f} | {_paper_red(b):.1f} | {self.reduction_pct(b):.1f} |")
        if self.extra:
            lines += ["", "Other dampers on the same bump (peak m/s²):", "",
                      "| case | " + " | ".join(BODY_LABELS[b] for b in PAPER_TABLE4) + " |",
                      "|---|" + "---|" * len(PAPER_TABLE4)]
            for label, peaks in self.extra.items():
                lines.append(f"| {label} | " + " | ".join(f"{peaks[b]:.2f}" for b in PAPER_TABLE4)
                             + " |")
        lines += ["", self.verdict()]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"bump": self.bump, "vehicle": self.vehicle, "paper": PAPER_TABLE4,
                "passive": self.passive, "mr": self.mr,
                "reduction_pct": {b: self.reduction_pct(b) for b in PAPER_TABLE4},
                "reproduces": self.reproduces, "verdict": self.verdict(), "extra": self.extra,
                "mr_force_peak_N": self.mr_force_peak_N}


def table2_read_as_si() -> MRDamper:
    """Table 2's printed numbers taken as SI units instead of per-cm ones (100× weaker forces,
    β and γ 10⁴× smaller): one reading of its doubtful units, shown for judgement only."""
    level = SpencerLevel(alpha=866.65, c0=1965.10, c1=20626.5, k0=2807.8, k1=6.7530, x0=0.0,
                         beta=119842.0, gamma=5226.0, A=29.37, n=2.0)
    return MRDamper.from_spencer(SpencerParams.constant(level), name="Table 2 read as SI",
                                 i_range=(0.0, 1.0))


def _paper_red(body: str) -> float:
    p, m = PAPER_TABLE4[body]
    return 100.0 * (1.0 - m / p)


def _peaks(result) -> dict:
    return {b: float(np.max(np.abs(result.accel_m_s2[:, i]))) for i, b in enumerate(BODIES)}


def compare(vehicle: VehicleParams | None = None, bump=BUMP, *, extra: bool = True) -> Table4:
    """Run the paper's comparison (and, with `extra`, other presets and k1) on `bump`."""
    vehicle = vehicle or paper()
    passive = simulate(vehicle, bump)
    t2 = damper_from_preset("paper-table2")
    mr = simulate(vehicle, bump, t2, Control("constant", current=CURRENT_A))
    rows = {}
    if extra:
        for name in ("sim-rig", "spencer1997"):
            r = simulate(vehicle, bump, damper_from_preset(name), Control("constant", CURRENT_A))
            rows[f"{name} at {CURRENT_A:g} {damper_from_preset(name).unit}"] = _peaks(r)
        si = table2_read_as_si()
        rows["Table 2 numbers read as SI (N/m, N·s/m, m⁻²)"] = _peaks(
            simulate(vehicle, bump, si, Control("constant", CURRENT_A)))
        br = boileau_rakheja()
        rows["passive, k1 = 310000"] = _peaks(simulate(br, bump))
        rows["Table 2 at 0.4 A, k1 = 310000"] = _peaks(
            simulate(br, bump, t2, Control("constant", CURRENT_A)))
    return Table4(bump=bump.describe(), vehicle=f"Table 3, k1 = {vehicle.k1_N_m:g} N/m",
                  passive=_peaks(passive), mr=_peaks(mr),
                  mr_force_peak_N=float(np.max(np.abs(mr.damper_force_N))),
                  passive_force_peak_N=float(np.max(np.abs(passive.damper_force_N))), extra=rows)

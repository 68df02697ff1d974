"""Spencer (modified Bouc-Wen) MR damper model: parameters, presets and simulation.

Model (SI units throughout; see docs/ARCHITECTURE.md and REFERENCE §2):

    F  = c1·ẏ + k1·(x − x0)
    ẏ  = [α·z + c0·ẋ + k0·(x − y)] / (c0 + c1)
    ż  = −γ·|ẋ − ẏ|·z·|z|^(n−1) − β·(ẋ − ẏ)·|z|^n + A·(ẋ − ẏ)

α, c0 and c1 (and in per-level tables any parameter) depend on the *field* u, which follows the
coil command v through a first-order lag u̇ = −η·(u − v).

Units: x, y, z, x0 in m; α, k0, k1 in N/m; c0, c1 in N·s/m; β, γ in m^-n; A dimensionless;
η in 1/s. Current-slope parameters (`alpha_b`, `c0b`, `c1b`) are per unit of command (A or V,
see `SpencerParams.command_unit`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from fits.spencer import kernel as _kernel

#: Order of the columns of a parameter table handed to the kernel.
LEVEL_PARAM_NAMES: tuple[str, ...] = _kernel.LEVEL_PARAM_NAMES

LEVEL_PARAM_UNITS: dict[str, str] = {
    "alpha": "N/m", "c0": "N·s/m", "c1": "N·s/m", "k0": "N/m", "k1": "N/m", "x0": "m",
    "beta": "m^-n", "gamma": "m^-n", "A": "1", "n": "1",
}

CM_PER_M = 100.0


@dataclass(frozen=True)
class SpencerLevel:
    """Spencer parameters at one constant field level (SI)."""

    alpha: float
    c0: float
    c1: float
    k0: float
    k1: float
    x0: float
    beta: float
    gamma: float
    A: float
    n: float = 2.0

    def at(self, u: float) -> SpencerLevel:
        """The same at every field level (as `CurrentTable.at` and `SpencerParams.at`)."""
        return self

    def as_row(self) -> np.ndarray:
        return np.array([getattr(self, name) for name in LEVEL_PARAM_NAMES], dtype=np.float64)

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_cm_units(cls, *, alpha_N_cm, c0_Ns_cm, c1_Ns_cm, k0_N_cm, k1_N_cm, x0_cm,
                      beta_cm_n, gamma_cm_n, A, n=2.0) -> SpencerLevel:
        """Build from the cm-based units the papers print (N/cm, N·s/cm, cm, cm^-n)."""
        return cls(**_from_cm(alpha=alpha_N_cm, c0=c0_Ns_cm, c1=c1_Ns_cm, k0=k0_N_cm,
                              k1=k1_N_cm, x0=x0_cm, beta=beta_cm_n, gamma=gamma_cm_n, A=A, n=n))

    def to_cm_units(self) -> dict[str, float]:
        """The inverse of `from_cm_units`, keyed as its arguments."""
        p = self.to_dict()
        n = p["n"]
        return {
            "alpha_N_cm": p["alpha"] / CM_PER_M, "c0_Ns_cm": p["c0"] / CM_PER_M,
            "c1_Ns_cm": p["c1"] / CM_PER_M, "k0_N_cm": p["k0"] / CM_PER_M,
            "k1_N_cm": p["k1"] / CM_PER_M, "x0_cm": p["x0"] * CM_PER_M,
            "beta_cm_n": p["beta"] / CM_PER_M**n, "gamma_cm_n": p["gamma"] / CM_PER_M**n,
            "A": p["A"], "n": n,
        }


def _from_cm(*, alpha, c0, c1, k0, k1, x0, beta, gamma, A, n) -> dict[str, float]:
    # Forces per cm → per m multiply by 100; lengths in cm → m divide by 100;
    # β, γ multiply |z|^n with z in length, so cm^-n → m^-n multiplies by 100^n.
    return dict(alpha=alpha * CM_PER_M, c0=c0 * CM_PER_M, c1=c1 * CM_PER_M, k0=k0 * CM_PER_M,
                k1=k1 * CM_PER_M, x0=x0 / CM_PER_M, beta=beta * CM_PER_M**n,
                gamma=gamma * CM_PER_M**n, A=A, n=n)


@dataclass(frozen=True)
class CurrentTable:
    """Parameters as functions of the field level u.

    Rows are parameter sets at increasing field levels; between rows the kernel interpolates
    linearly. `extrapolate=True` continues the end segments linearly (Spencer's linear law is a
    two-row table); otherwise the end rows hold (what per-level fits should do).
    """

    levels: np.ndarray           # shape (K,), increasing
    rows: np.ndarray             # shape (K, len(LEVEL_PARAM_NAMES))
    extrapolate: bool = False

    def __post_init__(self):
        levels = np.asarray(self.levels, dtype=np.float64).reshape(-1)
        rows = np.asarray(self.rows, dtype=np.float64).reshape(len(levels), len(LEVEL_PARAM_NAMES))
        if len(levels) > 1 and np.any(np.diff(levels) <= 0):
            raise ValueError("current table levels must be strictly increasing")
        object.__setattr__(self, "levels", levels)
        object.__setattr__(self, "rows", rows)

    @classmethod
    def from_levels(cls, levels: Mapping[float, SpencerLevel],
                    extrapolate: bool = False) -> CurrentTable:
        keys = sorted(levels)
        return cls(np.array(keys, dtype=float), np.vstack([levels[k].as_row() for k in keys]),
                   extrapolate)

    def at(self, u: float) -> SpencerLevel:
        row = np.empty(len(LEVEL_PARAM_NAMES))
        _kernel.interpolate_into(float(u), self.levels, self.rows, self.extrapolate, row)
        return SpencerLevel(*row)


@dataclass(frozen=True)
class SpencerParams:
    """Current-dependent Spencer model (Spencer et al. 1997), SI units.

    α = alpha_a + alpha_b·u, c0 = c0a + c0b·u, c1 = c1a + c1b·u, with u the field level that lags
    the command by u̇ = −η·(u − v). `eta = inf` means no lag.
    """

    alpha_a: float
    alpha_b: float
    c0a: float
    c0b: float
    c1a: float
    c1b: float
    k0: float
    k1: float
    x0: float
    beta: float
    gamma: float
    A: float
    n: float = 2.0
    eta: float = float("inf")
    command_unit: str = "A"
    source: str = ""

    def at(self, u: float) -> SpencerLevel:
        return SpencerLevel(alpha=self.alpha_a + self.alpha_b * u, c0=self.c0a + self.c0b * u,
                            c1=self.c1a + self.c1b * u, k0=self.k0, k1=self.k1, x0=self.x0,
                            beta=self.beta, gamma=self.gamma, A=self.A, n=self.n)

    def table(self) -> CurrentTable:
        return CurrentTable.from_levels({0.0: self.at(0.0), 1.0: self.at(1.0)}, extrapolate=True)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def constant(cls, level: SpencerLevel, **kw) -> SpencerParams:
        """A current-independent model from one level's parameters."""
        return cls(alpha_a=level.alpha, alpha_b=0.0, c0a=level.c0, c0b=0.0, c1a=level.c1, c1b=0.0,
                   k0=level.k0, k1=level.k1, x0=level.x0, beta=level.beta, gamma=level.gamma,
                   A=level.A, n=level.n, **kw)


def paper_table2() -> SpencerParams:
    """Source paper, Table 2 ("at 0.4 A"), converted from its printed cm units.

    Doubtful: taken at face value these give forces of order 10 kN at 1 Hz ± 10 mm, far above a
    car damper's. x0 is not given (0 used). Constant in current; no lag.
    """
    level = SpencerLevel.from_cm_units(alpha_N_cm=866.65, beta_cm_n=119842.0, gamma_cm_n=5226.0,
                                       n=2.0, A=29.37, k1_N_cm=6.7530, k0_N_cm=2807.8,
                                       c1_Ns_cm=20626.5, c0_Ns_cm=1965.10, x0_cm=0.0)
    return SpencerParams.constant(level, command_unit="A",
                                  source="source paper Table 2 at 0.4 A (units doubtful)")


def spencer_1997() -> SpencerParams:
    """Spencer et al. 1997 prototype damper; the command u is in volts."""
    lo = _from_cm(alpha=140.0, c0=21.0, c1=283.0, k0=46.9, k1=5.00, x0=14.3,
                  beta=363.0, gamma=363.0, A=301.0, n=2.0)
    return SpencerParams(alpha_a=lo["alpha"], alpha_b=695.0 * CM_PER_M, c0a=lo["c0"],
                         c0b=3.50 * CM_PER_M, c1a=lo["c1"], c1b=2.95 * CM_PER_M, k0=lo["k0"],
                         k1=lo["k1"], x0=lo["x0"], beta=lo["beta"], gamma=lo["gamma"], A=lo["A"],
                         n=2.0, eta=190.0, command_unit="V",
                         source="Spencer et al. 1997, J. Eng. Mech. 123:230")


def sim_rig_damper() -> SpencerParams:
    """The simulated rig's damper: Spencer 1997's prototype driven in amperes (1 A ≈ 2 V)
    through a coil whose field lags by η = 100 1/s. Used for demos and tests, never fitted to."""
    s = spencer_1997()
    return replace(s, alpha_b=2.0 * s.alpha_b, c0b=2.0 * s.c0b, c1b=2.0 * s.c1b, eta=100.0,
                   command_unit="A", source="workbench simulated rig (Spencer 1997, 1 A ≈ 2 V)")


PRESETS = {"paper-table2": paper_table2, "spencer1997": spencer_1997, "sim-rig": sim_rig_damper}


def preset(name: str) -> SpencerParams:
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown damper preset {name!r}; choose from {', '.join(PRESETS)}") from None


@dataclass
class SpencerResult:
    force_N: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    field: np.ndarray            # lagged field level u at each sample

    @property
    def final_state(self) -> tuple[float, float, float]:
        return float(self.y_m[-1]), float(self.z_m[-1]), float(self.field[-1])


def field_from_command(time_s: np.ndarray, command: np.ndarray, eta: float,
                       u0: float | None = None) -> np.ndarray:
    """Exact first-order-hold response of u̇ = −η(u − v) sampled at `time_s`."""
    command = np.asarray(command, dtype=np.float64)
    if not np.isfinite(eta):
        return command.copy()
    return _kernel.first_order_lag(np.asarray(time_s, dtype=np.float64), command, float(eta),
                                   command[0] if u0 is None else float(u0))


def lag_continuing(time_s: np.ndarray, signal: np.ndarray, rate: float,
                   before: tuple[float, float, float] | None = None) -> np.ndarray:
    """u̇ = −rate·(u − signal) at `time_s`, from u = signal[0], or continuing a previous chunk
    whose last sample `before` = (t, signal, u) is prepended: the same steps as one record.
    An infinite rate is no lag: a copy of `signal`."""
    if not np.isfinite(rate):
        return signal.copy()
    if before is None:
        return _kernel.first_order_lag(time_s, signal, rate, float(signal[0]))
    t0, s0, u0 = before
    return _kernel.first_order_lag(np.concatenate(([t0], time_s)),
                                   np.concatenate(([s0], signal)), rate, float(u0))[1:]


# Settings for plain simulation of smooth, oversampled strokes (not for fitting): steps may span
# many samples and the tolerance is looser, yet on a 2.5 Hz ± 15 mm stroke at 2 kHz the force
# stays within 2e-4 of peak of Radau at rtol 1e-9 (tests/test_spencer.py).
SIMULATION_MODE = {"rtol": 1e-4, "max_step_samples": 64.0}


def simulate(time_s: Sequence[float], displacement_m: Sequence[float],
             velocity_m_s: Sequence[float], current: float | Sequence[float],
             params: SpencerParams | SpencerLevel | CurrentTable, *, eta: float | None = None,
             state0: tuple[float, float] | str = "rest", field0: float | None = None,
             rtol: float = 1e-6, max_step_samples: float = 1.0) -> SpencerResult:
    """Simulate the damper force over a record of any length.

    `current` is the coil command per sample (or a constant). `state0` is (y0, z0) in metres or
    "rest" (y0 = x(0), z0 = 0: the damper was at rest before the record). The lag η comes from
    `params` (SpencerParams) unless given; tables and single levels have no lag by default.

    `max_step_samples` = 1 (default) ends every integration step on a sample, so the force is a
    smooth function of the parameters (what fitting needs). Simulation of smooth, oversampled
    strokes may let steps span many samples for speed: `**SIMULATION_MODE`.
    """
    t = np.ascontiguousarray(time_s, dtype=np.float64)
    x = np.ascontiguousarray(displacement_m, dtype=np.float64)
    v = np.ascontiguousarray(velocity_m_s, dtype=np.float64)
    if not (t.shape == x.shape == v.shape) or t.ndim != 1 or len(t) < 2:
        raise ValueError("time, displacement and velocity must be 1-D arrays of equal length ≥ 2")
    if not np.all(t[1:] > t[:-1]):
        raise ValueError("time must be strictly increasing")
    cmd = np.ascontiguousarray(np.broadcast_to(np.asarray(current, dtype=np.float64), t.shape))
    table, lag = as_table(params)
    u = field_from_command(t, cmd, lag if eta is None else eta, field0)
    if isinstance(state0, str):
        if state0 != "rest":
            raise ValueError(f"unknown initial state {state0!r}")
        y0, z0 = float(x[0]), 0.0
    else:
        y0, z0 = (float(s) for s in state0)
    force, y, z = _kernel.simulate_table(t, x, v, u, table.levels, table.rows,
                                         bool(table.extrapolate), y0, z0, float(rtol),
                                         float(max_step_samples))
    return SpencerResult(force, y, z, u)


def as_table(spencer: SpencerParams | SpencerLevel | CurrentTable) -> tuple[CurrentTable, float]:
    """Any Spencer object as the kernel's table, with its field lag η (inf: none)."""
    if isinstance(spencer, SpencerParams):
        return spencer.table(), float(spencer.eta)
    if isinstance(spencer, SpencerLevel):
        return CurrentTable.from_levels({0.0: spencer}), math.inf
    if isinstance(spencer, CurrentTable):
        return spencer, math.inf
    raise TypeError(f"spencer must be SpencerParams, SpencerLevel or CurrentTable, "
                    f"not {type(spencer).__name__}")


def steady_z(level: SpencerLevel) -> float:
    """|z| reached under steady sliding in one direction: (A / (β + γ))^(1/n)."""
    return float((level.A / max(level.beta + level.gamma, 1e-300)) ** (1.0 / level.n))

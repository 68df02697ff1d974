"""7-DoF seated human on a quarter car: parameters and linear equations of motion.

Chain, top to bottom (REFERENCE §3; the paper's eqs. 3–10 are garbled):

    head m1 –(k1,c1)– upper torso m2 –(k2,c2)– lower torso m3 –(k3,c3)– pelvis m4
    –(k4,c4)– seat m5 –(k5,c5)– sprung ms –(ks, cs | ks + f_MR)– unsprung mu –(kt,ct)– road q

Link j joins mass j (above) and mass j+1 (below); its force F_j = k_j·(x_j − x_{j+1}) +
c_j·(ẋ_j − ẋ_{j+1}) pulls mass j down and mass j+1 up. Each mass therefore gets the force of
the link above it minus the link below it. Displacements are measured from static equilibrium
(gravity and the static preloads cancel), upwards positive, in metres.

State vector (14): positions [x1, x2, x3, x4, x5, xs, xu] then the same velocities.
Inputs (3): road displacement q, road velocity q̇, and an extra suspension-link force f (N,
positive in tension like F_j) which the MR damper supplies.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np
from scipy import signal

#: Bodies in chain order, as used for results and metrics.
BODIES: tuple[str, ...] = ("head", "upper_torso", "lower_torso", "pelvis", "seat", "sprung",
                           "unsprung")
BODY_LABELS: dict[str, str] = {"head": "head", "upper_torso": "upper torso",
                               "lower_torso": "lower torso", "pelvis": "pelvis", "seat": "seat",
                               "sprung": "sprung mass", "unsprung": "unsprung mass"}
N_BODIES = len(BODIES)
N_STATES = 2 * N_BODIES
SPRUNG, UNSPRUNG = 5, 6
SEAT, HEAD = 4, 0
GRAVITY_M_S2 = 9.80665

K1_PAPER_N_M = 10000.0
K1_BOILEAU_RAKHEJA_N_M = 310000.0


@dataclass(frozen=True)
class VehicleParams:
    """Masses (kg), stiffnesses (N/m) and damping coefficients (N·s/m); defaults are Table 3."""

    m1_kg: float = 5.31          # head and neck
    m2_kg: float = 28.49         # chest and upper torso
    m3_kg: float = 8.62          # lower torso
    m4_kg: float = 12.78         # pelvis and thighs
    m5_kg: float = 15.0          # seat
    ms_kg: float = 450.0         # sprung mass (quarter of the i20, rear)
    mu_kg: float = 45.0          # unsprung mass
    k1_N_m: float = K1_PAPER_N_M
    c1_Ns_m: float = 400.0
    k2_N_m: float = 18300.0
    c2_Ns_m: float = 4750.0
    k3_N_m: float = 162800.0
    c3_Ns_m: float = 4585.0
    k4_N_m: float = 90000.0
    c4_Ns_m: float = 2064.0
    k5_N_m: float = 66666.7
    c5_Ns_m: float = 10000.0
    ks_N_m: float = 30000.0
    cs_Ns_m: float = 750.0
    kt_N_m: float = 200000.0
    ct_Ns_m: float = 125.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0 or (f.name.startswith("m") and value <= 0):
                raise ValueError(f"vehicle parameter {f.name} must be finite and "
                                 f"{'positive' if f.name.startswith('m') else 'non-negative'}, "
                                 f"got {value!r}")

    # -- views ---------------------------------------------------------------------------------
    @property
    def masses_kg(self) -> np.ndarray:
        return np.array([self.m1_kg, self.m2_kg, self.m3_kg, self.m4_kg, self.m5_kg,
                         self.ms_kg, self.mu_kg])

    @property
    def link_stiffness_N_m(self) -> np.ndarray:
        """Stiffness of the links below head … below sprung mass (6), then the tyre."""
        return np.array([self.k1_N_m, self.k2_N_m, self.k3_N_m, self.k4_N_m, self.k5_N_m,
                         self.ks_N_m, self.kt_N_m])

    @property
    def link_damping_Ns_m(self) -> np.ndarray:
        return np.array([self.c1_Ns_m, self.c2_Ns_m, self.c3_Ns_m, self.c4_Ns_m, self.c5_Ns_m,
                         self.cs_Ns_m, self.ct_Ns_m])

    @property
    def static_tyre_load_N(self) -> float:
        return float(self.masses_kg.sum() * GRAVITY_M_S2)

    def with_(self, **changes) -> VehicleParams:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def paper() -> VehicleParams:
    """Table 3 as printed (k1 = 10000 N/m, possibly a typo; see REFERENCE §3)."""
    return VehicleParams()


def boileau_rakheja() -> VehicleParams:
    """Table 3 with Boileau & Rakheja's head-neck stiffness k1 = 310000 N/m."""
    return VehicleParams(k1_N_m=K1_BOILEAU_RAKHEJA_N_M)


VEHICLE_PRESETS = {"paper": paper, "boileau-rakheja": boileau_rakheja}


def vehicle_preset(name: str) -> VehicleParams:
    try:
        return VEHICLE_PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown vehicle preset {name!r}; choose from "
                         f"{', '.join(VEHICLE_PRESETS)}") from None


# -- linear equations -------------------------------------------------------------------------
def mass_stiffness_damping(params: VehicleParams, *, suspension_damping: bool = True):
    """Mass, stiffness and damping matrices (7×7) of the chain, the road held fixed.

    With `suspension_damping=False` the cs term is left out (the MR damper replaces it).
    """
    m = params.masses_kg
    k = params.link_stiffness_N_m
    c = params.link_damping_Ns_m.copy()
    if not suspension_damping:
        c[SPRUNG] = 0.0
    K = np.zeros((N_BODIES, N_BODIES))
    C = np.zeros((N_BODIES, N_BODIES))
    # Links 0..5 join masses j and j+1; link 6 (tyre) joins the unsprung mass to the road.
    for j in range(N_BODIES - 1):
        for mat, val in ((K, k[j]), (C, c[j])):
            mat[j, j] += val
            mat[j + 1, j + 1] += val
            mat[j, j + 1] -= val
            mat[j + 1, j] -= val
    K[UNSPRUNG, UNSPRUNG] += k[UNSPRUNG]
    C[UNSPRUNG, UNSPRUNG] += c[UNSPRUNG]
    return np.diag(m), K, C


def state_space(params: VehicleParams, *, suspension_damping: bool = True):
    """(A, B) of ẋ = A·x + B·[q, q̇, f] for the 14 states (see the module docstring)."""
    M, K, C = mass_stiffness_damping(params, suspension_damping=suspension_damping)
    minv = 1.0 / np.diag(M)
    A = np.zeros((N_STATES, N_STATES))
    A[:N_BODIES, N_BODIES:] = np.eye(N_BODIES)
    A[N_BODIES:, :N_BODIES] = -minv[:, None] * K
    A[N_BODIES:, N_BODIES:] = -minv[:, None] * C
    B = np.zeros((N_STATES, 3))
    B[N_BODIES + UNSPRUNG, 0] = params.kt_N_m / params.mu_kg
    B[N_BODIES + UNSPRUNG, 1] = params.ct_Ns_m / params.mu_kg
    # Extra suspension force f (tension positive) pulls the sprung mass down, the unsprung up.
    B[N_BODIES + SPRUNG, 2] = -1.0 / params.ms_kg
    B[N_BODIES + UNSPRUNG, 2] = 1.0 / params.mu_kg
    return A, B


def natural_frequencies_Hz(params: VehicleParams) -> np.ndarray:
    """Undamped natural frequencies of the whole chain on a fixed road, ascending."""
    M, K, _ = mass_stiffness_damping(params)
    w2 = np.linalg.eigvals(np.linalg.solve(M, K)).real
    return np.sort(np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi))


# -- seat-to-head transmissibility -------------------------------------------------------------
def human_on_seat_state_space(params: VehicleParams):
    """The 4-mass human driven by a prescribed seat motion x5 (input [x5, ẋ5]); output x1.

    This is the usual definition of seat-to-head transmissibility (rigid seat pan shaken).
    """
    m = params.masses_kg[:4]
    k = params.link_stiffness_N_m[:4]
    c = params.link_damping_Ns_m[:4]
    K = np.zeros((4, 4))
    C = np.zeros((4, 4))
    for j in range(3):
        for mat, val in ((K, k[j]), (C, c[j])):
            mat[j, j] += val
            mat[j + 1, j + 1] += val
            mat[j, j + 1] -= val
            mat[j + 1, j] -= val
    K[3, 3] += k[3]
    C[3, 3] += c[3]
    A = np.zeros((8, 8))
    A[:4, 4:] = np.eye(4)
    A[4:, :4] = -K / m[:, None]
    A[4:, 4:] = -C / m[:, None]
    B = np.zeros((8, 2))
    B[7, 0] = k[3] / m[3]
    B[7, 1] = c[3] / m[3]
    Cout = np.zeros((1, 8))
    Cout[0, 0] = 1.0
    return A, B, Cout


def seat_to_head_tf(params: VehicleParams) -> signal.TransferFunction:
    """Seat-to-head transfer function X1(s)/X5(s) of the human on a rigid, shaken seat."""
    A, B, Cout = human_on_seat_state_space(params)
    D = np.zeros((1, 1))
    num0, den = signal.ss2tf(A, B[:, :1], Cout, D)
    num1, _ = signal.ss2tf(A, B[:, 1:], Cout, D)
    # The seat velocity input is s·X5, so H(s) = H0(s) + s·H1(s) over the common denominator.
    num = np.polyadd(num0[0], np.polymul([1.0, 0.0], num1[0]))
    return signal.TransferFunction(np.trim_zeros(num, "f"), den)


def seat_to_head_transmissibility(params: VehicleParams, freq_Hz: np.ndarray) -> np.ndarray:
    """Complex head/seat motion ratio (displacement = acceleration ratio) at `freq_Hz`."""
    tf = seat_to_head_tf(params)
    f = np.asarray(freq_Hz, dtype=float)
    _, h = signal.freqs(tf.num, tf.den, worN=2 * np.pi * f.reshape(-1))
    return h.reshape(f.shape)


def vehicle_seat_to_head(params: VehicleParams, freq_Hz: np.ndarray) -> np.ndarray:
    """Head/seat acceleration ratio inside the whole vehicle excited by the road (passive)."""
    A, B = state_space(params)
    f = np.asarray(freq_Hz, dtype=float)
    out = np.empty(f.shape, dtype=complex)
    eye = np.eye(N_STATES)
    for i, fi in enumerate(f.flat):
        s = 2j * np.pi * fi
        x = np.linalg.solve(s * eye - A, B @ np.array([1.0, s, 0.0]))
        out.flat[i] = x[HEAD] / x[SEAT]
    return out


def transmissibility_peak(params: VehicleParams, f_lo: float = 0.5, f_hi: float = 40.0,
                          n: int = 4000) -> tuple[float, float]:
    """(resonance frequency Hz, peak |T|) of the seat-to-head transmissibility."""
    f = np.geomspace(f_lo, f_hi, n)
    mag = np.abs(seat_to_head_transmissibility(params, f))
    i = int(np.argmax(mag))
    return float(f[i]), float(mag[i])

"""Road inputs: discrete events (bumps, potholes), sine sweeps and ISO 8608 random roads.

Every road gives the vertical profile under the tyre as functions of time, q(t) in m and
q̇(t) in m/s, both vectorised (`road.sample(t) -> (q, qd)`), plus a suggested simulation length
(`road.duration_s`). Events start after a lead-in `start_s` of flat road so the record shows the
approach; after the event the vehicle needs a few seconds to settle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: ISO 8608 class means Gd(n0) in m³ at n0 = 0.1 cycles/m (REFERENCE §5).
ISO8608_GD0_M3 = {c: 16e-6 * 4**i for i, c in enumerate("ABCDEFGH")}
ISO8608_N0 = 0.1
SETTLE_S = 3.0
#: Sanity limits of road inputs: a vehicle on a road, not numbers that only overflow.
MAX_HEIGHT_M = 1.0           # bump height, pothole depth, sweep amplitude
MAX_SPEED_M_S = 100.0
MAX_DURATION_S = 3600.0
MAX_ROAD_LENGTH_M = 1e5
MAX_FREQUENCY_HZ = 1000.0


@dataclass(frozen=True)
class _Bump:
    """A bump of height h and length L crossed at speed V; subclasses give its shape."""

    height_m: float = 0.1
    length_m: float = 1.0
    speed_m_s: float = 10.0
    start_s: float = 0.5
    shape_name = ""

    def __post_init__(self):
        _positive(self, "length_m", "speed_m_s")
        _within(self, "height_m", -MAX_HEIGHT_M, MAX_HEIGHT_M)
        _within(self, "speed_m_s", 0.0, MAX_SPEED_M_S)
        _within(self, "start_s", 0.0, MAX_DURATION_S)
        _within(self, "length_m", 0.0, MAX_ROAD_LENGTH_M)

    @property
    def passage_s(self) -> float:
        return self.length_m / self.speed_m_s

    @property
    def duration_s(self) -> float:
        return self.start_s + self.passage_s + SETTLE_S

    def _shape(self, phase):
        """(q/h, d(q/h)/d(phase)) for phase = s/L in [0, 1]."""
        raise NotImplementedError

    def sample(self, t):
        s = (np.asarray(t, dtype=float) - self.start_s) * self.speed_m_s
        inside = (s >= 0) & (s <= self.length_m)
        shape, slope = self._shape(s / self.length_m)
        q = np.where(inside, self.height_m * shape, 0.0)
        qd = np.where(inside, self.height_m * slope * self.speed_m_s / self.length_m, 0.0)
        return q, qd

    def describe(self) -> str:
        return (f"{self.shape_name} bump {self.height_m:g} m high, {self.length_m:g} m long "
                f"at {self.speed_m_s:g} m/s")


@dataclass(frozen=True)
class HalfSineBump(_Bump):
    """q = h·sin(π·s/L) over the bump's length L, crossed at speed V."""

    shape_name = "half-sine"

    def _shape(self, phase):
        return np.sin(np.pi * phase), np.pi * np.cos(np.pi * phase)


@dataclass(frozen=True)
class HaversineBump(_Bump):
    """q = h/2·(1 − cos(2π·s/L)): a bump with zero slope at both ends."""

    shape_name = "haversine"

    def _shape(self, phase):
        arg = 2 * np.pi * phase
        return 0.5 * (1 - np.cos(arg)), np.pi * np.sin(arg)


@dataclass(frozen=True)
class Pothole:
    """A flat-bottomed dip of depth d and length L with cosine edges of length `edge_m`.

    The edges stand in for the tyre's enveloping of a sharp rim (a true step is not a road a
    point-contact tyre can follow).
    """

    depth_m: float = 0.05
    length_m: float = 0.5
    speed_m_s: float = 10.0
    edge_m: float = 0.05
    start_s: float = 0.5

    def __post_init__(self):
        _positive(self, "length_m", "speed_m_s", "edge_m")
        _within(self, "depth_m", 0.0, MAX_HEIGHT_M)
        _within(self, "speed_m_s", 0.0, MAX_SPEED_M_S)
        _within(self, "start_s", 0.0, MAX_DURATION_S)
        _within(self, "length_m", 0.0, MAX_ROAD_LENGTH_M)
        if 2 * self.edge_m > self.length_m:
            raise ValueError("pothole edges (2·edge) must fit in its length")

    @property
    def duration_s(self) -> float:
        return self.start_s + self.length_m / self.speed_m_s + SETTLE_S

    def sample(self, t):
        t = np.asarray(t, dtype=float)
        s = (t - self.start_s) * self.speed_m_s
        e, L, d, V = self.edge_m, self.length_m, self.depth_m, self.speed_m_s
        q = np.zeros_like(s)
        qd = np.zeros_like(s)
        down = (s >= 0) & (s < e)
        flat = (s >= e) & (s <= L - e)
        up = (s > L - e) & (s <= L)
        a = np.pi * s / e
        q[down] = -0.5 * d * (1 - np.cos(a[down]))
        qd[down] = -0.5 * d * np.pi * V / e * np.sin(a[down])
        q[flat] = -d
        b = np.pi * (s - (L - e)) / e
        q[up] = -0.5 * d * (1 + np.cos(b[up]))
        qd[up] = 0.5 * d * np.pi * V / e * np.sin(b[up])
        return q, qd

    def describe(self) -> str:
        return f"pothole {self.depth_m:g} m deep, {self.length_m:g} m long at {self.speed_m_s:g} m/s"


@dataclass(frozen=True)
class SineSweep:
    """q = a·sin(φ(t)) with the frequency rising from f0 to f1 over `sweep_s` (linear or log)."""

    amplitude_m: float = 0.01
    f0_Hz: float = 0.5
    f1_Hz: float = 20.0
    sweep_s: float = 20.0
    log: bool = False

    def __post_init__(self):
        _positive(self, "f0_Hz", "f1_Hz", "sweep_s")
        _within(self, "amplitude_m", -MAX_HEIGHT_M, MAX_HEIGHT_M)
        _within(self, "f0_Hz", 0.0, MAX_FREQUENCY_HZ)
        _within(self, "f1_Hz", 0.0, MAX_FREQUENCY_HZ)
        _within(self, "sweep_s", 0.0, MAX_DURATION_S)

    @property
    def duration_s(self) -> float:
        return self.sweep_s

    def frequency_Hz(self, t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.sweep_s)
        if self.log:
            return self.f0_Hz * (self.f1_Hz / self.f0_Hz) ** (t / self.sweep_s)
        return self.f0_Hz + (self.f1_Hz - self.f0_Hz) * t / self.sweep_s

    def _phase(self, t):
        t = np.asarray(t, dtype=float)
        T, f0, f1 = self.sweep_s, self.f0_Hz, self.f1_Hz
        if self.log and f1 != f0:
            r = math.log(f1 / f0)
            return 2 * np.pi * f0 * T / r * ((f1 / f0) ** (t / T) - 1.0)
        return 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / T * t**2)

    def sample(self, t):
        t = np.asarray(t, dtype=float)
        ph = self._phase(t)
        inside = (t >= 0) & (t <= self.sweep_s)
        q = np.where(inside, self.amplitude_m * np.sin(ph), 0.0)
        qd = np.where(inside, self.amplitude_m * 2 * np.pi * self.frequency_Hz(t) * np.cos(ph),
                      0.0)
        return q, qd

    def describe(self) -> str:
        kind = "log" if self.log else "linear"
        return (f"{kind} sine sweep ±{self.amplitude_m:g} m, {self.f0_Hz:g}→{self.f1_Hz:g} Hz "
                f"over {self.sweep_s:g} s")


@dataclass(frozen=True)
class ISO8608Road:
    """Random road of an ISO 8608 class driven at constant speed, seeded.

    Sum of sinusoids at spatial frequencies nᵢ = i·Δn (Δn = 1/length) within [n_min, n_max],
    amplitude √(2·Gd(nᵢ)·Δn), uniform random phase; Gd(n) = Gd(n0)·(n/n0)^−2 with the class
    mean Gd(n0) (or `gd0_m3` to override). The profile is evaluated once on a fine spatial grid
    by inverse FFT (the exact sum at the grid points), so the
    road does not depend on the simulator's time step. It repeats after `length_m`.
    Between grid points (≥ 80 per shortest wavelength) q and dq/ds are interpolated linearly:
    error < 0.1 % of the shortest-wavelength components, which carry the least amplitude.
    """

    road_class: str = "C"
    speed_m_s: float = 20.0
    seed: int = 1
    length_m: float = 0.0          # 0: speed × duration
    duration_s_: float = 10.0
    n_min: float = 0.011
    n_max: float = 2.83
    gd0_m3: float | None = None
    # Not an init field, so dataclasses.replace() gives the copy a fresh cache.
    _cache: dict = field(init=False, compare=False, repr=False, hash=False)

    def __post_init__(self):
        object.__setattr__(self, "_cache", {})
        if self.road_class.upper() not in ISO8608_GD0_M3:
            raise ValueError(f"ISO 8608 class must be one of A–H, got {self.road_class!r}")
        _positive(self, "speed_m_s", "duration_s_", "n_max")
        _within(self, "speed_m_s", 0.0, MAX_SPEED_M_S)
        _within(self, "duration_s_", 0.0, MAX_DURATION_S)
        _within(self, "length_m", 0.0, MAX_ROAD_LENGTH_M)
        _within(self, "n_max", 0.0, 100.0)
        if not 0 < self.n_min < self.n_max:
            raise ValueError("ISO 8608 band needs 0 < n_min < n_max")
        if self.gd0_m3 is not None:
            _positive(self, "gd0_m3")
            _within(self, "gd0_m3", 0.0, 1.0)
        if self.road_length_m > MAX_ROAD_LENGTH_M:
            raise ValueError(f"ISO 8608 road of {self.road_length_m:g} m (speed × duration) is "
                             f"longer than {MAX_ROAD_LENGTH_M:g} m; give a shorter length=")

    @property
    def gd_n0_m3(self) -> float:
        return self.gd0_m3 if self.gd0_m3 is not None else ISO8608_GD0_M3[self.road_class.upper()]

    @property
    def duration_s(self) -> float:
        return self.duration_s_

    @property
    def road_length_m(self) -> float:
        return self.length_m if self.length_m > 0 else self.speed_m_s * self.duration_s_

    def gd(self, n):
        """Class displacement PSD Gd(n), m³ (m² per cycle/m)."""
        return self.gd_n0_m3 * (np.asarray(n, dtype=float) / ISO8608_N0) ** -2.0

    def components(self):
        """(nᵢ cycles/m, amplitude m, phase rad) of the sinusoids."""
        L = self.road_length_m
        dn = 1.0 / L
        i = np.arange(max(1, math.ceil(self.n_min / dn)), math.floor(self.n_max / dn) + 1)
        n = i * dn
        amp = np.sqrt(2.0 * self.gd(n) * dn)
        phase = np.random.default_rng(self.seed).uniform(0, 2 * np.pi, n.size)
        return n, amp, phase

    def profile(self):
        """(s grid m, q m, dq/ds) on the fine periodic grid (cached)."""
        if "grid" not in self._cache:
            L = self.road_length_m
            n, amp, phase = self.components()
            ds_target = min(0.01, 1.0 / (80.0 * self.n_max))
            m = int(2 ** math.ceil(math.log2(L / ds_target)))
            idx = np.rint(n * L).astype(int)
            spec = np.zeros(m // 2 + 1, dtype=complex)
            # sin(2πns + φ) = Im(e^{i(2πns+φ)}); irfft sums Re(X_k e^{2πiks/L})·2/m.
            spec[idx] = amp * np.exp(1j * (phase - np.pi / 2)) * (m / 2)
            q = np.fft.irfft(spec, m)
            k = np.arange(spec.size)
            dq = np.fft.irfft(spec * (2j * np.pi * k / L), m)
            s = np.arange(m) * (L / m)
            self._cache["grid"] = (s, q, dq)
        return self._cache["grid"]

    def _periodic_grid(self):
        if "ext" not in self._cache:
            s_grid, q, dq = self.profile()
            self._cache["ext"] = (np.append(s_grid, self.road_length_m), np.append(q, q[0]),
                                  np.append(dq, dq[0]))
        return self._cache["ext"]

    def sample(self, t):
        xp, q, dq = self._periodic_grid()
        s = np.mod(np.asarray(t, dtype=float) * self.speed_m_s, self.road_length_m)
        # Periodic linear interpolation on the fine grid.
        return np.interp(s, xp, q), np.interp(s, xp, dq) * self.speed_m_s

    def describe(self) -> str:
        return (f"ISO 8608 class {self.road_class.upper()} road at {self.speed_m_s:g} m/s, "
                f"seed {self.seed}, {self.road_length_m:g} m")


def _positive(obj, *names):
    for name in names:
        value = getattr(obj, name)
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be positive, got {value!r}")


def _within(obj, name: str, lo: float, hi: float) -> None:
    value = getattr(obj, name)
    if not np.isfinite(value):
        raise ValueError(f"{type(obj).__name__}.{name} must be a finite number, got {value!r}")
    if not lo <= value <= hi:
        raise ValueError(f"{type(obj).__name__}.{name} = {value:g} is outside {lo:g} … {hi:g}")


# -- textual specs ---------------------------------------------------------------------------
_KINDS = {
    "bump": (HalfSineBump, {"height": "height_m", "length": "length_m", "speed": "speed_m_s",
                            "start": "start_s"}),
    "haversine": (HaversineBump, {"height": "height_m", "length": "length_m",
                                  "speed": "speed_m_s", "start": "start_s"}),
    "pothole": (Pothole, {"depth": "depth_m", "length": "length_m", "speed": "speed_m_s",
                          "edge": "edge_m", "start": "start_s"}),
    "sweep": (SineSweep, {"amp": "amplitude_m", "amplitude": "amplitude_m", "f0": "f0_Hz",
                          "f1": "f1_Hz", "duration": "sweep_s", "log": "log"}),
    "iso8608": (ISO8608Road, {"class": "road_class", "speed": "speed_m_s", "seed": "seed",
                              "length": "length_m", "duration": "duration_s_",
                              "nmin": "n_min", "nmax": "n_max", "gd0": "gd0_m3"}),
}

ROAD_SPEC_HELP = ("bump:height=0.1,length=1,speed=10 | haversine:... | "
                  "pothole:depth=0.05,length=0.5,speed=10 | sweep:amp=0.01,f0=0.5,f1=20,duration=20"
                  " | iso8608:C,speed=20[,seed=1,length=...,duration=10]")


def parse_road(spec: str):
    """Build a road from a spec like `bump:height=0.1,length=1,speed=10` (raises ValueError)."""
    kind, _, rest = spec.strip().partition(":")
    kind = kind.strip().lower()
    if kind not in _KINDS:
        raise ValueError(f"unknown road kind {kind!r} in {spec!r}; use {ROAD_SPEC_HELP}")
    cls, names = _KINDS[kind]
    kwargs: dict = {}
    for i, item in enumerate(p for p in rest.split(",") if p.strip()):
        key, eq, value = item.partition("=")
        key = key.strip().lower()
        if not eq:
            if kind == "iso8608" and i == 0:
                kwargs["road_class"] = key.upper()
                continue
            raise ValueError(f"road option {item!r} in {spec!r} is not key=value")
        if key not in names:
            raise ValueError(f"unknown option {key!r} for road {kind!r}; "
                             f"known: {', '.join(names)}")
        attr = names[key]
        value = value.strip()
        try:
            if attr == "road_class":
                kwargs[attr] = value.upper()
            elif attr == "seed":
                kwargs[attr] = int(value)
            elif attr == "log":
                kwargs[attr] = value.lower() in ("1", "true", "yes", "on")
            else:
                kwargs[attr] = float(value)
        except ValueError:
            raise ValueError(f"road option {key}={value!r} in {spec!r} is not a number") from None
        if isinstance(kwargs[attr], float) and not math.isfinite(kwargs[attr]):
            raise ValueError(f"road option {key}={value!r} in {spec!r} is not a finite number")
    return cls(**kwargs)

"""PNG plots of vehicle runs (matplotlib's Agg canvas; no GUI toolkit, no pyplot state).

Figures are built as `matplotlib.figure.Figure` objects and rendered by the Agg canvas, so
importing this module never changes the process-wide matplotlib backend (the GUI may run in
the same process).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from workbench.vehicle.model import BODIES, BODY_LABELS


def _figure(**kw) -> Figure:
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def acceleration_panels(results, path, bodies=BODIES, title: str = "") -> Path:
    """One panel per body, each run overlaid (passive vs MR, as the paper's Figs. 10–13)."""
    path = Path(path)
    fig = _figure(figsize=(9, 1.9 * len(bodies) + 0.6))
    axes = fig.subplots(len(bodies), 1, sharex=True)
    axes = np.atleast_1d(axes)
    for ax, body in zip(axes, bodies):
        for r in results:
            ax.plot(r.time_s, r.accel(body), lw=0.9, label=r.label)
        ax.set_ylabel(f"{BODY_LABELS[body]}\nm/s²", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time s")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def head_displacement(results, path, title: str = "") -> Path:
    """Head displacement and the road (the paper's Fig. 14)."""
    path = Path(path)
    fig = _figure(figsize=(9, 3.2))
    ax = fig.subplots()
    ax.plot(results[0].time_s, results[0].road_m * 1e3, "k:", lw=0.9, label="road")
    for r in results:
        ax.plot(r.time_s, r.displacement("head") * 1e3, lw=0.9, label=f"head, {r.label}")
    ax.set_xlabel("time s")
    ax.set_ylabel("mm")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)


def transmissibility(curves: dict, path, f_lo: float = 0.5, f_hi: float = 40.0) -> Path:
    """Seat-to-head |T(f)| for each labelled `VehicleParams` in `curves`."""
    from workbench.vehicle.model import seat_to_head_transmissibility, transmissibility_peak

    path = Path(path)
    f = np.geomspace(f_lo, f_hi, 800)
    fig = _figure(figsize=(7, 4))
    ax = fig.subplots()
    for label, params in curves.items():
        fr, pk = transmissibility_peak(params, f_lo, f_hi)
        ax.semilogx(f, np.abs(seat_to_head_transmissibility(params, f)),
                    label=f"{label}: peak {pk:.2f} at {fr:.2f} Hz")
    ax.set_xlabel("frequency Hz")
    ax.set_ylabel("|head / seat|")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("seat-to-head transmissibility (rigid seat pan)", fontsize=10)
    return _save(fig, path)

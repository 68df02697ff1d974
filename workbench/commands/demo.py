"""`workbench demo --out DIR`: the headless pipeline on the simulated rig, end to end."""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from workbench.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the headless demo pipeline and write its plots")
    p.add_argument("--out", type=Path, default=Path("demo-output"), help="output folder")
    p.add_argument("--preset", default="sim-rig", help="damper preset (sim-rig, spencer1997, paper-table2)")
    p.set_defaults(func=run)


def spencer_loops(preset_name: str, currents, freq_Hz=2.5, amp_m=0.015, fs_Hz=2000.0, cycles=4):
    """Force over the last cycle of a sine stroke at each current (the damper starts at rest)."""
    from fits import spencer

    params = spencer.preset(preset_name)
    t = np.arange(0.0, cycles / freq_Hz, 1.0 / fs_Hz)
    w = 2 * np.pi * freq_Hz
    x, v = amp_m * np.sin(w * t), amp_m * w * np.cos(w * t)
    last = t >= (cycles - 1) / freq_Hz
    loops = {}
    for u in currents:
        force = spencer.simulate(t, x, v, u, params, field0=u).force_N
        loops[u] = (t[last] - t[last][0], x[last], v[last], force[last])
    return params, loops


def run(args: argparse.Namespace) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create output folder {args.out}: {exc.strerror}") from None
    try:
        from fits import spencer
        currents = [0.0, 0.5, 1.0] if spencer.preset(args.preset).command_unit == "A" else [0.0, 1.0, 2.25]
        params, loops = spencer_loops(args.preset, currents)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    unit = params.command_unit
    panels = [("force_time", "time [s]", 0, 1.0), ("force_displacement", "displacement [mm]", 1, 1e3),
              ("force_velocity", "velocity [mm/s]", 2, 1e3)]
    for name, xlabel, col, scale in panels:
        fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
        for u, loop in loops.items():
            ax.plot(loop[col] * scale, loop[3] / 1e3, label=f"{u:g} {unit}")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("force [kN]")
        ax.set_title(f"Spencer model ({args.preset}), 2.5 Hz ± 15 mm")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out / f"{name}.png")
        plt.close(fig)
        print(args.out / f"{name}.png")
    return 0

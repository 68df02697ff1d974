"""Load every compiled kernel and heavy module once per process, before a window is shown.

Loading numba's cached machine code holds Python's GIL for a few hundred milliseconds; done
in a worker thread while the window is up, that freezes the window just as much. So the GUI
calls this before it shows anything (the CLI never needs it).
"""
from __future__ import annotations

import gc
import importlib

import numpy as np

HEAVY_MODULES = ("scipy.stats", "fits.report.comparison", "fits.estimation.fit", "fits.diagnosis.ranking",
                 "fits.diagnosis.sparse_hint", "fits.report.diagnosis", "workbench.vehicle")
_done = False


def warm_up() -> None:
    global _done
    if _done:
        return
    for name in HEAVY_MODULES:
        importlib.import_module(name)
    from drivers.simbackend import SimBackend
    from fits.model.damper import DamperModel
    from fits.model.effects import EFFECTS
    from fits.spencer.parameters import sim_rig_damper

    for rig_effects in (None, {"coulomb_friction": {"force_N": 1.0}}):   # the read path too
        rig = SimBackend(1000.0, effects=rig_effects)
        rig.configure()
        rig.set_current(0.5)
        rig.set_motion(2.0, 0.005, 0.05)
        rig.start()
        rig.read(100)
        rig.safe_state()
    t = np.arange(0.0, 0.05, 1e-3)
    x, v = 0.01 * np.sin(6.0 * t), 0.06 * np.cos(6.0 * t)
    current = np.where(t < 0.025, 0.0, 0.5)
    all_effects = {name: {p.name: p.default for p in effect.params}
                   for name, effect in EFFECTS.items()}
    for effects in ({}, all_effects):
        DamperModel(sim_rig_damper(), effects).simulate(t, x, v, current)
    from workbench.vehicle.control import damper_from_preset, parse_control
    from workbench.vehicle.model import VehicleParams
    from workbench.vehicle.roads import HalfSineBump
    from workbench.vehicle.simulator import simulate

    bump = HalfSineBump(start_s=0.0)
    simulate(VehicleParams(), bump, duration_s=0.05)
    simulate(VehicleParams(), bump, damper=damper_from_preset("sim-rig"),
             control=parse_control("skyhook"), duration_s=0.05)
    # Everything loaded so far lives as long as the process: keep it out of the cyclic
    # collector, whose full passes over it would otherwise pause every thread.
    gc.collect()
    gc.freeze()
    _done = True

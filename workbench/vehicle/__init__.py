"""Ride-comfort simulator: a 7-DoF seated human on a quarter car with a passive or MR damper.

Physics only (numpy/scipy/numba); never imports Qt. Modules, one job each:
`model` (parameters, equations, transmissibility), `kernel` (compiled stepping), `simulator`
(runs), `roads`, `control` (semi-active laws, MR damper), `comfort` (ISO 2631-1), `table4`
(the paper's comparison), `sweep` (parallel batches), `plots` (matplotlib Agg).
"""
from workbench.vehicle.control import Control, MRDamper, damper_from_fit, damper_from_preset, parse_control
from workbench.vehicle.model import BODIES, VehicleParams, boileau_rakheja, paper, vehicle_preset
from workbench.vehicle.roads import parse_road
from workbench.vehicle.simulator import SimResult, simulate

__all__ = ["BODIES", "Control", "MRDamper", "SimResult", "VehicleParams", "boileau_rakheja",
           "damper_from_fit", "damper_from_preset", "paper", "parse_control", "parse_road",
           "simulate", "vehicle_preset"]

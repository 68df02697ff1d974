"""Ride-comfort simulator: a 7-DoF seated human on a quarter car with a passive or MR damper.

Physics only (numpy/scipy/numba); never imports Qt. Modules, one job each:
`model` (parameters, equations, transmissibility), `kernel` (compiled stepping), `simulator`
(runs), `roads`, `control` (semi-active laws, MR damper), `comfort` (ISO 2631-1), `table4`
(the paper's comparison), `sweep` (parallel batches), `plots` (matplotlib Agg),
`reference` (a plain solve_ivp model for cross-checks), `table_damper` and `table_kernel`
(a measured force–velocity table as the damper).

    from workbench.vehicle import *
    r = simulate(paper(), parse_road("iso8608:C,speed=20"), damper_from_preset("sim-rig"),
                 parse_control("skyhook"))
    ride_metrics(r).bodies["head"].a_w_m_s2
"""
from workbench.vehicle.comfort import BodyMetrics, RideMetrics, body_metrics, ride_metrics
from workbench.vehicle.control import Control, MRDamper, damper_from_fit, damper_from_preset, parse_control
from workbench.vehicle.model import BODIES, VehicleParams, boileau_rakheja, paper, vehicle_preset
from workbench.vehicle.roads import parse_road
from workbench.vehicle.simulator import SimResult, simulate
from workbench.vehicle.sweep import Case, run_cases, sweep_cases
from workbench.vehicle.table_damper import TableDamper, load_table_damper

__all__ = ["BODIES", "BodyMetrics", "Case", "Control", "MRDamper", "RideMetrics", "SimResult",
           "VehicleParams", "body_metrics", "boileau_rakheja", "damper_from_fit",
           "damper_from_preset", "paper", "parse_control", "parse_road", "ride_metrics",
           "run_cases", "simulate", "sweep_cases", "vehicle_preset", "TableDamper",
           "load_table_damper"]

"""Damper-lab characterisation of a session: what a damper dynamometer's software reports.

Modules, one job each: `settings` (the evaluation rule and conventions), `data` (a session's
steps), `cycles` (cycle cutting and the ±5 %-of-stroke windows), `curves` (peak force against
peak velocity, per current, rebound and compression apart), `loops` (energy per cycle,
equivalent damping), `quality` (empty stroke, fluctuation δ), `gas` (quasi-static gas force,
subtraction), `friction` (low-speed friction), `mr` (dynamic range, step response, hysteresis),
`thermal` (results against temperature), `spec` (a damper spec: pass/fail), `report` (HTML and
PDF with matplotlib figures), `export` (F–v tables: CSV, the damper-table format the vehicle
simulator reads, and Adams-style property files), `run` (all of it in one pass).

    from fits.characterise import characterise
    r = characterise("runs/s1", spec="front.toml")
    r.to_dict(); r.summary_row()

Physics and analysis only: no Qt, no workbench imports.
"""
from fits.characterise.result import CharacterisationResult
from fits.characterise.run import characterise, characterise_path
from fits.characterise.settings import Settings, SettingsError

__all__ = ["CharacterisationResult", "Settings", "SettingsError", "characterise",
           "characterise_path"]

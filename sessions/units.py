"""Unit-suffixed column names (`force_kN`, `velocity_mm_s`) → quantity and factor to SI."""
from __future__ import annotations

from dataclasses import dataclass

from sessions import schema

#: quantity → (SI column of the schema, {unit suffix: factor to SI})
QUANTITIES: dict[str, tuple[str, dict[str, float]]] = {
    "time": (schema.TIME, {"s": 1.0, "ms": 1e-3, "us": 1e-6}),
    "displacement": (schema.DISPLACEMENT, {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6,
                                           "in": 0.0254}),
    "velocity": (schema.VELOCITY, {"m_s": 1.0, "mm_s": 1e-3, "cm_s": 1e-2, "in_s": 0.0254}),
    "force": (schema.FORCE, {"N": 1.0, "kN": 1e3, "lbf": 4.4482216152605}),
    "current": (schema.CURRENT, {"A": 1.0, "mA": 1e-3}),
    "command": (schema.COMMAND, {"A": 1.0, "mA": 1e-3}),
    "acceleration": (schema.ACCELERATION, {"m_s2": 1.0, "mm_s2": 1e-3, "g": 9.80665}),
}

#: Short aliases people put in headers (`disp_mm`, `vel_m_s`, `t_s`).
ALIASES = {"t": "time", "disp": "displacement", "x": "displacement", "vel": "velocity",
           "v": "velocity", "f": "force", "i": "current", "acc": "acceleration"}


class UnknownUnitError(ValueError):
    pass


@dataclass(frozen=True)
class ColumnUnit:
    name: str            # as written in the file
    quantity: str        # "force"
    unit: str            # "kN"
    column: str          # schema column "force_N"
    factor: float        # multiply to get SI


def parse_column(name: str) -> ColumnUnit | None:
    """Interpret one header. None for a quantity the workbench does not know (ignored);
    UnknownUnitError for a known quantity with an unknown or missing unit."""
    clean = name.strip().strip('"').strip("'")
    head, _, unit = clean.partition("_")
    quantity = ALIASES.get(head.lower(), head.lower())
    if quantity not in QUANTITIES:
        return None
    column, units = QUANTITIES[quantity]
    if not unit:
        raise UnknownUnitError(f"column {clean!r} has no unit suffix (write e.g. "
                               f"{quantity}_{next(iter(units))})")
    for suffix, factor in units.items():
        if unit == suffix or unit.lower() == suffix.lower():
            return ColumnUnit(clean, quantity, suffix, column, factor)
    raise UnknownUnitError(f"column {clean!r} has unknown unit {unit!r} for {quantity} "
                           f"(known: {', '.join(units)})")

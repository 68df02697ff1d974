"""Test conditions from file names such as `10mm1Hz0x5A.txt` (x or p as the decimal point)."""
from __future__ import annotations

import re
from pathlib import Path

_NUMBER = r"(\d+(?:[xXpP.]\d+)?)"
_TOKEN_LOOSE = re.compile(_NUMBER + r"(mm|Hz|mA|A)")


def _number(text: str) -> float:
    return float(re.sub(r"[xXpP]", ".", text))


def conditions_from_name(path: str | Path) -> dict[str, float]:
    """{'amplitude_m', 'frequency_Hz', 'current_A'} for whichever the stem names.

    `10mm1Hz0x5A` → 0.010 m, 1 Hz, 0.5 A; `25mm0x25Hz0x5A` → 0.025 m, 0.25 Hz, 0.5 A.
    """
    stem = Path(path).stem
    found: dict[str, float] = {}
    # Tokens sit back to back ("1Hz0x5A"), so scan left to right with the loose pattern.
    for m in _TOKEN_LOOSE.finditer(stem):
        value, unit = _number(m.group(1)), m.group(2)
        if unit == "mm":
            found.setdefault("amplitude_m", value * 1e-3)
        elif unit == "Hz":
            found.setdefault("frequency_Hz", value)
        elif unit == "A":
            found.setdefault("current_A", value)
        elif unit == "mA":
            found.setdefault("current_A", value * 1e-3)
    return found

"""One row of text per segment (current, stroke, transients, each with where it came from),
shared by `workbench sessions show` and the Sessions tab so that both say the same thing."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: column heading → key of `segment_row`
SEGMENT_COLUMNS = (("#", "segment"), ("current", "current"), ("frequency", "frequency"),
                   ("amplitude", "amplitude"), ("time", "time"), ("transients", "transients"),
                   ("file", "file"))


def _source(seg: Mapping[str, Any], key: str) -> str:
    src = seg.get(key)
    return f" ({src})" if src else ""


def segment_row(seg: Mapping[str, Any]) -> dict[str, str]:
    """Texts of one segment; figures that the session does not know read "?"."""
    current = seg.get("current_A")
    freq = seg.get("frequency_Hz")
    amp = seg.get("amplitude_m")
    kind = seg.get("excitation")
    if kind == "random":
        freq_text = "random"
    else:
        freq_text = "?" if freq is None else f"{freq:.4g} Hz{_source(seg, 'frequency_source')}"
    flagged = [f"{tr.get('kind', '?')} {tr['start_s']:.2f}–{tr['stop_s']:.2f} s"
               for tr in seg.get("transients") or []
               if isinstance(tr, Mapping) and "start_s" in tr and "stop_s" in tr]
    if seg.get("settle_start_s") is not None and seg.get("settle_stop_s") is not None:
        flagged.insert(0, f"settle {seg['settle_start_s']:.2f}–{seg['settle_stop_s']:.2f} s")
    number = seg.get("segment")
    return {
        "segment": "?" if number is None else str(number),
        "current": "?" if current is None else f"{current:.4g} A{_source(seg, 'current_source')}",
        "frequency": freq_text,
        "amplitude": "?" if amp is None else f"{amp * 1e3:.4g} mm{_source(seg, 'amplitude_source')}",
        "time": f"{seg.get('start_s') or 0:.2f}–{seg.get('stop_s') or 0:.2f} s",
        "transients": "; ".join(flagged) or "none",
        "file": str(seg.get("file") or ""),
    }

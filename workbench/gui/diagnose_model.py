"""Glue between fits.diagnosis.ranking and the GUI (no Qt): the jobs the Diagnose tab runs off the GUI
thread, and the conversion of a diagnosed model into a parameter set the simulator can load.

The jobs call exactly what `workbench diagnose` calls: Diagnosis.start, .rank, .add, .views.
"""
from __future__ import annotations

from dataclasses import dataclass

# Imported here, at window start-up, not first in a worker thread: module imports hold the GIL
# and a first import of fits.diagnosis.ranking (scipy.signal, numba) froze the GUI for ~0.3-1 s.
import fits.diagnosis.ranking  # noqa: E402,F401
import fits.diagnosis.residuals  # noqa: E402,F401
import fits.diagnosis.sparse_hint  # noqa: E402,F401


@dataclass
class DiagnosisView:
    """What the tab shows: the diagnosis, its latest ranking (None after an add), the residual
    views of the current model, and the sparse hint text."""

    diagnosis: object
    ranking: object | None
    views: object
    hint: str = ""


def _views(diag, context=None) -> tuple[object, str]:
    if context:
        context.progress(0.97, "residual views")
    views = diag.views()
    try:
        hint = diag.hint().text
    except Exception as exc:  # noqa: BLE001 - the hint is advisory; its failure must not hide the rest
        hint = f"(no hint: {exc})"
    return views, hint


BASE_SHARE = 0.6        # of the progress bar for the base fit (about 21 of 33 s on a session)


def start_diagnosis(samples, metadata, *, base_model=None, mode: str = "global",
                    effects=None, context=None) -> DiagnosisView:
    """Base fit then ranking of the catalogue (as `workbench diagnose SESSION [--fit]`)."""
    from fits.diagnosis.ranking import Diagnosis

    base_progress = _part_of_bar(context, 0.0, BASE_SHARE)

    stop = context.should_stop if context else None
    diag = Diagnosis.start(samples, base_model=base_model, metadata=metadata, mode=mode,
                           should_stop=stop, progress=base_progress)
    ranking = rank_job(diag, effects=effects, context=context, views=False,
                       share=(BASE_SHARE, 0.95))
    views, hint = _views(diag, context)
    return DiagnosisView(diag, ranking, views, hint)


def _part_of_bar(context, lo: float, hi: float):
    """progress(fraction, message) for one stage, filling [lo, hi] of the job's bar."""
    def progress(fraction, message):
        if context:
            context.progress(lo + (hi - lo) * fraction, message)
    return progress


def rank_job(diag, *, effects=None, context=None, views: bool = True,
             share: tuple[float, float] = (0.1, 0.95)):
    """Rank the catalogue against the current model; a DiagnosisView unless views=False.
    `share` is the part of the progress bar the ranking fills."""
    ranking = diag.rank(effects=effects, progress=_part_of_bar(context, *share),
                        should_stop=context.should_stop if context else None)
    if not views:
        return ranking
    v, hint = _views(diag, context)
    return DiagnosisView(diag, ranking, v, hint)


def add_effect_job(diag, effect: str, *, rerank: bool = False, effects=None,
                   context=None) -> DiagnosisView:
    """Refit with `effect` added (history grows); optionally rank the rest again."""
    share = 0.85 if rerank else 0.95
    diag.add(effect, should_stop=context.should_stop if context else None,
             progress=_part_of_bar(context, 0.02, share))
    ranking = None
    if rerank:
        ranking = rank_job(diag, effects=effects, context=context, views=False,
                           share=(share, 0.95))
    v, hint = _views(diag, context)
    return DiagnosisView(diag, ranking, v, hint)

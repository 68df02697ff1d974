"""What `workbench acquire` and the Rig tab both build before an acquisition, built once: the
backend (simulated rig, replay of a session, NI cDAQ), the simulated rig's hidden effects, and
the protocol a replayed session ran. Bad input raises UserError with one sentence."""
from __future__ import annotations

from collections.abc import Iterable

from workbench.errors import UserError

BACKENDS = ("sim", "replay", "nidaqmx")


def parse_effect(text: str) -> tuple[str, dict[str, float]]:
    """`NAME[:p=v,...]` → (name, {p: v})."""
    name, _, rest = text.partition(":")
    params = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq:
            raise UserError(f"effect {text!r}: parameters are written p=v (got {item!r})")
        try:
            params[key.strip()] = float(value)
        except ValueError:
            raise UserError(f"effect {text!r}: {value!r} is not a number") from None
    if not name.strip():
        raise UserError(f"effect {text!r} has no effect name")
    return name.strip(), params


def parse_effects(texts: Iterable[str]) -> dict[str, dict[str, float]]:
    return dict(parse_effect(t) for t in texts if t.strip())


def make_backend(kind: str, *, sample_rate_Hz: float | None = None, realtime: bool = False,
                 effects: dict | None = None, seed: int = 0, source: str | None = None,
                 speed: float = 0.0, rig_config: str | None = None, probe: bool = False):
    """The backend of `kind` (see BACKENDS). `probe`: for a look at the channels only (the NI
    backend then works without a rig configuration, on the example one)."""
    if kind == "sim":
        from drivers.simbackend import SimBackend
        try:
            return SimBackend(sample_rate_Hz or 1000.0, realtime=realtime, effects=effects or {},
                              seed=seed)
        except (ValueError, KeyError) as exc:
            raise UserError(f"hidden effects: {exc}") from None
    if effects:
        raise UserError("hidden effects apply to the simulated rig only")
    if kind == "replay":
        from drivers.replay import ReplayBackend
        from sessions.store import SessionError
        if not source:
            raise UserError("a replay needs the session to replay (--source SESSION)")
        try:
            return ReplayBackend(source, speed=speed)
        except SessionError as exc:
            raise UserError(str(exc)) from None
    if kind != "nidaqmx":
        raise UserError(f"unknown backend {kind!r}; choose from {', '.join(BACKENDS)}")
    from drivers.nidaq import NiDaqBackend, RigConfigError, example_rig_config, load_rig_config
    if not rig_config:
        if probe:
            return NiDaqBackend(example_rig_config())
        raise UserError("the NI cDAQ backend needs a rig configuration file (--rig-config FILE, "
                        "see docs/results/rig.md)")
    try:
        return NiDaqBackend(load_rig_config(rig_config))
    except RigConfigError as exc:
        raise UserError(str(exc)) from None


def protocol_from_session(session):
    """The steps a recorded session ran (one per segment), for replaying it."""
    from workbench.protocol import Protocol, Step

    rate = float(session.metadata.get("sample_rate_Hz") or 1000.0)
    counts = session.samples.groupby("segment").size()
    steps = []
    for seg in session.segments:
        n = int(counts.get(seg["segment"], 0))
        if n == 0:
            continue
        settle = float(seg.get("settle_s") or 0.0)
        for tr in seg.get("transients") or []:      # an imported run-in is replayed as settle
            if tr.get("kind") == "run_in":
                settle = max(settle, float(tr["stop_s"]) - float(tr["start_s"]))
        settle = min(settle, 0.9 * n / rate)
        record = n / rate - settle
        # a measured 0 A level reads a little below zero (noise); the replay commands nothing
        steps.append(Step(current_A=max(0.0, float(seg.get("current_A") or 0.0)),
                          frequency_Hz=float(seg.get("frequency_Hz") or 1.0),
                          amplitude_m=float(seg.get("amplitude_m") or 0.0),
                          duration_s=record, settle_s=settle))
    if not steps:
        raise UserError(f"{session.path} has no segments to replay")
    return Protocol(steps=tuple(steps), name=f"replay of {session.session_id}",
                    sample_rate_Hz=rate, ramp_s=0.0)

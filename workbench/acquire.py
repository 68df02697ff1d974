"""The acquisition loop: runs a protocol on a backend, keeps the rig safe, writes the session.

Usable headless (CLI) and from a GUI thread (no Qt here): `Acquisition(...).run()` blocks until
the protocol ends, a limit trips, a fault occurs or `context.should_stop()` turns true.

* Context: `AcquireContext(emit, should_stop, is_paused)`. `emit(kind, payload)` is called for
  every progress event; `should_stop()` is polled before every block; `is_paused()` is honoured
  at step boundaries (the rig goes to its safe state while paused and samples read meanwhile are
  not recorded, so session time jumps over the pause).
* Subscribers: plain callables `f(kind, payload)`; one that raises is logged and skipped, never
  stopping acquisition. Kinds: "started", "step", "block", "event", "finished".
* Limits: the rig's ceiling (built-ins, or the rig configuration's `[limits]` within the
  hardware's ranges: `rig_limits`) may only be tightened, by the caller's `limits` and by the
  protocol's `[limits]`; the safer of those two holds (`effective_limits`). Limits that would
  loosen it, or steps past it, are refused by `Acquisition.check()` before the rig moves or a
  folder is made; `run()` calls it first.
* Safety: every block passes the interlocks (workbench/safety.py). On a breach the current is set
  to zero and the shaker stopped FIRST; then the event is logged and emitted. Faults of the
  backend (`DaqFault`) do the same. A `try/finally` makes the rig safe on every way out,
  including KeyboardInterrupt.
* Storage: `sessions.live.LiveWriter` flushes at least once per second; at the end the session
  is compacted to Parquet. After a crash: `workbench sessions recover DIR`.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.base import Backend, Block, DaqFault, EndOfRecord
from sessions.live import LiveWriter
from sessions.store import Session, software_version
from workbench.protocol import Protocol, ProtocolError
from workbench.safety import Breach, Interlocks, LimitError, Limits

log = logging.getLogger(__name__)
Subscriber = Callable[[str, Mapping[str, Any]], None]


def rig_limits(backend: Backend) -> Limits:
    """The backend's ceiling: the built-in limits, or its rig configuration's, never beyond what
    its hardware measures or drives. LimitError (one line) for a configuration that is not sane."""
    try:
        return Limits.for_rig(backend.rig_limits(), backend.hardware_limits())
    except LimitError as exc:
        raise LimitError(f"{backend.name} rig: {exc}") from None


def effective_limits(backend: Backend, protocol: Protocol,
                     requested: Limits | Mapping[str, float] | None = None) -> Limits:
    """The limits a run of `protocol` on `backend` is held to: the rig's ceiling, tightened by
    `requested` (a whole `Limits`, or only some names → values) and by the protocol; the safer
    of those two holds. LimitError / ProtocolError (both `UserError`, one line) if either would
    loosen the ceiling or a step runs past the limits; nothing is touched."""
    rig = rig_limits(backend)
    tighter = None
    if requested is not None:
        values = requested.to_dict() if isinstance(requested, Limits) else requested
        tighter = rig.tightened(values, who="requested limits",
                                rule="an acquisition may only tighten the rig's limits")
    if not protocol.sample_rate_Hz <= backend.max_sample_rate_Hz:
        raise ProtocolError(f"protocol {protocol.name!r}: sample_rate_Hz = "
                            f"{protocol.sample_rate_Hz:g} Hz is above the "
                            f"{backend.max_sample_rate_Hz:g} Hz the {backend.name} rig supports")
    return protocol.effective_limits(rig, tighter)


@dataclass
class AcquireContext:
    emit: Subscriber | None = None
    should_stop: Callable[[], bool] = lambda: False
    is_paused: Callable[[], bool] = lambda: False


@dataclass
class AcquisitionResult:
    status: str                     # complete, stopped, breach, fault, interrupted, source_ended
    session: Session | None
    breach: Breach | None = None
    message: str = ""
    samples: int = 0
    subscriber_errors: int = 0


@dataclass
class Acquisition:
    backend: Backend
    protocol: Protocol
    out: str | Path
    operator: str = ""
    damper_id: str = ""
    notes: str = ""
    limits: Limits | Mapping[str, float] | None = None   # may only tighten the rig's
    block_s: float = 0.1                     # ~10 reads per second
    context: AcquireContext = field(default_factory=AcquireContext)
    subscribers: list[Subscriber] = field(default_factory=list)
    extra_metadata: dict[str, Any] = field(default_factory=dict)
    fsync: bool = True

    def subscribe(self, fn: Subscriber) -> None:
        self.subscribers.append(fn)

    # --- events ---------------------------------------------------------------------------------
    def _emit(self, kind: str, payload: Mapping[str, Any]) -> None:
        targets = ([self.context.emit] if self.context.emit else []) + list(self.subscribers)
        for fn in targets:
            try:
                fn(kind, payload)
            except Exception:                      # a broken display must not stop the rig
                self._subscriber_errors += 1
                log.exception("acquisition subscriber %r failed on %r", fn, kind)

    def _event(self, writer: LiveWriter, time_s: float, kind: str, message: str, **extra):
        rec = writer.event(time_s, kind, message, **extra)
        self._emit("event", rec)
        return rec

    # --- the loop --------------------------------------------------------------------------------
    def _metadata(self, limits: Limits) -> dict[str, Any]:
        be = self.backend
        return {
            "source": be.name, "protocol": self.protocol.to_dict(),
            "sample_rate_Hz": self.protocol.sample_rate_Hz, "operator": self.operator,
            "damper_id": self.damper_id, "notes": self.notes,
            "software_version": software_version(),
            "channels": {k: c.to_dict() for k, c in be.channels().items()},
            "backend": be.describe(), "limits": limits.to_dict(), **self.extra_metadata,
        }

    def check(self) -> Limits:
        """Everything refused before the rig moves; returns the limits the run is held to.
        Raises ProtocolError / LimitError (one line) or ValueError (a programming error)."""
        be, proto = self.backend, self.protocol
        if not abs(be.sample_rate_Hz - proto.sample_rate_Hz) <= 1e-9:
            raise ValueError(f"backend runs at {be.sample_rate_Hz:g} Hz but the protocol asks "
                             f"for {proto.sample_rate_Hz:g} Hz")
        if not 0.0 < self.block_s <= 10.0:
            raise ValueError(f"block_s = {self.block_s!r} must be > 0 and ≤ 10 s")
        return effective_limits(be, proto, self.limits)

    def run(self) -> AcquisitionResult:
        self._subscriber_errors = 0
        be = self.backend
        proto = self.protocol
        limits = self.check()              # before the writer makes the session folder
        interlocks = Interlocks(limits)
        rate = proto.sample_rate_Hz
        block_n = max(1, int(round(self.block_s * rate)))
        total_n = proto.n_samples()
        writer = LiveWriter(self.out, self._metadata(limits), has_velocity=be.provides_velocity,
                            fsync=self.fsync, extra_columns=be.optional_columns)
        status, message, breach = "complete", "protocol complete", None
        recorded = 0
        resume_from_rest = False
        self._emit("started", {"path": str(self.out), "protocol": proto.name,
                               "total_samples": total_n, "sample_rate_Hz": rate})
        try:
            be.configure()
            be.start()
            for k, step in enumerate(proto.steps):
                if self.context.should_stop():
                    status, message = "stopped", "stopped by the user"
                    break
                if self.context.is_paused():
                    self._pause(writer, block_n)
                    resume_from_rest = True
                    if self.context.should_stop():
                        status, message = "stopped", "stopped by the user"
                        break
                t_start = float(be.next_time(1)[0])
                breach = interlocks.check_command(step.current_A, t_start)
                if breach:
                    status, message = "breach", breach.message
                    be.safe_state()
                    self._event(writer, breach.time_s, f"limit_{breach.kind}", breach.message,
                                value=breach.value, limit=breach.limit)
                    break
                be.set_current(step.current_A)
                ramp = proto.ramp_s if resume_from_rest else proto.step_ramp_s(k)
                be.set_motion(step.frequency_Hz, step.amplitude_m, ramp)
                resume_from_rest = False
                n_settle = int(round(step.settle_s * rate))
                n_step = n_settle + int(round(step.record_s * rate))
                seg = {"segment": k, "current_A": step.current_A,
                       "frequency_Hz": step.frequency_Hz, "amplitude_m": step.amplitude_m,
                       "record_s": step.record_s, "settle_s": step.settle_s,
                       "start_s": t_start, "settle_start_s": t_start,
                       "settle_stop_s": t_start + n_settle / rate,
                       "record_start_s": t_start + n_settle / rate, **step.segment_extras()}
                writer.begin_segment(seg)
                self._event(writer, t_start, "current_step",
                            f"step {k + 1}/{len(proto.steps)}: {step.current_A:g} A, "
                            f"{step.frequency_Hz:g} Hz, {step.amplitude_m * 1e3:g} mm")
                self._emit("step", {"index": k, "n_steps": len(proto.steps), **step.to_dict()})
                remaining = n_step
                while remaining > 0:
                    if self.context.should_stop():
                        status, message = "stopped", "stopped by the user"
                        break
                    block = be.read(min(block_n, remaining))
                    breach = interlocks.check(block.time_s, block.data)
                    if breach:
                        be.safe_state()                      # FIRST: current off, shaker stop
                        keep = block.time_s <= breach.time_s
                        recorded += self._write(writer, block, k, keep)
                        status, message = "breach", breach.message
                        self._event(writer, breach.time_s, f"limit_{breach.kind}",
                                    breach.message, value=breach.value, limit=breach.limit)
                        break
                    recorded += self._write(writer, block, k)
                    remaining -= len(block)
                    self._emit("block", {"segment": k, "time_s": block.time_s, "data": block.data,
                                         "recorded": recorded, "total": total_n,
                                         "coil_temperature_C": interlocks.coil_temperature_C})
                writer.end_segment({"segment": k})
                if status != "complete":
                    break
        except EndOfRecord:
            status, message = "source_ended", "the replayed record ended"
        except DaqFault as exc:
            be.safe_state()
            status, message = "fault", str(exc)
            self._event(writer, float(be.next_time(1)[0]), f"fault_{exc.kind}", str(exc))
        except KeyboardInterrupt:
            be.safe_state()
            status, message = "interrupted", "interrupted by the user"
            self._event(writer, float(be.next_time(1)[0]), "interrupted", message)
        except BaseException as exc:
            be.safe_state()
            self._event(writer, float(be.next_time(1)[0]), "error",
                        f"acquisition failed: {type(exc).__name__}: {exc}")
            try:
                writer.close({"result": {"status": "error", "message": str(exc)}})
            except Exception:
                writer.abandon()
            raise
        finally:
            be.safe_state()
            try:
                be.stop()
            finally:
                be.close()
        session = None
        if recorded >= 2:
            session = writer.close({"result": {"status": status, "message": message,
                                               "breach": breach.to_dict() if breach else None}})
        else:
            writer.discard()          # nothing recorded: leave no half-made session behind
        result = AcquisitionResult(status, session, breach, message, recorded,
                                   self._subscriber_errors)
        self._emit("finished", {"status": status, "message": message,
                                "path": str(self.out), "samples": recorded})
        return result

    def _write(self, writer: LiveWriter, block: Block, segment: int,
               keep: np.ndarray | None = None) -> int:
        cols = {"time_s": block.time_s, **block.data}
        if "command_A" not in cols:
            cols["command_A"] = cols["current_A"]
        cols["segment"] = np.full(len(block), segment, dtype=np.int32)
        if keep is not None:
            cols = {c: np.asarray(v)[keep] for c, v in cols.items()}
        writer.append(cols)
        return int(len(cols["time_s"]))

    def _pause(self, writer: LiveWriter, block_n: int) -> None:
        be = self.backend
        be.safe_state()
        self._event(writer, float(be.next_time(1)[0]), "paused", "paused; rig in safe state")
        self._emit("paused", {})
        while self.context.is_paused() and not self.context.should_stop():
            be.read(block_n)                      # keep the hardware buffer drained
            time.sleep(0.0)
        self._event(writer, float(be.next_time(1)[0]), "resumed", "resumed")


class BackgroundAcquisition:
    """An acquisition on a plain worker thread, with stop/pause controls (for a GUI: call
    `stop()` from the UI thread; subscribers run on the worker thread, so a Qt GUI should
    forward them through a queued signal)."""

    def __init__(self, acquisition: Acquisition):
        import threading

        self.acquisition = acquisition
        self._stop = threading.Event()
        self._pause = threading.Event()
        self.result: AcquisitionResult | None = None
        self.error: BaseException | None = None
        outer = acquisition.context
        acquisition.context = AcquireContext(
            emit=outer.emit,
            should_stop=lambda: self._stop.is_set() or outer.should_stop(),
            is_paused=lambda: self._pause.is_set() or outer.is_paused())
        self.thread = threading.Thread(target=self._run, name="acquisition", daemon=True)

    def _run(self) -> None:
        try:
            self.result = self.acquisition.run()
        except BaseException as exc:          # handed to the caller through `error`
            self.error = exc

    def start(self) -> BackgroundAcquisition:
        self.thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def pause(self) -> None:
        self._pause.set()

    def resume(self) -> None:
        self._pause.clear()

    def join(self, timeout_s: float | None = None) -> AcquisitionResult | None:
        self.thread.join(timeout_s)
        if self.error is not None:
            raise self.error
        return self.result


def run_acquisition(backend: Backend, protocol: Protocol, out: str | Path, *,
                    subscribers: Iterable[Subscriber] = (), **kw) -> AcquisitionResult:
    """Convenience wrapper: build an `Acquisition` and run it."""
    acq = Acquisition(backend, protocol, out, **kw)
    for s in subscribers:
        acq.subscribe(s)
    return acq.run()

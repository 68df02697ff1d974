"""`workbench acquire`: run a test protocol on a rig backend and record a session."""
from __future__ import annotations

import sys
from pathlib import Path

from workbench.errors import UserError

EXIT_BREACH = 3
EXIT_FAULT = 4


def register(subparsers) -> None:
    p = subparsers.add_parser("acquire", help="run a test protocol on the rig and record a session",
                              description=__doc__)
    p.add_argument("--backend", choices=("sim", "nidaqmx", "replay"), default="sim")
    p.add_argument("--protocol", default=None,
                   help="protocol TOML file or shipped name (default: standard; for replay: the "
                        "recorded session's own steps)")
    p.add_argument("--out", required=True, help="session directory to create")
    p.add_argument("--operator", default=None)
    p.add_argument("--damper-id", default=None)
    p.add_argument("--notes", default=None)
    p.add_argument("--effect", action="append", default=[], metavar="NAME[:p=v,...]",
                   help="sim: switch on a physical effect (repeatable), e.g. channel_skew:tau_s=0.002")
    p.add_argument("--seed", type=int, default=0, help="sim: random seed")
    p.add_argument("--realtime", action="store_true", help="sim/replay: run at wall-clock speed")
    p.add_argument("--rig-config", default=None, help="nidaqmx: rig configuration TOML")
    p.add_argument("--source", default=None, help="replay: the session to play back")
    p.add_argument("--speed", type=float, default=None,
                   help="replay: 1 = real time, 10 = ten times faster (default: as fast as possible)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _ask(value, prompt: str) -> str:
    if value is not None:
        return value
    if sys.stdin.isatty() and sys.stderr.isatty():
        try:
            return input(f"{prompt}: ").strip()
        except EOFError:
            return ""
    return ""


def _protocol(args, replay_backend=None):
    from workbench.protocol import ProtocolError, resolve_protocol, standard_protocol

    try:
        if args.protocol:
            return resolve_protocol(args.protocol)
    except ProtocolError as exc:
        raise UserError(str(exc)) from None
    if replay_backend is not None:
        from workbench.backends import protocol_from_session
        return protocol_from_session(replay_backend.session)
    return standard_protocol()


def make_backend(args, sample_rate_Hz: float | None):
    """The CLI's options → workbench.backends.make_backend (the Rig tab builds the same)."""
    from workbench.backends import make_backend as build
    from workbench.backends import parse_effects

    speed = args.speed if args.speed is not None else (1.0 if args.realtime else 0.0)
    return build(args.backend, sample_rate_Hz=sample_rate_Hz, realtime=args.realtime,
                 effects=parse_effects(args.effect), seed=args.seed, source=args.source,
                 speed=speed, rig_config=args.rig_config)


def run(args) -> int:
    from tqdm import tqdm

    from drivers.base import DaqFault
    from sessions.store import SessionError
    from workbench.acquire import Acquisition, effective_limits

    out = Path(args.out)
    if out.exists():
        raise UserError(f"{out} already exists; choose another --out or remove it")
    if args.backend == "replay":
        backend = make_backend(args, None)
        protocol = _protocol(args, backend)
        if not abs(protocol.sample_rate_Hz - backend.sample_rate_Hz) <= 1e-9:
            raise UserError(f"protocol rate {protocol.sample_rate_Hz:g} Hz differs from the "
                            f"recorded {backend.sample_rate_Hz:g} Hz")
    else:
        protocol = _protocol(args)
        backend = make_backend(args, protocol.sample_rate_Hz)
        if not abs(protocol.sample_rate_Hz - backend.sample_rate_Hz) <= 1e-9:
            raise UserError(f"protocol rate {protocol.sample_rate_Hz:g} Hz differs from the rig "
                            f"configuration's {backend.sample_rate_Hz:g} Hz")
    # a protocol that would loosen the rig's limits or run past them is refused here, before
    # the rig moves or any folder is made (ProtocolError and LimitError are UserErrors)
    effective_limits(backend, protocol)
    try:        # before the rig moves: a session that cannot be written is not started
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create the session folder {out}: {exc.strerror or exc}") from None
    acq = Acquisition(backend, protocol, out, operator=_ask(args.operator, "operator"),
                      damper_id=_ask(args.damper_id, "damper id"), notes=_ask(args.notes, "notes"))
    bar = tqdm(total=protocol.n_samples(), unit="S", unit_scale=True, file=sys.stderr,
               disable=args.no_progress, desc=f"acquire ({args.backend})")

    def progress(kind, payload):
        if kind == "block":
            bar.update(len(payload["time_s"]))
        elif kind == "step":
            bar.set_postfix_str(f"step {payload['index'] + 1}/{payload['n_steps']} "
                                f"{payload['current_A']:g} A {payload['frequency_Hz']:g} Hz")
        elif kind == "event" and payload["kind"].startswith(("limit_", "fault_")):
            bar.write(f"workbench acquire: {payload['message']}", file=sys.stderr)

    acq.subscribe(progress)
    try:
        result = acq.run()
    except SessionError as exc:
        raise UserError(str(exc)) from None
    except DaqFault as exc:
        raise UserError(str(exc)) from None
    finally:
        bar.close()
    if result.session is not None:
        print(f"{result.session.path}: {result.samples} samples, {len(result.session.segments)} "
              f"segment(s), status {result.status}")
    if result.status == "breach":
        print(f"workbench acquire: stopped for safety: {result.message}; current set to 0 A "
              f"and shaker stopped", file=sys.stderr)
        return EXIT_BREACH
    if result.status == "fault":
        print(f"workbench acquire: {result.message}; the rig was put in its safe state",
              file=sys.stderr)
        return EXIT_FAULT
    if result.status == "interrupted":
        return 130
    return 0

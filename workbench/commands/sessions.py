"""`workbench sessions list|show|recover`: browse recorded sessions and restore crashed ones."""
from __future__ import annotations

import json
from pathlib import Path

from workbench.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("sessions", help="list, show or recover sessions", description=__doc__)
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    ls = sub.add_parser("list", help="sessions inside a directory")
    ls.add_argument("root", nargs="?", default=".")
    show = sub.add_parser("show", help="summary of one session")
    show.add_argument("path")
    show.add_argument("--json", action="store_true", help="print the whole metadata as JSON")
    rec = sub.add_parser("recover", help="restore a session whose acquisition was killed")
    rec.add_argument("path")
    p.set_defaults(func=run)


def _duration(meta) -> str:
    segs = meta.get("segments") or []
    if not segs:
        return "?"
    return f"{segs[-1]['stop_s'] - segs[0]['start_s']:.1f} s"


def run(args) -> int:
    from sessions.live import needs_recovery, recover_session
    from sessions.store import SessionError, list_sessions, open_session, read_metadata

    try:
        if args.action == "list":
            root = Path(args.root)
            if not root.is_dir():
                raise UserError(f"{root} is not a directory")
            rows = list_sessions(root)
            for s in rows:
                m = s.metadata
                live = " (needs recover)" if needs_recovery(s.path) else ""
                print(f"{s.path}\t{s.session_id}\t{m.get('status')}{live}\t{m.get('source')}\t"
                      f"{len(m.get('segments') or [])} segments\t{m.get('operator') or '-'}")
            if not rows:
                print(f"no sessions in {root}")
            return 0
        if args.action == "show":
            path = Path(args.path)
            meta = read_metadata(path)
            if args.json:
                print(json.dumps(meta, indent=2))
                return 0
            print(f"session   {meta['session_id']}  ({meta.get('status')}, {meta.get('source')})")
            print(f"path      {path}")
            for key in ("operator", "damper_id", "notes", "software_version", "sample_rate_Hz",
                        "created_utc", "n_samples"):
                print(f"{key:<10}{meta.get(key)}")
            if needs_recovery(path):
                print(f"live segments present: run `workbench sessions recover {path}`")
            else:
                s = open_session(path)
                print(f"samples   {len(s.samples)} rows, {len(s.samples) - int(s.fit_mask().sum())} "
                      f"in settle intervals, duration {_duration(meta)}")
            print("segments")
            for seg in meta.get("segments") or []:
                print(f"  {seg['segment']:>3}  {seg.get('current_A', 0):>5g} A  "
                      f"{seg.get('frequency_Hz') or 0:>5g} Hz  "
                      f"{(seg.get('amplitude_m') or 0) * 1e3:>5g} mm  "
                      f"{seg.get('start_s', 0):9.3f}-{seg.get('stop_s', 0):9.3f} s  "
                      f"{seg.get('file', '')}")
            events = meta.get("events") or []
            print(f"events    {len(events)}")
            for ev in events:
                if ev.get("kind") != "current_step" and ev.get("kind") != "segment_start":
                    print(f"  {ev.get('time_s') or 0:9.3f} s  {ev.get('kind')}: {ev.get('message')}")
            return 0
        s = recover_session(args.path)
        print(f"{s.path}: recovered {len(s.samples)} samples, {len(s.segments)} segment(s), "
              f"up to t = {s.samples['time_s'].iloc[-1]:.3f} s")
        return 0
    except SessionError as exc:
        raise UserError(str(exc)) from None

"""`workbench sessions list|show|recover`: browse recorded sessions and restore crashed ones."""
from __future__ import annotations

from pathlib import Path

from workbench.commands._checks import print_json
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
    segs = [s for s in meta.get("segments") or []
            if isinstance(s.get("start_s"), (int, float)) and isinstance(s.get("stop_s"), (int, float))]
    if not segs:
        return "?"
    return f"{segs[-1]['stop_s'] - segs[0]['start_s']:.1f} s"


def _state(path, meta) -> str:
    from sessions.live import leftover_live, needs_recovery

    if needs_recovery(path):
        return " (needs recover)"
    if meta.get("n_samples") == 0:
        return " (empty: no samples; delete the folder to discard it)"
    if leftover_live(path):
        return " (leftover live/ folder of an interrupted clean-up)"
    return ""


def _list(root: Path) -> int:
    from sessions.store import Session, scan_sessions

    if not root.is_dir():
        raise UserError(f"{root} is not a directory")
    rows = scan_sessions(root)
    for s in rows:
        if not isinstance(s, Session):
            print(f"{s.path}\tunreadable: {' '.join(s.reason.split())}")
            continue
        m = s.metadata
        print(f"{s.path}\t{s.session_id}\t{m.get('status')}{_state(s.path, m)}\t"
              f"{m.get('source')}\t{len(m.get('segments') or [])} segments\t"
              f"{m.get('operator') or '-'}")
    if not rows:
        print(f"no sessions in {root}")
    return 0


def _show(args) -> int:
    from sessions.live import needs_recovery
    from sessions.store import open_session, read_metadata
    from sessions.summary import segment_row

    path = Path(args.path)
    meta = read_metadata(path)
    if args.json:
        print_json(meta, "sessions", indent=2)
        return 0
    print(f"session   {meta['session_id']}  ({meta.get('status')}, {meta.get('source')})")
    print(f"path      {path}")
    for key in ("operator", "damper_id", "notes", "software_version", "sample_rate_Hz",
                "created_utc", "n_samples"):
        print(f"{key:<10}{meta.get(key)}")
    if needs_recovery(path):
        print(f"live segments present: run `workbench sessions recover {path}`")
    elif meta.get("n_samples") == 0:
        print("samples   none (the acquisition stopped before the first sample reached the disk)")
    else:
        s = open_session(path)
        print(f"samples   {len(s.samples)} rows, {len(s.samples) - int(s.fit_mask().sum())} "
              f"not scored (settle intervals and flagged transients), duration {_duration(meta)}")
    for d in meta.get("damaged_chunks") or []:
        print(f"damaged   {d} (the file is kept in the session folder)")
    print("segments")
    for seg in meta.get("segments") or []:
        row = segment_row(seg)
        print(f"  {row['segment']:>3}  {row['current']}, {row['frequency']}, {row['amplitude']}, "
              f"{row['time']}  {row['file']}")
        print(f"       transients (not scored): {row['transients']}")
    events = meta.get("events") or []
    print(f"events    {len(events)}")
    for ev in events:
        if ev.get("kind") not in ("current_step", "segment_start"):
            print(f"  {ev.get('time_s') or 0:9.3f} s  {ev.get('kind')}: {ev.get('message')}")
    return 0


def run(args) -> int:
    from sessions.live import recover_session, recovery_report
    from sessions.store import SessionError

    try:
        if args.action == "list":
            return _list(Path(args.root))
        if args.action == "show":
            return _show(args)
        print(recovery_report(recover_session(args.path)))
        return 0
    except SessionError as exc:
        raise UserError(" ".join(str(exc).split())) from None

"""`workbench import FILE... --out SESSION`: measurements from other rigs as one session.

CSV with unit-suffixed headers (time_s, displacement_mm|_m, velocity_mm_s|_m_s optional,
force_N|_kN, current_A and command_A optional), headerless whitespace text with --columns, or
TDMS. Files join in the order given, time made continuous across them. A file whose current (or
command) steps is split into one segment per level; each segment gets its stroke frequency and
amplitude (from the file name where it says them, else from the displacement) and its run-in
from rest and stop flagged as transients (kept, not scored). Rounded or jittered time stamps
are accepted and the rate estimated; --sample-rate rebuilds the time axis from a known rate.
"""
from __future__ import annotations

from workbench.commands._checks import check_finite, check_output
from workbench.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("import", help="import measurement files as one session",
                              description=__doc__)
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--out", required=True, metavar="SESSION")
    p.add_argument("--columns", default=None,
                   help="names of headerless columns, e.g. time_s,displacement_mm,velocity_mm_s,force_N")
    p.add_argument("--current", type=float, default=None, metavar="A",
                   help="coil current of files without a current column")
    p.add_argument("--current-from-name", action="store_true",
                   help="read the current from names like 10mm1Hz0x5A.txt")
    p.add_argument("--sample-rate", type=float, default=None, metavar="HZ",
                   help="rebuild the time axis at this rate (files whose time stamps are "
                        "unusable or missing)")
    p.add_argument("--no-split", action="store_true",
                   help="one segment per file even where the current steps")
    p.add_argument("--operator", default="")
    p.add_argument("--damper-id", default="")
    p.add_argument("--notes", default="")
    p.set_defaults(func=run)


def run(args) -> int:
    from sessions.importers import ImportFileError, import_files
    from sessions.schema import MAX_CURRENT_A

    check_finite(current=args.current, sample_rate=args.sample_rate)
    if args.sample_rate is not None and args.sample_rate <= 0:
        raise UserError(f"--sample-rate {args.sample_rate:g} Hz must be positive")
    if args.current is not None and abs(args.current) > MAX_CURRENT_A:
        raise UserError(f"--current {args.current:g} A is beyond the ±{MAX_CURRENT_A:g} A a damper "
                        "coil carries")
    check_output(args.out, "--out", "session")
    try:
        s = import_files(args.files, args.out, columns=args.columns, current_A=args.current,
                         current_from_name=args.current_from_name,
                         sample_rate_Hz=args.sample_rate, split=not args.no_split,
                         metadata={"operator": args.operator, "damper_id": args.damper_id,
                                   "notes": args.notes})
    except ImportFileError as exc:
        raise UserError(str(exc)) from None
    from sessions.summary import segment_row

    print(f"{s.path}: {len(s.samples)} samples in {len(s.segments)} segment(s); "
          f"clock: {'; '.join(s.metadata.get('sample_clock') or [])}")
    for seg in s.segments:
        row = segment_row(seg)
        print(f"  {row['segment']:>3}  {row['current']}, {row['frequency']}, {row['amplitude']}; "
              f"transients: {row['transients']}")
    return 0

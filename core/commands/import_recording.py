"""``orient import FILE... --placement PLACEMENT.toml -o TAKE.otake``: a real
recording (Xsens MT Manager exports, MVNX sensor data, generic unit CSVs)
into a take.  Reference: ``docs/import.md``; the work is
:func:`core.importer.import_recording`."""

from __future__ import annotations

import math

from ..errors import OrientInputError


def add_parser(subparsers):
    from ..importer import DEFAULT_ORIENTATION, ORIENTATIONS

    p = subparsers.add_parser(
        "import", help="turn a real IMU recording into a take",
        description="Read a real recording (Xsens MT Manager text exports, one file per unit; the sensor data of "
                    "an MVNX file; or Orient's generic unit CSV, docs/import.md), keep the units PLACEMENT.toml "
                    "places, calibrate the mounting from the standing start and write a take.")
    p.add_argument("files", nargs="+", metavar="FILE", help="recording files (format detected from the content)")
    p.add_argument("--placement", required=True, metavar="PLACEMENT.toml", help="which unit sits on which segment")
    p.add_argument("--height", type=float, metavar="M", help="performer's stature in metres (scales the body; "
                   "default 1.75)")
    p.add_argument("--body", metavar="BODY.toml", help="measured segment lengths (docs/import.md)")
    p.add_argument("--orientation", choices=ORIENTATIONS, default=DEFAULT_ORIENTATION,
                   help=f"unit orientation: the unit's on-board quaternion or Orient's device filter on the raw "
                        f"samples (default {DEFAULT_ORIENTATION})")
    p.add_argument("--calibrate-from", metavar="START:END",
                   help="standing window in seconds (default: found automatically)")
    p.add_argument("--facing", type=float, metavar="DEG",
                   help="direction the performer faces while standing, degrees counter-clockwise from the "
                        "recording world's +X (default: from the knee's flexion in the first steps)")
    p.add_argument("--rate", type=float, metavar="HZ", help="take rate, 1-1000 Hz (default: the recording's)")
    p.add_argument("-o", "--output", required=True, metavar="TAKE.otake", help="take file to write")
    p.set_defaults(func=run)
    return p


def parse_window(text, option="--calibrate-from"):
    """``"START:END"`` seconds → (start, end)."""
    a, sep, b = str(text).partition(":")
    try:
        start, end = float(a), float(b)
    except ValueError:
        raise OrientInputError(option, None, "START:END in seconds, e.g. 0.5:3", text) from None
    if not sep or not (math.isfinite(start) and math.isfinite(end) and end > start >= 0):
        raise OrientInputError(option, None, "START:END in seconds with 0 <= START < END", text)
    return start, end


def run(args) -> int:
    from ..importer import import_recording
    from ..takefile import write_take

    window = parse_window(args.calibrate_from) if args.calibrate_from else None
    take = import_recording(args.files, args.placement, height=args.height, body_path=args.body,
                            orientation=args.orientation, calibrate_from=window, rate=args.rate,
                            facing=args.facing)
    write_take(args.output, take)
    cal = take.calibration
    print(f"{args.output}: {take.n_frames} frames at {take.rate:g} Hz, {take.duration:.2f} s; "
          f"units on {', '.join(take.header['units'])}; standing window {cal['window_s'][0]:.2f}-"
          f"{cal['window_s'][1]:.2f} s", flush=True)
    return 0

"""``orient evaluate``: every tracker over the reference clips, as a table.

Simulates each clip of ``../shared/data`` (see :data:`core.evaluate.CLIPS`)
under the chosen noise presets and seeds, runs the trackers and prints the
accuracy table (markdown); ``--output FILE`` writes it, ``--json FILE`` the
per-run rows.  The full run (10 clips × 3 presets × 3 seeds) takes a few
minutes; ``bench/bench_accuracy.py`` also draws the figures.
"""

from __future__ import annotations

import json
import sys

from ..errors import OrientInputError


def add_parser(subparsers):
    from ..evaluate import CLIPS, NOISES, TRACKER_ORDER

    p = subparsers.add_parser("evaluate", help="measure the trackers against simulated truth",
                              description="Run every tracker over the reference clips and print the accuracy table.")
    p.add_argument("--data", metavar="DIR", help="reference data folder (default ../shared/data)")
    p.add_argument("--clips", default=",".join(c.name for c in CLIPS),
                   help="comma-separated clip names (default: all)")
    p.add_argument("--trackers", default=",".join(TRACKER_ORDER), help="comma-separated trackers")
    p.add_argument("--noise", default=",".join(NOISES), help="comma-separated noise presets")
    p.add_argument("--seeds", type=int, default=3, help="seeds per (clip, noise) (default 3)")
    p.add_argument("--rate", type=float, default=64.0, help="frame rate, Hz (default 64)")
    p.add_argument("--smooth", action="store_true", help="also report the contact tracker's RTS smoother")
    p.add_argument("-o", "--output", metavar="FILE", help="write the markdown table here")
    p.add_argument("--json", metavar="FILE", help="write the per-run rows as JSON")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from .. import evaluate as E
    from ..trackers import TRACKERS

    by_name = {c.name: c for c in E.CLIPS}
    clips = []
    for name in filter(None, args.clips.split(",")):
        if name not in by_name:
            raise OrientInputError("--clips", None, "clip names from " + ", ".join(by_name), name)
        clips.append(by_name[name])
    trackers = [t for t in args.trackers.split(",") if t]
    for t in trackers:
        if t not in TRACKERS:
            raise OrientInputError("--trackers", None, "tracker names from " + ", ".join(TRACKERS), t)
    noises = [n for n in args.noise.split(",") if n]
    if args.seeds < 1:
        raise OrientInputError("--seeds", None, "a positive number of seeds", args.seeds)
    rows = E.evaluate(clips, trackers, noises, tuple(range(args.seeds)), rate=args.rate, data_dir=args.data,
                      smooth=args.smooth, log=lambda s: print(s, file=sys.stderr))
    summary = E.summarise(rows)
    text = []
    for nz in noises:
        text.append(f"## {nz}\n\n" + E.markdown_table(summary, nz) + "\n")
    misses = E.target_check(summary, noises=[n for n in noises if n != "ideal"])
    text.append("## Targets missed by the contact tracker\n\n"
                + ("\n".join(f"- {c} / {nz}: {why}" for c, nz, why in misses) if misses else "none") + "\n")
    out = "\n".join(text)
    print(out)
    if args.output:
        with open(args.output, "w", encoding="utf-8") as f:
            f.write(out)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(rows, f, indent=1)
    return 0

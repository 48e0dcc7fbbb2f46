"""The ``contact`` tracker's offline two-pass contact re-labelling against
the causal filter and the RTS smoother, on the cached evaluation takes.

Reuses the takes cached by ``bench/bench_tune_contact.py`` (same
``$ORIENT_TUNE_CACHE``; ``$ORIENT_TUNE_KEY`` picks a cache directory by its
key, e.g. the one simulated at the last commit while the simulator's
sources are being edited) and scores every take exactly as
``core.evaluate`` does (``track_take``, ``track_metrics``, ``summarise``,
``target_check``):

``contact``       causal (``track_take(take, "contact")``)
``contact+rts``   the RTS smoother (``smooth=True``)
``2p``            ``two_pass=True`` (no smoother)
``2p+rts``        ``two_pass=True, smooth=True``

    .venv/bin/python bench/bench_two_pass.py [--seeds 0,1,2] [--noises consumer,orient3,ideal]
        [--params 'tp_w_min=0.05'] [--clips dm_jump,dm_backflip]

Prints, per (clip, noise): % of distance (mean skate cm / mean |vertical| cm)
for each variant, then the target misses (orient3 + consumer) per variant.
One process (the machine is shared).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import bench_tune_contact as TUNE  # noqa: E402
from core import evaluate as E  # noqa: E402
from core.trackers import parse_tracker_params, track_take  # noqa: E402

_key = TUNE._source_key
TUNE._source_key = lambda: os.environ.get("ORIENT_TUNE_KEY") or _key()


def print_misses(summ, names, noises, secs, verbose=False):
    """Per variant the issue-4 target misses over orient3 + consumer (those
    of ``noises``) and its CPU seconds; ``verbose``: every miss."""
    tn = tuple(n for n in noises if n in ("orient3", "consumer"))
    print()
    for t in names:
        m = E.target_check(summ, t, noises=tn) if tn else []
        print(f"{t}: {len(m)} misses ({'+'.join(tn)}), CPU {secs[t]:.1f} s")
        if verbose:
            for c, nz, why in sorted(m):
                print(f"    {c} / {nz}: {why}")


def _params(s):
    """``'k=v,k=v'`` → the tracker's keyword parameters (core's parser)."""
    return parse_tracker_params([kv for kv in (s or "").split(",") if kv], option="--params")


def variants(params):
    return {
        "contact": dict(),
        "contact+rts": dict(smooth=True),
        "2p": dict(two_pass=True, **params),
        "2p+rts": dict(two_pass=True, smooth=True, **params),
    }


def run(takes, vs, log=None):
    rows = []
    secs = {k: 0.0 for k in vs}
    for (clip, noise, seed), (take, kind) in takes.items():
        for name, kw in vs.items():
            t0 = time.process_time()
            r = track_take(take, "contact", **kw)
            secs[name] += time.process_time() - t0
            rows.append(dict(clip=clip, kind=kind, noise=noise, seed=seed, tracker=name, seconds=0.0,
                             **E.track_metrics(r, take.truth, take.posture())))
        if log:
            log(f"  {clip} {noise} {seed} " + " ".join(
                f"{r['tracker']} {r['pct']:.1f}" for r in rows[-len(vs):]))
    return rows, secs


def table(summ, names, noises, clips):
    lines = ["| clip | noise | " + " | ".join(names) + " |", "|---|---|" + "---:|" * len(names)]
    for c in clips:
        for nz in noises:
            cells = []
            for t in names:
                s = summ.get((c, nz, t))
                if s is None:
                    cells.append("–")
                    continue
                d = f", {s['n_diverged']} div." if s["n_diverged"] else ""
                cells.append(f"{s['pct']:.1f} ({100 * s['skate']:.1f} / {100 * s['final_v']:.1f}){d}")
            lines.append(f"| {c} | {nz} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--noises", default="consumer,orient3")
    ap.add_argument("--clips", default=None)
    ap.add_argument("--params", default="")
    ap.add_argument("--only", default=None, help="comma-separated subset of the variants")
    ap.add_argument("-v", action="store_true")
    a = ap.parse_args(argv)
    seeds = tuple(int(x) for x in a.seeds.split(","))
    noises = tuple(a.noises.split(","))
    t0 = time.perf_counter()
    takes = TUNE.load_takes(noises, seeds)
    if a.clips:
        keep = set(a.clips.split(","))
        takes = {k: v for k, v in takes.items() if k[0] in keep}
    vs = variants(_params(a.params))
    if a.only:
        vs = {k: v for k, v in vs.items() if k in a.only.split(",")}
    rows, secs = run(takes, vs, log=print if a.v else None)
    summ = E.summarise(rows)
    clips = [c.name for c in E.CLIPS if any(k[0] == c.name for k in takes)]
    names = list(vs)
    print(f"seeds {seeds}, params {a.params or 'defaults'}: % of distance (skate cm / |vertical| cm)\n")
    print(table(summ, names, noises, clips))
    print_misses(summ, names, noises, secs, verbose=a.v)
    print(f"\n{time.perf_counter() - t0:.0f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Foot-mounted INS with zero-velocity updates (core/trackers/foot_ins.py): measured.

1. The NeuRA S02 walk (real Xsens units, Vicon truth), imported as
   ``bench/bench_real.py`` does: each foot unit's stance-to-stance
   displacements (horizontal length) against Vicon's ankle (``?TIO``) and toe
   (``?TOE``) markers between the same stance middles; then the
   ``contact`` and ``body`` pelvis paths with and without their horizontal
   progress taken from the feet, scored by :mod:`core.evaluate_real`
   exactly as ``bench_real`` scores them (plain and at the ``PELV`` point).
2. The simulated walk/run clips under a preset (default ``consumer-cal``;
   takes of ``bench/body_takes.py``): % of distance and RMS with and without.
3. ``--loss``: the DeepMimic long walk under radio loss.

    ORIENT_SHARED_DATA=/path/to/shared/data .venv/bin/python bench/bench_foot_ins.py \
        [--no-real] [--no-sim] [--noises consumer-cal] [--seeds 0,1,2] [--gamma 20] [--loss 0,0.05,0.1,0.3]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from core import evaluate_real as R  # noqa: E402
from core.trackers import foot_ins as F  # noqa: E402

TRACKERS = ("contact", "body")
#: Variants: "off" (the tracker's path), or the half window of
#: :func:`core.trackers.foot_ins.anchored_path`: None (INS strides as they
#: are) or an int (INS stride lengths over that many strides either side,
#: the tracker's directions; 1000: one scale per foot for the whole take).
VARIANTS = ("off", None, 0, 1, 2, 4, 1000)


def label(hw):
    return {"off": "off", None: "INS strides", 1000: "lengths, whole take"}.get(hw, f"lengths ±{hw}")


def stride_table(take, ref, stance, pos):
    """Rows (foot, marker, n, mean error, RMS error, max |error|) of the
    horizontal stride lengths (> 0.3 m) of the foot INS against Vicon's markers."""
    w0 = R.NEURA_WINDOW[0]
    n = len(ref.times)
    rows, detail = [], {}
    for f, key in enumerate("LR"):
        mid, _ = F.stride_displacements(pos[:, f], stance[:, f])
        mid = mid[(mid >= w0) & (mid < w0 + n)]
        lp = np.linalg.norm(np.diff(pos[mid, f, :2], axis=0), axis=1)
        for mk in ("TIO", "TOE"):
            vm = ref.vicon[key + mk][mid - w0]
            lv = np.linalg.norm(np.diff(vm[:, :2], axis=0), axis=1)
            big = lv > 0.3
            err = (lp - lv)[big]
            rows.append((key, mk, int(big.sum()), float(err.mean()), float(np.sqrt(np.mean(err ** 2))),
                         float(np.abs(err).max()), float(lv[big].mean())))
            detail[key + mk] = (lv[big], lp[big])
    return rows, detail


def hips_over_ankle(take, ref, stance):
    """{foot: (posture, Vicon)} the hip joints' midpoint − the stance ankle
    along the facing (m) at each stance middle in the window: the posture's
    (its ``joint:foot_?`` and hip joints) and Vicon's (``?FEP`` midpoint −
    ``?TIO``, facing from its hip joints)."""
    post, b = take.posture(), take.body
    hl, hr = post[:, b.point_index("joint:thigh_l")], post[:, b.point_index("joint:thigh_r")]
    fwd = R.forward_from_hips(hl, hr)
    v = ref.vicon
    vh, vf = 0.5 * (v["LFEP"] + v["RFEP"]), R.forward_from_hips(v["LFEP"], v["RFEP"])
    w0, n = R.NEURA_WINDOW[0], len(ref.times)
    out = {}
    for f, (side, key) in enumerate((("l", "L"), ("r", "R"))):
        s, e = F.runs(stance[:, f])
        mid = (s + e) // 2
        mid = mid[(mid >= w0) & (mid < w0 + n)]
        ank = post[:, b.point_index("joint:foot_" + side)]
        dp = np.sum((0.5 * (hl + hr) - ank)[mid, :2] * fwd[mid, :2], axis=1)
        dv = np.sum((vh - v[key + "TIO"])[mid - w0, :2] * vf[mid - w0, :2], axis=1)
        out[key] = (dp, dv)
    return out


def real_walk(gamma=F.GAMMA, log=print):
    import bench_real as B
    from core.takefile import read_take
    from core.trackers import track_take

    d = B.data_dir()
    if not R.data_available(d):
        log(f"the NeuRA walk is not at {d} (set ORIENT_SHARED_DATA)")
        return None
    ref = R.load_neura_reference(d)
    with tempfile.TemporaryDirectory() as tmp:
        take = read_take(B.import_take(Path(tmp) / "neura.otake", d))
    stance, pos = F.take_foot_signals(take, gamma)
    pr = R.contact_precision_recall(stance[R.NEURA_WINDOW[0]:R.NEURA_WINDOW[1] + 1], ref.steps)
    log(f"stance detector (gamma {gamma:g}) vs reviewed labels: precision {pr['precision']:.2f}, "
        f"recall {pr['recall']:.2f}")
    rows, detail = stride_table(take, ref, stance, pos)
    log("\n| foot | marker | strides | mean Vicon stride (m) | mean error (m) | RMS error (m) | max |error| (m) |")
    log("|---|---|---:|---:|---:|---:|---:|")
    for key, mk, n, me, rms, mx, lv in rows:
        log(f"| {key} | {mk} | {n} | {lv:.3f} | {me:+.3f} | {rms:.3f} | {mx:.3f} |")
    for k, (lv, lp) in detail.items():
        log(f"  {k}: Vicon {np.round(lv, 3).tolist()}  INS {np.round(lp, 3).tolist()}")
    seg = take.segment_quat()
    from core.trackers.body_inputs import lever_arms, unit_positions

    rel = unit_positions(take.body, seg, lever_arms(take))[:, [F.SEGMENT_INDEX[f] for f in F.FEET]]
    fwd = B.hips_forward(take)
    off = R.pelv_forward_offset(ref)
    log("\nhip midpoint − stance ankle along the facing at mid-stance (m), posture − Vicon:")
    for key, (dp, dv) in hips_over_ankle(take, ref, stance).items():
        log(f"  {key}: {np.round(dp - dv, 3).tolist()}")
    log("\n| path | foot INS | % of path | RMS h (m) | % of path, PELV point | RMS h (m), PELV point | "
        "% of path, 10 cm ahead | RMS h (m), 10 cm ahead |")
    log("|---|---|---:|---:|---:|---:|---:|---:|")
    out = {}
    for name in TRACKERS:
        res = track_take(take, name)
        for hw in VARIANTS:
            p = res.pos if hw == "off" else F.anchored_path(res.pos, stance, pos, rel, hw)
            s = R.score_path(name, take.times, p, ref)
            sp = R.score_path(name, take.times, p, ref, forward=fwd, forward_offset=off)
            s10 = R.score_path(name, take.times, p, ref, forward=fwd, forward_offset=0.10)
            out[(name, hw)] = (s, sp)
            log(f"| {name} | {label(hw)} | {s.pct:.2f} | {s.rms_h:.3f} | {sp.pct:.2f} | {sp.rms_h:.3f} | "
                f"{s10.pct:.2f} | {s10.rms_h:.3f} |")
    for hw in (0, 2, 1000):
        s = R.score_path("body", take.times, track_take(take, "body", foot_ins=hw).pos, ref)
        log(f"| body, `foot_ins={hw}` (the tracker's option) | {label(hw)} | {s.pct:.2f} | {s.rms_h:.3f} | | | | |")
    return out


def simulated(noises=("consumer-cal",), seeds=(0, 1, 2), log=print):
    import body_takes
    from core import evaluate as E
    from core.trackers import track_take

    clips = [c for c in E.CLIPS if c.kind == "walk/run"]
    takes = body_takes.load(clips=clips, noises=noises, seeds=seeds, log=None)
    acc = {}
    for (clip, noise, seed), take in sorted(takes.items()):
        post = take.posture()
        for name in TRACKERS:
            r = track_take(take, name)
            pos0 = r.pos
            row = []
            for hw in VARIANTS:
                r.pos = pos0 if hw == "off" else F.foot_ins_path(take, pos0, half_window=hw)
                m = E.track_metrics(r, take.truth, post)
                row.append((m["pct"], m["rms_h"]))
            acc.setdefault((clip, noise, name), []).append(row)
    log("\n% of distance / RMS h (m), mean over seeds; columns: foot INS variant")
    log("\n| clip | preset | tracker | " + " | ".join(label(hw) for hw in VARIANTS) + " |")
    log("|---|---|---|" + "---:|" * len(VARIANTS))
    for (clip, noise, name), v in acc.items():
        a = np.mean(np.asarray(v), axis=0)
        log(f"| {clip} | {noise} | {name} | " + " | ".join(f"{x:.2f} / {y:.3f}" for x, y in a) + " |")
    return acc


def under_loss(losses, clip="dm_long_walk1", noise="consumer-cal", seed=0, tracker="contact", log=print):
    """% of distance / RMS of one simulated clip under radio loss (each
    loss simulated afresh), off and with the foot INS."""
    from core import evaluate as E
    from core.sim import simulate
    from core.trackers import track_take

    spec = next(c for c in E.CLIPS if c.name == clip)
    src = E.load_clip(spec)
    hws = ("off", 0, 2, 1000)
    log(f"\n{clip}, {noise}, seed {seed}, {tracker}: % of distance / RMS h (m) under radio loss")
    log("\n| loss | stances l / r | " + " | ".join(label(h) for h in hws) + " |")
    log("|---:|---|" + "---:|" * len(hws))
    for loss in losses:
        take = simulate(src, noise=noise, seed=seed, rate=64.0, loss=loss)
        post = take.posture()
        r = track_take(take, tracker)
        p0, cells = r.pos, []
        for hw in hws:
            r.pos = p0 if hw == "off" else F.foot_ins_path(take, p0, half_window=hw)
            m = E.track_metrics(r, take.truth, post)
            cells.append(f"{m['pct']:.2f} / {m['rms_h']:.3f}")
        st, _ = F.take_foot_signals(take)
        n = [len(F.runs(st[:, f])[0]) for f in range(2)]
        log(f"| {100 * loss:g} % | {n[0]} / {n[1]} | " + " | ".join(cells) + " |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--no-sim", action="store_true")
    ap.add_argument("--noises", default="consumer-cal")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--gamma", type=float, default=F.GAMMA, help="SHOE threshold on the real walk")
    ap.add_argument("--loss", default="", help="comma list of radio losses (0.1 = 10 %%) for the long walk")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    if not a.no_real:
        real_walk(a.gamma)
    if not a.no_sim:
        simulated(tuple(a.noises.split(",")), tuple(int(s) for s in a.seeds.split(",")))
    if a.loss:
        under_loss([float(x) for x in a.loss.split(",")])
    print(f"\n{time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

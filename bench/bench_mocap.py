"""Mocap reader figures on ../shared/data: load times, BVH-vs-AMC agreement
on the CMU walk, 15-segment fit residuals, and per-clip foot heights of the
DeepMimic clips.

    .venv/bin/python bench/bench_mocap.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.mocap import load_mocap  # noqa: E402

DATA = ROOT.parent / "shared" / "data"


def timed(path, **kw):
    best, clip = np.inf, None
    for _ in range(3):
        t0 = time.perf_counter()
        clip = load_mocap(path, **kw)
        best = min(best, time.perf_counter() - t0)
    return clip, best


def feet_min(clip):
    idx = [i for i, n in enumerate(clip.body.point_names)
           if n.startswith(("heel_", "toe_", "ball_")) or n in ("joint:foot_l", "joint:foot_r")]
    return clip.points_world()[:, idx, 2].min(axis=1)


def main():
    if not DATA.exists():
        print(f"reference data not found at {DATA}")
        return
    print("load times (best of 3)")
    bvh, t = timed(DATA / "cmu" / "16_15.bvh")
    print(f"  cmu/16_15.bvh          {t * 1e3:7.1f} ms  {bvh.n_frames} frames, {len(bvh.joint_names)} joints+ends")
    amc, t = timed(DATA / "cmu" / "16_15.amc")
    print(f"  cmu/16.asf+16_15.amc   {t * 1e3:7.1f} ms  {amc.n_frames} frames")
    run, t = timed(DATA / "cmu" / "16_35.bvh")
    print(f"  cmu/16_35.bvh          {t * 1e3:7.1f} ms  {run.n_frames} frames (T-pose dropped: {run.meta['dropped_tpose_frames']})")
    mv, t = timed(DATA / "xsens" / "test_mocap.mvnx")
    print(f"  xsens/test_mocap.mvnx  {t * 1e3:7.1f} ms  {mv.n_frames} frames ({mv.meta['configuration']})")
    char = DATA / "deepmimic" / "character_humanoid3d.txt"
    dm = {}
    for name in ("walk", "run", "jump", "roll", "cartwheel", "crawl", "backflip", "long_walk1"):
        dm[name], t = timed(DATA / "deepmimic" / f"humanoid3d_{name}.txt", character=char)
        c = dm[name]
        print(f"  deepmimic/{name:11s}  {t * 1e3:7.1f} ms  {c.meta['keyframes']} keyframes → {c.n_frames} at 120 Hz")
    c, t = timed(DATA / "deepmimic" / "humanoid3d_walk.txt", character=char, duration=600.0)
    print(f"  deepmimic/walk tiled to 600 s  {t * 1e3:7.1f} ms  {c.n_frames} frames, {c.horizontal_distance():.1f} m")

    print("\nBVH (MotionBuilder) vs ASF/AMC, cmu 16_15, metres Z-up, no alignment applied")
    d = amc.pelvis_pos - bvh.pelvis_pos
    print(f"  pelvis path RMS            {np.sqrt(np.mean(np.sum(d ** 2, -1))) * 1e3:8.4f} mm")
    ib = {n: i for i, n in enumerate(bvh.joint_names)}
    common = [n for n in amc.joint_names if n in ib]
    ia = {n: i for i, n in enumerate(amc.joint_names)}
    err = np.linalg.norm(amc.joint_pos[:, [ia[n] for n in common]] - bvh.joint_pos[:, [ib[n] for n in common]], axis=-1)
    pj = np.sqrt(np.mean(err ** 2, axis=0))
    pj8 = np.sqrt(np.mean(err[8:] ** 2, axis=0))
    print(f"  {len(common)} joints, all frames: RMS {np.sqrt(np.mean(err ** 2)) * 1e3:.1f} mm, "
          f"worst joint {common[int(np.argmax(pj))]} {pj.max() * 1e3:.1f} mm")
    print(f"  frames 8..: RMS {np.sqrt(np.mean(err[8:] ** 2)) * 1e3:.1f} mm, worst joint "
          f"{common[int(np.argmax(pj8))]} {pj8.max() * 1e3:.1f} mm  (AMC left arm is a dropout in frames 0-1)")
    legs = [i for i, n in enumerate(common) if n[1:] in ("femur", "tibia", "foot", "toes")]
    print(f"  leg joints RMS (frames 8..) {np.sqrt(np.mean(err[8:, legs] ** 2)) * 1e3:.1f} mm")

    print("\n15-segment fit residual (RMS, mm): hands / feet / head / toe tips")
    for name, c in (("16_15.bvh", bvh), ("16_15.amc", amc), ("16_35.bvh", run), ("mvnx", mv), ("dm walk", dm["walk"])):
        r = c.meta["fit_residual_m"]
        print(f"  {name:10s} hand {r['hand_l'] * 1e3:5.1f}/{r['hand_r'] * 1e3:5.1f}  foot {r['foot_l'] * 1e3:5.2f}/"
              f"{r['foot_r'] * 1e3:5.2f}  head {r['head'] * 1e3:5.1f}  toe tip {r['end:foot_l'] * 1e3:5.1f}/{r['end:foot_r'] * 1e3:5.1f}")

    print("\nlowest foot point (heel/ball/toe/ankle) height over the clip, m")
    for name, c in list(dm.items()) + [("cmu 16_15.bvh", bvh), ("cmu 16_15.amc", amc), ("cmu 16_35.bvh", run)]:
        fm = feet_min(c)
        print(f"  {name:14s} min {fm.min():+.3f}  first 0.1 s {fm[: max(1, int(0.1 * c.rate))].min():+.3f}  "
              f"median of per-frame minimum {np.median(fm):+.3f}  path {c.horizontal_distance():5.2f} m")


if __name__ == "__main__":
    main()

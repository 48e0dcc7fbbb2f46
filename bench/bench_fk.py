"""Forward-kinematics benchmark: core.body.BodyModel.fk on 38,400 frames
(10 minutes at 64 Hz) of random segment orientations.

Prints point-frames per second (frames × contact points / wall time, best
of several runs) for the built-in body and, when ../shared/data is there,
for the body reduced from the CMU walk 16_15.bvh.

    .venv/bin/python bench/bench_fk.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import quat as Q  # noqa: E402
from core.body import N_SEGMENTS, BodyModel  # noqa: E402

N_FRAMES = 38_400
REPEATS = 5


def bench(body, q):
    body.fk(q[:100])  # warm-up
    best = np.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        pts = body.fk(q)
        best = min(best, time.perf_counter() - t0)
    assert pts.shape == (len(q), body.n_points, 3)
    return best


def main():
    rng = np.random.default_rng(0)
    q = Q.normalize(rng.normal(size=(N_FRAMES, N_SEGMENTS, 4)))
    bodies = [("builtin", BodyModel.builtin())]
    cmu = ROOT.parent / "shared" / "data" / "cmu" / "16_15.bvh"
    if cmu.exists():
        from core.mocap import load_mocap

        bodies.append(("cmu 16_15.bvh", load_mocap(cmu).body))
    else:
        print(f"(skipping the CMU body: {cmu} not found)")
    print(f"BodyModel.fk, {N_FRAMES} frames, best of {REPEATS}")
    for name, body in bodies:
        t = bench(body, q)
        pf = N_FRAMES * body.n_points / t
        print(f"  {name:16s} P={body.n_points:3d} points  {t * 1e3:7.1f} ms  "
              f"{pf / 1e6:6.2f} M point-frames/s  ({N_FRAMES / t / 1e3:.0f} k frames/s)")


if __name__ == "__main__":
    main()

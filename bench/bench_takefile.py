"""Take format benchmark: write and load a 10-minute, 15-device take.

    .venv/bin/python bench/bench_takefile.py [--minutes M] [--raw] [--fuzz N]

Prints write time (write_take, one fsync at close), streaming-write time
(TakeWriter.append one frame at a time, auto-flush with fsync each chunk),
load time (read_take), file size, and with ``--fuzz N`` runs the reader
fuzz tests with N examples each (a long fuzzing run).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import quat as Q  # noqa: E402
from core.body import BodyModel  # noqa: E402
from core.take import RawSamples, Take, Truth  # noqa: E402
from core import takefile as TF  # noqa: E402


def synthetic_take(minutes, raw, seed=0):
    rng = np.random.default_rng(seed)
    n = int(round(minutes * 60 * 64))
    body = BodyModel.builtin()
    q = Q.normalize(rng.normal(size=(n, 15, 4)))
    truth = Truth(times=np.arange(n) / 64.0, pelvis_pos=rng.normal(size=(n, 3)), pelvis_vel=rng.normal(size=(n, 3)),
                  seg_quat=q.copy(), contacts=rng.random((n, body.n_points)) > 0.8, point_names=body.point_names)
    rs = None
    if raw:
        m = 4 * n
        rs = RawSamples(256.0, np.arange(m) / 256.0, rng.normal(size=(m, 15, 3)), rng.normal(size=(m, 15, 3)),
                        rng.normal(size=(m, 15, 3)), np.ones((m, 15), bool))
    return Take(rate=64.0, frame_index=np.arange(n), quat=q, valid=rng.random((n, 15)) > 0.05,
                acc=rng.normal(size=(n, 3)), acc_valid=np.ones(n, bool), body=body, header={"source": "bench"},
                truth=truth, raw=rs)


def best_of(fn, k=3):
    ts = []
    for _ in range(k):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--raw", action="store_true", help="include 256 Hz raw samples")
    ap.add_argument("--fuzz", type=int, default=0, help="run the fuzz tests with this many examples each")
    a = ap.parse_args()
    take = synthetic_take(a.minutes, a.raw)
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "bench.otake")
        tw, _ = best_of(lambda: TF.write_take(p, take))
        size = os.path.getsize(p)
        tl, r = best_of(lambda: TF.read_take(p))
        assert r.n_frames == take.n_frames
        take.truth = None
        p2 = os.path.join(d, "frames.otake")
        TF.write_take(p2, take)
        size_frames = os.path.getsize(p2)
        tl2, _ = best_of(lambda: TF.read_take(p2))

        # streaming: one frame per append, as a capture does (fsync per chunk)
        m = min(take.n_frames, 64 * 60)
        t0 = time.perf_counter()
        with TF.TakeWriter(os.path.join(d, "stream.otake"), take.body, 64.0) as w:
            for i in range(m):
                w.append(take.frame_index[i:i + 1], take.quat[i:i + 1], take.valid[i:i + 1], take.acc[i:i + 1],
                         take.acc_valid[i:i + 1])
        ts = time.perf_counter() - t0

    print(f"take: {take.n_frames} frames x 15 devices ({a.minutes:g} min at 64 Hz), raw={'yes' if a.raw else 'no'}")
    print(f"record size: {TF.FRAME_DTYPE.itemsize} bytes/frame")
    print(f"write_take (frames+truth{'+raw' if a.raw else ''}): {tw * 1e3:8.1f} ms   file {size / 1e6:7.2f} MB")
    print(f"read_take  (frames+truth{'+raw' if a.raw else ''}): {tl * 1e3:8.1f} ms")
    print(f"read_take  (without truth):    {tl2 * 1e3:8.1f} ms   file {size_frames / 1e6:7.2f} MB")
    print(f"TakeWriter.append, 1 frame/call, {m} frames: {ts * 1e3:.1f} ms total, "
          f"{ts / m * 1e6:.1f} us/frame (incl. fsync every {TF.CHUNK_FRAMES} frames)")
    if a.fuzz:
        env = dict(os.environ, ORIENT_FUZZ_EXAMPLES=str(a.fuzz))
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                              str(ROOT / "tests" / "test_takefile_fuzz.py")], env=env, cwd=ROOT)
        print(f"fuzz: 2 x {a.fuzz} examples in {time.perf_counter() - t0:.1f} s, exit {rc}")
        sys.exit(rc)


if __name__ == "__main__":
    main()

"""Tracker speed: batch over a 10-minute 15-device take, streaming per step.

Targets, on the 2-core machine: the default tracker, ``body`` (fed every
unit's signals from the take's ``unit_acc``): batch ≤ 6 s CPU for 38,400
frames (10 min at 64 Hz: 100× real time), streaming step median ≤ 1 ms (the
live budget is 15.6 ms per frame).  Its inner filter run alone on the
pelvis, ``contact``: batch < 2 s, step median < 0.5 ms (docs/trackers.md,
"Speed").

The take: a 10 s DeepMimic walk simulated under ``orient3`` noise, its
posture and pelvis acceleration tiled to 38,400 frames (the trackers' cost
does not depend on the motion's content beyond contact switches, which the
walk has plenty of).  Without ../shared/data it falls back to a synthetic
random-walk posture of the built-in body.

    .venv/bin/python bench/bench_trackers.py [--frames 38400] [--repeat 3]

``--repeat N`` runs each batch N times and prints the fastest (the machine
is shared: the minimum is the least disturbed run).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.body import BodyModel  # noqa: E402
from core.trackers import TRACKERS, make_tracker  # noqa: E402


def inputs(n):
    try:
        from core.evaluate import CLIPS, load_clip
        from core.sim import simulate

        spec = next(c for c in CLIPS if c.name == "dm_walk")
        take = simulate(load_clip(spec), noise="orient3", seed=0)
        t0 = time.perf_counter()
        post = take.posture()
        t_post = (time.perf_counter() - t0) / take.n_frames
        acc = take.pelvis_acc_world()
        body = take.body
        reps = int(np.ceil(n / len(post)))
        units = None
        if getattr(take, "unit_acc", None) is not None:
            from core.trackers.body_inputs import unit_signals

            t0 = time.perf_counter()
            ua, up, sq, ok = unit_signals(take)
            t_units = (time.perf_counter() - t0) / take.n_frames
            print(f"per-unit inputs (body_inputs.unit_signals): {1e6 * t_units:.1f} us/frame")
            units = {k: np.tile(v, (reps,) + (1,) * (v.ndim - 1))[:n] for k, v in
                     (("unit_acc", ua), ("unit_pos", up), ("seg_quat", sq), ("unit_ok", ok))}
        return (body, np.tile(post, (reps, 1, 1))[:n], np.tile(acc, (reps, 1))[:n], t_post,
                "dm_walk orient3 (tiled)", units)
    except Exception as exc:  # no reference data: synthetic
        print(f"(no simulated take: {exc}; synthetic posture)")
        body = BodyModel.builtin()
        rng = np.random.default_rng(0)
        post = body.rest_points()[None] + 0.05 * np.sin(np.arange(n)[:, None, None] / 20.0 + rng.random((1, body.n_points, 3)) * 6)
        acc = rng.normal(0, 1, (n, 3))
        return body, post, acc, float("nan"), "synthetic", None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=38400)
    ap.add_argument("--steps", type=int, default=3000, help="streaming steps timed")
    ap.add_argument("--repeat", type=int, default=1, help="batch runs per tracker; the fastest is printed")
    args = ap.parse_args(argv)
    body, post, acc, t_post, what, units = inputs(args.frames)
    n = len(post)
    print(f"input: {what}, {n} frames, {post.shape[1]} points; batch: fastest of {max(1, args.repeat)} run(s)")
    if np.isfinite(t_post):
        print(f"posture (BodyModel.fk) batch: {t_post * n:.3f} s for {n} frames")
    dt = 1 / 64
    for name in TRACKERS:
        tr = make_tracker(name, body, 64.0)
        tv = np.zeros((n, 3)) if name == "ict" else None
        ukw = units if (units is not None and getattr(tr, "uses_units", False)) else {}
        t_batch = c_batch = np.inf
        for _ in range(max(1, args.repeat)):
            t0, c0 = time.perf_counter(), time.process_time()
            tr.run(post, acc, dt, truth_vel=tv, **ukw)
            t_batch = min(t_batch, time.perf_counter() - t0)
            c_batch = min(c_batch, time.process_time() - c0)
        line = f"{name:8s} batch {t_batch:6.3f} s wall, {c_batch:6.3f} s CPU ({1e6 * t_batch / n:6.1f} us/frame)"
        if name in ("contact", "body"):
            t0 = time.perf_counter()
            tr.run(post, acc, dt, smooth=True, **ukw)
            line += f"   batch+RTS {time.perf_counter() - t0:6.3f} s"
        tr = make_tracker(name, body, 64.0)
        m = min(args.steps, n)
        times = np.empty(m)
        kw = {}
        for k in range(m):
            if name == "ict":
                kw = {"truth_vel": np.zeros(3)}
            elif ukw:
                kw = {key: v[k] for key, v in ukw.items()}
            t0 = time.perf_counter()
            tr.step(post[k], acc[k], dt, **kw)
            times[k] = time.perf_counter() - t0
        line += f"   step median {1e3 * np.median(times):.3f} ms, p99 {1e3 * np.percentile(times, 99):.3f} ms"
        print(line)
    try:
        load = open("/proc/loadavg").read().split()[0]
    except OSError:
        load = "?"
    print(f"load average {load} on {__import__('os').cpu_count()} cores (wall time includes other processes' load)")
    print("targets for 38,400 frames: body (default) batch <= 6 s, step median <= 1 ms; "
          "contact batch < 2 s, step median < 0.5 ms")


if __name__ == "__main__":
    main()

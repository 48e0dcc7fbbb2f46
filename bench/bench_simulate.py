"""Speed of core.sim.simulate on a 10-minute, 15-device take.

    .venv/bin/python bench/bench_simulate.py [--minutes 10] [--noise consumer]

Builds an analytic 10-minute clip at 120 Hz (a walking pelvis path and
smoothly moving segments on the built-in body), then times simulate() for
the requested presets and prints frames, raw samples and seconds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from core import quat as Q
from core.body import N_SEGMENTS, BodyModel
from core.clip import Clip
from core.sim import simulate


def make_clip(minutes: float, rate: float = 120.0) -> Clip:
    t = np.arange(0, minutes * 60 + 1e-9, 1 / rate)
    f = 1.8
    pos = np.stack([1.2 * t + 0.04 * np.sin(2 * np.pi * f * t),
                    0.03 * np.sin(np.pi * f * t), 1.0 + 0.025 * np.cos(2 * np.pi * f * t)], -1)
    amp = np.linspace(0.1, 0.8, N_SEGMENTS)
    rv = np.stack([amp[None] * np.sin(2 * np.pi * f / 2 * t[:, None] + np.arange(N_SEGMENTS)),
                   0.2 * amp[None] * np.cos(2 * np.pi * f * t[:, None]),
                   0.1 * np.sin(0.05 * t[:, None]) + 0 * amp[None]], -1)
    q = Q.from_rotvec(rv)
    return Clip(t, pos, q, BodyModel.builtin(), name="bench", source="analytic bench clip")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--noise", nargs="*", default=["ideal", "consumer"])
    args = ap.parse_args()
    t0 = time.perf_counter()
    clip = make_clip(args.minutes)
    print(f"clip: {clip.n_frames} frames at 120 Hz ({clip.duration:.0f} s), built in "
          f"{time.perf_counter() - t0:.2f} s")
    for noise in args.noise:
        t0 = time.perf_counter()
        take = simulate(clip, noise, seed=0, loss=0.01)
        dt = time.perf_counter() - t0
        raw = take.header["raw_rate"] * clip.duration
        print(f"simulate noise={noise:9s}: {take.n_frames} frames x 15 devices "
              f"({raw:.0f} raw samples/device) in {dt:.1f} s")


if __name__ == "__main__":
    main()

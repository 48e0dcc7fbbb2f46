"""Host fusion of raw 9-axis devices vs on-board fusion (docs/frame-assembly.md).

A simulated take (the walk after 1.5 s standing still, orient3 noise,
``--raw``) is encoded with three devices in raw mode exactly as ``orient
serve --raw-devices`` sends it, decoded and assembled with the host filter
that ``orient capture`` / ``orient live`` use
(:func:`core.net.assembler.host_raw_filter`), and each raw device's
host-fused quaternion is compared with the take's own (fused on board, by
the same filter at 256 Hz, inside the simulation).  Lossless, with 10 %
random radio loss over several seeds, and with a 0.5 s burst on forearm_l.
Also the CPU time of one host filter step.  (Offline: the pty path is the
same bytes, tested in tests/test_net_raw.py.)

    .venv/bin/python bench/bench_raw_fusion.py [--seeds 7 8 9]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.net.assembler import RAW_INIT_FRAMES, FrameAssembler, FrameBlock, host_raw_filter  # noqa: E402
from core.net.basestation import build_schedule, parse_scenario  # noqa: E402
from core.net.codec import decode_bytes  # noqa: E402

RAW = {"upperarm_r": 6, "forearm_l": 4, "shank_r": 13}


def angle_deg(a, b):
    return np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0)))


def source_take(seed=3):
    from core.performer import perform
    from core.sim import simulate

    c = perform("walk")
    n0 = int(1.5 * c.rate)
    clip = dataclasses.replace(
        c, times=np.concatenate([np.arange(n0) / c.rate, c.times + n0 / c.rate]),
        pelvis_pos=np.concatenate([np.repeat(c.pelvis_pos[:1], n0, 0), c.pelvis_pos]),
        seg_quat=np.concatenate([np.repeat(c.seg_quat[:1], n0, 0), c.seg_quat]), joint_pos=None, contacts_ref=None)
    return simulate(clip, noise="orient3", seed=seed, raw=True, duration=4.0)


def fuse(tk, declination, **faults):
    sched, _ = build_schedule(tk, raw_devices=sorted(RAW.values()), **faults)
    pk, _ = decode_bytes(sched.data)
    a = FrameAssembler(raw_filter=host_raw_filter(64.0, declination))
    return FrameBlock.concat([a.feed(pk), a.flush()])


def report(label, tk, b):
    cells = []
    for name, d in RAW.items():
        v = b.valid[:, d]
        e = angle_deg(b.quat[v, d], tk.quat[v, d])
        cells.append(f"{name} median {np.median(e):4.1f} max {e.max():4.1f}")
    print(f"  {label:28s} " + " | ".join(cells))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[7, 8, 9])
    a = ap.parse_args(argv)
    tk = source_take()
    dec = tk.header["noise_params"]["field"]["declination"]
    print(f"walk after 1.5 s still, orient3, {tk.n_frames} frames at 64 Hz; raw devices {', '.join(RAW)}; "
          f"host filter start-up {RAW_INIT_FRAMES} frames")
    print("host-fused vs on-board quaternion, degrees (valid frames):")
    report("lossless", tk, fuse(tk, dec))
    for s in a.seeds:
        report(f"10 % loss, seed {s}", tk, fuse(tk, dec, loss=0.1, seed=s))
    for s in a.seeds:
        report(f"10 % + forearm_l 0.5 s, seed {s}", tk, fuse(tk, dec, loss=0.1, seed=s, bursts=parse_scenario("forearm_l:2.0:0.5")))
    f = host_raw_filter(64.0, dec)(0)
    g, acc, mag = np.zeros(3), np.array([0.0, 0.0, 9.81]), np.array([20.0, 0.0, -40.0])
    for _ in range(64):
        f.step(g, acc, mag)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        f.step(g, acc, mag)
    us = (time.perf_counter() - t0) / n * 1e6
    print(f"host filter step: {us:.0f} us per device-sample; 6 raw devices (what the radio carries at 64 Hz) "
          f"{6 * us * 64 / 1e4:.1f} % of a core")


if __name__ == "__main__":
    main()

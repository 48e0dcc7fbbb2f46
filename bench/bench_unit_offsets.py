"""On-body accelerometer offsets (core/unit_offsets.py): recovered, and what
applying them before fusion changes.

For each clip × seed a ``consumer`` take is simulated with its raw samples
(``core.sim.simulate(raw=True)``; the drawn offsets are
``core.sim.imu.draw_errors(preset.acc, …, "acc").bias``).  The offsets are
estimated from the take as delivered (on-board fused quaternions, every
unit's specific force, posture from the segment orientations), optionally
re-estimated after re-fusing (``--iterations``).  Then the raw samples are
fused again exactly as the simulator's devices fuse them
(:func:`core.orientation_filter.run_filter` at the raw rate after the still
gyro calibration, ``Rz(−declination)``) with the accelerometer corrected by
(a) nothing, (b) the estimate, (c) the true offsets (the ceiling), and
posture error (segment orientation vs truth, RMS over segments and frames,
degrees) and the ``body`` tracker's error (% of distance, core.evaluate)
are compared.

    .venv/bin/python bench/bench_unit_offsets.py [--clips dm_walk,cmu16_15_walk] [--seeds 0,1] [--cutoff 1.0]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import evaluate as E  # noqa: E402
from core import quat as Q  # noqa: E402
from core.sim import simulate  # noqa: E402
from core.sim.imu import draw_errors  # noqa: E402
from core.sim.presets import get_preset  # noqa: E402
from core.sim.simulate import filter_to_world  # noqa: E402
from core.trackers import track_take  # noqa: E402
from core.trackers.body_inputs import lever_arms, unit_positions  # noqa: E402
from core.unit_offsets import estimate_offsets  # noqa: E402

G = 9.80665


#: The preset object of each simulated take (by id), for presets changed on the command line.
PRESET_OF = {}


def preset_of(take):
    return PRESET_OF.get(id(take)) or get_preset(take.header["noise"])


def true_offsets(take):
    preset = preset_of(take)
    e = draw_errors(preset.acc, list(range(15)), take.header["seed"], "acc")
    return e.bias + e.turn_on


def frame_samples(take):
    """(N, 15) raw-sample index each device sends at each frame (simulate step 5)."""
    fr = float(take.raw.rate)
    sim = take.header["sim"]
    eps = np.asarray(sim["clock_error_ppm"], float) * 1e-6
    phase = np.asarray(sim["clock_phase_s"], float)
    kn = np.floor((take.times[:, None] - phase[None, :]) * fr * (1.0 + eps[None, :]) + 1e-9).astype(np.int64)
    return np.clip(kn, 0, take.raw.acc.shape[0] - 1)


def refuse(take, offsets):
    """The take with its devices' quaternions and unit accelerations
    recomputed from its raw samples corrected by ``offsets`` (15, 3) m/s²
    (the simulator's on-board fusion, after a still warm-up of the
    preset's length on the first sample: the performer stands still at the
    start, as in the simulation)."""
    from core.orientation_filter import run_filter

    preset = preset_of(take)
    raw = take.raw
    fr = float(raw.rate)
    gcal = np.asarray(take.header["sim"]["gyro_still_cal_rad_s"], float)
    params = dict(preset.filter_params)
    if "gyr_range" not in params and math.isfinite(preset.gyr.range):
        params["gyr_range"] = preset.gyr.range
    acc = raw.acc - offsets[None]
    # the simulator's still warm-up: the first pose's true gravity and field
    # through each sensor's drawn scale/cross-axis matrix and offset
    W = int(round(preset.warmup * fr))
    mount = np.asarray(take.header["sim"]["mount_true"], float)
    R0T = np.swapaxes(Q.to_matrix(Q.mul(take.truth.seg_quat[0], mount)), -1, -2)
    seed, dev = take.header["seed"], list(range(15))
    ea, em = draw_errors(preset.acc, dev, seed, "acc"), draw_errors(preset.mag, dev, seed, "mag")
    a0 = np.einsum("dij,dj->di", ea.matrix, np.einsum("dij,j->di", R0T, [0.0, 0.0, G])) + ea.bias - offsets
    m0 = np.einsum("dij,dj->di", em.matrix, np.einsum("dij,j->di", R0T, take.header["sim"]["field_world_uT"])) + em.bias
    gyr = np.concatenate([np.zeros((W,) + raw.gyr.shape[1:]), raw.gyr - gcal[None]])
    q = run_filter(gyr, np.concatenate([np.broadcast_to(a0, (W, 15, 3)), acc]),
                   np.concatenate([np.broadcast_to(m0, (W, 15, 3)), raw.mag]), fr, **params)[W:]
    q = Q.mul(filter_to_world(preset.field), q)
    kn = frame_samples(take)
    quat = Q.make_continuous(Q.normalize(np.take_along_axis(q, kn[..., None], axis=0)), axis=0)
    f = np.take_along_axis(acc, kn[..., None], axis=0)
    lsb = preset.wire_acc_range / 32768.0
    f = np.clip(np.round(f / lsb), -32768, 32767) * lsb
    return dataclasses.replace(take, quat=quat, unit_acc=f, acc=f[:, 0].copy())


def estimate(take, cutoff, truth_orientation=False, highpass=None, tilt_tau=None, scale=False, hw=1.0, hhp=None):
    if truth_orientation:
        mount = np.asarray(take.header["sim"]["mount_true"], float)
        q_dev = Q.mul(take.truth.seg_quat, mount[None])
        seg = take.truth.seg_quat
    else:
        q_dev, seg = take.quat, take.segment_quat()
    pos = unit_positions(take.body, seg, lever_arms(take))
    return estimate_offsets(q_dev, take.unit_acc, pos, take.rate, ok=take.unit_acc_valid, cutoff=cutoff,
                            highpass=highpass, tilt_tau=None if truth_orientation else tilt_tau, scale=scale,
                            horizontal_weight=hw, horizontal_highpass=hhp)


def posture_deg(take):
    d = Q.angle_between(take.segment_quat(), take.truth.seg_quat)
    return float(np.degrees(np.sqrt(np.mean(d * d))))


def tilt_deg(take):
    """RMS tilt error of the segments (angle between true and estimated up), degrees."""
    z = np.array([0.0, 0.0, 1.0])
    a = Q.rotate_inv(take.segment_quat(), z)
    b = Q.rotate_inv(take.truth.seg_quat, z)
    d = np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1))
    return float(np.degrees(np.sqrt(np.mean(d * d))))


def body_pct(take):
    r = track_take(take, "body")
    return E.track_metrics(r, take.truth, take.posture())["pct"]


def mg(x):
    return np.asarray(x) / G * 1e3


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="dm_walk,cmu16_15_walk")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--noise", default="consumer")
    ap.add_argument("--cutoff", type=float, default=1.0)
    ap.add_argument("--iterations", type=int, default=1, help="estimate, re-fuse, re-estimate")
    ap.add_argument("--tilt-tau", type=float, default=0.0, help="model the filter's tilt absorption (s; 0: off)")
    ap.add_argument("--scale", action="store_true", help="also fit scale / cross-axis matrices")
    ap.add_argument("--horizontal-highpass", type=float, default=None, help="Hz, high-pass the horizontal rows")
    ap.add_argument("--duration", type=float, default=None, help="seconds of each clip (default: all)")
    ap.add_argument("--no-track", action="store_true", help="skip the body tracker")
    ap.add_argument("--no-scale-errors", action="store_true",
                    help="the preset without accelerometer scale / cross-axis errors (offsets only)")
    ap.add_argument("--tile", type=float, default=None, help="tile loop clips (dm_walk, dm_run) to this many seconds")
    ap.add_argument("--horizontal-weight", type=float, default=1.0, help="weight of the horizontal rows (0: vertical only)")
    a = ap.parse_args(argv)
    specs = {c.name: c for c in E.CLIPS}
    rows = []
    for name in a.clips.split(","):
        spec = specs[name]
        if a.tile and spec.duration:
            spec = dataclasses.replace(spec, duration=a.tile)
        clip = E.load_clip(spec)
        for seed in (int(s) for s in a.seeds.split(",")):
            t0 = time.perf_counter()
            noise = a.noise
            if a.no_scale_errors:
                p = get_preset(a.noise)
                noise = p.with_(acc=dataclasses.replace(p.acc, scale=0.0, cross_axis=0.0))
            tk = simulate(clip, noise=noise, seed=seed, rate=64.0, raw=True, duration=a.duration)
            PRESET_OF[id(tk)] = get_preset(noise)
            b = true_offsets(tk)
            kw = dict(tilt_tau=a.tilt_tau or None, scale=a.scale, hhp=a.horizontal_highpass, hw=a.horizontal_weight)
            fit_t = estimate(tk, a.cutoff, truth_orientation=True, **kw)
            est = np.zeros((15, 3))
            cur = tk
            for _ in range(a.iterations):
                fit = estimate(cur, a.cutoff, **kw)
                est = est + fit.offsets
                cur = refuse(tk, est)
            base = refuse(tk, np.zeros((15, 3)))
            ceil = refuse(tk, b)
            row = dict(clip=name, seed=seed,
                       err0=np.abs(mg(b)).mean(), err_t=np.abs(mg(fit_t.offsets - b)).mean(),
                       err=np.abs(mg(est - b)).mean(), exc=fit.excitation.min(),
                       post=[posture_deg(x) for x in (base, cur, ceil)],
                       tilt=[tilt_deg(x) for x in (base, cur, ceil)])
            if not a.no_track:
                row["pct"] = [body_pct(x) for x in (base, cur, ceil)]
            rows.append(row)
            print(f"{name:14s} {seed}  |b| {row['err0']:5.1f} mg  err(true orient) {row['err_t']:5.1f}  "
                  f"err(fused) {row['err']:5.1f} mg  exc {row['exc']:.3f}  "
                  f"res {fit_t.residual_rms:.3f}/{fit.residual_rms:.3f} m/s2  "
                  f"posture {'/'.join(f'{v:.2f}' for v in row['post'])} deg  "
                  f"tilt {'/'.join(f'{v:.2f}' for v in row['tilt'])} deg"
                  + (f"  body {'/'.join(f'{v:.2f}' for v in row['pct'])} %" if 'pct' in row else "")
                  + f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    print("\nmean over takes (none / estimated / true offsets removed before fusion):")
    for k, unit in (("post", "deg"), ("tilt", "deg"), ("pct", "%")):
        if rows and k in rows[0]:
            m = np.mean([r[k] for r in rows], axis=0)
            print(f"  {k:5s} " + " / ".join(f"{v:.3f}" for v in m) + f" {unit}")
    print(f"  offset error mean |b - est|: {np.mean([r['err'] for r in rows]):.2f} mg "
          f"(zero estimate: {np.mean([r['err0'] for r in rows]):.2f} mg; with true orientations "
          f"{np.mean([r['err_t'] for r in rows]):.2f} mg)")


if __name__ == "__main__":
    main()

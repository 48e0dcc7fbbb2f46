"""Error budget of the position trackers: which sensor/orientation error
limits position accuracy under the ``consumer`` and ``orient3`` presets.

For each (preset, clip, seed) the take is simulated once with the full preset
(``core.sim.simulate``) and once with ``ideal`` (the truth: exact device
quaternions ``q_seg ⊗ q_mount`` and exact pelvis specific force at the frame
times, same default mounting).  Variants are built from these two takes or
from re-simulations with one error term zeroed (``dataclasses.replace`` on the
preset; the random draws of the other terms are unchanged, because
:mod:`core.sim.imu` draws every sign whatever its magnitude):

=================== ===========================================================
variant             take given to the trackers
=================== ===========================================================
ideal               no error at all (the tracker's own floor)
full                the preset as it is
acc only            true device quaternions + true mounting, the preset's
                    pelvis accelerometer samples (acceleration errors alone)
orientation only    the preset's device quaternions, true mounting, the ideal
                    pelvis accelerometer (f exact in the sensor frame; the
                    pelvis orientation error still tilts it into the world)
exact world acc     the preset's quaternions and calibration, the pelvis
                    accelerometer replaced so that ``take.pelvis_acc_world()``
                    is the true world acceleration (posture errors alone)
heading only        each device's error ``q_err = q_est ⊗ conj(q_true)``
                    split ``q_err = q_twist ⊗ q_swing`` (twist about world Z =
                    heading, swing about a horizontal axis = tilt); truth
                    ⊗ only the twist, ideal accelerometer, true mounting
tilt only           the same with only the swing
shared heading      tilt errors as they are, but every device's heading error
                    replaced by the mean over the 15 devices (per frame): a
                    heading reference common to all segments (posture
                    undistorted, the whole body turned by the mean)
knee hinge heading  the preset's take with the thigh and shank headings of
                    each leg made consistent across the knee
                    (:func:`knee_hinge_heading`, after Laidig et al. 2017):
                    a candidate host-side stage, measured here, not adopted
filter only         re-simulated with every sensor error, the clock error and
                    the mounting error zeroed, the device filter still
                    running: the filter's own dynamic error
no <term>           re-simulated with that term of the preset zeroed
=================== ===========================================================

Trackers: ``contact`` (default), ``ctkf``, ``lp`` through
``core.trackers.track_take``, and ``oracle`` (:func:`oracle_track`: the
truth picks the anchor, the take's posture moves the pelvis — what the
posture alone allows, whatever the tracker).

Reported per variant: the device orientation error (RMS heading and tilt over
all devices and frames, and the signed mean heading error of the leg devices
— the common part that rotates every step), and for each tracker the final
horizontal error as % of the horizontal path length, the final vertical error,
and the final error split along / across the true start→end chord (as % of
the chord).  ``rot`` is the signed angle (deg) from the true chord to the
estimated one: a heading bias ψ of the legs shows up as rot ≈ ψ and a
cross-track error ≈ ψ · chord.

    .venv/bin/python bench/bench_error_budget.py            # 4 clips x seed 0, ~3 min
    .venv/bin/python bench/bench_error_budget.py --full     # 4 clips x 3 seeds, ~9 min
    options: --presets consumer orient3  --seeds 0 1  --clips cmu16_15_walk ...
             --write  (rewrite the generated parts of docs/error-budget.md and
                       docs/error-budget-breakdown.md)
"""

from __future__ import annotations

import argparse
import datetime
import math
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import evaluate as E  # noqa: E402
from core import quat as Q  # noqa: E402
from core.body import SEGMENT_INDEX  # noqa: E402
from core.sim import simulate  # noqa: E402
from core.sim.presets import PRESETS  # noqa: E402
from core.take import GRAVITY, PELVIS, Take  # noqa: E402
from core.trackers import track_take  # noqa: E402

TRACKERS = ("contact", "ctkf", "lp", "oracle")
LEGS = [SEGMENT_INDEX[s] for s in ("thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r")]
DEFAULT_CLIPS = ("cmu16_15_walk", "cmu16_35_run", "dm_walk", "dm_long_walk1")


# ----------------------------------------------------------------- helpers
def twist_swing_z(q):
    """Split rotations ``q`` (..., 4) as ``q = twist ⊗ swing``: ``twist`` a
    rotation about world Z (heading), ``swing`` about a horizontal axis
    (tilt).  For a world-frame error ``q_err`` (``q_est = q_err ⊗ q_true``)
    the swing angle is exactly the angle between the estimated and the true
    gravity direction in the sensor frame, and the twist angle is the heading
    error.  Returns (twist, swing)."""
    q = Q.positive_w(Q.normalize(q))
    t = np.zeros_like(q)
    t[..., 0] = q[..., 0]
    t[..., 3] = q[..., 3]
    t = Q.normalize(t)  # w = z = 0 only for a 180° tilt: identity twist
    s = Q.mul(Q.conj(t), q)
    return t, s


def heading_angle(twist):
    """Signed heading angle (rad, about +Z, in (-π, π]) of a twist."""
    return 2.0 * np.arctan2(twist[..., 3], twist[..., 0])


def orientation_error(quat_est, quat_true):
    """Device orientation error of a take: ``q_err = q_est ⊗ conj(q_true)``
    (N, D, 4) and its heading (signed, rad) and tilt (rad) angles (N, D)."""
    e = Q.mul(Q.normalize(quat_est), Q.conj(quat_true))
    t, s = twist_swing_z(e)
    head = heading_angle(t)
    tilt = Q.angle_between(s, Q.IDENTITY)
    return e, t, s, head, tilt


def derived_take(base: Take, quat, mount, acc, name) -> Take:
    """A copy of ``base`` (frames, validity, truth) with other device
    quaternions, calibration mount and pelvis specific force."""
    cal = dict(base.calibration)
    cal["mount"] = np.asarray(mount, float)
    cal["method"] = f"error-budget variant: {name}"
    header = dict(base.header)
    header["error_budget_variant"] = name
    return Take(rate=base.rate, frame_index=base.frame_index.copy(), quat=quat, valid=base.valid.copy(),
                acc=acc, acc_valid=base.acc_valid.copy(), body=base.body, calibration=cal, header=header,
                truth=base.truth)


def world_to_sensor_acc(quat_pelvis, a_world):
    """Specific force (N, 3) the pelvis sensor with orientation
    ``quat_pelvis`` must read so that ``R f + g = a_world``."""
    return Q.rotate_inv(Q.normalize(quat_pelvis), a_world - GRAVITY)


def chord_split(pos, truth_pos):
    """Final error split along / across the true start→end chord.

    Returns (along m, cross m, chord m, rot rad): ``along`` the error's
    component along the chord (+ = overshoot), ``cross`` to its left (+Z ×
    chord), ``rot`` the signed angle from the true to the estimated chord."""
    c = truth_pos[-1, :2] - truth_pos[0, :2]
    ce = pos[-1, :2] - truth_pos[0, :2]
    L = float(np.linalg.norm(c))
    if L < 1e-6:
        return math.nan, math.nan, L, math.nan
    u = c / L
    v = np.array([-u[1], u[0]])
    err = pos[-1, :2] - truth_pos[-1, :2]
    rot = math.atan2(u[0] * ce[1] - u[1] * ce[0], float(u @ ce))
    return float(err @ u), float(err @ v), L, rot


def presets_variants(preset):
    """The single-term ablations of ``preset``: name → NoisePreset."""
    g, a, m = preset.gyr, preset.acc, preset.mag
    return {
        "no acc offset": replace(preset, acc=replace(a, bias=0.0, bias_rw=0.0)),
        "no acc cross-axis": replace(preset, acc=replace(a, cross_axis=0.0)),
        "no acc scale": replace(preset, acc=replace(a, scale=0.0)),
        "no acc offset+cross": replace(preset, acc=replace(a, bias=0.0, bias_rw=0.0, cross_axis=0.0)),
        "no acc noise": replace(preset, acc=replace(a, noise_density=0.0)),
        "no mag hard iron": replace(preset, mag=replace(m, bias=0.0)),
        "no mag noise": replace(preset, mag=replace(m, noise_rms=0.0)),
        "no mag scale+cross": replace(preset, mag=replace(m, scale=0.0, cross_axis=0.0)),
        "no gyro bias+noise": replace(preset, gyr=replace(g, bias=0.0, bias_rw=0.0, noise_density=0.0),
                                      g_sensitivity=0.0),
        "no gyro saturation": replace(preset, gyr=replace(g, range=math.inf)),
        "no mounting error": replace(preset, mount_error_deg=0.0),
        "no clock error": replace(preset, clock_ppm=0.0),
        "filter only": replace(preset, gyr=replace(g, **_NO_ERR), acc=replace(a, **_NO_ERR),
                               mag=replace(m, **_NO_ERR), g_sensitivity=0.0, mount_error_deg=0.0,
                               clock_ppm=0.0),
    }


#: Every error term of a :class:`core.sim.presets.SensorSpec` at zero.
_NO_ERR = dict(noise_density=0.0, noise_rms=0.0, bias=0.0, turn_on_bias=0.0, bias_rw=0.0, scale=0.0,
               cross_axis=0.0, range=math.inf, lsb=0.0)

#: Hinge-like joints whose flexion axis is the body's lateral axis at rest.
KNEES = (("thigh_l", "shank_l"), ("thigh_r", "shank_r"))


def knee_hinge_heading(seg_quat, body):
    """Per-frame heading corrections (N, 15), radians about world Z, that
    make the thigh and shank of each leg agree on the knee axis.

    A hinge's axis is one line in both segments (Laidig, Müller, Seel 2017,
    "Exploiting kinematic constraints to compensate magnetic disturbances
    when calculating joint angles of approximate hinge joints from
    orientation estimates of inertial sensors", ICORR): with the axis ``j``
    (the body's rest lateral axis, hip_l − hip_r) in each segment's frame,
    ``a = R_thigh j`` and ``b = R_shank j`` must coincide in the world, so a
    heading offset δ between the two devices is the rotation about Z that
    best takes ``b`` onto ``a`` over the take (closed form on the horizontal
    components).  Both segments are then turned to the mean of their two
    headings (δ/2 each way): the pair's common heading error stays."""
    SI = SEGMENT_INDEX
    seg_quat = np.asarray(seg_quat, float)
    n = seg_quat.shape[0]
    j = body.rest_joints()
    lat = j[SI["thigh_l"]] - j[SI["thigh_r"]]
    lat[2] = 0.0
    lat /= np.linalg.norm(lat)
    corr = np.zeros(seg_quat.shape[:2])
    for up, lo in KNEES:
        ax = [Q.rotate(seg_quat[:, SI[s]], np.broadcast_to(Q.rotate_inv(body.rest_quat[SI[s]], lat), (n, 3)))
              for s in (up, lo)]
        a, b = ax
        delta = math.atan2(float(np.sum(b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0])),
                           float(np.sum(b[:, 0] * a[:, 0] + b[:, 1] * a[:, 1])))
        corr[:, SI[up]] = -0.5 * delta
        corr[:, SI[lo]] = +0.5 * delta
    return corr


def variant_takes(full: Take, ideal: Take):
    """The variants built from a full-preset take and the ideal take of the
    same clip (see the module docstring): name → Take."""
    mount_true = ideal.calibration["mount"]
    q_true = ideal.quat
    e, tw, sw, head, _ = orientation_error(full.quat, q_true)
    q_head = Q.mul(tw, q_true)
    q_tilt = Q.mul(sw, q_true)
    # one heading error shared by all devices (their mean, per frame): what a
    # heading reference common to the segments would leave
    t_mean = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.mean(head, axis=1))[:, None, :]
    q_shared = Q.mul(t_mean, Q.mul(sw, q_true))
    a_true = ideal.pelvis_acc_world()
    rz_knee = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), knee_hinge_heading(full.segment_quat(), full.body))
    return {
        "acc only": derived_take(full, q_true, mount_true, full.acc, "acc only"),
        "orientation only": derived_take(full, full.quat, mount_true, ideal.acc, "orientation only"),
        "exact world acc": derived_take(full, full.quat, full.calibration["mount"],
                                        world_to_sensor_acc(full.quat[:, PELVIS], a_true), "exact world acc"),
        "heading only": derived_take(full, q_head, mount_true, ideal.acc, "heading only"),
        "tilt only": derived_take(full, q_tilt, mount_true, ideal.acc, "tilt only"),
        "shared heading": derived_take(full, q_shared, mount_true, ideal.acc, "shared heading"),
        "knee hinge heading": derived_take(full, Q.mul(rz_knee, full.quat), full.calibration["mount"], full.acc,
                                           "knee hinge heading"),
    }


def oracle_track(take: Take):
    """Horizontal pelvis path (N, 3) of the *oracle anchor* tracker
    (:func:`core.evaluate.anchor_oracle_track`: at every frame the anchor is
    the truth-contact point that moves least in the truth, the pelvis moves
    by minus its displacement in the take's posture, flights hold the last
    horizontal velocity; no accelerometer, z the true height).  On a take
    this measures what its *posture* alone allows; on the ideal take, the
    clip's own contact slip."""
    from core.evaluate import anchor_oracle_track

    return anchor_oracle_track(take).pos


def measure(take: Take, q_true, trackers=TRACKERS):
    """Orientation-error and tracker figures of one take (see docstring)."""
    _, _, _, head, tilt = orientation_error(take.quat, q_true)
    row = {
        "hd_rms": math.degrees(float(np.sqrt(np.mean(head ** 2)))),
        "tilt_rms": math.degrees(float(np.sqrt(np.mean(tilt ** 2)))),
        "leg_hd": math.degrees(float(np.mean(head[:, LEGS]))),
        "pel_tilt": math.degrees(float(np.sqrt(np.mean(tilt[:, PELVIS] ** 2)))),
        "dev_hd_mean": np.degrees(np.mean(head, axis=0)),
        "dev_hd_std": np.degrees(np.std(head, axis=0)),
        "dev_tilt_rms": np.degrees(np.sqrt(np.mean(tilt ** 2, axis=0))),
    }
    posture = take.posture()
    tp = take.truth.pelvis_pos
    for name in trackers:
        if name == "oracle":
            pos = oracle_track(take)
            eh = np.linalg.norm(pos[:, :2] - tp[:, :2], axis=1)
            dist = float(np.sum(np.linalg.norm(np.diff(tp[:, :2], axis=0), axis=1)))
            m = {"pct": 100 * float(eh[-1]) / dist, "final_v": math.nan, "dist": dist,
                 "rms_h": float(np.sqrt(np.mean(eh ** 2)))}
            res = None
        else:
            res = track_take(take, name)
            m = E.track_metrics(res, take.truth, posture)
            pos = np.asarray(res.pos)
        al, cr, L, rot = chord_split(pos, tp)
        row[name] = {"pct": m["pct"], "v": m["final_v"], "rms_h": m["rms_h"], "along": 100 * al / m["dist"],
                     "cross": 100 * cr / m["dist"],
                     "rot": math.degrees(rot), "dist": m["dist"], "chord": L,
                     "err": pos[-1, :2] - tp[-1, :2],
                     "u": (tp[-1, :2] - tp[0, :2]) / max(L, 1e-9)}
    return row


def add_vs_ideal(row, ideal_row, trackers=TRACKERS):
    """The error a variant adds to the ideal take's (same clip, tracker):
    ``Δe = e_variant − e_ideal`` (final horizontal error vectors), as % of
    the path length (``add``) and its components along / across the true
    chord, also as % of the path length (``add_along``, ``add_cross``,
    signed); ``add_rot`` the change of the chord rotation, degrees.  To
    first order the tracker is linear in small input errors, so Δe is the
    part of the final error caused by the error source, separated from the
    tracker's (and the clip's) own floor."""
    for t in trackers:
        d = row[t]["err"] - ideal_row[t]["err"]
        u = row[t]["u"]
        v = np.array([-u[1], u[0]])
        row[t]["add"] = 100 * float(np.linalg.norm(d)) / row[t]["dist"]
        row[t]["add_along"] = 100 * float(d @ u) / row[t]["dist"]
        row[t]["add_cross"] = 100 * float(d @ v) / row[t]["dist"]
        row[t]["add_rot"] = row[t]["rot"] - ideal_row[t]["rot"]


ORDER = ("ideal", "full", "acc only", "orientation only", "exact world acc", "heading only", "tilt only",
         "shared heading", "knee hinge heading", "filter only")


def run(presets, clips, seeds, trackers=TRACKERS, log=print):
    """All rows: list of dicts {preset, clip, seed, variant, **measure}."""
    specs = {s.name: s for s in E.CLIPS}
    rows = []
    for cname in clips:
        clip = E.load_clip(specs[cname])
        ideal = simulate(clip, "ideal", seed=0)
        r = measure(ideal, ideal.quat, trackers)
        for pname in presets:
            for seed in seeds:
                rows.append(dict(preset=pname, clip=cname, seed=seed, variant="ideal", **r))
        for pname in presets:
            preset = PRESETS[pname]
            for seed in seeds:
                t0 = time.perf_counter()
                full = simulate(clip, preset, seed=seed)
                takes = {"full": full, **variant_takes(full, ideal)}
                for vname, vp in presets_variants(preset).items():
                    takes[vname] = simulate(clip, vp, seed=seed)
                for vname, tk in takes.items():
                    rows.append(dict(preset=pname, clip=cname, seed=seed, variant=vname,
                                     **measure(tk, ideal.quat, trackers)))
                for row in rows:
                    if row["clip"] == cname and row["preset"] == pname and row["seed"] == seed:
                        add_vs_ideal(row, r, trackers)
                log(f"  {cname} {pname} seed {seed}: {len(takes)} variants, {time.perf_counter() - t0:.0f} s")
    return rows


def summarise(rows, trackers=TRACKERS):
    """Mean over seeds per (preset, variant, clip) and over clips too."""
    out = {}
    keys = sorted({(r["preset"], r["variant"]) for r in rows})
    for p, v in keys:
        sel = [r for r in rows if r["preset"] == p and r["variant"] == v]
        s = {k: float(np.mean([r[k] for r in sel])) for k in ("hd_rms", "tilt_rms", "pel_tilt")}
        s["leg_hd_abs"] = float(np.mean([abs(r["leg_hd"]) for r in sel]))
        for t in trackers:
            s[t] = {k: float(np.mean([abs(r[t][k]) if k in ("v", "cross", "rot") else r[t][k] for r in sel]))
                    for k in ("pct", "v", "along", "cross", "rot", "add")}
            s[t]["abs_add_cross"] = float(np.mean([abs(r[t]["add_cross"]) for r in sel]))
            s[t]["abs_add_along"] = float(np.mean([abs(r[t]["add_along"]) for r in sel]))
            s[t]["abs_along"] = float(np.mean([abs(r[t]["along"]) for r in sel]))
            s[t]["per_clip"] = {c: float(np.mean([r[t]["pct"] for r in sel if r["clip"] == c]))
                                for c in dict.fromkeys(r["clip"] for r in sel)}
            s[t]["add_clip"] = {c: float(np.mean([r[t]["add"] for r in sel if r["clip"] == c]))
                                for c in dict.fromkeys(r["clip"] for r in sel)}
        out[(p, v)] = s
    return out


def _order(variants):
    return [v for v in ORDER if v in variants] + sorted(v for v in variants if v not in ORDER)


def _c(x, fmt=".2f"):
    return "–" if x is None or not math.isfinite(x) else format(x, fmt)


def tables(summary, clips, trackers=TRACKERS):
    """Markdown tables, one per preset.  Tracker cells: final horizontal
    error % of distance, and in brackets the error added to the ideal
    take's (|Δe| % of distance, see :func:`add_vs_ideal`)."""
    lines = []
    for p in dict.fromkeys(k[0] for k in summary):
        vs = _order([v for (pp, v) in summary if pp == p])
        lines += [f"### {p}", "",
                  "| variant | heading RMS ° | tilt RMS ° | \\|leg heading bias\\| ° | "
                  + " | ".join(f"contact {c}" for c in clips)
                  + " | **contact mean** | \\|Δ cross\\| % | \\|Δ along\\| % | \\|vert\\| cm | "
                  + " | ".join(f"{t} mean" for t in trackers if t != "contact") + " |",
                  "|" + "---|" + "---:|" * (7 + len(clips) + len(trackers) - 1)]
        for v in vs:
            s = summary[(p, v)]
            c = s["contact"]
            lines.append(
                f"| {v} | {s['hd_rms']:.2f} | {s['tilt_rms']:.2f} | {s['leg_hd_abs']:.2f} | "
                + " | ".join(f"{_c(c['per_clip'].get(cl))} ({_c(c['add_clip'].get(cl))})" for cl in clips)
                + f" | **{c['pct']:.2f} ({c['add']:.2f})** | {c['abs_add_cross']:.2f} | {c['abs_add_along']:.2f} | "
                  f"{100 * c['v']:.1f} | "
                + " | ".join(f"{s[t]['pct']:.1f} ({s[t]['add']:.1f})" for t in trackers if t != "contact") + " |")
        lines.append("")
    return "\n".join(lines)


def correlation(rows, tracker="contact", variants=("heading only", "orientation only", "full")):
    """Per take: the leg devices' signed mean heading error (deg), the
    rotation the posture alone gives the track (the oracle anchor
    tracker's chord rotation minus the ideal take's, deg), the chord over
    path length, and the error the variant adds across / along the chord
    (% of path length, signed) for ``tracker``."""
    out = []
    for r in rows:
        if r["variant"] in variants:
            t = r[tracker]
            out.append(dict(preset=r["preset"], clip=r["clip"], seed=r["seed"], variant=r["variant"],
                            leg_hd=r["leg_hd"], post_rot=r["oracle"]["add_rot"], k=t["chord"] / t["dist"],
                            cross=t["add_cross"], along=t["add_along"], pct=t["pct"]))
    return out


def corr_table(corr):
    """A heading bias ψ turns the track about its start: the added error is
    ≈ ψ·chord across it, i.e. ``100·ψ·chord/path`` % of the path length."""
    lines = ["| preset | clip | seed | variant | leg heading bias ° | posture rotation ° | chord/path | "
             "predicted Δcross % (posture rot.) | Δ cross % | Δ along % | contact % |",
             "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for c in corr:
        pred = 100 * math.radians(c["post_rot"]) * c["k"]
        lines.append(f"| {c['preset']} | {c['clip']} | {c['seed']} | {c['variant']} | {c['leg_hd']:+.2f} | "
                     f"{c['post_rot']:+.2f} | {c['k']:.2f} | {pred:+.2f} | {c['cross']:+.2f} | "
                     f"{c['along']:+.2f} | {c['pct']:.2f} |")
    if len(corr) > 2:
        y = np.array([c["cross"] for c in corr])
        for lab, x in (("the leg heading bias", [100 * math.radians(c["leg_hd"]) * c["k"] for c in corr]),
                       ("the posture rotation", [100 * math.radians(c["post_rot"]) * c["k"] for c in corr])):
            x = np.asarray(x)
            rr = float(np.corrcoef(x, y)[0, 1]) if x.std() > 0 and y.std() > 0 else math.nan
            slope = float(x @ y / (x @ x)) if x @ x > 0 else math.nan
            lines.append(f"\nΔcross predicted from {lab} (100·ψ·chord/path) vs measured over {len(x)} takes: "
                         f"r = {_c(rr)}, least-squares slope {_c(slope)}.")
    return "\n".join(lines)


PER_CLIP = ("ideal", "full", "filter only", "acc only", "orientation only", "heading only", "tilt only", "shared heading",
            "knee hinge heading",
            "no acc offset+cross", "no gyro saturation")


def per_clip_table(rows, variants=PER_CLIP):
    """Per preset and clip (mean over seeds): the contact tracker's final
    error % of path length for the main variants, the oracle anchor
    tracker's for ideal and full, and the clip's chord / path length."""
    lines = []
    for p in dict.fromkeys(r["preset"] for r in rows):
        vs = [v for v in variants if any(r["variant"] == v and r["preset"] == p for r in rows)]
        lines += [f"**{p}** — contact tracker, % of path length (oracle anchor tracker in the last columns)", "",
                  "| clip | path m | chord/path | " + " | ".join(vs) + " | oracle ideal | oracle full | "
                  "RMS h cm ideal / full / heading only |",
                  "|---|" + "---:|" * (len(vs) + 5)]
        for c in dict.fromkeys(r["clip"] for r in rows):
            def mean(v, t="contact", k="pct"):
                x = [r[t][k] for r in rows if r["preset"] == p and r["clip"] == c and r["variant"] == v]
                return float(np.mean(x)) if x else math.nan
            lines.append(f"| {c} | {mean('ideal', k='dist'):.1f} | {mean('ideal', k='chord') / mean('ideal', k='dist'):.2f} | "
                         + " | ".join(_c(mean(v)) for v in vs)
                         + f" | {_c(mean('ideal', 'oracle'))} | {_c(mean('full', 'oracle'))} | "
                         + " / ".join(_c(100 * mean(v, k="rms_h"), ".0f") for v in ("ideal", "full", "heading only"))
                         + " |")
        lines.append("")
    return "\n".join(lines)


def device_table(rows, variant="full"):
    """Per preset and device (variant ``full``, over clips and seeds): the
    mean |constant heading bias| (the take's mean heading error), the mean
    within-take standard deviation of the heading error, and the tilt RMS,
    degrees."""
    from core.body import SEGMENTS

    lines = []
    for p in dict.fromkeys(r["preset"] for r in rows):
        sel = [r for r in rows if r["preset"] == p and r["variant"] == variant]
        if not sel:
            continue
        b = np.mean([np.abs(r["dev_hd_mean"]) for r in sel], axis=0)
        bmax = np.max([np.abs(r["dev_hd_mean"]) for r in sel], axis=0)
        sd = np.mean([r["dev_hd_std"] for r in sel], axis=0)
        tl = np.sqrt(np.mean([np.asarray(r["dev_tilt_rms"]) ** 2 for r in sel], axis=0))
        lines += [f"**{p}**, variant {variant}, {len(sel)} takes", "",
                  "| device | mean \\|heading bias\\| ° | max \\|heading bias\\| ° | heading std within take ° | "
                  "tilt RMS ° |", "|---|---:|---:|---:|---:|"]
        for d, name in enumerate(SEGMENTS):
            lines.append(f"| {name} | {b[d]:.1f} | {bmax[d]:.1f} | {sd[d]:.1f} | {tl[d]:.1f} |")
        lines.append("")
    return "\n".join(lines)


def _jsonable(rows):
    def conv(x):
        if isinstance(x, dict):
            return {k: conv(v) for k, v in x.items()}
        if isinstance(x, np.ndarray):
            return x.tolist()
        return x
    return [conv(r) for r in rows]


def _git(*args):
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10).stdout.strip()
    except Exception:
        return "?"


BEGIN = "<!-- BEGIN GENERATED (bench/bench_error_budget.py --write) -->"
END = "<!-- END GENERATED -->"
DOC = ROOT / "docs" / "error-budget.md"                    # the variant tables, per preset
DOC_BREAKDOWN = ROOT / "docs" / "error-budget-breakdown.md"  # per clip, per device, per take


def write_generated(doc: Path, block: str, title: str) -> None:
    """Put ``block`` between ``doc``'s generated-section markers, keeping
    the hand-written text around them (a new doc gets ``title``)."""
    old = doc.read_text(encoding="utf-8") if doc.exists() else f"# {title}\n\n{BEGIN}\n{END}\n"
    if BEGIN not in old:
        old += f"\n{BEGIN}\n{END}\n"
    pre, rest = old.split(BEGIN, 1)
    post = rest.split(END, 1)[1] if END in rest else ""
    doc.write_text(pre + BEGIN + "\n" + block + END + post, encoding="utf-8")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--full", action="store_true", help="3 seeds instead of 1 (~9 min)")
    ap.add_argument("--presets", nargs="+", default=["consumer", "orient3"], choices=sorted(PRESETS))
    ap.add_argument("--clips", nargs="+", default=None, choices=[c.name for c in E.CLIPS])
    ap.add_argument("--seeds", nargs="+", type=int, default=None)
    ap.add_argument("--write", action="store_true", help="rewrite the generated parts of docs/error-budget.md and docs/error-budget-breakdown.md")
    ap.add_argument("--json", default=None, help="also write every row (per take and variant) to this file")
    a = ap.parse_args(argv)
    clips = a.clips or DEFAULT_CLIPS
    seeds = a.seeds if a.seeds is not None else ([0, 1, 2] if a.full else [0])
    t0 = time.perf_counter()
    rows = run(a.presets, clips, seeds)
    el = time.perf_counter() - t0
    summ = summarise(rows)
    cmd = "bench/bench_error_budget.py " + " ".join(argv if argv is not None else sys.argv[1:])
    head = (f"Run {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, repository at "
            f"`{_git('log', '-1', '--format=%h %s')}`, {el:.0f} s: `.venv/bin/python {cmd.strip()}` — "
            f"clips {', '.join(clips)}; seeds {', '.join(map(str, seeds))}; means over seeds "
            f"(and clips where it says mean); |·| = mean of absolute values over takes.")
    text = (head + "\n\nCells: final horizontal error, % of the path length (in brackets: the error added to "
            "the ideal take's, |e − e_ideal| % of path length). Δ cross / Δ along: that added error's components "
            "across / along the true start→end chord, % of the path length (a loop's chord is short: a heading "
            "bias costs it little).\n\n" + tables(summ, clips))
    detail = (head + "\n\n## Per clip\n\n" + per_clip_table(rows)
              + "\n## Per device: constant heading bias vs its variation (full preset)\n\n" + device_table(rows)
              + "\n## Per take: leg heading bias vs the added cross-track error (contact tracker)\n\n"
              + corr_table(correlation(rows)) + "\n")
    print(text + "\n" + detail)
    if a.json:
        import json

        Path(a.json).write_text(json.dumps(_jsonable(rows), indent=1))
    if a.write:
        for doc, block, title in ((DOC, text, "Error budget"), (DOC_BREAKDOWN, detail, "Error budget by clip, device and take")):
            write_generated(doc, block, title)
            print(f"wrote {doc}")


if __name__ == "__main__":
    main()

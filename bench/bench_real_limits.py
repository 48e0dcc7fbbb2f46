"""What limits the tracker on the real NeuRA walk: inputs swapped for Vicon's.

The contact tracker is fed, on the scored window only (raw rows 1119–2073,
100 Hz), tracker inputs built from the reference instead of from the
importer, one source at a time, and scored like :mod:`bench.bench_real`
(:mod:`core.evaluate_real`):

* posture — ``vicon``: segment orientations of Vicon (``qRPV`` … ``qLFT``,
  re-expressed in the body model's segment axes by a constant per-segment
  rotation fitted to the marker geometry: thigh/shank long axis along
  hip→knee / knee→ankle, flexion axis the pelvis's left, stance foot flat);
  ``imu``: each unit's own orientation as the dataset re-expressed it in the
  Vicon world (``imu/*.csv`` ``ori``) times an oracle mount (the constant
  rotation that best maps it onto Vicon's segment, fitted on the whole
  window) — on-board orientations with a perfect calibration;
* body — ``builtin@H``: :meth:`core.body.BodyModel.builtin` at stature H;
  ``vicon``: the performer's segments measured on Vicon's joint positions
  (hip offsets from the pelvis marker, thigh, shank, ankle height, foot);
* pelvis acceleration: the pelvis unit's accelerometer rotated by its
  ``ori`` (Vicon world), gravity removed, ``--lag`` frames later (the unit's
  clock leads Vicon's by 2–3 frames, measured by gyro vs Vicon angular
  rate cross-correlation).

Then the imported take's own posture (``orient import`` as in
``bench_real``) in Vicon's world, with its errors removed one at a time:
each segment's mounting (the constant rotation ``M`` of
``q_vicon ≈ Y ⊗ q_take ⊗ M``, fitted on the window), each unit's world yaw
``Y`` as well; and the table of those fits (world yaw relative to the pelvis
unit — weakly determined for the pelvis itself, which mostly turns about the
vertical —, mounting error, residual RMS); and the body measured on Vicon
beside the built-in one.  The mounting error is split into its rotation
vector's components in the segment's axes (x left: sagittal tilt, y back:
frontal tilt, z up: twist about the long axis — for the pelvis and the
near-vertical thighs and shanks the twist is weakly told apart from the
unit's world yaw), and each residual into its part about the vertical and
the tilt.  Last, the standing leg inclination: the imported take tracked as
``bench_real`` does (its own world, the default tracker) with the thigh
and shank mounts turned by the sagittal (then also the frontal) component
of their fitted mounting error — what the N-pose's straight vertical legs
cost —, and by a population's standing inclination instead (Woodhull et
al. 1985, :func:`woodhull_tilts`).

Only lower-body points are contact candidates (as a sparse take).  The
tracker starts at Vicon's first position and velocity (``sigma_vel0`` 0.1,
as for simulated takes): the window begins at the first step.

    ORIENT_SHARED_DATA=/path/to/shared/data .venv/bin/python bench/bench_real_limits.py [--lag 2]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from core import evaluate_real as R  # noqa: E402
from core import quat as Q  # noqa: E402
from core.body import N_SEGMENTS, SEGMENT_INDEX, BodyModel  # noqa: E402
from core.calibration import average_quat  # noqa: E402
from core.take import GRAVITY  # noqa: E402

LOWER = ("pelvis", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r")
#: segment → (Vicon quaternion column, dataset imu/ file stem)
SOURCES = {"pelvis": ("qRPV", "Pelvis"), "thigh_l": ("qLTH", "L_UpLeg"), "thigh_r": ("qRTH", "R_UpLeg"),
           "shank_l": ("qLSK", "L_LowLeg"), "shank_r": ("qRSK", "R_LowLeg"),
           "foot_l": ("qLFT", "L_Foot"), "foot_r": ("qRFT", "R_Foot")}


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frames(x, z):
    """Rotation matrices (N, 3, 3) with columns x, y = z × x, z; x made ⟂ z."""
    z = _unit(z)
    x = _unit(x - np.sum(x * z, axis=-1, keepdims=True) * z)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def marker_frames(ref):
    """Body-model segment axes (N, 3, 3) per lower segment from Vicon's joint
    positions (x left, y back, z up at rest), and the frames where each is
    defined (the foot: its labelled stance)."""
    v = ref.vicon
    left = v["LFEP"] - v["RFEP"]
    up = np.tile([0.0, 0.0, 1.0], (len(left), 1))
    out = {"pelvis": (_frames(left, up), slice(None))}
    for s, S, j in (("l", "L", 0), ("r", "R", 1)):
        out[f"thigh_{s}"] = (_frames(left, v[S + "FEP"] - v[S + "FEO"]), slice(None))
        out[f"shank_{s}"] = (_frames(left, v[S + "FEO"] - v[S + "TIO"]), slice(None))
        fwd = v[S + "TOE"] - v[S + "TIO"]
        fwd[:, 2] = 0.0
        out[f"foot_{s}"] = (_frames(np.cross(up, fwd), up), ref.steps[:, j])
    return out


def vicon_segment_quats(ref):
    """(N, 15, 4) body-model segment orientations from Vicon's segment
    quaternions (constant per-segment axis change fitted on the marker
    frames); segments off the lower body follow the pelvis."""
    n = len(ref.times)
    q = np.tile(Q.IDENTITY, (n, N_SEGMENTS, 1)).astype(float)
    mf = marker_frames(ref)
    for seg in LOWER:
        qv = Q.normalize(ref.vicon[SOURCES[seg][0]])
        Rb, sel = mf[seg]
        c = average_quat(Q.mul(Q.conj(qv[sel]), Q.from_matrix(Rb[sel])))
        q[:, SEGMENT_INDEX[seg]] = Q.mul(qv, c[None])
    for seg in range(N_SEGMENTS):
        if seg not in [SEGMENT_INDEX[s] for s in LOWER]:
            q[:, seg] = q[:, 0]
    return Q.make_continuous(q, axis=0)


def imu_segment_quats(ref, data_dir, q_vicon, lag=0):
    """(N, 15, 4): each unit's ``ori`` (dataset's Vicon-world re-expression,
    ``lag`` frames later) times the oracle mount fitted against ``q_vicon``."""
    q = q_vicon.copy()
    for seg in LOWER:
        d = R.read_vicon_csv(Path(data_dir) / "imu" / f"S02-Trial-Walk-1-{SOURCES[seg][1]}.csv")
        qi = _shift(Q.normalize(d["ori"]), lag)
        m = average_quat(Q.mul(Q.conj(qi), q_vicon[:, SEGMENT_INDEX[seg]]))
        q[:, SEGMENT_INDEX[seg]] = Q.mul(qi, m[None])
    return Q.make_continuous(q, axis=0)


def _shift(a, lag):
    """``a[k + lag]`` (edge rows repeated)."""
    idx = np.clip(np.arange(len(a)) + lag, 0, len(a) - 1)
    return a[idx]


def pelvis_acc(data_dir, lag=0):
    d = R.read_vicon_csv(Path(data_dir) / "imu" / "S02-Trial-Walk-1-Pelvis.csv")
    a = Q.rotate(Q.normalize(d["ori"]), d["acc"]) + GRAVITY
    return _shift(a, lag)


def lower_only(body):
    """The body with only pelvis/leg points as contact candidates."""
    keep = np.isin(body.point_segment, [SEGMENT_INDEX[s] for s in LOWER])
    return BodyModel(body.offsets, body.rest_quat, [n for n, k in zip(body.point_names, keep) if k],
                     body.point_segment[keep], body.point_local[keep], body.end_local, body.name)


def vicon_body(ref, q_vicon):
    """The performer's lower body measured on Vicon: hip joints relative to
    the pelvis marker (pelvis axes, median), thigh and shank lengths
    (median joint distances), ankle height and toe (stance foot axes,
    median, sole at the floor z = 0); upper body from builtin(1.73)."""
    v = ref.vicon
    b0 = BodyModel.builtin(1.73)
    j = b0.rest_joints().copy()
    j -= j[0]
    ends = {k: np.asarray(x) - b0.rest_joints()[0] for k, x in b0.rest_ends().items()} if hasattr(b0, "rest_ends") else {}
    qp = q_vicon[:, 0]
    for s, S, col in (("l", "L", 0), ("r", "R", 1)):
        hip = np.median(Q.rotate_inv(qp, v[S + "FEP"] - ref.pelvis), axis=0)
        lt = np.median(np.linalg.norm(v[S + "FEP"] - v[S + "FEO"], axis=1))
        ls = np.median(np.linalg.norm(v[S + "FEO"] - v[S + "TIO"], axis=1))
        st = ref.steps[:, col]
        qf = q_vicon[st, SEGMENT_INDEX[f"foot_{s}"]]
        toe = np.median(Q.rotate_inv(qf, v[S + "TOE"][st] - v[S + "TIO"][st]), axis=0)
        ankle_h = np.median(v[S + "TIO"][st, 2])
        pelvis_h = np.median(ref.pelvis[:, 2])
        j[SEGMENT_INDEX[f"thigh_{s}"]] = hip
        j[SEGMENT_INDEX[f"shank_{s}"]] = hip - [0, 0, lt]
        j[SEGMENT_INDEX[f"foot_{s}"]] = hip - [0, 0, lt + ls]
        ends[f"foot_{s}"] = j[SEGMENT_INDEX[f"foot_{s}"]] + [toe[0], toe[1], -ankle_h]
        # put the floor under the measured leg: the pelvis height is what it is
        del pelvis_h
    return BodyModel.from_rest(j, None, ends, forward=(0, -1, 0), name="vicon")


def run(ref, data_dir, posture_src, body_src, lag, params=None):
    from core.trackers import make_tracker

    qv = vicon_segment_quats(ref)
    q = qv if posture_src == "vicon" else imu_segment_quats(ref, data_dir, qv, lag)
    body = vicon_body(ref, qv) if body_src == "vicon" else BodyModel.builtin(float(body_src.split("@")[1]))
    body = lower_only(body)
    posture = body.fk(q)
    acc = pelvis_acc(data_dir, lag)
    v0 = (ref.pelvis[5] - ref.pelvis[0]) / (5 / ref.rate)
    # the tracked point is the pelvis origin; Vicon's is PELV: start the tracker there
    trk = make_tracker("contact", body, ref.rate, start_pos=ref.pelvis[0], start_vel=v0, sigma_vel0=0.1,
                       **(params or {}))
    res = trk.run(posture, acc, 1.0 / ref.rate)
    return R.score_path(f"{posture_src} posture, {body_src} body", ref.times, res.pos, ref,
                        R.foot_contacts(res.contact_prob, body))


def _yawq(a):
    return np.array([np.cos(a / 2.0), 0.0, 0.0, np.sin(a / 2.0)])


def fit_world_and_mount(q_take, q_ref, step_deg=0.5):
    """``(yaw rad, mount (4,), residual rms deg)``: the world yaw ``Y`` and
    right-hand rotation ``M`` with ``q_ref ≈ Y ⊗ q_take ⊗ M`` (grid over the
    yaw, ``M`` the chordal mean for each), for (N, 4) orientations."""
    best = None
    for a in np.radians(np.arange(-180.0, 180.0, step_deg)):
        ya = Q.mul(_yawq(a)[None], q_take)
        m = average_quat(Q.mul(Q.conj(ya), q_ref))
        err = np.degrees(Q.angle_between(Q.mul(ya, m[None]), q_ref))
        c = float(np.mean(err ** 2))
        if best is None or c < best[0]:
            best = (c, a, m)
    return best[1], best[2], float(np.sqrt(best[0]))


def imported_take(data_dir, **kw):
    """The recording imported as ``bench_real`` does (``orient import``)."""
    import tempfile

    import bench_real
    from core.takefile import read_take

    with tempfile.TemporaryDirectory() as tmp:
        return read_take(bench_real.import_take(Path(tmp) / "walk.otake", data_dir, **kw))


def take_in_vicon(take, ref, qv, lag=2):
    """The take's lower-body segment orientations on the window (IMU ``lag``
    frames after Vicon), and per segment the fit of :func:`fit_world_and_mount`
    against Vicon's: ``(q (N, 15, 4) in Vicon's world by the pelvis's yaw,
    {seg: (yaw, mount, rms)})``."""
    a = ref.window[0] + lag
    qt = take.segment_quat()[a:a + len(ref.times)]
    fits = {seg: fit_world_and_mount(qt[:, SEGMENT_INDEX[seg]], qv[:, SEGMENT_INDEX[seg]]) for seg in LOWER}
    yp = _yawq(fits["pelvis"][0])
    q = qv.copy()
    for seg in LOWER:
        q[:, SEGMENT_INDEX[seg]] = Q.mul(yp[None], qt[:, SEGMENT_INDEX[seg]])
    return q, fits


def decompose(ref, data_dir, lag=2, params=None):
    """Scores of the contact tracker (Vicon world, measured body) with the
    imported take's posture as it is, with each segment's mounting error
    removed, with each unit's world yaw too, and with Vicon's posture."""
    qv = vicon_segment_quats(ref)
    take = imported_take(data_dir)
    q_as, fits = take_in_vicon(take, ref, qv, lag)
    q_mount = q_as.copy()
    q_world = q_as.copy()
    yp = _yawq(fits["pelvis"][0])
    for seg in LOWER:
        i = SEGMENT_INDEX[seg]
        y, m, _ = fits[seg]
        q_mount[:, i] = Q.mul(q_as[:, i], m[None])
        q_world[:, i] = Q.mul(Q.mul(_yawq(y)[None], Q.mul(Q.conj(yp)[None], q_as[:, i])), m[None])
    rows = []
    for label, q in (("imported posture", q_as), ("+ mounts fitted to Vicon", q_mount),
                     ("+ unit world yaws fitted to Vicon", q_world), ("Vicon posture", qv)):
        rows.append(_track(ref, data_dir, q, "vicon", lag, params, label))
    return rows, fits, take, qv


def _track(ref, data_dir, q, body_src, lag, params, label):
    from core.trackers import make_tracker

    qv = vicon_segment_quats(ref)
    body = vicon_body(ref, qv) if body_src == "vicon" else BodyModel.builtin(float(body_src.split("@")[1]))
    body = lower_only(body)
    v0 = (ref.pelvis[5] - ref.pelvis[0]) / (5 / ref.rate)
    trk = make_tracker("contact", body, ref.rate, start_pos=ref.pelvis[0], start_vel=v0, sigma_vel0=0.1,
                       **(params or {}))
    res = trk.run(body.fk(q), pelvis_acc(data_dir, lag), 1.0 / ref.rate)
    return R.score_path(label, ref.times, res.pos, ref, R.foot_contacts(res.contact_prob, body))


def error_axes_deg(m):
    """The mounting error ``M`` (4,) as its rotation vector (3,) in degrees,
    in the segment's axes: x (left) sagittal tilt, y (back) frontal tilt,
    z (up) twist."""
    return np.degrees(Q.to_rotvec(Q.positive_w(np.asarray(m, float))))


def residual_split_deg(q_est, q_ref):
    """``(about the vertical, tilt)`` RMS degrees of the world-frame error
    ``q_ref ⊗ q_est⁻¹`` (N, 4), split swing–twist about world Z."""
    e = Q.positive_w(Q.mul(q_ref, Q.conj(q_est)))
    yaw = 2.0 * np.arctan2(e[:, 3], e[:, 0])
    tw = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=-1)
    tilt = Q.angle_between(Q.mul(e, Q.conj(tw)), np.array([1.0, 0.0, 0.0, 0.0])[None])
    return float(np.degrees(np.sqrt(np.mean(yaw ** 2)))), float(np.degrees(np.sqrt(np.mean(tilt ** 2))))


#: How people stand, seen from the side (Woodhull, Maltrud & Mello, "Alignment
#: of the human body in standing", Eur. J. Appl. Physiol. 54(1), 1985; 15
#: adults): knee 3.8 cm and hip 6.2 cm in front of the ankle joint (m).
WOODHULL_KNEE_M, WOODHULL_HIP_M = 0.038, 0.062


def woodhull_tilts(body):
    """``{segment: rotation vector (3,)}``: each thigh's and shank's forward
    inclination (about its left axis, radians) of a person standing as
    :data:`WOODHULL_KNEE_M` / :data:`WOODHULL_HIP_M` say, with ``body``'s lengths."""
    j = body.rest_joints()
    out = {}
    for s in ("l", "r"):
        th, sh, ft = (SEGMENT_INDEX[f"{k}_{s}"] for k in ("thigh", "shank", "foot"))
        out[f"shank_{s}"] = np.array([np.arcsin(WOODHULL_KNEE_M / np.linalg.norm(j[ft] - j[sh])), 0.0, 0.0])
        out[f"thigh_{s}"] = np.array([np.arcsin((WOODHULL_HIP_M - WOODHULL_KNEE_M) / np.linalg.norm(j[sh] - j[th])),
                                      0.0, 0.0])
    return out


def leg_tilt_corrected(take, fits, axes=(0,), tilts=None):
    """A copy of ``take`` whose thigh and shank mounts are turned by the
    ``axes`` components (0 sagittal, 1 frontal) of their fitted mounting
    error (:func:`fit_world_and_mount`) — or by ``tilts`` ``{segment:
    rotation vector (3,) rad}`` when given: ``q_seg ← q_seg ⊗ R`` with ``R``
    the rotation vector of those components, i.e. ``mount ← R⁻¹ ⊗ mount``."""
    import copy

    out = copy.deepcopy(take)
    mount = out.calibration["mount"]
    for seg in ("thigh_l", "shank_l", "thigh_r", "shank_r"):
        rv = np.zeros(3)
        full = Q.to_rotvec(Q.positive_w(fits[seg][1])) if tilts is None else np.asarray(tilts[seg], float)
        rv[list(axes)] = full[list(axes)]
        i = SEGMENT_INDEX[seg]
        mount[i] = Q.positive_w(Q.mul(Q.conj(Q.from_rotvec(rv)), mount[i]))
    return out


def main(argv=None):
    from core.trackers import parse_tracker_params

    ap = argparse.ArgumentParser(description="tracker limits on the NeuRA walk")
    ap.add_argument("--data", help="the neura_s02_walk folder")
    ap.add_argument("--lag", type=int, default=2, help="IMU frames after Vicon's (default 2)")
    ap.add_argument("--tracker-param", action="append", default=[])
    args = ap.parse_args(argv)
    from core.evaluate import DEFAULT_DATA

    d = Path(args.data) if args.data else DEFAULT_DATA / R.NEURA_DIR
    ref = R.load_neura_reference(d)
    params = parse_tracker_params(args.tracker_param)
    import bench_real

    rows = []
    for posture in ("vicon", "imu"):
        for body in ("builtin@1.73", "vicon"):
            rows.append(run(ref, d, posture, body, args.lag, params))
    print("## Vicon's posture or the dataset's unit orientations (oracle mounts)\n")
    print(bench_real.markdown_table(rows))
    rows, fits, take, qv = decompose(ref, d, args.lag, params)
    print("\n## The imported take's posture, its errors removed one by one (measured body)\n")
    print(bench_real.markdown_table(rows))
    print("\n## The imported take's segment orientations vs Vicon's\n")
    print("| segment | unit world yaw vs pelvis unit (°) | mounting error (°) | sagittal / frontal / twist (°) "
          "| residual RMS (°) | residual about the vertical / tilt (°) |")
    print("|---|---:|---:|---:|---:|---:|")
    a = ref.window[0] + args.lag
    qt = take.segment_quat()[a:a + len(ref.times)]
    for seg, (y, m, rms) in fits.items():
        i = SEGMENT_INDEX[seg]
        dy = (np.degrees(y - fits["pelvis"][0]) + 180) % 360 - 180
        ex = error_axes_deg(m)
        rz, rt = residual_split_deg(Q.mul(Q.mul(_yawq(y)[None], qt[:, i]), m[None]), qv[:, i])
        print(f"| {seg} | {dy:+.1f} | {np.degrees(2 * np.arccos(min(1.0, abs(m[0])))):.1f} | "
              f"{ex[0]:+.1f} / {ex[1]:+.1f} / {ex[2]:+.1f} | {rms:.1f} | {rz:.1f} / {rt:.1f} |")
    print("\n## Standing leg inclination: thigh and shank mounts turned by their fitted tilt "
          "(imported take, its own world, default tracker)\n")
    srows = []
    pop = woodhull_tilts(take.body)
    for label, axes, tilts in (("imported take", (), None), ("+ sagittal tilt from Vicon", (0,), None),
                               ("+ sagittal and frontal tilt from Vicon", (0, 1), None),
                               ("+ population standing inclination (Woodhull 1985: thigh "
                                f"{np.degrees(pop['thigh_l'][0]):.1f}°, shank {np.degrees(pop['shank_l'][0]):.1f}°)",
                                (0,), pop)):
        s = bench_real.score_take(leg_tilt_corrected(take, fits, axes, tilts) if axes else take, ref,
                                  [r for r in bench_real.RUNS if r[0] == "contact"])[0]
        s.name = label
        srows.append(s)
    print(bench_real.markdown_table(srows))
    print("\n## Body: measured on Vicon vs the built-in body at 1.73 m\n")
    print(bench_real.measured_body_toml(ref))
    from core.body_dimensions import dimensions_for_height

    print({k: round(v, 4) for k, v in dimensions_for_height(1.73).items()
           if k in ("thigh", "shank", "hip_width", "ankle_height", "foot", "pelvis_height")})


if __name__ == "__main__":
    main()

"""``orient import``: real recordings into takes, sparse takes, calibration
from the standing start (docs/import.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core import quat as Q
from core.body import SEGMENTS
from core.errors import OrientInputError
from core.importer import import_recording
from core.placement import write_placement
from core.takefile import read_take, write_take

from conftest import shared_path

ROOT = Path(__file__).resolve().parents[1]
NEURA = ("real_imu", "neura_s02_walk")
#: Placement of the NeuRA units (data README, checked against its imu/ files);
#: the two units near the ankles (00B40BA5, 00B40C35) are left out.
NEURA_PLACEMENT = {
    "00B40B91": "pelvis", "00B40C45": "thigh_l", "00B40C3C": "thigh_r", "00B40C44": "shank_l",
    "00B40C47": "shank_r", "00B40C55": "foot_l", "00B40C48": "foot_r",
}
#: The Vicon window of the dataset: raw rows 1119–2073 (100 Hz).
WINDOW = (1119, 2073)


def _orient(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


def _vicon():
    v = np.genfromtxt(shared_path(*NEURA, "vicon", "S02-Trial-Walk-1.csv"), delimiter=",", skip_header=6)
    return v


@pytest.fixture(scope="module")
def neura_files():
    return sorted(shared_path(*NEURA, "rawimu").glob("*.txt"))


@pytest.fixture(scope="module")
def neura_placement(tmp_path_factory):
    p = tmp_path_factory.mktemp("neura") / "PLACEMENT.toml"
    write_placement(p, NEURA_PLACEMENT)
    return p


def test_neura_import_then_track_walks_the_vicon_distance(neura_files, neura_placement, tmp_path):
    """The lower-body take tracks through ``orient track``; over the Vicon
    window the pelvis path's horizontal length is within 5 % of Vicon's."""
    out = tmp_path / "neura.otake"
    r = _orient("import", *neura_files, "--placement", neura_placement, "-o", out)
    assert r.returncode == 0, r.stderr
    take = read_take(out)
    assert take.rate == 100.0 and take.n_frames == 2503
    assert list(take.measured) == [s in NEURA_PLACEMENT.values() for s in SEGMENTS]
    assert take.valid[:, take.measured].all() and not take.valid[:, ~take.measured].any()
    s0, s1 = take.calibration["window_s"]
    assert s0 < 0.5 and 8.0 < s1 < 11.2          # the performer stands ~10 s before walking
    info = _orient("info", out)
    assert info.returncode == 0 and "not measured  chest, head" in info.stdout
    track = tmp_path / "track.csv"
    r = _orient("track", out, "-o", track)
    assert r.returncode == 0, r.stderr
    d = np.loadtxt(track, delimiter=",", skiprows=1)
    w = slice(*WINDOW)
    ours = np.linalg.norm(np.diff(d[w, 1:3], axis=0), axis=1).sum()
    vic = _vicon()
    truth = np.linalg.norm(np.diff(vic[:, :2], axis=0), axis=1).sum()
    assert 7.5 < truth < 8.0
    assert abs(ours - truth) < 0.05 * truth, (ours, truth)
    # standing: the pelvis stays put while the performer stands
    assert np.linalg.norm(d[int(s1 * 100) - 1, 1:3] - d[0, 1:3]) < 0.1


def test_neura_filter_orientation_and_resampling(neura_files, neura_placement):
    """``--orientation filter`` runs Orient's device filter on the raw
    samples; ``--rate`` resamples onto the take's rate (time axis kept)."""
    onboard = import_recording(neura_files, neura_placement)
    filt = import_recording(neura_files, neura_placement, orientation="filter")
    assert filt.header["orientation"] == "filter" and filt.n_frames == onboard.n_frames
    # both give the same knee motion up to a few degrees of mounting/heading: the
    # relative thigh→shank rotation angle over the walk agrees
    def knee(t):
        q = t.segment_quat()
        return np.degrees(Q.angle_between(q[:, SEGMENTS.index("thigh_r")], q[:, SEGMENTS.index("shank_r")]))
    k_on, k_f = knee(onboard)[WINDOW[0]:WINDOW[1]], knee(filt)[WINDOW[0]:WINDOW[1]]
    assert k_on.max() > 45                                  # a real walk: the knee flexes
    assert np.sqrt(np.mean((k_on - k_f) ** 2)) < 6.0
    r60 = import_recording(neura_files, neura_placement, rate=60.0)
    assert r60.rate == 60.0 and abs(r60.duration - onboard.duration) < 1 / 60
    q100 = onboard.segment_quat()
    q60 = r60.segment_quat()
    i = np.round(r60.times * 100).astype(int)
    err = np.degrees(Q.angle_between(q60, q100[i]))[:, onboard.measured]
    assert np.percentile(err, 99) < 3.0  # same motion; the 60 Hz mounts come from the resampled standing


def test_mt_manager_missing_samples_are_invalid_and_bridged(neura_files, neura_placement, tmp_path):
    """Samples absent from a unit's export (a gap in its packet counter)
    become invalid samples of that unit; the take bridges them."""
    files = []
    for f in neura_files:
        lines = f.read_text().splitlines(keepends=True)
        if "00B40C45" in f.name:              # thigh_l: drop 4 samples at raw rows 1500-1503
            lines = lines[:6 + 1500] + lines[6 + 1504:]
        if "00B40B91" in f.name:              # pelvis: its last 10 samples
            lines = lines[:-10]
        if "00B40C48" in f.name:              # foot_r: starts 5 samples late
            lines = lines[:6] + lines[6 + 5:]
        p = tmp_path / f.name
        p.write_text("".join(lines))
        files.append(p)
    take = import_recording(files, neura_placement)
    th, pel = SEGMENTS.index("thigh_l"), SEGMENTS.index("pelvis")
    assert take.n_frames == 2503                          # the recording's time axis
    assert np.flatnonzero(~take.valid[:, th]).tolist() == [1500, 1501, 1502, 1503]
    assert not take.valid[-10:, pel].any() and not take.acc_valid[-10:].any()
    ft = SEGMENTS.index("foot_r")
    assert np.flatnonzero(~take.valid[:, ft]).tolist() == [0, 1, 2, 3, 4]
    full = import_recording(neura_files, neura_placement)
    # aligned by the packet counter: the late unit's samples sit on their own frames
    assert np.allclose(take.quat[5:, ft], full.quat[5:, ft])
    q, qf = take.segment_quat(), full.segment_quat()
    e = np.degrees(Q.angle_between(q[1495:1510, th], qf[1495:1510, th]))
    assert e.max() < 2.0                                  # slerped across the 4-sample gap


def test_mvnx_sensor_data_matches_mvnx_segments(tmp_path):
    """The sensor orientations of an MVNX file, with constant mounts fitted
    on its first 0.5 s, follow MVN's own segment orientations (parsed here
    independently) within a few degrees over the rest of the clip — while
    the head and arms turn at up to ~280 °/s."""
    import xml.etree.ElementTree as ET

    from core.calibration import average_quat

    path = shared_path("xsens", "test_mocap.mvnx")
    mapping = {"Pelvis": "pelvis", "T8": "chest", "Head": "head", "LeftUpperArm": "upperarm_l",
               "LeftForeArm": "forearm_l", "LeftHand": "hand_l", "RightUpperArm": "upperarm_r",
               "RightForeArm": "forearm_r", "RightHand": "hand_r"}
    pp = tmp_path / "PLACEMENT.toml"
    write_placement(pp, mapping)
    take = import_recording([path], pp, calibrate=False)
    assert take.rate == 60.0 and take.n_frames == 112
    assert sorted(take.header["ignored_units"]) == ["LeftShoulder", "RightShoulder"]
    assert take.unmeasured_segments == ["thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r"]
    # specific force rebuilt from the free acceleration: |f| ≈ g for a near-still pelvis
    assert abs(np.linalg.norm(take.acc, axis=1).mean() - 9.81) < 0.2
    ns = "{http://www.xsens.com/mvn/mvnx}"
    sub = ET.parse(path).getroot().find(ns + "subject")
    labels = [s.get("label") for s in sub.find(ns + "segments")]
    frames = [f for f in sub.find(ns + "frames") if f.get("type") == "normal"]
    seg_q = np.array([np.array(f.find(ns + "orientation").text.split(), float).reshape(-1, 4) for f in frames])
    fit = slice(0, 30)
    mounts = take.calibration["mount"].copy()
    for label, seg in mapping.items():
        s = SEGMENTS.index(seg)
        qs = seg_q[:, labels.index(label)]
        mounts[s] = average_quat(Q.mul(Q.conj(qs[fit]), take.quat[fit, s]))
    take.calibration["mount"] = mounts
    ours = take.segment_quat()
    for label, seg in mapping.items():
        e = np.degrees(Q.angle_between(ours[30:, SEGMENTS.index(seg)], seg_q[30:, labels.index(label)]))
        assert e.max() < 3.0, (label, e.max())
    spin = np.degrees(Q.angle_between(take.quat[0, SEGMENTS.index("hand_l")], take.quat[:, SEGMENTS.index("hand_l")]))
    assert spin.max() > 30                                  # the check is not on a still clip


# ------------------------------------------------------------------ generic CSV
def _analytic_units(tmp_path, rate=50.0, seconds=6.0):
    """Three units turning about known axes at known rates after 2 s still:
    orientation q(t) = exp(½ ω t), specific force Rᵀ (0, 0, g), gyro ω."""
    from core.recording.csv_unit import write_unit_csv

    t = np.arange(int(seconds * rate)) / rate + 100.0          # any clock origin
    out = {}
    for name, axis, speed in (("hips", (0, 0, 1), 0.5), ("lthigh", (1, 0, 0), 1.0), ("rthigh", (0, 1, 0), -0.7)):
        ang = speed * np.clip(t - 102.0, 0, None)
        q = Q.from_axis_angle(np.broadcast_to(np.asarray(axis, float), (len(t), 3)), ang)
        f = Q.rotate_inv(q, np.broadcast_to([0.0, 0.0, 9.80665], (len(t), 3)))
        w = np.where((t >= 102.0)[:, None], np.asarray(axis, float) * speed, 0.0)
        m = Q.rotate_inv(q, np.broadcast_to([20.0, 0.0, -40.0], (len(t), 3)))
        write_unit_csv(tmp_path / f"{name}.csv", t, q, f, w, m)
        out[name] = q
    return t, out


def test_csv_round_trip(tmp_path):
    """Units written in the generic CSV come back as written: orientations,
    specific force, time axis (t = 0 at the first sample), one take row per
    sample; the take file round-trips ``measured``."""
    t, q_true = _analytic_units(tmp_path)
    pp = tmp_path / "PLACEMENT.toml"
    write_placement(pp, {"hips": "pelvis", "lthigh": "thigh_l", "rthigh": "thigh_r"})
    take = import_recording(sorted(tmp_path.glob("*.csv")), pp, calibrate_from=(0.2, 1.8), facing=-90.0)
    assert take.rate == 50.0 and take.n_frames == len(t)
    assert np.allclose(take.times, t - t[0])
    for name, seg in (("hips", "pelvis"), ("lthigh", "thigh_l"), ("rthigh", "thigh_r")):
        s = SEGMENTS.index(seg)
        assert np.degrees(Q.angle_between(take.quat[:, s], q_true[name])).max() < 1e-4
    assert np.allclose(np.linalg.norm(take.acc, axis=1), 9.80665, atol=1e-5)
    assert np.allclose(take.raw.gyr[-1, SEGMENTS.index("thigh_l")], [1.0, 0, 0], atol=1e-6)
    out = tmp_path / "t.otake"
    write_take(out, take)
    back = read_take(out)
    assert list(back.measured) == list(take.measured) and back.measured.sum() == 3
    assert back.header["units"] == {"pelvis": "hips", "thigh_l": "lthigh", "thigh_r": "rthigh"}
    # unmeasured segments hold their rest pose relative to their parent
    seg = back.segment_quat()
    rel = Q.mul(Q.conj(seg[:, SEGMENTS.index("pelvis")]), seg[:, SEGMENTS.index("chest")])
    assert np.degrees(Q.angle_between(rel, Q.IDENTITY)).max() < 1e-3
    rel = Q.mul(Q.conj(seg[:, SEGMENTS.index("thigh_l")]), seg[:, SEGMENTS.index("foot_l")])
    assert np.degrees(Q.angle_between(rel, Q.IDENTITY)).max() < 1e-3
    # contact candidates only on measured segments
    assert set(back.body.point_segment.tolist()) <= {SEGMENTS.index(s) for s in ("pelvis", "thigh_l", "thigh_r")}


def test_old_takes_read_as_all_measured():
    take = read_take(ROOT / "sample_data" / "walk.otake")
    assert take.measured.all() and take.unmeasured_segments == []


def test_unit_csv_writer_text_and_exact_round_trip(tmp_path):
    """``write_unit_csv`` writes the shortest round-trip decimal of each
    value and an empty cell for NaN or inf (text checked by hand), and
    ``read_unit_csv`` gives every written value back exactly."""
    from core.recording.csv_unit import read_unit_csv, write_unit_csv

    p = tmp_path / "u.csv"
    write_unit_csv(p, [0.0, 0.02], quat=[[1, 0, 0, 0], [0.5, 0.5, 0.5, 0.5]],
                   acc=[[0.1, np.nan, 9.81], [1e-300, -2.5, np.inf]])
    assert p.read_text() == ("time,qw,qx,qy,qz,ax,ay,az\n0.0,1.0,0.0,0.0,0.0,0.1,,9.81\n"
                             "0.02,0.5,0.5,0.5,0.5,1e-300,-2.5,\n")
    rng = np.random.default_rng(3)
    n = 2000
    t = 1.7e9 + np.arange(n) / 100.0
    q, a, g, m = (rng.normal(size=(n, k)) * s for k, s in ((4, 1.0), (3, 9.0), (3, 3.0), (3, 40.0)))
    a[5] = np.nan
    m[:, 2] = np.nan
    write_unit_csv(p, t, q, a, g, m)
    u = read_unit_csv(p)
    assert u.n_samples == n
    for got, want in ((u.quat, q), (u.acc, a), (u.gyr, g), (u.mag, m)):
        np.testing.assert_array_equal(got, want)           # NaN where written empty
    assert u.meta["time_origin_s"] == t[0]


def test_csv_missing_rows_are_invalid_samples(tmp_path):
    _analytic_units(tmp_path)
    p = tmp_path / "lthigh.csv"
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines[:101] + lines[104:]))     # samples 100-102 missing
    pp = tmp_path / "PLACEMENT.toml"
    write_placement(pp, {"hips": "pelvis", "lthigh": "thigh_l"})
    take = import_recording(sorted(tmp_path.glob("*.csv")), pp, calibrate_from=(0.2, 1.8), facing=0.0)
    assert np.flatnonzero(~take.valid[:, SEGMENTS.index("thigh_l")]).tolist() == [100, 101, 102]
    assert take.header["ignored_units"] == ["rthigh"]


@pytest.mark.parametrize("text, where, expected", [
    ("hello world\n1,2,3\n", "line 1", "an Xsens MT Manager export"),
    ("time,qw,qx,qy,qz,ax,ay\n0,1,0,0,0,0,0\n", "line 1", "all of ax, ay, az"),
    ("time,qw,qx,qy,qz,ax,ay,az\n0,1,0,0,0,0,0,9.8\n0.02,1,0,0,0,0,0\n", "line 3", "8 comma-separated values"),
    ("time,qw,qx,qy,qz,ax,ay,az\n0,1,0,0,0,0,0,9.8\n0.02,1,0,0,0,0,0,9.8\n0.01,1,0,0,0,0,0,9.8\n",
     "line 4", "a time after 0.02 s"),
    ("time,qw,qx,qy,qz,ax,ay,az\nx,1,0,0,0,0,0,9.8\n0.02,1,0,0,0,0,0,9.8\n", "line 2", "a time in seconds"),
    ("time,ax,ay,az\n0,0,0,9.8\n0.02,0,0,9.8\n", "line 1", "quaternion columns"),
    ("// Update Rate: 100.0Hz\nPacketCounter,Acc_X,Acc_Y,Acc_Z\n1,0,0,9.8\n", "line 2", "Quat_q0..Quat_q3"),
    ("// Update Rate: 100.0Hz\nPacketCounter,Quat_q0,Quat_q1,Quat_q2,Quat_q3\n1,1,0,0,0\n2,1,0\n", "line 4",
     "5 comma-separated values"),
    ("// Update Rate: 100.0Hz\nPacketCounter,Quat_q0,Quat_q1,Quat_q2,Quat_q3\n1,1,0,0,0\n,1,0,0,0\n", "line 4",
     "a packet counter"),
])
def test_unit_file_errors_name_file_position_and_expectation(tmp_path, text, where, expected):
    from core.recording import read_units

    p = tmp_path / "u1.csv"
    p.write_text(text)
    with pytest.raises(OrientInputError) as exc:
        read_units([p])
    msg = str(exc.value)
    assert str(p) in msg and where in msg and expected in msg, msg


def test_import_command_errors_are_one_line(tmp_path):
    _analytic_units(tmp_path)
    pp = tmp_path / "PLACEMENT.toml"
    write_placement(pp, {"hips": "pelvis", "nosuch": "thigh_l"})
    r = _orient("import", tmp_path / "hips.csv", tmp_path / "lthigh.csv", "--placement", pp, "-o", tmp_path / "x.otake")
    assert r.returncode == 2 and "unit nosuch" in r.stderr and "Traceback" not in r.stderr
    write_placement(pp, {"lthigh": "thigh_l"})
    r = _orient("import", tmp_path / "lthigh.csv", "--placement", pp, "-o", tmp_path / "x.otake")
    assert r.returncode == 2 and "a unit on the pelvis" in r.stderr
    write_placement(pp, {"hips": "pelvis", "lthigh": "thigh_l"})
    r = _orient("import", tmp_path / "hips.csv", tmp_path / "lthigh.csv", "--placement", pp,
                "--calibrate-from", "3:1", "-o", tmp_path / "x.otake")
    assert r.returncode == 2 and "--calibrate-from" in r.stderr
    r = _orient("import", tmp_path / "hips.csv", tmp_path / "lthigh.csv", "--placement", pp, "--height", "17",
                "-o", tmp_path / "x.otake")
    assert r.returncode == 2 and "--height" in r.stderr
    # the analytic units never step: no facing from the first steps (needs a thigh and its shank)
    r = _orient("import", tmp_path / "hips.csv", tmp_path / "lthigh.csv", "--placement", pp, "-o", tmp_path / "x.otake")
    assert r.returncode == 2 and "a thigh and a shank" in r.stderr and not (tmp_path / "x.otake").exists()


# ------------------------------------------------------ calibration from the recording
@pytest.mark.parametrize("facing_deg", [0.0, 37.0, -120.0, 175.0])
def test_standing_calibration_recovers_mounts_and_facing(facing_deg):
    """A synthetic lower body (known segment orientations, random sensor
    mounts) stands 2 s then walks (hip ±23°, knee 0–57°, 1 Hz) while facing
    ``facing_deg`` from the model's rest facing: the standing window is
    found, the facing comes from the knee flexion, and the calibrated
    segment orientations equal the true ones."""
    from core.body import BodyModel
    from core.calibration import calibrate_standing
    from core.take import Take

    rng = np.random.default_rng(7)
    rate = 100.0
    t = np.arange(int(5.0 * rate)) / rate
    walk = np.clip(t - 2.0, 0, None)
    on = (t >= 2.0).astype(float)
    hip = -0.4 * np.sin(2 * np.pi * walk) * on
    knee = 0.5 * (1 - np.cos(2 * np.pi * walk)) * on
    h = np.radians(facing_deg)
    Rz = Q.from_axis_angle([0, 0, 1.0], h)
    X = np.array([1.0, 0, 0])
    n = len(t)
    seg = np.tile(Q.IDENTITY, (n, 15, 1))
    for side, sign in (("l", 1.0), ("r", -1.0)):
        th = Q.mul(Rz[None], Q.from_axis_angle(np.broadcast_to(X, (n, 3)), sign * hip))
        sh = Q.mul(th, Q.from_axis_angle(np.broadcast_to(X, (n, 3)), knee))
        seg[:, SEGMENTS.index(f"thigh_{side}")] = th
        seg[:, SEGMENTS.index(f"shank_{side}")] = sh
        seg[:, SEGMENTS.index(f"foot_{side}")] = sh
    seg[:, 0] = Rz
    measured = np.zeros(15, bool)
    measured[[SEGMENTS.index(s) for s in ("pelvis", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r")]] = True
    mounts = Q.normalize(rng.normal(size=(15, 4)))
    dev = Q.mul(seg, mounts[None])
    take = Take(rate, np.arange(n), dev, np.ones((n, 15), bool), np.zeros((n, 3)), np.ones(n, bool),
                BodyModel.builtin(), measured=measured)
    cal = calibrate_standing(take)
    assert cal["window_s"][0] < 0.2 and 1.7 < cal["window_s"][1] <= 2.0
    assert abs(np.degrees(np.angle(np.exp(1j * (cal["heading"] - h))))) < 0.5
    err = np.degrees(Q.angle_between(take.segment_quat()[:, measured], seg[:, measured]))
    assert err.max() < 0.5


# ------------------------------------------------------------------ body
def test_height_and_body_toml_size_the_body(tmp_path):
    from core.body_dimensions import LENGTHS, read_body_toml
    from core.importer import make_body

    for h in (1.55, 1.92):
        b = make_body(height=h)
        assert abs(b.height() - h) < 1e-9
        assert abs(b.leg_length() - 0.530 * h) < 1e-9          # Winter: hip joint at 0.530 H
    p = tmp_path / "BODY.toml"
    p.write_text("[body]\nthigh = 0.47\nshank = 0.44\nankle_height = 0.08\nfoot = 0.24\nhip_width = 0.2\n")
    b = read_body_toml(p)
    j = b.rest_joints()
    th, sh, ft = (SEGMENTS.index(s) for s in ("thigh_l", "shank_l", "foot_l"))
    assert abs(np.linalg.norm(j[sh] - j[th]) - 0.47) < 1e-9
    assert abs(np.linalg.norm(j[ft] - j[sh]) - 0.44) < 1e-9
    assert abs(j[th, 0] - j[SEGMENTS.index("thigh_r"), 0] - 0.2) < 1e-9
    assert abs(b.leg_length() - (0.47 + 0.44 + 0.08)) < 1e-9
    # unlisted lengths follow the stature the measured leg implies
    H = (0.47 + 0.44 + 0.08) / (LENGTHS["thigh"][0] + LENGTHS["shank"][0] + LENGTHS["ankle_height"][0])
    ua = SEGMENTS.index("upperarm_l"), SEGMENTS.index("forearm_l")
    assert abs(np.linalg.norm(j[ua[1]] - j[ua[0]]) - LENGTHS["upper_arm"][0] * H) < 1e-9
    p.write_text("[body]\nthigh = 0.47\nknee = 0.1\n")
    with pytest.raises(OrientInputError, match="key knee"):
        read_body_toml(p)
    p.write_text("[body]\nthigh = -1\n")
    with pytest.raises(OrientInputError, match="a length in metres"):
        read_body_toml(p)


def test_sparse_tpose_calibration_leaves_unmeasured_out():
    """The add-on's T/N-pose recalibration works on a sparse take: the
    measured units' mounts are recovered, the others stay identity."""
    from core.body import BodyModel
    from core.calibration import calibrate_take
    from core.take import Take

    rng = np.random.default_rng(3)
    mounts = Q.positive_w(Q.normalize(rng.normal(size=(15, 4))))
    n = 128
    measured = np.isin(np.array(SEGMENTS), ("pelvis", "thigh_l", "thigh_r", "shank_l", "shank_r"))
    take = Take(64.0, np.arange(n), np.tile(mounts, (n, 1, 1)), np.ones((n, 15), bool), np.zeros((n, 3)),
                np.ones(n, bool), BodyModel.builtin(), measured=measured)
    mount = calibrate_take(take, 0.0, 1.0, "T", heading=0.0)["mount"]
    assert np.allclose(mount[measured], mounts[measured], atol=1e-9)
    assert np.allclose(mount[~measured], Q.IDENTITY)


def test_mvnx_import_command(tmp_path):
    """``orient import`` on an MVNX file (upper body: no knees, so the
    facing is given) writes a take ``orient info`` describes."""
    path = shared_path("xsens", "test_mocap.mvnx")
    pp = tmp_path / "PLACEMENT.toml"
    write_placement(pp, {"Pelvis": "pelvis", "T8": "chest", "Head": "head"})
    out = tmp_path / "mvnx.otake"
    r = _orient("import", path, "--placement", pp, "--calibrate-from", "0:0.5", "--facing", "0", "-o", out)
    assert r.returncode == 0, r.stderr
    info = _orient("info", out)
    assert "devices       3 of 15" in info.stdout and "upperarm_l" in info.stdout
    take = read_take(out)
    assert take.raw is None and take.header["format"] == "mvnx"
    r = _orient("import", path, "--placement", pp, "--orientation", "filter", "-o", out)
    assert r.returncode == 2 and "gyroscope" in r.stderr


def test_mt_manager_sample_time_fine_clock(tmp_path):
    """Without a packet counter, units are aligned by SampleTimeFine (10 kHz
    ticks, 32-bit wrap); a skipped tick step is a missing sample."""
    from core.recording import read_units

    ticks = (2**32 - 300 + 100 * np.arange(8)) % 2**32        # wraps after the third sample
    ticks = np.delete(ticks, 5)                              # sample 5 missing
    rows = "\n".join(f"{t},0,0,9.81,1,0,0,0" for t in ticks)
    p = tmp_path / "rec_00B4AAAA.txt"
    p.write_text("// Start Time: Unknown\n// Firmware Version: 4.3.4\n"
                 "SampleTimeFine,Acc_X,Acc_Y,Acc_Z,Quat_q0,Quat_q1,Quat_q2,Quat_q3\n" + rows + "\n")
    (u,) = read_units([p])
    assert u.unit_id == "00B4AAAA" and u.rate == 100.0
    assert (u.index - u.index[0]).tolist() == [0, 1, 2, 3, 4, 6, 7]


def _accel_units(tmp_path, rate=50.0, seconds=4.0):
    """Three CSV units, identity orientation, each with its own known
    specific force: a(t) = c + v t + A sin(2π f t) per axis (sensor frame,
    m/s²); the ``lthigh`` unit lacks samples 40-42."""
    from core.recording.csv_unit import write_unit_csv

    t = np.arange(int(seconds * rate)) / rate + 20.0
    spec = {"hips": ((0.1, -0.2, 9.8), (0.05, 0.0, -0.02), (0.3, 0.0, 0.5), 0.7),
            "lthigh": ((1.0, 2.0, 9.0), (0.0, 0.1, 0.0), (0.0, 0.8, 0.2), 1.1),
            "rthigh": ((-3.0, 0.5, 8.0), (0.2, 0.0, 0.0), (0.4, 0.4, 0.0), 0.5)}
    truth = {}
    for name, (c, v, a, f) in spec.items():
        fn = (lambda c, v, a, f: lambda tt: (np.asarray(c) + np.outer(tt - 20.0, v)
                                             + np.outer(np.sin(2 * np.pi * f * (tt - 20.0)), a)))(c, v, a, f)
        keep = np.ones(len(t), bool)
        if name == "lthigh":
            keep[40:43] = False
        q = np.broadcast_to(Q.IDENTITY, (keep.sum(), 4))
        write_unit_csv(tmp_path / f"{name}.csv", t[keep], q, fn(t[keep]))
        truth[name] = (fn, a, f)
    return t, truth


@pytest.mark.parametrize("rate", [None, 40.0])
def test_csv_import_carries_every_units_acceleration(tmp_path, rate):
    """Each placed unit's specific force lands in ``unit_acc`` on the take's
    frames: exactly at the recording rate, within linear interpolation's
    bound h²/8·max|a''| = h²/8·A(2πf)² when resampled; the pelvis column is
    ``take.acc``; missing samples and unplaced segments are invalid."""
    t, truth = _accel_units(tmp_path)
    pp = tmp_path / "PLACEMENT.toml"
    write_placement(pp, {"hips": "pelvis", "lthigh": "thigh_l"})          # rthigh not placed
    take = import_recording(sorted(tmp_path.glob("*.csv")), pp, calibrate=False, rate=rate)
    assert take.unit_acc.shape == (take.n_frames, len(SEGMENTS), 3)
    pel, th = SEGMENTS.index("pelvis"), SEGMENTS.index("thigh_l")
    np.testing.assert_array_equal(take.unit_acc[:, pel], take.acc)
    np.testing.assert_array_equal(take.unit_acc_valid[:, pel], take.acc_valid)
    others = [i for i in range(len(SEGMENTS)) if i not in (pel, th)]
    assert not take.unit_acc_valid[:, others].any()          # thigh_r's unit is ignored: invalid too
    h = 1.0 / 50.0
    for name, seg in (("hips", pel), ("lthigh", th)):
        fn, a, f = truth[name]
        ok = take.unit_acc_valid[:, seg]
        want = fn(take.times + 20.0)
        err = np.abs(take.unit_acc[ok, seg] - want[ok]).max(axis=0)
        bound = (h ** 2 / 8 * np.asarray(a) * (2 * np.pi * f) ** 2) * 1.01 + 1e-12 if rate else 1e-12
        assert (err <= bound).all(), (name, err, bound)
    bad = np.flatnonzero(~take.unit_acc_valid[:, th])
    if rate is None:
        assert bad.tolist() == [40, 41, 42] and take.unit_acc_valid[:, pel].all()
    else:   # a 40 Hz frame is invalid where a neighbouring 50 Hz sample is missing
        src = take.times * 50.0
        expect = np.flatnonzero((np.floor(src + 1e-9) >= 39) & (np.ceil(src - 1e-9) <= 43)
                                & ~((src > 38.999) & (src < 39.001)) & ~((src > 42.999) & (src < 43.001)))
        assert bad.tolist() == expect.tolist()


def test_mt_manager_import_carries_every_units_acceleration(tmp_path):
    """Two MT Manager exports (packet counter, one unit starting late):
    ``unit_acc`` holds each unit's Acc_X..Z on the shared packet clock."""
    rng = np.random.default_rng(3)
    accs = {}
    for serial, start, n in (("00B4AAA1", 65530, 40), ("00B4AAA2", 65535, 30)):
        a = rng.normal(0.0, 2.0, (n, 3)) + [0.0, 0.0, 9.81]
        pc = (start + np.arange(n)) % 65536
        rows = "\n".join(f"{c},{x!r},{y!r},{z!r},1,0,0,0" for c, (x, y, z) in zip(pc, a))
        (tmp_path / f"rec_{serial}.txt").write_text(
            "// Update Rate: 100.0Hz\n// Firmware Version: 4.3.4\n"
            "PacketCounter,Acc_X,Acc_Y,Acc_Z,Quat_q0,Quat_q1,Quat_q2,Quat_q3\n" + rows + "\n")
        accs[serial] = a
    pp = tmp_path / "PLACEMENT.toml"
    write_placement(pp, {"00B4AAA1": "pelvis", "00B4AAA2": "foot_r"})
    take = import_recording(sorted(tmp_path.glob("*.txt")), pp, calibrate=False)
    pel, ft = SEGMENTS.index("pelvis"), SEGMENTS.index("foot_r")
    assert take.n_frames == 40
    assert np.allclose(take.unit_acc[:, pel], accs["00B4AAA1"], atol=1e-12)
    assert np.allclose(take.unit_acc[5:35, ft], accs["00B4AAA2"], atol=1e-12)
    assert take.unit_acc_valid[:, pel].all()
    assert np.flatnonzero(take.unit_acc_valid[:, ft]).tolist() == list(range(5, 35))
    np.testing.assert_array_equal(take.unit_acc[:, pel], take.acc)


def test_neura_import_carries_all_seven_units_acceleration(neura_files, neura_placement, tmp_path):
    """On the NeuRA walk every placed unit has valid specific force on every
    frame, equal to its raw Acc_X..Z sample (at rest ≈ g), through a take
    file round trip; the two unplaced ankle units leave nothing behind."""
    take = import_recording(neura_files, neura_placement)
    m = take.measured
    assert m.sum() == 7
    assert take.unit_acc_valid[:, m].all() and not take.unit_acc_valid[:, ~m].any()
    np.testing.assert_array_equal(take.unit_acc[:, SEGMENTS.index("pelvis")], take.acc)
    assert np.allclose(take.unit_acc[:, m], take.raw.acc[:, m], atol=1e-12)
    s0, s1 = take.calibration["window_s"]
    still = (take.times > s0) & (take.times < s1)
    g = np.linalg.norm(take.unit_acc[still][:, m], axis=-1).mean(axis=0)
    assert np.allclose(g, 9.81, atol=0.3), g
    out = tmp_path / "n.otake"
    write_take(out, take)
    back = read_take(out)
    assert np.allclose(back.unit_acc[:, m], take.unit_acc[:, m], atol=1e-4)
    assert (back.unit_acc_valid == take.unit_acc_valid).all()

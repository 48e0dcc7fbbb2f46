"""The sensor simulation against real recordings in ../shared/data.

* CMU 16_15 walk (optical, 120 Hz): the smoothing keeps the pelvis within a
  few millimetres of the optical samples while removing the noise that
  double differentiation amplifies; truth contacts label a foot on the
  floor through the walk.
* Noise presets vs real IMUs at rest / in the Orient-3 swing capture: no
  preset is kinder than the real parts it stands for.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_path
from core import quat as Q
from core.body import SEGMENT_INDEX
from core.mocap import load_mocap
from core.sim import PRESETS, simulate
from core.sim.imu import effective_density
from core.sim.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_noise_presets", ROOT / "bench" / "bench_noise_presets.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("bench_noise_presets", mod)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def cmu_walk():
    amc = shared_path("cmu", "16_15.amc")
    return load_mocap(amc)


def test_cmu_pelvis_smoothing_residual_and_noise(cmu_walk):
    clip = cmu_walk
    tr = Trajectory(clip)
    assert tr.filtered["pos"]
    # residual: a few millimetres at most
    assert tr.pos_residual.max() < 0.002
    assert tr.pos_residual_max < 0.005
    # raw double differences are noise-dominated; the spline's are not
    raw = np.diff(clip.pelvis_pos, 2, axis=0) * clip.rate**2
    acc = tr.position(clip.times, 2)
    assert raw.std(axis=0).min() > 3.0
    assert acc.std(axis=0).max() < 2.5
    # the high-frequency (> 20 Hz) content of the spline's acceleration is gone
    spec = np.abs(np.fft.rfft(acc - acc.mean(0), axis=0)) ** 2
    f = np.fft.rfftfreq(len(acc), 1 / clip.rate)
    assert spec[f > 20].sum() < 1e-3 * spec.sum()
    # the pelvis moves ~ 1.2 m/s forward; the truth velocity agrees with the
    # optical displacement over the clip
    v = tr.position(clip.times, 1)
    disp = clip.pelvis_pos[-1, :2] - clip.pelvis_pos[0, :2]
    integ = np.trapz(v[:, :2], clip.times, axis=0)
    np.testing.assert_allclose(integ, disp, atol=0.01)


def test_cmu_truth_contacts_follow_the_gait(cmu_walk):
    clip = cmu_walk
    take = simulate(clip, "ideal")
    c = take.truth.contacts
    feet = np.isin(clip.body.point_segment, [SEGMENT_INDEX["foot_l"], SEGMENT_INDEX["foot_r"]])
    # walking: a foot point is on the floor in (nearly) every frame …
    assert c[:, feet].any(axis=1).mean() > 0.9
    # … each foot is down for a good part of the walk but not all of it
    for side in ("l", "r"):
        on = c[:, clip.body.points_on(f"foot_{side}")].any(axis=1)
        assert 0.3 < on.mean() < 0.8, (side, on.mean())
    # nothing above the knees touches the floor
    high = np.isin(clip.body.point_segment, [SEGMENT_INDEX[s] for s in
                                             ("pelvis", "chest", "head", "upperarm_l", "upperarm_r")])
    assert not c[:, high].any()


def test_cmu_consumer_take_is_noisy_but_sane(cmu_walk):
    take = simulate(cmu_walk, "consumer", seed=3)
    legs = [SEGMENT_INDEX[s] for s in ("pelvis", "thigh_l", "shank_l", "thigh_r", "shank_r", "chest")]
    err = np.degrees(Q.angle_between(take.segment_quat()[:, legs], take.truth.seg_quat[:, legs]))
    rms = np.sqrt(np.mean(err**2))
    assert 3.0 < rms < 5.5, rms  # measured 4.25° RMS for seed 3 (2026-12-13); ±30 %
    a = take.pelvis_acc_world()
    a_true = Trajectory(cmu_walk).position(take.times, 2)
    # m/s², tilt leakage + noise + wire quantisation: measured 0.113 for seed 3 (2026-12-13); ±30 %
    assert 0.079 < np.sqrt(np.mean((a - a_true) ** 2)) < 0.147


# ------------------------------------------------- presets vs real parts
def test_consumer_not_kinder_than_consumer_class_parts_at_rest():
    shared_path("real_imu", "broad", "10_undisturbed_slow_translation_A.hdf5")
    pytest.importorskip("h5py")
    B = _bench()
    c = PRESETS["consumer"]
    g_c = effective_density(c.gyr, c.raw_rate)
    a_c = effective_density(c.acc, c.raw_rate)
    gyr, acc, mag, mov, fs = B.read_broad()
    m = ~mov & B.still_mask(gyr, acc, fs)
    assert m.sum() > 10 * fs
    assert g_c >= B.floor_density(gyr, fs, m).max()
    assert a_c >= B.floor_density(acc, fs, m).max()
    sig_mag = B.still_density(mag, m, fs)[0] * np.sqrt(fs / 2)
    assert c.mag.noise_rms >= 0.99 * sig_mag.max()
    gm = B.read_gaitmap()
    if gm is not None:
        sides, fs = gm
        for gyr, acc in sides.values():
            m = B.still_mask(gyr, acc, fs)
            assert g_c >= B.floor_density(gyr, fs, m).max()
            assert a_c >= B.floor_density(acc, fs, m).max()


def test_orient3_not_kinder_than_the_orient3_devices():
    shared_path("real_imu", "orient3_swing", "swing_6D.tsv")
    B = _bench()
    o = PRESETS["orient3"]
    g_o = effective_density(o.gyr, o.raw_rate)
    a_o = effective_density(o.acc, o.raw_rate)
    for dev in (66, 43, 8):
        t, acc, gyr, mag = B.read_orient3(dev)
        fs = 1.0 / np.median(np.diff(t))
        assert g_o >= B.floor_density(gyr, fs).max(), dev
        assert a_o >= B.floor_density(acc, fs).max(), dev
    res = B.gyro_vs_optical()
    assert len(res) == 3
    for r in res:
        assert abs(r["lag"]) <= 3 and r["angle"] < 10  # the rigid bodies sit on the IMUs
        # offsets the swing capture shows (no still calibration in it) fit
        # within what the preset puts on a device before its calibration
        assert o.gyr.turn_on_bias + o.gyr.bias >= np.abs(r["offset"]).max(), r
        assert o.gyr.scale >= np.abs(r["scale"]).max(), r


def _deepmimic(name):
    motion = shared_path("deepmimic", f"humanoid3d_{name}.txt")
    char = shared_path("deepmimic", "character_humanoid3d.txt")
    return load_mocap(motion, character=char)


def test_truth_contacts_on_deepmimic_crawl_and_jump():
    """Crawl: knees and forearms/hands take turns on the floor, something
    touches in nearly every frame.  Jump: a flight phase with no contact,
    feet down before and after."""
    from core.sim import truth_contacts

    crawl = _deepmimic("crawl")
    c = truth_contacts(crawl, crawl.times)
    seg = crawl.body.point_segment
    on = lambda *names: c[:, np.isin(seg, [SEGMENT_INDEX[n] for n in names])].any(axis=1)  # noqa: E731
    assert on("shank_l").mean() > 0.3 and on("shank_r").mean() > 0.3
    assert on("forearm_l", "hand_l").mean() > 0.1 and on("forearm_r", "hand_r").mean() > 0.1
    assert c.any(axis=1).mean() > 0.9
    jump = _deepmimic("jump")
    c = truth_contacts(jump, jump.times)
    flight = ~c.any(axis=1)
    assert 0.1 < flight.mean() < 0.5
    assert c[:10].any(axis=1).all() and c[-10:].any(axis=1).all()
    # one contiguous flight phase in the middle
    runs = np.flatnonzero(np.diff(flight.astype(int)) == 1)
    assert 1 <= len(runs) <= 3

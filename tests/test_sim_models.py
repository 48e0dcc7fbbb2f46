"""Error models, presets, packet loss, contacts and the filter's world
alignment of the sensor simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core import quat as Q
from core.body import N_SEGMENTS, SEGMENT_INDEX, BodyModel
from core.clip import Clip
from core.sim import PRESETS, MagneticField, simulate, truth_contacts
from core.sim.imu import apply_errors, draw_errors, effective_density
from core.sim.presets import DEG, G0, SensorSpec
from core.sim.simulate import field_world
from core.take import PELVIS

BODY = BodyModel.builtin()


def _standing_clip(seconds=4.0, rate=120.0, speed=0.0, yaw_rate=0.0, tilt=0.0):
    """The built-in body in its rest pose, soles on z = 0, optionally
    gliding along +X and spinning about Z."""
    t = np.arange(0, seconds, 1 / rate)
    sole = BODY.rest_points()[:, 2].min()
    pos = np.c_[speed * t, 0 * t, -sole + 0 * t]
    q = Q.from_axis_angle([0, 0, 1], yaw_rate * t)
    if tilt:
        q = Q.mul(q, Q.from_axis_angle([1, 0, 0], tilt * np.sin(1.5 * t)))
    q = np.broadcast_to(q[:, None], (len(t), N_SEGMENTS, 4))
    return Clip(t, pos, q, BODY, name="stand", source="analytic")


# ------------------------------------------------------------------ presets
def test_consumer_preset_numbers_are_the_issue_minimum():
    c = PRESETS["consumer"]
    assert c.gyr.noise_density >= 0.015 * DEG - 1e-15
    assert c.gyr.bias >= 0.1 * DEG - 1e-15 and c.gyr.bias_rw > 0
    assert c.acc.noise_density >= 230e-6 * G0 - 1e-15
    assert c.acc.bias >= 25e-3 * G0 - 1e-15
    assert c.mag.noise_rms >= 0.15 and c.mag.bias >= 0.3
    for s in (c.gyr, c.acc, c.mag):
        assert s.scale >= 0.01
    assert c.mount_error_deg >= 1.0
    assert c.gyr.lsb <= 2 * c.gyr.range / 2**16 + 1e-15  # 16 bit
    o = PRESETS["orient3"]
    assert o.raw_rate == 256.0 and o.gyr.noise_density >= 0.1 * DEG  # ADXRS300 datasheet floor
    assert o.acc.noise_density >= 350e-6 * G0  # MMA7260Q datasheet floor
    assert PRESETS["ideal"].gyr.is_ideal and not PRESETS["ideal"].use_filter


def test_white_noise_density_and_bias_random_walk_statistics():
    rate = 256.0
    spec = SensorSpec(noise_density=0.01, bias_rw=0.002)
    M, D = 20000, 15
    devs = list(range(D))
    e = draw_errors(spec, devs, 3, "gyr")
    y = apply_errors(np.zeros((M, D, 3)), spec, e, rate, devs, 3, "gyr")
    d = np.diff(y, axis=0)  # white part doubles, random-walk part adds σ_rw²/rate
    expect = 2 * (0.01**2 * rate / 2) + 0.002**2 / rate
    assert np.var(d) == pytest.approx(expect, rel=0.03)
    # random walk: variance of the mean over the last second grows ∝ t
    late = y[-256:].mean(axis=0)
    t_end = M / rate
    assert np.var(late) == pytest.approx(0.002**2 * t_end, rel=0.25)


def test_bias_scale_cross_axis_quantisation_saturation():
    spec = SensorSpec(bias=0.5, scale=0.02, cross_axis=0.01, range=10.0, lsb=0.01)
    devs = [0, 1, 2]
    e = draw_errors(spec, devs, 7, "acc")
    assert np.allclose(np.abs(e.bias), 0.5)
    assert np.allclose(np.abs(np.diagonal(e.matrix, axis1=1, axis2=2) - 1), 0.02, atol=1e-3)
    x = np.zeros((4, 3, 3))
    x[0] = [1.0, 0, 0]
    x[1] = [100.0, -100.0, 0.0]
    y = apply_errors(x, spec, e, 100.0, devs, 7, "acc")
    np.testing.assert_allclose(y[1, :, :2], [[10.0, -10.0]] * 3)  # saturated
    np.testing.assert_allclose(y / 0.01, np.round(y / 0.01), atol=1e-9)  # on the LSB grid
    expect = np.round((np.einsum("dij,j->di", e.matrix, [1.0, 0, 0]) + e.bias) / 0.01) * 0.01
    np.testing.assert_allclose(y[0], expect, atol=1e-12)


def test_streams_are_per_device_and_seeded():
    spec = PRESETS["consumer"].gyr
    all15 = draw_errors(spec, list(range(15)), 11, "gyr")
    one = draw_errors(spec, [7], 11, "gyr")
    np.testing.assert_array_equal(all15.bias[7], one.bias[0])
    np.testing.assert_array_equal(all15.matrix[7], one.matrix[0])
    other = draw_errors(spec, list(range(15)), 12, "gyr")
    assert not np.array_equal(all15.bias, other.bias)
    assert len({tuple(b) for b in all15.bias}) > 5  # devices differ


def test_effective_density_includes_quantisation():
    s = SensorSpec(noise_density=1e-3, lsb=0.0)
    assert effective_density(s, 256.0) == pytest.approx(1e-3)
    s = SensorSpec(noise_density=0.0, lsb=0.12)
    assert effective_density(s, 200.0) == pytest.approx(0.12 / math.sqrt(12) / math.sqrt(100))


# ------------------------------------------------------------- simulation
def test_loss_holds_last_valid_and_is_bernoulli():
    clip = _standing_clip(seconds=20.0, yaw_rate=0.5)
    take = simulate(clip, "ideal", seed=4, loss=0.2)
    assert take.loss().mean() == pytest.approx(0.2, abs=0.02)
    assert np.array_equal(take.acc_valid, take.valid[:, PELVIS])
    ref = simulate(clip, "ideal", seed=4, loss=0.0)
    for d in (0, 5, 14):
        v = take.valid[:, d]
        last = np.maximum.accumulate(np.where(v, np.arange(len(v)), -1))
        ok = last >= 0
        np.testing.assert_allclose(take.quat[ok, d], ref.quat[last[ok], d], atol=1e-12)
    # independent across devices
    c = np.corrcoef(take.valid.T.astype(float))
    assert np.abs(c[~np.eye(15, dtype=bool)]).max() < 0.1


def test_same_seed_same_take_different_seed_differs():
    clip = _standing_clip(seconds=3.0, yaw_rate=0.3)
    a = simulate(clip, "consumer", seed=5)
    b = simulate(clip, "consumer", seed=5)
    c = simulate(clip, "consumer", seed=6)
    np.testing.assert_array_equal(a.quat, b.quat)
    np.testing.assert_array_equal(a.acc, b.acc)
    assert not np.array_equal(a.acc, c.acc)


def test_wire_quantisation_and_header():
    clip = _standing_clip(seconds=2.0, yaw_rate=0.3)
    take = simulate(clip, "consumer", seed=1, raw=True)
    np.testing.assert_allclose(take.quat * 32767, np.round(take.quat * 32767), atol=1e-6)
    lsb = PRESETS["consumer"].wire_acc_range / 32768
    np.testing.assert_allclose(take.acc / lsb, np.round(take.acc / lsb), atol=1e-6)
    h = take.header
    assert h["noise"] == "consumer" and h["seed"] == 1 and h["rate"] == 64.0
    assert h["noise_params"]["gyr"]["noise_density"] == pytest.approx(0.015 * DEG)
    import json

    json.dumps(h)  # JSON-serialisable
    # calibration mount = true mount ⊗ 1° residual
    err = np.degrees(Q.angle_between(take.calibration["mount"], np.asarray(h["sim"]["mount_true"])))
    np.testing.assert_allclose(err, 1.0, atol=1e-6)
    assert take.raw.gyr.shape[1:] == (15, 3) and take.raw.rate == 256.0


@pytest.mark.parametrize("declination", [0.0, 12.0])
def test_filter_world_aligned_with_clip_world(declination):
    """Perfect sensors through the real device filter: the device
    quaternions land in the clip's world (true north on +X) within a degree,
    whatever the declination — the alignment Rz(−declination) is applied
    outside the filter."""
    preset = PRESETS["ideal"].with_(name="filter-only", use_filter=True, warmup=5.0)
    clip = _standing_clip(seconds=6.0, yaw_rate=0.4, tilt=0.3)
    take = simulate(clip, preset, seed=0, field=MagneticField(50.0, 70.0, declination))
    b = np.asarray(take.header["sim"]["field_world_uT"])
    assert math.degrees(math.atan2(-b[1], b[0])) == pytest.approx(declination)
    err = np.degrees(Q.angle_between(take.segment_quat(), take.truth.seg_quat))
    assert np.median(err) < 0.5 and err.max() < 2.0, (np.median(err), err.max())


def test_field_model():
    b = field_world(MagneticField(50.0, 70.0, 0.0))
    np.testing.assert_allclose(np.linalg.norm(b), 50.0)
    assert b[1] == pytest.approx(0.0) and b[0] > 0 and b[2] < 0
    assert math.degrees(math.atan2(-b[2], b[0])) == pytest.approx(70.0)
    b = field_world(MagneticField(50.0, 70.0, 10.0))  # 10° east = towards −Y
    assert math.degrees(math.atan2(-b[1], b[0])) == pytest.approx(10.0)


def test_consumer_orientation_error_is_realistic():
    """The consumer preset through the filter: errors of a few degrees —
    not zero (that would be kinder than a real part) and not broken."""
    clip = _standing_clip(seconds=6.0, yaw_rate=0.4, tilt=0.3)
    take = simulate(clip, "consumer", seed=2)
    err = np.degrees(Q.angle_between(take.segment_quat(), take.truth.seg_quat))
    # measured 7.03° RMS for this clip and seed (2026-12-13); ±30 %
    assert 4.9 < np.sqrt(np.mean(err**2)) < 9.1


# ---------------------------------------------------------------- contacts
def test_truth_contacts_standing_and_gliding():
    clip = _standing_clip(seconds=2.0)
    c = truth_contacts(clip, clip.times)
    names = BODY.point_names
    for n in ("heel_l", "ball_r", "toe_l"):
        assert c[:, names.index(n)].all(), n
    for n in ("end:head", "palm_l", "knee_r", "joint:hand_r"):
        assert not c[:, names.index(n)].any(), n
    # same positions given as an array (finite-difference velocities)
    c2 = truth_contacts(clip.points_world(), clip.times, point_segment=BODY.point_segment)
    np.testing.assert_array_equal(c, c2)
    # gliding at 1 m/s: nothing is still → no contact
    glide = _standing_clip(seconds=2.0, speed=1.0)
    assert not truth_contacts(glide, glide.times).any()
    # the simulated take carries the same labels at its frames
    take = simulate(clip, "ideal")
    assert take.truth.contacts.shape == (take.n_frames, BODY.n_points)
    assert take.truth.contacts[:, names.index("heel_l")].all()


def test_truth_contacts_one_foot_lifted():
    """Raise the left foot 10 cm (pelvis up, right leg bent is not needed for
    the labels): the floor stays at the right foot's level."""
    clip = _standing_clip(seconds=2.0)
    pts = clip.points_world().copy()
    left = BODY.point_segment == SEGMENT_INDEX["foot_l"]
    pts[:, left, 2] += 0.10
    c = truth_contacts(pts, clip.times, point_segment=BODY.point_segment)
    assert not c[:, left].any()
    right = BODY.point_segment == SEGMENT_INDEX["foot_r"]
    assert c[:, right].any(axis=1).all()


def test_still_powerup_calibration_removes_turn_on_offset():
    """A large gyro turn-on offset is measured during the still warm-up and
    removed before the filter: the device quaternions stay as good as
    without it, and the header records the calibration (≈ the drawn
    offset, rad/s)."""
    from core.sim.imu import draw_errors

    clip = _standing_clip(seconds=6.0, yaw_rate=0.4, tilt=0.3)
    base = PRESETS["ideal"].with_(name="cal", use_filter=True, warmup=5.0)
    spec = SensorSpec(turn_on_bias=8.0 * DEG)
    take = simulate(clip, base.with_(gyr=spec), seed=9)
    ref = simulate(clip, base, seed=9)
    e = np.degrees(Q.angle_between(take.segment_quat(), take.truth.seg_quat))
    e0 = np.degrees(Q.angle_between(ref.segment_quat(), ref.truth.seg_quat))
    assert np.sqrt(np.mean(e**2)) < np.sqrt(np.mean(e0**2)) + 0.2
    drawn = draw_errors(spec, list(range(15)), 9, "gyr").turn_on
    cal = np.asarray(take.header["sim"]["gyro_still_cal_rad_s"])
    np.testing.assert_allclose(cal, drawn, atol=1e-9)
    # without the calibration the same offset would wreck the orientation:
    # the raw samples still carry it
    raw = simulate(clip, base.with_(gyr=spec), seed=9, raw=True).raw
    raw0 = simulate(clip, base, seed=9, raw=True).raw
    np.testing.assert_allclose(raw.gyr - raw0.gyr, np.broadcast_to(drawn, raw.gyr.shape), atol=1e-12)


def test_clock_error_and_phase_give_sample_and_hold_lag():
    """With a sample-clock error and random phase (no other error, filter
    bypassed), every frame carries the device's latest sample: a constant
    yaw rate ω shows as a lag in [0, 1/f_raw) — ω·lag of angle — half a raw
    period on average, and the drawn clock errors are ±clock_ppm."""
    w = 2.0
    clip = _standing_clip(seconds=10.0, yaw_rate=w)
    preset = PRESETS["ideal"].with_(name="clock", clock_ppm=100.0)
    take = simulate(clip, preset, seed=8)
    ppm = np.asarray(take.header["sim"]["clock_error_ppm"])
    np.testing.assert_allclose(np.abs(ppm), 100.0)
    ang = Q.angle_between(take.segment_quat(), take.truth.seg_quat)[1:]  # (N-1, 15)
    lag = ang / w
    period = 1.0 / take.header["raw_rate"]
    assert lag.min() >= -1e-9 and lag.max() < period + 1e-6
    assert lag.mean() == pytest.approx(period / 2, rel=0.15)
    # phases differ between devices
    assert np.ptp(np.asarray(take.header["sim"]["clock_phase_s"])) > 0.2 * period

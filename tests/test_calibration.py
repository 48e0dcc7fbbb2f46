"""core.calibration against analytic cases (no Blender)."""

import numpy as np
import pytest

from core import quat as Q
from core.body import N_SEGMENTS, SEGMENT_INDEX, BodyModel
from core.calibration import average_quat, calibrate_take, compute_mounts, expected_segments
from core.errors import OrientInputError
from core.take import Take


def _random_quats(rng, n):
    return Q.positive_w(Q.normalize(rng.normal(size=(n, 4))))


def _jitter(rng, q, deg, m):
    """m samples of q with small random rotations of up to ~deg."""
    rv = rng.normal(size=(m,) + q.shape[:-1] + (3,)) * np.radians(deg) / 3
    return Q.mul(Q.from_rotvec(rv), q[None])


@pytest.mark.parametrize("pose", ["T", "N"])
def test_mounts_recovered_analytic(pose):
    rng = np.random.default_rng(1)
    body = BodyModel.builtin(1.8)
    mount = _random_quats(rng, N_SEGMENTS)
    heading = 0.7
    # what the segments truly are in this pose, written out by hand
    yaw = Q.from_axis_angle([0, 0, 1], heading)
    seg = np.tile(yaw, (N_SEGMENTS, 1))
    if pose == "N":  # arms hang: left arm +X → −Z is +90° about Y, right −X → −Z is −90°
        for s in ("upperarm_l", "forearm_l", "hand_l"):
            seg[SEGMENT_INDEX[s]] = Q.mul(yaw, Q.from_axis_angle([0, 1, 0], np.pi / 2))
        for s in ("upperarm_r", "forearm_r", "hand_r"):
            seg[SEGMENT_INDEX[s]] = Q.mul(yaw, Q.from_axis_angle([0, 1, 0], -np.pi / 2))
    q_dev = Q.mul(seg, mount)  # q_seg = q_dev ⊗ conj(mount)
    samples = _jitter(rng, q_dev, 0.5, 64)
    cal = compute_mounts(samples, body, pose, heading=heading)
    err = np.degrees(Q.angle_between(cal["mount"], mount))
    assert err.max() < 0.3, err
    assert cal["method"] == f"{pose}-pose"


def test_expected_n_pose_arm_points_down():
    body = BodyModel.builtin()
    q = expected_segments(body, "N", heading=0.0)
    j = body.joints(q)
    arm = j[SEGMENT_INDEX["forearm_l"]] - j[SEGMENT_INDEX["upperarm_l"]]
    assert np.allclose(arm / np.linalg.norm(arm), [0, 0, -1], atol=1e-9)
    hand = j[SEGMENT_INDEX["hand_r"]] - j[SEGMENT_INDEX["forearm_r"]]
    assert np.allclose(hand / np.linalg.norm(hand), [0, 0, -1], atol=1e-9)


def test_calibrated_take_reproduces_pose_and_motion():
    """After calibrate_take, segment_quat() gives the true segments, also
    for frames after the calibration window (a moving limb)."""
    rng = np.random.default_rng(2)
    body = BodyModel.builtin()
    mount = _random_quats(rng, N_SEGMENTS)
    n_still, n_move = 64, 64
    heading = -1.1
    # the T-pose written out by hand: the built-in body rests in a T-pose with
    # every segment frame aligned with the world, so each segment is the yaw
    assert np.allclose(body.rest_quat, Q.IDENTITY)
    seg_still = np.tile(Q.from_axis_angle([0, 0, 1], heading), (N_SEGMENTS, 1))
    seg = np.repeat(seg_still[None], n_still + n_move, axis=0)
    # then the left forearm flexes 90° about world X
    ang = np.linspace(0, np.pi / 2, n_move)
    flex = Q.from_axis_angle(np.array([1.0, 0, 0]), ang)
    fa = SEGMENT_INDEX["forearm_l"]
    seg[n_still:, fa] = Q.mul(flex, seg_still[fa][None])
    # the pelvis unit on the sacrum: sensor x up, z out of the back (+Y for a
    # body facing −Y), turned arbitrarily about its normal — heading='pelvis' is exact
    sacrum = Q.from_matrix(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))
    mount[0] = Q.mul(sacrum, Q.from_axis_angle([0, 0, 1], 0.8))
    quat = Q.mul(seg, mount[None])
    n = n_still + n_move
    take = Take(64.0, np.arange(n), quat, np.ones((n, N_SEGMENTS), bool), np.zeros((n, 3)), np.ones(n, bool), body)
    cal = calibrate_take(take, 0.0, 1.0, "T", heading="pelvis")
    assert abs(cal["heading"] - heading) < 1e-6
    err = np.degrees(Q.angle_between(take.segment_quat(), seg))
    assert err.max() < 1e-4


def test_moving_performer_rejected():
    rng = np.random.default_rng(3)
    body = BodyModel.builtin()
    q = np.tile(Q.IDENTITY, (64, N_SEGMENTS, 1))
    q[:, 7] = Q.from_axis_angle([1, 0, 0], np.linspace(0, 0.5, 64))  # 29° swing
    with pytest.raises(OrientInputError, match="device 7"):
        compute_mounts(q, body, "T", heading=0.0)
    with pytest.raises(OrientInputError, match="pose"):
        compute_mounts(q[:, :, :], body, "X", heading=0.0)
    del rng


def test_held_samples_ignored_and_missing_device_reported():
    body = BodyModel.builtin()
    q = np.tile(Q.IDENTITY, (32, N_SEGMENTS, 1))
    valid = np.ones((32, N_SEGMENTS), bool)
    q[:10, 4] = Q.from_axis_angle([0, 0, 1], 1.0)  # garbage while not received
    valid[:10, 4] = False
    cal = compute_mounts(q, body, "T", heading=0.0, valid=valid)
    assert np.degrees(Q.angle_between(cal["mount"][4], Q.IDENTITY)) < 1e-6
    valid[:, 9] = False
    with pytest.raises(OrientInputError, match="device 9"):
        compute_mounts(q, body, "T", heading=0.0, valid=valid)


def test_average_sign_invariant():
    q = Q.from_axis_angle([0, 1, 0], np.radians([9.0, 10.0, 11.0]))
    q[1] *= -1
    m = average_quat(q)
    assert np.degrees(Q.angle_between(m, Q.from_axis_angle([0, 1, 0], np.radians(10.0)))) < 1e-3


def test_average_weights_leave_samples_out():
    """Weight 0 drops a sample; along axis 1 with per-sample weights the
    mean is the analytic one (a 10° turn about Y)."""
    good = Q.from_axis_angle([0, 1, 0], np.radians([9.0, 10.0, 11.0]))
    bad = Q.from_axis_angle([1, 0, 0], 2.0)
    q = np.stack([np.vstack([good, bad[None]])] * 2, axis=0)  # (2, 4 samples, 4)
    w = np.array([1.0, 1.0, 1.0, 0.0])
    m = average_quat(q, axis=1, weights=w[None])
    want = Q.from_axis_angle([0, 1, 0], np.radians(10.0))
    assert m.shape == (2, 4)
    assert np.degrees(Q.angle_between(m, want[None])).max() < 1e-3
    # unweighted, the outlier pulls the mean away
    assert np.degrees(Q.angle_between(average_quat(q, axis=1)[0], want)) > 5.0

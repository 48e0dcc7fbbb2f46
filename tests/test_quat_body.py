"""Quaternion algebra and the body model against analytic truth."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from core import quat as Q
from core.body import BodyModel, PARENTS, SEGMENTS, SEGMENT_INDEX


def test_quat_matches_scipy_composition_and_rotation():
    rng = np.random.default_rng(1)
    a = Q.normalize(rng.normal(size=(50, 4)))
    b = Q.normalize(rng.normal(size=(50, 4)))
    v = rng.normal(size=(50, 3))
    ra, rb = Q.to_scipy(a), Q.to_scipy(b)
    np.testing.assert_allclose(Q.rotate(a, v), ra.apply(v), atol=1e-12)
    ab = Q.mul(a, b)
    np.testing.assert_allclose(Q.rotate(ab, v), (ra * rb).apply(v), atol=1e-12)
    np.testing.assert_allclose(Q.to_matrix(a), ra.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(Q.angle_between(Q.from_matrix(ra.as_matrix()), a), 0, atol=1e-6)


def test_rotvec_round_trip_and_known_rotation():
    q = Q.from_axis_angle([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(Q.rotate(q, [1, 0, 0]), [0, 1, 0], atol=1e-12)
    r = np.array([[0.3, -0.2, 1.1], [1e-10, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(Q.to_rotvec(Q.from_rotvec(r)), r, atol=1e-12)


def test_make_continuous_removes_sign_flips():
    q = Q.from_axis_angle([1, 0, 0], np.linspace(0, 6, 100))
    q[::3] *= -1
    c = Q.make_continuous(q)
    assert np.all(np.sum(c[1:] * c[:-1], axis=-1) > 0)
    np.testing.assert_allclose(Q.angle_between(c, q), 0, atol=1e-7)


def test_slerp_halfway():
    a = Q.IDENTITY
    b = Q.from_axis_angle([0, 1, 0], 1.0)
    np.testing.assert_allclose(Q.angle_between(Q.slerp(a, b, 0.5), Q.from_axis_angle([0, 1, 0], 0.5)), 0, atol=1e-9)


def test_builtin_body_rest_geometry():
    b = BodyModel.builtin(height=1.80)
    assert b.height() == pytest.approx(1.80, abs=0.01)
    pts = b.rest_points()
    # heels, balls and toes lie on the sole (lowest level), toes ahead (−Y)
    sole = pts[:, 2].min()
    for s in ("l", "r"):
        for k in ("heel", "ball", "toe"):
            assert pts[b.point_index(f"{k}_{s}"), 2] == pytest.approx(sole, abs=1e-9)
        assert pts[b.point_index(f"toe_{s}"), 1] < pts[b.point_index(f"heel_{s}"), 1]
    # the left side is +X
    assert pts[b.point_index("palm_l"), 0] > 0 > pts[b.point_index("palm_r"), 0]
    # nothing coincides with the pelvis origin
    assert np.all(np.linalg.norm(pts, axis=1) >= 0.02)
    assert len(SEGMENTS) == 15 and PARENTS[0] == -1


def test_fk_knee_bend_analytic():
    """Bend the left knee 90°: the left ankle moves back by the shank length
    and up to knee height; nothing on the right side moves."""
    b = BodyModel.builtin()
    q = np.tile(Q.IDENTITY, (15, 1))
    rest = b.fk(q)
    shank = SEGMENT_INDEX["shank_l"]
    q[shank] = Q.from_axis_angle([1, 0, 0], np.pi / 2)  # foot swings backwards (+Y)
    q[SEGMENT_INDEX["foot_l"]] = q[shank]
    bent = b.fk(q)
    knee = b.joints(q)[shank]
    ankle = bent[b.point_index("joint:foot_l")]
    L = np.linalg.norm(b.offsets[SEGMENT_INDEX["foot_l"]])
    np.testing.assert_allclose(ankle, knee + [0, L, 0], atol=1e-12)
    right = [i for i, s in enumerate(b.point_segment) if SEGMENTS[s].endswith("_r")]
    np.testing.assert_allclose(bent[right], rest[right], atol=1e-12)


def test_fk_whole_body_rotation_is_rigid():
    b = BodyModel.builtin()
    rng = np.random.default_rng(3)
    q_body = Q.normalize(rng.normal(size=(20, 4)))
    q = np.repeat(q_body[:, None], 15, axis=1)
    pts = b.fk(q)
    np.testing.assert_allclose(pts, Q.rotate(q_body[:, None], b.rest_points()[None]), atol=1e-12)


def test_body_dict_round_trip():
    b = BodyModel.builtin()
    c = BodyModel.from_dict(b.to_dict())
    q = Q.normalize(np.random.default_rng(0).normal(size=(5, 15, 4)))
    np.testing.assert_allclose(c.fk(q), b.fk(q), atol=1e-5)
    assert c.point_names == b.point_names


def test_clip_starts_at_zero_and_names_bad_shapes():
    """Clip documents times[0] == 0: a later start is shifted (and kept in
    meta); wrong shapes / non-increasing times are programming errors with
    the expected shape in the message."""
    from core.clip import Clip

    body = BodyModel.builtin()
    n = 5
    q = np.tile(Q.IDENTITY, (n, 15, 1))
    pos = np.arange(n * 3, dtype=float).reshape(n, 3)
    c = Clip(2.5 + np.arange(n) / 10.0, pos, q, body)
    assert c.times[0] == 0.0 and np.allclose(c.times, np.arange(n) / 10.0)
    assert c.meta["time_offset_s"] == 2.5 and c.duration == pytest.approx(0.4)
    assert "time_offset_s" not in Clip(np.arange(n) / 10.0, pos, q, body).meta
    with pytest.raises(ValueError, match=r"pelvis_pos must be \(5, 3\) for 5 frames, got \(4, 3\)"):
        Clip(np.arange(n) / 10.0, pos[:4], q, body)
    with pytest.raises(ValueError, match=r"seg_quat must be \(5, 15, 4\)"):
        Clip(np.arange(n) / 10.0, pos, q[:, :14], body)
    with pytest.raises(ValueError, match="strictly increasing"):
        Clip([0, 0.1, 0.1, 0.2, 0.3], pos, q, body)


@pytest.mark.parametrize("seq", ["XYZ", "zyx", "ZXZ", "y"])
def test_from_euler_matches_scipy_and_hand_products(seq):
    rng = np.random.default_rng(11)
    ang = rng.uniform(-np.pi, np.pi, size=(2, 3, len(seq)))
    q = Q.from_euler(seq, ang)
    assert q.shape == (2, 3, 4)
    ref = Rotation.from_euler(seq, ang.reshape(-1, len(seq))).as_matrix().reshape(2, 3, 3, 3)
    np.testing.assert_allclose(Q.to_matrix(q), ref, atol=1e-12)
    # by hand: intrinsic (upper case) = apply the axes in the body frame,
    # left to right: q = q1 ⊗ q2 ⊗ q3; extrinsic (lower case): q3 ⊗ q2 ⊗ q1
    unit = {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]}
    parts = [Q.from_axis_angle(unit[a.lower()], ang[..., k]) for k, a in enumerate(seq)]
    hand = parts[0] if seq.isupper() else parts[-1]
    for p in (parts[1:] if seq.isupper() else parts[-2::-1]):
        hand = Q.mul(hand, p)
    np.testing.assert_allclose(Q.angle_between(q, hand), 0.0, atol=1e-7)
    np.testing.assert_allclose(Q.from_euler(seq, np.degrees(ang), degrees=True), q, atol=1e-12)


def test_from_two_vectors_general_parallel_and_antiparallel():
    rng = np.random.default_rng(5)
    u = rng.normal(size=(50, 3))
    v = rng.normal(size=(50, 3))
    q = Q.from_two_vectors(u, v)
    un, vn = u / np.linalg.norm(u, axis=1, keepdims=True), v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(Q.rotate(q, un), vn, atol=1e-12)
    # shortest: the angle is the one between the vectors
    np.testing.assert_allclose(Q.angle_between(q, Q.IDENTITY), np.arccos(np.sum(un * vn, axis=1)), atol=1e-7)
    # antiparallel: a half turn about an axis perpendicular to u; includes
    # u along x (where the first fallback axis u × x vanishes)
    ua = np.array([[1.0, 0, 0], [0, 0, 2.0], [1.0, 2.0, -0.5], [-3.0, 0, 0]])
    qa = Q.from_two_vectors(ua, -ua)
    assert np.all(np.isfinite(qa))
    una = ua / np.linalg.norm(ua, axis=1, keepdims=True)
    np.testing.assert_allclose(Q.rotate(qa, una), -una, atol=1e-12)
    np.testing.assert_allclose(np.abs(qa[:, 0]), 0.0, atol=1e-12)          # a half turn
    np.testing.assert_allclose(np.sum(qa[:, 1:] * una, axis=1), 0.0, atol=1e-12)  # axis ⊥ u
    np.testing.assert_allclose(Q.from_two_vectors([0, 0, 1.0], [0, 0, 3.0]), Q.IDENTITY, atol=1e-15)


def test_to_rotvec_at_half_turn_and_beyond():
    for axis in ([1.0, 0, 0], [0, 0, 1.0], [1.0, -2.0, 0.5]):
        a = np.asarray(axis) / np.linalg.norm(axis)
        r = Q.to_rotvec(Q.from_axis_angle(a, np.pi))
        assert np.linalg.norm(r) == pytest.approx(np.pi, abs=1e-12)
        np.testing.assert_allclose(np.abs(r / np.pi), np.abs(a), atol=1e-12)  # ±axis: the same half turn
        np.testing.assert_allclose(Q.angle_between(Q.from_rotvec(r), Q.from_axis_angle(a, np.pi)), 0.0, atol=1e-7)
        # a 3π/2 turn is the −π/2 turn: the angle stays in [0, π]
        r = Q.to_rotvec(Q.from_axis_angle(a, 1.5 * np.pi))
        np.testing.assert_allclose(r, -0.5 * np.pi * a, atol=1e-12)
    np.testing.assert_allclose(Q.to_rotvec(Q.IDENTITY), 0.0, atol=0)


def test_normalize_zero_and_non_finite_become_identity():
    q = np.array([[0.0, 0, 0, 0], [np.nan, 1, 0, 0], [np.inf, 0, 0, 0], [0, 3.0, 0, 4.0], [-2.0, 0, 0, 0]])
    out = Q.normalize(q)
    np.testing.assert_array_equal(out[:3], np.tile(Q.IDENTITY, (3, 1)))
    np.testing.assert_allclose(out[3], [0, 0.6, 0, 0.8])
    np.testing.assert_allclose(out[4], [-1.0, 0, 0, 0])  # sign kept
    assert Q.normalize([0.0, 0, 0, 0]).shape == (4,)


def test_body_model_bad_shapes_name_the_expected_shape():
    b = BodyModel.builtin()
    with pytest.raises(ValueError, match=r"body offsets must be \(15, 3\), got shape \(14, 3\)"):
        BodyModel(b.offsets[:14], b.rest_quat, b.point_names, b.point_segment, b.point_local)
    with pytest.raises(ValueError, match=r"differ in length"):
        BodyModel(b.offsets, b.rest_quat, b.point_names[:-1], b.point_segment, b.point_local)
    with pytest.raises(ValueError, match=r"point_segment must index"):
        BodyModel(b.offsets, b.rest_quat, b.point_names, b.point_segment + 15, b.point_local)

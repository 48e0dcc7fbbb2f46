"""Take.segment_quat / unit_acc_world / pelvis_acc_world before a unit is
first heard and after it is last heard (batch reads).

Analytic truth: every device spins at a constant rate about a fixed axis
and every unit's world acceleration is a linear ramp.  The stored rows of
a unit not heard yet hold the identity quaternion and zero specific force
(as :mod:`core.net.capture` stores them).  A leading run of at most
``MAX_BRIDGED_GAP`` takes the unit's first sample (and a trailing one its
last); a longer one is unknown: the segment holds its rest pose relative to
its parent (for the built-in body, whose rest pose is the identity, the
parent's world orientation), never the identity stored for it (nor, after
it is last heard, its last sample held for longer than that).
"""

from __future__ import annotations

import numpy as np

from core import quat as Q
from core.body import PARENTS, SEGMENT_INDEX, BodyModel
from core.take import GRAVITY, MAX_BRIDGED_GAP, PELVIS, Take, edge_runs, hold_last_valid

RATE = 64.0
CHEST, HEAD, HAND_R = SEGMENT_INDEX["chest"], SEGMENT_INDEX["head"], SEGMENT_INDEX["hand_r"]
FOREARM_L, UPPERARM_L = SEGMENT_INDEX["forearm_l"], SEGMENT_INDEX["upperarm_l"]
SHORT = int(round(MAX_BRIDGED_GAP * RATE))   # 6 frames


def spin_take(lost, body=None, n=120):
    """Devices spinning about distinct fixed axes; unit accelerations linear
    in time; ``lost`` (n, 15) rows not received, stored as the wire stores
    them (held, identity / zero before any)."""
    rng = np.random.default_rng(3)
    t = np.arange(n) / RATE
    axis = rng.normal(size=(15, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    w = rng.uniform(1.0, 3.0, 15)
    q0 = Q.normalize(rng.normal(size=(15, 4)))
    truth_q = Q.mul(Q.from_rotvec((w[None] * t[:, None])[..., None] * axis[None]), q0[None])   # (n, 15, 4)
    slope = rng.normal(size=(15, 3))
    acc_world = 0.3 + slope[None] * t[:, None, None]                                          # (n, 15, 3)
    f = Q.rotate(Q.conj(truth_q), acc_world - GRAVITY)
    valid = ~lost
    take = Take(rate=RATE, frame_index=np.arange(n), quat=hold_last_valid(truth_q, valid, Q.IDENTITY), valid=valid,
                acc=hold_last_valid(f[:, PELVIS], valid[:, PELVIS], 0.0), acc_valid=valid[:, PELVIS],
                unit_acc=hold_last_valid(f, valid, 0.0), unit_acc_valid=valid, body=body or BodyModel.builtin())
    return take, truth_q, acc_world


def test_edge_runs_split_short_and_long_leading_and_trailing_runs():
    fi = np.concatenate([np.arange(0, 10), np.arange(13, 30)])    # three TDMA frames never heard
    valid = np.ones((len(fi), 4), bool)
    valid[:SHORT, 0] = False           # leading: exactly the limit → first sample
    valid[:SHORT + 1, 1] = False       # one more → unheard
    valid[:8, 2] = False               # first sample at frame 8: 8 missing frames
    valid[:, 3] = False                # never heard
    valid[-2:, 0] = False              # trailing, short → last sample
    src, filled, unheard = edge_runs(fi, valid, SHORT)
    assert filled[:SHORT, 0].all() and (src[:SHORT, 0] == SHORT).all()
    assert filled[-2:, 0].all() and (src[-2:, 0] == len(fi) - 3).all()
    assert unheard[:SHORT + 1, 1].all() and not filled[:, 1].any()
    assert unheard[:8, 2].all()        # rows 0..7 are frames 0..7: 8 missing frames > 6
    assert unheard[:, 3].all() and not filled[:, 3].any()
    assert not (filled | unheard)[valid].any()
    # the TDMA counter counts, not the rows: three frames never heard at the start
    fi2 = np.concatenate([np.arange(0, 2), np.arange(5, 30)])
    v = np.ones(len(fi2), bool)
    v[:3] = False                      # first sample at frame 6: 6 missing frames
    assert edge_runs(fi2, v, SHORT)[1][:3].all()
    v[:4] = False                      # 4 rows, but frame 7: 7 missing frames
    assert edge_runs(fi2, v, SHORT)[2][:4].all()

def test_a_short_leading_run_takes_the_first_sample_a_long_one_the_rest_pose():
    n = 120
    lost = np.zeros((n, 15), bool)
    lost[:SHORT, CHEST] = True          # heard at frame 6: its first sample stands for frames 0..5
    lost[:40, HEAD] = True              # heard at frame 40: unknown before
    lost[n - 4:, HAND_R] = True         # last heard 4 frames before the end: held
    lost[n - 20:, FOREARM_L] = True     # no more heard for 20 frames: unknown there
    take, truth_q, acc_world = spin_take(lost)
    seg = take.segment_quat()
    ang = np.degrees(Q.angle_between(seg, truth_q))
    assert ang[:, ~np.isin(np.arange(15), [CHEST, HEAD, HAND_R, FOREARM_L])].max() < 1e-4
    assert ang[:n - 20, FOREARM_L].max() < 1e-4
    assert np.degrees(Q.angle_between(seg[n - 20:, FOREARM_L], seg[n - 20:, UPPERARM_L])).max() < 1e-4
    np.testing.assert_allclose(ang[:SHORT, CHEST], np.degrees(Q.angle_between(truth_q[:SHORT, CHEST], truth_q[SHORT, CHEST])), atol=1e-4)
    assert ang[SHORT:, CHEST].max() < 1e-4 and ang[40:, HEAD].max() < 1e-4
    # before it is heard the head holds its rest pose relative to the chest: the chest's world orientation
    assert np.degrees(Q.angle_between(seg[:40, HEAD], seg[:40, CHEST])).max() < 1e-4
    assert np.degrees(Q.angle_between(seg[:40, HEAD], np.array(Q.IDENTITY))).min() > 1.0   # not the stored identity
    np.testing.assert_allclose(np.degrees(Q.angle_between(seg[n - 4:, HAND_R], truth_q[n - 5, HAND_R])), 0.0, atol=1e-4)
    # the accelerations: the chest's first sample stands for the frames before it, the head has none there
    a, ok = take.unit_acc_world(), take.unit_acc_ok()
    np.testing.assert_allclose(a[:SHORT, CHEST], np.repeat(acc_world[[SHORT], CHEST], SHORT, axis=0), atol=1e-9)
    np.testing.assert_allclose(a[SHORT:, CHEST], acc_world[SHORT:, CHEST], atol=1e-9)
    assert ok[:, CHEST].all() and not ok[:40, HEAD].any() and ok[40:, HEAD].all()
    np.testing.assert_allclose(a[:40, HEAD], 0.0, atol=0)
    # the stored take is untouched: what came is what is kept
    np.testing.assert_array_equal(take.quat[:40, HEAD], np.tile(Q.IDENTITY, (40, 1)))


def test_the_pelvis_before_it_is_heard():
    n = 120
    lost = np.zeros((n, 15), bool)
    lost[:3, PELVIS] = True
    take, truth_q, acc_world = spin_take(lost)
    np.testing.assert_allclose(take.pelvis_acc_world()[:3], np.repeat(acc_world[[3], PELVIS], 3, axis=0), atol=1e-9)
    assert take.pelvis_ok().all()
    p, a, ok = take.tracker_inputs()
    np.testing.assert_array_equal(p, take.posture())
    np.testing.assert_array_equal(a, take.pelvis_acc_world())
    lost[:30, PELVIS] = True            # unknown for 30 frames: the pelvis at its rest orientation, predicted through
    take, truth_q, _ = spin_take(lost)
    seg = take.segment_quat()
    assert np.degrees(Q.angle_between(seg[:30, PELVIS], take.body.rest_quat[PELVIS])).max() < 1e-4
    assert not take.pelvis_ok()[:30].any() and take.pelvis_ok()[30:].all()
    np.testing.assert_allclose(take.pelvis_acc_world()[:30], 0.0, atol=0)


def test_rest_pose_relative_to_the_parent_with_a_non_identity_rest_pose():
    """A body whose rest orientations are not the identity (as imported
    bodies keep theirs): an unknown chest is ``q_pelvis ⊗ conj(rest_pelvis)
    ⊗ rest_chest``, so its orientation *relative to the pelvis* is the rest
    one, whatever the pelvis does."""
    b = BodyModel.builtin()
    rng = np.random.default_rng(5)
    rest = Q.normalize(rng.normal(size=(15, 4)))
    body = BodyModel(b.offsets, rest, b.point_names, b.point_segment, b.point_local, b.end_local)
    lost = np.zeros((120, 15), bool)
    lost[:50, CHEST] = True
    take, truth_q, _ = spin_take(lost, body=body)
    seg = take.segment_quat()
    rel = Q.mul(Q.conj(seg[:50, PARENTS[CHEST]]), seg[:50, CHEST])
    want = Q.mul(Q.conj(rest[PARENTS[CHEST]]), rest[CHEST])
    assert np.degrees(Q.angle_between(rel, want)).max() < 1e-4
    assert np.degrees(Q.angle_between(seg[50:, CHEST], truth_q[50:, CHEST])).max() < 1e-4

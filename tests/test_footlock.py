"""Foot locking's bpy-free parts (``orient_addon.footlock``) on analytic
cases: a rigid foot rolling from heel to toe while the free foot slides,
the pelvis drop that keeps a planted foot within the leg's reach, and the
slide measure.  The Blender end-to-end case (a smaller Mixamo rig, Blender's
evaluated pose) is in ``tests/test_blender_animator.py``."""

from __future__ import annotations

import numpy as np
import pytest

from orient_addon import footlock

RATE = 64.0


def rolling_foot(n=20, switch=10, drift=0.01):
    """A flat rigid foot (heel 5 cm behind the ankle, toe 15 cm ahead, on
    the floor) whose free ankle slides +``drift`` m per frame in x; the
    anchor is the heel, then the toe from frame ``switch``."""
    ankle = np.zeros((n, 3))
    ankle[:, 0] = drift * np.arange(n)
    ankle[:, 2] = 0.08
    rel = np.array([[-0.05, 0.0, -0.08], [0.15, 0.0, -0.08]])
    points = ankle[:, None] + rel[None]
    anchor = np.where(np.arange(n) < switch, 0, 1)
    return ankle, points, anchor, rel


def test_lock_holds_the_heel_then_the_toe_where_the_locked_foot_put_it():
    ankle, points, anchor, rel = rolling_foot()
    contact = np.ones(len(ankle), dtype=bool)
    goal = footlock.lock_targets(ankle, points, anchor, contact, RATE)
    locked = goal[:, None] + rel[None]                 # the foot's points on the locked foot
    heel, toe = locked[:10, 0], locked[10:, 1]
    assert np.abs(heel - heel[0]).max() < 1e-12        # the heel holds where it touched down
    assert np.abs(toe - toe[0]).max() < 1e-12
    # across the switch the toe stays where the locked foot had it (not where the free foot is:
    # that would be a 10 cm jump, the drift gathered over the heel's 10 frames)
    assert np.linalg.norm(locked[10, 1] - locked[9, 1]) < 1e-12
    assert footlock.anchor_skate(locked, anchor, contact, RATE)[0] < 1e-12


def test_lock_fades_out_after_lift_off():
    ankle, points, anchor, _ = rolling_foot(n=40)
    contact = np.arange(40) < 20
    goal = footlock.lock_targets(ankle, points, anchor, contact, RATE, release_s=0.15)
    off = np.linalg.norm(goal - ankle, axis=1)
    m = int(round(0.15 * RATE))
    assert off[19] > 0.1
    assert np.all(np.diff(off[19:20 + m]) < 0)         # fades monotonically
    assert np.all(off[20 + m:] == 0)


def test_anchor_skate_counts_the_jump_where_the_anchor_changes():
    ankle, points, anchor, _ = rolling_foot()
    contact = np.ones(len(ankle), dtype=bool)
    total, per_s = footlock.anchor_skate(points, anchor, contact, RATE)
    assert total == pytest.approx(0.01 * 19)          # the free foot: every step, the switch's too
    assert per_s == pytest.approx(0.01 * RATE)


def test_pelvis_drop_brings_an_out_of_reach_goal_to_the_leg_length():
    n = 30
    hip = np.tile([0.0, 0.0, 1.0], (n, 1))
    goal = np.tile([0.3, 0.0, 0.0], (n, 1))            # 1.044 m from the hip, the leg is 1 m
    L = np.ones(n)
    d = footlock.pelvis_drop([hip], [goal], [L], [np.ones(n, bool)], RATE)
    expect = 1.0 - np.sqrt(0.998 ** 2 - 0.3 ** 2)      # |goal − (hip − d ẑ)| = 0.998 L
    assert d == pytest.approx(np.full(n, expect), abs=1e-12)
    assert np.linalg.norm(goal[0] - (hip[0] - [0, 0, d[0]])) == pytest.approx(0.998)
    # within reach, or not locked: no drop
    near = np.tile([0.3, 0.0, 0.2], (n, 1))
    assert not footlock.pelvis_drop([hip], [near], [L], [np.ones(n, bool)], RATE).any()
    assert not footlock.pelvis_drop([hip], [goal], [L], [np.zeros(n, bool)], RATE).any()


def test_pelvis_drop_is_smooth_and_never_short_of_what_a_frame_needs():
    n = 60
    t = np.arange(n)
    hip = np.tile([0.0, 0.0, 1.0], (n, 1))
    goal = np.zeros((n, 3))
    goal[:, 0] = np.where((t >= 20) & (t < 26), 0.3, 0.0)   # out of reach for 6 frames only
    L = np.ones(n)
    locked = np.ones(n, bool)
    d = footlock.pelvis_drop([hip], [goal], [L], locked[None], RATE)
    need = np.where(goal[:, 0] > 0, 1.0 - np.sqrt(0.998 ** 2 - 0.09), 1.0 - 0.998)
    assert np.all(d >= need - 1e-12)
    assert np.abs(np.diff(d)).max() < 0.4 * need.max()  # ramps in and out over several frames
    # the largest leg's need is capped (5 % of the leg)
    far = np.tile([2.0, 0.0, 0.0], (n, 1))
    assert footlock.pelvis_drop([hip], [far], [L], [locked], RATE).max() == pytest.approx(0.05)

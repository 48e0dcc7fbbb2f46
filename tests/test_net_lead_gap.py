"""A unit not heard yet, through the simulated network on a real pty.

The performer's walk and run (``orient3`` noise, seed 0) served by
:func:`core.net.capture.serve_and_capture` with the chest and head units
silent from the start (``bursts`` of :class:`core.net.basestation.
BaseStation`) for 0.08 s (5 frames, within ``core.take.MAX_BRIDGED_GAP``),
0.2 s and 2 s.  The capture stores the identity quaternion for a unit
before its first sample; reading the take must treat those rows as
unknown.  Truth: the simulator's segment orientations (``take.truth``) and
the lossless capture of the same take.

Measured with this file's setup (walk / run, seeds 0, 1, 2; frame-0
posture, worst point on the chest and head, against the truth):
lossless 3.9/1.5/3.9 and 4.5/1.4/3.3 cm; chest and head silent 0.08 s
3.7/1.7/4.5 and 5.0/2.2/3.6 cm (their first sample); 0.2 s or 2 s (rest
pose relative to the pelvis: a walking trunk is not upright) 11.9/3.6/4.6
and 12.7/4.0/4.8 cm.  Before (the stored identity): 67–72 cm.  The default
tracker's final error, lossless → silent (any of the three): walk
0.34 → 0.14, 0.67 → 0.69, 0.39 → 0.08 m; run 1.17 → 0.74, 1.55 → 1.50,
0.54 → 0.82 m — the same before the fix (``body`` takes its centre
from the pelvis alone until the trunk units are heard; ``contact``'s
lossless 0.09/0.75/0.15 and 0.58/1.84/0.66 m do not change either), so the
posture is what this file checks; the bound on the final error guards
against the fill making a tracker worse.  Rerun:
``PYTHONPATH=$PWD .venv/bin/python bench/bench_lead_gap.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from core import quat as Q
from core.body import SEGMENT_INDEX
from core.net.capture import serve_and_capture
from core.take import MAX_BRIDGED_GAP

CHEST, HEAD, PELVIS = SEGMENT_INDEX["chest"], SEGMENT_INDEX["head"], SEGMENT_INDEX["pelvis"]
FINAL_BOUND = 0.4   # m: silent trunk units may cost the default tracker this much final error over lossless


@pytest.fixture(scope="module")
def takes():
    from core.performer import perform
    from core.sim import simulate

    return {name: simulate(perform(name), noise="orient3", seed=0) for name in ("walk", "run")}


def silent(src, tmp_path, dur):
    got, sched = serve_and_capture(src, tmp_path / "cap.otake", speed=16, seed=1,
                                   bursts=[(CHEST, 0.0, dur), (HEAD, 0.0, dur)])
    assert got.n_frames == src.n_frames
    return got


def trunk_error(take, posture0):
    """Worst frame-0 error (m) of the posture points on the chest and head."""
    truth0 = take.body.fk(take.truth.seg_quat[:1])[0]
    on = np.isin(take.body.point_segment, [CHEST, HEAD])
    return float(np.linalg.norm(posture0 - truth0, axis=1)[on].max())


def final_error(take):
    from core.trackers import track_take

    r = track_take(take)
    return float(np.linalg.norm(r.pos[-1] - take.truth.pelvis_pos[-1]))


@pytest.mark.parametrize("name", ["walk", "run"])
def test_a_short_silence_at_the_start_takes_the_first_sample(takes, tmp_path, name):
    src = takes[name]
    lossless, _ = serve_and_capture(src, tmp_path / "ll.otake", speed=16, seed=1)
    got = silent(src, tmp_path, 0.08)
    first = int(np.argmax(got.valid[:, CHEST]))
    assert 0 < first <= MAX_BRIDGED_GAP * got.rate and not got.valid[:first, [CHEST, HEAD]].any()
    np.testing.assert_array_equal(got.quat[:first, CHEST], np.tile(Q.IDENTITY, (first, 1)))   # stored as received
    e = trunk_error(got, got.posture()[0])
    assert e < 0.06 and e < trunk_error(lossless, lossless.posture()[0]) + 0.01, e
    seg = got.segment_quat()
    assert np.degrees(Q.angle_between(seg[:first, CHEST], seg[first, CHEST])).max() < 1e-3
    assert final_error(got) < final_error(lossless) + FINAL_BOUND


@pytest.mark.parametrize("dur", [0.2, 2.0])
def test_a_long_silence_at_the_start_holds_the_rest_pose(takes, tmp_path, dur):
    src = takes["walk"]
    got = silent(src, tmp_path, dur)
    first = int(np.argmax(got.valid[:, CHEST]))
    assert abs(first - dur * got.rate) <= 1 and not got.valid[:first, [CHEST, HEAD]].any()
    seg = got.segment_quat()
    rest = got.body.rest_quat
    want = Q.mul(seg[:first, PELVIS], Q.mul(Q.conj(rest[PELVIS]), rest[CHEST])[None])   # rest pose relative to the pelvis
    assert np.degrees(Q.angle_between(seg[:first, CHEST], want)).max() < 1e-3
    want = Q.mul(seg[:first, CHEST], Q.mul(Q.conj(rest[CHEST]), rest[HEAD])[None])
    assert np.degrees(Q.angle_between(seg[:first, HEAD], want)).max() < 1e-3
    # the truth's trunk is near its rest pose while walking: the posture is a few cm off, not the 0.7 m of the identity
    e = trunk_error(got, got.posture()[0])
    assert e < 0.15, e
    identity = got.body.fk(Q.mul(Q.normalize(got.quat[:1]), Q.conj(got.calibration["mount"])[None]))[0]
    assert trunk_error(got, identity) > 0.3
    # once heard, the units are used as received
    err = np.degrees(Q.angle_between(seg[first:, [CHEST, HEAD]], src.segment_quat()[first:, [CHEST, HEAD]]))
    assert err.max() < 0.05             # the wire's int16 quaternions
    assert final_error(got) < final_error(src) + FINAL_BOUND


def test_live_a_unit_not_heard_yet_holds_its_rest_pose(tmp_path):
    """Live (no look-ahead): ``orient serve --scenario chest:0:1,head:0:1``
    on the sample walk; until the chest is first heard the live segment
    orientations hold the rest pose relative to the parent, then the
    received ones (the mounting calibration applied), as the batch read of
    the captured take does for a silence this long."""
    import time

    from _net_util import ROOT, served
    from core.net.live import LiveTracker
    from core.takefile import read_take

    src_path = ROOT / "sample_data" / "walk.otake"
    src = read_take(src_path)
    with served(src_path, "--speed", 4, "--scenario", "chest:0:1,head:0:1") as (proc, pty):
        live = LiveTracker(pty, body=src.body, calibration=src.calibration, keep=1 << 16,
                           start_pos=src.truth.pelvis_pos[0])
        try:
            deadline = time.monotonic() + 30
            blocks = []
            while (not blocks or blocks[-1].frame_index[-1] < 2 * 64) and time.monotonic() < deadline:
                time.sleep(0.05)
                blocks.extend(live.get())
        finally:
            live.close()
    seg = np.concatenate([b.seg_quat for b in blocks])
    valid = np.concatenate([b.valid for b in blocks])
    fi = np.concatenate([b.frame_index for b in blocks])
    np.testing.assert_array_equal(fi, np.arange(len(fi)))
    first = int(np.argmax(valid[:, CHEST]))
    assert abs(first - 64) <= 1 and valid[:, PELVIS].all()
    rest = src.body.rest_quat
    want = Q.mul(seg[:first, PELVIS], Q.mul(Q.conj(rest[PELVIS]), rest[CHEST])[None])
    assert np.degrees(Q.angle_between(seg[:first, CHEST], want)).max() < 1e-3
    want = Q.mul(seg[:first, CHEST], Q.mul(Q.conj(rest[CHEST]), rest[HEAD])[None])
    assert np.degrees(Q.angle_between(seg[:first, HEAD], want)).max() < 1e-3
    ref = src.segment_quat()[:len(fi)]
    assert np.degrees(Q.angle_between(seg[:, PELVIS], ref[:, PELVIS])).max() < 0.05        # the wire's int16 quaternions
    assert np.degrees(Q.angle_between(seg[first:, CHEST], ref[first:, CHEST])).max() < 0.05
    # the posture is the truth's trunk within a few cm, not the identity's 0.7 m
    truth0 = src.body.fk(src.truth.seg_quat[:1])[0]
    on = np.isin(src.body.point_segment, [CHEST, HEAD])
    assert np.linalg.norm(src.body.fk(seg[:1])[0] - truth0, axis=1)[on].max() < 0.15

"""The whole-body tracker under radio loss, against the simulator's truth.

The performer's walk (``core.performer``, 7.2 m, ``orient3`` noise, seed 0)
with 30 % of the pelvis, chest and head units' samples lost at random — the
units of the default virtual centre — and the chest's first two samples lost
(its orientation, so every trunk unit above it, is unknown until it is
heard).  The lost rows are stored as the wire delivers them
(``core.net.capture``): the last received quaternion and specific force
held, identity and zero before a device's first sample.  The truth is the
simulator's mocap (``take.truth.pelvis_pos``), not the tracker.

Measured with this file's setup (final error, m; loss seeds 0, 1, 2):
lossless 0.34; 30 % loss 0.23, 0.17, 0.44 (``contact`` 0.25, 0.04, 0.30;
the chest unheard until frame 2 leaves the centre: the pelvis alone).
Before the centre used only received samples and known positions: 3.6,
3.4, 0.29 m — the start velocity from the chest's unknown frame-0
position."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from core import quat as Q
from core.body import SEGMENT_INDEX
from core.take import PELVIS, hold_last_valid
from core.trackers import make_tracker, track_take
from core.trackers.body_inputs import tracker_unit_kw, unit_signals

CENTRE = [SEGMENT_INDEX[s] for s in ("pelvis", "chest", "head")]
CHEST = SEGMENT_INDEX["chest"]


@pytest.fixture(scope="module")
def walk():
    from core.performer import perform
    from core.sim import simulate

    return simulate(perform("walk"), noise="orient3", seed=0)


def lose(take, frac, seed, units=CENTRE, chest_late=True):
    """``take`` with ``frac`` of the ``units``' samples lost at random (and
    the chest's first two with ``chest_late``), stored as the wire stores
    them."""
    t = copy.deepcopy(take)
    n = t.n_frames
    rng = np.random.default_rng(seed)
    lost = np.zeros(t.valid.shape, bool)
    lost[:, units] = rng.random((n, len(units))) < frac
    lost[:2, CHEST] |= chest_late
    t.valid = t.valid & ~lost
    t.acc_valid = t.acc_valid & ~lost[:, PELVIS]
    t.unit_acc_valid = t.unit_acc_valid & ~lost
    t.quat = hold_last_valid(t.quat, t.valid, Q.IDENTITY)
    t.unit_acc = hold_last_valid(t.unit_acc, t.unit_acc_valid, 0.0)
    t.acc = hold_last_valid(t.acc, t.acc_valid, 0.0)
    return t


def err(take, r):
    d = np.linalg.norm(r.pos - take.truth.pelvis_pos, axis=1)
    return d[-1], d.max()


def test_thirty_percent_loss_of_the_centre_units_stays_near_lossless(walk):
    final0, worst0 = err(walk, track_take(walk, "body"))
    assert final0 < 0.6
    for seed in (0, 1, 2):
        t = lose(walk, 0.3, seed)
        assert 0.25 < 1.0 - t.valid[:, CENTRE].mean() < 0.35
        final, worst = err(t, track_take(t, "body"))
        assert final < final0 + 0.3 and worst < worst0 + 0.3, (seed, final, worst, final0, worst0)


def test_the_centre_uses_received_samples_only(walk):
    """The centre's acceleration where some of its units are lost is
    nearer the lossless one than the mean of the bridged samples."""
    from core.trackers.body import centre_signals, unit_weights

    t = lose(walk, 0.3, 0, chest_late=False)
    ref = track_take(walk, "body").info["centre_acc"]
    got = track_take(t, "body").info["centre_acc"]
    assert np.count_nonzero(track_take(t, "body").info["centre_weights"]) == 3
    a, pos, seg, ok = unit_signals(t.on_frame_grid()[0])
    bridged = centre_signals(a, pos, unit_weights("trunk"))[0]
    part = ~ok[:, CENTRE].all(axis=1) & ok[:, CENTRE].any(axis=1)
    part[:3] = False
    rms = lambda x: float(np.sqrt(np.mean(np.sum((x[part] - ref[part]) ** 2, axis=1))))  # noqa: E731
    assert rms(got) < 0.6 * rms(bridged), (rms(got), rms(bridged))


def test_streaming_equals_batch_on_the_lossy_take(walk):
    t = lose(walk, 0.3, 1)
    grid = t.on_frame_grid()[0]
    posture, acc, valid = grid.tracker_inputs()
    kw = tracker_unit_kw(*unit_signals(grid))
    mk = lambda: make_tracker("body", t.body, t.rate, start_pos=t.truth.pelvis_pos[0],  # noqa: E731
                              start_vel=t.truth.pelvis_vel[0])
    batch = mk().run(posture, acc, 1.0 / t.rate, valid=valid, **kw)
    tr = mk()
    for k in range(len(posture)):
        r = tr.step(posture[k], acc[k], 1.0 / t.rate, valid=bool(valid[k]), **{n: v[k] for n, v in kw.items()})
        np.testing.assert_allclose(r.pos, batch.pos[k], rtol=0, atol=1e-9, err_msg=f"frame {k}")
        assert r.anchor == batch.anchor[k], f"frame {k}"

"""Lossy radio through the simulated network over a real pty: the default
tracker (``body``) on the performer's walk and run (orient3 noise, 7.2 m
and 9.5 m) keeps its final error at 10 % random loss within 1.5× of the lossless one,
and no loss pattern (1/10/30 % random, one device silent 2 s, all devices
silent 0.5 s, a device that vanishes and comes back, corruption +
duplicates + reordering) makes it diverge.

The 1.5× bar is checked on the mean over three simulations (seeds 0–2): one
take's lossless error can be small by luck (``contact``'s walk seed 0:
0.09 m, seed 1: 0.75 m), and a ratio to a lucky error measures the luck.
Measured with this file's setup, the default ``body`` (final error, m;
lossless → 10 % loss): walk 0.34 → 0.37, 0.67 → 0.67, 0.39 → 0.44 (mean
1.06×); run 1.17 → 1.22, 1.55 → 1.51, 0.54 → 0.53 (mean 1.00×);
``contact``: walk 0.09 → 0.07, 0.75 → 0.73, 0.15 → 0.19, run 0.58 → 1.27,
1.84 → 1.63, 0.66 → 1.08.  Before dropouts were bridged
(``core.take.MAX_BRIDGED_GAP``) ``contact``'s run seed 0 went 0.58 → 1.71 m.

"Diverges" here: the final error, or the worst error along the way, more
than 15 % of the distance travelled beyond the lossless one (the evaluation's
``diverged`` flag is the whole distance, ``core/evaluate.py``).  Measured
worst cases (seed 0, ``body``): walk +0.07 m final (30 % loss), +0.08 m
along the way (all silent 0.5 s); run +0.49 m final and +0.83 m along the
way (all silent 0.5 s, 9 % of 9.5 m).  Before ``body`` took its centre from
received samples and known unit positions it ended 11.8 m off on the walk
at 30 % loss (the chest's first sample lost: docs/tracker-body-accuracy.md, "Radio
loss"); ``contact`` there: walk +0.45 m, run +1.21 m (30 % loss drops 30 %
of the pelvis accelerometer's samples, whose 64 Hz values cannot be
interpolated through a run's impacts).
The server runs in a thread (as in the add-on's simulated network); capture
reads the pty with pyserial."""

from __future__ import annotations

import numpy as np
import pytest

from core.net.basestation import LOSS_PATTERNS  # noqa: E402
from core.net.capture import serve_and_capture  # noqa: E402

PATTERNS = LOSS_PATTERNS
SEEDS = (0, 1, 2)
DIVERGED_FRACTION = 0.15  # of the distance travelled, beyond the lossless error


@pytest.fixture(scope="module")
def performances():
    from core.performer import perform
    from core.sim import simulate

    return {(name, s): simulate(perform(name), noise="orient3", seed=s) for name in ("walk", "run") for s in SEEDS}


def through_pty(take, tmp_path, speed=16.0, **faults):
    return serve_and_capture(take, tmp_path / "cap.otake", speed=speed, seed=1, **faults)


def errors(take):
    from core.trackers import track_take

    r = track_take(take)
    d = np.linalg.norm(r.pos - take.truth.pelvis_pos, axis=1)
    return d[-1], d.max()


def distance(take):
    tp = take.truth.pelvis_pos
    return float(np.sum(np.linalg.norm(np.diff(tp[:, :2], axis=0), axis=1)))


@pytest.mark.parametrize("name", ["walk", "run"])
def test_ten_percent_loss_stays_within_1_5x_of_lossless(performances, tmp_path, name):
    lossless, lossy = [], []
    for s in SEEDS:
        src = performances[name, s]
        lossless.append(errors(src)[0])
        got, sched = through_pty(src, tmp_path, **PATTERNS["loss 10%"])
        assert got.n_frames == src.n_frames
        np.testing.assert_array_equal(got.valid, sched.delivered)  # flagged exactly what was lost
        assert 0.05 < 1.0 - got.valid.mean() < 0.15
        lossy.append(errors(got)[0])
    assert np.all(np.isfinite(lossy))
    assert np.mean(lossy) <= 1.5 * np.mean(lossless), (lossless, lossy)


@pytest.mark.parametrize("name", ["walk", "run"])
def test_no_loss_pattern_makes_the_tracker_diverge(performances, tmp_path, name):
    src = performances[name, 0]
    lossless, lossless_max = errors(src)
    bound = DIVERGED_FRACTION * distance(src)
    assert np.isfinite(lossless)
    for label, faults in PATTERNS.items():
        got, sched = through_pty(src, tmp_path, **faults)
        assert got.n_frames == src.n_frames
        np.testing.assert_array_equal(got.valid, sched.delivered)
        final, worst = errors(got)
        assert np.isfinite(final) and np.isfinite(worst), label
        assert final < lossless + bound, (label, final, lossless, bound)
        assert worst < lossless_max + bound, (label, worst, lossless_max, bound)

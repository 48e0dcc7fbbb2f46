"""Issue 8 §2 through the simulated network over a real pty: the default
tracker on the walk and run performances keeps its final error within 1.5×
of the lossless one at 10 % random loss, and no loss pattern (1/10/30 %
random, one device silent 2 s, all devices silent 0.5 s, a device that
vanishes and comes back, corruption + duplicates + reordering) makes it
diverge: its final and its worst error stay below max(3 × lossless,
lossless + 0.3 m).  (The lossless errors themselves are the default
tracker's: 0.50 m final on the walk, 2.45 m on the run, measured with
this file's setup — orient3 noise, whose clipped gyros the device filter
now recovers; 2.1 m and 6.8 m before.)  The server runs in a thread (as in the add-on's simulated
network); capture reads the pty with pyserial."""

from __future__ import annotations

import numpy as np
import pytest

from core.net.basestation import LOSS_PATTERNS  # noqa: E402
from core.net.capture import serve_and_capture  # noqa: E402

PATTERNS = LOSS_PATTERNS


@pytest.fixture(scope="module")
def performances():
    from core.performer import perform
    from core.sim import simulate

    return {name: simulate(perform(name), noise="orient3", seed=0) for name in ("walk", "run")}


def through_pty(take, tmp_path, speed=16.0, **faults):
    return serve_and_capture(take, tmp_path / "cap.otake", speed=speed, seed=1, **faults)


def errors(take):
    from core.trackers import track_take

    r = track_take(take)
    d = np.linalg.norm(r.pos - take.truth.pelvis_pos, axis=1)
    return d[-1], d.max()


@pytest.mark.parametrize("name", ["walk", "run"])
def test_tracking_degrades_gracefully_under_loss(performances, tmp_path, name):
    src = performances[name]
    lossless, lossless_max = errors(src)
    assert np.isfinite(lossless)
    for label, faults in PATTERNS.items():
        got, sched = through_pty(src, tmp_path, **faults)
        assert got.n_frames == src.n_frames
        np.testing.assert_array_equal(got.valid, sched.delivered)  # flagged exactly what was lost
        final, worst = errors(got)
        assert np.isfinite(final) and np.isfinite(worst), label
        if label == "loss 10%":  # issue 8 §2: within 1.5x of lossless (measured: walk 1.22x, run 0.69x)
            assert final <= 1.5 * lossless, (label, final, lossless)
        # "diverges" = the final error, or the worst error along the way, beyond max(3x lossless, lossless + 0.3 m);
        # measured worst cases: walk all-silent 0.5 s 1.71x (0.86 m), run one silent 2 s 1.13x
        assert final < max(3.0 * lossless, lossless + 0.3), (label, final, lossless)
        assert worst < max(3.0 * lossless_max, lossless_max + 0.3), (label, worst, lossless_max)

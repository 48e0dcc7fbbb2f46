"""core.root_motion's ground-path smoothing, against analytic truth.

A pelvis walking along +x at a steady speed while swaying sideways at the
stride rate: a zero-phase Gaussian of sigma ``s`` passes a sinusoid of
frequency ``f`` with the gain ``exp(-2 π² f² s²)`` (the Fourier transform of
the Gaussian) and a straight line unchanged, so the ground path's sway
amplitude — and what is left on the pelvis — is known for every smoothing.
"""

from __future__ import annotations

import numpy as np
import pytest

from core import root_motion as RM
from core.errors import OrientInputError

RATE = 60.0
F_SWAY = 0.9          # Hz, a walking stride
AMP = 0.05            # m, sideways sway
SPEED = 1.2           # m/s


def _walk(seconds=20.0, yaw_amp=0.2):
    t = np.arange(int(seconds * RATE)) / RATE
    p = np.stack([SPEED * t, AMP * np.sin(2 * np.pi * F_SWAY * t), np.full_like(t, 0.95)], axis=1)
    yaw = 0.3 + yaw_amp * np.sin(2 * np.pi * F_SWAY * t)       # heading wobbles at the stride rate
    q = np.stack([np.cos(yaw / 2), 0 * t, 0 * t, np.sin(yaw / 2)], axis=1)
    return t, p, q, yaw


def test_zero_smoothing_is_the_raw_pelvis_path():
    t, p, q, yaw = _walk()
    for mode in ("OBJECT", "IN_PLACE"):
        s = RM.split_root_motion(p, q, RATE, mode, 0.0)
        assert np.allclose(s.ground[:, :2], p[:, :2], atol=1e-12)
        assert np.allclose(s.ground[:, 2], 0.0)
        assert np.allclose(s.heading, yaw, atol=1e-9)
    inplace = RM.split_root_motion(p, q, RATE, "IN_PLACE", 0.0)
    assert np.allclose(inplace.pelvis[:, :2], p[:1, :2], atol=1e-12)    # no horizontal motion left at all
    assert np.allclose(inplace.pelvis[:, 2], p[:, 2])


@pytest.mark.parametrize("sigma", [0.1, 0.2, 0.4, 1.0])
def test_the_sway_left_on_the_pelvis_follows_the_gaussian_gain(sigma):
    t, p, q, yaw = _walk()
    s = RM.split_root_motion(p, q, RATE, "OBJECT", sigma)
    inner = (t > 4 * sigma + 1.0) & (t < t[-1] - 4 * sigma - 1.0)     # away from the ends' padding
    gain = np.exp(-2 * np.pi ** 2 * F_SWAY ** 2 * sigma ** 2)
    sway_root = s.ground[inner, 1]
    sway_pelvis = p[inner, 1] - s.ground[inner, 1]
    ref = AMP * np.sin(2 * np.pi * F_SWAY * t[inner])
    assert np.allclose(sway_root, gain * ref, atol=2e-4 * AMP + 1e-6)
    assert np.allclose(sway_pelvis, (1 - gain) * ref, atol=2e-4 * AMP + 1e-6)
    assert np.allclose(s.ground[inner, 0], SPEED * t[inner], atol=1e-9)         # a line passes unchanged
    h_ref = 0.3 + 0.2 * gain * np.sin(2 * np.pi * F_SWAY * t[inner])
    assert np.allclose(s.heading[inner], h_ref, atol=1e-4)


def test_more_smoothing_leaves_more_sway_on_the_pelvis():
    t, p, q, _ = _walk()
    inner = (t > 5.0) & (t < t[-1] - 5.0)           # the ends pad with their own value ("nearest")
    rms = [float(np.sqrt(np.mean(np.sum((p[inner, :2] - RM.split_root_motion(p, q, RATE, "OBJECT", s)
                                         .ground[inner, :2]) ** 2, axis=1))))
           for s in (0.0, 0.1, 0.4, 1.0)]
    assert rms[0] < 1e-12
    assert rms[0] < rms[1] < rms[2] < rms[3]
    assert rms[3] == pytest.approx(AMP / np.sqrt(2), rel=0.05)        # all of the sway, as an RMS


@pytest.mark.parametrize("bad", [-0.1, "-1", "abc", "", None, float("nan"), float("inf"), "1e999", 1e6,
                                 RM.MAX_SMOOTH_S + 0.01])
def test_a_bad_smoothing_is_one_input_error_naming_the_option(bad):
    with pytest.raises(OrientInputError) as e:
        RM.parse_smoothing(bad, "--root-smoothing")
    assert str(e.value).startswith("--root-smoothing: expected a smoothing in seconds")
    t, p, q, _ = _walk(2.0)
    with pytest.raises(OrientInputError):
        RM.split_root_motion(p, q, RATE, "OBJECT", bad)


def test_good_smoothings_parse():
    assert RM.parse_smoothing("0") == 0.0
    assert RM.parse_smoothing(" 0.25 ") == 0.25
    assert RM.parse_smoothing(2) == 2.0
    assert RM.parse_smoothing(RM.MAX_SMOOTH_S) == RM.MAX_SMOOTH_S
    assert RM.DEFAULT_SMOOTH_S == 0.4

"""Foot-mounted INS (core/trackers/foot_ins.py): an analytic stride, the
simulator's mocap, and the real NeuRA walk against Vicon."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_path
from core import quat as Q
from core.take import GRAVITY
from core.trackers import foot_ins as F

RATE = 100.0


def _min_jerk(tau):
    """Minimum-jerk position, velocity and acceleration profiles of τ ∈ [0, 1]
    (Flash & Hogan, J. Neurosci. 5(7), 1985): s = 10τ³ − 15τ⁴ + 6τ⁵ and its τ-derivatives."""
    s = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
    ds = 30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4
    dds = 60 * tau - 180 * tau ** 2 + 120 * tau ** 3
    return s, ds, dds


def analytic_strides(strides, T=0.6, still=0.8, lift=0.12, pitch=0.9, bias=(0.0, 0.0, 0.0)):
    """A foot unit standing ``still`` s, then swinging through each
    horizontal displacement of ``strides`` (K, 2) m in ``T`` s (minimum
    jerk, lifted by ``lift`` m and pitched by up to ``pitch`` rad on the
    way), standing ``still`` s after each: ``(f (N, 3) specific force in the
    unit's frame (+ ``bias``), quat (N, 4), true position (N, 3), true
    stationary mask (N,))`` at :data:`RATE`, every derivative analytic."""
    n_still, n_sw = int(still * RATE), int(T * RATE)
    pos, acc, ang, rest = [], [], [], []
    p0 = np.zeros(3)
    for k, d in enumerate(np.vstack([np.asarray(strides, float), np.zeros((1, 2))])):
        pos.append(np.tile(p0, (n_still, 1)))
        acc.append(np.zeros((n_still, 3)))
        ang.append(np.zeros(n_still))
        rest.append(np.ones(n_still, bool))
        if k == len(strides):
            break
        tau = np.arange(n_sw) / n_sw
        s, _, dds = _min_jerk(tau)
        dxy = np.r_[d, 0.0]
        u = 1 - tau                            # lift 64·h·τ³(1−τ)³: zero acceleration at both ends
        z = 64 * lift * tau ** 3 * u ** 3
        zdd = 64 * lift * (6 * tau * u ** 3 - 18 * tau ** 2 * u ** 2 + 6 * tau ** 3 * u) / T ** 2
        pos.append(p0 + s[:, None] * dxy + z[:, None] * [0, 0, 1])
        acc.append(dds[:, None] * dxy / T ** 2 + zdd[:, None] * [0, 0, 1])
        ang.append(pitch * np.sin(np.pi * tau) ** 2)
        rest.append(np.zeros(n_sw, bool))
        p0 = p0 + dxy
    pos, acc, ang, rest = (np.concatenate(x) for x in (pos, acc, ang, rest))
    q = Q.from_axis_angle(np.array([0.0, 1.0, 0.0]), ang)
    f = Q.rotate_inv(q, acc - GRAVITY) + np.asarray(bias, float)
    return f, q, pos, rest


STRIDES = np.array([[1.2, 0.1], [1.35, -0.2], [0.8, 0.6]])


def test_analytic_strides_recovered():
    f, q, pos, rest = analytic_strides(STRIDES)
    st = F.stance_mask(f, q, RATE)
    # every detected stance sample is truly still, and every stance is found
    assert not (st & ~rest).any()
    s, e = F.runs(st)
    assert len(s) == len(STRIDES) + 1
    a = Q.rotate(q, f) + GRAVITY
    p = F.zupt_positions(a, st, 1 / RATE)
    mid, disp = F.stride_displacements(p, st)
    np.testing.assert_allclose(disp[:, :2], STRIDES, atol=2e-3)
    np.testing.assert_allclose(disp[:, 2], 0.0, atol=2e-3)
    # the whole swing (the lift included) within a few mm of the truth
    assert np.abs(p - (pos - pos[mid[0]]))[~rest].max() < 0.005


def test_zupt_removes_an_accelerometer_bias():
    """A constant 0.2 m/s² bias along the sensor's x axis: without the
    velocity updates it would move the foot 0.5·b·t² (≈ 0.7 m over the
    2.7 s from the first stance to the end); with them each stride stays
    within 1 cm."""
    f, q, pos, rest = analytic_strides(STRIDES, bias=(0.2, 0.0, 0.0))
    st = F.stance_mask(f, q, RATE)
    a = Q.rotate(q, f) + GRAVITY
    _, disp = F.stride_displacements(F.zupt_positions(a, st, 1 / RATE), st)
    np.testing.assert_allclose(disp[:, :2], STRIDES, atol=0.01)
    # the plain double integral drifts far off: the updates matter
    v = np.cumsum(a, axis=0) / RATE
    plain = np.cumsum(v, axis=0) / RATE
    assert np.linalg.norm(plain[-1, :2] - STRIDES.sum(axis=0)) > 0.1


def test_redirect_strides_keeps_guide_direction_and_ins_length():
    """Guide strides along +x, INS strides 10 % longer and turned by 30°:
    the redirected strides are along +x with the INS lengths (half window
    0), or with the lengths' common ratio (a large window)."""
    f, q, pos, rest = analytic_strides(np.array([[1.0, 0.0], [1.2, 0.0], [0.9, 0.0]]))
    st = rest.copy()
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    ins = pos.copy()
    ins[:, :2] = 1.1 * pos[:, :2] @ np.array([[c, s], [-s, c]])
    out = F.redirect_strides(ins, st, pos, 0)
    _, d = F.stride_displacements(out, st)
    np.testing.assert_allclose(d[:, :2], 1.1 * np.array([[1.0, 0.0], [1.2, 0.0], [0.9, 0.0]]), atol=1e-9)
    out = F.redirect_strides(ins, st, pos, 1000)
    _, d = F.stride_displacements(out, st)
    np.testing.assert_allclose(d[:, 0], 1.1 * np.array([1.0, 1.2, 0.9]), atol=1e-9)


def test_anchored_path_follows_the_feet():
    """A performer standing 1 s on both feet, then walking 12 s at 1.2 m/s with
    one foot planted in turn; the tracker's path 10 % short (its steps too
    short), the posture's pelvis → foot vectors exact: with the feet's true
    positions the corrected path is the true one; without stances it is
    the tracker's path unchanged; the vertical is always the tracker's."""
    n = 1300
    k = np.arange(n)
    true = np.c_[1.2 * np.maximum(k - 100, 0) / RATE, 0.05 * np.sin(k / 30.0), np.full(n, 0.9)]
    path = true * [0.9, 1, 1] + [0, 0, 0.01]
    st = np.zeros((n, 2), bool)
    st[:100] = True
    phase = (k // 100) % 2
    st[100:, 0] = phase[100:] == 1
    st[100:, 1] = phase[100:] == 0
    feet = np.zeros((n, 2, 3))
    for fi in range(2):
        s, e = F.runs(st[:, fi])
        for a, b in zip(s, e):
            feet[a:b + 1, fi] = true[(a + b) // 2] * [1, 1, 0] + [0, 0.1 * (2 * fi - 1), 0]
    rel = feet - true[:, None]
    out = F.anchored_path(path, st, feet, rel)
    mids = np.sort(np.concatenate([(s + e) // 2 for s, e in (F.runs(st[:, 0]), F.runs(st[:, 1]))]))
    np.testing.assert_allclose(out[mids, :2], true[mids, :2], atol=1e-9)       # exact at the knots
    inner = slice(mids[0], mids[-1] + 1)        # between them the tracker's shape, corrected linearly
    np.testing.assert_allclose(out[inner, 0], true[inner, 0], atol=2e-3)
    np.testing.assert_allclose(out[:, 2], path[:, 2])
    assert np.abs(F.anchored_path(path, np.zeros_like(st), feet, rel) - path).max() == 0
    # only the lengths from the feet, the directions from the tracker's foot path: its sideways sway is
    # not shortened, so the feet's ±0.1 m sideways steps come out ~10 % long: within 1.5 cm sideways
    lo = F.anchored_path(path, st, feet, rel, half_window=0)
    np.testing.assert_allclose(lo[mids, 0], true[mids, 0], atol=1e-4)
    np.testing.assert_allclose(lo[mids, 1], true[mids, 1], atol=0.015)


def test_simulated_walk_strides_match_the_mocap():
    """The DeepMimic long walk through the simulator (ideal sensors, 64 Hz):
    each foot unit's stance-to-stance stride from its INS against the
    mocap's own unit position (pelvis + forward kinematics + lever arm)
    between the same stance middles.  Measured: mean −0.015 / −0.020 m,
    RMS 0.019 / 0.021 m over 24–25 strides of ~1.2 m — the mocap's feet are
    not quite still in stance (median 0.014 / 0.020 m/s at mid-stance),
    which no zero-velocity update can see."""
    shared_path("deepmimic", "humanoid3d_long_walk1.txt")
    from core import evaluate as E
    from core.body import SEGMENT_INDEX
    from core.sim import simulate
    from core.trackers.body_inputs import lever_arms, unit_positions

    spec = next(c for c in E.CLIPS if c.name == "dm_long_walk1")
    take = simulate(E.load_clip(spec), noise="ideal", seed=0, rate=64.0)
    st, pos = F.take_foot_signals(take)
    tr = take.truth
    true = tr.pelvis_pos[:, None] + unit_positions(take.body, tr.seg_quat, lever_arms(take))[
        :, [SEGMENT_INDEX[f] for f in F.FEET]]
    pts = [take.body.points_on(f) for f in F.FEET]
    for fi in range(2):
        # detected stances lie in the mocap's contacts of that foot
        contact = tr.contacts[:, pts[fi]].any(axis=1)
        assert (st[:, fi] & contact).sum() / st[:, fi].sum() > 0.97
        mid, d = F.stride_displacements(pos[:, fi], st[:, fi])
        lt = np.linalg.norm(np.diff(true[mid, fi, :2], axis=0), axis=1)
        li = np.linalg.norm(d[:, :2], axis=1)
        big = lt > 0.3
        assert big.sum() >= 20
        err = (li - lt)[big]
        assert abs(err.mean()) < 0.03 and np.sqrt(np.mean(err ** 2)) < 0.03


@pytest.fixture(scope="module")
def neura_take(tmp_path_factory):
    d = shared_path("real_imu", "neura_s02_walk")
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    import bench_real as B
    from core import evaluate_real as R
    from core.takefile import read_take

    if not B.importer_available():
        pytest.skip("this tree has no orient import")
    take = read_take(B.import_take(tmp_path_factory.mktemp("neura") / "walk.otake", d))
    return take, R.load_neura_reference(d)


@pytest.mark.slow
def test_real_walk_stances_and_strides_against_vicon(neura_take):
    """Stance vs the reviewed labels, and stride lengths vs Vicon's ankle
    (``?TIO``) markers.  Measured: precision 0.77, recall 1.00; right foot
    mean +0.021 m, RMS 0.022 m over 4 strides of 1.2–1.6 m; left foot 4 of 5
    within 0.03 m (the fifth, the turn, +0.18 m at the ankle marker, −0.07 m
    at the toe's)."""
    from core import evaluate_real as R

    take, ref = neura_take
    st, pos = F.take_foot_signals(take)
    w0, w1 = R.NEURA_WINDOW
    pr = R.contact_precision_recall(st[w0:w1 + 1], ref.steps)
    assert pr["precision"] > 0.7 and pr["recall"] > 0.95
    errs = []
    for fi, key in enumerate("LR"):
        mid, _ = F.stride_displacements(pos[:, fi], st[:, fi])
        mid = mid[(mid >= w0) & (mid <= w1)]
        lv = np.linalg.norm(np.diff(ref.vicon[key + "TIO"][mid - w0, :2], axis=0), axis=1)
        li = np.linalg.norm(np.diff(pos[mid, fi, :2], axis=0), axis=1)
        errs.append((li - lv)[lv > 0.3])
    assert len(errs[1]) >= 4 and np.sqrt(np.mean(errs[1] ** 2)) < 0.04
    assert np.sum(np.abs(errs[0]) < 0.04) >= 4
    assert np.median(np.abs(np.concatenate(errs))) < 0.03


@pytest.mark.slow
def test_real_walk_path_with_foot_ins_lengths(neura_take):
    """The default tracker's path with each stride's length from the foot
    INS, scored as bench/bench_real.py scores: measured 3.66 % → 0.91 %,
    RMS 0.179 → 0.145 m (one scale per foot for the whole take: 2.11 %)."""
    from core import evaluate_real as R
    from core.trackers import track_take

    take, ref = neura_take
    res = track_take(take, "contact")
    base = R.score_path("contact", take.times, res.pos, ref)
    out = R.score_path("foot INS", take.times, F.foot_ins_path(take, res.pos, half_window=0), ref)
    assert base.pct > 3.0
    assert out.pct < 1.5 and out.rms_h < base.rms_h - 0.02
    whole = R.score_path("foot INS", take.times, F.foot_ins_path(take, res.pos, half_window=1000), ref)
    assert whole.pct < base.pct - 1.0


# ----------------------------------------------------- the body tracker's opt-in
def test_body_option_is_off_by_default_and_checked():
    from core.errors import OrientInputError
    from core.trackers import check_tracker_params, tracker_parameters
    from core.trackers.param_specs import parameter_specs

    assert tracker_parameters("body")["foot_ins"] is None
    spec = {p.name: p for p in parameter_specs("body")}["foot_ins"]
    assert spec.kind == "OPTIONAL" and spec.unit == "strides" and spec.doc
    assert check_tracker_params("body", {"foot_ins": 2}) == {"foot_ins": 2}
    with pytest.raises(OrientInputError, match="foot_ins"):
        check_tracker_params("body", {"foot_ins": -1})


@pytest.mark.slow
def test_body_option_on_the_real_walk(neura_take):
    """``track_take(take, "body", foot_ins=2)`` is the body path with the
    foot INS's stride lengths over ±2 strides (:func:`foot_ins.units_path`),
    scored as bench/bench_real.py scores: measured 3.87 % → 1.15 %, RMS
    0.179 → 0.128 m; off (None) the path is the plain body tracker's."""
    from core import evaluate_real as R
    from core.trackers import track_take

    take, ref = neura_take
    plain = track_take(take, "body")
    off = track_take(take, "body", foot_ins=None)
    np.testing.assert_array_equal(off.pos, plain.pos)
    on = track_take(take, "body", foot_ins=2)
    np.testing.assert_allclose(on.pos, F.foot_ins_path(take, plain.pos, half_window=2), atol=1e-9)
    np.testing.assert_array_equal(on.pos[:, 2], plain.pos[:, 2])
    s0 = R.score_path("body", take.times, plain.pos, ref)
    s1 = R.score_path("body+foot_ins", take.times, on.pos, ref)
    assert s0.pct > 3.0 and s1.pct < 1.6 and s1.rms_h < s0.rms_h - 0.03

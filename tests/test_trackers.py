"""Trackers on analytic cases (no simulator): truth comes from closed-form
trajectories in tests/trackers_synth.py, never from the code under test."""

from __future__ import annotations

import numpy as np
import pytest

import trackers_synth as S
from core import quat as Q
from core.body import BodyModel, N_SEGMENTS
from core.errors import OrientInputError
from core.take import GRAVITY, Take, Truth
from core.trackers import DEFAULT_TRACKER, TRACKERS, make_tracker, track_take
from core.trackers.ctkf import p_h0

ALL = ("int", "lp", "ict", "ctkf", "contact")


def _run(name, sc, acc=None, **kw):
    kw.setdefault("start_pos", sc["pos"][0])
    if name in ("int", "ctkf"):
        kw.setdefault("start_vel", sc["vel"][0])
    tr = make_tracker(name, sc["body"], 1.0 / sc["dt"], **kw)
    return tr.run(sc["posture"], sc["acc"] if acc is None else acc, sc["dt"], truth_vel=sc["vel"])


def _err(r, sc):
    return np.linalg.norm(r.pos - sc["pos"], axis=1)


@pytest.fixture(scope="module")
def walk():
    return S.two_foot_walk(duration=12.0)


@pytest.fixture(scope="module")
def jump():
    return S.ballistic_jump()


@pytest.fixture(scope="module")
def planted():
    return S.planted_rotation()


# ------------------------------------------------------------- registry
def test_registry_and_default():
    assert set(TRACKERS) == set(ALL) | {"body"}   # body: tests/test_body_tracker.py
    assert DEFAULT_TRACKER == "body"
    with pytest.raises(OrientInputError, match="one of"):
        make_tracker("kalman", BodyModel.builtin(), 64.0)
    with pytest.raises(TypeError):
        make_tracker("contact", BodyModel.builtin(), 64.0, not_a_parameter=1)


def test_p_h0_is_two_sided_normal_tail():
    # Eq. 6: 2Φ(−|d|): 1 at d=0, 0.0455 at d=2, 0.0027 at d=3
    np.testing.assert_allclose(p_h0(np.array([0.0, 1.0, 2.0, 3.0, -2.0])),
                               [1.0, 0.3173105, 0.0455003, 0.0026998, 0.0455003], atol=1e-6)


# ------------------------------------------------- streaming == batch
@pytest.mark.parametrize("name", ALL)
def test_streaming_equals_batch(name, jump):
    sc = jump
    n = len(sc["pos"])
    valid = np.ones(n, bool)
    if name in ("ctkf", "contact"):
        valid[[20, 21, 22, 60, 61, 90]] = False     # dropouts: predicted, not measured
    kw = dict(start_pos=sc["pos"][0], start_vel=sc["vel"][0] * (name in ("int", "ctkf")))
    tr = make_tracker(name, sc["body"], 64.0, **kw)
    batch = tr.run(sc["posture"], sc["acc"], sc["dt"], truth_vel=sc["vel"], valid=valid)
    tr2 = make_tracker(name, sc["body"], 64.0, **kw)
    extra = {}
    for k in range(n):
        if name == "ict":
            extra = {"truth_vel": sc["vel"][k]}
        r = tr2.step(sc["posture"][k], sc["acc"][k], sc["dt"], valid=bool(valid[k]), **extra)
        np.testing.assert_allclose(r.pos, batch.pos[k], rtol=0, atol=1e-9, err_msg=f"frame {k}")
        assert r.anchor == batch.anchor[k], f"frame {k}"
        if r.contact_prob is not None:
            np.testing.assert_allclose(r.contact_prob, batch.contact_prob[k], rtol=0, atol=1e-9)


# -------------------------------------- a point planted, body rotating
def test_planted_point_pelvis_follows(planted):
    sc = planted
    j = sc["point"]
    for name in ("lp", "ict"):
        r = _run(name, sc)
        np.testing.assert_allclose(r.pos, sc["pos"], atol=1e-9, err_msg=name)
        assert np.all(r.anchor[1:] == j), name
    r = _run("ctkf", sc)
    assert _err(r, sc).max() < 3e-3          # a filter: leans on the acceleration too
    assert np.mean(r.anchor[1:] == j) > 0.97
    # the contact tracker starts at rest (true start velocity 0.47 m/s): it
    # may lag for the first frames, then holds the planted point exactly
    r = _run("contact", sc)
    e = _err(r, sc)
    assert e.max() < 0.015 and e[-1] < 1e-3
    assert np.mean(r.anchor[16:] == j) > 0.98
    anchor_world = r.pos[16:] + sc["posture"][16:, j]
    slide = np.linalg.norm(anchor_world - anchor_world[0], axis=1)
    assert slide.max() < 2e-3               # no foot skate
    # Int drifts (slightly) even with exact acceleration: discretisation only
    assert _err(_run("int", sc), sc).max() < 2e-3


# ----------------------------------- ballistic flight between contacts
def test_ballistic_flight(jump):
    sc = jump
    flight = sc["flight"]
    dist = np.linalg.norm(sc["pos"][-1, :2] - sc["pos"][0, :2])
    assert dist > 0.6
    for name in ("ctkf", "contact"):
        r = _run(name, sc)
        e = _err(r, sc)
        assert e[-1] < 0.05, (name, e[-1])        # "lands within a few cm"
        assert e.max() < 0.06, (name, e.max())
        # the velocity update is rejected through the flight (a frame or two
        # of latency at take-off and touchdown allowed)
        assert r.info["rejected"][flight].mean() > 0.85, name
    # the contact tracker: touchdown lands the feet where they are
    r = _run("contact", sc)
    feet = sc["contacts"][-1]
    inner = np.flatnonzero(flight)[2:-2]          # a frame or two of latency
    assert r.contact_prob[inner][:, feet].max() < 0.5
    # LP and ICT assume constant contact: they stop in flight
    for name in ("lp", "ict"):
        assert _err(_run(name, sc), sc)[-1] > 0.3, name


# --------------------------------------------- constant accelerometer bias
def test_constant_bias_estimated_and_bounded(walk):
    sc = walk
    b = np.array([0.10, -0.08, 0.05])                 # m/s², ≈ 0.6° of tilt
    acc = sc["acc"] + b
    t = sc["times"]
    ei = _err(_run("int", sc, acc), sc)
    half = np.searchsorted(t, t[-1] / 2)
    # Int: quadratic drift ½|b|t² (exact acceleration otherwise)
    np.testing.assert_allclose(ei[-1], 0.5 * np.linalg.norm(b) * t[-1] ** 2, rtol=0.02)
    assert 3.5 < ei[-1] / ei[half] < 4.5
    r = _run("contact", sc, acc)
    e = _err(r, sc)
    assert e.max() < 0.05, e.max()
    np.testing.assert_allclose(r.info["bias"][-1], b, atol=0.01)
    # vertical stays put (position lock + floor level)
    assert np.abs(r.pos[:, 2] - sc["pos"][:, 2]).max() < 0.02


def test_contact_tracker_walk_contacts_and_skate(walk):
    sc = walk
    r = _run("contact", sc)
    assert _err(r, sc).max() < 0.05
    truth = sc["contacts"]
    a = r.anchor
    ok = a >= 0
    # the anchor is a truly planted point, but for ≤ 3 frames of latency at
    # each lift-off (the quintic swing moves the foot < 1 cm in 3 frames)
    wrong = np.flatnonzero(ok & ~truth[np.arange(len(a)), np.maximum(a, 0)])
    assert np.mean(truth[np.flatnonzero(ok), a[ok]]) > 0.9
    runs = np.split(wrong, np.flatnonzero(np.diff(wrong) > 1) + 1)
    assert max(len(x) for x in runs) <= 3
    assert np.mean(ok[1:]) > 0.97                    # a walk has no flight
    # foot skate: a truly planted anchor's estimated world position slides
    # < 5 mm per contact (after the first second: the tracker starts at rest)
    world = r.pos + sc["posture"][np.arange(len(a)), np.maximum(a, 0)]
    planted = ok & truth[np.arange(len(a)), np.maximum(a, 0)]
    planted[:64] = False
    for j in np.unique(a[ok]):
        runs = np.flatnonzero(np.diff(np.r_[0, ((a == j) & planted).astype(int), 0]))
        for s0, s1 in zip(runs[::2], runs[1::2]):
            seg = world[s0:s1, :2]
            assert np.linalg.norm(seg - seg[0], axis=1).max() < 0.005


# ------------------------------------------------- lock-out recovery
def test_gate_lockout_recovers(walk):
    """A knock on the pelvis unit (15 m/s² for 0.2 s) throws the a-priori
    velocity 3 m/s off: every candidate falls out of the gate.  Without the
    recovery the filter stays locked out and becomes Int; with it the
    contacts are re-acquired within a second."""
    sc = walk
    acc = sc["acc"].copy()
    k0 = 4 * 64
    acc[k0:k0 + 13] += [15.0, 0.0, 5.0]
    stuck = _run("contact", sc, acc, sigma_reacq=0.0)
    assert stuck.info["rejected"][k0 + 13:].mean() > 0.8
    r = _run("contact", sc, acc)
    back = np.flatnonzero(~r.info["rejected"][k0 + 13:])
    assert back.size and back[0] < 64
    assert r.info["rejected"][k0 + 128:].mean() < 0.03
    e = _err(r, sc)
    assert e[-1] < 0.25 * _err(stuck, sc)[-1]
    # after recovery the error stops growing
    assert abs(e[-1] - e[k0 + 128]) < 0.05


# ------------------------------------------------------------ smoother
def test_smoother_separate_option(jump):
    sc = jump
    tr = make_tracker("contact", sc["body"], 64.0, start_pos=sc["pos"][0])
    causal = tr.run(sc["posture"], sc["acc"], sc["dt"])
    smooth = tr.run(sc["posture"], sc["acc"], sc["dt"], smooth=True)
    np.testing.assert_allclose(smooth.info["pos_filtered"], causal.pos, atol=1e-12)
    assert not np.allclose(smooth.pos, causal.pos, atol=1e-6)
    # the smoothed path is at least as good, and better through the flight
    ec, es = _err(causal, sc), _err(smooth, sc)
    assert np.sqrt(np.mean(es ** 2)) <= np.sqrt(np.mean(ec ** 2)) + 1e-4
    assert es[sc["flight"]].max() <= ec[sc["flight"]].max() + 1e-4


def test_smoother_with_bias(walk):
    sc = walk
    acc = sc["acc"] + np.array([0.1, -0.08, 0.05])
    tr = make_tracker("contact", sc["body"], 64.0, start_pos=sc["pos"][0])
    r = tr.run(sc["posture"], acc, sc["dt"], smooth=True)
    assert _err(r, sc).max() < 0.05


# ----------------------------------------- covariances stay SPD, long runs
@pytest.mark.parametrize("name", ["ctkf", "contact"])
def test_covariance_spd_long_random_run(name):
    """5000 frames of random postures (random walks, random floor touches,
    random dropouts) and random accelerations: P stays symmetric positive
    definite and finite every frame."""
    rng = np.random.default_rng(7)
    body = BodyModel.builtin()
    n, npts = 5000, body.n_points
    rest = body.rest_points()
    drift = np.cumsum(rng.normal(0, 0.004, (n, npts, 3)), axis=0)
    drift -= 0.02 * np.cumsum(drift, axis=0) / np.arange(1, n + 1)[:, None, None]
    posture = rest[None] + drift
    flights = rng.random(n) < 0.05
    posture[flights] += rng.normal(0, 0.05, (flights.sum(), npts, 3))
    acc = rng.normal(0, 3.0, (n, 3)) + 2.0 * np.sin(np.arange(n)[:, None] / 30.0)
    valid = rng.random(n) > 0.03
    tr = make_tracker(name, body, 64.0)
    worst = np.inf
    for k in range(n):
        tr.step(posture[k], acc[k], 1 / 64, valid=bool(valid[k]))
        P = tr._P
        assert np.all(np.isfinite(P))
        Ps = P if P.ndim == 3 else P[None]
        np.testing.assert_allclose(Ps, np.swapaxes(Ps, -1, -2), atol=1e-12)
        worst = min(worst, np.linalg.eigvalsh(Ps).min())
    assert worst > 0


# ------------------------------------------------------------ track_take
def _take_from(sc, truth=True):
    n = len(sc["pos"])
    quat = np.tile(Q.IDENTITY, (n, N_SEGMENTS, 1))
    acc_spec = sc["acc"] - GRAVITY           # identity pelvis orientation
    tr = None
    if truth:
        tr = Truth(times=sc["times"], pelvis_pos=sc["pos"], pelvis_vel=sc["vel"],
                   seg_quat=quat, contacts=sc["contacts"], point_names=sc["body"].point_names)
    return Take(rate=64.0, frame_index=np.arange(n), quat=quat, valid=np.ones((n, N_SEGMENTS), bool),
                acc=acc_spec, acc_valid=np.ones(n, bool), body=sc["body"], header={}, truth=tr)


def test_track_take_ict_refuses_without_truth(jump):
    take = _take_from(jump, truth=False)
    with pytest.raises(OrientInputError, match="truth"):
        track_take(take, "ict")
    r = track_take(take, "int")
    assert np.allclose(r.pos[0], 0.0)                   # header start_pos default
    take.header["start_pos"] = [1.0, 2.0, 0.9]
    assert np.allclose(track_take(take, "contact").pos[0], [1.0, 2.0, 0.9])


def test_track_take_uses_truth_start(jump):
    take = _take_from(jump, truth=True)
    r = track_take(take, "int")
    np.testing.assert_allclose(r.pos[0], jump["pos"][0])
    # identity posture (T-pose rest): Int only — double integration of the
    # exact acceleration from the true start velocity
    assert np.linalg.norm(r.pos[-1] - jump["pos"][-1]) < 0.1
    with pytest.raises(OrientInputError, match="smoother"):
        track_take(take, "lp", smooth=True)


def test_lp_locks_height_to_floor():
    """Listing 1: at every transition the anchor height becomes the floor."""
    body = BodyModel.builtin()
    rest = body.rest_points()
    n = 40
    posture = np.repeat(rest[None], n, axis=0)
    hl, hr = body.point_index("heel_l"), body.point_index("heel_r")
    posture[:20, hr, 2] += 0.01      # left heel lowest first
    posture[20:, hl, 2] += 0.01      # then the right heel
    posture[20:, hr, 2] -= 0.005
    tr = make_tracker("lp", body, 64.0, floor=0.0, start_pos=[0, 0, 1.0])
    r = tr.run(posture, np.zeros((n, 3)))
    assert np.all(r.anchor[:20] == hl) and np.all(r.anchor[20:] == hr)
    np.testing.assert_allclose(r.pos[0], [0, 0, 1.0])
    world_anchor = r.pos[20:] + posture[20:, hr]
    np.testing.assert_allclose(world_anchor[:, 2], 0.0, atol=1e-12)


def test_contact_learns_a_second_floor_level():
    """Walking up onto a 0.2 m platform: the contact tracker learns the new
    floor level and keeps the height; LP, whose floor is fixed, ends 0.2 m low."""
    sc = S.two_foot_walk(duration=12.0, step_at=6.0, step_h=0.2)
    r = _run("contact", sc)
    floors = r.info["floors"]
    assert len(floors) == 2
    np.testing.assert_allclose(floors[1] - floors[0], 0.2, atol=0.02)
    assert np.abs(r.pos[:, 2] - sc["pos"][:, 2]).max() < 0.03
    assert _err(r, sc)[-1] < 0.05
    lp = _run("lp", sc)
    assert abs(lp.pos[-1, 2] - sc["pos"][-1, 2]) > 0.15


def test_free_fall_cue_releases_contacts_at_take_off(jump):
    """In flight the pelvis's specific force |a − g| is ≈ 0: no ground
    reaction, so nothing can be planted — the feet's contact probability
    collapses on the first flight frame."""
    sc = jump
    fl = np.flatnonzero(sc["flight"])
    feet = sc["contacts"][-1]
    with_cue = _run("contact", sc)
    without = _run("contact", sc, f_free=None)
    assert with_cue.contact_prob[fl[0], feet].max() < 0.01
    assert without.contact_prob[fl[0], feet].max() > 0.05
    assert with_cue.info["rejected"][fl].mean() >= without.info["rejected"][fl].mean()


def test_track_take_fills_missing_frames(walk):
    """A take with frames missing from the file (no device heard for 5
    frames): the missing frames get rows of their own (every device
    invalid) at constant dt — exactly as if they had been received invalid,
    so a gap this short is bridged like any dropout — and the result has
    one row per frame of the take."""
    sc = {k: (v[:320] if isinstance(v, np.ndarray) and len(v) == len(walk["pos"]) else v)
          for k, v in walk.items()}
    full = _take_from(sc)
    keep = np.ones(320, bool)
    keep[100:105] = False
    quat = full.quat[keep]
    gap = Take(rate=64.0, frame_index=full.frame_index[keep], quat=quat, valid=full.valid[keep],
               acc=full.acc[keep], acc_valid=full.acc_valid[keep], body=full.body, header={},
               truth=Truth(times=sc["times"][keep], pelvis_pos=sc["pos"][keep], pelvis_vel=sc["vel"][keep],
                           seg_quat=quat, contacts=sc["contacts"][keep], point_names=sc["body"].point_names))
    for name in ("int", "contact"):
        r = track_take(gap, name)
        assert r.pos.shape == (keep.sum(), 3) and r.anchor.shape == (keep.sum(),)
        ref = track_take(full, name).pos[keep]
        np.testing.assert_allclose(r.pos[:100], ref[:100], atol=1e-12)   # identical before the gap
    # missing from the file == present but invalid (the same rows, bridged)
    lost = Take(rate=64.0, frame_index=full.frame_index, quat=full.quat, valid=full.valid & keep[:, None],
                acc=full.acc, acc_valid=full.acc_valid & keep, body=full.body, header={}, truth=full.truth)
    for name in ("int", "contact"):
        np.testing.assert_allclose(track_take(gap, name).pos, track_take(lost, name).pos[keep], atol=1e-12)
    # the contact tracker re-anchors after the gap (its time axis was kept):
    # within 2 cm of the uninterrupted run (0.9 mm), while Int, which has
    # nothing to re-anchor on, keeps what the gap cost it: the bridged
    # acceleration's interpolation error (up to 0.2 m/s² over the 5 frames)
    # stays in its velocity, 4.2 cm after 3 s
    assert np.abs(track_take(gap, "contact").pos - track_take(full, "contact").pos[keep]).max() < 0.02
    assert np.abs(track_take(gap, "int").pos - track_take(full, "int").pos[keep]).max() > 0.02


def test_dropout_acceleration_fades_to_zero():
    """Through a dropout the last valid acceleration fades with
    DROPOUT_ACC_TAU (analytic: a·exp(−g·dt/τ) g frames in), zero before the
    first valid frame; streaming (step) and batch (run) use the same
    values: Int's velocity gained over a long gap is a·dt·Σ_g exp(−g·dt/τ)
    (trapezoid over the frames), not the held a times the gap."""
    from core.body import BodyModel
    from core.trackers.base import DROPOUT_ACC_TAU, dropout_acc

    dt = 1 / 64
    acc = np.zeros((80, 3))
    acc[:, 0] = 10.0                      # 10 m/s² along x, held through the gap by the take
    valid = np.ones(80, bool)
    valid[:3] = False                     # before the first valid frame
    valid[20:60] = False                  # a 0.625 s gap
    got = dropout_acc(acc, valid, dt)
    g = np.arange(1, 41)
    np.testing.assert_allclose(got[20:60, 0], 10.0 * np.exp(-g * dt / DROPOUT_ACC_TAU), rtol=1e-12)
    assert (got[:3] == 0).all() and (got[valid] == acc[valid]).all()
    body = BodyModel.builtin()
    post = np.zeros((80, body.n_points, 3))
    trk = make_tracker("int", body, 64.0)
    batch = trk.run(post, acc, dt, valid=valid)
    trk.reset()
    stream = np.array([trk.step(post[k], acc[k], dt, valid[k]).pos for k in range(80)])
    np.testing.assert_allclose(stream, batch.pos, atol=1e-12)
    dv = batch.info["vel"][60, 0] - batch.info["vel"][19, 0]
    w = np.r_[1.0, np.exp(-g * dt / DROPOUT_ACC_TAU), 1.0]           # frames 19..60
    want = float(np.sum(0.5 * (w[:-1] + w[1:]) * 10.0 * dt))
    assert abs(dv - want) < 1e-9 and dv < 0.1 * 10.0 * 41 * dt, (dv, want)


# ------------------------------------------- rolling on the back's ring points
def test_rolling_disc_follows_centre_with_ring_points():
    """A rigid disc (the built-in body's pelvis rolling ring) rolls without
    slipping through 150°: the contact tracker's pelvis follows the analytic
    centre path to within a few mm, handing the anchor on along the ring;
    with the back point alone (no ring) it is dragged > 5 cm."""
    sc = S.rolling_disc()
    body = sc["body"]
    assert len(body.point_names) == 11 and sc["radius"] == pytest.approx(0.06 * 1.75)
    dist = abs(sc["pos"][-1, 1] - sc["pos"][0, 1])
    assert dist == pytest.approx(sc["radius"] * np.radians(150.0))
    r = _run("contact", sc, start_vel=sc["vel"][0])
    e = _err(r, sc)
    assert e.max() < 0.006 and e[-1] < 0.003, (e.max(), e[-1])
    used = set(np.unique(r.anchor[r.anchor >= 0]).tolist())
    assert len(used) >= 8                          # the anchor walks along the ring
    ok = r.anchor >= 0
    k = np.flatnonzero(ok)
    h = sc["pos"][k, 2] + sc["posture"][k, r.anchor[k], 2]       # the anchor's true height
    assert h.max() < 0.006                         # ... on a point within one ring step of the contact
    # no ring: the back point only
    j = body.point_index("sacrum")
    one = BodyModel(body.offsets, body.rest_quat, ["sacrum"], body.point_segment[[j]], body.point_local[[j]])
    tr = make_tracker("contact", one, 1.0 / sc["dt"], start_pos=sc["pos"][0], start_vel=sc["vel"][0])
    r1 = tr.run(sc["posture"][:, [j]], sc["acc"], sc["dt"])
    assert np.linalg.norm(r1.pos - sc["pos"], axis=1)[-1] > 0.05


def test_body_rolling_rings_geometry():
    """The ring points of every back point lie on a circle in the sagittal
    plane, centred on the segment's vertical axis, 15° apart."""
    from core.body import RING_ANGLES_DEG, RING_BACK_POINTS
    b = BodyModel.builtin(rings=True)
    assert BodyModel.builtin().n_points == b.n_points - 30      # opt-in
    rest = b.rest_points()
    joints = b.rest_joints()
    fwd = np.array([0.0, -1.0, 0.0])
    for back, seg in RING_BACK_POINTS:
        p0 = rest[b.point_index(back)]
        s = b.point_segment[b.point_index(back)]
        radius = float(np.dot(joints[s] - p0, fwd))
        centre = p0 + radius * fwd
        for deg in RING_ANGLES_DEG:
            p = rest[b.point_index(f"{back}{deg:+d}")]
            assert b.point_segment[b.point_index(f"{back}{deg:+d}")] == s
            assert np.linalg.norm(p - centre) == pytest.approx(radius, abs=1e-9)
            assert p[0] == pytest.approx(centre[0], abs=1e-9)          # sagittal plane
            ph = np.arctan2(p[2] - centre[2], -np.dot(p - centre, fwd))
            assert np.degrees(ph) == pytest.approx(deg, abs=1e-6)


def _peel_errors(sc, **kw):
    """The contact tracker on a peeling take-off scenario: (worst horizontal
    take-off velocity error over the first 3 flight frames, m/s; final
    horizontal position error, m; |bias| just before take-off, m/s²)."""
    k2 = sc["take_off"]
    tr = make_tracker("contact", sc["body"], rate=64.0, start_pos=sc["pos"][0], start_vel=sc["vel"][0], **kw)
    r = tr.run(sc["posture"], sc["acc"], sc["dt"])
    ev = np.linalg.norm(r.info["vel"][k2:k2 + 3, :2] - sc["vel"][k2:k2 + 3, :2], axis=1).max()
    ep = np.linalg.norm(r.pos[-1, :2] - sc["pos"][-1, :2])
    return ev, ep, np.abs(r.info["bias"][k2 - 1, :2]).max()


@pytest.mark.parametrize("v_peel", [0.3, 0.8])
def test_peeling_toe_take_off_velocity(v_peel):
    """A foot that slides through the last 6 stance frames before a ballistic
    take-off (a peeling toe) must not drag the take-off velocity: the lock's
    slip test against the acceleration-only prediction from 6 frames back
    flags those frames and the release undoes them.  Without it
    (``n_rollback=0``) the lock follows the point and the flight starts
    0.05–0.2 m/s off and lands 3–8 cm off."""
    sc = S.peeling_take_off(v_peel=v_peel)
    ev, ep, _ = _peel_errors(sc)
    assert ev < 0.03, ev            # analytic take-off velocity within 3 cm/s
    assert ep < 0.01, ep
    ev0, ep0, _ = _peel_errors(sc, n_rollback=0)
    assert ev0 > 0.15 * v_peel and ep0 > 0.03, (ev0, ep0)


@pytest.mark.parametrize("kw", [dict(n_rollback=0, lp_switch=None, f_free=None, b_max=None, pda_bias_min=None),
                                dict(floor_tol=0.005, t_newfloor=0.05), dict(b_max=0.05, gate=2.0)])
def test_contact_options_streaming_equals_batch(kw):
    """With its optional mechanisms off, several floor levels learned or an
    active bias cap, streaming ``step`` and batch ``run`` stay the same
    recursion (with dropouts)."""
    sc = S.peeling_take_off(v_peel=0.6, n_peel=16)
    n = len(sc["pos"])
    valid = np.ones(n, bool)
    valid[[20, 21, 60, 90]] = False
    tr = make_tracker("contact", sc["body"], 64.0, start_pos=sc["pos"][0], start_vel=sc["vel"][0], **kw)
    batch = tr.run(sc["posture"], sc["acc"], sc["dt"], valid=valid)
    if "floor_tol" in kw:
        assert len(batch.info["floors"]) > 1
    tr2 = make_tracker("contact", sc["body"], 64.0, start_pos=sc["pos"][0], start_vel=sc["vel"][0], **kw)
    for k in range(n):
        r = tr2.step(sc["posture"][k], sc["acc"][k], sc["dt"], valid=bool(valid[k]))
        np.testing.assert_allclose(r.pos, batch.pos[k], rtol=0, atol=1e-9, err_msg=f"frame {k}")
        assert r.anchor == batch.anchor[k], f"frame {k}"


def test_two_pass_relabelling_no_early_touchdown(jump):
    """Offline two-pass contact re-labelling (``two_pass=True``) on the
    analytic ballistic jump: in the last frames of the flight the descending
    feet's candidate velocities come close enough to the predicted pelvis
    velocity that the causal filter's soft (PDA) update treats them as
    planted 1–2 frames before the closed-form touchdown, and the pelvis
    ends up 3–4 cm off after the landing.  The time-reversed pass reaches
    those frames from the planted side and gives the still-falling feet
    probability ≈ 0, so the final forward pass ignores them: within 1 cm of
    the closed-form path throughout, and the causal result is unchanged
    (``pos_causal``, the batch ``run`` without the option)."""
    sc = jump
    td = int(np.flatnonzero(sc["flight"])[-1]) + 1       # first stance frame after the flight

    def run(**kw):
        tr = make_tracker("contact", sc["body"], rate=64.0, start_pos=sc["pos"][0], start_vel=sc["vel"][0], **kw)
        return tr.run(sc["posture"], sc["acc"], sc["dt"])

    causal = run()
    e0 = np.linalg.norm(causal.pos - sc["pos"], axis=1)
    assert e0[td:td + 8].max() > 0.03, e0[td:td + 8]
    two = run(two_pass=True)
    e2 = np.linalg.norm(two.pos - sc["pos"], axis=1)
    assert e2.max() < 0.01, (e2.argmax(), e2.max())
    feet = S._foot_mask(sc["body"])
    assert two.info["prob_backward"][td - 3:td - 1][:, feet].max() < 0.1
    assert np.array_equal(two.info["pos_causal"], causal.pos)
    smoothed = make_tracker("contact", sc["body"], rate=64.0, start_pos=sc["pos"][0],
                            start_vel=sc["vel"][0]).run(sc["posture"], sc["acc"], sc["dt"], smooth=True, two_pass=True)
    assert np.linalg.norm(smoothed.pos - sc["pos"], axis=1).max() < 0.01


def test_two_pass_with_dropouts_and_step_stays_causal(jump):
    """``two_pass`` over a take with dropouts: the backward pass's missing
    intervals get weight 1 (no veto), the output has the take's shape, and
    a tracker constructed with ``two_pass=True`` still streams the causal
    filter (``step`` equals the plain tracker's)."""
    sc = jump
    n = len(sc["pos"])
    valid = np.ones(n, bool)
    valid[[20, 21, 60, 90]] = False
    kw = dict(start_pos=sc["pos"][0], start_vel=sc["vel"][0])
    r = make_tracker("contact", sc["body"], 64.0, two_pass=True, **kw).run(sc["posture"], sc["acc"], sc["dt"],
                                                                           valid=valid)
    assert r.pos.shape == (n, 3) and np.isfinite(r.pos).all()
    assert np.all(r.info["prob_backward"][[21, 22, 61, 91]] == 1.0)
    assert np.linalg.norm(r.pos[-1] - sc["pos"][-1]) < 0.02
    a = make_tracker("contact", sc["body"], 64.0, two_pass=True, **kw)
    b = make_tracker("contact", sc["body"], 64.0, **kw)
    for k in range(n):
        ra = a.step(sc["posture"][k], sc["acc"][k], sc["dt"], valid=bool(valid[k]))
        rb = b.step(sc["posture"][k], sc["acc"][k], sc["dt"], valid=bool(valid[k]))
        assert np.array_equal(ra.pos, rb.pos) and ra.anchor == rb.anchor


# ---------------------------------------------------- fixed-label smoother
def _fl_tracker(sc, **kw):
    return make_tracker("contact", sc["body"], 64.0, start_pos=sc["pos"][0], start_vel=sc["vel"][0], **kw)


def test_fixed_label_integrates_flights_exactly():
    """No label anywhere: the smoother is double integration of the measured
    acceleration (bias prior 0, nothing to learn it from), exact for a
    constant acceleration: ``x0 + v0 t + a t²/2`` (closed form)."""
    from core.trackers.fixed_label import fixed_label_run

    body = BodyModel.builtin()
    n = 200
    t = np.arange(n) / 64.0
    a, x0, v0 = np.array([0.3, -0.2, 0.1]), np.array([1.0, 2.0, 1.0]), np.array([0.5, 0.0, -0.1])
    tr = make_tracker("contact", body, 64.0, start_pos=x0, start_vel=v0)
    post = np.repeat(body.rest_points()[None], n, axis=0)
    r = fixed_label_run(tr, post, np.repeat(a[None], n, axis=0), 1 / 64.0, labels=np.full(n, -1))
    truth = x0 + v0 * t[:, None] + 0.5 * a * t[:, None] ** 2
    assert np.abs(r.pos - truth).max() < 1e-5
    assert np.abs(r.info["vel"] - (v0 + a * t[:, None])).max() < 1e-5


def test_fixed_label_jump_true_and_agreed_labels(jump):
    """The closed-form ballistic jump: with the true contact labels (the
    lowest truly planted point per frame, none in the flight) the solved
    path is within 3 mm of the closed form (the anchors constant, the flight
    integrated, the vertical from the lowest point on the floor); with the
    labels agreed by the two filter passes it is within 1 cm throughout —
    no flight frame is labelled (the causal pass's 1–2 early touchdown
    frames are not agreed) — where the causal filter is 3–4 cm off after
    the landing."""
    from core.trackers.fixed_label import fixed_label_run

    sc = jump
    z = sc["posture"][:, :, 2]
    c = sc["contacts"]
    lab = np.where(c.any(axis=1), np.where(c, z, np.inf).argmin(axis=1), -1)
    r = fixed_label_run(_fl_tracker(sc), sc["posture"], sc["acc"], sc["dt"], labels=lab)
    assert _err(r, sc).max() < 0.003
    r = fixed_label_run(_fl_tracker(sc), sc["posture"], sc["acc"], sc["dt"])
    assert _err(r, sc).max() < 0.01, _err(r, sc).max()
    assert np.all(r.anchor[sc["flight"]] < 0)
    assert np.array_equal(r.info["pos_causal"], _fl_tracker(sc).run(sc["posture"], sc["acc"], sc["dt"]).pos)


def test_fixed_label_learns_a_constant_bias():
    """Standing still with a constant accelerometer bias (0.08, −0.05,
    0.04) m/s² (double integration: 4 m off after 10 s): the labelled feet
    hold the pelvis within 1 mm and the bias states recover the bias within
    0.005 m/s² after the first 1.5 s."""
    from core.trackers.fixed_label import fixed_label_run

    sc = S.biased_stand()
    r = fixed_label_run(_fl_tracker(sc), sc["posture"], sc["acc"], sc["dt"])
    assert (r.anchor >= 0).mean() > 0.99
    assert np.abs(r.pos - sc["pos"]).max() < 0.001
    assert np.abs(r.info["bias"][96:] - sc["bias"]).max() < 0.005


def test_fixed_label_follows_a_labelled_slide():
    """The limitation by design: labels are not gated again, so a foot that
    slides while both passes keep it planted drags the pelvis.  The peeling
    take-off (feet sliding 0.5 m/s through the last 6 stance frames, 4.7 cm):
    the peeling frames are labelled and the pelvis ends 0.5–1.1 × the slide
    off, where the causal filter's peel-off undo + RTS ends within 1 cm."""
    from core.trackers.fixed_label import fixed_label_run

    sc = S.peeling_take_off(v_peel=0.5, n_peel=6)
    k2 = sc["take_off"]
    slide = 6 / 64.0 * 0.5
    r = fixed_label_run(_fl_tracker(sc), sc["posture"], sc["acc"], sc["dt"])
    assert np.all(r.anchor[k2 - 6:k2 - 1] >= 0)
    assert 0.5 * slide < _err(r, sc)[-1] < 1.1 * slide
    rts = _fl_tracker(sc).run(sc["posture"], sc["acc"], sc["dt"], smooth=True)
    assert _err(rts, sc)[-1] < 0.01


def test_fixed_label_leaves_the_tracker_and_dropouts(jump):
    """``fixed_label_run`` restores the tracker it borrows (its batch ``run``
    is ``np.array_equal`` before and after, start state unchanged), and a
    take with dropouts keeps its shape with no label on an invalid frame."""
    from core.trackers.fixed_label import fixed_label_run, segments

    sc = jump
    tr = _fl_tracker(sc)
    before = tr.run(sc["posture"], sc["acc"], sc["dt"], smooth=True)
    sp, sv = tr.start_pos.copy(), tr.start_vel.copy()
    n = len(sc["pos"])
    valid = np.ones(n, bool)
    valid[[20, 21, 60, 90]] = False
    r = fixed_label_run(tr, sc["posture"], sc["acc"], sc["dt"], valid=valid)
    assert r.pos.shape == (n, 3) and np.isfinite(r.pos).all()
    assert np.all(r.anchor[~valid] < 0)
    assert np.linalg.norm(r.pos[-1] - sc["pos"][-1]) < 0.02
    after = tr.run(sc["posture"], sc["acc"], sc["dt"], smooth=True)
    assert np.array_equal(before.pos, after.pos) and np.array_equal(before.anchor, after.anchor)
    assert np.array_equal(tr.start_pos, sp) and np.array_equal(tr.start_vel, sv)
    segs, sid = segments(np.array([-1, 2, 2, 3, -1, -1, 3, 3]))
    assert segs.tolist() == [[1, 3, 2], [3, 4, 3], [6, 8, 3]]
    assert sid.tolist() == [-1, 0, 0, 1, -1, -1, 2, 2]


# ------------------------------- the filter's maths against a textbook KF
def _textbook_kf(sc, acc, j, prm, start_vel):
    """An independent dense Kalman filter + RTS smoother of the model the
    ``contact`` docstring writes down, for a stance locked on point ``j``
    from frame 1 on: per axis s = [x, v, b, A], x ← x + v dt + (ā − b)
    dt²/2, v ← v + (ā − b) dt; at frame 1 the anchor A := x + p_j (noise
    r_pos); every frame p_j = A − x on x and y (r_pos) and x_z = L − min p_z
    on z (r_lowz, L the first frame's floor).  Written from the equations,
    element by element (np.linalg.inv, no Joseph shortcut), not from the
    tracker's code."""
    dt, post = sc["dt"], sc["posture"]
    n = len(post)
    F = np.array([[1, dt, -dt * dt / 2, 0], [0, 1, -dt, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    Q = np.zeros((4, 4))
    q = prm.sigma_acc ** 2
    Q[:2, :2] = q * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
    Q[2, 2], Q[3, 3] = prm.sigma_bias ** 2 * dt, prm.sigma_slip ** 2 * dt
    T = np.eye(4)
    T[3] = [1, 0, 0, 0]
    zmin = post[:, :, 2].min(axis=1)
    floor = sc["pos"][0, 2] + zmin[0]
    out = np.zeros((n, 3, 4))
    smooth = np.zeros((n, 3, 4))
    for a in range(3):
        x = np.array([sc["pos"][0, a], start_vel[a], 0.0, sc["pos"][0, a]])
        P = np.diag([1e-6, prm.sigma_vel0 ** 2, prm.sigma_bias0 ** 2, 1.0])
        xs, Ps, xms, Pms, Fs = [x], [P], [x], [P], [np.eye(4)]
        for k in range(1, n):
            u = 0.5 * (acc[k - 1, a] + acc[k, a])
            Fk = F
            x = F @ x + np.array([dt * dt / 2, dt, 0, 0]) * u
            P = F @ P @ F.T + Q
            if k == 1:
                Fk = T @ F
                x = T @ x + np.array([0, 0, 0, post[k, j, a]])
                P = T @ P @ T.T
                P[3, 3] += prm.r_pos ** 2
            xms.append(x), Pms.append(P), Fs.append(Fk)
            if a < 2:
                H, z, R = np.array([-1.0, 0, 0, 1]), post[k, j, a], prm.r_pos ** 2
            else:
                H, z, R = np.array([1.0, 0, 0, 0]), floor - zmin[k], prm.r_lowz ** 2
            S = H @ P @ H + R
            K = P @ H / S
            x = x + K * (z - H @ x)
            P = P - np.outer(K, H @ P)
            xs.append(x), Ps.append(P)
        out[:, a] = xs
        sm = [xs[-1]]
        for k in range(n - 2, -1, -1):
            G = Ps[k] @ Fs[k + 1].T @ np.linalg.inv(Pms[k + 1])
            sm.insert(0, xs[k] + G @ (sm[0] - xms[k + 1]))
        smooth[:, a] = sm
    return out, smooth


def test_locked_stance_equals_a_textbook_kalman_filter():
    """Standing still on a biased, noisy accelerometer: the tracker locks the
    lowest point at frame 1 and holds it, and its position, velocity and
    bias — filtered and RTS-smoothed — equal an independent dense Kalman
    filter of the documented model (``_textbook_kf``) to 1e-9 m, m/s,
    m/s²; the bias estimate converges on the true bias."""
    from core.trackers.contact import ContactParams

    sc = S.biased_stand(duration=4.0)
    rng = np.random.default_rng(3)
    acc = sc["acc"] + rng.normal(0.0, 0.05, sc["acc"].shape)
    v0 = np.array([0.02, -0.01, 0.0])
    tr = make_tracker("contact", sc["body"], 64.0, start_pos=sc["pos"][0], start_vel=v0)
    r = tr.run(sc["posture"], acc, sc["dt"], smooth=True)
    j = int(r.anchor[1])
    assert np.all(r.anchor[1:] == j) and r.info["locked"][1:].all()
    kf, rts = _textbook_kf(sc, acc, j, ContactParams(), v0)
    np.testing.assert_allclose(r.info["pos_filtered"], kf[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.info["vel_filtered"], kf[:, :, 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.info["bias"], kf[:, :, 2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.pos, rts[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.info["vel"], rts[:, :, 1], rtol=0, atol=1e-9)
    assert np.abs(r.info["bias"][-1] - sc["bias"]).max() < 0.02
    assert np.abs(r.pos - sc["pos"]).max() < 0.005


def _textbook_pda(post, acc, dt, x0, prm):
    """An independent implementation of the ``contact`` docstring's soft
    association for a body of one point that never locks: per frame the
    prediction, the likelihood ``L = π exp(−d²/2) W f`` against
    ``L_0 = exp(−gate²/2)``, β = L/(L_0 + L), Bar-Shalom's PDA update
    (combined innovation βν, covariance (1−β)P + βP_c + (βν² − (βν)²) K Kᵀ),
    no bias gain under ``pda_bias_min``, the floor measurement when β ≥ ½,
    the lock-out noise after ``t_lockout``.  Dense per-axis loops."""
    n = len(post)
    F = np.array([[1, dt, -dt * dt / 2, 0], [0, 1, -dt, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    Bu = np.array([dt * dt / 2, dt, 0, 0])
    Q = np.zeros((4, 4))
    Q[:2, :2] = prm.sigma_acc ** 2 * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
    Q[2, 2], Q[3, 3] = prm.sigma_bias ** 2 * dt, prm.sigma_slip ** 2 * dt
    Qr = np.zeros((4, 4))
    Qr[1, 1] = prm.sigma_reacq ** 2 * dt
    x = np.array([[x0[a], 0.0, 0.0, x0[a]] for a in range(3)])
    P = np.array([np.diag([1e-6, prm.sigma_vel0 ** 2, prm.sigma_bias0 ** 2, 1.0])] * 3)
    floor = x0[2] + post[0, 0, 2]
    L0 = np.exp(-0.5 * prm.gate ** 2)
    t_free = 0.0
    pos, beta_out = [x[:, 0].copy()], [0.0]
    for k in range(1, n):
        ab = 0.5 * (acc[k - 1] + acc[k])
        for a in range(3):
            x[a] = F @ x[a] + Bu * ab[a]
            P[a] = F @ P[a] @ F.T + Q + (Qr if t_free > prm.t_lockout else 0)
        vj = -(post[k, 0] - post[k - 1, 0]) / dt
        S = P[:, 1, 1] + prm.r_vel ** 2
        nu = vj - x[:, 1]
        dh = x[2, 0] + post[k, 0, 2] - floor
        spec = np.linalg.norm(acc[k] + [0, 0, 9.80665])
        f = 1 / (1 + np.exp(-(spec - prm.f_free) / prm.f_width))
        L = np.exp(-0.5 * np.sum(nu ** 2 / S)) * (np.exp(-0.5 * (dh / prm.floor_sigma) ** 2) + prm.floor_eps) * f
        beta = L / (L0 + L)
        beta_out.append(beta)
        if beta > 1e-3:
            for a in range(3):
                K = P[a][:, 1] / S[a]
                if beta < prm.pda_bias_min:
                    K[2] = 0.0
                x[a] = x[a] + K * beta * nu[a]
                IKH = np.eye(4) - np.outer(K, [0, 1, 0, 0])
                Pc = IKH @ P[a] @ IKH.T + prm.r_vel ** 2 * np.outer(K, K)
                P[a] = (1 - beta) * P[a] + beta * Pc + max(beta * nu[a] ** 2 - (beta * nu[a]) ** 2, 0) * np.outer(K, K)
        if beta >= 0.5:
            zmin = post[k, 0, 2]
            if abs(x[2, 0] + zmin - floor) <= max(prm.floor_tol, prm.floor_gate * np.sqrt(P[2, 0, 0] + prm.r_lowz ** 2)):
                H = np.array([1.0, 0, 0, 0])
                Sz = H @ P[2] @ H + prm.r_lowz ** 2
                K = P[2] @ H / Sz
                x[2] = x[2] + K * (floor - zmin - x[2, 0])
                P[2] = P[2] - np.outer(K, H @ P[2])
        t_free = 0.0 if beta >= 0.5 else t_free + dt
        x[:, 2] = np.clip(x[:, 2], -prm.b_max, prm.b_max)
        pos.append(x[:, 0].copy())
    return np.array(pos), np.array(beta_out)


def test_soft_association_equals_a_textbook_pda_filter():
    """A one-point body that never locks (``p_lock=1``): the point stands,
    then slides, jumps and stands again, so its contact probability runs
    from ≈ 0 to ≈ 1.  The tracker's path and contact probabilities equal the
    independent PDA filter ``_textbook_pda`` to 1e-9 m."""
    from core.trackers.contact import ContactParams

    body = BodyModel.builtin()
    j = body.point_index("sacrum")
    one = BodyModel(body.offsets, body.rest_quat, ["sacrum"], body.point_segment[[j]], body.point_local[[j]])
    rng = np.random.default_rng(5)
    n, dt = 400, 1 / 64.0
    t = np.arange(n) * dt
    p = np.zeros((n, 1, 3))
    p[:, 0] = [0.0, 0.0, -0.9]
    slide = (t > 1.5) & (t < 2.5)
    p[slide, 0, 0] -= 0.4 * (t[slide] - 1.5)            # the point slides (the pelvis moves)
    p[t >= 2.5, 0, 0] -= 0.4
    hop = (t > 3.5) & (t < 4.0)
    p[hop, 0, 2] += 0.03 * np.sin(np.pi * (t[hop] - 3.5) / 0.5)
    p += rng.normal(0, 0.002, p.shape)
    acc = rng.normal(0, 0.3, (n, 3))
    x0 = np.array([0.3, -0.2, 0.9])
    prm = ContactParams(p_lock=1.0, p_release=1.0)
    tr = make_tracker("contact", one, 64.0, start_pos=x0, p_lock=1.0, p_release=1.0)
    r = tr.run(p, acc, dt)
    assert not r.info["locked"].any()
    pos, beta = _textbook_pda(p, acc, dt, x0, prm)
    assert beta.min() < 0.1 and beta.max() > 0.95 and np.any((beta > 0.5) & (beta < 0.9))
    np.testing.assert_allclose(r.contact_prob[:, 0], beta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.pos, pos, rtol=0, atol=1e-9)

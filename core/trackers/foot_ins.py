"""Foot-mounted strapdown inertial navigation with zero-velocity updates.

Each foot unit is navigated on its own, independent of the leg mounting
and of the body's segment lengths (Foxlin, "Pedestrian tracking with
shoe-mounted inertial sensors", IEEE CG&A 25(6), 2005; Skog et al.,
"Zero-velocity detection — an algorithm evaluation", IEEE TBME 57(11), 2010):

1. **Stance** (:func:`shoe_statistic`, :func:`stance_mask`): Skog's SHOE
   detector on the unit's own signals, the specific force ``f`` (sensor
   frame, m/s²) and the angular rate ``ω`` (rad/s, from consecutive device
   quaternions, :func:`angular_rate`), over a window of ``W`` samples::

       T_k = 1/W Σ_{j∈W(k)} ( |f_j − g f̄/|f̄||² / σ_a² + |ω_j|² / σ_ω² )

   with ``f̄`` the window's mean specific force and ``g`` = 9.80665 m/s²;
   the foot stands still where ``T_k < γ``.
2. **Per-stride integration with zero-velocity updates**
   (:func:`zupt_positions`): the unit's world acceleration
   ``a = R_dev f + g_vec`` (:meth:`core.take.Take.unit_acc_world`) is
   integrated once over each swing (last stance sample → first stance
   sample of the next stance); the velocity at the swing's end is not zero
   because of bias and orientation errors, so the linear drift that makes
   it zero at both stances is removed (the closed-form ZUPT of a constant
   acceleration error), and the corrected velocity is integrated again.
   Stance velocity is zero.  The result is each foot unit's path in the
   world frame (metres, relative to its first frame).
3. **Pelvis path** (:func:`anchored_path`): at the middle of a foot's
   stance the pelvis is the INS position of that foot's unit minus the
   unit's position relative to the pelvis from the posture
   (:func:`core.trackers.body_inputs.unit_positions`); its horizontal
   difference to a tracker's path at these knots (averaged where both
   feet's coincide), interpolated linearly in time between them, corrects
   that path's horizontal progress; between the knots the path keeps the
   tracker's own shape.  The vertical stays the tracker's.  The foot
   units' worlds differ in heading (on the real NeuRA walk by ~10°), so by
   default only each stride's *length* is taken from the INS, its
   direction from the tracker's own foot path (:func:`redirect_strides`).

Frames: world Z up, right-handed, metres, seconds; quaternions (w, x, y, z).
"""

from __future__ import annotations

import numpy as np

from .. import quat as Q
from ..body import SEGMENT_INDEX
from ..take import GRAVITY

#: Gravity magnitude, m/s².
G = 9.80665
#: SHOE detector noise scales: specific force (m/s²) and angular rate (rad/s).
SIGMA_A = 0.1
SIGMA_G = 0.2
#: SHOE window (s) and threshold (dimensionless; chosen on the NeuRA walk
#: against its reviewed stance labels: precision 0.77, recall 1.00, both
#: feet pooled; γ from 10 to 40 moves its path by ≤ 0.15 %,
#: docs/experiments/real-walk.md).
WINDOW_S = 0.05
GAMMA = 20.0
#: Stances shorter than this (s) are ignored (a foot turning through zero rate in swing).
MIN_STANCE_S = 0.04
#: A foot with fewer stance-to-stance strides than this in a take is not used.
MIN_STRIDES = 4
#: The two foot segments, left first.
FEET = ("foot_l", "foot_r")


def angular_rate(quat, rate):
    """(N, 3) angular rate in the unit's own frame, rad/s, of device
    quaternions ``quat`` (N, 4) sampled at ``rate`` Hz:
    ``ω_k = rotvec(conj(q_k) ⊗ q_{k+1}) · rate`` (the last row repeats)."""
    q = Q.make_continuous(Q.normalize(np.asarray(quat, float)), axis=0)
    if len(q) < 2:
        return np.zeros((len(q), 3))
    om = Q.to_rotvec(Q.mul(Q.conj(q[:-1]), q[1:])) * float(rate)
    return np.vstack([om, om[-1:]])


def _window(rate, window_s=WINDOW_S):
    return max(3, int(round(window_s * float(rate))) | 1)


def shoe_statistic(f, omega, rate, sigma_a=SIGMA_A, sigma_g=SIGMA_G, window_s=WINDOW_S):
    """(N,) Skog's SHOE statistic (module docstring, 1) of specific force
    ``f`` (N, 3) m/s² and angular rate ``omega`` (N, 3) rad/s, both in the
    sensor frame, at ``rate`` Hz."""
    from scipy.ndimage import uniform_filter1d   # on first use: the add-on starts without scipy

    f = np.asarray(f, float)
    w = _window(rate, window_s)
    fm = uniform_filter1d(f, w, axis=0, mode="nearest")
    n = np.linalg.norm(fm, axis=1, keepdims=True)
    up = np.divide(fm, n, out=np.zeros_like(fm), where=n > 0)
    per = (np.sum((f - G * up) ** 2, axis=1) / sigma_a ** 2
           + np.sum(np.asarray(omega, float) ** 2, axis=1) / sigma_g ** 2)
    return uniform_filter1d(per, w, mode="nearest")


def runs(mask):
    """``(starts, ends)`` (inclusive) of the True runs of a (N,) bool mask."""
    d = np.diff(np.r_[0, np.asarray(mask, np.int8), 0])
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1


def stance_mask(f, quat, rate, gamma=GAMMA, ok=None, min_stance_s=MIN_STANCE_S, **kw):
    """(N,) bool: the foot unit stands still (SHOE ``T < gamma``).  ``f``
    (N, 3) specific force, m/s², in the sensor frame or in world axes;
    ``quat`` (N, 4) the unit's (or its segment's) orientation, for the
    angular rate; ``ok`` (N,) bool where both are measured (else never
    stance); runs shorter than ``min_stance_s`` are dropped."""
    st = shoe_statistic(f, angular_rate(quat, rate), rate, **kw) < gamma
    if ok is not None:
        st &= np.asarray(ok, bool)
    s, e = runs(st)
    short = (e - s + 1) < max(1, int(round(min_stance_s * float(rate))))
    edge = np.zeros(len(st) + 1, np.int64)
    np.add.at(edge, s[short], 1)
    np.add.at(edge, e[short] + 1, -1)
    return st & ~(np.cumsum(edge)[:-1] > 0)


def zupt_velocity(acc, stance, dt):
    """(N, 3) velocity, m/s, of world acceleration ``acc`` (N, 3) m/s²
    (gravity removed) with zero-velocity updates: zero in stance; over each
    swing between two stances the integral of ``acc`` from the last stance
    sample, minus the linear drift that makes it zero at the next stance.
    Swings not closed by a stance on both sides (before the first, after
    the last) are left at zero: nothing bounds their drift."""
    acc = np.asarray(acc, float)
    st = np.asarray(stance, bool)
    n = len(acc)
    v = np.zeros_like(acc)
    s, e = runs(st)
    if len(s) < 2:
        return v
    vr = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (acc[1:] + acc[:-1]) * dt, axis=0)])
    e0, s1 = e[:-1], s[1:]                     # swing i: e0[i] (stance) … s1[i] (stance)
    k = np.arange(n)
    i = np.clip(np.searchsorted(e0, k, side="right") - 1, 0, len(e0) - 1)
    inside = (k > e0[i]) & (k < s1[i])
    a, b = e0[i], s1[i]
    frac = ((k - a) / (b - a))[:, None]
    drift = vr[b] - vr[a]
    v[inside] = (vr[k] - vr[a] - frac * drift)[inside]
    return v


def zupt_positions(acc, stance, dt):
    """(N, 3) position of the unit, metres, world axes, relative to its
    first frame: the trapezoidal integral of :func:`zupt_velocity`."""
    v = zupt_velocity(acc, stance, dt)
    return np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (v[1:] + v[:-1]) * dt, axis=0)])


def stride_displacements(pos, stance):
    """``(mid, disp)``: the middle sample of each stance (K,) and the
    stance-to-stance displacement of ``pos`` (N, 3) between consecutive
    middles (K−1, 3), metres."""
    s, e = runs(stance)
    mid = (s + e) // 2
    p = np.asarray(pos, float)[mid]
    return mid, np.diff(p, axis=0)


def redirect_strides(foot_pos, stance, guide, half_window=0):
    """Foot positions (N, 3) m whose strides keep the *direction* of
    ``guide`` (N, 3), the same foot unit's path from another source (a
    tracker's pelvis path plus the posture's pelvis → unit vector), and get
    their *length* from the INS ``foot_pos`` (N, 3), between the middles of
    consecutive stances of ``stance`` (N,) bool: each guide stride is
    scaled by ``Σ|ΔINS| / Σ|Δguide|`` (horizontal lengths) over the strides
    within ``half_window`` strides of it (0: each stride's own INS length;
    a large value: one scale for the whole take).  Within a stance the INS
    motion about the stance's middle is kept; the vertical is the INS's.
    Frames outside every stance keep the INS value (:func:`anchored_path`
    does not use them)."""
    p = np.asarray(foot_pos, float)
    g = np.asarray(guide, float)
    s, e = runs(stance)
    out = p.copy()
    if len(s) < 2:
        return out
    mid = (s + e) // 2
    dg = np.diff(g[mid, :2], axis=0)
    li = np.linalg.norm(np.diff(p[mid, :2], axis=0), axis=1)
    lg = np.linalg.norm(dg, axis=1)
    kk = np.arange(len(li))
    lo, hi = np.clip(kk - int(half_window), 0, len(li)), np.clip(kk + int(half_window) + 1, 0, len(li))
    ci, cg = np.r_[0.0, np.cumsum(li)], np.r_[0.0, np.cumsum(lg)]
    si, sg = ci[hi] - ci[lo], cg[hi] - cg[lo]
    scale = np.divide(si, sg, out=np.ones_like(si), where=sg > 1e-3)
    step = scale[:, None] * dg
    anchor = p[mid[0], :2] + np.concatenate([np.zeros((1, 2)), np.cumsum(step, axis=0)])   # (K, 2)
    k = np.arange(len(p))
    j = np.clip(np.searchsorted(s, k, side="right") - 1, 0, len(s) - 1)
    inside = np.asarray(stance, bool)
    out[inside, :2] = (anchor[j] + p[:, :2] - p[mid[j], :2])[inside]
    return out


def foot_signals(unit_acc, seg_quat, unit_ok, rate, gamma=GAMMA):
    """``(stance (N, 2), foot_pos (N, 2, 3))`` of the two foot units (left,
    right) from every unit's world acceleration ``unit_acc`` (N, 15, 3) m/s²
    (gravity removed), the segment orientations ``seg_quat`` (N, 15, 4) and
    the mask ``unit_ok`` (N, 15) (the body tracker's inputs,
    :mod:`core.trackers.body_inputs`), at ``rate`` Hz: :func:`stance_mask`
    on the unit's specific force in world axes (``a − g_vec``; the SHOE
    statistic only needs it in one frame per window, and the segment's
    angular rate has the unit's magnitude, the mounting being fixed),
    :func:`zupt_positions` of its world acceleration; ``gamma`` the SHOE
    threshold."""
    a = np.asarray(unit_acc, float)
    q = np.asarray(seg_quat, float)
    ok = np.asarray(unit_ok, bool)
    st, pos = [], []
    for name in FEET:
        s = SEGMENT_INDEX[name]
        m = stance_mask(a[:, s] - GRAVITY, q[:, s], rate, gamma=gamma, ok=ok[:, s])
        st.append(m)
        pos.append(zupt_positions(a[:, s], m, 1.0 / float(rate)))
    return np.stack(st, axis=1), np.stack(pos, axis=1)


def take_foot_signals(take, gamma=GAMMA):
    """:func:`foot_signals` of a :class:`core.take.Take` carrying every
    unit's specific force (``take.unit_acc``)."""
    if take.unit_acc is None:
        raise ValueError("foot INS needs the take's per-unit accelerations (Take.unit_acc)")
    return foot_signals(take.unit_acc_world(), take.segment_quat(), take.unit_acc_ok(), take.rate, gamma)


def anchored_path(path, stance, foot_pos, unit_rel, half_window=None, min_strides=MIN_STRIDES):
    """The tracker path ``path`` (N, 3) m with its horizontal progress taken
    from the feet (module docstring, 3).  ``stance`` (N, F) bool,
    ``foot_pos`` (N, F, 3) INS positions of the F foot units (each relative
    to an arbitrary start), ``unit_rel`` (N, F, 3) those units' positions
    relative to the pelvis from the posture.  The correction is taken at
    each stance's middle sample and interpolated linearly between (held
    before the first and after the last).  Each foot's INS start is put
    where the tracker has it at the first sample of that foot's first
    stance (a take starts standing: both feet, before the tracker moved); a foot that
    never stands contributes nothing; with no stance at all ``path`` is
    returned unchanged; so does a foot with fewer than ``min_strides``
    stance-to-stance strides.  ``half_window`` None: the INS strides as they are
    (length and direction); an int: only their lengths, over that many
    strides either side, along the tracker's own foot path
    (:func:`redirect_strides`)."""
    path = np.asarray(path, float)
    st = np.asarray(stance, bool).copy()
    n, nf = st.shape
    for f in range(nf):
        if len(runs(st[:, f])[0]) - 1 < min_strides:
            st[:, f] = False
    if half_window is not None:
        guide = path[:, None] + np.asarray(unit_rel, float)
        foot_pos = np.stack([redirect_strides(foot_pos[:, f], st[:, f], guide[:, f], half_window)
                             for f in range(nf)], axis=1)
    est = np.asarray(foot_pos, float)[..., :2] - np.asarray(unit_rel, float)[..., :2]   # pelvis per foot
    d = est - path[:, None, :2]
    for f in range(nf):
        s, e = runs(st[:, f])
        if len(s):
            d[:, f] -= d[s[0], f]
    w = np.zeros((n, nf))
    for f in range(nf):                        # the knots: each stance's middle sample
        s, e = runs(st[:, f])
        w[(s + e) // 2, f] = 1.0
    cnt = w.sum(axis=1)
    has = cnt > 0
    out = path.copy()
    if not has.any():
        return out
    corr = (d * w[..., None]).sum(axis=1)[has] / cnt[has, None]
    k = np.arange(n)
    kk = np.flatnonzero(has)
    out[:, 0] += np.interp(k, kk, corr[:, 0])
    out[:, 1] += np.interp(k, kk, corr[:, 1])
    return out


def units_path(path, unit_acc, unit_pos, seg_quat, unit_ok, rate, half_window=None):
    """:func:`anchored_path` of a tracker's path ``path`` (N, 3) m from the
    per-unit signals the body tracker runs on (:mod:`core.trackers.body_inputs`:
    world accelerations (N, 15, 3) m/s², positions relative to the pelvis
    (N, 15, 3) m, segment orientations (N, 15, 4), mask (N, 15)) at ``rate`` Hz."""
    stance, pos = foot_signals(unit_acc, seg_quat, unit_ok, rate)
    rel = np.asarray(unit_pos, float)[:, [SEGMENT_INDEX[f] for f in FEET]]
    return anchored_path(path, stance, pos, rel, half_window)


def foot_ins_path(take, path, seg_quat=None, half_window=None):
    """A tracker's pelvis path ``path`` (N, 3) m on ``take`` with its
    horizontal progress from the foot units' INS (:func:`anchored_path`)."""
    from .body_inputs import lever_arms, unit_positions

    seg = take.segment_quat() if seg_quat is None else seg_quat
    rel = unit_positions(take.body, seg, lever_arms(take))[:, [SEGMENT_INDEX[f] for f in FEET]]
    stance, pos = take_foot_signals(take)
    return anchored_path(path, stance, pos, rel, half_window)

"""``body``: the whole-body inertial tracker — every unit's accelerometer.

The paper's trackers (Young 2010) and ``contact`` use the posture and the
*pelvis* accelerometer only.  Every unit carries an accelerometer; this
tracker feeds them into the ``contact`` filter (:mod:`.contact`: bias
states, position locks, PDA, floors, RTS smoother — unchanged; batch through
:meth:`~.contact.ContactTracker.run_filter` with per-point ``weights``,
streaming through :meth:`~.contact.ContactTracker.step`, which passes the
same weights ``w`` to the shared per-frame recursion).  Reference: ``docs/tracker-body.md``.

1. **The pelvis through the kinematic chain — the virtual centre.**  A unit
   ``s`` at ``u_s`` (relative to the pelvis origin ``x``, world axes, from
   the posture and its lever arm, :mod:`.body_inputs`) has the world
   position ``x + u_s``, so with weights ``w_s`` (Σ w_s = 1) the point
   ``y = x + ū``, ``ū = Σ w_s u_s``, has the acceleration
   ``ÿ = ā = Σ w_s a_s`` — the weighted mean of the units' world
   accelerations, gravity removed — exactly, for any motion of the chain
   (no differentiation of the posture).  The contact filter tracks ``y``
   with the input ``ā`` and the candidates taken relative to ``y``
   (``p_j − ū``: a stationary point ``j`` still means ``y + p_j − ū`` is
   constant), and ``x = y − ū``.  Each unit's independent errors (white
   noise, residual offset, the gravity leaked through its own tilt error)
   average over the units.  Default units: the trunk (pelvis, chest, head;
   the limbs' units read far larger errors: docs/experiments/body-tracker.md).
   Only received samples enter ``ā`` (:func:`centre_acc`: a lost unit's
   acceleration through the chain from the received ones), and the centre
   is made of the units whose position is known at the start
   (:meth:`BodyTracker._start_weights`): a bridged 64 Hz sample is metres
   per second squared off, and a unit not yet heard has no orientation.

2. **Contact evidence per point from its own segment's unit** (the
   zero-velocity test of Skog et al. 2010, "Zero-velocity detection — an
   algorithm evaluation", generalised from the foot to every candidate).
   A point ``c`` on segment ``s`` at rest implies, for the unit at
   ``r = u_s − p_c`` from it (world axes), the unit acceleration
   ``a_s = r̈ = ω̇ × r + ω × (ω × r)`` (rigid segment).  ``r̈`` is the
   posture's second difference over frames ``k−2, k−1, k`` and ``a_s`` the
   matching ``(¼, ½, ¼)`` average of the unit's accelerations, so the
   residual ``e_c = a_s − r̈`` is the point's own acceleration (its
   velocity's rate), ≈ 0 on the ground, ≈ g (downwards) in a flight, large
   on a swinging limb; its upward part is scaled by ``up_scale`` (the floor
   pushes a point up at touchdown).  Rolling without slipping on a surface
   of radius ``ρ`` (the back, the shoulders, the head: ``ρ`` the point's
   distance from the segment's axis, :data:`ROLL_POINTS`) the material
   point at the contact has the centripetal acceleration ``|ω_h|² ρ``
   towards the centre (upwards on a flat floor, ``ω_h`` the horizontal part
   of the segment's rate): for those points the smaller of the two
   residuals counts.  Each point's contact likelihood in the filter is
   multiplied by ``w_c = w_min + (1 − w_min) exp(−½ |e_c|² / sigma_e²)``.

3. **Rolling columns** (:mod:`.rolling`): the lowest point of each back
   cylinder as a candidate of its own, its velocity that of the material
   point at the contact.

Inputs per frame (streaming :meth:`BodyTracker.step`, batch
:meth:`BodyTracker.run`): the posture (P, 3) and pelvis acceleration (3,)
as every tracker, plus ``unit_acc`` (15, 3) m/s² world, gravity removed,
``unit_pos`` (15, 3) m, ``seg_quat`` (15, 4) and ``unit_ok`` (15,) bool
(:func:`core.trackers.body_inputs.unit_signals`).  Without them (a take
recorded without per-unit accelerations) it is the ``contact`` filter on the
pelvis alone.

Parameters (beyond every ``contact`` parameter, which are forwarded; units,
defaults and how they were chosen in ``docs/tracker-body.md``): ``weights``
(``"trunk"``; :data:`UNIT_SETS` or segment names), ``sigma_e`` (m/s², 2.0),
``w_min`` (0.05), ``up_scale`` (0.5), ``evidence`` (True), ``rolling``
(True), ``reset_h`` (m, 0.08), and the inner filter's ``tp_vertical`` (True:
the floor measurement ignores the weights) and ``t_lockout`` (s, 1.0);
``measured`` (15,) bool is set by :func:`core.trackers.track_take` from the
take (segments without a unit leave the centre).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import quat as Q
from ..body import N_SEGMENTS, PARENTS, SEGMENT_INDEX, BodyModel
from . import foot_ins
from .base import StepResult, Tracker, TrackResult, _check_arrays
from .contact import ContactParams, ContactTracker, _param
from .rolling import RollingSurfaces

#: Points a roll passes over, and how their rolling radius is measured in
#: the rest pose: ``"behind"`` — the point's distance behind its segment's
#: origin along the body's forward axis (the back and the back of the head:
#: the torso's curvature, :func:`core.body.rolling_rings`' ring radius);
#: ``"above"`` — its height above the segment's origin (the shoulder tops).
#: Ring points (``"sacrum+15"`` …) roll with their back point's radius.
ROLL_POINTS = {"sacrum": "behind", "mid_back": "behind", "upper_back": "behind", "back_of_head": "behind",
               "shoulder_l": "above", "shoulder_r": "above"}


def roll_radius(body) -> np.ndarray:
    """(P,) rolling radius ρ of every point, metres (0: not a rolling point)."""
    from ..sim.mounting import rest_axes

    _, _, F = rest_axes(body)
    pts = body.rest_points()
    joints = body.rest_joints()
    idx = {n: i for i, n in enumerate(body.point_names)}
    out = np.zeros(body.n_points)
    for i, name in enumerate(body.point_names):
        base = name
        if name[-1:].isdigit() and name.rstrip("0123456789")[-1:] in "+-":
            base = name.rstrip("0123456789")[:-1]
        how = ROLL_POINTS.get(base)
        if how is None:
            continue
        b = pts[idx[base]] if base in idx else pts[i]
        d = joints[body.point_segment[i]] - b
        out[i] = abs(float(np.dot(d, F))) if how == "behind" else abs(float(d[2]))
    return out


PELVIS = SEGMENT_INDEX["pelvis"]

#: Named unit sets of the virtual centre (equal weights within a set).
UNIT_SETS = {
    "equal": tuple(SEGMENT_INDEX),
    "pelvis": ("pelvis",),
    "trunk": ("pelvis", "chest", "head"),
    "core": ("pelvis", "chest", "head", "thigh_l", "thigh_r"),
    "proximal": ("pelvis", "chest", "head", "thigh_l", "thigh_r", "upperarm_l", "upperarm_r"),
    "legs": ("pelvis", "chest", "head", "thigh_l", "thigh_r", "shank_l", "shank_r"),
}


def unit_weights(kind) -> np.ndarray:
    """(15,) weights ``w_s`` of the virtual centre (sum 1): a name of
    :data:`UNIT_SETS` or a comma-separated list of segment names, equal
    weights over the set."""
    names = UNIT_SETS.get(str(kind))
    if names is None:
        names = tuple(x.strip() for x in str(kind).split(",") if x.strip())
        if not names or any(x not in SEGMENT_INDEX for x in names):
            raise ValueError(f"weights must be one of {', '.join(UNIT_SETS)} or segment names, got {kind!r}")
    w = np.zeros(N_SEGMENTS)
    w[[SEGMENT_INDEX[x] for x in names]] = 1.0 / len(names)
    return w


def centre_signals(unit_acc, unit_pos, weights):
    """(ā (..., 3), ū (..., 3)): the weighted mean of the units' world
    accelerations (m/s²) and positions relative to the pelvis (m)."""
    return (np.einsum("...si,s->...i", unit_acc, weights), np.einsum("...si,s->...i", unit_pos, weights))


def centre_acc(unit_acc, unit_pos, ok, weights, dt, seen):
    """ā (N, 3) m/s²: the centre's acceleration ``Σ w_s a_s`` from received
    samples only.  A unit ``s`` of the centre not received in frame ``k``
    (``ok`` False: its sample is bridged or held) is replaced through the
    chain: ``a_s = ẍ + ü_s`` (unit at ``x + u_s``), with the pelvis-origin
    acceleration ``ẍ = Σ_r w_r (a_r − ü_r) / Σ_r w_r`` over the centre's
    units ``r`` received in that frame and ``ü`` the backward second
    difference of the posture-derived unit positions over frames
    ``k−2, k−1, k`` (causal, so ``step`` = ``run``; 0 for a unit not yet
    received by frame ``k−2``, whose position is not known yet).  The
    weights stay constant, so ``ū`` is continuous.  A frame where none of
    the centre's units was received keeps the bridged samples' mean (the
    pelvis-alone tracker uses the bridged pelvis sample the same way).

    ``unit_acc`` / ``unit_pos`` (N, 15, 3) world, ``ok`` / ``seen`` (N, 15)
    bool (``seen``: received at some frame ≤ k−2), ``weights`` (15,), ``dt``
    s.  Vectorised over frames."""
    ua = np.asarray(unit_acc, float)
    up = np.asarray(unit_pos, float)
    udd = np.zeros_like(up)            # ü_k = (u_k − 2 u_{k−1} + u_{k−2}) / dt², in place
    d = np.multiply(up[1:-1], 2.0, out=udd[2:])
    np.subtract(up[2:], d, out=d)
    d += up[:-2]
    d /= dt * dt
    np.copyto(udd, 0.0, where=~np.asarray(seen, bool)[..., None])
    wr = np.where(ok & (weights > 0), weights, 0.0)                  # (N, 15) received units of the centre
    sw = wr.sum(axis=-1)
    have = sw > 0
    xdd = np.einsum("...s,...si->...i", wr, ua - udd) / np.where(have, sw, 1.0)[..., None]
    # a received unit of the centre, or a frame without any: its own sample; else through the chain
    a = xdd[..., None, :] + udd
    np.copyto(a, ua, where=((wr > 0) | ~have[..., None])[..., None])
    return np.einsum("...si,s->...i", a, weights)


def chain_known(heard):
    """(…, 15) bool: a unit's position is known — its segment and every
    segment between it and the pelvis have been heard (``heard`` (…, 15):
    received at some frame so far; a unit's position comes through the
    forward kinematics of its ancestors' orientations)."""
    out = np.array(heard, bool, copy=True)
    for s in range(1, N_SEGMENTS):                      # parents precede children
        out[..., s] &= out[..., PARENTS[s]]
    return out


def seen_before(ok):
    """(N, 15) bool: :func:`chain_known` as of frame k−2 (``ok`` (N, 15))."""
    ok = np.asarray(ok, bool)
    seen = np.zeros_like(ok)
    if len(ok) > 2:
        seen[2:] = chain_known(np.logical_or.accumulate(ok, axis=0)[:-2])
    return seen


def _omega_h2(R0, R2, dt):
    """|ω_h|² (rad²/s²): the horizontal part of the world-frame rate
    between rotation matrices ``R0`` (frame k−2) and ``R2`` (frame k),
    (..., 3, 3) → (...): the rotation vector of ``R2 R0ᵀ`` over 2 dt."""
    D = np.matmul(R2, np.swapaxes(R0, -1, -2))
    tr = D[..., 0, 0] + D[..., 1, 1] + D[..., 2, 2]
    ang = np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
    s = np.sin(ang)
    k = np.where(s > 1e-9, ang / np.where(s > 1e-9, 2.0 * s, 1.0), 0.5) / (2.0 * dt)
    wx = (D[..., 2, 1] - D[..., 1, 2]) * k
    wy = (D[..., 0, 2] - D[..., 2, 0]) * k
    return wx * wx + wy * wy


def evidence_weights(p3, a3, u3, R3, ok3, seg, rho, dt, sigma_e, w_min, up_scale=1.0):
    """Per-point contact weights (…, P) from three consecutive frames.

    ``p3`` (3, …, P, 3) posture, ``a3`` / ``u3`` (3, …, 15, 3) unit world
    accelerations and positions, ``R3`` (3, …, 15, 3, 3) segment rotation matrices,
    ``ok3`` (3, …, 15) unit validity, for frames k−2, k−1, k (each a stacked
    array or a sequence of three arrays, e.g. views ``x[:-2], x[1:-1], x[2:]``
    of a take); ``seg`` (P,) point segments, ``rho`` (P,) rolling radii (m),
    ``dt`` s.  A point whose unit is not valid in all three frames gets
    weight 1 (no evidence)."""
    # r̈ = (r_k − 2 r_{k−1} + r_{k−2}) / dt², r = u_s − p_c, in two buffers
    # (fresh (…, P, 3) arrays per term cost more than the arithmetic)
    def r(j, out=None):
        out = np.take(u3[j], seg, axis=-2, out=out, mode="clip")
        return np.subtract(out, p3[j], out=out)

    e = r(2)
    t = r(1, np.empty_like(e))
    t *= 2.0
    e -= t
    e += r(0, t)
    e /= dt * dt
    am = 0.25 * a3[0] + 0.5 * a3[1] + 0.25 * a3[2]
    np.subtract(np.take(am, seg, axis=-2, out=t, mode="clip"), e, out=e)    # e = a_s − r̈
    ex, ey, ez = e[..., 0], e[..., 1], e[..., 2]
    if up_scale != 1.0:   # the floor pushes a point up (touchdown, loading): upward residual counts less
        np.multiply(ez, up_scale, out=ez, where=ez > 0.0)
    exy = ex * ex + ey * ey
    e2 = exy + ez * ez                                     # |e|²
    roll = np.flatnonzero(rho > 0)
    if len(roll):         # rolling points: the residual less the centripetal |ω_h|² ρ (upwards)
        segs, inv = np.unique(seg[roll], return_inverse=True)
        wh2 = _omega_h2(R3[0][..., segs, :, :], R3[2][..., segs, :, :], dt)[..., inv]   # (…, R)
        ezr = ez[..., roll] - wh2 * rho[roll]
        e2[..., roll] = np.minimum(e2[..., roll], exy[..., roll] + ezr * ezr)
    w = np.multiply(e2, -0.5, out=e2)
    w /= sigma_e * sigma_e
    np.exp(w, out=w)
    w *= 1.0 - w_min
    w += w_min                                             # w_min + (1 − w_min) exp(−½ |e|² / σ_e²)
    ok = ok3[0] & ok3[1] & ok3[2]
    np.copyto(w, 1.0, where=~ok[..., seg])
    return w


class BodyTracker(Tracker):
    """Whole-body inertial tracker (see the module docstring)."""

    name = "body"
    #: :func:`core.trackers.track_take` passes the per-unit signals.
    uses_units = True
    #: The inner contact filter's parameters, forwarded (``tracker_parameters`` lists them).
    Params = None    # set below: BodyParams
    #: Contact-tracker parameters the body tracker does not offer (the
    #: two-pass re-labelling and the fixed-label smoother, with the two-pass
    #: weights): refused, and not listed by ``tracker_parameters``.
    not_offered = ("two_pass", "fixed_label", "tp_tau", "tp_w_min")

    def __init__(self, body, rate, weights="trunk", sigma_e=2.0, w_min=0.05, up_scale=0.5, evidence=True, rolling=True,
                 reset_h=0.08, tp_vertical=True, t_lockout=1.0, measured=None, foot_ins=None, **kw):
        self.weights = str(weights)
        self.foot_ins = None if foot_ins is None else int(foot_ins)     # opt-in, batch only (run)
        if self.foot_ins is not None and self.foot_ins < 0:
            raise ValueError("foot_ins must be none (off) or a number of strides >= 0")
        self._w = unit_weights(self.weights)
        if measured is not None:    # segments without a unit (Take.measured) leave the centre
            m = np.asarray(measured, bool).reshape(N_SEGMENTS)
            w = np.where(m, self._w, 0.0)
            self._w = w / w.sum() if w.sum() > 0 else unit_weights("pelvis")
        self.sigma_e = float(sigma_e)
        if not self.sigma_e > 0:
            raise ValueError("sigma_e must be positive")
        self.w_min = float(w_min)
        if not 0.0 <= self.w_min <= 1.0:
            raise ValueError("w_min must be in [0, 1]")
        self.evidence = bool(evidence)
        self.up_scale = float(up_scale)
        self.rolling = bool(rolling)
        for k in ("two_pass", "fixed_label"):
            if kw.get(k):
                raise ValueError(f"{k} is a contact-tracker opt-in the body tracker does not offer")
        own = {k: kw.pop(k) for k in ("start_pos", "start_vel") if k in kw}
        kw.update(tp_vertical=tp_vertical, t_lockout=t_lockout)
        self._roll = RollingSurfaces(body, reset_h)
        if not self.rolling:
            self._roll = RollingSurfaces(BodyModel(body.offsets, body.rest_quat, [], [], np.zeros((0, 3))), reset_h)
        R = self._roll.n
        self._inner_body = body if R == 0 else BodyModel(
            body.offsets, body.rest_quat, list(body.point_names) + self._roll.names,
            np.r_[body.point_segment, self._roll.segment], np.r_[body.point_local, self._roll.centre],
            body.end_local, body.name)
        self._engine = ContactTracker(self._inner_body, rate, **kw)   # checks the contact parameters
        self._seg = np.asarray(body.point_segment, np.int64)
        self._rho = roll_radius(body)
        self._seg_all = np.r_[self._seg, self._roll.segment]
        self._rho_all = np.r_[self._rho, self._roll.rho]
        super().__init__(body, rate, **own)

    # ------------------------------------------------------------ start
    @staticmethod
    def _start_weights(ok0, ok1, w_units):
        """The centre's weights, fixed from the start on: ``w_units`` over
        the units whose position is known by frame 1 (:func:`chain_known`
        of the units received in frame 0 or 1), renormalised; none known:
        the pelvis alone.  Before a unit's first sample its orientation —
        and so every unit's position beyond it on the chain — is unknown
        (a capture holds an identity quaternion there), and a centre
        through an unknown position would start off and jump when it is
        heard."""
        w = np.where(chain_known(ok0 | ok1), w_units, 0.0)
        return w / w.sum() if w.sum() > 0 else unit_weights("pelvis")

    def _start(self, u, a, ok, ap, wc, dt):
        """Start the inner filter on the virtual centre (weights ``wc``):
        ``y0 = x0 + ū0``, ``ẏ0 = v0 + dū/dt(0)``, unit by unit from frames 0
        and 1 (``u``, ``a`` (2, 15, 3), ``ok`` (2, 15), ``ap`` (2, 3) the
        pelvis acceleration): ``du_s/dt(0) = (u_s1 − u_s0)/dt − (2 r_s0 + r_s1) dt / 6``,
        ``r_s = a_s − a_pelvis`` (Taylor to third order), where the unit's
        chain was received in both frames, else 0 (a trunk unit's velocity
        relative to the pelvis is small); a unit whose position is not yet
        known in frame 0 counts with its frame-1 position."""
        both = chain_known(ok[0] & ok[1])[:, None]
        rel0, rel1 = a[0] - ap[0], a[1] - ap[1]
        du = np.where(both, (u[1] - u[0]) / dt - (2.0 * rel0 + rel1) * (dt / 6.0), 0.0)
        u0 = np.where(chain_known(ok[0])[:, None], u[0], u[1])
        self._engine.reset(start_pos=self.start_pos + wc @ u0, start_vel=self.start_vel + wc @ du)

    def _reset(self):
        self._buf = []        # the frames before the inner filter started (first two)
        self._hist = []       # the last three frames (posture, unit_acc, unit_pos, seg_rot, unit_ok, joints, c_local)
        self._q = None        # the rolling columns of the previous frame
        self._seen = None     # units received by frame k−2, k−1 (centre_acc)
        self._wc = None       # the centre's weights, fixed at the start (_start_weights)
        self._started = False

    def _map_back(self, probs, anchor):
        """Inner candidates → the body's: a rolling column reports as its
        back point (probability: the larger of the two)."""
        P = self.n_points
        if self._roll.n == 0:
            return probs, anchor
        pr = probs[..., :P].copy()
        back = self._roll.back
        pr[..., back] = np.maximum(pr[..., back], probs[..., P:])
        a = np.asarray(anchor)
        a = np.where(a >= P, back[np.clip(a - P, 0, len(back) - 1)], a)
        return pr, a

    # ------------------------------------------------------- streaming
    def _step(self, posture, acc_world, dt, valid, unit_acc=None, unit_pos=None, seg_quat=None,
              unit_ok=None):
        R, P = self._roll.n, self.n_points
        have, unit_acc, unit_pos, seg_quat, unit_ok, w_units = self._unit_inputs(acc_world, unit_acc, unit_pos,
                                                                                 seg_quat, unit_ok)
        okv = unit_ok & valid
        win = self._loss_window(unit_acc, unit_pos, okv)
        Rm = Q.to_matrix(seg_quat)
        joints = self.body._joints_from_matrices(Rm[None])[0]     # = body.joints(seg_quat), one to_matrix
        q, cl = self._rolling_step(posture, Rm, joints, have)
        self._hist.append((posture, unit_acc, unit_pos, Rm, okv, joints, cl))
        if len(self._hist) > 3:
            del self._hist[0]
        w = np.ones(P + R) if self.evidence else None
        if self.evidence and len(self._hist) == 3:
            w = self._weights([tuple(f[i] for f in self._hist) for i in range(7)], dt, have)
        if R and not have:
            if w is None:
                w = np.ones(P + R)
            w[P:] = 0.0
        pq = np.concatenate([posture, q]) if R else posture
        if not self._started:
            self._buf.append((pq, win, acc_world, dt, valid, w))
            if len(self._buf) == 1:
                return StepResult(self.start_pos.copy(), np.zeros(P), -1)
            self._start_stream(w_units, dt)
        ab, ub = self._centre(win, dt)
        r = self._engine.step(pq - ub, ab, dt, valid, w=w)
        pr, an = self._map_back(r.contact_prob, r.anchor)
        return StepResult(r.pos - ub, pr, int(an))

    def _unit_inputs(self, acc_world, unit_acc, unit_pos, seg_quat, unit_ok):
        """One frame's per-unit inputs as arrays: ``(have, unit_acc, unit_pos,
        seg_quat, unit_ok, w_units)``; without them (``have`` False) the
        pelvis accelerometer alone, weighted alone."""
        if unit_acc is None:
            ua = np.zeros((N_SEGMENTS, 3))
            ua[PELVIS] = acc_world
            return (False, ua, np.zeros((N_SEGMENTS, 3)), np.tile(Q.IDENTITY, (N_SEGMENTS, 1)),
                    np.zeros(N_SEGMENTS, bool), unit_weights("pelvis"))
        ok = np.ones(N_SEGMENTS, bool) if unit_ok is None else np.asarray(unit_ok, bool)
        return (True, np.asarray(unit_acc, float), np.asarray(unit_pos, float), np.asarray(seg_quat, float), ok,
                self._w)

    def _loss_window(self, unit_acc, unit_pos, okv):
        """The window :func:`centre_acc` reads at this frame: ``(unit_acc,
        unit_pos, ok, seen)``, each (3, 15, …) for frames k−2, k−1, k — the
        positions of the last three frames, this frame's acceleration and
        received mask, and whether each unit's chain had been heard by frame
        k−2 (the causal twin of the batch path's windows)."""
        if self._seen is None:
            self._seen = [np.zeros(N_SEGMENTS, bool)] * 2
        st = [f[2] for f in self._hist[-2:]] + [unit_pos]
        up3 = np.zeros((3, N_SEGMENTS, 3))
        up3[3 - len(st):] = st
        seen3 = np.zeros((3, N_SEGMENTS), bool)
        seen3[2] = chain_known(self._seen[0]) if len(st) == 3 else False
        ua3 = np.zeros((3, N_SEGMENTS, 3))
        ua3[2] = unit_acc
        ok3 = np.zeros((3, N_SEGMENTS), bool)
        ok3[2] = okv
        self._seen = [self._seen[1], self._seen[1] | okv]
        return ua3, up3, ok3, seen3

    def _rolling_step(self, posture, Rm, joints, have):
        """``(q, c_local)``: the rolling columns' contact points this frame
        (R, 3), world, relative to the pelvis — carried with the material
        point from the last frame, restarted at the lowest point where
        :meth:`RollingSurfaces.resets` says so — and their local points;
        without per-unit data the back points themselves."""
        R = self._roll.n
        if not (R and have):
            return (posture[self._roll.back] if R else np.zeros((0, 3))), np.zeros((R, 3))
        c, cl = self._roll.lowest(Rm, joints)
        if self._q is None:
            q = c
        else:
            reset = self._roll.resets(c, posture)
            h = self._hist[-1]
            mid = self._roll.midway(h[6], cl)
            delta = self._roll.material(Rm, joints, mid) - self._roll.material(h[3], h[5], mid)
            q = np.where(reset[:, None], c, self._q + delta)
        self._q = q
        return q, cl

    def _centre(self, win, dt):
        """``(ā, ū)``: the virtual centre's acceleration and position at the
        window's last frame, with the start's unit weights."""
        return centre_acc(*win[:3], self._wc, dt, win[3])[2], self._wc @ win[1][2]

    def _start_stream(self, w_units, dt):
        """Start the inner filter from the two buffered frames (streaming
        twin of the batch path's start) and run its first step."""
        (pq0, win0, ap0, dt0, v0, w0), (_, win1, ap1, _, _, _) = self._buf
        self._wc = self._start_weights(win0[2][2], win1[2][2], w_units)
        self._start(np.stack([win0[1][2], win1[1][2]]), np.stack([win0[0][2], win1[0][2]]),
                    np.stack([win0[2][2], win1[2][2]]), np.stack([ap0, ap1]), self._wc, dt)
        ab0, ub0 = self._centre(win0, dt0)
        self._engine.step(pq0 - ub0, ab0, dt0, v0, w=w0)
        self._started = True
        self._buf = []

    def _weights(self, st, dt, have):
        """Per-point weights (…, P + R) from three frames ``st``
        (posture, unit_acc, unit_pos, seg_rot, unit_ok, joints, c_local; each
        frames k−2, k−1, k: a stacked (3, …) array or three arrays): the body's points, then the rolling columns — the material
        point at the middle frame's lowest point (rolling term on)."""
        roll = self._roll
        if roll.n and have:
            cl = st[6][1]                                      # (…, R, 3) middle frame's c_local
            p3 = [np.concatenate([st[0][j], roll.material(st[3][j], st[5][j], cl)], axis=-2) for j in range(3)]
            seg, rho = self._seg_all, self._rho_all
        else:
            p3, seg, rho = st[0], self._seg, self._rho
        w = evidence_weights(p3, st[1], st[2], st[3], st[4], seg, rho, dt, self.sigma_e, self.w_min, self.up_scale)
        if roll.n and not have:
            w = np.concatenate([w, np.zeros(w.shape[:-1] + (roll.n,))], axis=-1)
        return w

    # ----------------------------------------------------------- batch
    def run(self, posture, acc_world, dt=None, truth_vel=None, valid=None, smooth=False, unit_acc=None,
            unit_pos=None, seg_quat=None, unit_ok=None) -> TrackResult:
        """Batch: the recursion of :meth:`step`, vectorised where it does
        not depend on the state (virtual centre, rolling columns, per-point
        weights); the inner contact filter's :meth:`~ContactTracker.run`
        does the rest.  ``smooth=True``: its RTS smoother.  Per-unit inputs
        as :meth:`step`'s, stacked over frames (N, 15, …)."""
        dt = self.dt if dt is None else float(dt)
        p, acc = _check_arrays(posture, acc_world, self.n_points)
        n, P = p.shape[0], self.n_points
        R = self._roll.n
        valid = np.ones(n, bool) if valid is None else np.asarray(valid, bool).reshape(n)
        acc_f = _check_arrays(p, acc, valid=valid, dt=self.dt)[1]   # as step sees it (dropouts fade)
        self.reset()
        have, ua, up, sq, ok, w_units = self._batch_units(n, acc_f, unit_acc, unit_pos, seg_quat, unit_ok)
        if n == 0:
            return TrackResult(np.zeros((0, 3)), np.zeros((0, P)), np.zeros(0, np.int64), {})
        okv = ok & valid[:, None]
        wc = self._start_weights(okv[0], okv[1], w_units) if n >= 2 else w_units
        ub = np.einsum("nsi,s->ni", up, wc)
        ab = centre_acc(ua, up, okv, wc, dt, seen_before(okv))
        Rm = Q.to_matrix(sq)
        J = self.body._joints_from_matrices(Rm)                   # = body.joints(sq)
        if R and have:
            q, cl = self._roll.columns(p, Rm, J)
        else:
            q, cl = (p[:, self._roll.back], np.zeros((n, R, 3))) if R else (np.zeros((n, 0, 3)), None)
        pc = (np.concatenate([p, q], axis=1) if R else p) - ub[:, None, :]
        lw = None
        if self.evidence or (R and not have):
            lw = np.ones((n, P + R))
        if self.evidence and n >= 3:
            cl3 = cl if cl is not None else np.zeros((n, 0, 3))
            lw[2:] = self._weights([(a[:-2], a[1:-1], a[2:]) for a in (p, ua, up, Rm, okv, J, cl3)], dt, have)
        if R and not have:
            lw[:, P:] = 0.0
        if n == 1:
            return TrackResult(self.start_pos[None].copy(), np.zeros((1, P)), np.full(1, -1), {})
        self._start(up[:2], ua[:2], okv[:2], acc_f[:2], wc, dt)
        r = self._engine.run_filter(pc, ab, dt, valid=valid, smooth=smooth, weights=lw)
        pos = r.pos - ub
        pos[0] = self.start_pos
        if self.foot_ins is not None and have:     # step lengths from the foot units' own INS (opt-in)
            pos = foot_ins.units_path(pos, ua, up, sq, okv, 1.0 / dt, self.foot_ins)
        probs, anchor = self._map_back(r.contact_prob, r.anchor)
        info = dict(r.info)
        info["centre"] = ub
        info["centre_acc"] = ab
        info["inner_anchor"] = r.anchor
        if lw is not None:
            info["evidence"] = lw
        if "pos_filtered" in info:
            info["pos_filtered"] = info["pos_filtered"] - ub
            info["pos_filtered"][0] = self.start_pos
        info["centre_weights"] = wc
        self._continue_as_stream((p, ua, up, Rm, okv, J, cl), q if (R and have) else None, wc)
        return TrackResult(pos, probs, np.asarray(anchor, np.int64), info)

    def _batch_units(self, n, acc_f, unit_acc, unit_pos, seg_quat, unit_ok):
        """The per-unit inputs of :meth:`run` as (N, 15, …) arrays:
        ``(have, unit_acc, unit_pos, seg_quat, unit_ok, w_units)``, as
        :meth:`_unit_inputs` gives one frame's."""
        if unit_acc is None:
            ua = np.zeros((n, N_SEGMENTS, 3))
            ua[:, PELVIS] = acc_f
            return (False, ua, np.zeros((n, N_SEGMENTS, 3)), np.tile(Q.IDENTITY, (n, N_SEGMENTS, 1)),
                    np.zeros((n, N_SEGMENTS), bool), unit_weights("pelvis"))
        ok = np.ones((n, N_SEGMENTS), bool) if unit_ok is None else np.asarray(unit_ok, bool).reshape(n, -1)
        return (True, np.asarray(unit_acc, float).reshape(n, N_SEGMENTS, 3),
                np.asarray(unit_pos, float).reshape(n, N_SEGMENTS, 3),
                np.asarray(seg_quat, float).reshape(n, N_SEGMENTS, 4), ok, self._w)

    def _continue_as_stream(self, frames, q, wc):
        """Leave the streaming state as :meth:`step` would after the batch's
        last frame: the last three frames of ``frames`` (posture, unit_acc,
        unit_pos, seg_rot, unit_ok, joints, c_local; each (N, …)), the
        rolling columns ``q`` (N, R, 3) or None, the centre weights."""
        n, R = len(frames[0]), self._roll.n
        c_local = frames[6] if q is not None else None      # no rolling columns: no local points
        self._hist = [tuple(a[k] for a in frames[:6]) + (c_local[k] if c_local is not None else np.zeros((R, 3)),)
                      for k in range(max(0, n - 3), n)]
        self._q = q[-1].copy() if q is not None else None
        cum = np.logical_or.accumulate(frames[4], axis=0)
        self._seen = [cum[-2] if n >= 2 else np.zeros(N_SEGMENTS, bool), cum[-1]]
        self._wc = wc
        self._started = True
        self.k = n


@dataclass
class BodyParams(ContactParams):
    """The body tracker's parameters for user interfaces
    (:func:`core.trackers.param_specs.parameter_specs`): its own, with
    units, ranges and meaning (``docs/tracker-body.md``), and the inner
    contact filter's (:class:`.contact.ContactParams`) with the two
    defaults the body tracker changes.  The defaults are the constructor's."""

    weights: str = _param("trunk", "", "units of the virtual centre: trunk, equal, pelvis, core, proximal, legs "
                          "or a comma list of segments", "body")
    sigma_e: float = _param(2.0, "m/s²", "scale of the per-point acceleration residual", "body")
    w_min: float = field(default=0.05, metadata={"unit": "–", "doc": "floor of the per-point weight", "group": "body",
                                                 "min": 0.0, "max": 1.0})
    up_scale: float = _param(0.5, "–", "an upward residual counts this much", "body")
    evidence: bool = _param(True, "–", "per-point contact evidence from its own unit's accelerometer", "body")
    rolling: bool = _param(True, "–", "rolling contact columns on the back", "body")
    reset_h: float = _param(0.08, "m", "a rolling column restarts when its point is this far above the lowest", "body")
    tp_vertical: bool = _param(True, "–", "the floor measurement ignores the per-point weights", "filter")
    t_lockout: float = _param(1.0, "s", "lock-out recovery starts after this long without a contact measurement")
    foot_ins: int | None = _param(None, "strides", "batch only: stride lengths from the foot units' own INS, their "
                                  "ratio to the posture's over this many strides either side (none: off)", "body")


BodyTracker.Params = BodyParams

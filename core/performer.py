"""A small synthetic performer: authored key poses → physically consistent clips.

``perform(name) -> Clip`` for ``"walk"``, ``"run"``, ``"roll"`` and
``"handstand"`` on :meth:`core.body.BodyModel.builtin` (1.75 m).  These are
the project's own sample motions (``sample_data/``), free of any licence.

How a motion is made
--------------------
1. **Key poses.**  Each motion is a list of key times with joint angles per
   segment (degrees: hip/knee/ankle flexion, shoulder flexion/abduction,
   elbow flexion, trunk and head pitch, pelvis yaw/pitch/roll; see
   :func:`local_pose`).  Each key pose becomes per-segment local rotations
   (relative to the parent segment), interpolated with a C² quaternion
   spline per segment (scipy ``RotationSpline``) and chained into world
   orientations.
2. **Contact schedule.**  The author says which limb touches the floor when
   ("stances"), which of its points is the pivot (the lowest point: heel
   after heel strike, toe after heel-off, palm for a hand), and the end
   segment's world orientation during the stance (a foot rolls heel → flat
   → toe with zero angular rate at flat, so the heel→toe pivot change keeps
   the pelvis velocity continuous).
3. **Root motion from the contacts** (:class:`_RootSolver`).  While a point
   is the anchor, ``pelvis(t) = W − posture_point(t)`` with ``W`` the
   point's fixed world position (set on the floor, z = 0, at touchdown, the
   instant the point's height crosses zero); in flight the pelvis follows
   the ballistic arc ``p0 + v0 τ + ½ g τ²`` (g = 9.80665 m/s²) from the
   take-off position and velocity, and the landing instant is solved as the
   moment the landing point reaches the floor on that arc; on a rounded back
   (the roll) the trunk rolls without slipping on a sphere fixed in the
   chest (``ċ = r ω × ẑ``).  A change of anchor is blended with a C²
   smootherstep over the double-support time, so the pelvis velocity is
   continuous.
4. **Contacts held exactly** (two-bone IK, :func:`_apply_ik`).  During
   each stance the limb is solved analytically (hip–knee–ankle or
   shoulder–elbow–wrist) so that its pivot stays at ``W`` to machine
   precision whatever the blends did; on a gait's toe pivot the heel rises
   about the toe as far as the planted leg needs to keep its authored knee
   bend (:func:`_heel_rise`), so it is never stretched straight.
5. **Physical transitions.**  Between stances the end joint's target is the
   authored one plus a world offset, and the end segment's orientation the
   authored one turned by a rotation vector; both are C² quintic Hermite
   curves from their value, rate and second rate at lift-off to zero and
   from zero to those at the next touchdown, so a foot or hand leaves and
   reaches the floor without a jump in velocity or acceleration (it
   decelerates into its footprint over ``fade_on`` s); the swing targets
   are kept in reach by a C² limit on the knee/elbow bend.  The legs'
   accelerometers then read what real legs do (walk shank ≲ 9 g, run
   ≲ 13 g; :func:`core.sample_data.leg_forces`).

Units: metres, seconds, degrees in the authoring tables only.  World Z-up;
the performer faces −Y (the built-in body's front) and travels along −Y.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import RotationSpline

from . import quat as Q
from .errors import OrientInputError
from .body import N_SEGMENTS, PARENTS, SEGMENT_INDEX, BodyModel
from .clip import Clip

G = 9.80665
UP = np.array([0.0, 0.0, 1.0])
#: Output frame rate of the performer's clips, Hz.
RATE = 200.0
MOTIONS = ("walk", "run", "roll", "handstand")

S = SEGMENT_INDEX
LIMBS = {  # end segment -> (upper, lower, end)
    "foot_l": ("thigh_l", "shank_l", "foot_l"),
    "foot_r": ("thigh_r", "shank_r", "foot_r"),
    "hand_l": ("upperarm_l", "forearm_l", "hand_l"),
    "hand_r": ("upperarm_r", "forearm_r", "hand_r"),
}


# ============================================================ pose authoring
def _rx(deg):
    return Q.from_axis_angle([1.0, 0.0, 0.0], np.radians(deg))


def _ry(deg):
    return Q.from_axis_angle([0.0, 1.0, 0.0], np.radians(deg))


def _rz(deg):
    return Q.from_axis_angle([0.0, 0.0, 1.0], np.radians(deg))


POSE_DEFAULTS = dict(
    yaw=0.0, pitch=0.0, roll=0.0, chest=0.0, head=0.0,
    hip_l=0.0, hip_r=0.0, abd_l=0.0, abd_r=0.0, knee_l=0.0, knee_r=0.0, ankle_l=0.0, ankle_r=0.0,
    sh_l=0.0, sh_r=0.0, sh_abd_l=0.0, sh_abd_r=0.0, elbow_l=0.0, elbow_r=0.0, wrist_l=0.0, wrist_r=0.0,
    wdev_l=0.0, wdev_r=0.0,
)


def local_pose(**angles) -> np.ndarray:
    """Local segment rotations (15, 4) from joint angles in degrees.

    Signs (the body faces −Y, left on +X): ``pitch``/``chest``/``head``
    > 0 lean forward; ``hip`` > 0 flexes (thigh forward); ``knee`` > 0
    flexes; ``ankle`` > 0 dorsiflexes (toes up); ``abd`` > 0 abducts the
    thigh; ``sh`` > 0 raises the arm forward from hanging (180 = overhead);
    ``sh_abd`` > 0 raises it sideways (90 = T-pose); ``elbow`` > 0 flexes;
    ``wrist`` > 0 extends (back of the hand up).  The pelvis rotation is
    ``Rz(yaw) Rx(pitch) Ry(roll)``.
    """
    a = dict(POSE_DEFAULTS)
    bad = set(angles) - set(a)
    if bad:
        raise KeyError(f"unknown pose angles {sorted(bad)}")
    a.update(angles)
    q = np.tile(Q.IDENTITY, (N_SEGMENTS, 1))
    q[S["pelvis"]] = Q.mul(_rz(a["yaw"]), Q.mul(_rx(a["pitch"]), _ry(a["roll"])))
    q[S["chest"]] = _rx(a["chest"])
    q[S["head"]] = _rx(a["head"])
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        q[S[f"thigh_{side}"]] = Q.mul(_rx(-a[f"hip_{side}"]), _ry(-sgn * a[f"abd_{side}"]))
        q[S[f"shank_{side}"]] = _rx(a[f"knee_{side}"])
        q[S[f"foot_{side}"]] = _rx(-a[f"ankle_{side}"])
        q[S[f"upperarm_{side}"]] = Q.mul(_rx(-a[f"sh_{side}"]), _ry(sgn * (90.0 - a[f"sh_abd_{side}"])))
        q[S[f"forearm_{side}"]] = _rz(-sgn * a[f"elbow_{side}"])
        q[S[f"hand_{side}"]] = Q.mul(_rz(sgn * a[f"wrist_{side}"]), _ry(sgn * a[f"wdev_{side}"]))
    return q


def chain(local) -> np.ndarray:
    """World orientations (..., 15, 4) from local ones (parents first)."""
    local = np.asarray(local, dtype=float)
    out = np.empty_like(local)
    for s in range(N_SEGMENTS):
        p = PARENTS[s]
        out[..., s, :] = local[..., s, :] if p < 0 else Q.mul(out[..., p, :], local[..., s, :])
    return out


class KeyedMotion:
    """Key poses interpolated by a C² quaternion spline per segment."""

    def __init__(self, times, poses):
        self.times = np.asarray(times, dtype=float)
        loc = np.stack([local_pose(**p) for p in poses])  # (K, 15, 4)
        self.splines = [RotationSpline(self.times, Q.to_scipy(loc[:, s])) for s in range(N_SEGMENTS)]

    def local(self, t):
        t = np.clip(np.asarray(t, dtype=float), self.times[0], self.times[-1])
        return np.stack([Q.from_scipy(sp(t)) for sp in self.splines], axis=1)

    def world(self, t):
        return chain(self.local(t))


def smootherstep(x):
    """C² ramp 0 → 1 on [0, 1] (6x⁵ − 15x⁴ + 10x³)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)


def cycle_keys(table, period, n_cycles, t0=0.0, phase=0.0):
    """Expand a cyclic key table ``{angle: [(percent, value), ...]}`` into
    key times and poses over ``n_cycles`` (plus one key of margin at each
    end); ``phase`` shifts the table (fraction of a cycle)."""
    pct = sorted({p % 100 for v in table.values() for p, _ in v})
    curves = {}
    for k, pts in table.items():  # periodic C² curve through each angle's keys
        d = {p % 100: v for p, v in pts}
        xs = np.array(sorted(d), dtype=float)
        ys = np.array([d[x] for x in xs])
        if len(xs) == 1:
            curves[k] = (lambda v: (lambda p: v))(ys[0])
            continue
        curves[k] = CubicSpline(np.append(xs, xs[0] + 100.0), np.append(ys, ys[0]), bc_type="periodic")
    times, poses = [], []
    for c in range(-1, n_cycles + 1):
        for p in pct:
            t = t0 + (c + p / 100.0 + phase) * period
            times.append(t)
            poses.append({k: float(f(p)) for k, f in curves.items()})
    order = np.argsort(times)
    return np.asarray(times)[order], [poses[i] for i in order]


# ============================================================ contact schedule
class Stance:
    """One limb on the floor: ``pivots`` [(t_start, point name), ...] in
    order, until ``t_off``; ``orient(t)`` the end segment's world
    orientation during the stance (None: as authored)."""

    def __init__(self, limb, pivots, t_off, orient=None):
        self.limb = limb
        self.pivots = [list(p) for p in pivots]
        self.t_off = float(t_off)
        self.orient = orient
        self.W = [None] * len(self.pivots)
        self.t_on_nominal = self.pivots[0][0]
        self.pre_orient = 0.0
        self.free_heel = False  # a foot's last (toe) pivot: the heel rises as the leg needs (IK)

    @property
    def t_on(self):
        return self.pivots[0][0]

    def pivot_at(self, t):
        """Index of the active pivot at each time (−1 outside the stance)."""
        t = np.asarray(t, dtype=float)
        idx = np.full(t.shape, -1)
        for i, (ts, _) in enumerate(self.pivots):
            idx[t >= ts] = i
        idx[(t < self.t_on) | (t > self.t_off)] = -1
        return idx


def foot_roll(stance_ref, yaw_deg, strike_deg, flat_frac, heel_off_frac, toe_off_deg, push=False):
    """Foot world orientation during a stance: heel strike with the toes
    ``strike_deg`` up, rolling to flat (zero rate) by ``flat_frac`` of the
    stance, flat until ``heel_off_frac``, then heel rising to ``toe_off_deg``
    at toe-off; heading ``yaw_deg``.  Pitch ramps are C² smootherstep."""

    def orient(t):
        st = stance_ref[0]
        t_on = getattr(st, "t_on_nominal", st.t_on)
        u = (np.asarray(t, dtype=float) - t_on) / (st.t_off - t_on)
        a = -strike_deg * (1.0 - smootherstep(u / flat_frac))
        x = np.clip((u - heel_off_frac) / (1.0 - heel_off_frac), 0.0, 1.0)
        # push-off: the heel still rising fast at toe-off (x²), else come to rest (C²)
        b = toe_off_deg * (x * x if push else smootherstep(x))
        pitch = np.where(u < heel_off_frac, a, b)
        return Q.mul(_rz(yaw_deg), Q.from_axis_angle([1.0, 0.0, 0.0], np.radians(pitch)))

    return orient


def hand_flat(side, yaw_deg=0.0, fingers=(0.0, -1.0, 0.0)):
    """Hand world orientation flat on the floor, palm down, fingers along
    ``fingers`` (world, horizontal), rotated by ``yaw_deg``."""
    f = np.asarray(fingers, dtype=float)
    f = f / np.linalg.norm(f)
    x = f if side == "l" else -f  # the hand's local +X points to the fingers on the left, away on the right
    z = UP
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    q0 = Q.mul(_rz(yaw_deg), Q.from_matrix(R))

    def orient(t):
        return np.broadcast_to(q0, np.shape(t) + (4,)).copy()

    return orient


def _next_pivot_W(body, st, i):
    """World position of pivot i from pivot i−1 on the same rigid end
    segment at the switch time (its contact orientation then)."""
    tp = st.pivots[i][0]
    q = st.orient(np.array([tp]))[0]
    a = body.point_local[body.point_index(st.pivots[i - 1][1])]
    b = body.point_local[body.point_index(st.pivots[i][1])]
    return np.asarray(st.W[i - 1]) + Q.rotate(q, b - a)


# ============================================================ root solver
class _Anchor:
    """One anchor of the pelvis: ("point", stance, pivot index) |
    ("flight",) | ("rocker", segment, centre_local, radius); starting at
    ``t`` and blended from the previous anchor over ``blend`` s."""

    def __init__(self, kind, t, blend=0.0, stance=None, pivot=0, touchdown=False, search=(0.15, 0.15),
                 seg=None, centre=None, radius=None):
        self.kind, self.t, self.blend = kind, float(t), float(blend)
        self.stance, self.pivot, self.touchdown, self.search = stance, pivot, touchdown, search
        self.seg, self.centre, self.radius = seg, centre, radius
        self.pre = 0.0          # s: window before touchdown over which the pelvis is lowered
        self.pre_nominal = 0.25
        self.delta = 0.0        # m: how far (the touchdown point's height at t)
        self.blend_until = None

    @property
    def start(self):
        return self.t - self.pre


class _RootSolver:
    """Pelvis path from the contact schedule (see the module docstring)."""

    def __init__(self, body, motion, stances, anchors, p0_xy=(0.0, 0.0)):
        self.body = body
        self.motion = motion
        self.stances = stances
        self.anchors = anchors
        self.p0_xy = np.asarray(p0_xy, dtype=float)
        self._finalised = []
        self.touchdown_shift = []
        self.touchdown_miss = []

    # posture used by the solver: authored, with stance end orientations
    def seg_quat(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        q = self.motion.world(t)
        for st in self.stances:
            if st.orient is None:
                continue
            m = (t >= st.t_on) & (t <= st.t_off)
            if np.any(m):
                q[m, S[st.limb]] = st.orient(t[m])
            if st.pre_orient > 0:  # the end segment turns to its contact orientation before touchdown
                t_a = st.t_on_nominal - st.pre_orient
                m = (t >= t_a) & (t < st.t_on)
                if np.any(m):
                    w = smootherstep((t[m] - t_a) / st.pre_orient)
                    q[m, S[st.limb]] = Q.slerp(q[m, S[st.limb]], st.orient(t[m]), w)
        return q

    def point_rel(self, name, t):
        """Posture (pelvis-relative, world axes) of one point at times t."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        i = self.body.point_index(name)
        return self.body.fk(self.seg_quat(t))[:, i]

    def centre_rel(self, a, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        q = self.seg_quat(t)
        return self.body.joints(q)[:, a.seg] + Q.rotate(q[:, a.seg], a.centre)

    # --------------------------------------------------------------- solve
    def solve(self):
        anchors = self.anchors
        a0 = anchors[0]
        assert a0.kind == "point" and a0.blend == 0.0 and not a0.touchdown
        st = a0.stance
        rel = self.point_rel(st.pivots[a0.pivot][1], [a0.t])[0]
        self.p0_z = -rel[2]
        st.W[a0.pivot] = np.array([self.p0_xy[0] + rel[0], self.p0_xy[1] + rel[1], 0.0])
        for i in range(a0.pivot):
            st.W[i] = st.W[a0.pivot]  # before the clip starts: never used
        self._finalised = [a0]
        for a in anchors[1:]:
            self._prepare(a)
            self._finalised.append(a)
        return self

    def _prepare(self, a):
        prev_n = len(self._finalised)
        if a.kind == "point":
            st = a.stance
            name = st.pivots[a.pivot][1]
            if a.touchdown == "lower":
                # touch down at the authored time: lower the pelvis (the planted
                # trailing leg bends) over `pre` s so the point meets the floor
                tp = np.array([a.t])
                a.delta = float(self._eval(tp, prev_n)[0, 2] + self.point_rel(name, tp)[0, 2])
                a.pre = min(a.pre_nominal, a.t - self._finalised[-1].t - 0.01)
                self.touchdown_miss.append(a.delta)
            elif a.touchdown == "auto":
                # first floor crossing near the authored time; if the point is
                # still above the floor then, lower the pelvis onto it instead
                lo = max(a.t - a.search[0], self._finalised[-1].t + 0.02)
                tt = np.arange(lo, a.t + a.search[1], 5e-4)
                z = self._eval(tt, prev_n)[:, 2] + self.point_rel(name, tt)[:, 2]
                cross = np.flatnonzero((z[1:] <= 0.0) & (z[:-1] > 0.0))
                t_nom = a.t
                if len(cross):
                    k = cross[0]
                    a.t = float(tt[k] + (tt[k + 1] - tt[k]) * z[k] / (z[k] - z[k + 1]))
                elif z[0] <= 0.0:
                    a.t = float(lo)
                    self.touchdown_miss.append(float(z[0]))
                else:
                    tp = np.array([a.t])
                    a.delta = float(self._eval(tp, prev_n)[0, 2] + self.point_rel(name, tp)[0, 2])
                    a.pre = min(a.pre_nominal, a.t - self._finalised[-1].t - 0.01)
                    self.touchdown_miss.append(a.delta)
                st.pivots[a.pivot][0] = a.t
                self.touchdown_shift.append(a.t - t_nom)
            elif a.touchdown:
                lo = max(a.t - a.search[0], self._finalised[-1].t + 0.02)
                t_nom = a.t
                a.t = self._touchdown(name, lo, a.t + a.search[1], prev_n)
                st.pivots[a.pivot][0] = a.t
                self.touchdown_shift.append(a.t - t_nom)
            if a.blend_until is not None:
                a.blend = max(a.blend_until - a.t, 0.02)
            if st.W[a.pivot] is None and a.pivot > 0 and st.W[a.pivot - 1] is not None:
                st.W[a.pivot] = _next_pivot_W(self.body, st, a.pivot)
            if st.W[a.pivot] is None:
                tp = st.pivots[a.pivot][0]
                W = self._eval(np.array([tp]), prev_n, _pending=a)[0] + self.point_rel(name, [tp])[0]
                if a.pivot == 0:
                    W[2] = 0.0
                st.W[a.pivot] = W
        elif a.kind == "flight":
            h = 1e-4  # one-sided (the stance posture ends at take-off)
            p = self._eval(np.array([a.t - 2 * h, a.t - h, a.t]), prev_n)
            a.p0, a.v0 = p[2], (3 * p[2] - 4 * p[1] + p[0]) / (2 * h)
        elif a.kind == "rocker":
            if a.touchdown:  # the back meets the floor: sphere bottom crosses z = 0
                tt = np.arange(max(a.t - a.search[0], self._finalised[-1].t + 0.02), a.t + a.search[1], 5e-4)
                z = self._eval(tt, prev_n)[:, 2] + self.centre_rel(a, tt)[:, 2] - a.radius
                cross = np.flatnonzero((z[1:] <= 0.0) & (z[:-1] > 0.0))
                t_nom = a.t
                if len(cross):
                    k = cross[0]
                    a.t = float(tt[k] + (tt[k + 1] - tt[k]) * z[k] / (z[k] - z[k + 1]))
                else:  # closest approach
                    k = int(np.argmin(np.abs(z)))
                    a.t = float(tt[k])
                    self.touchdown_miss.append(float(z[k]))
                self.touchdown_shift.append(a.t - t_nom)
            c0 = self._eval(np.array([a.t]), prev_n)[0] + self.centre_rel(a, [a.t])[0]
            c0[2] = a.radius
            tg = np.arange(a.t, self.motion.times[-1] + 0.01, 1e-3)
            q = self.seg_quat(tg)[:, a.seg]
            dq = np.gradient(q, tg, axis=0)
            w = 2.0 * Q.mul(dq, Q.conj(q))[:, 1:]  # world angular velocity
            v = a.radius * np.cross(w, UP)
            c = c0 + np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(tg)[:, None], 0)])
            a.grid, a.cpath = tg, c

    def _touchdown(self, name, lo, hi, n_prev):
        """First time in [lo, hi] when the point, carried by the previous
        anchors, reaches the floor (z crosses 0 downwards); ``lo`` if it is
        already on or below it there, ``hi`` if it never gets there."""
        tt = np.arange(lo, hi, 5e-4)
        z = self._eval(tt, n_prev)[:, 2] + self.point_rel(name, tt)[:, 2]
        if z[0] <= 0.0:
            self.touchdown_miss.append(float(z[0]))
            return float(lo)
        below = np.flatnonzero((z[1:] <= 0.0) & (z[:-1] > 0.0))
        if len(below) == 0:  # closest approach: the height left is absorbed by the leg (IK)
            k = int(np.argmin(z))
            self.touchdown_miss.append(float(z[k]))
            return float(tt[k])
        k = below[0]
        return float(tt[k] + (tt[k + 1] - tt[k]) * z[k] / (z[k] - z[k + 1]))

    def _g(self, a, t):
        """The anchor's own pelvis formula at times t."""
        if a.kind == "point":
            st = a.stance
            return st.W[a.pivot] - self.point_rel(st.pivots[a.pivot][1], t)
        if a.kind == "flight":
            tau = (t - a.t)[:, None]
            return a.p0 + a.v0 * tau + 0.5 * np.array([0.0, 0.0, -G]) * tau ** 2
        if a.kind == "rocker":
            c = np.stack([np.interp(t, a.grid, a.cpath[:, k]) for k in range(3)], axis=1)
            return c - self.centre_rel(a, t)
        raise ValueError(a.kind)

    def _eval(self, t, n=None, _pending=None):
        """Pelvis positions at times t using the first n finalised anchors
        (plus ``_pending``, the anchor being prepared, if given)."""
        anchors = list(self._finalised[: (len(self._finalised) if n is None else n)])
        if _pending is not None:
            anchors.append(_pending)
        t = np.asarray(t, dtype=float)
        out = np.zeros((len(t), 3))
        starts = np.array([a.start for a in anchors])
        which = np.maximum(np.searchsorted(starts, t, side="right") - 1, 0)
        for e in np.unique(which):
            m = which == e
            out[m] = self._formula(anchors, int(e), t[m])
        return out

    def _formula(self, anchors, e, t):
        """Anchor e's pelvis formula: its own g, blended in from the previous
        formula (lowered by ``delta`` over the ``pre`` window)."""
        a = anchors[e]
        known = not (a.kind == "point" and a.stance.W[a.pivot] is None)
        if e == 0:
            return self._g(a, t)
        if known and np.all(t >= a.t + a.blend) and not (a.blend == 0 and np.any(t < a.t)):
            return self._g(a, t)
        prev = self._formula(anchors, e - 1, t)
        if a.kind == "flight":
            # unloading before take-off: blend the stance formula into the
            # arc over `pre` s so the acceleration reaches -g continuously
            s = smootherstep((t - a.start) / a.pre) if a.pre > 0 else (t >= a.t).astype(float)
            return (1.0 - s[:, None]) * prev + s[:, None] * self._g(a, t)
        if a.pre > 0.0:
            prev = prev - a.delta * smootherstep((t - a.start) / a.pre)[:, None] * UP
        if not known:
            return prev  # W is being set from the pelvis at touchdown
        g = self._g(a, t)
        s = smootherstep((t - a.t) / a.blend) if a.blend > 0 else (t >= a.t).astype(float)
        return (1.0 - s[:, None]) * prev + s[:, None] * g

    def pelvis(self, t):
        return self._eval(np.asarray(t, dtype=float))


# ============================================================ contact IK
def _two_bone(root, target, L1, L2, hinge):
    """Middle-joint positions (n, 3) for a two-bone chain root→target with
    lengths L1, L2, bending about the joint's hinge axis (n, 3) in world
    axes: the middle joint lies in the plane perpendicular to the hinge,
    on the side ``target_dir × hinge`` (a knee in front, an elbow behind),
    so the bend never flips.  Also returns whether the target was within
    reach."""
    d = target - root
    dist = np.linalg.norm(d, axis=1)
    u = d / dist[:, None]
    reach = dist <= L1 + L2 + 1e-6  # a straight limb is within reach
    dc = np.clip(dist, abs(L1 - L2) + 1e-9, L1 + L2 - 1e-9)
    cos_a = np.clip((L1 ** 2 + dc ** 2 - L2 ** 2) / (2 * L1 * dc), -1.0, 1.0)
    hp = np.cross(u, hinge)
    hp /= np.maximum(np.linalg.norm(hp, axis=1, keepdims=True), 1e-12)
    mid = root + L1 * (cos_a[:, None] * u + np.sqrt(1.0 - cos_a ** 2)[:, None] * hp)
    return mid, reach


def _quintic(t, t0, t1, y0, y1):
    """C² quintic Hermite on [t0, t1] (s): values at times t (n,) from the
    end states ``y0``/``y1`` = (value, rate, second rate), each (3,)
    (position m, m/s, m/s² or rotation vector rad, rad/s, rad/s²)."""
    T = t1 - t0
    s = np.clip((np.asarray(t, dtype=float) - t0) / T, 0.0, 1.0)[:, None]
    s2, s3 = s * s, s * s * s
    s4, s5 = s3 * s, s3 * s2
    h00 = 1 - 10 * s3 + 15 * s4 - 6 * s5
    h10 = s - 6 * s3 + 8 * s4 - 3 * s5
    h20 = 0.5 * (s2 - 3 * s3 + 3 * s4 - s5)
    h21 = 0.5 * (s3 - 2 * s4 + s5)
    h11 = -4 * s3 + 7 * s4 - 3 * s5
    h01 = 10 * s3 - 15 * s4 + 6 * s5
    (p0, v0, a0), (p1, v1, a1) = y0, y1
    return h00 * p0 + h10 * (T * v0) + h20 * (T * T * a0) + h21 * (T * T * a1) + h11 * (T * v1) + h01 * p1


def _edge_state(y, h, last):
    """(value, rate, second rate) of a frame series ``y`` (k, 3) at its last
    (``last``) or first frame, by one-sided second-order differences over
    frames ``h`` s apart (zero rates when the series is too short)."""
    if not last:
        y = y[::-1]
        h = -h
    p = y[-1]
    if len(y) < 4:
        return p, np.zeros(3), np.zeros(3)
    v = (3 * y[-1] - 4 * y[-2] + y[-3]) / (2 * h)
    a = (2 * y[-1] - 5 * y[-2] + 4 * y[-3] - y[-4]) / (h * h)
    return p, v, a


def _soft_reach(root, target, L1, L2, lo_deg, hi_deg):
    """Swing targets pulled into reach: the cosine of the middle joint's
    bend ``c`` (1 = straight) is limited smoothly (``tanh``, C²) to below
    ``cos(lo_deg)``, starting at ``cos(hi_deg)``, and the target moved along
    root→target to the distance that bend gives (m, world axes)."""
    d = target - root
    dist = np.linalg.norm(d, axis=1)
    c = (dist ** 2 - L1 ** 2 - L2 ** 2) / (2 * L1 * L2)
    c_s, c_m = np.cos(np.radians(hi_deg)), np.cos(np.radians(lo_deg))
    cs = np.where(c > c_s, c_s + (c_m - c_s) * np.tanh((c - c_s) / (c_m - c_s)), c)
    new = np.sqrt(L1 ** 2 + L2 ** 2 + 2 * L1 * L2 * cs)
    return root + d * (new / dist)[:, None]


def _heel_rise(st, t, piv, toe, q_end, target, root, d_auth, soft=0.005):
    """The last pivot (a toe) of a foot's stance with the heel free: the foot
    turns about the toe's lateral axis (world, the foot's local X) by the
    angle that brings the hip–ankle distance down towards the authored one
    ``d_auth`` (n,) m — by the smooth positive part (width ``soft`` m) of the
    excess, weighted by a C² smootherstep from the toe pivot's start to
    lift-off — so the planted trailing leg keeps its authored knee bend
    instead of being stretched straight; the heel only rises.  ``toe``,
    ``target``, ``root`` (n, 3) are rel. the pelvis (m, world axes).
    Returns the new end orientations and end-joint targets."""
    last = len(st.pivots) - 1
    m = piv == last
    if last == 0 or not np.any(m):
        return q_end, target
    t_a = st.pivots[last][0]
    w = smootherstep((t[m] - t_a) / max(st.t_off - t_a, 1e-6))
    d = np.linalg.norm(target[m] - root[m], axis=1)
    x = d - d_auth[m]
    d_des = d - w * 0.5 * (x + np.sqrt(x * x + soft * soft))
    n = Q.rotate(q_end[m], np.array([1.0, 0.0, 0.0]))
    a = target[m] - toe[m]
    b = toe[m] - root[m]
    a_par = np.sum(a * n, axis=1)[:, None] * n
    a_perp = a - a_par
    a_q = np.cross(n, a_perp)
    # |b + a(φ)|² = d_des²: α cos φ + β sin φ = γ
    alpha = np.sum(b * a_perp, axis=1)
    beta = np.sum(b * a_q, axis=1)
    gamma = 0.5 * (d_des ** 2 - np.sum(b * b, axis=1) - np.sum(a * a, axis=1)) - np.sum(b * a_par, axis=1)
    rho = np.hypot(alpha, beta)
    base = np.arctan2(beta, alpha)
    dphi = np.arccos(np.clip(gamma / rho, -1.0, 1.0))
    r1, r2 = base + dphi, base - dphi
    r1 = (r1 + np.pi) % (2 * np.pi) - np.pi
    r2 = (r2 + np.pi) % (2 * np.pi) - np.pi
    phi = np.where(np.abs(r1) < np.abs(r2), r1, r2)
    turn = Q.from_axis_angle(n, phi)
    q_end, target = q_end.copy(), target.copy()
    q_end[m] = Q.mul(turn, q_end[m])
    target[m] = toe[m] + Q.rotate(turn, a)
    return q_end, target


def _apply_ik(body, solver, times, pelvis, q_auth, fade=0.2, fade_on=0.15, bend_lo=3.0, bend_hi=12.0):
    """Hold every stance pivot at its world position by two-bone IK, and
    make the limb's end leave and reach the floor smoothly.

    During a stance the end joint (ankle, wrist) is where the pivot at ``W``
    and the contact orientation put it.  Between stances its target is the
    authored position plus an offset ``o(t)`` (m, world axes) and the end
    segment's orientation the authored one turned by a rotation vector
    ``r(t)`` (rad, world axes); both are quintic Hermite curves that take
    the offset's value, rate and second rate at lift-off (one-sided
    differences of the stance frames) to zero within ``fade`` s, and from
    zero to those of the next touchdown within ``fade_on`` s (a hand: its
    pre-orientation time if longer) — over the whole swing when it is
    shorter — so the end segment's world position and
    orientation are C² through lift-off and touchdown (no velocity jump, a
    foot decelerates into its footprint).  Out of the stances the target is
    kept within reach (:func:`_soft_reach`: the bend between ``bend_hi``
    and at least ``bend_lo`` degrees), so a limb never snaps straight.
    Returns the final world orientations (N, 15, 4) and the worst reach
    shortfall during the stances (m)."""
    q = q_auth.copy()
    joints = body.joints(q_auth)
    h = float(times[1] - times[0]) if len(times) > 1 else 1.0
    worst = 0.0
    by_limb = {}
    for st in solver.stances:
        by_limb.setdefault(st.limb, []).append(st)
    for limb, stances in by_limb.items():
        up, lo, end = (S[n] for n in LIMBS[limb])
        e_up = body.offsets[lo] / np.linalg.norm(body.offsets[lo])
        e_lo = body.offsets[end] / np.linalg.norm(body.offsets[end])
        L1, L2 = np.linalg.norm(body.offsets[lo]), np.linalg.norm(body.offsets[end])
        # hinge axes (upper segment frame), signed so that u × hinge points to
        # the knee's front / the elbow's back (see local_pose)
        hinge_local = {"foot_l": (1.0, 0, 0), "foot_r": (1.0, 0, 0), "hand_l": (0, 0, -1.0), "hand_r": (0, 0, 1.0)}[limb]

        def solve(idx, target, q_end):
            root = joints[idx, up]
            mid, reach = _two_bone(root, target, L1, L2, Q.rotate(q_auth[idx, up], hinge_local))
            q[idx, up] = Q.mul(Q.from_two_vectors(Q.rotate(q_auth[idx, up], e_up), mid - root), q_auth[idx, up])
            q[idx, lo] = Q.mul(Q.from_two_vectors(Q.rotate(q_auth[idx, lo], e_lo), target - mid), q_auth[idx, lo])
            q[idx, end] = q_end
            return reach

        stance_mask = np.zeros(len(times), bool)
        held = []  # (first frame, last frame, offsets (k, 3), rotation offsets (k, 3))
        for st in sorted(stances, key=lambda s: s.t_on):
            m = (times >= st.t_on) & (times <= st.t_off)
            if not np.any(m):
                continue
            idx = np.flatnonzero(m)
            piv = st.pivot_at(times[idx])
            q_end = st.orient(times[idx]) if st.orient is not None else q_auth[idx, end]
            W = np.stack([st.W[i] for i in piv])
            local = body.point_local[[body.point_index(st.pivots[i][1]) for i in piv]]
            target = W - Q.rotate(q_end, local) - pelvis[idx]  # end-joint position rel. pelvis
            if st.free_heel:
                q_end, target = _heel_rise(st, times[idx], piv, W - pelvis[idx], q_end, target, joints[idx, up],
                                           np.linalg.norm(joints[idx, end] - joints[idx, up], axis=1))
            dist = np.linalg.norm(target - joints[idx, up], axis=1)
            reach = dist <= L1 + L2 + 1e-6
            if not reach.all():
                k = int(np.argmin(reach))
                if k >= 0.7 * len(idx) and reach[:k].all():
                    # the leg is fully stretched: the limb lifts off here
                    st.t_off = float(times[idx[k]]) - 1e-9
                    idx, q_end, target, dist = (x[:k] for x in (idx, q_end, target, dist))
            worst = max(worst, float(np.max(dist - (L1 + L2), initial=0.0)))
            solve(idx, target, q_end)
            stance_mask[idx] = True
            o = target - joints[idx, end]
            r = Q.to_rotvec(Q.mul(q_end, Q.conj(q_auth[idx, end])))
            held.append((idx[0], idx[-1], o, r, max(fade_on, st.pre_orient)))
        # swings: authored end + C² offsets (lift-off state -> 0 -> touchdown state)
        n = len(times)
        O = np.zeros((n, 3))
        Rv = np.zeros((n, 3))
        zero = (np.zeros(3), np.zeros(3), np.zeros(3))
        bounds = [(-1, None)] + [(a, b) for a, b, _, _, _ in held] + [(n, None)]
        approach = [fo for *_, fo in held] + [fade_on]
        edges = [(None, None)] + [((_edge_state(o, h, False), _edge_state(r, h, False)),
                                   (_edge_state(o, h, True), _edge_state(r, h, True))) for _, _, o, r, _ in held]
        edges.append((None, None))
        for g in range(len(bounds) - 1):
            k0 = bounds[g][1] if g > 0 else -1          # last frame of the stance before the swing
            k1 = bounds[g + 1][0]                        # first frame of the stance after it
            if k1 - k0 < 2:
                continue
            f = np.arange(k0 + 1, k1)
            f = f[(f >= 0) & (f < n)]
            if not len(f):
                continue
            tf = times[f]
            after = edges[g][1] if g > 0 else None      # state at lift-off of the stance before
            before = edges[g + 1][0] if g + 1 < len(edges) - 1 else None  # state at the next touchdown
            t_a = times[k0] if g > 0 else None
            t_b = times[k1] if k1 < n else None
            for Y, j in ((O, 0), (Rv, 1)):
                fo = approach[g]  # approach time of the stance after the swing
                if after is not None and before is not None and t_b - t_a <= fade + fo:
                    Y[f] = _quintic(tf, t_a, t_b, after[j], before[j])
                    continue
                if after is not None:
                    mm = tf <= t_a + fade
                    Y[f[mm]] += _quintic(tf[mm], t_a, t_a + fade, after[j], zero)
                if before is not None:
                    mm = tf >= t_b - fo
                    Y[f[mm]] += _quintic(tf[mm], t_b - fo, t_b, zero, before[j])
        m = np.flatnonzero(~stance_mask)
        if len(m):
            target = _soft_reach(joints[m, up], joints[m, end] + O[m], L1, L2, bend_lo, bend_hi)
            solve(m, target, Q.mul(Q.from_rotvec(Rv[m]), q_auth[m, end]))
    return q, worst


# ============================================================ the motions
WALK = {  # percent of the right-leg cycle (0 = right heel strike) -> degrees
    "hip_r": [(0, 22), (15, 11.8), (30, 1.6), (50, -12), (60, -6), (72, 15), (86, 25), (100, 22)],
    "knee_r": [(0, 7), (15, 15), (40, 8), (50, 22), (60, 40), (73, 64), (88, 25), (100, 7)],  # ~5-7° at heel strike
    "ankle_r": [(0, 0), (60, -12), (70, 2), (82, 10), (92, 8)],
    "sh_r": [(0, -14), (50, 16), (100, -14)],
    "elbow_r": [(0, 12), (50, 28), (100, 12)],
    "pitch": [(0, 5), (25, 4), (50, 5), (75, 4), (100, 5)],
    "yaw": [(0, 4), (50, -4), (100, 4)],
    "roll": [(0, 0), (25, 2.5), (50, 0), (75, -2.5)],
    "abd_r": [(0, 0), (25, -2.5), (50, 0), (75, 2.5)],  # the legs stay plumb under the pelvis roll
    "chest": [(0, 2), (25, 3), (50, 2), (75, 3), (100, 2)],
}

RUN = {
    "hip_r": [(0, 22), (15, 10), (35, -14), (55, 5), (80, 45), (92, 36), (100, 22)],
    "knee_r": [(0, 28), (14, 42), (30, 22), (35, 20), (42, 40), (55, 95), (70, 115), (88, 38), (100, 28)],
    "ankle_r": [(0, 5), (35, -20), (60, 0), (85, 8), (100, 5)],
    "sh_r": [(0, -30), (50, 35), (100, -30)],
    "elbow_r": [(0, 85), (50, 100), (100, 85)],
    "pitch": [(0, 10), (25, 11), (50, 10), (75, 11), (100, 10)],
    "yaw": [(0, -5), (50, 5), (100, -5)],
    "chest": [(0, 4), (100, 4)],
}


def _mirror(table):
    """Left-side entries from the right-side ones, half a cycle later."""
    out = dict(table)
    for k, pts in table.items():
        if k.endswith("_r"):
            shifted = {}
            for p, v in pts:
                shifted.setdefault((p + 50) % 100, v)
            out[k[:-1] + "l"] = sorted(shifted.items())
    return out


def _gait(body, table, period, n_cycles, stance_frac, strike_deg, flat_frac, heel_off_frac, toe_off_deg,
          flight=False, blend=0.06, push=False, unload=0.08):
    """A cyclic gait: right heel strike at 0 % of each cycle, left at 50 %.

    Walking (``flight=False``): the next heel strike is blended in over the
    double support (until the trailing toe-off).  Running: each stance ends
    in a ballistic flight; the next foot lands when it reaches the floor on
    the arc, and the landing is blended over ``blend`` s."""
    times, poses = cycle_keys(_mirror(table), period, n_cycles)
    for p in poses:  # gait tables give the thigh's angle from the vertical: add the pelvis tilt
        for side in ("l", "r"):
            p[f"hip_{side}"] = p.get(f"hip_{side}", 0.0) + p.get("pitch", 0.0)
    motion = KeyedMotion(times, poses)
    stances, anchors = [], []
    for c in range(n_cycles):
        for side, ph in (("r", 0.0), ("l", 0.5)):
            t_on = (c + ph) * period
            t_off = t_on + stance_frac * period
            ref = [None]
            orient = foot_roll(ref, 0.0, strike_deg, flat_frac, heel_off_frac, toe_off_deg, push)
            t_sw = t_on + 0.5 * (flat_frac + heel_off_frac) * stance_frac * period
            st = Stance(f"foot_{side}", [(t_on, f"heel_{side}"), (t_sw, f"toe_{side}")], t_off, orient)
            st.free_heel = True
            ref[0] = st
            stances.append(st)
    for k, st in enumerate(stances):
        if k == 0:
            pass  # the clip starts at the first stance's foot-flat (other foot in mid-swing)
        elif flight:
            anchors.append(_Anchor("point", st.t_on, blend=blend, stance=st, pivot=0, touchdown=True,
                                   search=(0.1, 0.1)))
        else:
            a = _Anchor("point", st.t_on, stance=st, pivot=0, touchdown="lower")
            a.pre_nominal = 0.25
            a.blend_until = stances[k - 1].t_off  # double support
            anchors.append(a)
        anchors.append(_Anchor("point", st.pivots[1][0], stance=st, pivot=1))
        if flight and k < len(stances) - 1:
            a = _Anchor("flight", st.t_off)
            a.pre = unload
            anchors.append(a)
    # start and end at foot-flat of the first / last stance (the other foot swings)
    return motion, stances, anchors, stances[-1].pivots[1][0]


def _walk(body):
    T = 1.08
    return _gait(body, WALK, T, 6, stance_frac=0.60, strike_deg=12.0, flat_frac=0.12, heel_off_frac=0.68,
                 toe_off_deg=30.0)


def _run(body):
    T = 0.72
    return _gait(body, RUN, T, 6, stance_frac=0.36, strike_deg=6.0, flat_frac=0.15, heel_off_frac=0.45,
                 toe_off_deg=32.0, flight=True, blend=0.10, push=True)


def _timeline(keys):
    """Key poses from [(time, {angle: deg}), ...]; each pose inherits the
    previous one's angles (so a key lists only what changes)."""
    times, poses, cur = [], [], {}
    for t, p in keys:
        cur = dict(cur)
        cur.update(p)
        times.append(t)
        poses.append(cur)
    return KeyedMotion(times, poses)


def _flat_foot(yaw=0.0):
    def orient(t):
        return np.broadcast_to(_rz(yaw), np.shape(t) + (4,)).copy()

    return orient


def _hand(side):
    """Hand flat on the floor, palm down, fingers turned outwards (the
    orientation the authored wrist reaches in the handstand hold)."""
    return hand_flat(side, fingers=(1.0, 0.0, 0.0) if side == "l" else (-1.0, 0.0, 0.0))


def _handstand(body):
    """Stand, fold forward and plant the hands (bent knees), lift the legs
    into a handstand, hold it, then four hand steps (right, left, right,
    left: lean over the supporting hand, lift, replace)."""
    hold = dict(pitch=180, chest=0, hip_l=0, hip_r=0, knee_l=4, knee_r=4, ankle_l=-30, ankle_r=-30, head=-20,
                sh_l=175, sh_r=175, sh_abd_l=8, sh_abd_r=8, elbow_l=16, elbow_r=16, roll=0,
                wrist_l=5, wrist_r=5, wdev_l=-80, wdev_r=-80)
    keys = [
        (0.0, dict(sh_abd_l=0, sh_abd_r=0, elbow_l=5, elbow_r=5)),
        (0.6, dict()),
        (1.2, dict(sh_l=120, sh_r=120, elbow_l=10, elbow_r=10, sh_abd_l=8, sh_abd_r=8)),
        (1.9, dict(pitch=95, chest=15, hip_l=115, hip_r=115, knee_l=30, knee_r=30, sh_l=150, sh_r=150, head=-15,
                   wrist_l=5, wrist_r=5, wdev_l=-70, wdev_r=-70)),
        (2.3, dict(pitch=115, chest=15, hip_l=140, hip_r=140, knee_l=35, knee_r=35, sh_l=145, sh_r=145,
                   head=-20, elbow_l=10, elbow_r=10, ankle_l=10, ankle_r=10)),
        (2.75, dict(pitch=135, chest=10, hip_l=140, hip_r=140, knee_l=45, knee_r=45, sh_l=160, sh_r=160,
                    ankle_l=-10, ankle_r=-10, elbow_l=16, elbow_r=16)),
        (3.25, dict(pitch=165, chest=3, hip_l=60, hip_r=60, knee_l=25, knee_r=25, sh_l=172, sh_r=172,
                    ankle_l=-10, ankle_r=-10, elbow_l=20, elbow_r=20)),
        (3.75, hold),
        (4.6, hold),
    ]
    t = 4.6
    steps = []
    for side in ("r", "l", "r", "l"):
        lean = -5.0 if side == "r" else 5.0  # pelvis roll: the inverted body leans over the other hand
        keys += [
            (t + 0.20, dict(roll=lean)),
            (t + 0.36, {f"sh_{side}": 162, f"elbow_{side}": 30, "roll": lean}),
            (t + 0.55, {f"sh_{side}": 175, f"elbow_{side}": 16, "roll": 0.0}),
            (t + 0.75, dict(roll=0)),
        ]
        steps.append((side, t, t + 0.6))
        t += 0.75
    t_end = t + 0.6
    keys.append((t_end, dict(hold)))
    motion = _timeline(keys)

    t_hands, t_lift = 2.3, 2.9
    feet = {}
    for s_ in ("l", "r"):  # flat, then the heels rise (toe pivot) as the hips go over the hands
        ref = [None]
        feet[s_] = Stance(f"foot_{s_}", [(0.0, f"heel_{s_}"), (2.0, f"toe_{s_}")], t_lift,
                          foot_roll(ref, 0.0, 0.0, 0.01, 2.45 / t_lift, 55.0))
        ref[0] = feet[s_]
    hands = {s_: [] for s_ in ("l", "r")}
    last_on = {s_: t_hands for s_ in ("l", "r")}
    for side, off, on in steps:
        hands[side].append(Stance(f"hand_{side}", [(last_on[side], f"palm_{side}")], off, _hand(side)))
        last_on[side] = on
    for s_ in ("l", "r"):
        hands[s_].append(Stance(f"hand_{s_}", [(last_on[s_], f"palm_{s_}")], t_end, _hand(s_)))
    stances = [feet["l"], feet["r"]] + hands["l"] + hands["r"]
    for st in hands["l"] + hands["r"]:
        st.pre_orient = 0.25

    anchors = [_Anchor("point", 0.0, stance=feet["l"], pivot=0)]
    a = _Anchor("point", t_hands, stance=hands["l"][0], pivot=0, touchdown="auto", search=(0.3, 0.1))
    a.pre_nominal = 0.3
    a.blend_until = t_lift - 0.15  # from the feet to the hands while all four are down
    anchors.append(a)
    cur = {"l": 0, "r": 0}
    for side, off, on in steps:
        # the left hand anchors the first hold; a replaced hand takes over
        # (blended) before the other one lifts
        cur[side] += 1
        a = _Anchor("point", on, stance=hands[side][cur[side]], pivot=0, touchdown="auto", search=(0.28, 0.15))
        a.pre_nominal = 0.1
        a.blend_until = on + 0.12
        anchors.append(a)
    return motion, stances, anchors, t_end


def _flattened(motion, seg, t, up_local=(0.0, 0.0, 1.0)):
    """A constant contact orientation: the authored orientation of ``seg``
    at time t, turned by the smallest rotation that makes its local
    ``up_local`` axis point up (a hand laid flat, palm down)."""
    q = motion.world(np.array([t]))[0, S[seg]]
    q = Q.mul(Q.from_two_vectors(Q.rotate(q, up_local), UP), q)

    def orient(tt):
        return np.broadcast_to(q, np.shape(tt) + (4,)).copy()

    return orient


def _fit_back_sphere(body, pose, first, last, radius):
    """Centre (chest frame) of the sphere of ``radius`` through the back
    points ``first`` and ``last`` in the tucked ``pose``, on the front side
    of the line between them: the rounded back the roll rolls on (the flat
    back points between them lie just inside it)."""
    q = chain(local_pose(**pose))
    j = body.joints(q)
    pts = body.fk(q)
    c = S["chest"]
    a, b = (Q.rotate_inv(q[c], pts[body.point_index(n)] - j[c]) for n in (first, last))
    mid = 0.5 * (a + b)
    d = b - a
    n = np.array([0.0, -d[2], d[1]])  # in the sagittal (y, z) plane, perpendicular to d
    n /= np.linalg.norm(n)
    if n[1] > 0:  # towards the front of the chest (−Y)
        n = -n
    h = np.sqrt(max(radius ** 2 - 0.25 * float(d @ d), 0.0))
    centre = mid + h * n
    centre[0] = 0.0
    return centre, float(radius)


def _roll(body):
    """Forward roll: squat, hands down, tuck the head, roll over the rounded
    back (rolling without slipping on a sphere fitted to the back points),
    land on the feet in a squat and stand up."""
    tuck = dict(pitch=150, chest=35, head=80, hip_l=125, hip_r=125, knee_l=130, knee_r=130, ankle_l=-20,
                ankle_r=-20, sh_l=70, sh_r=70, sh_abd_l=10, sh_abd_r=10, elbow_l=100, elbow_r=100)
    keys = [
        (0.0, dict(sh_abd_l=0, sh_abd_r=0, elbow_l=5, elbow_r=5, knee_l=8, knee_r=8)),
        (0.5, dict()),  # (knees a little bent: the spline's dip before the squat stays a flexion)
        (1.0, dict(pitch=35, chest=10, hip_l=120, hip_r=120, knee_l=110, knee_r=110, sh_l=80, sh_r=80,
                   sh_abd_l=10, sh_abd_r=10, elbow_l=10, elbow_r=10, head=10)),
        (1.3, dict(pitch=55, chest=20, hip_l=145, hip_r=145, knee_l=125, knee_r=125, sh_l=95, sh_r=95,
                   elbow_l=15, elbow_r=15, head=25)),
        (1.6, dict(pitch=95, chest=30, hip_l=140, hip_r=140, knee_l=100, knee_r=100, sh_l=110, sh_r=110,
                   elbow_l=60, elbow_r=60, head=60)),
        (1.85, dict(tuck, pitch=135)),
        (2.2, dict(tuck, pitch=210)),
        (2.55, dict(tuck, pitch=290)),
        (2.8, dict(tuck, pitch=335, chest=25, head=20, sh_l=80, sh_r=80, elbow_l=40, elbow_r=40)),
        (3.1, dict(pitch=350, chest=15, head=5, hip_l=100, hip_r=100, knee_l=110, knee_r=110, ankle_l=-10,
                   ankle_r=-10, sh_l=60, sh_r=60, elbow_l=20, elbow_r=20)),
        (3.6, dict(pitch=360, chest=0, head=0, hip_l=5, hip_r=5, knee_l=5, knee_r=5, ankle_l=0, ankle_r=0,
                   sh_l=5, sh_r=5, sh_abd_l=3, sh_abd_r=3, elbow_l=8, elbow_r=8)),
        (4.1, dict()),
    ]
    motion = _timeline(keys)
    t_end = 4.1
    t_hands, t_back, t_feet = 1.3, 1.8, 2.8
    feet1 = {}
    for s_ in ("l", "r"):  # flat, then onto the toes as the hips go over the hands
        ref = [None]
        t_off = t_hands + 0.45
        feet1[s_] = Stance(f"foot_{s_}", [(0.0, f"heel_{s_}"), (1.2, f"toe_{s_}")], t_off,
                           foot_roll(ref, 0.0, 0.0, 0.01, 1.3 / t_off, 50.0))
        ref[0] = feet1[s_]
    feet2 = {s_: Stance(f"foot_{s_}", [(t_feet, f"heel_{s_}")], t_end, _flat_foot()) for s_ in ("l", "r")}
    hands = {s_: Stance(f"hand_{s_}", [(t_hands, f"palm_{s_}")], t_back + 0.3, _flattened(motion, f"hand_{s_}", t_hands))
             for s_ in ("l", "r")}
    for st in hands.values():
        st.pre_orient = 0.2
    for st in feet2.values():
        st.pre_orient = 0.2
    stances = [feet1["l"], feet1["r"], hands["l"], hands["r"], feet2["l"], feet2["r"]]
    centre, radius = _fit_back_sphere(body, tuck, "upper_back", "sacrum", 0.40)
    anchors = [_Anchor("point", 0.0, stance=feet1["l"], pivot=0)]
    a = _Anchor("point", t_hands, stance=hands["l"], pivot=0, touchdown="auto", search=(0.25, 0.1))
    a.pre_nominal = 0.2
    a.blend_until = t_hands + 0.15
    anchors.append(a)
    anchors.append(_Anchor("rocker", t_back, blend=0.12, seg=S["chest"], centre=centre, radius=radius,
                           touchdown=True, search=(0.25, 0.2)))
    a = _Anchor("point", t_feet, stance=feet2["l"], pivot=0, touchdown="auto", search=(0.25, 0.15))
    a.pre_nominal = 0.2
    a.blend = 0.2
    anchors.append(a)
    return motion, stances, anchors, t_end


BUILDERS = {"walk": _walk, "run": _run, "roll": _roll, "handstand": _handstand}
#: per-motion options of :func:`_apply_ik`: the run's landing leg, nearly
#: straight and descending at ~2 m/s, decelerates over 80 ms before
#: touchdown with its knee kept bent (soft reach from 30° to at least 8°)
IK_OPTIONS = {"run": dict(fade_on=0.08, bend_lo=8.0, bend_hi=30.0)}


def perform(name, body=None) -> Clip:
    """The synthetic performer's clip ``name`` (one of :data:`MOTIONS`).

    Deterministic: the same name always gives the same clip (the motions
    are authored; sensor noise is seeded later, in :func:`core.sim.simulate`).
    """
    if name not in BUILDERS:
        raise OrientInputError("performer", "motion", "one of " + ", ".join(MOTIONS), name)
    body = body or BodyModel.builtin()
    motion, stances, anchors, t_end = BUILDERS[name](body)
    t0 = anchors[0].t
    solver = _RootSolver(body, motion, stances, anchors).solve()
    for st in solver.stances:  # planted limbs that never anchor the pelvis
        for i, (tp, name_p) in enumerate(st.pivots):
            if st.W[i] is None and i > 0:
                st.W[i] = _next_pivot_W(body, st, i)
            if st.W[i] is None:
                W = solver.pelvis(np.array([tp]))[0] + solver.point_rel(name_p, [tp])[0]
                if i == 0:
                    W[2] = 0.0
                st.W[i] = W
    n = int(np.floor((t_end - t0) * RATE)) + 1
    t = t0 + np.arange(n) / RATE
    pelvis = solver.pelvis(t)
    q_auth = solver.motion.world(t)
    q, worst = _apply_ik(body, solver, t, pelvis, q_auth, **IK_OPTIONS.get(name, {}))
    stances = [
        {"limb": st.limb, "t_on": st.t_on - t0, "t_off": st.t_off - t0,
         "pivots": [[max(ts - t0, 0.0), p] for ts, p in st.pivots],
         "W": [None if w is None else np.asarray(w).tolist() for w in st.W]}
        for st in solver.stances if st.t_off > t0
    ]
    flights = [[a.t - t0, nxt.t - t0] for a, nxt in zip(solver.anchors, solver.anchors[1:]) if a.kind == "flight"]
    return Clip(times=t - t0, pelvis_pos=pelvis, seg_quat=q, body=body, name=name,
                source=f"orient performer: {name}", loop=False,
                meta={"performer": name, "rate": RATE, "gravity": G,
                      "ik_reach_shortfall_m": worst, "touchdown_shift_s": solver.touchdown_shift,
                      "touchdown_height_m": solver.touchdown_miss, "stances": stances, "flights": flights})

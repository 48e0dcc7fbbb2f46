"""C²-smooth truth trajectories from a clip, with analytic derivatives.

A mocap clip is a list of samples; the sensor simulation needs positions,
velocities, accelerations, orientations, angular velocities and angular
accelerations at arbitrary times (the devices' raw sample instants, which
differ from the optical frame instants and, with a clock error, from each
other).  :class:`Trajectory` fits

* the **pelvis position** with a quintic *smoothing* spline per world axis
  (FITPACK ``UnivariateSpline``, C⁴).  Raw 120 Hz optical positions
  differentiated twice are mostly noise (7–12 m/s² RMS per axis on the CMU
  walk, most of it above 20 Hz), so the spline may leave an RMS residual
  equal to the samples' estimated white-noise level (:func:`estimate_noise`,
  from third differences — the discrepancy principle), capped at
  ``pos_tol`` metres per axis (default 5 mm): FITPACK's smoothing condition
  ``Σ (x_i − s(t_i))² ≤ s`` with ``s = N σ²`` is exactly that bound.  Clean
  data (authored clips, analytic paths) have σ ≈ 0 and are interpolated
  (σ < 10 µm: a quintic not-a-knot interpolating spline);
  a polynomial path of degree ≤ 5 is reproduced exactly.
* each **segment orientation** with scipy's ``RotationSpline``: a C² cubic
  spline on the rotation-vector tangent space between consecutive samples
  (the rotation vector of ``q_i⁻¹ q(t)`` is a cubic in ``t`` on each
  interval, and the angular rate and acceleration are continuous across
  samples).  It interpolates the samples exactly, works on rotations (so the
  quaternion sign of the input is irrelevant) and gives the body-frame
  angular velocity and acceleration analytically.  A constant body rate is
  reproduced exactly.  Quaternions returned here are made sign-continuous
  along time (:func:`core.quat.make_continuous`).

Frames and units: world Z-up, metres, seconds, radians.  ``"body"``
quantities are expressed in the segment's own frame, ``"world"`` ones in the
world frame; ``ω_world = R ω_body`` and ``α_world = R α_body`` (because
``d/dt (R ω_b) = R (ω_b × ω_b) + R ω̇_b``).

Times outside ``[0, clip.duration]`` are clamped to the clip's ends (the
pose is held, derivatives are those at the end point).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import UnivariateSpline, make_interp_spline
from scipy.spatial.transform import RotationSpline

from .. import quat as Q
from ..body import N_SEGMENTS, PARENTS

#: Default RMS residual allowed to the pelvis smoothing spline, metres/axis.
DEFAULT_POS_TOL = 0.005
#: Below this estimated noise (m) the path is interpolated exactly (quintic,
#: not-a-knot) instead of smoothed.
INTERP_BELOW_M = 1e-5


def ancestors(seg: int) -> list:
    """Segment indices from the pelvis down to ``seg`` (inclusive)."""
    chain = []
    s = seg
    while s >= 0:
        chain.append(s)
        s = PARENTS[s]
    return chain[::-1]


class Trajectory:
    """Smooth pelvis path and segment orientations of a clip.

    Parameters
    ----------
    clip: :class:`core.clip.Clip` (at least 2 frames).
    pos_tol: RMS residual (m per axis) the pelvis smoothing spline may leave;
        0 interpolates.  See the module docstring.
    """

    def __init__(self, clip, pos_tol: float = DEFAULT_POS_TOL):
        t = np.asarray(clip.times, dtype=float)
        if len(t) < 2:
            raise ValueError("a trajectory needs at least 2 clip frames")
        self.body = clip.body
        self.t0 = float(t[0])
        self.t1 = float(t[-1])
        self.pos_tol = float(pos_tol)
        n = len(t)
        k = int(min(5, n - 1))
        #: estimated white-noise σ of the position samples per axis (m)
        self.pos_noise = estimate_noise(clip.pelvis_pos)
        sig = np.minimum(self.pos_noise, self.pos_tol)
        self._pos = [
            make_interp_spline(t, clip.pelvis_pos[:, i], k=k) if sig[i] < INTERP_BELOW_M
            else UnivariateSpline(t, clip.pelvis_pos[:, i], k=k, s=n * sig[i] ** 2)
            for i in range(3)
        ]
        self._vel = [sp.derivative(1) for sp in self._pos]
        self._acc = [sp.derivative(2) if k >= 2 else None for sp in self._pos]
        q = np.asarray(clip.seg_quat, dtype=float)
        self._rot = [RotationSpline(t, Q.to_scipy(q[:, s])) for s in range(N_SEGMENTS)]
        #: RMS residual of the position fit per axis (m), for provenance.
        self.pos_residual = np.sqrt(
            np.mean((self.position(t) - clip.pelvis_pos) ** 2, axis=0)
        )

    # ------------------------------------------------------------ helpers
    def _clamp(self, times):
        return np.clip(np.asarray(times, dtype=float), self.t0, self.t1)

    # ------------------------------------------------------------ pelvis
    def position(self, times, order: int = 0):
        """Pelvis origin position (order 0, m), velocity (1, m/s) or
        acceleration (2, m/s²) in the world, shape (M, 3)."""
        t = self._clamp(times).reshape(-1)
        if order == 0:
            sps = self._pos
        elif order == 1:
            sps = self._vel
        elif order == 2:
            if self._acc[0] is None:
                return np.zeros((len(t), 3))
            sps = self._acc
        else:
            raise ValueError("order must be 0, 1 or 2")
        return np.stack([sp(t) for sp in sps], axis=-1)

    # ------------------------------------------------------- orientations
    def orientation(self, seg: int, times):
        """World orientation of segment ``seg`` (M, 4), (w, x, y, z),
        sign-continuous along ``times``."""
        t = self._clamp(times).reshape(-1)
        return Q.make_continuous(Q.from_scipy(self._rot[seg](t)), axis=0)

    def angular_velocity(self, seg: int, times, frame: str = "body"):
        """Angular velocity of ``seg`` (M, 3), rad/s, in its own frame
        (``"body"``) or the world (``"world"``)."""
        t = self._clamp(times).reshape(-1)
        w = self._rot[seg](t, 1)
        if frame == "world":
            w = self._rot[seg](t).apply(w)
        return w

    def angular_acceleration(self, seg: int, times, frame: str = "body"):
        """Angular acceleration of ``seg`` (M, 3), rad/s², body or world
        frame (``α_world = R α_body``)."""
        t = self._clamp(times).reshape(-1)
        a = self._rot[seg](t, 2)
        if frame == "world":
            a = self._rot[seg](t).apply(a)
        return a

    def segment_state(self, seg: int, times):
        """Orientation, world angular velocity and world angular
        acceleration of one segment in a single spline evaluation:
        ``(q (M,4), R (M,3,3), ω_w (M,3), α_w (M,3))``."""
        t = self._clamp(times).reshape(-1)
        sp = self._rot[seg]
        rot = sp(t)
        R = rot.as_matrix()
        w_w = np.einsum("mij,mj->mi", R, sp(t, 1))
        a_w = np.einsum("mij,mj->mi", R, sp(t, 2))
        q = Q.make_continuous(Q.from_scipy(rot), axis=0)
        return q, R, w_w, a_w

    # ------------------------------------------------- point kinematics
    def point_kinematics(self, seg: int, local, times, cache=None):
        """World position, velocity and acceleration of a point fixed at
        ``local`` (3,) metres in segment ``seg``'s frame, at ``times``.

        Rigid-body recursion down the kinematic chain (pelvis → … → seg):
        for a vector ``r = R_p o`` fixed in the parent,
        ``v += ω_p × r`` and ``a += α_p × r + ω_p × (ω_p × r)``.

        Returns ``(pos, vel, acc, state)`` with arrays (M, 3) and ``state``
        the segment's ``(q, R, ω_w, α_w)`` (see :meth:`segment_state`).
        ``cache`` (a dict) reuses segment states across calls with the same
        ``times`` object.
        """
        t = self._clamp(times).reshape(-1)
        if cache is None:
            cache = {}

        def state(s):
            if s not in cache:
                cache[s] = self.segment_state(s, t)
            return cache[s]

        pos = self.position(t, 0)
        vel = self.position(t, 1)
        acc = self.position(t, 2)
        chain = ancestors(seg)
        for parent, child in zip(chain[:-1], chain[1:]):
            _, R, w, a = state(parent)
            r = R @ self.body.offsets[child]
            pos, vel, acc = _add_lever(pos, vel, acc, r, w, a)
        st = state(seg)
        local = np.asarray(local, dtype=float).reshape(3)
        if np.any(local != 0):
            _, R, w, a = st
            r = R @ local
            pos, vel, acc = _add_lever(pos, vel, acc, r, w, a)
        return pos, vel, acc, st

    def points_world(self, times):
        """Every body-model contact point in the world with its velocity:
        ``(pos (M, P, 3) m, vel (M, P, 3) m/s)``, analytic."""
        t = self._clamp(times).reshape(-1)
        body = self.body
        P = body.n_points
        pos = np.empty((len(t), P, 3))
        vel = np.empty((len(t), P, 3))
        cache = {}
        # segment origins first (positions + velocities), then the points
        jp = {}
        jv = {}
        jp[0] = self.position(t, 0)
        jv[0] = self.position(t, 1)
        for s in range(N_SEGMENTS):
            if s not in cache:
                cache[s] = self.segment_state(s, t)
        for s in range(1, N_SEGMENTS):
            p = PARENTS[s]
            _, R, w, _ = cache[p]
            r = R @ body.offsets[s]
            jp[s] = jp[p] + r
            jv[s] = jv[p] + np.cross(w, r)
        for s in np.unique(body.point_segment):
            idx = np.flatnonzero(body.point_segment == s)
            _, R, w, _ = cache[s]
            r = np.einsum("mij,kj->mki", R, body.point_local[idx])
            pos[:, idx] = jp[s][:, None] + r
            vel[:, idx] = jv[s][:, None] + np.cross(w[:, None], r)
        return pos, vel


def estimate_noise(x):
    """Robust white-noise σ (per column) of samples ``x`` (N, ...): the
    median absolute third difference, ``σ = MAD(Δ³x) / 0.6745 / √20``
    (``Δ³`` of white noise has variance 20 σ²; a smooth signal's third
    difference at mocap rates is far smaller).  Zero for < 8 samples."""
    x = np.asarray(x, dtype=float)
    if len(x) < 8:
        return np.zeros(x.shape[1:])
    d3 = np.diff(x, n=3, axis=0)
    return np.median(np.abs(d3), axis=0) / 0.6745 / np.sqrt(20.0)


def _add_lever(pos, vel, acc, r, w, a):
    """Move a point by a rigid lever ``r`` (M, 3) on a body with world
    angular velocity ``w`` and acceleration ``a``."""
    wxr = np.cross(w, r)
    return pos + r, vel + wxr, acc + np.cross(a, r) + np.cross(w, wxr)

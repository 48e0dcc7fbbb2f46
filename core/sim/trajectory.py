"""C²-smooth truth trajectories from a clip, with analytic derivatives.

A mocap clip is a list of samples; the sensor simulation needs positions,
velocities, accelerations, orientations, angular velocities and angular
accelerations at arbitrary times (the devices' raw sample instants, which
differ from the optical frame instants and, with a clock error, from each
other).  :class:`Trajectory` fits

Noise first.  Raw 120 Hz optical data differentiated twice are mostly noise
(7–12 m/s² RMS per axis on the CMU walk, most of it above 20 Hz; the
orientations' jitter, differentiated twice and multiplied by a limb's lever
arm, gives tens of g at a foot sensor).  So, when the samples are noisy,
both the pelvis positions and the (sign-continuous) quaternion components
are first low-passed with a zero-phase 4th-order Butterworth filter
(``filtfilt``: |H|² = 1 / (1 + (f/f_c)⁸), f_c = ``cutoff``, default 10 Hz:
whole-body human motion has its content below that — Winter recommends
~6 Hz for gait kinematics — and the gain at 5 Hz is still 0.996).  The
filtered quaternions are renormalised.  On the CMU walk this leaves a
pelvis residual of 0.2–0.4 mm RMS (< 2 mm peak): "a smoothing spline whose
residual stays within a few millimetres" (:attr:`Trajectory.pos_residual`).
The smoothed trajectory *is* the truth of a simulated take (its
``Truth`` pelvis path and segment orientations come from these splines), so
sensors and truth agree exactly; the clip's own samples differ from it by
the residuals recorded in the take header (CMU 16_15 AMC: orientations 0.26°
RMS except the left arm, whose source jumps ~90° at frame 1 (2.5°); DeepMimic
run, authored at 30 Hz and resampled: 1.1° RMS;
DeepMimic roll: 25 mm where its pelvis stops from 5.6 m/s within two
frames).
Samples are judged *clean* — and left untouched, so analytic and authored
motion is reproduced exactly — when their white-noise level estimated from
third differences (:func:`estimate_noise`) is below 10 µm (positions) or
1e-5 (quaternion components, ≈ 0.001°); filtering is also skipped when
``cutoff`` is None, is above 0.45 × the clip rate, or the clip has < 16
frames or non-uniform times.

Then

* the **pelvis position**: a quintic interpolating spline per world axis
  (``make_interp_spline``, not-a-knot; C⁴, so acceleration and jerk are
  continuous).  A polynomial path of degree ≤ 5 is reproduced exactly.
  (:func:`core.mocap.deepmimic.resample` interpolates sparse keyframes
  with a cubic instead — see there why the two differ.)
* each **segment orientation**: scipy's ``RotationSpline``, a C² cubic
  spline on the rotation-vector tangent space between consecutive samples
  (the rotation vector of ``q_i⁻¹ q(t)`` is a cubic in ``t`` on each
  interval, and the angular rate and acceleration are continuous across
  samples).  It works on rotations (so the quaternion sign of the input is
  irrelevant) and gives the body-frame angular velocity and acceleration
  analytically.  A constant body rate is reproduced exactly.  Quaternions
  returned here are made sign-continuous along time
  (:func:`core.quat.make_continuous`).

Frames and units: world Z-up, metres, seconds, radians.  ``"body"``
quantities are expressed in the segment's own frame, ``"world"`` ones in the
world frame; ``ω_world = R ω_body`` and ``α_world = R α_body`` (because
``d/dt (R ω_b) = R (ω_b × ω_b) + R ω̇_b``).

Times outside ``[0, clip.duration]`` are clamped to the clip's ends (the
pose is held, derivatives are those at the end point).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.signal import butter, filtfilt
from scipy.spatial.transform import RotationSpline

from .. import quat as Q
from ..body import N_SEGMENTS, PARENTS

#: Default low-pass cut-off for noisy clips, Hz.
DEFAULT_CUTOFF_HZ = 10.0
#: Below these estimated noise levels the samples are used as they are:
#: positions (m) and quaternion components.
CLEAN_POS_M = 1e-5
CLEAN_QUAT = 1e-5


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
    cutoff: low-pass cut-off (Hz) applied to noisy samples, or None.  See
        the module docstring.
    """

    def __init__(self, clip, cutoff: float | None = DEFAULT_CUTOFF_HZ):
        t = np.asarray(clip.times, dtype=float)
        if len(t) < 2:
            raise ValueError("a trajectory needs at least 2 clip frames")
        self.body = clip.body
        self.t0 = float(t[0])
        self.t1 = float(t[-1])
        self.cutoff = cutoff
        n = len(t)
        k = int(min(5, n - 1))
        fs = (n - 1) / (t[-1] - t[0])
        dt = np.diff(t)
        uniform = np.ptp(dt) <= 1e-6 * dt.mean()
        can_filter = cutoff is not None and uniform and n >= 16 and cutoff < 0.45 * fs
        pos = np.asarray(clip.pelvis_pos, dtype=float)
        #: estimated white-noise σ of the samples: positions (3,) m and
        #: quaternion components (15,) (max over components)
        self.pos_noise = estimate_noise(pos)
        q = Q.make_continuous(np.asarray(clip.seg_quat, dtype=float), axis=0)
        self.quat_noise = estimate_noise(q).max(axis=-1)
        #: which inputs were low-passed
        self.filtered = {"pos": False, "quat": []}
        if can_filter and self.pos_noise.max() >= CLEAN_POS_M:
            pos = lowpass(pos, fs, cutoff)
            self.filtered["pos"] = True
        if can_filter:
            noisy = np.flatnonzero(self.quat_noise >= CLEAN_QUAT)
            if len(noisy):
                q = q.copy()
                q[:, noisy] = Q.normalize(lowpass(q[:, noisy], fs, cutoff))
                self.filtered["quat"] = noisy.tolist()
        self._pos = [make_interp_spline(t, pos[:, i], k=k) for i in range(3)]
        self._vel = [sp.derivative(1) for sp in self._pos]
        self._acc = [sp.derivative(2) if k >= 2 else None for sp in self._pos]
        self._rot = [RotationSpline(t, Q.to_scipy(q[:, s])) for s in range(N_SEGMENTS)]
        #: RMS residual of the position fit against the clip per axis (m)
        #: and the largest one, for provenance.
        r = self.position(t) - clip.pelvis_pos
        self.pos_residual = np.sqrt(np.mean(r**2, axis=0))
        self.pos_residual_max = float(np.abs(r).max())
        #: RMS / max angle (rad) between the smoothed and the clip's orientations.
        ang = Q.angle_between(q, clip.seg_quat)
        self.quat_residual = float(np.sqrt(np.mean(ang**2)))
        self.quat_residual_max = float(ang.max())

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

        if "pelvis" not in cache:
            cache["pelvis"] = (self.position(t, 0), self.position(t, 1), self.position(t, 2))
        pos, vel, acc = cache["pelvis"]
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


def lowpass(x, fs, cutoff):
    """Zero-phase 4th-order Butterworth low-pass of ``x`` (N, ...) along
    axis 0 (``filtfilt`` with odd extension over ~3 cut-off periods)."""
    b, a = butter(4, cutoff / (fs / 2.0))
    n = x.shape[0]
    padlen = int(min(n - 1, max(15, round(3 * fs / cutoff))))
    return filtfilt(b, a, x, axis=0, padtype="odd", padlen=padlen)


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

"""CTKF: the contact tracking Kalman filter of Young 2010, Section 4.3.

State (Eq. 2) ``x = [v_x, v_y, v_z, a_x, a_y, a_z]`` — the pelvis velocity
(m/s) and acceleration (m/s²) in the world frame.  Transition (Eq. 3)::

    x_k = A x_{k−1} + w_k,   A = [[I, ΔT], [0, C]],
    ΔT = diag(dt), C = diag(e^(−dt/τ))

(the acceleration is a coloured-noise, first-order Gauss–Markov signal).
Measurement (Eq. 4) ``z = x + v``: the acceleration is observed directly
from the pelvis IMU every frame; the velocity from the anchor.

Anchor and flight (Sections 4.3.1–4.3.2): every point j gives the velocity
the pelvis would have if j were stationary, ``v_j = −(p_j(k) − p_j(k−1))/dt``.
Against the a-priori velocity ``v̂⁻`` and covariance Σ, Eq. 5 gives the
Mahalanobis distance ``d_j``, Eq. 6 ``P(H0j) = 2 Φ(−|d_j|)`` and Eq. 7 the
anchor ``j* = argmax_j P(H0j)``.  If ``P(H0j*)`` is under the rejection
threshold the velocity update is skipped (the filter integrates the
acceleration alone — flight), otherwise ``v_j*`` is the velocity measurement.
Position is the integral of the filtered velocity, ``x_k = x_{k−1} + v̂_k dt``.

Parameters (defaults tuned on the ``../shared/data`` clips only; see
``docs/trackers.md``):

``tau`` (s, 0.1)
    acceleration correlation time of ``C``.
``sigma_acc`` (m/s², 5.0)
    standard deviation of the Gauss–Markov acceleration; its driving noise
    is ``q_a = sigma_acc² (1 − e^(−2 dt/τ))`` per frame.
``sigma_vel_proc`` (m/s/√s, 0.0)
    extra white process noise on the velocity (0 in the paper's model).
``r_vel`` (m/s, 0.1)
    standard deviation of the anchor velocity measurement.
``r_acc`` (m/s², 0.2)
    standard deviation of the accelerometer measurement.
``reject`` (probability, 0.05)
    rejection threshold on ``P(H0j*)``.
``sigma`` ("pvv" or "pvv+r", "pvv+r")
    Σ in Eq. 5: the a-priori velocity covariance ``P⁻_vv`` (the paper's
    "covariance estimated by the Kalman filter prediction") or the
    innovation covariance ``P⁻_vv + R_v``.
``sigma_vel0`` (m/s, 0.05)
    initial velocity standard deviation (the filter starts at ``start_vel``,
    the true initial velocity in the evaluation, hence small).

Covariance updates use the Joseph form, so P stays symmetric positive
definite.

Implementation note: A, Q, R, H and the initial P all act on the three world
axes identically and independently, so P is always ``P₂ ⊗ I₃`` — one 2×2
covariance ``[[p_vv, p_va], [p_va, p_aa]]`` shared by the axes — and Σ in
Eq. 5 is ``(p_vv [+ r_vel²]) I``.  The filter carries that 2×2 matrix in
plain floats (the 6×6 form is :attr:`CTKFTracker._P`); this is the same
filter as the 6×6 equations, to rounding (≈1e-16 relative), and several times
cheaper per frame.
"""

from __future__ import annotations

import math

import numpy as np

from .base import StepResult, Tracker, TrackResult, _check_arrays

_SQRT1_2 = 1.0 / math.sqrt(2.0)


def _erfc():
    """scipy's ``erfc`` ufunc, imported on first use (scipy costs ~0.1 s to
    import, paid by every conversion worker that never runs the CTKF)."""
    from scipy.special import erfc

    return erfc


def p_h0(d):
    """Eq. 6: ``P(H0) = 2 Φ(−|d|) = erfc(|d| / √2)`` (vectorised)."""
    return _erfc()(np.abs(d) * _SQRT1_2)


class CTKFTracker(Tracker):
    name = "ctkf"

    def __init__(self, body, rate, tau=0.1, sigma_acc=5.0, sigma_vel_proc=0.0, r_vel=0.1, r_acc=0.2,
                 reject=0.05, sigma="pvv+r", sigma_vel0=0.05, **kw):
        if sigma not in ("pvv", "pvv+r"):
            raise ValueError("sigma must be 'pvv' or 'pvv+r'")
        self.tau = float(tau)
        self.sigma_acc = float(sigma_acc)
        self.sigma_vel_proc = float(sigma_vel_proc)
        self.r_vel = float(r_vel)
        self.r_acc = float(r_acc)
        self.reject = float(reject)
        self.sigma = sigma
        self.sigma_vel0 = float(sigma_vel0)
        super().__init__(body, rate, **kw)

    # ----------------------------------------------------------- model
    def _matrices(self, dt):
        """Per-axis model for a frame of ``dt`` s: ``c = e^(−dt/τ)``, the
        velocity and acceleration process noises ``q_v`` (m²/s²) and
        ``q_a`` (m²/s⁴) of Eq. 3."""
        c = math.exp(-dt / self.tau)
        return c, self.sigma_vel_proc ** 2 * dt, self.sigma_acc ** 2 * (1.0 - c * c)

    def _reset(self):
        self._erfc = _erfc()
        self._v = [float(x) for x in self.start_vel]     # m/s, per axis
        self._a = [0.0, 0.0, 0.0]                         # m/s²
        # the shared 2×2 covariance (P = P₂ ⊗ I₃)
        self._pvv, self._pva, self._paa = self.sigma_vel0 ** 2, 0.0, self.sigma_acc ** 2
        self._pos = [float(x) for x in self.start_pos]
        self._prev = None
        self._gap = 0.0
        self._cache_dt = None
        self._rv2, self._ra2 = self.r_vel ** 2, self.r_acc ** 2

    @property
    def _P(self):
        """The full 6×6 covariance of ``[v, a]`` (``P₂ ⊗ I₃``)."""
        return np.kron(np.array([[self._pvv, self._pva], [self._pva, self._paa]]), np.eye(3))

    @property
    def _v_x(self):
        """The state ``[v_x, v_y, v_z, a_x, a_y, a_z]`` (m/s, m/s²)."""
        return np.array(self._v + self._a)

    def _joseph(self, m00, m01, m10, m11, g00, g01, g11):
        """``P ← M P Mᵀ + G`` for the 2×2 covariance (M = I − KH, G = K R Kᵀ),
        symmetrised."""
        pvv, pva, paa = self._pvv, self._pva, self._paa
        # MP
        a00 = m00 * pvv + m01 * pva
        a01 = m00 * pva + m01 * paa
        a10 = m10 * pvv + m11 * pva
        a11 = m10 * pva + m11 * paa
        self._pvv = a00 * m00 + a01 * m01 + g00
        self._pva = 0.5 * ((a00 * m10 + a01 * m11) + (a10 * m00 + a11 * m01)) + g01
        self._paa = a10 * m10 + a11 * m11 + g11

    def _update_acc(self, am):
        """Eq. 4, the accelerometer alone: ``z = a + noise(r_acc)`` per axis."""
        S = self._paa + self._ra2
        kv, ka = self._pva / S, self._paa / S
        v, a = self._v, self._a
        for i in range(3):
            e = am[i] - a[i]
            v[i] += kv * e
            a[i] += ka * e
        r = self._ra2
        self._joseph(1.0, -kv, 0.0, 1.0 - ka, r * kv * kv, r * kv * ka, r * ka * ka)

    def _update_full(self, vm, am):
        """Eq. 4 with the anchor velocity: ``z = [v_j*, a] + noise`` per axis."""
        pvv, pva, paa = self._pvv, self._pva, self._paa
        rv, ra = self._rv2, self._ra2
        s00, s01, s11 = pvv + rv, pva, paa + ra
        det = s00 * s11 - s01 * s01
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det
        # K = P S⁻¹
        k00 = pvv * i00 + pva * i01
        k01 = pvv * i01 + pva * i11
        k10 = pva * i00 + paa * i01
        k11 = pva * i01 + paa * i11
        v, a = self._v, self._a
        for i in range(3):
            ev, ea = vm[i] - v[i], am[i] - a[i]
            v[i] += k00 * ev + k01 * ea
            a[i] += k10 * ev + k11 * ea
        self._joseph(1.0 - k00, -k01, -k10, 1.0 - k11,
                     rv * k00 * k00 + ra * k01 * k01, rv * k00 * k10 + ra * k01 * k11,
                     rv * k10 * k10 + ra * k11 * k11)

    def _advance(self, vj, am, dt, valid, probs):
        """One frame from the candidate velocities ``vj`` (P, 3) m/s (None on
        the first frame) and the pelvis acceleration ``am`` (3 floats,
        m/s²); writes Eq. 6's probabilities into ``probs`` (P,) and returns
        the anchor (``-1``: none).  Shared by :meth:`step` and :meth:`run`."""
        if vj is None:
            # first frame: acceleration measurement only
            self._update_acc(am)
            return -1
        if self._cache_dt != dt:
            self._c, self._qv, self._qa = self._matrices(dt)
            self._cache_dt = dt
        c = self._c
        v, a = self._v, self._a
        for i in range(3):
            v[i] += dt * a[i]
            a[i] *= c
        pvv, pva, paa = self._pvv, self._pva, self._paa
        tv = pva + dt * paa
        self._pvv = (pvv + dt * pva) + dt * tv + self._qv
        self._pva = c * tv
        self._paa = c * (c * paa) + self._qa
        sig = self._pvv + (self._rv2 if self.sigma == "pvv+r" else 0.0)
        dv = vj - v
        d2 = np.einsum("pi,pi->p", dv, dv)                     # Eq. 5, Σ = sig I
        d2 *= 1.0 / sig
        np.sqrt(d2, out=d2)
        d2 *= _SQRT1_2
        self._erfc(d2, out=probs)                              # Eq. 6 (d ≥ 0)
        j = int(np.argmax(probs))                              # Eq. 7
        if valid and probs[j] >= self.reject:
            self._update_full(vj[j].tolist(), am)
            anchor = j
        else:
            self._update_acc(am)
            anchor = -1
        pos = self._pos
        for i in range(3):
            pos[i] += v[i] * dt
        return anchor

    def _step(self, posture, acc_world, dt, valid):
        am = np.asarray(acc_world, dtype=float).reshape(3).tolist()
        probs = None
        if self._prev is None:
            self._advance(None, am, dt, valid, None)
            anchor = -1
        else:
            gap = self._gap + dt                                   # s since the last valid posture
            vj = -(posture - self._prev) / gap                     # (P, 3)
            probs = np.empty(posture.shape[0])
            anchor = self._advance(vj, am, dt, valid, probs)
        if valid or self._prev is None:
            self._prev = posture.copy()
            self._gap = 0.0
        else:
            self._gap += dt
        return StepResult(np.array(self._pos), probs, anchor)

    def run(self, posture, acc_world, dt=None, truth_vel=None, valid=None) -> TrackResult:
        """The recursion of :meth:`step` over the take (with diagnostics),
        candidate velocities precomputed for all frames."""
        p, acc = _check_arrays(posture, acc_world, self.n_points, valid, self.dt)
        n, npts = p.shape[:2]
        dt = self.dt if dt is None else float(dt)
        valid_l = (np.ones(n, bool) if valid is None else np.asarray(valid, bool).reshape(n)).tolist()
        self.reset()
        pos = np.zeros((n, 3))
        vel = np.zeros((n, 3))
        probs = np.zeros((n, npts))
        anchor = np.full(n, -1, np.int64)
        pvv = np.zeros(n)
        if n == 0:
            return TrackResult(pos, probs, anchor, {"vel": vel, "rejected": np.zeros(0, bool), "P_vv": pvv})
        # the last valid posture before each frame and the time since it
        # (the same running sum as step's gap)
        prev = np.zeros(n, np.int64)
        gap = np.full(n, dt)
        last, g = 0, 0.0
        for k in range(1, n):
            prev[k] = last
            gap[k] = g + dt
            if valid_l[k]:
                last, g = k, 0.0
            else:
                g += dt
        vj = -(p - p[prev]) / gap[:, None, None]
        acc_l = acc.tolist()
        pos_l, vel_l, anc_l, pvv_l = [None] * n, [None] * n, [-1] * n, [0.0] * n
        adv = self._advance
        for k in range(n):
            anc_l[k] = adv(vj[k] if k else None, acc_l[k], dt, valid_l[k], probs[k])
            pos_l[k] = tuple(self._pos)
            vel_l[k] = tuple(self._v)
            pvv_l[k] = self._pvv
        pos[:] = pos_l
        vel[:] = vel_l
        anchor[:] = anc_l
        pvv[:] = pvv_l
        self._prev = p[last].copy()
        self._gap = g
        self.k = n
        rejected = anchor < 0
        rejected[0] = False
        return TrackResult(pos, probs, anchor, {"vel": vel, "rejected": rejected, "P_vv": pvv})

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
"""

from __future__ import annotations

import math

import numpy as np

from .base import StepResult, Tracker, TrackResult, _check_arrays

_SQRT1_2 = 1.0 / math.sqrt(2.0)


def p_h0(d):
    """Eq. 6: ``P(H0) = 2 Φ(−|d|) = erfc(|d| / √2)`` (vectorised)."""
    from scipy.special import erfc

    return erfc(np.abs(d) * _SQRT1_2)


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
        c = math.exp(-dt / self.tau)
        A = np.eye(6)
        A[0:3, 3:6] = np.eye(3) * dt
        A[3:6, 3:6] = np.eye(3) * c
        Q = np.zeros((6, 6))
        Q[0:3, 0:3] = np.eye(3) * (self.sigma_vel_proc ** 2 * dt)
        Q[3:6, 3:6] = np.eye(3) * (self.sigma_acc ** 2 * (1.0 - c * c))
        return A, Q

    def _reset(self):
        self._v_x = np.concatenate([self.start_vel, np.zeros(3)])
        self._P = np.diag([self.sigma_vel0 ** 2] * 3 + [self.sigma_acc ** 2] * 3)
        self._pos = self.start_pos.copy()
        self._prev = None
        self._gap = 0.0
        self._cache_dt = None
        R = np.diag([self.r_vel ** 2] * 3 + [self.r_acc ** 2] * 3)
        self._R_full = R
        self._R_acc = R[3:, 3:].copy()

    def _update(self, z, H, R):
        """Kalman update, Joseph form."""
        P = self._P
        S = H @ P @ H.T + R
        K = np.linalg.solve(S, H @ P).T
        self._v_x = self._v_x + K @ (z - H @ self._v_x)
        IKH = np.eye(6) - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
        self._P = 0.5 * (P + P.T)

    _H_FULL = np.eye(6)
    _H_ACC = np.eye(6)[3:]

    def _step(self, posture, acc_world, dt, valid):
        if self._cache_dt != dt:
            self._A, self._Q = self._matrices(dt)
            self._cache_dt = dt
        probs = None
        anchor = -1
        a = np.asarray(acc_world, dtype=float).reshape(3)
        if self._prev is None:
            # first frame: acceleration measurement only
            self._update(a, self._H_ACC, self._R_acc)
        else:
            self._v_x = self._A @ self._v_x
            P = self._A @ self._P @ self._A.T + self._Q
            self._P = 0.5 * (P + P.T)
            gap = self._gap + dt                                   # s since the last valid posture
            vj = -(posture - self._prev) / gap                     # (P, 3)
            Sig = self._P[:3, :3] + (self._R_full[:3, :3] if self.sigma == "pvv+r" else 0.0)
            dv = vj - self._v_x[:3]
            d2 = np.einsum("pi,pi->p", dv, np.linalg.solve(Sig, dv.T).T)   # Eq. 5
            probs = p_h0(np.sqrt(np.maximum(d2, 0.0)))                   # Eq. 6
            j = int(np.argmax(probs))                                    # Eq. 7
            if valid and probs[j] >= self.reject:
                self._update(np.concatenate([vj[j], a]), self._H_FULL, self._R_full)
                anchor = j
            else:
                self._update(a, self._H_ACC, self._R_acc)
            self._pos = self._pos + self._v_x[:3] * dt
        if valid or self._prev is None:
            self._prev = posture.copy()
            self._gap = 0.0
        else:
            self._gap += dt
        return StepResult(self._pos.copy(), probs, anchor)

    def run(self, posture, acc_world, dt=None, truth_vel=None, valid=None) -> TrackResult:
        """The recursion of :meth:`step` over the take (with diagnostics)."""
        p, acc = _check_arrays(posture, acc_world, self.n_points)
        n, npts = p.shape[:2]
        valid = np.ones(n, bool) if valid is None else np.asarray(valid, bool).reshape(n)
        self.reset()
        pos = np.zeros((n, 3))
        vel = np.zeros((n, 3))
        probs = np.zeros((n, npts))
        anchor = np.full(n, -1, np.int64)
        pvv = np.zeros(n)
        for k in range(n):
            r = self.step(p[k], acc[k], dt, valid[k])
            pos[k] = r.pos
            vel[k] = self._v_x[:3]
            if r.contact_prob is not None:
                probs[k] = r.contact_prob
            anchor[k] = r.anchor
            pvv[k] = self._P[0, 0]
        rejected = anchor < 0
        rejected[0] = False
        return TrackResult(pos, probs, anchor, {"vel": vel, "rejected": rejected, "P_vv": pvv})

"""``contact``: Orient's default position tracker (beyond Young 2010).

The paper's CTKF (Section 4.3) measures the pelvis velocity from the most
probably stationary point and integrates it.  Under real sensor noise that
is not enough: gravity leaks into the pelvis acceleration through orientation
errors (1° of tilt is 0.17 m/s²), the a-priori velocity drifts out of the
gate and the filter silently becomes double integration; a velocity-only
measurement lets a planted foot slide and the height wander.  This tracker
keeps the paper's idea — "which point is stationary?" decided against the
a-priori velocity, flight when none is — and adds bias states, a position
lock, a vertical from the floor, soft hypotheses between contacts, learned
floor levels, a lock-out recovery and an RTS smoother.

State, per world axis ``a`` (world Z-up, metres, seconds; the axes are
independent given the measurements): ``s_a = [x, v, b, A]`` — pelvis
position (m), velocity (m/s), accelerometer bias / gravity leak (m/s²),
anchor position (m); covariance ``P`` (3, 4, 4).  Each frame (:meth:`_frame`):

1. **Predict** with the measured acceleration ``ā = (a_{k−1} + a_k)/2`` as
   the input::

       x ← x + v dt + (ā − b) dt²/2,   v ← v + (ā − b) dt,   b ← b,   A ← A

   ``P ← F P Fᵀ + Q`` (white acceleration ``sigma_acc``, bias random walk
   ``sigma_bias``, anchor random walk ``sigma_slip``; after ``t_lockout`` s
   without a contact measurement the velocity noise ``sigma_reacq`` is
   added, so a filter that lost its gate re-acquires the candidates).
2. **Hypotheses** "point j is stationary" (Young 2010 Eq. 5 made soft): the
   candidate velocity ``v_j = −Δp_j/dt`` against the a-priori velocity,
   ``d_j² = Σ_a ν_a²/S_a`` with ``S = P_vv + r_vel²``, likelihood
   ``L_j = π_j exp(−d_j²/2) W_j f`` against "none is" ``L_0 = exp(−gate²/2)``;
   ``π_j = exp(−e_j/height_scale)`` the posture prior (``e_j`` the point's
   height above the body's lowest point: the lowest point idea, soft),
   ``W_j = exp(−½(Δh_j/floor_sigma)²) + floor_eps`` a world prior on its
   height above the nearest floor level, ``f`` the free-fall cue
   ``1/(1 + e^(−(|a−g| − f_free)/f_width))`` (no ground reaction, nothing
   planted).  Contact probability ``L_j/(L_j + L_0)``.
3. **Lock**: a point whose probability reaches ``p_lock`` becomes the
   anchor, ``A := x + p_j``; it is released under ``p_release``.  Inside a
   contact Listing 1's rule runs: a plausible point ``lp_switch`` lower takes
   over (a rolling foot, heel → ball → toe).  **Peel-off undo**: the locked
   point's candidate velocity is tested against the state ``n_rollback``
   frames back propagated with the acceleration alone; at the release, the
   frames that failed the test (``slip_v``: a toe peeling off and dragging the
   pelvis) are replaced by that propagation.
4. **Update**: under a lock, ``p_j = A − x`` on x and y (noise ``r_pos``)
   and the body's lowest point on the nearest floor level,
   ``x_z = L − min_j p_jz`` (Listing 1's ``aPos.height = floor`` as a
   measurement, noise ``r_lowz``, gated by ``max(floor_tol, floor_gate·σ_z)``).
   The bias is observed through the lock (the zero-velocity update of Young
   2010 Section 4.1 for whichever point is planted).
5. **Association** with no lock: probabilistic data association
   (Bar-Shalom's PDA filter) of the candidate velocities with weights
   ``β_j = L_j / (L_0 + Σ L)``; the lowest point on the floor when the
   contact mass is over ½.  Floor levels: the first is the initial lowest
   point, a new one is learned where the lowest point has looked stationary
   for ``t_newfloor`` s away from every known level.

``run(..., smooth=True)`` adds a Rauch–Tung–Striebel pass over the stored
forward filter.  Streaming :meth:`step` and batch :meth:`run` are the same
recursion.  The parameters, their units and defaults are the fields of
:class:`ContactParams` (rendered into ``docs/contact-tracker.md`` by
``tools/render_tracker_params.py``).  The offline opt-ins (``two_pass``,
``fixed_label``) are functions of a tracker in :mod:`.offline` and
:mod:`.fixed_label`; :meth:`run` dispatches to them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields

import numpy as np

from .base import StepResult, Tracker, TrackResult, _check_arrays

_G = 9.80665  # m/s², standard gravity (the input has it removed)

# state indices
X, V, B, A = 0, 1, 2, 3


def _param(default, unit, doc, group="filter"):
    return field(default=default, metadata={"unit": unit, "doc": doc, "group": group})


@dataclass
class ContactParams:
    """Parameters of the ``contact`` tracker: units and defaults (tuned on
    ``../shared/data`` clips only, see ``docs/experiments/``).  ``None``
    switches an optional mechanism off where the doc says so."""

    sigma_acc: float = _param(0.5, "m/s²", "white noise of the acceleration input (sensor noise + unmodelled leak)")
    sigma_bias: float = _param(0.05, "m/s²/√s", "random walk of the bias (how fast the gravity leak wanders)")
    sigma_bias0: float = _param(0.15, "m/s²", "initial bias standard deviation (≈ 0.9° of tilt)")
    sigma_vel0: float = _param(1.0, "m/s", "initial velocity standard deviation (about `start_vel`; "
                               "`track_take` uses 0.1 when the take has a true start velocity)")
    r_vel: float = _param(0.25, "m/s", "noise of a candidate velocity v_j (posture jitter / dt, a rolling foot)")
    r_pos: float = _param(0.02, "m", "noise of the locked point's posture position p_j")
    sigma_slip: float = _param(0.01, "m/√s", "random walk of a locked anchor (a little compliance)")
    gate: float = _param(3.0, "Mahalanobis", "\"none stationary\" weight exp(−gate²/2): a point at this "
                         "distance with π = 1 is as likely stationary as not")
    height_scale: float = _param(0.04, "m", "scale of the posture prior π_j = exp(−e_j / height_scale)")
    p_lock: float = _param(0.8, "probability", "lock a point when its contact probability reaches this")
    p_release: float = _param(0.3, "probability", "release the lock when its probability falls under this")
    lp_switch: float | None = _param(0.005, "m", "Listing-1 switch inside a contact: a plausible point this "
                                     "much lower than the anchor takes over (None: off)")
    r_lowz: float = _param(0.02, "m", "noise of the vertical measurement x_z = L − min_j p_jz")
    floor_tol: float = _param(0.08, "m", "floor association distance (at least); new levels are further")
    floor_gate: float = _param(5.0, "σ", "floor association gate max(floor_tol, floor_gate·σ_z)")
    floor_sigma: float = _param(0.12, "m", "world-height prior exp(−½(Δh/floor_sigma)²) + floor_eps")
    floor_eps: float = _param(0.01, "–", "floor of the world-height prior")
    t_newfloor: float = _param(0.25, "s", "stillness of the lowest point needed to learn a new floor level")
    max_floors: int = _param(16, "levels", "most floor levels learned")
    f_free: float | None = _param(3.0, "m/s²", "free-fall cue: likelihoods × 1/(1 + e^(−(|a−g| − f_free)/f_width)) "
                                  "(None: off)")
    f_width: float = _param(1.0, "m/s²", "width of the free-fall cue")
    t_lockout: float = _param(0.4, "s", "lock-out recovery starts after this long without a contact measurement")
    sigma_reacq: float = _param(5.0, "m/s/√s", "velocity process noise added during the lock-out recovery")
    n_rollback: int = _param(6, "frames", "peel-off undo window: the slip test's reference is the state this "
                             "many frames back (0: off)")
    slip_v: float = _param(0.25, "m/s", "slip test threshold of the locked point against the lock-free prediction")
    b_max: float | None = _param(0.5, "m/s²", "cap on each bias component, ≈ 3° of tilt (None: off)")
    pda_bias_min: float | None = _param(0.9, "probability", "a PDA update with less contact probability in "
                                        "total does not teach the bias (None: off)")
    two_pass: bool = _param(False, "–", "batch `run`: offline two-pass contact re-labelling "
                            "(`core.trackers.offline.two_pass_run`; `step` stays causal)", "offline")
    tp_tau: float = _param(0.5, "probability", "two-pass: backward probability at which a point keeps its "
                           "causal weight, w = max(min(q/tp_tau, 1), tp_w_min)", "offline")
    tp_w_min: float = _param(0.01, "–", "two-pass: the smallest weight (a vetoed point)", "offline")
    tp_vertical: bool = _param(True, "–", "two-pass: the floor measurement exempt from the veto", "offline")
    fixed_label: bool = _param(False, "–", "batch `run`: the offline fixed-label smoother "
                               "(`core.trackers.fixed_label.fixed_label_run`; before `two_pass` and "
                               "`smooth`; `step` stays causal)", "offline")

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "bool":
                v = bool(v)
            elif v is None and "None" in f.type:
                pass
            elif f.type == "int":
                if isinstance(v, float) and not v.is_integer():
                    raise ValueError(f"{f.name} must be a whole number, got {v}")
                v = int(v)
            else:
                v = float(v)
                if not math.isfinite(v):
                    raise ValueError(f"{f.name} must be finite, got {v}")
            setattr(self, f.name, v)
        positive = ("height_scale", "floor_sigma", "f_width", "r_vel", "r_pos", "r_lowz")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("sigma_acc", "sigma_bias", "sigma_bias0", "sigma_vel0", "sigma_slip", "sigma_reacq", "gate",
                     "floor_tol", "floor_gate", "floor_eps", "t_newfloor", "t_lockout", "slip_v", "n_rollback"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be ≥ 0, got {getattr(self, name)}")
        if not 0.0 <= self.p_release <= self.p_lock <= 1.0:
            raise ValueError(f"need 0 ≤ p_release ≤ p_lock ≤ 1, got {self.p_release}, {self.p_lock}")
        if self.max_floors < 1:
            raise ValueError(f"max_floors must be ≥ 1, got {self.max_floors}")


#: The tracker's parameter names (``ContactParams`` fields).
PARAM_NAMES = tuple(f.name for f in fields(ContactParams))

_H_POS = np.array([-1.0, 0.0, 0.0, 1.0])     # p_j = A − x
_H_Z = np.array([1.0, 0.0, 0.0, 0.0])        # x_z from the floor
_H_VEL = np.array([0.0, 1.0, 0.0, 0.0])      # v from a candidate velocity
_H_LOCK = np.array([_H_POS, _H_POS, _H_Z])   # a lock: p_j on x and y, the floor on z


def _joseph(P, K, Ph, S):
    """Joseph-form covariance update ``(I − K H) P (I − K H)ᵀ + K R Kᵀ`` of
    one scalar measurement per axis, written out:
    ``P − K Phᵀ − Ph Kᵀ + S K Kᵀ`` with ``Ph = P Hᵀ`` and
    ``S = H P Hᵀ + R`` — the same expression for any gain K (also one with
    the bias row zeroed), without the 4×4 products.  P (n, 4, 4); K and Ph
    (n, 4, 1) columns; S (n, 1, 1).  Returns the updated P."""
    KPh = K * Ph.transpose(0, 2, 1)                   # K Phᵀ
    return P - (KPh + KPh.transpose(0, 2, 1)) + S * (K * K.transpose(0, 2, 1))


def free_fall_factor(acc, f_free, f_width):
    """Free-fall cue ``1/(1 + e^(−(|a − g| − f_free)/f_width))`` of the
    gravity-removed pelvis acceleration ``acc`` (..., 3) m/s²: ≈ 0 when the
    pelvis's specific force ``|a − g|`` is ≈ 0 (no ground reaction)."""
    acc = np.asarray(acc, float)
    fmag = np.sqrt(acc[..., 0] ** 2 + acc[..., 1] ** 2 + (acc[..., 2] + _G) ** 2)
    return 1.0 / (1.0 + np.exp(-(fmag - f_free) / f_width))


class ContactTracker(Tracker):
    """The contact tracker (module docstring; the filter the default tracker,
    :class:`.body.BodyTracker`, runs on).  ``ContactTracker(body, rate,
    start_pos, start_vel, **params)``, ``params`` the fields of
    :class:`ContactParams` (``self.params``)."""

    name = "contact"
    Params = ContactParams

    def __init__(self, body, rate, start_pos=(0.0, 0.0, 0.0), start_vel=(0.0, 0.0, 0.0), **params):
        unknown = sorted(set(params) - set(PARAM_NAMES))
        if unknown:
            raise TypeError(f"ContactTracker: unknown parameter(s) {unknown}")
        self.params = ContactParams(**params)
        self._record = None
        super().__init__(body, rate, start_pos=start_pos, start_vel=start_vel)

    # ------------------------------------------------------------ model
    def _model(self, dt):
        """Transition F, input vector Bu (ā → state), process noise Q and the
        lock-out recovery's extra velocity noise Qr, for one dt."""
        p = self.params
        F = np.eye(4)
        F[X, V] = dt
        F[X, B] = -0.5 * dt * dt
        F[V, B] = -dt
        Bu = np.array([0.5 * dt * dt, dt, 0.0, 0.0])
        q = p.sigma_acc ** 2
        Q = np.zeros((4, 4))
        Q[X, X] = q * dt ** 4 / 4.0
        Q[X, V] = Q[V, X] = q * dt ** 3 / 2.0
        Q[V, V] = q * dt * dt
        Q[B, B] = p.sigma_bias ** 2 * dt
        Q[A, A] = p.sigma_slip ** 2 * dt
        Qr = np.zeros((4, 4))
        Qr[V, V] = p.sigma_reacq ** 2 * dt
        return F, Bu, Q, Qr

    def _reset(self):
        p = self.params
        self._s = np.zeros((3, 4))
        self._s[:, X] = self.start_pos
        self._s[:, V] = self.start_vel
        self._s[:, A] = self.start_pos
        P0 = np.diag([1e-6, p.sigma_vel0 ** 2, p.sigma_bias0 ** 2, 1.0])
        self._P = np.repeat(P0[None], 3, axis=0)
        self._started = False
        self._a_prev = None              # streaming: the previous frame's acceleration
        self._prev, self._gap = None, 0.0  # streaming: the last valid posture, seconds since it
        self._floors = []                # learned floor levels, m
        self._lock = -1                  # the locked point (-1: none)
        self._n_locked = 0               # frames the current lock has held
        self._n_slip = 0                 # its latest frames that failed the slip test
        self._t_free = 0.0               # s without a contact measurement
        self._t_still = 0.0              # s the lowest point has looked still off every floor
        self._past = deque(maxlen=p.n_rollback + 1)   # post states of the last frames (peel-off undo)
        self._abar = deque(maxlen=p.n_rollback + 1)   # their inputs ā, the latest the current frame's
        self._abar_sum = np.zeros(3)                  # Σ of those inputs, m/s²
        self._R_lock = np.array([p.r_pos ** 2, p.r_pos ** 2, p.r_lowz ** 2])   # noise of a lock's measurements
        self._L0 = math.exp(-0.5 * p.gate ** 2)       # weight of "none is stationary"
        self._dt_model = None

    @property
    def velocity_std(self):
        """(3,) m/s: the current velocity standard deviation per world axis."""
        return np.sqrt(self._P[:, V, V])

    # ------------------------------------------------------- one frame
    def _frame(self, posture, z, vj, prior, ilow, zmin, abar, ff, probs, dt, w=None, u=None):
        """One frame of the filter (shared by :meth:`step` and :meth:`run`).

        posture (P, 3) m; z (P,) its heights ``posture[:, 2]`` (contiguous);
        vj (P, 3) candidate velocities m/s (None: no measurement — the first
        or an invalid frame); prior (P,) posture prior; ilow, zmin: the
        lowest point and its height (m); abar (3,) the trapezoid acceleration
        ā (m/s²; unused on the first frame); ff the free-fall factor (None:
        off); w (P,) optional weights of the contact likelihoods (two-pass);
        u (3, 4) the input term ``ā Buᵀ`` (None: computed).  Writes the
        contact probabilities into ``probs`` and returns the anchor (-1:
        none)."""
        if not self._started:
            self._started = True
            self._floors.append(float(self.start_pos[2] + zmin))
            self._record_prior(np.eye(4))
            self._record_post()
            return -1
        F = self._predict(abar, dt, u)
        anchor, used = -1, False
        if vj is None:
            self._record_prior(F)
        else:
            L, Lu, nu, Sv = self._hypotheses(z, vj, prior, ilow, zmin, ff, w, probs, dt)
            lock, new_lock, released = self._choose_lock(z, zmin, L, probs)
            if self.params.n_rollback:
                self._peel_off(vj, lock, new_lock, released, dt)
            self._lock = lock
            self._n_locked = 0 if lock < 0 else (1 if new_lock else self._n_locked + 1)
            if lock >= 0:
                if new_lock:
                    F = self._set_anchor(posture[lock]) @ F
                self._record_prior(F)
                self._update_locked(posture[lock], zmin)
                anchor, used = lock, True
            else:
                self._record_prior(F)
                anchor = self._update_pda(nu, L, Lu, Sv, prior, zmin)
                used = anchor >= 0
        self._finish(used, dt)
        return anchor

    def _set_model(self, dt):
        """The model for dt, kept in the forms the prediction uses: ``Fᵀ``,
        ``(F ⊗ F)ᵀ`` (row-major ``vec(F P Fᵀ) = (F ⊗ F) vec(P)``: one product
        instead of two) and Q per axis (3, 4, 4), with and without the
        lock-out recovery's Qr (same-shape sums are numpy's fast path)."""
        self._F, self._Bu, Q, Qr = self._model(dt)
        self._FT = self._F.T.copy()
        self._FFt = np.kron(self._F, self._F).T
        self._Q = np.repeat(Q[None], 3, axis=0)
        self._Q_reacq = self._Q + Qr
        self._dt_model = dt

    def _predict(self, abar, dt, u=None):
        """1. ``s ← F s + Bu ā``, ``P ← F P Fᵀ + Q`` per axis; returns F.
        ``u`` (3, 4): the input term ``ā Buᵀ`` when precomputed over the take
        (:meth:`run_filter`)."""
        if self._dt_model != dt:
            self._set_model(dt)
        if self.params.n_rollback:
            if len(self._abar) == self._abar.maxlen:
                self._abar_sum = self._abar_sum - self._abar[0]
            self._abar.append(abar)
            self._abar_sum = self._abar_sum + abar            # Σ ā over the window
        Q = self._Q_reacq if self._t_free > self.params.t_lockout else self._Q   # lock-out recovery
        u = abar[:, None] * self._Bu if u is None else u
        self._s = self._s @ self._FT + u                                        # x = F x + B u
        self._P = (self._P.reshape(3, 16) @ self._FFt).reshape(3, 4, 4) + Q   # P = F P F' + Q
        return self._F

    def _hypotheses(self, z, vj, prior, ilow, zmin, ff, w, probs, dt):
        """2. Likelihood L_j (P,) that point j is stationary, the contact
        probabilities (into ``probs``), the innovations ν (P, 3) and their
        variance S (3,).  ``Lu``: L before the two-pass weights (None
        without weights or with ``tp_vertical`` off)."""
        p = self.params
        s = self._s
        Sv = self._P[:, V, V] + p.r_vel ** 2                 # S = H P H' + R, H = [0 1 0 0]
        nu = vj - s[:, V]                                    # ν_j = v_j − v
        Lv = np.exp((nu * nu) @ (-0.5 / Sv))                 # exp(−d²/2), d² = Σ_a ν_a²/S_a (Eq. 5)
        x_z = float(s[2, X])
        if len(self._floors) == 1:
            dh = z + (x_z - self._floors[0])                 # each point's height above the floor
        else:
            h = x_z + z                                      # ... in the world
            floors = np.asarray(self._floors)
            dh = h - floors[np.abs(h[:, None] - floors[None]).argmin(axis=1)]  # ... above the nearest floor
        L = prior * Lv * (np.exp(dh * dh * (-0.5 / p.floor_sigma ** 2)) + p.floor_eps)
        if ff is not None:
            L = L * ff                                       # free fall: nothing is planted
        Lu = None
        if w is not None:
            Lu = L if p.tp_vertical else None
            L = L * w                                        # the backward pass's labels (two-pass)
        np.divide(L, L + self._L0, out=probs)
        self._learn_floor(Lv[ilow], dh[ilow], zmin, dt)
        return L, Lu, nu, Sv

    def _learn_floor(self, lv, dh, zmin, dt):
        """A new floor level where the lowest point has looked stationary
        (velocity evidence alone, ``exp(−d²/2) > 0.5``) for ``t_newfloor`` s
        while further than ``floor_tol`` from every known level."""
        p = self.params
        if lv > 0.5 and abs(dh) > p.floor_tol:
            self._t_still += dt
            if self._t_still >= p.t_newfloor and len(self._floors) < p.max_floors:
                self._floors.append(float(self._s[2, X]) + zmin)
                self._t_still = 0.0
        else:
            self._t_still = 0.0

    def _choose_lock(self, pz, zmin, L, probs):
        """3. Release, Listing-1 switch, new lock: (lock, new_lock, released)."""
        p = self.params
        lock, new_lock, released = self._lock, False, False
        if lock >= 0 and probs[lock] < p.p_release:
            lock, released = -1, True
        if lock >= 0 and p.lp_switch is not None:
            # Listing 1 inside the contact: a still-plausible point clearly
            # lower takes over (a rolling foot: heel → ball → toe)
            zlim = pz[lock] - p.lp_switch
            if zmin < zlim:
                ok = (pz < zlim) & (probs >= p.p_release)
                if ok.any():
                    lock, new_lock = int(np.where(ok, pz, np.inf).argmin()), True
        if lock < 0:
            i = int(L.argmax())
            if probs[i] >= p.p_lock:
                lock, new_lock = i, True
        return lock, new_lock, released

    def _peel_off(self, vj, lock, new_lock, released, dt):
        """3. Peel-off undo.  While a lock holds, its point's horizontal
        candidate velocity is tested against the lock-free prediction — the
        post state ``n_rollback + 1`` frames back propagated with the
        acceleration alone (the lock has not dragged it), at mid-interval as
        v_j is: ``v₀ + Σ(ā_i − b₀) dt − ā_k dt/2``.  At the release the
        latest frames that failed (``slip_v``) are undone (:meth:`_rollback`)."""
        p = self.params
        n = p.n_rollback
        if lock >= 0 and not new_lock and self._n_locked > n and len(self._past) > n:
            # x and y in Python floats: numpy's per-call cost dominates on two components
            v0, b0 = self._past[0][:2, V].tolist(), self._past[0][:2, B].tolist()
            sum_a, a_k, v_j = self._abar_sum[:2].tolist(), self._abar[-1][:2].tolist(), vj[lock, :2].tolist()
            v_free = [v0[i] + (sum_a[i] - (n + 1) * b0[i]) * dt - 0.5 * dt * a_k[i] for i in (0, 1)]
            slip = math.hypot(v_j[0] - v_free[0], v_j[1] - v_free[1])
            self._n_slip = self._n_slip + 1 if slip > p.slip_v else 0
        if released and self._n_slip:
            self._rollback(self._n_slip)
        if released or lock < 0:
            self._n_slip = 0

    def _rollback(self, m):
        """At a lock's release after m frames that failed the slip test: the
        post state from before them is propagated again with the acceleration
        alone and replaces the dragged position and velocity (bias, anchor and
        covariance kept).  At most ``n_rollback`` frames and not beyond the
        lock's start."""
        m = min(m, self._n_locked - 1, self.params.n_rollback, len(self._past) - 1)
        if m <= 0:
            return
        r = self._past[-1 - m]
        for abar in list(self._abar)[-1 - m:]:
            r = r @ self._F.T + abar[:, None] * self._Bu
        self._s[:, X] = r[:, X]
        self._s[:, V] = r[:, V]

    def _set_anchor(self, pj):
        """A new lock: ``A := x + p_j`` (a linear transition T, noise r_pos);
        returns T."""
        T = np.eye(4)
        T[A] = 0.0
        T[A, X] = 1.0
        self._s[:, A] = self._s[:, X] + pj
        self._P = T @ self._P @ T.T
        self._P[:, A, A] += self.params.r_pos ** 2
        return T

    def _update_locked(self, pj, zmin):
        """4. Under a lock: ``p_j = A − x`` on x and y; the lowest point on
        the floor, ``x_z = L − zmin``, on z when a floor level is in its gate."""
        p = self.params
        zl = self._floor_height(zmin)
        if zl is None:
            self._update(slice(0, 2), _H_LOCK[:2], pj[:2], self._R_lock[:2])
        else:
            z = pj.copy()
            z[2] = zl                                         # [p_jx, p_jy, x_z]
            self._update(slice(None), _H_LOCK, z, self._R_lock)

    def _update_pda(self, nu, L, Lu, Sv, prior, zmin):
        """5. No lock: the PDA velocity update; the lowest point on the floor
        when the contact mass is over ½ (or, with two-pass weights and
        ``tp_vertical``, when the unweighted mass would be).  Returns the
        most probable point when the contact mass is over ½, else -1."""
        p = self.params
        beta = L / (self._L0 + L.sum())                       # β_j; β_0 = 1 − Σβ ("none")
        b_contact = float(beta.sum())
        anchor = -1
        if b_contact > 1e-3:
            s, P = self._s, self._P
            K = P[:, :, V] / Sv[:, None]                      # K = P H' S⁻¹
            if p.pda_bias_min is not None and b_contact < p.pda_bias_min:
                K[:, B] = 0.0                                 # a doubtful contact does not teach the bias
            nu_c = beta @ nu                                  # combined innovation Σ β_j ν_j
            s += K * nu_c[:, None]                            # x = x + K ν
            KKt = K[:, :, None] * K[:, None, :]
            Pc = _joseph(P, K[:, :, None], P[:, :, V, None], Sv[:, None, None])   # one point certain
            spread = np.maximum(beta @ (nu * nu) - nu_c * nu_c, 0.0)       # Σ β ν² − ν_c²
            self._P = (1.0 - b_contact) * P + b_contact * Pc + spread[:, None, None] * KKt
            if b_contact >= 0.5:
                anchor = int(beta.argmax())
        floor = anchor >= 0 and prior[anchor] > 0.5
        if Lu is not None and b_contact < 0.5:
            mass = float(Lu.sum())
            floor = mass / (self._L0 + mass) >= 0.5 and prior[int(Lu.argmax())] > 0.5
        if floor:
            zl = self._floor_height(zmin)
            if zl is not None:
                self._update(slice(2, 3), _H_Z[None], np.array([zl]), self._R_lock[2:])
        return anchor

    def _floor_height(self, zmin):
        """The pelvis height that puts the lowest point on the nearest floor
        level, ``L − zmin`` (m); None when that level is further than
        ``max(floor_tol, floor_gate·σ_z)`` (a new level is being learned)."""
        p = self.params
        h = float(self._s[2, X]) + zmin
        L = min(self._floors, key=lambda f: abs(h - f))
        gate = max(p.floor_tol, p.floor_gate * math.sqrt(self._P[2, X, X] + p.r_lowz ** 2))
        return L - zmin if abs(h - L) <= gate else None

    def _update(self, axes, H, z, r2):
        """Kalman update of one scalar measurement per axis (filterpy's
        ``update``, vectorised over the axes): ``z_a = H_a · s_a`` + noise of
        variance ``r2``.  axes a slice of (x, y, z); H (n, 4); z, r2 (n,)."""
        s, P = self._s[axes], self._P[axes]                   # views
        Hr = H[:, None, :]                                    # (n, 1, 4)
        PHt = P @ Hr.transpose(0, 2, 1)                       # P H'
        S = Hr @ PHt + r2[:, None, None]                      # S = H P H' + R
        K = PHt / S                                           # K = P H' S⁻¹
        y = z - (Hr @ s[:, :, None])[:, 0, 0]                 # y = z − H x
        s += K[:, :, 0] * y[:, None]                          # x = x + K y
        P[:] = _joseph(P, K, PHt, S)                          # P = (I − K H) P (I − K H)' + K R K'

    def _finish(self, used, dt):
        """End of a frame: P symmetrised, the lock-out clock, the bias cap,
        the history of post states, the RTS record."""
        p = self.params
        self._P = 0.5 * (self._P + self._P.transpose(0, 2, 1))
        self._t_free = 0.0 if used else self._t_free + dt
        if p.b_max is not None and max(map(abs, self._s[:, B].tolist())) > p.b_max:
            self._s[:, B] = self._s[:, B].clip(-p.b_max, p.b_max)      # (np.clip costs µs: only when needed)
        if p.n_rollback:
            self._past.append(self._s.copy())
        self._record_post()

    def _record_prior(self, F):
        if self._record is not None:
            self._record.prior(F, self._s, self._P)

    def _record_post(self):
        if self._record is not None:
            self._record.post(self._s, self._P)

    # ------------------------------------------------------------- step
    def _step(self, posture, acc_world, dt, valid, w=None):
        """One frame; ``w`` (P,): optional per-point weights of the contact
        likelihoods, as :meth:`run_filter`'s ``weights`` row (the body
        tracker's evidence)."""
        p = self.params
        vj = None
        if self._prev is not None and valid:
            vj = -(posture - self._prev) / (self._gap + dt)
        z = posture[:, 2]
        ilow = int(z.argmin())
        zmin = float(z[ilow])
        prior = np.exp(-(z - zmin) / p.height_scale)
        abar = None if self._a_prev is None else 0.5 * (self._a_prev + acc_world)
        self._a_prev = acc_world
        ff = None if p.f_free is None else float(free_fall_factor(acc_world, p.f_free, p.f_width))
        probs = np.zeros(posture.shape[0])
        anchor = self._frame(posture, np.ascontiguousarray(z), vj, prior, ilow, zmin, abar, ff, probs, dt, w)
        if valid or self._prev is None:
            self._prev, self._gap = posture.copy(), 0.0
        else:
            self._gap += dt
        return StepResult(self._s[:, X].copy(), probs, anchor)

    # -------------------------------------------------------------- run
    def run(self, posture, acc_world, dt=None, truth_vel=None, valid=None, smooth=False, two_pass=None,
            fixed_label=None) -> TrackResult:
        """Batch over a take.  ``smooth=True`` adds the RTS backward pass
        (offline; ``info["pos_filtered"]`` keeps the causal path).
        ``two_pass`` / ``fixed_label`` (None: the parameters'): the offline
        opt-ins, :func:`core.trackers.offline.two_pass_run` and
        :func:`core.trackers.fixed_label.fixed_label_run` (not causal;
        :meth:`step` always is)."""
        p = self.params
        if p.fixed_label if fixed_label is None else fixed_label:
            from .fixed_label import fixed_label_run

            return fixed_label_run(self, posture, acc_world, dt, valid)
        if p.two_pass if two_pass is None else two_pass:
            from .offline import two_pass_run

            return two_pass_run(self, posture, acc_world, dt, valid, smooth=smooth)
        return self.run_filter(posture, acc_world, dt, valid, smooth=smooth)

    def run_filter(self, posture, acc_world, dt=None, valid=None, smooth=False, weights=None) -> TrackResult:
        """The causal filter over a take (resets first): the recursion of
        :meth:`step` over precomputed candidate velocities, priors and
        inputs.  ``weights`` (N, P): optional per-frame, per-point weights of
        the contact likelihoods (1: as the causal filter; 0: never a
        contact — the two-pass re-labelling).  ``info``: ``vel``, ``bias``
        (N, 3), ``rejected``, ``locked`` (N,) bool, ``floors`` (m); with
        ``smooth`` ``pos_filtered`` / ``vel_filtered`` the causal path."""
        p = self.params
        dt = self.dt if dt is None else float(dt)
        post, acc = _check_arrays(posture, acc_world, self.n_points, valid, self.dt)
        n, npts = post.shape[:2]
        valid = np.ones(n, bool) if valid is None else np.asarray(valid, bool).reshape(n)
        self.reset()
        if n == 0:
            return TrackResult(np.zeros((0, 3)), np.zeros((0, npts)), np.zeros(0, np.int64), {})
        # candidate velocities over the time since the last valid frame (as step)
        last = np.maximum.accumulate(np.where(valid, np.arange(n), 0))
        prev = np.r_[0, last[:-1]]
        gap = np.maximum(np.arange(n) - prev, 1) * dt
        vj = -(post - post[prev]) / gap[:, None, None]
        z = np.ascontiguousarray(post[:, :, 2])
        ilow = z.argmin(axis=1)
        zmin = z[np.arange(n), ilow]
        prior = np.exp(-(z - zmin[:, None]) / p.height_scale)
        abar = np.zeros((n, 3))
        abar[1:] = 0.5 * (acc[:-1] + acc[1:])
        ff = [None] * n if p.f_free is None else free_fall_factor(acc, p.f_free, p.f_width).tolist()
        w = [None] * n if weights is None else np.broadcast_to(np.asarray(weights, float), (n, npts))
        rec = self._record = _RTSRecord(n) if smooth else None
        states = np.empty((n, 3, 4))
        probs = np.zeros((n, npts))
        anchor = np.empty(n, np.int64)
        locked = np.empty(n, bool)
        try:
            u = abar[:, :, None] * self._model(dt)[1]            # the input term ā Buᵀ, (N, 3, 4)
            frames = zip(post, z, vj, prior, ilow.tolist(), zmin.tolist(), abar, ff, probs, w, u, valid.tolist())
            for k, (pk, zk, vk, prk, il, zm, ak, fk, pbk, wk, uk, ok) in enumerate(frames):
                anchor[k] = self._frame(pk, zk, vk if ok and k else None, prk, il, zm, ak, fk, pbk, dt, wk, uk)
                states[k] = self._s
                locked[k] = self._lock >= 0
        finally:
            self._record = None
        # the state streaming continues from
        self._a_prev = acc[-1]
        self._prev, self._gap = post[last[-1]].copy(), (n - 1 - last[-1]) * dt
        self.k = n
        rejected = anchor < 0
        rejected[0] = False
        info = {"vel": states[:, :, V].copy(), "bias": states[:, :, B].copy(), "rejected": rejected,
                "locked": locked, "floors": list(self._floors)}
        pos = states[:, :, X].copy()
        if smooth:
            xs = rec.smooth()
            info.update(pos_filtered=pos, vel_filtered=info["vel"], vel=xs[:, :, V].copy())
            pos = xs[:, :, X].copy()
        return TrackResult(pos, probs, anchor, info)


class _RTSRecord:
    """The forward pass stored for the Rauch–Tung–Striebel smoother."""

    def __init__(self, n):
        self.F = np.empty((n, 4, 4))
        self.xm = np.empty((n, 3, 4))
        self.Pm = np.empty((n, 3, 4, 4))
        self.x = np.empty((n, 3, 4))
        self.P = np.empty((n, 3, 4, 4))
        self.k = 0

    def prior(self, F, s, P):
        """Frame k's transition and a-priori state (before its updates)."""
        self.F[self.k], self.xm[self.k], self.Pm[self.k] = F, s, P

    def post(self, s, P):
        """Frame k's a-posteriori state; the next frame is k + 1."""
        self.x[self.k], self.P[self.k] = s, P
        self.k += 1

    def smooth(self):
        """RTS: ``G_k = P_k F_{k+1}ᵀ (P⁻_{k+1})⁻¹``,
        ``x^s_k = x_k + G_k (x^s_{k+1} − x⁻_{k+1})``."""
        n = self.k
        x, P, xm, Pm, F = self.x[:n], self.P[:n], self.xm[:n], self.Pm[:n], self.F[:n]
        xs = x.copy()
        if n <= 1:
            return xs
        FP = np.einsum("kij,kajl->kail", F[1:], P[:-1])            # F_{k+1} P_k  (n-1, 3, 4, 4)
        G = np.swapaxes(np.linalg.solve(Pm[1:], FP), -1, -2)       # (P⁻)⁻¹ F P = Gᵀ
        for k in range(n - 2, -1, -1):
            xs[k] = x[k] + (G[k] @ (xs[k + 1] - xm[k + 1])[:, :, None])[:, :, 0]
        return xs

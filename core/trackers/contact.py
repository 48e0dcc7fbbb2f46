"""``contact``: Orient's default position tracker (beyond Young 2010).

The paper's CTKF (Section 4.3) measures the pelvis velocity from the most
probably stationary point and integrates it.  Under real sensor noise that
is not enough: gravity leaks into the pelvis acceleration through orientation
errors (1° of tilt is 0.17 m/s²), the a-priori velocity drifts out of the
gate and the filter silently becomes double integration; a velocity-only
measurement lets a planted foot slide and the height wander.  This tracker
keeps the paper's idea — "which point is stationary?" decided against the
a-priori velocity, flight when none is — and adds:

1. **Accelerometer bias / gravity-leak states** ``b`` (world frame, m/s²,
   random walk), observable whenever a contact holds: the zero-velocity
   update of Section 4.1 applied to whichever body point is planted.
2. **Position constraint while a contact holds**: at touchdown the anchor's
   world position ``A = x + p_j`` becomes a filter state and each frame
   measures ``p_j(k) = A − x_k`` horizontally (posture noise ``r_pos``).
   The anchor stays where it touched down — no foot skate.  Inside a
   contact Listing 1's rule runs: a still-plausible point ``lp_switch``
   lower than the anchor takes over (a rolling foot, heel → ball → toe).
3. **Vertical from the floor**: while in contact the body's lowest point is
   on the nearest learned floor level, ``x_z = L − min_j p_jz`` (Listing 1's
   ``aPos.height = floor`` as a measurement, noise ``r_lowz``), gated by
   ``max(floor_tol, floor_gate·σ_z)`` — no vertical drift.
4. **Soft multi-hypothesis weighting** between contacts: with no anchor
   locked, every point j is a hypothesis "j is stationary" with weight
   ``β_j ∝ π_j exp(−d_j²/2)`` against "none is" (flight) with weight
   ``exp(−gate²/2)`` — probabilistic data association (Bar-Shalom's PDA
   filter) of the candidate velocities ``v_j``, ``d_j`` the Mahalanobis
   distance of Eq. 5 with the innovation covariance.  ``π_j`` is a posture
   prior ``exp(−e_j / height_scale)``, ``e_j`` the point's height above the
   body's lowest point (the lowest point idea, made soft), times a world
   prior on its height above the nearest floor level (``floor_sigma``,
   ``floor_eps``), times a free-fall cue: a pelvis specific force
   ``|a − g|`` near 0 (under ``f_free``) means no ground reaction at all.
5. **Learned floor heights**: the first level is the initial lowest point;
   a new one is learned where the lowest point has looked stationary for
   ``t_newfloor`` s further than ``floor_tol`` from every known level
   (steps, platforms).
6. **A gate that cannot lock out for ever**: after ``t_lockout`` seconds
   without any contact measurement (longer than a plausible flight) the
   velocity process noise is inflated (``sigma_reacq``) until the
   candidates re-enter the gate; with the priors, the lowest point is then
   re-acquired.
7. **Forward–backward smoothing** for batch conversion
   (``run(..., smooth=True)``): a Rauch–Tung–Striebel pass over the stored
   forward filter.  The forward (causal) pass equals streaming ``step``.

State, per world axis ``a`` (the axes are independent given the
measurements): ``s_a = [x, v, b, A]`` — pelvis position (m), velocity (m/s),
acceleration bias (m/s²), anchor position (m).  Covariance ``P`` (3, 4, 4).
Prediction with the measured acceleration ``ā = (a_{k−1} + a_k)/2`` as the
input::

    x ← x + v dt + (ā − b) dt²/2,   v ← v + (ā − b) dt,   b ← b,   A ← A

Parameters (units; defaults tuned on ``../shared/data`` clips only, see
``docs/trackers.md``):

``sigma_acc`` (m/s², 0.5)
    white noise of the acceleration input (sensor noise + unmodelled leak).
``sigma_bias`` (m/s²/√s, 0.05)
    random walk of the bias (how fast the gravity leak wanders).
``sigma_bias0`` (m/s², 0.15)
    initial bias standard deviation (≈ 0.9° of tilt).
``sigma_vel0`` (m/s, 1.0)
    initial velocity standard deviation (starts at ``start_vel``).
``r_vel`` (m/s, 0.25)
    noise of a candidate velocity ``v_j`` (posture jitter / dt and the
    rolling of a foot).
``r_pos`` (m, 0.02)
    noise of the anchor's posture position ``p_j`` under a lock.
``sigma_slip`` (m/√s, 0.01)
    random walk of a locked anchor (allows a little compliance).
``gate`` (Mahalanobis units, 3.0)
    a point at this distance with ``π = 1`` is as likely stationary as not.
``height_scale`` (m, 0.04)
    scale of the posture prior ``π_j = exp(−e_j / height_scale)``.
``p_lock`` (probability, 0.8), ``p_release`` (0.3)
    lock a point when its contact probability reaches ``p_lock``; release it
    when it falls under ``p_release`` (hysteresis).
``lp_switch`` (m, 0.005)
    Listing-1 switch inside a contact (``None``: off).
``vertical`` ("lowest" or "lock", "lowest"), ``r_lowz`` (m, 0.02)
    vertical from the lowest point on the floor (see 3.), or the anchor's
    height held and snapped to the floor at touchdown (``r_floor``).
``floor_tol`` (m, 0.08), ``floor_gate`` (σ, 5.0), ``r_floor`` (m, 0.01)
    floor association distance ``max(floor_tol, floor_gate·σ_z)``; snap noise
    of ``vertical="lock"``.
``floor_sigma`` (m, 0.12), ``floor_eps`` (0.01)
    world-height prior ``exp(−½(Δh/floor_sigma)²) + floor_eps``.
``t_newfloor`` (s, 0.25)
    stillness of the lowest point needed to learn a new floor level.
``f_free`` (m/s², 3.0), ``f_width`` (m/s², 1.0)
    free-fall cue: contact likelihoods × ``1/(1 + e^(−(|a−g| − f_free)/f_width))``
    (``f_free=None``: off).
``t_lockout`` (s, 0.4), ``sigma_reacq`` (m/s/√s, 5.0)
    lock-out recovery: velocity process noise added after ``t_lockout``
    seconds without a contact measurement.
``n_rollback`` (frames, 6), ``slip_v`` (m/s, 0.25)
    peel-off undo: while locked, the locked point's horizontal candidate
    velocity is tested against a lock-free prediction (the state
    ``n_rollback`` frames back propagated with the acceleration alone); at
    the lock's release the frames that failed the test (a toe peeling off
    and dragging the pelvis) are replaced by that acceleration-only
    propagation (position and velocity; ``n_rollback=0``: off).
``b_max`` (m/s², 0.5)
    cap on each bias component (≈ 3° of tilt; ``None``: off).
``pda_bias_min`` (probability, 0.9)
    the PDA update (no lock) does not update the bias when the total
    contact probability is below this (a doubtful contact; ``None``: off).
``group_segments`` (bool, False)
    PDA: only the most likely point of each segment is a hypothesis, so
    several points of one segment (ring points) cannot outvote "none".
``slide_v`` (m/s, None: off), ``n_slide`` (frames, 16)
    opt-in slide detector (needs ``n_rollback`` > 0): the slip test's reference slides forward with
    its window, so after ``n_rollback`` frames of a long slide it starts
    from a state the lock has dragged and passes again.  Once the slip
    statistic exceeds ``slide_v`` the reference is held (the state before
    the slide, propagated with the acceleration alone) and the anchor —
    across Listing-1 switches — is tested against it for up to ``n_slide``
    frames; while it slides the anchor does not teach the bias, and the
    release undoes the whole slide.  Fixes the ideal backflip/cartwheel
    mechanism, meets fewer targets under noise (docs/trackers.md,
    "Diagnosis of the acrobatic misses").
``stat_switch`` (m/s, None: off), ``stat_min`` (m/s, 0.15), ``stat_dz`` (m, 0.03)
    opt-in stationarity switch, replacing Listing 1 once a contact is
    ``n_rollback`` frames old: a point with probability ≥ ``p_lock`` within
    ``stat_dz`` of the lowest point whose horizontal candidate velocity is
    closer to the lock-free prediction by ``stat_switch`` than the anchor's
    (when that is over ``stat_min``) takes over.  Meets more targets, makes
    walks and runs worse under noise (same section).
``two_pass`` (bool, False), ``tp_tau`` (probability, 0.5), ``tp_w_min`` (0.01), ``tp_vertical`` (True)
    opt-in offline contact re-labelling for batch runs (:meth:`ContactTracker.run`
    ``two_pass=True``; ``step`` stays causal): the filter is run forwards,
    then on the time-reversed take, and a final forward pass weights each
    point's contact likelihood by ``max(min(q_j / tp_tau, 1), tp_w_min)``,
    q_j the backward pass's contact probability (see ``_run_two_pass``).
    Fewer misses by 1–3 per seed set, not adopted (docs/trackers.md,
    "Offline two-pass contact re-labelling").
``fixed_label`` (bool, False)
    opt-in offline fixed-label smoother for batch runs
    (:func:`core.trackers.fixed_label.fixed_label_run` with its defaults:
    labels from the forward and time-reversed passes, then the path as one
    least-squares problem, no gating; takes precedence over ``two_pass`` and
    ``smooth``; ``step`` stays causal).  Fewer misses by 5–7 per seed set,
    worse on the CMU walk/run under noise; not adopted (docs/trackers.md,
    "Fixed-label smoother").
"""

from __future__ import annotations

import math

import numpy as np

from .base import StepResult, Tracker, TrackResult, _check_arrays

_G = 9.80665  # m/s², standard gravity (the input has it removed)

# state indices
_X, _V, _B, _A = 0, 1, 2, 3


class ContactTracker(Tracker):
    name = "contact"

    def __init__(self, body, rate, sigma_acc=0.5, sigma_bias=0.05, sigma_bias0=0.15, sigma_vel0=1.0,
                 r_vel=0.25, r_pos=0.02, sigma_slip=0.01, gate=3.0, height_scale=0.04, p_lock=0.8,
                 p_release=0.3, floor_tol=0.08, r_floor=0.01, floor_sigma=0.12, floor_eps=0.01,
                 t_newfloor=0.25, t_lockout=0.4, sigma_reacq=5.0, max_floors=16, vertical="lowest",
                 r_lowz=0.02, lp_switch=0.005, floor_gate=5.0, f_free=3.0, f_width=1.0, n_rollback=6,
                 slip_v=0.25, b_max=0.5, pda_bias_min=0.9, group_segments=False, slide_v=None, n_slide=16,
                 stat_switch=None, stat_min=0.15, stat_dz=0.03, two_pass=False, tp_tau=0.5, tp_w_min=0.01,
                 tp_vertical=True, fixed_label=False, **kw):
        self.fixed_label = bool(fixed_label)
        self.two_pass = bool(two_pass)
        self.tp_tau = float(tp_tau)
        self.tp_w_min = float(tp_w_min)
        self.tp_vertical = bool(tp_vertical)
        self.slide_v = None if slide_v is None else float(slide_v)
        self.n_slide = int(n_slide)
        self.stat_switch = None if stat_switch is None else float(stat_switch)
        self.stat_min = float(stat_min)
        self.stat_dz = float(stat_dz)
        self.group_segments = bool(group_segments)
        self.b_max = None if b_max is None else float(b_max)
        self.pda_bias_min = None if pda_bias_min is None else float(pda_bias_min)
        self.slip_v = float(slip_v)
        self.n_rollback = int(n_rollback)
        self.f_free = None if f_free is None else float(f_free)
        self.f_width = float(f_width)
        self.floor_gate = float(floor_gate)
        self.lp_switch = None if lp_switch is None else float(lp_switch)
        if vertical not in ("lowest", "lock"):
            raise ValueError("vertical must be 'lowest' or 'lock'")
        self.vertical = vertical
        self.r_lowz = float(r_lowz)
        self.sigma_acc = float(sigma_acc)
        self.sigma_bias = float(sigma_bias)
        self.sigma_bias0 = float(sigma_bias0)
        self.sigma_vel0 = float(sigma_vel0)
        self.r_vel = float(r_vel)
        self.r_pos = float(r_pos)
        self.sigma_slip = float(sigma_slip)
        self.gate = float(gate)
        self.height_scale = float(height_scale)
        self.p_lock = float(p_lock)
        self.p_release = float(p_release)
        self.floor_tol = float(floor_tol)
        self.r_floor = float(r_floor)
        self.floor_sigma = float(floor_sigma)
        self.floor_eps = float(floor_eps)
        self.t_newfloor = float(t_newfloor)
        self.t_lockout = float(t_lockout)
        self.sigma_reacq = float(sigma_reacq)
        self.max_floors = int(max_floors)
        self._record = None
        super().__init__(body, rate, **kw)

    # ------------------------------------------------------------ model
    def _model(self, dt):
        F = np.eye(4)
        F[_X, _V] = dt
        F[_X, _B] = -0.5 * dt * dt
        F[_V, _B] = -dt
        q = self.sigma_acc ** 2
        Q = np.zeros((4, 4))
        Q[_X, _X] = q * dt ** 4 / 4.0
        Q[_X, _V] = Q[_V, _X] = q * dt ** 3 / 2.0
        Q[_V, _V] = q * dt * dt
        Q[_B, _B] = self.sigma_bias ** 2 * dt
        Q[_A, _A] = self.sigma_slip ** 2 * dt
        Qr = np.zeros((4, 4))
        Qr[_V, _V] = self.sigma_reacq ** 2 * dt
        return F, Q, Qr

    def _reset(self):
        self._s = np.zeros((3, 4))
        self._s[:, _X] = self.start_pos
        self._s[:, _V] = self.start_vel
        self._s[:, _A] = self.start_pos
        P = np.diag([1e-6, self.sigma_vel0 ** 2, self.sigma_bias0 ** 2, 1.0])
        self._P = np.repeat(P[None], 3, axis=0)
        self._prev = None
        self._gap = 0.0
        self._a_prev = None
        self._lock = -1
        self._t_free = 0.0
        self._t_still = 0.0
        self._floors = []
        self._cache_dt = None
        self._hist = []       # post states of the last n_rollback+1 frames (n_slide+1 with slide_v)
        self._uhist = []      # their prediction inputs
        self._n_locked = 0
        self._n_slip = 0
        self._sref = None     # held slide-test reference [(v, b)_x, (v, b)_y, Σūx dt, Σūy dt, n] (slide_v)
        self._n_sl = 0        # frames the locked point has slid against it
        self._freeze_b = False
        self._n_cont = 0      # frames of continuous locking, across switches (stat_switch)
        self._n_hist = self.n_rollback + 1 if self.slide_v is None else max(self.n_rollback, self.n_slide) + 1
        self._usx = self._usy = 0.0
        self._uvh = []        # horizontal velocity inputs ā dt of those frames
        self._vbh = []        # horizontal (v, b) of the stored post states
        self._seg = np.asarray(self.body.point_segment, np.int64)
        self._nseg = int(self._seg.max()) + 1
        self._I4 = np.eye(4)
        L0 = math.exp(-0.5 * self.gate ** 2)
        self._L0 = L0
        self._H_LOCK = np.array([self._H_POS, self._H_POS, self._H_Z])[:, :, None]
        self._m_half_inv_fs2 = -0.5 / self.floor_sigma ** 2
        self._nsym = 0
        self._R_LOCK = np.array([self.r_pos ** 2, self.r_pos ** 2, self.r_lowz ** 2]).reshape(3, 1, 1)
        # per-frame work buffers (no allocation in the predict step)
        self._P16 = self._P.reshape(3, 16)           # a view: P is only ever updated in place
        self._P16_tmp = np.empty((3, 16))
        self._s_tmp = np.empty((3, 4))
        self._Pvv = self._P[:, _V, _V]                # views (s and P are updated in place)
        self._sv = self._s[:, _V]
        # constants as 0-d arrays (cheaper ufunc operands than Python floats)
        self._c_rv2 = np.array(self.r_vel ** 2)
        self._c_fs2 = np.array(self._m_half_inv_fs2)
        self._c_feps = np.array(self.floor_eps)
        self._c_L0 = np.array(L0)
        # buffers and views of the lock update (_update_lock) and the
        # hypotheses (no allocation per frame; s and P only change in place)
        self._Ph = np.empty((3, 4, 1))
        self._PhT = self._Ph.transpose(0, 2, 1)
        self._Sl = np.empty((3, 1, 1))
        self._Kl = np.empty((3, 4, 1))
        self._KlT = self._Kl.transpose(0, 2, 1)
        self._SK = np.empty((3, 4, 1))
        self._inn = np.empty((3, 1, 1))
        self._inn3 = self._inn.reshape(3)
        self._Kinn = np.empty((3, 4, 1))
        self._KPh = np.empty((3, 4, 4))
        self._KPhT = self._KPh.transpose(0, 2, 1)
        self._D = np.empty((3, 4, 4))
        self._s_col = self._s[:, :, None]
        self._sb = self._s[:, _B]
        self._svb = self._s[:2, _V:_B + 1]
        self._Sv = np.empty(3)
        self._w3 = np.empty(3)
        self._t4 = np.empty(4)
        self._Y = None                              # hypothesis buffers, allocated at the first frame

    # ------------------------------------------------------- primitives
    def _scalar_update(self, h, z, r2, axes=slice(None)):
        """Per-axis scalar measurement ``z_a = h · s_a + noise(r2)``."""
        self._update_h(np.broadcast_to(h, self._s[axes].shape)[:, :, None], np.reshape(z, (-1, 1, 1)), r2, axes)

    def _update3(self, H, z, r2):
        """One scalar measurement per axis, all three axes at once:
        ``z_a = H_a · s_a + noise(r2_a)`` with H (3, 4, 1) (column per
        axis), z and r2 (3, 1, 1)."""
        self._update_h(H, z, r2, slice(None))

    def _update_h(self, Hc, z, r2, axes):
        """Kalman update, Joseph form ``(I−KH) P (I−KH)ᵀ + K r Kᵀ`` written
        out for a scalar measurement: ``P − K Phᵀ − Ph Kᵀ + S K Kᵀ`` with
        ``Ph = P Hᵀ`` and ``S = H P Hᵀ + r`` (the same expression, valid for
        any gain, without 4×4 products).  Hc (n, 4, 1): H per axis as a
        column; z (n, 1, 1); r2 scalar or (n, 1, 1).  Written with batched matrix products (fewer numpy
        calls per frame); every H used here has at most two non-zero
        entries, ±1, so the products are exact whatever the summation order
        and the result is the same as the element-wise sums."""
        P = self._P[axes]
        s = self._s[axes]
        Ph = P @ Hc                                   # (n, 4, 1) = P Hᵀ
        PhT = Ph.transpose(0, 2, 1)                   # (n, 1, 4)
        S = (PhT @ Hc) + r2                           # (n, 1, 1)
        K = Ph / S                                    # (n, 4, 1)
        if self._freeze_b:
            K[:, _B, 0] = 0.0     # a sliding anchor does not teach the bias (slide_v)
        s[:, :, None] += K * (z - s[:, None, :] @ Hc)
        KPh = K * PhT                                 # (n, 4, 4) K Phᵀ
        D = (S * K) * K.transpose(0, 2, 1)
        D -= KPh
        D -= KPh.transpose(0, 2, 1)
        P += D

    def _alloc_hyp(self, npts):
        """Buffers of the hypothesis step for ``npts`` points."""
        Y = self._Y = np.empty((npts, 4))          # [ν | dh]
        Y2 = self._Y2 = np.empty((npts, 4))        # their squares
        E = self._E = np.empty((2, npts))          # [Lv, W]
        self._nu, self._dh = Y[:, :3], Y[:, 3]
        self._nn, self._dh2 = Y2[:, :3], Y2[:, 3]
        self._E0, self._E1 = E[0], E[1]

    def _update_lock(self, zx, zy, zz):
        """:meth:`_update3` of the lock measurement (``_H_LOCK``, ``_R_LOCK``,
        z = (zx, zy, zz)) over all three axes: the same operations in the
        same order, into preallocated buffers.  The innovation
        ``z − H s`` is taken in floats: ``H s`` is ``A − x`` (horizontal)
        and ``x`` (vertical), which the ±1/0 product gives exactly."""
        Hc = self._H_LOCK
        P = self._P
        Ph, S, K = self._Ph, self._Sl, self._Kl
        np.matmul(P, Hc, out=Ph)                      # (3, 4, 1) = P Hᵀ
        np.matmul(self._PhT, Hc, out=S)
        S += self._R_LOCK                             # S = H P Hᵀ + r
        np.divide(Ph, S, out=K)
        if self._freeze_b:
            K[:, _B, 0] = 0.0     # a sliding anchor does not teach the bias (slide_v)
        (x0, _, _, a0), (x1, _, _, a1), (x2, _, _, _) = self._s.tolist()
        inn = self._inn
        inn3 = self._inn3
        inn3[0] = zx - (a0 - x0)
        inn3[1] = zy - (a1 - x1)
        inn3[2] = zz - x2
        Kinn = self._Kinn
        np.multiply(K, inn, out=Kinn)
        self._s_col += Kinn
        KPh, D, SK = self._KPh, self._D, self._SK
        np.multiply(K, self._PhT, out=KPh)            # K Phᵀ
        np.multiply(S, K, out=SK)
        np.multiply(SK, self._KlT, out=D)             # (S K) Kᵀ
        D -= KPh
        D -= self._KPhT
        P += D

    _H_POS = np.array([-1.0, 0.0, 0.0, 1.0])    # p_j = A − x
    _H_FLOOR = np.array([0.0, 0.0, 0.0, 1.0])   # A_z = floor level
    _H_VEL = np.array([0.0, 1.0, 0.0, 0.0])

    # ------------------------------------------------------------- step
    def _step(self, posture, acc_world, dt, valid):
        if self._prev is None or not valid:
            vj = None
        else:
            vj = np.empty((posture.shape[0], 4))
            vj[:, :3] = -(posture - self._prev) / (self._gap + dt)
            vj[:, 3] = posture[:, 2]
        z = posture[:, 2]
        ilow = int(z.argmin())
        zmin = float(z[ilow])
        prior = np.exp(-(z - zmin) / self.height_scale)
        probs = np.zeros(posture.shape[0])
        anchor = self._advance(posture, acc_world, dt, valid, vj, prior, ilow, zmin, probs)
        if valid or self._prev is None:
            self._prev = posture.copy()
            self._gap = 0.0
        else:
            self._gap += dt
        return StepResult(self._s[:, _X].copy(), probs, anchor)

    def _free_factor(self, a):
        """Free-fall cue ``1/(1 + e^(−(|a − g| − f_free)/f_width))`` of one
        frame's gravity-removed pelvis acceleration a (3,) m/s²."""
        fx, fy, fz = float(a[0]), float(a[1]), float(a[2]) + _G
        fmag = math.sqrt(fx * fx + fy * fy + fz * fz)
        return 1.0 / (1.0 + math.exp(-(fmag - self.f_free) / self.f_width))

    def _advance(self, posture, a, dt, valid, vj, prior, ilow, zmin, probs, u=None, ff=None, uv=None, w=None):
        """One frame of the filter, from precomputed candidate velocities
        ``vj`` (P, 4) — columns 0–2 the candidate velocities, column 3 the
        posture heights ``posture[:, 2]`` — (None on the first or an invalid frame) and posture
        prior (P,), the index and height of the lowest point (ilow, zmin, m).
        Writes the contact probabilities into ``probs`` (P,) (left as given —
        zeros — when there are no candidates) and returns the anchor index.
        ``u`` (3, 4): the prediction's input ``ā [dt²/2, dt, 0, 0]`` per axis
        and ``ff``: the free-fall factor, when the caller has them
        precomputed (batch); computed here otherwise (``uv``: ``u[:2, V]`` as
        a list, likewise).  ``w`` (P,): optional per-point weights of the
        contact likelihoods (the two-pass re-labelling, :meth:`run`
        ``two_pass=True``; None: none).  Shared by
        :meth:`step` and :meth:`run`."""
        rec = self._record
        s, P = self._s, self._P
        if self._a_prev is None:  # first frame: nothing to predict
            self._a_prev = a
            self._floors.append(float(self.start_pos[2] + posture[:, 2].min()))
            if rec is not None:
                rec.append(np.eye(4), s, P)
                rec.post(s, P, False)
            return -1
        if self._cache_dt != dt:
            self._F, self._Q, self._Qr = self._model(dt)
            self._FT = self._F.T.copy()
            self._KFT = np.kron(self._F, self._F).T.copy()     # row-major vec(F P Fᵀ)
            self._Q16 = self._Q.reshape(16).copy()
            self._QQr16 = (self._Q + self._Qr).reshape(16)
            self._cu = np.array([0.5 * dt * dt, dt, 0.0, 0.0])
            self._cache_dt = dt
        F = self._F
        if u is None:
            u = (0.5 * (self._a_prev + a))[:, None] * self._cu
        self._a_prev = a
        if self.n_rollback:
            uh = self._uhist
            uh.append(u)
            if uv is None:
                uv = u[:2, _V].tolist()
            self._uvh.append(uv)
            self._usx += uv[0]
            self._usy += uv[1]
            if len(self._uvh) > self.n_rollback + 1:
                ux, uy = self._uvh.pop(0)
                self._usx -= ux
                self._usy -= uy
            if len(uh) > self._n_hist:
                del uh[0]
        # ---- predict: x += v dt + (ā − b) dt²/2, v += (ā − b) dt
        np.matmul(s, self._FT, out=self._s_tmp)
        np.add(self._s_tmp, u, out=s)
        P16 = self._P16
        np.matmul(P16, self._KFT, out=self._P16_tmp)
        np.add(self._P16_tmp, self._Q16 if self._t_free <= self.t_lockout else self._QQr16, out=P16)
        Ftot = F
        anchor = -1
        used = False
        if vj is not None:
            # ---- hypotheses: which point is stationary? (Eq. 5 with S = P_vv + R)
            Sv = np.add(self._Pvv, self._c_rv2, out=self._Sv)     # (3,) P_vv + r_vel²
            Y = self._Y
            if Y is None or Y.shape != vj.shape:
                self._alloc_hyp(vj.shape[0])
                Y = self._Y
            # one subtraction for the innovations ν = v_j − v (columns 0–2)
            # and the height above the floor dh = p_jz + (x_z − L) written
            # p_jz − (−(x_z − L)) (exact: the same rounding) in column 3
            (_, v0, _, _), (_, v1, _, _), (sz, v2, _, _) = s.tolist()
            fl = self._floors
            t4 = self._t4
            if len(fl) == 1:
                t4[:] = (v0, v1, v2, -(sz - fl[0]))
                np.subtract(vj, t4, out=Y)
            else:
                t4[:] = (v0, v1, v2, 0.0)
                np.subtract(vj, t4, out=Y)
                # world-height prior: the point's predicted height above the
                # nearest learned floor level (flight: feet far above the floor)
                h = sz + vj[:, 3]
                fa = np.asarray(fl)
                Y[:, 3] = h - fa[np.argmin(np.abs(h[:, None] - fa[None]), axis=1)]
            nu, dh = self._nu, self._dh                            # views of Y
            Y2 = np.multiply(Y, Y, out=self._Y2)                  # ν², dh²
            # exp(−d²/2), d² = Σ_a ν_a²/Sv_a (the −½ folded into the weights:
            # a power-of-two scaling, exact), and the world-height prior
            # exp(−½(dh/floor_sigma)²): both exponentials in one call
            E = self._E
            Lv, W = self._E0, self._E1
            np.matmul(self._nn, np.divide(-0.5, Sv, out=self._w3), out=Lv)
            np.multiply(self._dh2, self._c_fs2, out=W)
            np.exp(E, out=E)
            W += self._c_feps
            pz = posture[:, 2]
            L = prior * Lv
            L *= W
            if self.f_free is not None:
                # free fall: the pelvis's specific force |a − g| ≈ 0 means no
                # ground reaction — nothing can be planted (run, jump flights)
                L *= self._free_factor(a) if ff is None else ff
            if w is not None:
                Lu = L.copy() if self.tp_vertical else None
                L *= w        # the backward pass's contact labels (two_pass)
            np.divide(L, L + self._c_L0, out=probs)
            self._new_floor(ilow, zmin, Lv, dh, dt)
            # ---- lock management
            lock = self._lock
            released = False
            if lock >= 0 and probs[lock] < self.p_release:
                lock = -1
                released = True
            new_lock = False
            stat = (self.stat_switch is not None and lock >= 0 and self._n_cont > self.n_rollback
                    and len(self._vbh) > self.n_rollback)
            if stat:
                # stationarity switch (opt-in, replaces Listing 1 once the
                # lock-free prediction exists): against the state n_rollback
                # frames back propagated with the acceleration alone, a
                # plausible point near the lowest one that is clearly more
                # stationary than a moving anchor takes over
                hx, hy = self._vbh[0]
                cb = (self.n_rollback + 1) * dt
                ux, uy = self._uvh[-1]
                dsv = np.hypot(vj[:, 0] - (hx[0] - cb * hx[1] + self._usx - 0.5 * ux),
                               vj[:, 1] - (hy[0] - cb * hy[1] + self._usy - 0.5 * uy))
                okj = (probs >= self.p_lock) & (pz < zmin + self.stat_dz)
                i = int(np.argmin(np.where(okj, dsv, np.inf)))
                if dsv[lock] > self.stat_min and dsv[i] < dsv[lock] - self.stat_switch:
                    lock, new_lock = i, True
            elif lock >= 0 and self.lp_switch is not None:
                # Listing 1 inside the contact: a still-plausible point that
                # is now clearly lower takes over (a rolling foot: heel → ball
                # → toe), so the anchor is not dragged by a rising heel.
                # (Nothing can when even the lowest point is not lower.)
                zlim = float(pz[lock]) - self.lp_switch
                if zmin < zlim:
                    ok = (pz < zlim) & (probs >= self.p_release)
                    if ok.any():
                        i = int(np.argmin(np.where(ok, pz, np.inf)))
                        lock, new_lock = i, True
            if lock < 0:
                i = int(np.argmax(L))
                if probs[i] >= self.p_lock:
                    lock, new_lock = i, True
            if self.n_rollback:
                # slip test of the locked point against a lock-free
                # prediction: the state n_rollback frames ago propagated with
                # the acceleration alone (the lock has not dragged it); the
                # frames since the test last passed are the peel-off, undone
                # at the release (see _rollback)
                if lock >= 0 and not new_lock and self._n_locked > self.n_rollback and \
                        len(self._hist) > self.n_rollback:
                    # v − Σ b dt + Σ ā dt (the V row of the propagation;
                    # the running sum of the inputs keeps it O(1))
                    hx, hy = self._vbh[0]
                    cb = (self.n_rollback + 1) * dt
                    ux, uy = self._uvh[-1]
                    vx, vy = vj[lock, :2].tolist()
                    dvx = vx - (hx[0] - cb * hx[1] + self._usx - 0.5 * ux)   # mid-interval velocity
                    dvy = vy - (hy[0] - cb * hy[1] + self._usy - 0.5 * uy)
                    dsl = math.hypot(dvx, dvy)
                    if dsl > self.slip_v:
                        self._n_slip += 1
                    else:
                        self._n_slip = 0
                else:
                    dsl = None
                if self.slide_v is not None:
                    self._slide_test(lock, released, dsl, vj, dt)
                if released and (self._n_slip or self._n_sl):
                    if self._n_sl:
                        self._rollback(max(self._n_sl, self._n_slip), held=True)
                    else:
                        self._rollback(self._n_slip)
                if released or lock < 0:
                    self._n_slip = 0
                    self._n_sl = 0
                    self._sref = None
            if self.stat_switch is not None:
                self._n_cont = 0 if lock < 0 else (1 if released or self._lock < 0 else self._n_cont + 1)
            self._lock = lock
            self._freeze_b = self._n_sl > 0 and lock >= 0
            if lock >= 0:
                self._n_locked = 1 if new_lock else self._n_locked + 1
            else:
                self._n_locked = 0
            if lock >= 0:
                if new_lock:
                    # A := x + p_j (+ noise r_pos): a linear transition
                    T = self._I4.copy()
                    T[_A] = 0.0
                    T[_A, _X] = 1.0
                    s[:, _A] = s[:, _X] + posture[lock]
                    P[:] = T @ P @ T.T
                    P[:, _A, _A] += self.r_pos ** 2
                    Ftot = T @ F
                    if rec is not None:
                        rec.append(Ftot, s, P)
                    if self.vertical == "lock":
                        self._snap_floor(lock, prior)
                elif rec is not None:
                    rec.append(Ftot, s, P)
                if self.vertical == "lock":
                    self._scalar_update(self._H_POS, posture[lock], self.r_pos ** 2)
                else:
                    zl = self._lowest_z(zmin)
                    if zl is None:
                        self._scalar_update(self._H_POS, posture[lock, :2], self.r_pos ** 2, axes=slice(0, 2))
                    else:
                        zx, zy, _ = posture[lock].tolist()
                        self._update_lock(zx, zy, zl)
                anchor = lock
                used = True
            else:
                if rec is not None:
                    rec.append(Ftot, s, P)
                if self.group_segments:
                    seg = self._seg
                    sm = np.zeros(self._nseg)
                    np.maximum.at(sm, seg, L)
                    Lg = np.where(L >= sm[seg], L, 0.0)
                    Lsum = float(sm.sum())
                    beta = Lg / (self._L0 + Lsum)
                else:
                    Lsum = float(L.sum())
                    beta = L / (self._L0 + Lsum)
                b_contact = float(beta.sum())
                if b_contact > 1e-3:
                    self._pda_update(np.ascontiguousarray(nu), beta, b_contact, Sv)   # (beta @ nu: the contiguous layout sums as before)
                    if b_contact >= 0.5:
                        anchor = int(np.argmax(beta))
                        used = True
                        if self.vertical == "lowest" and prior[anchor] > 0.5:
                            zl = self._lowest_z(zmin)
                            if zl is not None:
                                self._scalar_update(self._H_Z, np.array([zl]), self.r_lowz ** 2, axes=slice(2, 3))
                if w is not None and Lu is not None and b_contact < 0.5 and self.vertical == "lowest":
                    # two_pass: the vertical (lowest point on the floor) as
                    # the causal filter would have measured it — the labels
                    # veto horizontal anchors, not the floor contact
                    Lus = float(Lu.sum())
                    if Lus / (self._L0 + Lus) >= 0.5 and prior[int(np.argmax(Lu))] > 0.5:
                        zl = self._lowest_z(zmin)
                        if zl is not None:
                            self._scalar_update(self._H_Z, np.array([zl]), self.r_lowz ** 2, axes=slice(2, 3))
        elif rec is not None:
            rec.append(Ftot, s, P)
        self._nsym += 1
        if self._nsym >= 8:   # Joseph updates keep P symmetric to rounding; re-symmetrise now and then
            P[...] = 0.5 * (P + P.transpose(0, 2, 1))
            self._nsym = 0
        self._t_free = 0.0 if used else self._t_free + dt
        bm = self.b_max
        if bm is not None:
            bx, by, bz = self._sb.tolist()
            if not (-bm <= bx <= bm and -bm <= by <= bm and -bm <= bz <= bm):   # (clip is a no-op otherwise)
                np.clip(s[:, _B], -bm, bm, out=s[:, _B])
        if self.n_rollback:
            self._hist.append(s.copy())
            self._vbh.append(self._svb.tolist())
            if len(self._vbh) > self.n_rollback + 1:
                del self._vbh[0]
            if len(self._hist) > self._n_hist:
                del self._hist[0]
        if rec is not None:
            rec.post(s, P, not used)
        return anchor

    def _propagate(self, m):
        """The post state of m+1 frames ago propagated to this frame with
        the acceleration inputs alone (no measurement)."""
        r = self._hist[-1 - m].copy()
        F = self._F
        for u in self._uhist[-1 - m:]:
            r = r @ F.T + u
        return r

    def _slide_test(self, lock, released, dsl, vj, dt):
        """Slide detector (opt-in, ``slide_v`` m/s).  The slip test's
        reference slides forward with its window, so after ``n_rollback``
        frames of a long slide it starts from a state the sliding lock has
        already dragged and passes again.  Here, once the locked point's
        candidate velocity differs from the lock-free prediction by more
        than ``slide_v`` (dsl, m/s), that reference is *held*: every following
        frame (across Listing-1 switches) the locked point is tested against
        the state before the slide propagated with the acceleration alone,
        for at most ``n_slide`` frames.  While it slides the anchor does not
        teach the bias; at the release the slide is undone
        (:meth:`_rollback`)."""
        if lock < 0 or released:
            return
        sref = self._sref
        if sref is not None:
            ux, uy = self._uvh[-1]
            sref[2] += ux
            sref[3] += uy
            sref[4] += 1
            hx, hy, sx, sy, n = sref
            cb = n * dt
            vx, vy = vj[lock, :2].tolist()
            d = math.hypot(vx - (hx[0] - cb * hx[1] + sx - 0.5 * ux), vy - (hy[0] - cb * hy[1] + sy - 0.5 * uy))
            if d > self.slide_v and self._n_sl < self.n_slide:
                self._n_sl += 1
            else:
                self._n_sl = 0
                self._sref = None
        elif dsl is not None and dsl > self.slide_v:
            hx, hy = self._vbh[0]
            self._sref = [hx, hy, self._usx, self._usy, self.n_rollback + 1]
            self._n_sl = 1

    def _rollback(self, m, held=False):
        """At a lock's release after m frames that failed the slip test: those
        frames are where the anchor peeled off (a toe rolling and lifting)
        and dragged the pelvis; the state from before them is propagated
        again with the acceleration alone, replacing the dragged position
        and velocity (all three axes; bias, anchor and covariance kept).
        At most ``n_rollback`` frames, or the whole held slide (``held``,
        ``slide_v``: up to ``n_slide`` frames)."""
        m = min(m, len(self._hist) - 1) if held else min(m, self._n_locked - 1, self.n_rollback, len(self._hist) - 1)
        if m <= 0:
            return
        r = self._propagate(m)
        self._s[:, _X] = r[:, _X]
        self._s[:, _V] = r[:, _V]

    def _pda_update(self, nu, beta, b_contact, Sv):
        """PDA velocity update: combined innovation Σβ_j ν_j; covariance
        ``β0 P⁻ + (1 − β0) P_c + K (Σβ_j ν_j² − ν²) K^T`` with P_c in Joseph
        form (a convex combination of SPD matrices plus a PSD spread)."""
        s, P = self._s, self._P
        Ph = P[:, :, _V]                                  # (3, 4)
        K = Ph / Sv[:, None]
        if self.pda_bias_min is not None and b_contact < self.pda_bias_min:
            K[:, _B] = 0.0        # a doubtful contact does not teach the bias
        nu_c = beta @ nu                                  # (3,)
        s += K * nu_c[:, None]
        spread = beta @ (nu * nu) - nu_c * nu_c           # (3,)
        IKH = self._I4 - K[:, :, None] * self._H_VEL[None, None, :]
        r2 = self.r_vel ** 2
        KK = K[:, :, None] * K[:, None, :]
        Pc = IKH @ P @ IKH.transpose(0, 2, 1) + r2 * KK
        Pn = (1.0 - b_contact) * P + b_contact * Pc + np.maximum(spread, 0.0)[:, None, None] * KK
        P[:] = 0.5 * (Pn + Pn.transpose(0, 2, 1))

    _H_Z = np.array([1.0, 0.0, 0.0, 0.0])

    def _lowest_z(self, zmin):
        """Vertical from the posture while in contact: the body's lowest
        point is on the nearest learned floor level (Listing 1's
        ``aPos.height = 0`` as a measurement): ``x_z = L − min_j p_jz``
        (noise ``r_lowz``).  ``None`` when the nearest level is further than
        ``max(floor_tol, floor_gate·σ_z)`` (a new level is being learned)."""
        h = self._s.item(2, _X) + zmin
        fl = self._floors
        L = fl[0] if len(fl) == 1 else min(fl, key=lambda f: abs(h - f))
        gate = self.floor_gate * math.sqrt(self._P.item(2, _X, _X) + self.r_lowz ** 2)
        if gate < self.floor_tol:
            gate = self.floor_tol
        return L - zmin if abs(h - L) <= gate else None

    def _new_floor(self, i, zmin, Lv, dh, dt):
        """Learn a floor level where the lowest point has looked stationary
        (velocity evidence alone, ``exp(−d²/2) > 0.5``) for ``t_newfloor``
        seconds while far (> floor_tol) from every known level."""
        if Lv.item(i) > 0.5 and abs(dh.item(i)) > self.floor_tol:
            self._t_still += dt
            if self._t_still >= self.t_newfloor and len(self._floors) < self.max_floors:
                self._floors.append(float(self._s[2, _X]) + zmin)
                self._t_still = 0.0
        else:
            self._t_still = 0.0

    def _snap_floor(self, lock, prior):
        """``vertical="lock"`` at touchdown: snap the anchor height to the
        nearest floor level within ``floor_tol`` (noise ``r_floor``)."""
        h = float(self._s[2, _A])
        floors = self._floors
        if floors:
            dist = [abs(h - f) for f in floors]
            i = int(np.argmin(dist))
            if dist[i] <= self.floor_tol:
                self._scalar_update(self._H_FLOOR, np.array([floors[i]]), self.r_floor ** 2, axes=slice(2, 3))

    # -------------------------------------------------------------- run
    def run(self, posture, acc_world, dt=None, truth_vel=None, valid=None, smooth=False, two_pass=None,
            lock_w=None, fixed_label=None) -> TrackResult:
        """Batch: the recursion of :meth:`step` over precomputed candidate
        velocities and priors.  ``smooth=True`` adds the RTS backward pass
        (offline; ``info["pos_filtered"]`` keeps the causal path).
        ``two_pass=True`` (None: the constructor's ``two_pass``): the offline
        contact re-labelling of :meth:`_run_two_pass` (uses the future; not
        causal; :meth:`step` is always causal).  ``fixed_label=True`` (None:
        the constructor's): the fixed-label smoother instead
        (:func:`core.trackers.fixed_label.fixed_label_run`; offline, before
        ``two_pass`` and ``smooth``).  ``lock_w``
        (N, P): optional per-frame, per-point weights of the contact
        likelihoods (1: as the causal filter; 0: never a contact)."""
        if self.fixed_label if fixed_label is None else fixed_label:
            from .fixed_label import fixed_label_run

            return fixed_label_run(self, posture, acc_world, dt, valid)
        dt = self.dt if dt is None else float(dt)
        p, acc = _check_arrays(posture, acc_world, self.n_points, valid, self.dt)
        n, npts = p.shape[:2]
        valid = np.ones(n, bool) if valid is None else np.asarray(valid, bool).reshape(n)
        if self.two_pass if two_pass is None else two_pass:
            return self._run_two_pass(p, acc, dt, valid, smooth)
        self.reset()
        if n == 0:
            return TrackResult(np.zeros((0, 3)), np.zeros((0, npts)), np.zeros(0, np.int64), {})
        # candidate velocities with gaps over invalid frames (as step does)
        idx = np.where(valid, np.arange(n), -1)
        idx[0] = 0
        last = np.maximum.accumulate(idx)                     # last valid frame ≤ k
        prev_valid = np.empty(n, np.int64)
        prev_valid[0] = 0
        prev_valid[1:] = last[:-1]
        gap = (np.arange(n) - prev_valid) * dt
        gap[0] = dt
        vj = np.empty((n, npts, 4))       # [v_j | p_jz] per frame (see _advance)
        vj[:, :, :3] = -(p - p[prev_valid]) / gap[:, None, None]
        vj[:, :, 3] = p[:, :, 2]
        z = p[:, :, 2]
        ilow = z.argmin(axis=1)
        zmin = z[np.arange(n), ilow]
        prior = np.exp(-(z - zmin[:, None]) / self.height_scale)
        ilow_l, zmin_l = ilow.tolist(), zmin.tolist()
        valid_l = valid.tolist()
        # the prediction's input ā [dt²/2, dt, 0, 0] per axis (as _advance
        # computes it) and the free-fall factor, for every frame
        cu = np.array([0.5 * dt * dt, dt, 0.0, 0.0])
        u = np.empty((n, 3, 4))
        u[1:] = (0.5 * (acc[:-1] + acc[1:]))[:, :, None] * cu
        u[0] = 0.0   # (frame 0 predicts nothing)
        uv_l = u[:, :2, _V].tolist()
        if self.f_free is not None:
            fz = acc[:, 2] + _G
            fmag = np.sqrt(acc[:, 0] * acc[:, 0] + acc[:, 1] * acc[:, 1] + fz * fz)
            exp = math.exp   # the same libm exp as _free_factor (bit-identical to step)
            ff_l = [1.0 / (1.0 + exp(x)) for x in (-(fmag - self.f_free) / self.f_width).tolist()]
        else:
            ff_l = [None] * n
        rec = _Record(n) if smooth else None
        self._record = rec
        states = np.empty((n, 3, 4))
        probs = np.zeros((n, npts))
        anchor_l = [0] * n
        locked_l = [False] * n
        try:
            st = self._s
            adv = self._advance
            p_l, acc_l, vj_l, prior_l, probs_l, u_l = list(p), list(acc), list(vj), list(prior), list(probs), list(u)
            vj_l[0] = None
            w_l = [None] * n if lock_w is None else \
                list(np.ascontiguousarray(np.broadcast_to(np.asarray(lock_w, float), (n, npts))))
            for k in range(n):
                v_k = vj_l[k] if valid_l[k] else None
                anchor_l[k] = adv(p_l[k], acc_l[k], dt, valid_l[k], v_k, prior_l[k], ilow_l[k], zmin_l[k],
                                  probs_l[k], u_l[k], ff_l[k], uv_l[k], w_l[k])
                states[k] = st
                locked_l[k] = self._lock >= 0
        finally:
            self._record = None
        anchor = np.array(anchor_l, np.int64)
        locked = np.array(locked_l, bool)
        pos = states[:, :, _X].copy()
        vel = states[:, :, _V].copy()
        bias = states[:, :, _B].copy()
        rejected = anchor < 0
        rejected[0] = False
        if valid[-1]:
            self._prev, self._gap = p[-1].copy(), 0.0
        else:
            self._prev, self._gap = p[last[-1]].copy(), (n - 1 - last[-1]) * dt
        self.k = n
        info = {"vel": vel, "bias": bias, "rejected": rejected, "locked": locked,
                "floors": list(self._floors)}
        if smooth:
            info["pos_filtered"] = pos
            xs = rec.smooth()
            pos = xs[:, :, _X].copy()
            info["vel_filtered"] = vel
            info["vel"] = xs[:, :, _V].copy()
        return TrackResult(pos, probs, anchor, info)

    def _run_two_pass(self, p, acc, dt, valid, smooth):
        """Offline contact re-labelling with the future (batch only).

        1. The causal filter forwards (:meth:`run`), for its end state.
        2. The same filter on the time-reversed take, started at the forward
           pass's end: posture ``p[::-1]`` (so every candidate velocity
           ``v_j = −Δp_j/dt`` negates, as the pelvis velocity does),
           acceleration ``a[::-1]`` (a second derivative keeps its sign under
           t → −t; the trapezoid input ``ā = (a_{k−1} + a_k)/2`` is
           symmetric), start ``x = x_N``, ``v = −v_N`` with the forward
           pass's final velocity uncertainty.  Its contact probability of
           point j at reversed frame m is about the forward interval
           (k, k+1), k = N−1−m, so it is shifted one frame to the forward
           pass's interval (k−1, k).
        3. A final forward pass in which each point's contact likelihood
           (``L_j`` of :meth:`_advance`) is multiplied by
           ``w_j = max(min(q_j / tp_tau, 1), tp_w_min)``, q_j the backward
           pass's probability: a point the future agrees on (q ≥ tp_tau)
           keeps the causal weight, one it rejects is vetoed — a point
           locks only where the past *and* the future say it is stationary
           (the backward pass enters a landing from the planted side, a
           slide from its other end).  The vertical is exempt
           (``tp_vertical``): where the vetoed PDA mass falls under ½ the
           lowest point is still put on the floor when the unweighted
           likelihoods would have done it (without this a vetoed stance
           lets x_z drift, and the world-height prior then rejects every
           later contact).  Frames whose backward interval had no
           candidates (a dropout) get weight 1.  ``smooth`` then adds the
           RTS pass over this pass.

        ``info``: as :meth:`run`, plus ``pos_causal`` (N, 3) the causal
        forward path, ``prob_forward`` / ``prob_backward`` (N, P) the two
        passes' contact probabilities on the forward frames.  Costs three
        filter passes (the RTS smoother a fourth, vectorised)."""
        n = len(p)
        if n < 3:
            return self.run(p, acc, dt, valid=valid, smooth=smooth, two_pass=False, fixed_label=False)
        fwd = self.run(p, acc, dt, valid=valid, two_pass=False, fixed_label=False)
        sp, sv, sv0 = self.start_pos.copy(), self.start_vel.copy(), self.sigma_vel0
        try:
            self.sigma_vel0 = max(sv0, math.sqrt(float(self._P[:, _V, _V].max())))
            self.start_pos = fwd.pos[-1].copy()
            self.start_vel = -fwd.info["vel"][-1]
            bwd = self.run(p[::-1], acc[::-1], dt, valid=valid[::-1], two_pass=False, fixed_label=False)
        finally:
            self.start_pos, self.start_vel, self.sigma_vel0 = sp, sv, sv0
        q_rev = bwd.contact_prob[::-1]             # q_rev[k]: forward interval (k, k+1)
        q = np.ones_like(q_rev)
        q[1:] = q_rev[:-1]
        q[1:][~valid[:-1]] = 1.0                   # no backward candidates there (dropout)
        w = np.minimum(q / self.tp_tau, 1.0) if self.tp_tau > 0 else q
        w = np.maximum(w, self.tp_w_min) if self.tp_w_min > 0 else w
        res = self.run(p, acc, dt, valid=valid, smooth=smooth, two_pass=False, lock_w=w, fixed_label=False)
        res.info["pos_causal"] = fwd.pos
        res.info["prob_forward"] = fwd.contact_prob
        res.info["prob_backward"] = q
        return res


class _Record:
    """Storage of the forward pass for the Rauch–Tung–Striebel smoother."""

    def __init__(self, n):
        self.F = np.empty((n, 4, 4))
        self.xm = np.empty((n, 3, 4))
        self.Pm = np.empty((n, 3, 4, 4))
        self.x = np.empty((n, 3, 4))
        self.P = np.empty((n, 3, 4, 4))
        self.k = 0

    def append(self, F, s, P):
        """Transition into frame k and the a-priori state (before updates);
        every frame's append is followed by its :meth:`post`."""
        k = self.k
        self.F[k] = F
        self.xm[k] = s
        self.Pm[k] = P

    def post(self, s, P, _rejected):
        k = self.k
        self.x[k] = s
        self.P[k] = P
        self.k = k + 1

    def smooth(self):
        """RTS: ``G_k = P_k F_{k+1}ᵀ (P⁻_{k+1})⁻¹``,
        ``x^s_k = x_k + G_k (x^s_{k+1} − x⁻_{k+1})``."""
        n = self.k
        if n <= 1:
            return self.x[:n].copy()
        x, P, xm, Pm, F = self.x[:n], self.P[:n], self.xm[:n], self.Pm[:n], self.F[:n]
        FP = np.einsum("kij,kajl->kail", F[1:], P[:-1])            # F_{k+1} P_k  (n-1, 3, 4, 4)
        GT = np.linalg.solve(Pm[1:], FP)                           # (P⁻)⁻¹ F P = Gᵀ
        G = np.swapaxes(GT, -1, -2)
        xs = np.empty_like(x)
        xs[-1] = x[-1]
        d = np.empty((3, 4))
        e = np.empty((3, 4))
        einsum, subtract, add = np.einsum, np.subtract, np.add
        for k in range(n - 2, -1, -1):
            subtract(xs[k + 1], xm[k + 1], out=d)
            einsum("aij,aj->ai", G[k], d, out=e)
            add(x[k], e, out=xs[k])
        return xs

"""Per-unit accelerometer offsets learned on the body, through the joints.

Model (world Z-up, metres, seconds; sensor frames for the offsets).  Unit
``s`` of a rigid-segment chain sits at ``x + u_s`` (``x`` the pelvis
origin, ``u_s`` from the posture and the lever arm:
:func:`core.trackers.body_inputs.unit_positions`), so its acceleration is
``a_s = ẍ + ü_s`` for any motion of the chain: the joints tie the units
together (adjacent segments share their joint centre) and

    r_s = a_s − ü_s = ẍ          the same vector for every unit in a frame.

With a constant offset ``b_s`` (sensor frame, m/s²) on the specific force
``f_s`` it measures, its world acceleration is
``a_s,meas = R_s (f_s + b_s) + g`` (``R_s`` the device orientation,
``g = (0, 0, −9.80665)``), so per frame ``n``

    r_s,meas(n) = c(n) + R_s(n) b_s + noise,     c(n) = ẍ(n) unknown,

linear in the 3 K offsets once the common ``c(n)`` is eliminated
(subtracting the frame's mean over its units is the least-squares
elimination).  The offsets are observable when the units' orientations vary
relative to each other over the recording.  ``ü_s`` from the posture's
second difference is noisy; both sides of the linear equation are passed
through the same zero-phase low-pass (a linear filter commutes with the
linear model), which keeps the slow part where the offsets live.

:func:`estimate_offsets` solves the normal equations, accumulated over
frames with numpy (no per-frame loop), for every unit at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat as Q

G0 = 9.80665
GRAVITY = np.array([0.0, 0.0, -G0])

#: Default low-pass cut-off (Hz) applied to both sides of the equation.
DEFAULT_CUTOFF_HZ = 1.0
#: Least relative-orientation excitation (:attr:`OffsetFit.excitation`,
#: dimensionless) below which a unit's offset is reported unobservable: its
#: orientation relative to the others barely changed.
MIN_EXCITATION = 0.02


@dataclass
class OffsetFit:
    """Result of :func:`estimate_offsets`.

    offsets (K, 3) m/s², sensor frames; excitation (K,) the smallest
    eigenvalue of each unit's block of the normal matrix per used frame
    with every other unit's offset marginalised (the inverse of its block
    of the covariance ``H⁻¹``), per used frame: 0 when the offset is
    unobservable along some axis, up to ``1 − 1/K`` when the unit's
    orientation relative to the others spans every direction;
    residual_rms m/s² of the low-passed equation after the fit;
    n_frames used; cutoff_hz; matrix (K, 3, 3) the correction
    ``f = matrix @ (y − offset)`` (identity unless the scale was fitted).
    """

    offsets: np.ndarray
    excitation: np.ndarray
    residual_rms: float
    n_frames: int
    cutoff_hz: float
    matrix: np.ndarray | None = None


def lowpass(x, rate, cutoff):
    """Zero-phase 2nd-order Butterworth low-pass along axis 0 (``filtfilt``)."""
    from scipy.signal import butter, filtfilt

    b, a = butter(2, float(cutoff) / (0.5 * float(rate)))
    return filtfilt(b, a, x, axis=0, padtype="odd", padlen=min(len(x) - 1, 3 * int(rate / cutoff)))


def second_difference(u, rate):
    """(N, …) central second difference × rate² (ends copied from their
    neighbours): ``ü`` of positions sampled at ``rate`` Hz."""
    u = np.asarray(u, float)
    d = np.empty_like(u)
    d[1:-1] = (u[2:] - 2.0 * u[1:-1] + u[:-2]) * rate * rate
    d[0], d[-1] = d[1], d[-2]
    return d


def tilt_absorbed(R, rate, tau):
    """The part of an offset's world image ``R b`` that a tilt filter
    absorbs into its orientation: ``P_h LP_τ(R)`` (N, K, 3, 3), ``P_h`` the
    projection on the horizontal world axes and ``LP_τ`` the causal
    second-order Butterworth of time constant ``tau`` s (cut-off
    ``√2 / (2π τ)``) with which :class:`core.orientation_filter.OrientationFilter`
    low-passes the specific force in its almost-inertial frame (its
    ``tau_acc``; started in steady state at the first frame).

    Why: the filter turns its estimate until the low-passed measured force
    ``LP_τ(R (f + b))`` points up; the true ``LP_τ(R f)`` does (gravity), so
    the fused orientation ``R̂ ≈ (I + [δ]×) R`` is tilted by ``δ`` with
    ``δ × g ẑ = −P_h LP_τ(R b)``, and to first order
    ``R̂ (f + b) = R f + R b − P_h LP_τ(R b)``: the world acceleration a
    fused unit delivers carries its offset only through
    ``R − P_h LP_τ(R)`` — the vertical part and the horizontal part faster
    than the filter."""
    from scipy.signal import lfilter, lfilter_zi

    fc = np.sqrt(2.0) / (2.0 * np.pi * float(tau))
    C = np.tan(np.pi * fc / float(rate))
    D = C * C + np.sqrt(2.0) * C + 1.0
    b = np.array([1.0, 2.0, 1.0]) * C * C / D
    a = np.array([1.0, 2.0 * (C * C - 1.0) / D, (1.0 - np.sqrt(2.0) * C + C * C) / D])
    N = len(R)
    x = R.reshape(N, -1)
    lp, _ = lfilter(b, a, x, axis=0, zi=lfilter_zi(b, a)[:, None] * x[:1])
    out = np.zeros_like(R)
    out[..., :2, :] = lp.reshape(R.shape)[..., :2, :]
    return out


def equation_terms(q_dev, f, unit_pos, rate, cutoff=DEFAULT_CUTOFF_HZ, highpass=None, tilt_tau=None,
                   scale=False, horizontal_highpass=None):
    """The low-passed two sides of ``r_s = c + X_s p_s``: ``r`` (N, K, 3)
    m/s² and the regressor ``X`` (N, K, 3, P) from device quaternions
    ``q_dev`` (N, K, 4) (sensor → world), specific forces ``f`` (N, K, 3)
    m/s² sensor frames and unit positions ``unit_pos`` (N, K, 3) m relative
    to any point common to all units (the pelvis origin).

    Parameters ``p_s``: the offset ``b_s`` (P = 3, ``X = R``); with
    ``scale`` also the nine elements of ``E_s = K_s − I`` (row-major; P =
    12), the model ``f_meas = K f + b`` linearised as
    ``R f_meas ≈ R f + R E f_meas + R b``.  ``highpass`` (Hz, optional):
    also remove what is slower than this from both sides (a band-pass).
    ``tilt_tau`` (s, optional): the orientations come from a tilt filter
    with that accelerometer time constant, which absorbs part of each
    error (:func:`tilt_absorbed`); the regressor is ``X − P_h LP_τ(X)``."""
    R = Q.to_matrix(Q.normalize(q_dev))
    f = np.asarray(f, float)
    a = np.einsum("nkij,nkj->nki", R, f) + GRAVITY
    r = a - second_difference(unit_pos, rate)
    X = R
    if scale:
        X = np.concatenate([R, (R[..., :, :, None] * f[..., None, None, :]).reshape(R.shape[:2] + (3, 9))], axis=-1)
    if tilt_tau:
        X = X - tilt_absorbed(X, rate, tilt_tau)
    if cutoff is None:
        return r, X
    N, K, _, P = X.shape
    Xf = X.reshape(N, K * 3 * P)
    r, Xf = lowpass(r, rate, cutoff), lowpass(Xf, rate, cutoff)
    if highpass:
        r, Xf = r - lowpass(r, rate, highpass), Xf - lowpass(Xf, rate, highpass)
    X = Xf.reshape(N, K, 3, P)
    if horizontal_highpass:
        r, X = r.copy(), X.copy()
        r[..., :2] -= lowpass(r[..., :2], rate, horizontal_highpass)
        X[..., :2, :] -= lowpass(X[..., :2, :].reshape(N, -1), rate, horizontal_highpass).reshape(N, K, 2, P)
    return r, X


def estimate_offsets(q_dev, f, unit_pos, rate, ok=None, cutoff=DEFAULT_CUTOFF_HZ, trim_s=1.0,
                     ridge=1e-6, highpass=None, tilt_tau=None, scale=False, horizontal_weight=1.0,
                     horizontal_highpass=None) -> OffsetFit:
    """Least-squares offsets ``b_s`` (K, 3), m/s², sensor frames, of K ≥ 2
    units tied by a rigid chain (module docstring); with ``scale`` also
    each unit's scale / cross-axis matrix (:attr:`OffsetFit.matrix`).

    q_dev (N, K, 4), f (N, K, 3), unit_pos (N, K, 3), ``tilt_tau``: see
    :func:`equation_terms`; ``rate`` Hz; ``ok`` (N, K) bool frames to use
    (default all; a frame is used for the units it marks, after the
    low-pass, which runs over every frame — fill gaps beforehand);
    ``cutoff`` Hz (None: no low-pass); ``trim_s`` seconds dropped at each
    end (the filter's and the second difference's edges); ``ridge``: a
    relative Tikhonov term for numerical stability only (it pulls
    unobservable directions to zero).  Raises ValueError for too few frames.
    """
    r, X = equation_terms(q_dev, f, unit_pos, rate, cutoff, highpass, tilt_tau, scale, horizontal_highpass)
    if horizontal_weight != 1.0:
        r, X = r.copy(), X.copy()
        r[..., :2] *= horizontal_weight
        X[..., :2, :] *= horizontal_weight
    N, K, _, P = X.shape
    w = np.ones((N, K)) if ok is None else np.asarray(ok, float).reshape(N, K).copy()
    trim = int(round(trim_s * rate))
    w[:trim] = 0.0
    w[N - trim:] = 0.0
    w[w.sum(axis=1) < 2] = 0.0                  # a frame needs two units to compare
    used = w.sum(axis=1) > 0
    if used.sum() < 2:
        raise ValueError(f"{int(used.sum())} usable frames; the fit needs a recording of at least {2 * trim_s + 1:g} s "
                         "with two or more units")
    r, X, w = r[used], X[used], w[used]
    Kn = w.sum(axis=1)                         # units per frame
    # normal equations of Σ_n Σ_s w_ns |r_s − X_s p_s − c_n|² with c_n eliminated:
    # H[s,t] = Σ_n w_ns δ_st X_sᵀX_s − w_ns w_nt / K_n X_sᵀX_t,  g[s] = Σ_n w_ns X_sᵀ (r_s − r̄_n)
    wn = w / Kn[:, None]
    Xw = X * w[..., None, None]
    XtX = np.einsum("nsji,nsjk->sik", Xw, X)
    H = -np.einsum("nsji,ntjk->sitk", Xw, X * wn[..., None, None])
    for s in range(K):                        # K diagonal blocks
        H[s, :, s, :] += XtX[s]
    H = H.reshape(P * K, P * K)
    rbar = np.einsum("ns,nsi->ni", wn, r)
    gvec = np.einsum("nsji,nsj->si", Xw, r - rbar[:, None]).reshape(P * K)
    lam = ridge * np.trace(H) / (P * K)
    Hinv = np.linalg.inv(H + lam * np.eye(P * K))
    p = (Hinv @ gvec).reshape(K, P)
    # fit quality and per-unit excitation
    e = r - np.einsum("nsij,sj->nsi", X, p)
    e = e - np.einsum("ns,nsi->ni", wn, e)[:, None]
    res = float(np.sqrt(np.sum(w[..., None] * e * e) / max(3 * w.sum(), 1)))
    nper = np.maximum(w.sum(axis=0), 1.0)
    # information on b_s with every other parameter marginalised: the inverse
    # of the covariance block (H⁻¹)_ss of the offset, per frame the unit was used in
    cov = np.stack([Hinv.reshape(K, P, K, P)[s, :3, s, :3] for s in range(K)])
    exc = 1.0 / (np.linalg.eigvalsh(cov)[:, -1] * nper)
    mat = np.tile(np.eye(3), (K, 1, 1)) if not scale else np.linalg.inv(np.eye(3) + p[:, 3:].reshape(K, 3, 3))
    return OffsetFit(offsets=p[:, :3], excitation=exc, residual_rms=res, n_frames=int(used.sum()),
                     cutoff_hz=float(cutoff) if cutoff is not None else float("nan"), matrix=mat)

"""Hand-made analytic scenarios for the tracker tests (no simulator needed).

Each returns a dict with ``posture`` (N, P, 3) pelvis-relative points in
world axes (m), ``acc`` (N, 3) true pelvis acceleration (m/s², gravity
removed), ``pos``/``vel`` (N, 3) true pelvis position/velocity, ``dt`` (s),
``body`` (the built-in model) and ``contacts`` (N, P) bool — built from
closed-form trajectories, independent of the code under test.
"""

from __future__ import annotations

import numpy as np

from core import quat as Q
from core.body import BodyModel

G = 9.80665


def _smoothstep(u):
    """Quintic smoothstep on [0, 1] and its first two derivatives."""
    u = np.clip(u, 0.0, 1.0)
    s = u ** 3 * (10 - 15 * u + 6 * u * u)
    ds = 30 * u * u * (1 - u) ** 2
    dds = 60 * u * (1 - u) * (1 - 2 * u)
    return s, ds, dds


def planted_rotation(rate=64.0, duration=4.0, point="toe_l"):
    """The whole body rotates rigidly about a planted point.

    Orientation R(t) = R_x(θ(t)) R_y(φ(t)) (forward tilt and side roll, so
    the planted toe is the unique lowest point); the pelvis is
    ``W − R(t) r_point`` with W fixed, so the point never moves in the world.
    Velocities/accelerations by central differences of the closed form
    (h = 1e-4 s, error ~1e-7 m/s²).
    """
    body = BodyModel.builtin()
    rest = body.rest_points()
    j = body.point_index(point)
    W = np.array([0.3, -0.2, 0.0])

    def orient(t):
        th = 0.25 + 0.15 * np.sin(2 * np.pi * 0.5 * t)
        ph = 0.06 + 0.03 * np.sin(2 * np.pi * 0.3 * t + 0.4)
        qx = Q.from_axis_angle([1, 0, 0], th)
        qy = Q.from_axis_angle([0, 1, 0], ph)
        return Q.mul(qx, qy)

    def pelvis(t):
        return W - Q.rotate(orient(t), np.broadcast_to(rest[j], t.shape + (3,)))

    t = np.arange(int(round(duration * rate)) + 1) / rate
    h = 1e-4
    pos = pelvis(t)
    vel = (pelvis(t + h) - pelvis(t - h)) / (2 * h)
    acc = (pelvis(t + h) - 2 * pos + pelvis(t - h)) / (h * h)
    q = orient(t)
    posture = Q.rotate(q[:, None, :], rest[None])
    contacts = np.zeros(posture.shape[:2], bool)
    contacts[:, j] = True
    return dict(posture=posture, acc=acc, pos=pos, vel=vel, dt=1.0 / rate, body=body,
                contacts=contacts, times=t, point=j)


def _foot_mask(body):
    names = body.point_names
    return np.array([n in ("heel_l", "ball_l", "toe_l", "joint:foot_l", "heel_r", "ball_r", "toe_r",
                           "joint:foot_r") for n in names])


def ballistic_jump(rate=64.0, t_stand=0.5, t_push=0.4, v0=(1.2, 0.3, 2.2), t_land=0.5, t_after=0.6):
    """Stand, push off, fly ballistically, land at the take-off height, stop.

    Stance phases: the foot points stay fixed in the world while the pelvis
    accelerates (posture = footprint − pelvis).  Flight: the posture is
    frozen and the pelvis follows ``x1 + v0 τ + g τ²/2`` until it is back at
    the take-off height (τ_f = 2 v0z / g).  Landing: the feet plant where
    they arrived and the pelvis decelerates to rest with a quintic profile.
    """
    body = BodyModel.builtin()
    rest = body.rest_points()
    feet = _foot_mask(body)
    v0 = np.asarray(v0, float)
    g = np.array([0.0, 0.0, -G])
    tf = 2 * v0[2] / G
    T1, T2, T3 = t_stand, t_stand + t_push, t_stand + t_push + tf
    T4 = T3 + t_land
    n = int(round((T4 + t_after) * rate)) + 1
    t = np.arange(n) / rate
    x0 = np.array([0.0, 0.0, -rest[:, 2].min()])  # lowest point on z = 0
    # push: v = v0 s(u), u = (t − T1)/t_push
    pos = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    for k, tk in enumerate(t):
        if tk < T1:
            pos[k] = x0
        elif tk < T2:
            u = (tk - T1) / t_push
            # v = v0 s(u): x = x0 + v0 t_push ∫s
            s, ds, _ = _smoothstep(u)
            S = u ** 4 * (2.5 - 3 * u + u * u) if u <= 1 else 0.0   # ∫0^u s
            pos[k] = x0 + v0 * t_push * S
            vel[k] = v0 * s
            acc[k] = v0 * ds / t_push
        elif tk < T3:
            tau = tk - T2
            x1 = x0 + v0 * t_push * 0.5
            pos[k] = x1 + v0 * tau + 0.5 * g * tau * tau
            vel[k] = v0 + g * tau
            acc[k] = g
        elif tk < T4:
            tau = tk - T3
            x1 = x0 + v0 * t_push * 0.5
            x3 = x1 + v0 * tf + 0.5 * g * tf * tf
            vl = v0 + g * tf
            u = tau / t_land
            s, ds, _ = _smoothstep(u)
            S = u ** 4 * (2.5 - 3 * u + u * u)
            pos[k] = x3 + vl * t_land * (u - S)
            vel[k] = vl * (1 - s)
            acc[k] = -vl * ds / t_land
        else:
            x1 = x0 + v0 * t_push * 0.5
            x3 = x1 + v0 * tf + 0.5 * g * tf * tf
            vl = v0 + g * tf
            pos[k] = x3 + vl * t_land * 0.5
    posture = np.repeat(rest[None], n, axis=0)
    stance1 = t < T2
    flight = (t >= T2) & (t < T3)
    stance2 = t >= T3
    # footprints in the world
    W1 = x0 + rest[feet]
    pf = posture[:, feet]
    pf[stance1] = W1[None] - pos[stance1][:, None]
    # the take-off relative pose at T2, held through the flight
    x_T2 = x0 + v0 * t_push * 0.5
    p_take = W1 - x_T2
    pf[flight] = p_take[None]
    x_T3 = x_T2 + v0 * tf + 0.5 * g * tf * tf
    W2 = x_T3 + p_take
    pf[stance2] = W2[None] - pos[stance2][:, None]
    posture[:, feet] = pf
    contacts = np.zeros(posture.shape[:2], bool)
    contacts[~flight] = feet
    return dict(posture=posture, acc=acc, pos=pos, vel=vel, dt=1.0 / rate, body=body,
                contacts=contacts, times=t, flight=flight)


def two_foot_walk(rate=64.0, duration=20.0, speed=1.2, period=1.0, duty=0.6, lift=0.08, step_at=None,
                  step_h=0.0, step_w=1.2):
    """A stylised walk: feet alternate between fixed footprints and swings.

    Pelvis: ``x = speed t``, y = 0.03 sin(π t/period), z = z0 + 0.02 cos(4π t/period)
    (closed form, so velocity/acceleration are exact).  Each foot is planted
    for ``duty`` of the period; during its swing it moves to the next
    footprint with a quintic profile and a ``lift`` (m) arc.  Other points
    keep their rest offsets.  Starts from an exactly known velocity (the
    test passes ``start_vel`` only to Int).

    ``step_at`` (m, x): footprints at or beyond it are ``step_h`` (m) higher
    (a platform); the pelvis rises by ``step_h`` over ``step_w`` m of travel
    centred on ``step_at`` (quintic, so the acceleration stays analytic).
    """
    body = BodyModel.builtin()
    rest = body.rest_points()
    names = body.point_names
    n = int(round(duration * rate)) + 1
    t = np.arange(n) / rate
    w = np.pi / period
    z0 = -rest[:, 2].min() - 0.02
    pos = np.stack([speed * t, 0.03 * np.sin(w * t), z0 + 0.02 * np.cos(4 * w * t)], 1)
    vel = np.stack([np.full(n, speed), 0.03 * w * np.cos(w * t), -0.08 * w * np.sin(4 * w * t)], 1)
    acc = np.stack([np.zeros(n), -0.03 * w * w * np.sin(w * t), -0.32 * w * w * np.cos(4 * w * t)], 1)
    if step_at is not None:
        ss, ds, dds = _smoothstep((speed * t - step_at + 0.5 * step_w) / step_w)
        pos[:, 2] += step_h * ss
        vel[:, 2] += step_h * ds * speed / step_w
        acc[:, 2] += step_h * dds * (speed / step_w) ** 2
    posture = np.repeat(rest[None], n, axis=0)
    contacts = np.zeros(posture.shape[:2], bool)
    step = speed * period  # each foot advances this much per period
    for side, phase in (("l", 0.0), ("r", 0.5)):
        idx = [names.index(f"{p}_{side}") for p in ("heel", "ball", "toe")] + [names.index(f"joint:foot_{side}")]
        idx = np.array(idx)
        # cycle time of this foot: stance on [0, duty), swing on [duty, 1)
        c = (t / period + phase) % 1.0
        cyc = np.floor(t / period + phase)
        # footprint i is at x = step * i (+ rest offset x), relative to world
        base = rest[idx] + np.array([0.0, 0.0, z0])        # rest points at pelvis x=0
        foot_x = np.where(c < duty, step * (cyc + 0.5 * duty) - step * phase,
                          0.0)
        u = np.clip((c - duty) / (1 - duty), 0, 1)
        s, _, _ = _smoothstep(u)
        swing_x = step * (cyc + 0.5 * duty) - step * phase + step * s
        fx = np.where(c < duty, foot_x, swing_x)
        fz = np.where(c < duty, 0.0, lift * np.sin(np.pi * u))
        if step_at is not None:
            # footprint heights: the platform from step_at on
            x_from = step * (cyc + 0.5 * duty) - step * phase + rest[idx[0], 0] * 0
            z_from = np.where(x_from >= step_at, step_h, 0.0)
            z_to = np.where(x_from + step >= step_at, step_h, 0.0)
            fz = fz + np.where(c < duty, z_from, z_from + (z_to - z_from) * s)
        world = base[None] + np.stack([fx, np.zeros(n), fz], 1)[:, None, :]
        posture[:, idx] = world - pos[:, None, :]
        contacts[:, idx] = (c < duty)[:, None]
    return dict(posture=posture, acc=acc, pos=pos, vel=vel, dt=1.0 / rate, body=body,
                contacts=contacts, times=t)


def rolling_disc(rate=64.0, t_rest=0.3, t_roll=1.2, t_after=0.3, theta=(np.radians(30.0), np.pi),
                 ring="sacrum"):
    """A rigid disc rolling without slipping on the floor: the built-in
    body's pelvis rolling ring (``core.body.rolling_rings``: the back point
    ``ring`` and its ring points, a circle of radius r about the pelvis
    origin in the sagittal plane) and nothing else.

    Orientation R_x(−θ(t)), θ from ``theta[0]`` to ``theta[1]`` by a quintic
    smoothstep over ``t_roll`` s (at rest before and after): the contact
    moves along the ring from its −60° point to its +90° point.  Rolling
    without slipping, the contact point is still: the pelvis (the disc's
    centre) stays at height r and moves by ``r (θ − θ0)`` along +Y.  Returns
    the usual scenario dict with a ``body`` holding only those points (the
    contact labels: the lowest point)."""
    full = BodyModel.builtin(rings=True)
    idx = [i for i, n in enumerate(full.point_names) if n == ring or (n.startswith(ring) and n[len(ring):][:1] in "+-")]
    body = BodyModel(full.offsets, full.rest_quat, [full.point_names[i] for i in idx], full.point_segment[idx],
                     full.point_local[idx], full.end_local, "disc")
    rest = body.rest_points()
    r = float(np.linalg.norm(rest[0]))
    t = np.arange(int(round((t_rest + t_roll + t_after) * rate)) + 1) / rate
    s, ds, dds = _smoothstep((t - t_rest) / t_roll)
    th0, th1 = theta
    th = th0 + (th1 - th0) * s
    w = (th1 - th0) * ds / t_roll
    dw = (th1 - th0) * dds / t_roll ** 2
    pos = np.zeros((len(t), 3))
    pos[:, 1] = r * (th - th0)
    pos[:, 2] = r
    vel = np.zeros_like(pos)
    vel[:, 1] = r * w
    acc = np.zeros_like(pos)
    acc[:, 1] = r * dw
    q = np.stack([np.cos(th / 2), -np.sin(th / 2), np.zeros_like(th), np.zeros_like(th)], axis=1)  # R_x(−θ)
    posture = Q.rotate(q[:, None, :], rest[None])
    z = posture[:, :, 2]
    contacts = z <= z.min(axis=1, keepdims=True) + 1e-9
    return dict(posture=posture, acc=acc, pos=pos, vel=vel, dt=1.0 / rate, body=body, contacts=contacts,
                times=t, radius=r)


def peeling_take_off(v_peel=0.5, n_peel=6, **kw):
    """:func:`ballistic_jump` whose foot points slide forward (+x) at
    ``v_peel`` m/s through the last ``n_peel`` stance frames before take-off
    (a toe peeling off: the model point is not where the foot still pushes),
    while the pelvis keeps the analytic push-off; the feet stay displaced
    through the flight and land where they arrive.  A lock that follows the
    sliding point drags the pelvis back by up to ``v_peel`` m/s."""
    sc = ballistic_jump(**kw)
    k2 = int(np.flatnonzero(sc["flight"])[0])
    rate = 1.0 / sc["dt"]
    d = np.zeros((len(sc["times"]), 3))
    ramp = np.arange(1, n_peel + 1) / rate * v_peel
    d[k2 - n_peel:k2, 0] = ramp
    d[k2:, 0] = ramp[-1]
    feet = _foot_mask(sc["body"])
    sc["posture"] = sc["posture"].copy()
    sc["posture"][:, feet] += d[:, None]
    sc["take_off"] = k2
    return sc


def biased_stand(rate=64.0, duration=10.0, bias=(0.08, -0.05, 0.04)):
    """Standing still with a constant accelerometer bias (a gravity leak).

    The pelvis stays at ``x0`` (lowest point on z = 0) with the rest
    posture; the *measured* world acceleration is the constant ``bias``
    (m/s²) while the true one is 0, so plain double integration drifts by
    ``bias t²/2`` (4 m horizontally over 10 s at 0.08 m/s²).  ``acc`` is the
    measured (biased) acceleration; ``true_acc`` is zero."""
    body = BodyModel.builtin()
    rest = body.rest_points()
    n = int(round(duration * rate)) + 1
    t = np.arange(n) / rate
    x0 = np.array([0.4, -0.3, -rest[:, 2].min()])
    pos = np.repeat(x0[None], n, axis=0)
    posture = np.repeat(rest[None], n, axis=0)
    contacts = np.zeros(posture.shape[:2], bool)
    contacts[:] = _foot_mask(body)
    return dict(posture=posture, acc=np.repeat(np.asarray(bias, float)[None], n, axis=0), true_acc=np.zeros((n, 3)),
                pos=pos, vel=np.zeros((n, 3)), dt=1.0 / rate, body=body, contacts=contacts, times=t,
                bias=np.asarray(bias, float))

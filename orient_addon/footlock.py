"""Foot locking on the target rig: where a foot's contact probability is
high, its ankle holds its world position (two-bone IK on thigh and shank),
so a retargeted foot does not slide on the floor.

Why it slides at all: the retarget (:mod:`.retarget`) transfers segment
rotations and scales the pelvis path by the leg-length ratio; any
difference in proportion, and the tracker's own small errors, move a
planted foot.

Method (numpy, vectorised over frames; world Z-up, metres):

1. Forward kinematics of the rig for the retargeted motion
   (:func:`rig_fk`): every bone's world rotation as in
   :func:`.retarget.retarget_arrays` and its head from the root path down
   the hierarchy (``h_b = h_p + D_p (H_b − H_p)``, ``D_p`` the parent's turn
   from its rest, ``H`` rest heads).
2. Contact per foot: the largest contact probability of that side's foot
   points (heel, ball, toe, ankle) from the tracker, with hysteresis
   (``p_on`` / ``p_off``).  The *anchor* is the foot point most likely in
   contact; while it stays the same it holds its world position (heel at
   touchdown, then the ball at heel-off: the foot rolls over its ball
   instead of the ankle being nailed down).  When the anchor changes within
   a contact, the new point is held where the *locked* foot has it, so the
   offset gathered since touchdown carries over (re-planting it where the
   free foot has it would jump the foot back by the free foot's slide,
   2–4 cm per change on the sample walk).  After lift-off the offset fades
   out over ``release_s`` seconds (no pop).
3. Pelvis drop (:func:`pelvis_drop`): where a goal is farther from the hip
   than 99.8 % of the leg (a smaller rig's straight stance leg plus the
   held offset), the root goes down just enough, smoothed over 0.15 s and
   capped at 5 % of the leg (≤ 11 mm on the sample walk on a 0.9× rig).
   Two-bone IK per frame (:func:`two_bone_ik`): bend the knee about its
   current bend axis to the law-of-cosines angle for the hip–target
   distance, then swing the leg about the hip onto the target.  The foot
   bone keeps its world rotation.  Targets still beyond reach stop at
   99.9 % of the leg's length.
4. The new thigh and shank world rotations go back into segment rotations
   (``q_s = W_b ⊗ a_b* ⊗ q_s0``, the inverse of the retarget's
   ``W_b = D_s ⊗ a_b``), so the keys come from the one keying path.

:func:`anchor_skate` measures the slide: the horizontal path length of
the planted (anchor) point while the foot is in contact, the step where
the anchor changes included, in total (m) and per second of contact (m/s).
"""

from __future__ import annotations

import numpy as np

from .compat import Q, body as _body

SEGMENT_INDEX = _body.SEGMENT_INDEX
#: contact points of each foot (core.body point names)
FOOT_POINTS = {"l": ("heel_l", "ball_l", "toe_l", "joint:foot_l"), "r": ("heel_r", "ball_r", "toe_r", "joint:foot_r")}


def rig_fk(rig, rm, seg_quat, root_world):
    """World rotations (N, B, 4) and heads (N, B, 3) of every rig bone for
    the retargeted motion (``rm`` a :class:`.retarget.RetargetMap`)."""
    q = Q.normalize(np.asarray(seg_quat, dtype=float))
    n, B = len(q), len(rig.names)
    delta = Q.mul(q, Q.conj(rm.src_rest)[None])
    world = np.empty((n, B, 4))
    heads = np.empty((n, B, 3))
    root = rig.index[rm.root_bone]
    for b in range(B):
        p = rig.parents[b]
        if b in rm.bone_seg:
            world[:, b] = Q.mul(delta[:, rm.bone_seg[b]], rm.aligned[b][None])
        elif p >= 0:
            world[:, b] = Q.mul(world[:, p], Q.mul(Q.conj(rig.rest_rot[p]), rig.rest_rot[b])[None])
        else:
            world[:, b] = rig.rest_rot[b]
        if b == root:
            heads[:, b] = root_world
        elif p >= 0:
            d_p = Q.mul(world[:, p], Q.conj(rig.rest_rot[p])[None])
            heads[:, b] = heads[:, p] + Q.rotate(d_p, np.broadcast_to(rig.head[b] - rig.head[p], (n, 3)))
        else:
            heads[:, b] = rig.head[b]
    # bones above the root (e.g. an Unreal "root" at the floor) stay at rest; their
    # children other than the root chain are rare and keep the rest offsets.
    return world, heads


def contact_mask(prob, point_names, side, p_on=0.6, p_off=0.4):
    """(N,) bool: foot ``side`` in contact — hysteresis on the largest
    contact probability of its points: on at ``≥ p_on``, off at ``≤ p_off``,
    else the previous state (vectorised: the last decisive frame wins)."""
    idx = [list(point_names).index(p) for p in FOOT_POINTS[side] if p in point_names]
    pf = np.asarray(prob, dtype=float)[:, idx].max(axis=1)
    decisive = (pf >= p_on) | (pf <= p_off)
    last = np.maximum.accumulate(np.where(decisive, np.arange(len(pf)), -1))
    return np.where(last >= 0, pf[np.maximum(last, 0)] >= p_on, False)


def lock_targets(ankle, points, anchor, contact, rate, release_s=0.15):
    """Ankle goals (N, 3).  A contact is split into runs of one anchor
    point (the foot point most likely in contact: heel at touchdown, ball
    at heel-off, so the foot rolls over instead of the ankle being nailed
    down); during a run the anchor point holds one position and the ankle
    goal is ``ankle + (held − point)``.  ``held`` is the point's position at
    the run's start on the free foot at touchdown, and on the *locked* foot
    (the previous frame's goal) where the anchor changes within a contact,
    so the foot rolls onto the new point without jumping.  For
    ``release_s`` s after lift-off the last offset fades linearly to zero
    (no pop).  Elsewhere the free ankle.  ``points`` (N, K, 3) the foot's
    points on the rig (free foot), ``anchor`` (N,) index into K, world m.
    The loop runs over runs (a few per second), not frames."""
    ankle = np.asarray(ankle, dtype=float)
    n = len(ankle)
    goal = ankle.copy()
    c = np.asarray(contact, dtype=bool)
    pt = points[np.arange(n), anchor]                       # (N, 3) the anchor point now
    new_run = c & ~np.r_[False, c[:-1] & (anchor[1:] == anchor[:-1])]
    starts = np.flatnonzero(new_run)
    run_end = np.r_[starts[1:], n] - 1
    m = max(int(round(release_s * rate)), 1)
    ramp = 1.0 - np.arange(1, m + 1) / (m + 1.0)
    for s, e_max in zip(starts, run_end):
        stop = np.flatnonzero(~c[s:e_max + 1])          # the run ends at lift-off or at the next anchor
        e = s + (stop[0] - 1 if len(stop) else e_max - s)
        if s > 0 and c[s - 1]:
            # the anchor changes within a contact (the foot rolls onto another point): the new
            # point is held where the locked foot had it, not where the free foot has it — else
            # the offset gathered so far snaps back and the foot jumps by the free foot's slide
            held = points[s - 1, anchor[s]] + (goal[s - 1] - ankle[s - 1])
        else:
            held = pt[s]
        goal[s:e + 1] = ankle[s:e + 1] + (held - pt[s:e + 1])
        if e + 1 < n and not c[e + 1]:                     # lift-off: fade the offset out
            off = goal[e] - ankle[e]
            k = np.arange(e + 1, min(e + 1 + m, n))
            nxt = np.flatnonzero(c[k])
            k = k[:nxt[0]] if len(nxt) else k
            goal[k] = ankle[k] + ramp[:len(k), None] * off
    return goal


def two_bone_ik(hip, knee, ankle, target):
    """Rotations (N, 4) for the thigh (about the hip) and the shank (about
    the knee, applied after the thigh's) that bring the ankle onto
    ``target`` (all (N, 3) world m), keeping the knee's bend plane."""
    l1 = np.linalg.norm(knee - hip, axis=1)
    l2 = np.linalg.norm(ankle - knee, axis=1)
    d = np.clip(np.linalg.norm(target - hip, axis=1), np.abs(l1 - l2) + 1e-6, 0.999 * (l1 + l2))
    u, v = hip - knee, ankle - knee
    axis = np.cross(knee - hip, ankle - knee)
    an = np.linalg.norm(axis, axis=1)
    fallback = np.cross(knee - hip, np.array([0.0, 0.0, 1.0]))
    axis = np.where(an[:, None] > 1e-9, axis, fallback)
    axis /= np.maximum(np.linalg.norm(axis, axis=1), 1e-12)[:, None]
    cur = np.arccos(np.clip(np.einsum("ni,ni->n", u, v) / np.maximum(l1 * l2, 1e-12), -1, 1))
    new = np.arccos(np.clip((l1 ** 2 + l2 ** 2 - d ** 2) / np.maximum(2 * l1 * l2, 1e-12), -1, 1))
    # the interior angle grows when the shank turns away from the thigh about -axis
    r_knee = Q.from_axis_angle(axis, cur - new)
    ankle2 = knee + Q.rotate(r_knee, ankle - knee)
    r_hip = Q.from_two_vectors(ankle2 - hip, target - hip)
    return r_hip, r_knee


def pelvis_drop(hips, goals, lengths, locked, rate, reach=0.998, smooth_s=0.15, max_frac=0.05):
    """(N,) how far (m, ≥ 0) the pelvis goes down so that every locked
    ankle goal is within ``reach`` × the leg's length of its hip.

    A planted foot's goal can end up farther from the hip than the leg is
    long (a smaller rig's straight stance leg plus the offset the lock has
    gathered); a two-bone IK would then stop short and the foot slide.
    Per leg the drop ``d`` solves ``|g − h + d·ẑ| = reach·L`` (its smaller
    root), ``hips``/``goals`` lists of (N, 3) world m, ``lengths`` of (N,)
    m, ``locked`` of (N,) bool (frames whose goal is not the free ankle).
    The largest drop of the legs is capped at ``max_frac`` × the shortest
    leg and smoothed so the pelvis does not jerk: a running maximum then a
    running mean, both ``smooth_s`` s wide, which never falls below the
    drop a frame needs."""
    n = len(hips[0])
    need = np.zeros(n)
    for h, g, L, on in zip(hips, goals, lengths, locked):
        v = np.asarray(g, dtype=float) - np.asarray(h, dtype=float)
        r = reach * np.asarray(L, dtype=float)
        vv, vz = np.einsum("ni,ni->n", v, v), v[:, 2]
        disc = vz ** 2 - (vv - r ** 2)
        d = np.where(disc >= 0, -vz - np.sqrt(np.maximum(disc, 0.0)), -vz)
        need = np.maximum(need, np.where(on & (vv > r ** 2), np.clip(d, 0.0, None), 0.0))
    need = np.minimum(need, max_frac * np.min(lengths, axis=0))
    if not need.any():
        return need
    half = max(int(round(0.5 * smooth_s * rate)), 1)
    win = 2 * half + 1
    swv = np.lib.stride_tricks.sliding_window_view
    peak = swv(np.pad(need, half, mode="edge"), win).max(axis=1)
    return swv(np.pad(peak, half, mode="edge"), win).mean(axis=1)


def apply_foot_lock(rig, rm, body, seg_quat, root_world, contact_prob, rate, p_on=0.6, p_off=0.4,
                    release_s=0.15):
    """Segment rotations (N, 15, 4) and root path (N, 3) with both legs
    IK-locked where their foot is in contact (see the module docstring);
    returns ``(seg_quat, root_world, info)`` with the masks, the ankle goals
    per side and the pelvis drop (m).

    The foot's points on the rig are the source's (``body.fk``) about the
    source ankle, scaled by the retarget's ``k``, about the rig's ankle."""
    seg = Q.normalize(np.array(seg_quat, dtype=float, copy=True))
    world, heads = rig_fk(rig, rm, seg, root_world)
    names = list(body.point_names)
    posture = body.fk(seg)                                   # (N, P, 3) source points about the pelvis
    prob = np.asarray(contact_prob, dtype=float)
    info, legs = {}, {}
    for side in "lr":
        segs = [f"thigh_{side}", f"shank_{side}", f"foot_{side}"]
        if any(s not in rm.mapping for s in segs):
            continue
        bt, bs, bf = (rig.index[rm.mapping[s]] for s in segs)
        ankle = heads[:, bf]
        idx = [names.index(p) for p in FOOT_POINTS[side] if p in names]
        src_ankle = posture[:, names.index(f"joint:foot_{side}")]
        pts = ankle[:, None] + rm.scale * (posture[:, idx] - src_ankle[:, None])
        anchor = np.argmax(prob[:, idx], axis=1)
        contact = contact_mask(prob, names, side, p_on, p_off)
        goal = lock_targets(ankle, pts, anchor, contact, rate, release_s)
        legs[side] = (segs, (bt, bs, bf), goal)
        info[side] = {"contact": contact, "goal": goal, "anchor": anchor, "points": pts}
    root = np.array(root_world, dtype=float, copy=True)
    drop = np.zeros(len(seg))
    if legs:
        hips = [heads[:, b[0]] for _, b, _ in legs.values()]
        lengths = [np.linalg.norm(heads[:, b[1]] - heads[:, b[0]], axis=1)
                   + np.linalg.norm(heads[:, b[2]] - heads[:, b[1]], axis=1) for _, b, _ in legs.values()]
        goals = [g for _, _, g in legs.values()]
        locked = [np.any(g != heads[:, b[2]], axis=1) for _, b, g in legs.values()]
        drop = pelvis_drop(hips, goals, lengths, locked, rate)
    down = drop[:, None] * np.array([0.0, 0.0, 1.0])
    root -= down                                             # the whole rig moves with its root
    for side, (segs, (bt, bs, bf), goal) in legs.items():
        hip, knee, ankle = heads[:, bt] - down, heads[:, bs] - down, heads[:, bf] - down
        r_hip, r_knee = two_bone_ik(hip, knee, ankle, goal)
        w_thigh = Q.mul(r_hip, world[:, bt])
        w_shank = Q.mul(Q.mul(r_hip, r_knee), world[:, bs])
        for s, wq, b in ((segs[0], w_thigh, bt), (segs[1], w_shank, bs)):
            si = SEGMENT_INDEX[s]
            seg[:, si] = Q.mul(Q.mul(wq, Q.conj(rm.aligned[b])[None]), rm.src_rest[si][None])
        # the foot keeps its world rotation: its segment rotation is its own
    info["pelvis_drop"] = drop
    return seg, root, info


def anchor_skate(points, anchor, contact, rate):
    """Slide of the planted point: horizontal path length (m) of the
    anchor point over frames where the foot is in contact in this frame
    and the one before, and that per second of such frames (m/s).

    Each frame counts the step of *this* frame's anchor point since the
    frame before, also where the anchor has just changed (the foot rolled
    onto another point): a lock that re-plants the new point somewhere
    else shows there as the jump it is.  ``points`` (N, K, 3) world m,
    ``anchor`` (N,) index into K, ``contact`` (N,) bool."""
    p = np.asarray(points, dtype=float)
    a = np.asarray(anchor)
    c = np.asarray(contact, dtype=bool)
    i = np.arange(1, len(a))
    step = np.linalg.norm(p[i, a[i], :2] - p[i - 1, a[i], :2], axis=1)
    ok = c[1:] & c[:-1]
    total = float(step[ok].sum())
    secs = float(ok.sum()) / float(rate)
    return total, (total / secs if secs > 0 else 0.0)


def foot_skate(ankle, contact, rate):
    """Slide of a foot while in contact: (metres of horizontal ankle path
    summed over contact frames, that per second of contact in m/s)."""
    a = np.asarray(ankle, dtype=float)
    step = np.linalg.norm(np.diff(a[:, :2], axis=0), axis=1)
    both = contact[1:] & contact[:-1]
    total = float(step[both].sum())
    secs = float(both.sum()) / float(rate)
    return total, (total / secs if secs > 0 else 0.0)

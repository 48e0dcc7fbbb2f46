"""Where each simulated WIMU sits on its segment, and how it is turned.

A device's *sensor frame* differs from its segment frame by the mounting
rotation ``q_mount`` (the sensor's orientation in the segment frame, so
``q_sensor = q_segment ⊗ q_mount``, as in :mod:`core.take`) and sits at a
lever arm ``r`` (metres, segment frame) from the segment origin.

Plausible strap-on placements, defined in the body's rest pose (T-pose) with
the directions up ``U``, the performer's left ``L`` (from right hip to left
hip) and forward ``F = L × U``; the sensor's z axis is the outward skin
normal and its x axis lies along the segment (distal) or as stated:

=========  ===============================  =========  ==========  ==========
segment    place                            z (out)    x           lever arm
=========  ===============================  =========  ==========  ==========
pelvis     sacrum (back of the pelvis)      −F         U           **0**
chest      sternum                          F          U           ½ chest + 0.10 m F
head       forehead                         F          U           ½ head + 0.09 m F
upper arm  lateral (top in T-pose)          U          distal      ½ + 0.04 m U
forearm    dorsal wrist (top in T-pose)     U          distal      ¾ + 0.03 m U
hand       back of the hand                 U          distal      ⅓ + 0.02 m U
thigh      lateral thigh                    ±L         distal      ½ + 0.08 m ±L
shank      lateral shank                    ±L         distal      ½ + 0.05 m ±L
foot       instep (top of the foot)         U          F           ⅓ to toe + 0.04 m U
=========  ===============================  =========  ==========  ==========

The pelvis unit's lever arm is zero on purpose: the take's pelvis
accelerometer then measures the pelvis *origin*'s acceleration, the point
whose path the trackers estimate (Young 2010, Section 4).
"""

from __future__ import annotations

import numpy as np

from .. import quat as Q
from ..body import N_SEGMENTS, PARENTS, SEGMENT_INDEX, SEGMENTS


def _unit(v, fallback):
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.asarray(fallback, dtype=float)


def rest_axes(body):
    """Up, left and forward unit vectors of the rest pose (world axes)."""
    j = body.rest_joints()
    U = np.array([0.0, 0.0, 1.0])
    L = j[SEGMENT_INDEX["thigh_l"]] - j[SEGMENT_INDEX["thigh_r"]]
    L[2] = 0.0
    L = _unit(L, [1.0, 0.0, 0.0])
    F = np.cross(L, U)
    return U, L, F


def _distal(body, s, j, ends):
    """Rest vector from segment ``s``'s origin to its distal end."""
    name = SEGMENTS[s]
    kids = [c for c in range(N_SEGMENTS) if PARENTS[c] == s]
    if name in ends:
        return ends[name] - j[s]
    if kids:
        return np.mean([j[c] for c in kids], axis=0) - j[s]
    return np.zeros(3)


def default_mounting(body):
    """``(q_mount (15, 4), lever (15, 3))`` for ``body``: sensor orientation
    and position in each segment's frame (see the module table)."""
    U, L, F = rest_axes(body)
    j = body.rest_joints()
    ends = body.rest_ends()
    qm = np.tile(Q.IDENTITY, (N_SEGMENTS, 1))
    lever = np.zeros((N_SEGMENTS, 3))
    for s, name in enumerate(SEGMENTS):
        side = 1.0 if name.endswith("_l") else -1.0
        dist = _distal(body, s, j, ends)
        d_hat = _unit(dist, -U)
        if name == "pelvis":
            z, x, r = -F, U, np.zeros(3)
        elif name == "chest":
            z, x, r = F, U, 0.5 * dist + 0.10 * F
        elif name == "head":
            z, x, r = F, U, 0.5 * dist + 0.09 * F
        elif name.startswith("upperarm"):
            z, x, r = U, d_hat, 0.5 * dist + 0.04 * U
        elif name.startswith("forearm"):
            z, x, r = U, d_hat, 0.75 * dist + 0.03 * U
        elif name.startswith("hand"):
            z, x, r = U, d_hat, dist / 3.0 + 0.02 * U
        elif name.startswith("thigh"):
            z, x, r = side * L, d_hat, 0.5 * dist + 0.08 * side * L
        elif name.startswith("shank"):
            z, x, r = side * L, d_hat, 0.5 * dist + 0.05 * side * L
        else:  # foot
            toe = dist.copy()
            toe[2] = 0.0
            z, x, r = U, F, toe / 3.0 + 0.04 * U
        z = _unit(z, U)
        x = x - np.dot(x, z) * z
        x = _unit(x, np.cross(z, L) if abs(np.dot(z, L)) < 0.9 else F)
        y = np.cross(z, x)
        R_world = np.stack([x, y, z], axis=1)  # sensor axes in rest world
        q_world = Q.from_matrix(R_world)
        qm[s] = Q.mul(Q.conj(body.rest_quat[s]), q_world)
        lever[s] = Q.rotate_inv(body.rest_quat[s], r)
    return Q.normalize(qm), lever

"""Vectorised quaternion algebra.

Convention: quaternions are arrays of shape ``(..., 4)`` ordered (w, x, y, z),
Hamilton product, and a unit quaternion ``q`` rotates a vector ``v`` given in
a local (segment or sensor) frame into the world frame: ``v_world = q v q*``.
Composition: ``mul(q_a, q_b)`` applies ``q_b`` first, then ``q_a``
(like rotation matrices ``R_a @ R_b``).

All functions broadcast over leading axes and never loop over samples.
"""

from __future__ import annotations

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])



def _rotation():
    """scipy's ``Rotation`` class, imported on first use: scipy costs
    ~0.15 s to import, and Blender imports this module whenever it enables
    the extension (at every start), most of which never need it."""
    from scipy.spatial.transform import Rotation

    return Rotation

def normalize(q):
    """Unit quaternions (..., 4).  Zero-norm inputs become the identity."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    bad = ~(n > 0) | ~np.isfinite(n)
    out = np.where(bad, IDENTITY, q / np.where(bad, 1.0, n))
    return out


def mul(a, b):
    """Hamilton product ``a ⊗ b`` (apply ``b`` first, then ``a``)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conj(q):
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def rotate(q, v):
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def rotate_inv(q, v):
    """Rotate vectors by the inverse of ``q``: world → local."""
    return rotate(conj(q), v)


def to_matrix(q):
    """Rotation matrices (..., 3, 3) from unit quaternions."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def from_matrix(m):
    """Unit quaternions (w >= 0) from rotation matrices (..., 3, 3)."""
    m = np.asarray(m, dtype=float)
    shape = m.shape[:-2]
    return positive_w(from_scipy(_rotation().from_matrix(m.reshape(-1, 3, 3)), shape))


def from_rotvec(r):
    """Quaternions from rotation vectors (axis × angle in radians), (..., 3)."""
    r = np.asarray(r, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle with a series expansion near zero
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half), r * k], axis=-1)


def to_rotvec(q):
    """Rotation vectors (radians) of unit quaternions, angle in [0, π]."""
    q = positive_w(normalize(q))
    w = np.clip(q[..., :1], -1.0, 1.0)
    u = q[..., 1:]
    s = np.linalg.norm(u, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-12
    k = np.where(small, 2.0, angle / np.where(small, 1.0, s))
    return u * k


def from_axis_angle(axis, angle):
    """Quaternions for a rotation of ``angle`` radians about unit ``axis``."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.asarray(angle, dtype=float)[..., None]
    return np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * axis], axis=-1)


def from_euler(seq, angles, degrees=False):
    """Quaternions from Euler angles, ``seq`` as in scipy ('XYZ' intrinsic,
    'xyz' extrinsic); ``angles`` (..., len(seq))."""
    angles = np.asarray(angles, dtype=float)
    rot = _rotation().from_euler(seq, angles.reshape(-1, len(seq)), degrees=degrees)
    return from_scipy(rot, angles.shape[:-1])


def to_scipy(q):
    """A scipy ``Rotation`` from (w, x, y, z) quaternions (flattened)."""
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    return _rotation().from_quat(q[:, [1, 2, 3, 0]])


def from_scipy(rot, shape=None):
    """(w, x, y, z) quaternions from a scipy ``Rotation``."""
    xyzw = np.atleast_2d(rot.as_quat())
    q = xyzw[:, [3, 0, 1, 2]]
    return q.reshape(tuple(shape) + (4,)) if shape is not None else q


def positive_w(q):
    """The same rotations with a non-negative scalar part."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0, -q, q)


def make_continuous(q, axis=0):
    """Flip signs along ``axis`` so that consecutive quaternions have a
    non-negative dot product (sign continuity for interpolation)."""
    q = np.array(q, dtype=float, copy=True)
    q = np.moveaxis(q, axis, 0)
    if q.shape[0] > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
        q[1:] *= flips[..., None]
    return np.moveaxis(q, 0, axis)


def angle_between(a, b):
    """Rotation angle (radians, in [0, π]) of ``a* ⊗ b``."""
    d = np.abs(np.sum(normalize(a) * normalize(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def slerp(a, b, t):
    """Spherical linear interpolation from ``a`` (t=0) to ``b`` (t=1)."""
    a = normalize(a)
    b = normalize(b)
    t = np.asarray(t, dtype=float)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    rel = mul(conj(a), b)
    return normalize(mul(a, from_rotvec(to_rotvec(rel) * t)))


def from_two_vectors(u, v):
    """The shortest rotation taking direction ``u`` onto direction ``v``."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    w = 1.0 + np.sum(u * v, axis=-1, keepdims=True)
    xyz = np.cross(u, v)
    # antiparallel: pick any axis perpendicular to u
    anti = w[..., 0] < 1e-9
    if np.any(anti):
        alt = np.cross(u, np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(alt, axis=-1, keepdims=True) < 1e-6
        alt = np.where(small, np.cross(u, np.array([0.0, 1.0, 0.0])), alt)
        xyz = np.where(anti[..., None], alt, xyz)
        w = np.where(anti[..., None], 0.0, w)
    return normalize(np.concatenate([w, xyz], axis=-1))

"""Sensor-to-segment calibration: each WIMU's mounting offset from a known pose.

A WIMU strapped to a limb does not sit square on it.  Its orientation in its
segment's frame, the *mount* ``q_mount``, is found once per take from a
still, known pose (T-pose or N-pose): while the performer holds the pose the
segment orientations are known (``q_seg_expected``), the devices report
``q_dev``, and since ``q_seg = q_dev ⊗ conj(q_mount)`` (the convention of
:class:`core.take.Take`)::

    q_mount = conj(q_seg_expected) ⊗ q_dev

averaged over the still window (the chordal L2 mean of unit quaternions:
the principal eigenvector of Σ q qᵀ, Markley et al., "Averaging
Quaternions", J. Guidance Control Dyn. 30(4), 2007).  The result goes into
``take.calibration["mount"]`` and every later ``take.segment_quat()``
applies it.

Frames: world Z-up; quaternions (w, x, y, z) rotating local → world; the
performer's *heading* is a rotation about world Z of the body model's rest
facing (−Y for the built-in body), radians, counter-clockwise seen from
above.

This module is pure numpy (no bpy); the Blender panel calls it.
"""

from __future__ import annotations

import numpy as np

from . import quat as Q
from .body import N_SEGMENTS, SEGMENT_INDEX, BodyModel
from .errors import OrientInputError

#: Poses a calibration can be captured in.
POSES = ("T", "N")

#: The three segments of each arm, proximal first.
ARM_CHAINS = {
    "l": ("upperarm_l", "forearm_l", "hand_l"),
    "r": ("upperarm_r", "forearm_r", "hand_r"),
}

#: Default stillness limit: largest rotation (degrees) of any device away
#: from its mean over the window.
STILL_LIMIT_DEG = 4.0


def average_quat(q, axis=0, weights=None):
    """Chordal mean of unit quaternions along ``axis`` (sign-invariant).

    The principal eigenvector of ``Σ wₙ qₙ qₙᵀ`` (Markley 2007, eq. 13); the
    result has ``w >= 0``.  ``q`` (..., 4) → one quaternion per remaining
    index.  ``weights``: None (all 1) or non-negative weights shaped like
    ``q`` without its last axis (``axis`` in the same place); a weight of 0
    leaves that sample out.
    """
    q = np.asarray(q, dtype=float)
    w = np.ones(q.shape[:-1]) if weights is None else np.broadcast_to(np.asarray(weights, dtype=float), q.shape[:-1])
    if axis < 0:
        axis += q.ndim
    q = Q.normalize(np.moveaxis(q, axis, 0))
    w = np.moveaxis(w, axis, 0)
    M = np.einsum("n...,n...i,n...j->...ij", w, q, q)
    _, vecs = np.linalg.eigh(M)
    return Q.positive_w(vecs[..., :, -1])


def expected_segments(body: BodyModel, pose: str = "T", heading: float = 0.0):
    """Segment world orientations (15, 4) of ``body`` held in ``pose``.

    ``"T"``: the body model's rest pose (the built-in body and BVH bodies
    rest in a T-pose).  ``"N"``: the rest pose with each arm chain (upper
    arm, forearm, hand) rotated as a rigid unit, about its shoulder, so that
    the upper arm points straight down (world −Z) — arms hanging at the
    sides, palms as they were in the T-pose (facing down in T becomes facing
    the thighs).  ``heading``: the performer's facing, radians about world
    +Z relative to the model's rest facing.
    """
    pose = str(pose).upper()
    if pose not in POSES:
        raise OrientInputError("calibration", "pose", "one of " + ", ".join(POSES), pose)
    q = np.array(body.rest_quat, dtype=float)
    if pose == "N":
        joints = body.rest_joints()
        for chain in ARM_CHAINS.values():
            s0, s1 = SEGMENT_INDEX[chain[0]], SEGMENT_INDEX[chain[1]]
            arm = joints[s1] - joints[s0]
            r = Q.from_two_vectors(arm, np.array([0.0, 0.0, -1.0]))
            for name in chain:
                s = SEGMENT_INDEX[name]
                q[s] = Q.mul(r, q[s])
    h = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), float(heading))
    return Q.normalize(Q.mul(h[None], q))


def heading_of(q_world):
    """Heading (radians about world +Z) of orientations (..., 4): the yaw of
    the local frame's rotation, from the swing–twist split about Z."""
    q = Q.normalize(q_world)
    w, z = q[..., 0], q[..., 3]
    return 2.0 * np.arctan2(z, w)


def body_forward(body: BodyModel):
    """The direction the body faces in its rest pose (horizontal unit
    vector): left (right hip → left hip) × up."""
    j = body.rest_joints()
    left = j[SEGMENT_INDEX["thigh_l"]] - j[SEGMENT_INDEX["thigh_r"]]
    f = np.cross(left, [0.0, 0.0, 1.0])
    f[2] = 0.0
    return f / np.linalg.norm(f)


def heading_from_sacrum(q_pelvis_dev, body: BodyModel):
    """Performer facing (radians about +Z from the model's rest facing) from
    a pelvis unit worn on the sacrum: its sensor z axis is the outward skin
    normal, pointing backward, whatever the unit's turn about that normal
    or small tilts (the placement of :mod:`core.sim.mounting`)."""
    back = Q.rotate(Q.normalize(q_pelvis_dev), np.array([0.0, 0.0, 1.0]))
    fwd = -np.array([back[0], back[1]])
    if np.hypot(*fwd) < 0.2:
        raise OrientInputError("calibration", "device 0 (pelvis)",
                               "a pelvis unit whose outward normal (sensor z) points backward, roughly level",
                               "normal pointing up or down")
    m = body_forward(body)
    return float(np.arctan2(m[0] * fwd[1] - m[1] * fwd[0], m[0] * fwd[0] + m[1] * fwd[1]))


def compute_mounts(
    q_dev,
    body: BodyModel,
    pose: str = "T",
    heading="pelvis",
    valid=None,
    still_limit_deg: float = STILL_LIMIT_DEG,
    source: str = "calibration",
):
    """Mounting offsets from a still window of a known pose.

    Parameters
    ----------
    q_dev: (M, 15, 4)
        Device world orientations over the window (about one second).
    body: the performer's body model.
    pose: ``"T"`` or ``"N"`` (see :func:`expected_segments`).
    heading: float radians, or ``"pelvis"``
        The performer's facing.  ``"pelvis"`` reads it from the pelvis unit
        worn on the sacrum (:func:`heading_from_sacrum`: its outward normal,
        sensor z, points backward); otherwise give the facing in radians
        about +Z from the model's rest facing.
    valid: (M, 15) bool or None
        Samples actually received; held samples are ignored.
    still_limit_deg:
        Raise :class:`OrientInputError` if any device moved more than this.
    source: name used in error messages (file or "live").

    Returns
    -------
    dict: ``{"mount": (15, 4), "method": "T-pose"|"N-pose", "heading": rad,
    "spread_deg": (15,) list}`` — ready for ``take.calibration``.
    """
    if str(pose).upper() not in POSES:
        raise OrientInputError(source, "pose", "one of " + ", ".join(POSES), pose)
    q = Q.normalize(np.asarray(q_dev, dtype=float))
    if q.ndim != 3 or q.shape[1:] != (N_SEGMENTS, 4) or q.shape[0] < 1:
        raise OrientInputError(source, None, f"device quaternions shaped (M, {N_SEGMENTS}, 4)", q.shape)
    if valid is None:
        valid = np.ones(q.shape[:2], dtype=bool)
    valid = np.asarray(valid, dtype=bool).reshape(q.shape[:2])
    missing = np.flatnonzero(~valid.any(axis=0))
    if missing.size:
        raise OrientInputError(source, f"device {int(missing[0])}", "at least one received sample in the calibration window", "none")
    q_mean = average_quat(q, axis=0, weights=valid)  # (15, 4); held samples weigh 0
    ang = np.where(valid, Q.angle_between(q, q_mean[None]), 0.0).max(axis=0)
    worst = int(np.argmax(ang))
    if np.degrees(ang[worst]) > still_limit_deg:
        raise OrientInputError(
            source, f"device {worst}",
            f"the performer held still (rotation under {still_limit_deg:g}° during the calibration window)",
            f"{np.degrees(ang[worst]):.1f}°",
        )
    if isinstance(heading, str):
        if heading != "pelvis":
            raise OrientInputError(source, "heading", "a number of radians or 'pelvis'", heading)
        h = heading_from_sacrum(q_mean[SEGMENT_INDEX["pelvis"]], body)
    else:
        h = float(heading)
    q_exp = expected_segments(body, pose, h)
    mount = Q.positive_w(Q.normalize(Q.mul(Q.conj(q_exp), q_mean)))
    return {
        "mount": mount,
        "method": f"{str(pose).upper()}-pose",
        "heading": h,
        "spread_deg": np.degrees(ang).round(3).tolist(),
    }


def calibrate_take(take, start: float = 0.0, duration: float = 1.0, pose: str = "T", heading="pelvis",
                   still_limit_deg: float = STILL_LIMIT_DEG):
    """Compute the mounts from ``take``'s frames in ``[start, start +
    duration)`` seconds and store them in ``take.calibration`` (in place).
    Returns the calibration dict."""
    t = take.times
    sel = (t >= start) & (t < start + duration)
    src = str(take.header.get("path", take.header.get("name", "take")))
    if not sel.any():
        raise OrientInputError(src, f"time {start:g} s", f"frames in the calibration window of {duration:g} s", "none")
    cal = compute_mounts(take.quat[sel], take.body, pose, heading, take.valid[sel], still_limit_deg, src)
    cal["window_s"] = [float(start), float(start + duration)]
    take.calibration.update(cal)
    return take.calibration

"""Truth ground-contact labels from a mocap clip.

A body-model point (:attr:`core.body.BodyModel.point_names`) is labelled *in
contact* at a frame when it is near the floor **and** nearly still:

    z − floor ≤ HEIGHT_M      and      |v| ≤ SPEED_MS

* ``HEIGHT_M = 0.05`` m: sole points (heel, ball, toe) sit at the floor in
  stance and a foot's point rises several centimetres within ~50 ms of
  lift-off; 5 cm also admits the palm, knee and back points whose body
  surface (2–4 cm thick over the point) rests on the floor.
* ``SPEED_MS = 0.50`` m/s: stance-phase foot points move < 0.1 m/s on clean
  optical data, swing-phase ones 1–5 m/s.  The margin is for rolling
  contacts: the model point nearest a rolling contact (heel-to-toe
  roll-off, a forward roll over the back) sits a few centimetres from the
  true contact point and moves at ω·d ≈ 5 rad/s × 0.1 m; and for authored
  clips whose stance feet slide (the DeepMimic run's lowest foot point
  moves at a median 0.5 m/s while within 5 cm of the floor).
* **floor level** = the clip's lowest *foot* level, robustly: per frame the
  lowest foot point (points on the two foot segments; all points if the
  model has none); the floor is the median of that height over the frames
  where this point is still (speed ≤ ``SPEED_MS``: stance), or — with fewer
  than 3 % of such frames, or without velocities — its 5th percentile over
  all frames.  The median over stance frames ignores feet sinking into the
  floor for a few frames (authored clips penetrate by up to 5 cm at
  landings) and marker dropouts; the feet are used because other body
  points rest on the floor only in a few motions, while a clip always
  starts or ends standing (a handstand or roll too).

Velocities are analytic from the clip's splines when a clip is given, or
central differences of the positions when positions are given.
"""

from __future__ import annotations

import numpy as np

from ..body import SEGMENT_INDEX

HEIGHT_M = 0.05
SPEED_MS = 0.50
FLOOR_PERCENTILE = 5.0
MIN_STILL_FRACTION = 0.03


def floor_level(points_world, point_segment=None, velocities=None) -> float:
    """Robust floor height (m), see the module docstring.

    ``points_world`` (N, P, 3) m; ``point_segment`` (P,); ``velocities``
    (N, P, 3) m/s or None."""
    pts = np.asarray(points_world, dtype=float)
    vel = None if velocities is None else np.asarray(velocities, dtype=float)
    if point_segment is not None:
        seg = np.asarray(point_segment)
        feet = np.isin(seg, [SEGMENT_INDEX["foot_l"], SEGMENT_INDEX["foot_r"]])
        if feet.any():
            pts = pts[:, feet]
            vel = None if vel is None else vel[:, feet]
    z = pts[..., 2]
    low_i = z.argmin(axis=1)
    low = z[np.arange(len(z)), low_i]
    if vel is not None:
        speed = np.linalg.norm(vel[np.arange(len(z)), low_i], axis=-1)
        still = speed <= SPEED_MS
        if still.sum() >= max(3, MIN_STILL_FRACTION * len(z)):
            return float(np.median(low[still]))
    return float(np.percentile(low, FLOOR_PERCENTILE))


def contacts_from_points(pos, vel, point_segment=None, height=HEIGHT_M, speed=SPEED_MS, floor=None):
    """Contact labels (N, P) bool from world positions and velocities."""
    pos = np.asarray(pos, dtype=float)
    vel = np.asarray(vel, dtype=float)
    if floor is None:
        floor = floor_level(pos, point_segment, vel)
    near = pos[..., 2] - floor <= height
    still = np.linalg.norm(vel, axis=-1) <= speed
    return near & still


def truth_contacts(clip_or_points_world, times, point_segment=None, height=HEIGHT_M, speed=SPEED_MS,
                   trajectory=None):
    """Truth contact labels (N, P) bool at ``times`` (N,) seconds.

    ``clip_or_points_world``: a :class:`core.clip.Clip` (positions and
    velocities are evaluated analytically on its splines at ``times``; pass
    ``trajectory`` to reuse an already fitted :class:`Trajectory`), or world
    point positions (N, P, 3) sampled at ``times`` (velocities by central
    differences; give ``point_segment`` so the floor uses the feet).
    The floor level is estimated from the same frames (see module doc).
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    if hasattr(clip_or_points_world, "body"):
        clip = clip_or_points_world
        if trajectory is None:
            from .trajectory import Trajectory

            trajectory = Trajectory(clip)
        pos, vel = trajectory.points_world(times)
        point_segment = clip.body.point_segment
    else:
        pos = np.asarray(clip_or_points_world, dtype=float)
        if pos.ndim != 3 or pos.shape[0] != len(times) or pos.shape[2] != 3:
            raise ValueError("points_world must be (N, P, 3) with N = len(times)")
        if len(times) >= 2:
            vel = np.gradient(pos, times, axis=0)
        else:
            vel = np.zeros_like(pos)
    return contacts_from_points(pos, vel, point_segment, height, speed)

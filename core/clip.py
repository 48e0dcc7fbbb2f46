"""A truth motion clip: what every mocap reader returns.

A :class:`Clip` is optical (or authored) motion reduced onto Orient's
15-segment body (:mod:`core.body`): per frame the pelvis origin's world
position and every segment's world orientation.  It is the truth that the
sensor simulation differentiates and that trackers are measured against.

World frame: Z-up, right-handed, metres, seconds; quaternions (w, x, y, z).
Y-up sources are mapped (x, y, z) → (x, −z, y), as Blender's BVH importer
does with its default axes (:data:`YUP_TO_ZUP`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quat as Q
from .body import BodyModel, N_SEGMENTS

#: Rotation matrix taking Y-up source coordinates to Orient's Z-up world:
#: (x, y, z) → (x, −z, y).
YUP_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
#: The same as a quaternion (+90° about X).
YUP_TO_ZUP_Q = Q.from_matrix(YUP_TO_ZUP)


@dataclass
class Clip:
    """Truth motion on the 15-segment body.

    Attributes
    ----------
    times: (N,) float, seconds, strictly increasing, ``times[0] == 0``.
    pelvis_pos: (N, 3) float, pelvis origin in the world, metres.
    seg_quat: (N, 15, 4) float, segment world orientations (unit, sign-
        continuous over time).
    body: the body model (proportions and contact points of this performer).
    name: short name (file stem), used for outputs.
    source: where it came from (path and format), for provenance.
    joint_names / joint_pos: optional full source skeleton — names (J,) and
        world positions (N, J, 3) — kept for checks against other readers and
        Blender's importer.
    contacts_ref: optional reference contacts from the source, e.g. MVNX
        foot contacts: ``{name: (N,) bool}``.
    loop: True if the source declares the clip cyclic.
    meta: free-form provenance (units, scale, dropped frames...).
    """

    times: np.ndarray
    pelvis_pos: np.ndarray
    seg_quat: np.ndarray
    body: BodyModel
    name: str = "clip"
    source: str = ""
    joint_names: list | None = None
    joint_pos: np.ndarray | None = None
    contacts_ref: dict | None = None
    loop: bool = False
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        """Coerce and check the arrays (shapes, strictly increasing times)
        and shift ``times`` so that ``times[0] == 0`` (a non-zero start is
        kept in ``meta["time_offset_s"]``).  Raises ``ValueError``: a Clip is
        built by code — the mocap readers check users' files first and raise
        :class:`core.errors.OrientInputError` (see
        :func:`core.mocap._common.check_motion`)."""
        self.times = np.asarray(self.times, dtype=float)
        if self.times.ndim != 1:
            raise ValueError(f"clip times must be 1-D (N,), got shape {self.times.shape}")
        n = len(self.times)
        pos = np.asarray(self.pelvis_pos, dtype=float)
        q = np.asarray(self.seg_quat, dtype=float)
        if pos.size != n * 3:
            raise ValueError(f"clip pelvis_pos must be ({n}, 3) for {n} frames, got {pos.shape}")
        if q.size != n * N_SEGMENTS * 4:
            raise ValueError(f"clip seg_quat must be ({n}, {N_SEGMENTS}, 4) for {n} frames, got {q.shape}")
        pos, q = pos.reshape(n, 3), q.reshape(n, N_SEGMENTS, 4)
        if n >= 2 and not np.all(np.diff(self.times) > 0):
            raise ValueError("clip times must be strictly increasing")
        if n and self.times[0] != 0.0:
            self.meta = {**self.meta, "time_offset_s": float(self.times[0])}
            self.times = self.times - self.times[0]
        self.pelvis_pos = pos
        self.seg_quat = Q.make_continuous(Q.normalize(q), axis=0)

    @property
    def n_frames(self) -> int:
        return len(self.times)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if self.n_frames else 0.0

    @property
    def rate(self) -> float:
        """Mean frame rate, Hz."""
        return (self.n_frames - 1) / self.duration if self.duration > 0 else 0.0

    def posture(self):
        """Contact points relative to the pelvis, world axes (N, P, 3)."""
        return self.body.fk(self.seg_quat)

    def points_world(self):
        """Contact points in the world (N, P, 3), metres."""
        return self.pelvis_pos[:, None, :] + self.posture()

    def joints_world(self):
        """Segment origins in the world (N, 15, 3), metres."""
        return self.pelvis_pos[:, None, :] + self.body.joints(self.seg_quat)

    def horizontal_distance(self) -> float:
        """Length of the pelvis's horizontal path, metres."""
        d = np.diff(self.pelvis_pos[:, :2], axis=0)
        return float(np.sum(np.linalg.norm(d, axis=1)))

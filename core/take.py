"""A take: what the WIMU network delivered, plus (for simulations) the truth.

This module holds the in-memory :class:`Take` and the conversions every
consumer needs (device quaternions → segment orientations → posture; pelvis
accelerometer → world acceleration).  Reading and writing the on-disk format
lives in :mod:`core.takefile` (see ``docs/take-format.md``).

Frames and units
----------------
* ``quat[n, d]``: orientation of device ``d`` (= segment index, see
  :data:`core.body.SEGMENTS`) in the take's world frame (Z-up), (w, x, y, z),
  as sent on the wire.  It rotates *sensor*-frame vectors into the world.
* ``calibration["mount"][d]``: the sensor's orientation in its segment's
  frame, ``q_mount``; so ``q_segment = q_device ⊗ conj(q_mount)``.
* ``acc[n]``: the pelvis unit's specific force in its sensor frame, m/s²:
  ``f = Rᵀ (a − g)`` with ``g = (0, 0, −9.80665)``; the world acceleration
  is ``a = R f + g`` (:meth:`Take.pelvis_acc_world`).
* ``times``: seconds from the take's first frame, from the TDMA frame counter
  (``frame_index / rate``), never from host arrival time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quat as Q
from .body import BodyModel, N_SEGMENTS, SEGMENT_INDEX

#: Standard gravity (m/s²), world frame, Z-up.
GRAVITY = np.array([0.0, 0.0, -9.80665])
PELVIS = SEGMENT_INDEX["pelvis"]


def hold_last_valid(values, valid, fill):
    """Repeat the last valid sample along axis 0 ("held" dropouts).

    ``values`` (N, ...) and ``valid`` (N,) bool — one stream — or
    ``values`` (N, D, ...) and ``valid`` (N, D) — D streams held
    independently.  Samples before a stream's first valid one become
    ``fill`` (broadcast against one sample).  Vectorised: the index of the
    last valid sample is a running maximum over frames.
    """
    values = np.asarray(values)
    valid = np.asarray(valid, dtype=bool)
    n = valid.shape[0]
    frames = np.arange(n).reshape((n,) + (1,) * (valid.ndim - 1))
    idx = np.maximum.accumulate(np.where(valid, frames, -1), axis=0)
    safe = np.maximum(idx, 0)
    if valid.ndim == 1:
        held = values[safe]
    else:
        held = np.take_along_axis(values, safe.reshape(safe.shape + (1,) * (values.ndim - valid.ndim)), axis=0)
    have = (idx >= 0).reshape(idx.shape + (1,) * (values.ndim - valid.ndim))
    return np.where(have, held, fill)


@dataclass
class Truth:
    """What a simulation knows and a tracker must not use (except ICT).

    times (N,) s; pelvis_pos (N, 3) m; pelvis_vel (N, 3) m/s; seg_quat
    (N, 15, 4) true segment orientations; contacts (N, P) bool, the truth
    contact label of each body-model point (see :mod:`core.sim`);
    point_names (P,) in the body model's order.
    """

    times: np.ndarray
    pelvis_pos: np.ndarray
    pelvis_vel: np.ndarray
    seg_quat: np.ndarray
    contacts: np.ndarray | None = None
    point_names: list | None = None


@dataclass
class RawSamples:
    """Raw 9-axis samples (optional; raw-mode devices or simulations).

    rate Hz; times (M,) s; gyr (M, 15, 3) rad/s; acc (M, 15, 3) m/s²
    (specific force); mag (M, 15, 3) µT — all in each sensor's frame;
    valid (M, 15) bool.
    """

    rate: float
    times: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    valid: np.ndarray


@dataclass
class Take:
    """One recording of the 15-device network at ``rate`` Hz.

    Attributes
    ----------
    rate: frame rate, Hz (64 for the Orient network).
    frame_index: (N,) int64 TDMA frame counter (monotonic, unwrapped).
    quat: (N, 15, 4) float device quaternions (world frame, as on the wire).
    valid: (N, 15) bool, device sample received this frame (False = dropout;
        its quaternion then repeats the last valid one, "held").
    acc: (N, 3) float pelvis specific force, sensor frame, m/s².
    acc_valid: (N,) bool.
    contact_bits: (N, 15) int8 or None: pressure-insole contact flag per
        device (1 contact, 0 none, -1 unknown); never required.
    body: the performer's body model.
    calibration: {"mount": (15, 4) array, "method": str, ...}.
    header: provenance and settings (source, noise preset, seed, ...),
        JSON-serialisable.
    raw: optional :class:`RawSamples`.
    truth: optional :class:`Truth` (simulations only).
    """

    rate: float
    frame_index: np.ndarray
    quat: np.ndarray
    valid: np.ndarray
    acc: np.ndarray
    acc_valid: np.ndarray
    body: BodyModel
    calibration: dict = field(default_factory=dict)
    header: dict = field(default_factory=dict)
    contact_bits: np.ndarray | None = None
    raw: RawSamples | None = None
    truth: Truth | None = None

    def __post_init__(self):
        self.frame_index = np.asarray(self.frame_index, dtype=np.int64).reshape(-1)
        n = len(self.frame_index)
        self.quat = np.asarray(self.quat, dtype=float).reshape(n, N_SEGMENTS, 4)
        self.valid = np.asarray(self.valid, dtype=bool).reshape(n, N_SEGMENTS)
        self.acc = np.asarray(self.acc, dtype=float).reshape(n, 3)
        self.acc_valid = np.asarray(self.acc_valid, dtype=bool).reshape(n)
        if "mount" not in self.calibration:
            self.calibration["mount"] = np.tile(Q.IDENTITY, (N_SEGMENTS, 1))
        self.calibration["mount"] = np.asarray(self.calibration["mount"], dtype=float).reshape(N_SEGMENTS, 4)

    # ------------------------------------------------------------ basics
    @property
    def n_frames(self) -> int:
        return len(self.frame_index)

    @property
    def times(self) -> np.ndarray:
        """Seconds from the first frame, from the TDMA counter."""
        if self.n_frames == 0:
            return np.zeros(0)
        return (self.frame_index - self.frame_index[0]) / float(self.rate)

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if self.n_frames else 0.0

    @property
    def has_truth(self) -> bool:
        return self.truth is not None

    def loss(self) -> np.ndarray:
        """Fraction of frames lost per device (15,)."""
        if self.n_frames == 0:
            return np.zeros(N_SEGMENTS)
        return 1.0 - self.valid.mean(axis=0)

    # --------------------------------------------------- derived signals
    def segment_quat(self) -> np.ndarray:
        """Segment world orientations (N, 15, 4): ``q_dev ⊗ conj(q_mount)``."""
        q = Q.mul(Q.normalize(self.quat), Q.conj(self.calibration["mount"])[None])
        return Q.make_continuous(q, axis=0)

    def posture(self) -> np.ndarray:
        """Contact points relative to the pelvis, world axes (N, P, 3), m."""
        return self.body.fk(self.segment_quat())

    def pelvis_acc_world(self) -> np.ndarray:
        """Pelvis acceleration in the world frame, gravity removed (N, 3),
        m/s²: ``a = R_dev f + g``.  Frames whose accelerometer sample is
        missing hold the previous valid value (zero before the first)."""
        a = Q.rotate(Q.normalize(self.quat[:, PELVIS]), self.acc) + GRAVITY
        if not self.acc_valid.all():
            a = hold_last_valid(a, self.acc_valid, 0.0)
        return a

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
* ``unit_acc[n, d]`` (optional): every unit's specific force in its own
  sensor frame, m/s², same convention (``unit_acc[:, PELVIS]`` is ``acc``);
  :meth:`Take.unit_acc_world` gives the world accelerations.
* ``times``: seconds from the take's first frame, from the TDMA frame counter
  (``frame_index / rate``), never from host arrival time.
* ``measured[s]``: False for a segment that carries no unit (a take of fewer
  than 15 units, e.g. an imported lower-body recording).  Such a segment
  holds its rest pose relative to its parent (:meth:`Take.segment_quat`);
  its device columns are never valid.  A unit not heard yet (or no more)
  for longer than :data:`MAX_BRIDGED_GAP` at the start (end) of a take is
  unknown there, not at the identity quaternion stored for it: its segment
  holds its rest pose relative to its parent too (the stored values stay
  as received; the fill happens when reading).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quat as Q
from .body import BodyModel, N_SEGMENTS, PARENTS, SEGMENT_INDEX, SEGMENTS

#: Standard gravity (m/s²), world frame, Z-up.
GRAVITY = np.array([0.0, 0.0, -9.80665])
PELVIS = SEGMENT_INDEX["pelvis"]

#: Longest dropout (s) that :meth:`Take.segment_quat` and
#: :meth:`Take.pelvis_acc_world` bridge by interpolation; longer ones are
#: held.  0.1 s is 6 frames at 64 Hz: the gaps of random packet loss (1–3
#: frames at 10–30 %) are bridged, a device silent for longer is not.
#: Measured with ``bench/bench_loss.py`` (docs/experiments/tracker-dropouts.md).
MAX_BRIDGED_GAP = 0.1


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


def bridge_gaps(frame_index, valid, max_frames):
    """Where short dropouts can be interpolated, per stream.

    ``frame_index`` (N,) increasing TDMA counter; ``valid`` (N,) or (N, D)
    bool.  Returns ``(prev, nxt, t, bridged)``, each shaped like ``valid``:
    the rows of the last valid sample before and the first valid sample
    after each row, the fraction of the way from one to the other in frame
    time (0..1), and ``bridged`` — True for an invalid row that lies in a gap
    of at most ``max_frames`` missing TDMA frames with valid samples on both
    sides.  ``prev``/``nxt``/``t`` are 0 where ``bridged`` is False.  A
    non-increasing ``frame_index`` bridges nothing.  Vectorised (running
    max / min of the valid rows' indices).
    """
    valid = np.asarray(valid, dtype=bool)
    n = valid.shape[0]
    rows = np.arange(n).reshape((n,) + (1,) * (valid.ndim - 1))
    prev = np.maximum.accumulate(np.where(valid, rows, -1), axis=0)
    nxt = np.flip(np.minimum.accumulate(np.flip(np.where(valid, rows, n), axis=0), axis=0), axis=0)
    fi = np.asarray(frame_index, dtype=np.int64).reshape((n,) + (1,) * (valid.ndim - 1))
    fi_b = np.broadcast_to(fi, valid.shape)
    have = (prev >= 0) & (nxt < n)
    p = np.where(have, prev, 0)
    q = np.where(have, nxt, 0)
    f_prev = np.take_along_axis(fi_b, p, axis=0)
    f_next = np.take_along_axis(fi_b, q, axis=0)
    span = f_next - f_prev
    bridged = ~valid & have & (span > 0) & (span - 1 <= max_frames)
    t = np.where(bridged, (fi_b - f_prev) / np.maximum(span, 1), 0.0)
    return p, q, t, bridged


def edge_runs(frame_index, valid, max_frames):
    """The invalid rows before a stream's first valid sample and after its
    last one ("leading" and "trailing" runs), per stream.

    ``frame_index`` (N,) increasing TDMA counter; ``valid`` (N,) or (N, D)
    bool.  Returns ``(src, filled, unheard)``, each shaped like ``valid``:
    ``filled`` is True for a row of a leading or trailing run of at most
    ``max_frames`` missing TDMA frames (the frames from the take's first
    frame to the stream's first sample, or from its last sample to the
    take's last frame), ``src`` the row it copies (the stream's first valid
    row for a leading run, its last for a trailing one; 0 elsewhere);
    ``unheard`` is True for a row of a longer run, and for every row of a
    stream that is never valid.  Interior gaps are :func:`bridge_gaps`'s.
    Vectorised (the rows of the first and last valid samples)."""
    valid = np.asarray(valid, dtype=bool)
    n = valid.shape[0]
    rows = np.arange(n).reshape((n,) + (1,) * (valid.ndim - 1))
    if n == 0:
        z = np.zeros(valid.shape, bool)
        return np.zeros(valid.shape, np.int64), z, z
    anyv = valid.any(axis=0)
    first = np.where(anyv, np.argmax(valid, axis=0), n)
    last = np.where(anyv, n - 1 - np.argmax(valid[::-1], axis=0), -1)
    fi = np.asarray(frame_index, dtype=np.int64)
    f_first = fi[np.minimum(first, n - 1)]
    f_last = fi[np.maximum(last, 0)]
    lead_short = anyv & (f_first - fi[0] <= max_frames)
    trail_short = anyv & (fi[-1] - f_last <= max_frames)
    lead = rows < first
    trail = rows > last
    filled = (lead & lead_short) | (trail & trail_short)
    unheard = (lead & ~lead_short) | (trail & ~trail_short)
    src = np.where(lead & lead_short, first, np.where(trail & trail_short, last, 0))
    return src.astype(np.int64), filled, unheard


def fill_edges(values, src, filled):
    """``values`` (N, D, ...) with the rows ``filled`` (N, D) replaced by
    row ``src`` (N, D) of the same stream (:func:`edge_runs`); or one
    stream: ``values`` (N, ...), ``src`` / ``filled`` (N,)."""
    if not filled.any():
        return values
    out = values.copy()
    if filled.ndim == 1:
        out[filled] = values[src[filled]]
        return out
    k, d = np.nonzero(filled)
    out[k, d] = values[src[k, d], d]
    return out


def hold_rest_pose(seg_quat, unknown, rest):
    """Segment world orientations (N, 15, 4) where the rows ``unknown``
    (N, 15) bool of a segment hold its rest pose relative to its parent:
    ``q[s] = q[parent] ⊗ conj(rest[p]) ⊗ rest[s]`` (``rest`` (15, 4), the
    body's :attr:`~core.body.BodyModel.rest_quat`); an unknown pelvis is at
    its rest orientation.  The rule of a segment without a unit
    (:attr:`Take.measured`) and of one whose unit is not heard yet.  Parents
    precede children in :data:`core.body.SEGMENTS`, so a chain of unknown
    segments follows the nearest known ancestor.  Vectorised over frames
    (one product per depth of the segment tree)."""
    unknown = np.asarray(unknown, dtype=bool)
    if not unknown.any():
        return seg_quat
    q = np.array(seg_quat, dtype=float, copy=True)
    rest = np.asarray(rest, dtype=float)
    some = unknown.any(axis=0)
    if some[PELVIS]:
        q[:, PELVIS] = np.where(unknown[:, PELVIS, None], rest[PELVIS], q[:, PELVIS])
    for level in _DEPTHS[1:]:          # one product per depth of the tree, parents first
        s = level[some[level]]
        if len(s):
            p = _PARENT_INDEX[s]
            held = Q.mul(q[:, p], Q.mul(Q.conj(rest[p]), rest[s])[None])
            q[:, s] = np.where(unknown[:, s, None], held, q[:, s])
    return q


def _segment_depths():
    """Segment indices grouped by their depth below the pelvis."""
    depth = np.zeros(N_SEGMENTS, int)
    for s in range(1, N_SEGMENTS):     # parents precede children
        depth[s] = depth[PARENTS[s]] + 1
    return [np.flatnonzero(depth == k) for k in range(depth.max() + 1)]


_DEPTHS = _segment_depths()
_PARENT_INDEX = np.asarray(PARENTS)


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
        its quaternion then repeats the last valid one, "held"; identity
        before the first, which :meth:`segment_quat` never uses).
    acc: (N, 3) float pelvis specific force, sensor frame, m/s².
    acc_valid: (N,) bool.
    contact_bits: (N, 15) int8 or None: pressure-insole contact flag per
        device (1 contact, 0 none, -1 unknown); never required.
    unit_acc: (N, 15, 3) float or None: every unit's specific force
        ``f = Rᵀ (a − g)`` in its own sensor frame, m/s² (column PELVIS is
        the pelvis unit's, as ``acc``); invalid samples hold the last valid
        one (zero before any).  None for takes without it (files written
        before the ``UACC`` chunk, networks that send only the pelvis's).
    unit_acc_valid: (N, 15) bool or None (None exactly when ``unit_acc``
        is): the unit's accelerometer sample arrived and is usable.
    body: the performer's body model.
    calibration: {"mount": (15, 4) array, "method": str, ...}.
    header: provenance and settings (source, noise preset, seed, ...),
        JSON-serialisable.
    raw: optional :class:`RawSamples`.
    truth: optional :class:`Truth` (simulations only).
    measured: (15,) bool, the segments that carry a unit (default all);
        an unmeasured segment holds its rest pose relative to its parent
        and its device samples are invalid.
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
    unit_acc: np.ndarray | None = None
    unit_acc_valid: np.ndarray | None = None
    raw: RawSamples | None = None
    truth: Truth | None = None
    measured: np.ndarray | None = None

    def __post_init__(self):
        self.frame_index = np.asarray(self.frame_index, dtype=np.int64).reshape(-1)
        n = len(self.frame_index)
        self.quat = np.asarray(self.quat, dtype=float).reshape(n, N_SEGMENTS, 4)
        self.valid = np.asarray(self.valid, dtype=bool).reshape(n, N_SEGMENTS)
        self.acc = np.asarray(self.acc, dtype=float).reshape(n, 3)
        self.acc_valid = np.asarray(self.acc_valid, dtype=bool).reshape(n)
        if self.unit_acc is not None:
            self.unit_acc = np.asarray(self.unit_acc, dtype=float).reshape(n, N_SEGMENTS, 3)
            if self.unit_acc_valid is None:
                self.unit_acc_valid = np.isfinite(self.unit_acc).all(axis=-1)
            self.unit_acc_valid = np.asarray(self.unit_acc_valid, dtype=bool).reshape(n, N_SEGMENTS)
        elif self.unit_acc_valid is not None:
            raise ValueError("unit_acc_valid without unit_acc")
        if "mount" not in self.calibration:
            self.calibration["mount"] = np.tile(Q.IDENTITY, (N_SEGMENTS, 1))
        self.calibration["mount"] = np.asarray(self.calibration["mount"], dtype=float).reshape(N_SEGMENTS, 4)
        if self.measured is None:
            self.measured = np.ones(N_SEGMENTS, dtype=bool)
        self.measured = np.asarray(self.measured, dtype=bool).reshape(N_SEGMENTS)
        if not self.measured.all():
            self.valid = self.valid & self.measured[None]
            if self.unit_acc_valid is not None:
                self.unit_acc_valid = self.unit_acc_valid & self.measured[None]

    @property
    def unmeasured_segments(self) -> list:
        """Names of the segments that carry no unit (hold their rest pose
        relative to their parent)."""
        return [SEGMENTS[s] for s in np.flatnonzero(~self.measured)]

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

    def on_frame_grid(self):
        """``(take, rows)``: this take with one row for every TDMA frame from
        its first to its last — frames never heard become rows in which
        every device is invalid (values held, contact bits unknown) — and
        ``rows`` (N,), where this take's frames are in it; ``rows`` is None
        when the take already has no gaps (then ``take`` is ``self``).  The
        frame index must be strictly increasing.  Raw samples and truth are
        not carried over."""
        fi = self.frame_index
        if len(fi) < 2 or np.all(np.diff(fi) == 1):
            return self, None
        rows = fi - fi[0]
        slot_src = np.searchsorted(rows, np.arange(rows[-1] + 1), side="right") - 1
        m = len(slot_src)
        valid = np.zeros((m, N_SEGMENTS), bool)
        valid[rows] = self.valid
        acc_valid = np.zeros(m, bool)
        acc_valid[rows] = self.acc_valid
        bits = None
        if self.contact_bits is not None:
            bits = np.full((m, N_SEGMENTS), -1, np.int8)
            bits[rows] = self.contact_bits
        ua = uav = None
        if self.unit_acc is not None:
            ua = self.unit_acc[slot_src]
            uav = np.zeros((m, N_SEGMENTS), bool)
            uav[rows] = self.unit_acc_valid
        grid = Take(self.rate, fi[0] + np.arange(m), self.quat[slot_src], valid, self.acc[slot_src], acc_valid,
                    self.body, calibration=self.calibration, header=self.header, contact_bits=bits,
                    unit_acc=ua, unit_acc_valid=uav, measured=self.measured)
        return grid, rows

    # --------------------------------------------------- derived signals
    def _max_gap_frames(self) -> int:
        """:data:`MAX_BRIDGED_GAP` in frames at this take's rate."""
        return int(round(MAX_BRIDGED_GAP * float(self.rate)))

    def _bridged_device_quat(self):
        """``(q, ok, unheard)``: device quaternions (N, 15, 4) with short
        dropouts slerped between their neighbours and short leading /
        trailing runs filled from the first / last received sample
        (:func:`edge_runs`), the (N, 15) mask of rows measured, bridged or
        so filled, and the (N, 15) mask of rows in a longer leading or
        trailing run (the unit not heard yet, or no more)."""
        q = Q.normalize(self.quat)
        if self.valid.all():
            return q, self.valid.copy(), np.zeros(self.valid.shape, bool)
        gap = self._max_gap_frames()
        prev, nxt, t, br = bridge_gaps(self.frame_index, self.valid, gap)
        if br.any():
            k, d = np.nonzero(br)
            q = q.copy()
            q[k, d] = Q.slerp(q[prev[k, d], d], q[nxt[k, d], d], t[k, d])
        src, filled, unheard = edge_runs(self.frame_index, self.valid, gap)
        q = fill_edges(q, src, filled)
        unheard &= self.measured[None]
        return q, self.valid | br | filled, unheard

    def segment_quat(self) -> np.ndarray:
        """Segment world orientations (N, 15, 4): ``q_dev ⊗ conj(q_mount)``.

        Dropouts of at most :data:`MAX_BRIDGED_GAP` s (that many missing
        frames) between two received samples are filled by slerp between
        them in frame time (a batch conversion can look ahead; the live path
        holds the last sample); longer ones stay held.  A unit's first
        (last) sample also stands for the frames before (after) it when
        they are at most :data:`MAX_BRIDGED_GAP` s.  Over a longer run
        before a unit is first heard (or after it is last heard), and for
        an unmeasured segment (:attr:`measured` False), the segment holds
        its rest pose relative to its parent (:func:`hold_rest_pose`):
        ``q[s] = q[parent] ⊗ conj(rest[parent]) ⊗ rest[s]`` (``rest`` =
        ``body.rest_quat``); such a pelvis is at its rest orientation.  The
        stored :attr:`quat` is left as received."""
        q, _, unheard = self._bridged_device_quat()
        return self._segments(q, unheard)

    def _segments(self, q_dev, unheard=None):
        q = Q.mul(q_dev, Q.conj(self.calibration["mount"])[None])
        unknown = ~self.measured[None] if unheard is None else (unheard | ~self.measured[None])
        q = hold_rest_pose(q, np.broadcast_to(unknown, q.shape[:2]), self.body.rest_quat)
        return Q.make_continuous(q, axis=0)

    def posture(self) -> np.ndarray:
        """Contact points relative to the pelvis, world axes (N, P, 3), m."""
        return self.body.fk(self.segment_quat())

    def _pelvis_acc(self, bridged=None):
        """(a (N, 3), ok (N,)): the world acceleration of :meth:`pelvis_acc_world`
        and the rows where it is measured or bridged (``bridged``: the
        result of :meth:`_bridged_device_quat`, if already at hand)."""
        q, q_ok = (self._bridged_device_quat() if bridged is None else bridged)[:2]
        a = Q.rotate(q[:, PELVIS], self.acc) + GRAVITY
        meas = self.acc_valid & q_ok[:, PELVIS]      # a received sample, rotated by a measured/bridged quaternion
        if meas.all():
            return a, meas
        a = hold_last_valid(a, meas, 0.0)
        gap = self._max_gap_frames()
        prev, nxt, t, br = bridge_gaps(self.frame_index, meas, gap)
        if br.any():
            a[br] = (1.0 - t[br, None]) * a[prev[br]] + t[br, None] * a[nxt[br]]
        src, filled, _ = edge_runs(self.frame_index, meas, gap)
        return fill_edges(a, src, filled), meas | br | filled

    def _unit_acc(self, bridged=None):
        """(a (N, 15, 3), ok (N, 15)) of :meth:`unit_acc_world`, or
        ``(None, None)`` for a take without unit accelerations."""
        if self.unit_acc is None:
            return None, None
        q, q_ok = (self._bridged_device_quat() if bridged is None else bridged)[:2]
        a = Q.rotate(q, self.unit_acc) + GRAVITY
        meas = self.unit_acc_valid & q_ok & np.isfinite(a).all(axis=-1)
        if meas.all():
            return a, meas
        a = hold_last_valid(a, meas, 0.0)
        gap = self._max_gap_frames()
        prev, nxt, t, br = bridge_gaps(self.frame_index, meas, gap)
        if br.any():
            k, d = np.nonzero(br)
            tt = t[k, d][:, None]
            a[k, d] = (1.0 - tt) * a[prev[k, d], d] + tt * a[nxt[k, d], d]
        src, filled, _ = edge_runs(self.frame_index, meas, gap)
        return fill_edges(a, src, filled), meas | br | filled

    def unit_acc_world(self) -> np.ndarray | None:
        """Every unit's acceleration in the world frame, gravity removed
        (N, 15, 3), m/s² — :meth:`pelvis_acc_world` for each unit:
        ``a = R_dev f + g`` with the device quaternions of
        :meth:`segment_quat`'s bridging; where a unit's sample (or its
        quaternion) is missing it is interpolated linearly across gaps of at
        most :data:`MAX_BRIDGED_GAP` s, else held; before the unit's first
        usable sample it is that sample when at most
        :data:`MAX_BRIDGED_GAP` s away, else zero (and not ok).
        It is the acceleration of the *sensor point* (the unit sits at a
        lever arm on its segment), not of the segment's origin.  None for a
        take without :attr:`unit_acc`."""
        return self._unit_acc()[0]

    def unit_acc_ok(self) -> np.ndarray | None:
        """(N, 15) bool: where :meth:`unit_acc_world` is measured or
        bridged (an interior gap or a short leading / trailing run); None for a take without :attr:`unit_acc`."""
        return self._unit_acc()[1]

    def pelvis_ok(self) -> np.ndarray:
        """(N,) bool: frames whose pelvis acceleration (and so its
        quaternion) is measured or bridged (see :meth:`pelvis_acc_world`) —
        what a tracker may use as a measurement; the rest it predicts
        through."""
        return self._pelvis_acc()[1]

    def pelvis_acc_world(self) -> np.ndarray:
        """Pelvis acceleration in the world frame, gravity removed (N, 3),
        m/s²: ``a = R_dev f + g``, ``R_dev`` the pelvis quaternion of
        :meth:`segment_quat`'s bridging.  Where no accelerometer sample (or
        no usable quaternion) is at hand, it is interpolated linearly (frame
        time, world frame) across gaps of at most :data:`MAX_BRIDGED_GAP` s,
        else the previous value is held; before the first usable sample it
        is that sample when at most :data:`MAX_BRIDGED_GAP` s away, else
        zero (and :meth:`pelvis_ok` False)."""
        return self._pelvis_acc()[0]

    def tracker_inputs(self):
        """``(posture (N, P, 3) m, pelvis acceleration (N, 3) m/s², pelvis_ok
        (N,))`` — :meth:`posture`, :meth:`pelvis_acc_world` and
        :meth:`pelvis_ok` from one bridging of the dropouts (what
        :func:`core.trackers.track_take` feeds a tracker)."""
        bridged = self._bridged_device_quat()
        acc, ok = self._pelvis_acc(bridged)
        return self.body.fk(self._segments(bridged[0], bridged[2])), acc, ok

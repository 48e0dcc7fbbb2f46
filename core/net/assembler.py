"""Packets → complete 64 Hz body frames (``docs/frame-assembly.md``).

The :class:`FrameAssembler` turns decoded packets (:class:`core.net.codec.
Packets`, in arrival order) into body frames, one per TDMA frame:

* the frame clock is the TDMA frame counter, unwrapped from 16 bits
  (never host arrival time); the first frame seen keeps its counter value
  as its index;
* a frame is emitted as soon as it is complete: every device the base
  station reported for it (its FRAME_END mask) has arrived, or, without a
  FRAME_END, every *expected* device (seen within the last
  ``expect_frames`` frames);
* an incomplete frame is emitted (its missing devices flagged invalid and
  their last value held) once a packet more than ``window`` frames newer
  arrives — so packets reordered by up to ``window`` frames are still put
  in place, and a missing or late device never blocks the frame;
* frames are emitted in order and without gaps: a TDMA frame of which
  nothing arrived is emitted with every device invalid;
* duplicates (same device, same frame) are dropped, late packets (for a
  frame already emitted) are dropped and counted, a device that comes back
  is picked up at once;
* device values are checked (:func:`core.net.codec.fixed_to_quat`,
  :func:`~core.net.codec.fixed_to_acc`): zero, "no value", non-unit
  quaternions, saturated or missing accelerations and "not converged"
  flags make that sample invalid (held), never an exception;
* a counter discontinuity (the base station restarted, or more than
  ``max_gap`` frames of silence) confirmed by ``confirm`` consecutive
  packets re-bases the clock; a lone packet far off the clock (a corrupted
  packet that passed its CRC) is dropped as an outlier.

The per-packet work is a small state machine (inherently sequential, like
a recursive filter); decoding and value checks are vectorised per batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..body import N_SEGMENTS
from ..take import PELVIS
from ..orientation_filter import FLAG_UNINITIALISED
from .codec import Packets, fixed_to_acc, fixed_to_quat
from .protocol import ACC_SCALE, FRAME_MOD, FRAME_RATE, GYR_SCALE, MAG_SCALE, NO_VALUE, QUAT_NORM_TOL, QUAT_SCALE, SATURATED, Flag, PacketType

_T_QUAT = int(PacketType.QUAT)
_T_QACC = int(PacketType.QUAT_ACC)
_T_RAW = int(PacketType.RAW9)
_T_STATUS = int(PacketType.STATUS)
_T_END = int(PacketType.FRAME_END)


@dataclass
class FrameBlock:
    """k consecutive assembled frames.

    frame_index (k,) int64 unwrapped TDMA counter; quat (k, 15, 4) device
    quaternions (world frame, as decoded, not renormalised; invalid ones
    hold the last valid value, identity before any — stored as received:
    readers treat those rows as unknown, :meth:`core.take.Take.segment_quat`,
    :class:`core.net.live.LiveTracker`); valid (k, 15) bool;
    acc (k, 3) pelvis specific force, sensor frame, m/s² (held when
    invalid); acc_valid (k,); contact_bits (k, 15) int8 (1/0, -1 unknown);
    done_time (k,) host ``time.perf_counter()`` of the bytes that completed
    each frame (for latency measurement only — never the frame clock);
    raw: list of (frame, device, gyr rad/s (3,), acc m/s² (3,), mag µT (3,))
    raw 9-axis samples received in these frames; unit_acc (k, 15, 3) every
    unit's specific force, its sensor frame, m/s² (from QUAT_ACC packets of
    any unit — protocol version 2 — and RAW9 samples; held when invalid,
    zero before any), unit_acc_valid (k, 15) bool (column 0 = ``acc`` /
    ``acc_valid``).
    """

    frame_index: np.ndarray
    quat: np.ndarray
    valid: np.ndarray
    acc: np.ndarray
    acc_valid: np.ndarray
    contact_bits: np.ndarray
    done_time: np.ndarray
    raw: list = field(default_factory=list)
    unit_acc: np.ndarray | None = None
    unit_acc_valid: np.ndarray | None = None

    def __post_init__(self):
        k = len(self.frame_index)
        n_dev = self.quat.shape[1] if self.quat.ndim == 3 else N_SEGMENTS
        if self.unit_acc is None:  # built without unit accelerations: only the pelvis's, from acc
            self.unit_acc = np.zeros((k, n_dev, 3))
            self.unit_acc_valid = np.zeros((k, n_dev), bool)
            if k and n_dev > PELVIS:
                self.unit_acc[:, PELVIS] = self.acc
                self.unit_acc_valid[:, PELVIS] = self.acc_valid

    def __len__(self):
        return len(self.frame_index)

    @classmethod
    def empty(cls, n_dev=N_SEGMENTS):
        return cls(
            np.zeros(0, np.int64), np.zeros((0, n_dev, 4)), np.zeros((0, n_dev), bool), np.zeros((0, 3)),
            np.zeros(0, bool), np.zeros((0, n_dev), np.int8), np.zeros(0),
        )

    @classmethod
    def concat(cls, blocks):
        raw = [r for b in blocks for r in b.raw]  # raw samples of frame-less blocks too
        blocks = [b for b in blocks if len(b)]
        if not blocks:
            out = cls.empty()
            out.raw = raw
            return out
        return cls(
            *(np.concatenate([getattr(b, f) for b in blocks]) for f in ("frame_index", "quat", "valid", "acc", "acc_valid", "contact_bits", "done_time")),
            raw=raw,
            unit_acc=np.concatenate([b.unit_acc for b in blocks]),
            unit_acc_valid=np.concatenate([b.unit_acc_valid for b in blocks]),
        )


@dataclass
class DeviceStats:
    """Per-device counters (cumulative since the assembler started)."""

    packets: int = 0  # data packets accepted into a frame
    bad_values: int = 0  # zero / NaN / non-unit quaternion, not converged
    duplicates: int = 0
    late: int = 0  # arrived after its frame was emitted
    seq_gaps: int = 0  # packets the device sent that never arrived (sequence numbers)
    frames_valid: int = 0
    frames_total: int = 0  # frames since the device was first seen
    last_frame: int | None = None
    status: dict | None = None  # last STATUS: battery_mv, link_quality, rssi_dbm, errors

    @property
    def loss(self) -> float:
        """Fraction of frames since first seen without a valid sample."""
        return 1.0 - self.frames_valid / self.frames_total if self.frames_total else 0.0


def _check_values_scalar(rows):
    """:func:`fixed_to_quat` and :func:`fixed_to_acc` for a few packets."""
    q, qok, a, aok = [], [], [], []
    for r in rows:
        qi = r[0:4]
        qf = [x * QUAT_SCALE for x in qi]
        nrm = math.sqrt(sum(x * x for x in qf))
        q.append(qf)
        qok.append(NO_VALUE not in qi and abs(nrm - 1.0) <= QUAT_NORM_TOL)
        ai = r[4:7]
        a.append([x * ACC_SCALE for x in ai])
        aok.append(all(x != NO_VALUE and abs(x) < SATURATED for x in ai))
    return q, qok, a, aok


def raw_samples(raw, first_frame, rate=FRAME_RATE, n_dev=N_SEGMENTS):
    """``FrameBlock.raw`` tuples → :class:`core.take.RawSamples` (one row per
    frame that carried raw samples; times from the TDMA counter relative to
    ``first_frame``), or None if there are none."""
    from ..take import RawSamples

    if not raw:
        return None
    frames = np.array(sorted({r[0] for r in raw}), dtype=np.int64)
    row = {int(f): i for i, f in enumerate(frames)}
    m = len(frames)
    gyr, acc, mag = (np.zeros((m, n_dev, 3)) for _ in range(3))
    valid = np.zeros((m, n_dev), bool)
    for f, d, g, a, mg in raw:
        i = row[int(f)]
        gyr[i, d], acc[i, d], mag[i, d] = g, a, mg
        valid[i, d] = True
    return RawSamples(rate=float(rate), times=(frames - first_frame) / float(rate), gyr=gyr, acc=acc, mag=mag, valid=valid)


def host_raw_filter(rate=FRAME_RATE, declination_deg=0.0, gyro_range_dps=None, **params):
    """Factory for :class:`FrameAssembler`'s ``raw_filter``: one streaming
    :class:`core.orientation_filter.OrientationFilter` per raw-mode device,
    at the TDMA rate (one raw sample per frame), with its output turned
    from the filter's world (X = magnetic north) into the take's world
    (X = true north) by ``heading_offset = −declination`` (the magnetic
    declination of the site, degrees east; as :func:`core.sim.simulate`'s
    ``Rz(−declination)``).  ``gyro_range_dps``: the raw devices' gyroscope
    full-scale range (°/s, as configured in their hardware; None = unknown):
    the filter's clipped-gyro recovery (``gyr_range``,
    docs/orientation-filter.md) needs it, as the on-board filter of such a
    device has it.  ``params``: other filter parameters."""
    from ..orientation_filter import OrientationFilter

    params = dict(params)
    params.setdefault("heading_offset", -math.radians(float(declination_deg)))
    if gyro_range_dps is not None:
        params.setdefault("gyr_range", math.radians(float(gyro_range_dps)))

    def make(dev):
        return OrientationFilter(float(rate), **params)

    make.rate = float(rate)
    make.at_rate = lambda r: host_raw_filter(r, declination_deg, **params)  # params carries gyr_range  # the same filters at another rate
    return make


#: Most consecutive lost frames (0.25 s) of a raw-mode device that the host
#: filter bridges by integrating the gyro interpolated linearly between the
#: samples before and after the gap; after a longer gap it goes on from the
#: orientation before the gap (a guessed rotation over a long gap is no
#: better than none).
RAW_MAX_BRIDGE = 16
#: A gap (frames) after which the host filter restarts (start-up averaging):
#: 10 s at 64 Hz, e.g. a device switched off and on again.
RAW_RESTART_GAP = 640
#: Samples a raw-mode device's host filter averages for its start (0.25 s
#: at 64 Hz); those frames are flagged invalid.
RAW_INIT_FRAMES = 16


class _Slot:
    __slots__ = ("quat", "arrived", "valid", "acc", "acc_ok", "contact", "mask", "uacc", "uacc_ok")

    def __init__(self, n):
        self.quat = np.zeros((n, 4))
        self.arrived = np.zeros(n, bool)
        self.valid = np.zeros(n, bool)
        self.acc = None
        self.acc_ok = False
        self.uacc = np.zeros((n, 3))
        self.uacc_ok = np.zeros(n, bool)
        self.contact = np.full(n, -1, np.int8)
        self.mask = None


class FrameAssembler:
    """Streaming frame assembly (see the module docstring).

    Parameters: n_devices (15), window (reorder tolerance, frames),
    expect_frames (a device is expected while seen this recently, frames),
    max_gap (a forward jump larger than this is a discontinuity, frames),
    confirm (consecutive far off-clock packets that confirm a discontinuity),
    confirm_reset (consecutive agreeing packets older than the window that
    confirm the counter went back, e.g. the base station restarted),
    rate (Hz, for the rate statistics), stats_window (frames over which
    :meth:`recent` computes per-device rate and loss), raw_filter (optional
    factory ``f(device) -> object with .step(gyr, acc, mag) -> q`` to fuse
    raw-mode devices on the host, e.g. :class:`core.orientation_filter.
    OrientationFilter`), acc_cal (optional {device: :class:`core.accel_calibration.
    AccelCalibration`}: the six-position calibration of raw-mode units,
    applied to their accelerometer samples before the host filter fuses
    them and in ``unit_acc``; the stored raw samples stay as measured).
    """

    def __init__(self, n_devices=N_SEGMENTS, window=2, expect_frames=64, max_gap=640, confirm=4, confirm_reset=32, rate=FRAME_RATE, stats_window=128, raw_filter=None,
                 acc_cal=None):
        self.n = n_devices
        self.window = int(window)
        self.expect_frames = int(expect_frames)
        self.max_gap = int(max_gap)
        self.confirm = int(confirm)
        self.confirm_reset = int(confirm_reset)
        self._stale = 0
        self._stale_abs = 0
        self.rate = float(rate)
        self.raw_filter = raw_filter
        self.acc_cal = dict(acc_cal or {})
        self._raw_filters = {}
        self._raw_last = {}  # device -> (frame, gyr) of the last sample its filter took
        self._raw_init = {}  # device -> samples collected for its filter's start-up
        self.pending: dict[int, _Slot] = {}
        self.next_emit: int | None = None
        self.frontier: int | None = None
        self._ref16 = 0
        self._ref_abs = 0
        self._offcount = 0
        self._off_abs = None
        self.hold_quat = np.tile([1.0, 0.0, 0.0, 0.0], (n_devices, 1))
        self.hold_acc = np.zeros(3)
        self.hold_uacc = np.zeros((n_devices, 3))
        self.last_seen = np.full(n_devices, -(10**12), dtype=np.int64)
        self.first_seen = np.full(n_devices, -1, dtype=np.int64)
        self._dev = [DeviceStats() for _ in range(n_devices)]
        self._ftotal = np.zeros(n_devices, np.int64)
        self._fvalid = np.zeros(n_devices, np.int64)
        self._last_seq = [None] * n_devices
        self.outliers = 0
        self.discontinuities = 0
        self.frames_emitted = 0
        self._recent = np.zeros((int(stats_window), n_devices), bool)
        self._recent_n = 0
        self._out: list = []
        self._out_raw: list = []
        self._now = 0.0
        self._bits = np.arange(n_devices)
        self._first_frame = 0

    # ----------------------------------------------------------- public
    def feed(self, pk: Packets, now: float = 0.0) -> FrameBlock:
        """Process a batch of packets (arrival order); returns the frames
        completed by it (possibly none).  ``now``: host time of arrival,
        only recorded in ``done_time``."""
        self._now = now
        if len(pk):
            self._process(pk)
        self._emit_ready()
        return self._take_out()

    def flush(self, now: float = 0.0) -> FrameBlock:
        """Emit every pending frame (end of stream, or the stream went idle:
        missing devices are flagged, nothing more will come for them)."""
        self._now = now
        self._flush_pending()
        return self._take_out()

    def _flush_pending(self):
        if self.frontier is not None:
            while self.next_emit <= self.frontier:
                self._emit_one()

    @property
    def dev(self) -> list:
        """Per-device :class:`DeviceStats` (cumulative)."""
        for d, st in enumerate(self._dev):
            st.frames_total = int(self._ftotal[d])
            st.frames_valid = int(self._fvalid[d])
        return self._dev

    def set_rate(self, rate):
        """The TDMA rate (Hz) the base station confirmed: the frame clock of
        the rate statistics and of the host raw filters (a ``raw_filter``
        with ``at_rate``, as :func:`host_raw_filter`'s, is rebuilt at it)."""
        rate = float(rate)
        if rate == self.rate:
            return
        self.rate = rate
        if self.raw_filter is not None and hasattr(self.raw_filter, "at_rate"):
            self.raw_filter = self.raw_filter.at_rate(rate)
            self._raw_filters.clear()
            self._raw_last.clear()
            self._raw_init.clear()

    def recent(self):
        """Per-device (rate Hz (n,), loss fraction (n,), seen (n,) bool) over
        the last ``stats_window`` frames (loss of devices never seen: 0)."""
        k = min(self._recent_n, len(self._recent))
        seen = self.first_seen >= 0
        if k == 0:
            return np.zeros(self.n), np.zeros(self.n), seen
        frac = self._recent[:k].mean(axis=0)
        return frac * self.rate, np.where(seen, 1.0 - frac, 0.0), seen

    # --------------------------------------------------------- internals
    def _unwrap(self, f16):
        d = (f16 - self._ref16) % FRAME_MOD
        if d >= FRAME_MOD // 2:
            d -= FRAME_MOD
        return self._ref_abs + d

    def _process(self, pk: Packets):
        types = pk.type.tolist()
        devs = pk.dev.tolist()
        f16s = pk.frame16.tolist()
        seqs = pk.seq.tolist()
        flags = pk.flags.tolist()
        v = pk.values
        if len(pk) <= 8:  # live reads: plain Python is cheaper than numpy's fixed cost
            q, qok, a, aok = _check_values_scalar(v[:, 0:7].tolist())
        else:
            q, qok = fixed_to_quat(v[:, 0:4])
            a, aok = fixed_to_acc(v[:, 4:7])
            qok = qok.tolist()
            aok = aok.tolist()
        for i, t in enumerate(types):
            if t not in (_T_QUAT, _T_QACC, _T_RAW, _T_STATUS, _T_END):
                continue
            dev = devs[i]
            if t != _T_END and dev >= self.n:
                continue
            fa = self._clock(f16s[i])
            if fa is None:
                continue
            if t == _T_STATUS:
                self._status(dev, v[i])
                continue
            if fa < self.next_emit:
                if t != _T_END:
                    self._dev[dev].late += 1
                    self._seq(dev, seqs[i])
                continue
            slot = self.pending.get(fa)
            if slot is None:
                slot = self.pending[fa] = _Slot(self.n)
            if t == _T_END:
                slot.mask = int(v[i, 0])
            else:
                st = self._dev[dev]
                if slot.arrived[dev]:
                    st.duplicates += 1
                    continue
                self._seq(dev, seqs[i])
                slot.arrived[dev] = True
                if self.first_seen[dev] < 0:
                    self.first_seen[dev] = fa
                if fa > self.last_seen[dev]:
                    self.last_seen[dev] = fa
                fl = flags[i]
                if fl & Flag.HAS_CONTACT:
                    slot.contact[dev] = 1 if fl & Flag.CONTACT else 0
                if t == _T_RAW:
                    good, quat = self._raw(dev, fa, v[i])
                    ra, rok = self._raw_acc(dev, v[i])  # a raw unit's accelerometer sample is its acceleration
                    rok = bool(rok) and not (fl & Flag.ACC_SATURATED)
                    slot.uacc[dev], slot.uacc_ok[dev] = ra, rok
                    if dev == PELVIS:  # a raw pelvis unit: its accelerometer sample is the frame's
                        slot.acc, slot.acc_ok = ra, rok
                else:
                    good = qok[i] and not (fl & Flag.NOT_CONVERGED)
                    quat = q[i]
                if good:
                    slot.quat[dev] = quat
                    slot.valid[dev] = True
                    st.packets += 1
                elif good is None:  # a raw sample not fused (no host filter, its start-up, reordered)
                    st.packets += 1
                else:
                    st.bad_values += 1
                if t == _T_QACC:  # protocol version 2: any unit's slot may carry its specific force
                    ok_a = bool(aok[i]) and not (fl & Flag.ACC_SATURATED)
                    slot.uacc[dev], slot.uacc_ok[dev] = a[i], ok_a
                    if dev == PELVIS:
                        slot.acc = a[i]
                        slot.acc_ok = ok_a
            if fa > self.frontier:
                self.frontier = fa

    def _clock(self, f16):
        """Unwrapped frame of a packet, or None if it is an outlier."""
        if self.next_emit is None:
            self._ref16 = f16
            self._ref_abs = f16
            self.next_emit = self.frontier = self._first_frame = f16
            return f16
        fa = self._unwrap(f16)
        far_ahead = fa > self.frontier + self.max_gap
        far_behind = fa < self.next_emit - self.max_gap
        stale = fa < self.next_emit - self.window - 1
        if not (far_ahead or far_behind):
            if not stale:
                self._offcount = 0
                self._stale = 0
                if fa > self._ref_abs:
                    self._ref16, self._ref_abs = f16, fa
                return fa
            # older than the reorder window: a late packet — or, when a long
            # run of them agree, the base station's counter went back (reset)
            if self._stale and abs(fa - self._stale_abs) <= self.window + 1:
                self._stale += 1
            else:
                self._stale = 1
            self._stale_abs = fa
            if self._stale < self.confirm_reset:
                return fa  # the caller counts it late
            self._stale = 0
            return self._rebase(f16, None)
        # far off the clock: an outlier unless confirmed by consecutive
        # packets that agree with each other (within the reorder window)
        if self._offcount and self._off_abs is not None and abs(fa - self._off_abs) <= self.window + 1:
            self._offcount += 1
        else:
            self._offcount = 1
        self._off_abs = fa
        if self._offcount < self.confirm:
            self.outliers += 1
            return None
        self.outliers -= self.confirm - 1  # those were not outliers after all
        self._offcount = 0
        return self._rebase(f16, fa if far_ahead else None)

    def _rebase(self, f16, new_abs):
        """Confirmed discontinuity: emit what we have, map ``f16`` to
        ``new_abs`` (the new position for a jump ahead; ``None``: the frame
        after the last one emitted, for a reset)."""
        self.discontinuities += 1
        self._flush_pending()
        if new_abs is None or new_abs < self.next_emit:
            new_abs = self.next_emit  # continue right after the last emitted frame
        self._ref16, self._ref_abs = f16, new_abs
        self.next_emit = self.frontier = self._first_frame = new_abs
        return new_abs

    def _seq(self, dev, seq):
        last = self._last_seq[dev]
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap < 128:
                self._dev[dev].seq_gaps += gap
                self._last_seq[dev] = seq
        else:
            self._last_seq[dev] = seq

    def _status(self, dev, v):
        self._dev[dev].status = {"battery_mv": int(v[0]), "link_quality": int(v[1]), "rssi_dbm": int(v[2]), "errors": int(v[3])}

    def _raw_acc(self, dev, v):
        """A RAW9 packet's accelerometer sample (m/s², ok), corrected by the
        unit's six-position calibration when there is one."""
        acc, aok = fixed_to_acc(v[3:6])
        cal = self.acc_cal.get(dev)
        if cal is not None:
            acc = cal.apply(acc)
        return acc, aok

    def _raw(self, dev, fa, v):
        gyr = v[0:3] * GYR_SCALE
        acc, aok = fixed_to_acc(v[3:6])
        mag, mok = fixed_to_acc(v[6:9], MAG_SCALE)
        gok = not (np.abs(v[0:3]) >= 32767).any()
        self._out_raw.append((fa, dev, gyr, acc, mag))  # stored as measured
        cal = self.acc_cal.get(dev)
        if cal is not None:
            acc = cal.apply(acc)  # the filter fuses the calibrated sample
        if not (aok and mok and gok):
            return False, None  # a bad value
        if self.raw_filter is None:
            return None, None  # not fused here: no quaternion, not a bad value
        f = self._raw_filters.get(dev)
        last = self._raw_last.get(dev)
        if f is None or dev in self._raw_init:
            return self._raw_start(dev, fa, gyr, acc, mag)
        if last is not None:
            gap = fa - last[0] - 1
            if gap < 0:
                return None, None  # reordered behind a newer sample: the filter cannot step back
            if gap > RAW_RESTART_GAP:  # a very long silence: start afresh from this sample
                self._raw_filters.pop(dev, None)
                return self._raw_start(dev, fa, gyr, acc, mag)
            if gap <= RAW_MAX_BRIDGE:
                nan = np.full(3, np.nan)
                for j in range(1, gap + 1):  # a few lost frames: the gyro interpolated across the gap, no corrections
                    f.step(last[1] + (gyr - last[1]) * (j / (gap + 1)), nan, nan)
            # a longer gap: continue from the orientation before it (the corrections pull it in)
        self._raw_last[dev] = (fa, gyr)
        return self._raw_out(f, f.step(gyr, acc, mag))

    @staticmethod
    def _raw_out(f, q):
        q = np.asarray(q, dtype=float)
        flags = getattr(f, "flags", None)
        if flags is not None and np.any(np.asarray(flags) & FLAG_UNINITIALISED):
            return False, None
        return bool(np.isfinite(q).all() and abs(np.linalg.norm(q) - 1) < 0.02), q

    def _raw_start(self, dev, fa, gyr, acc, mag):
        """Start-up of a raw device's host filter: the first
        :data:`RAW_INIT_FRAMES` samples are collected (their frames flagged
        invalid), the filter is initialised from their mean specific force
        and field (averaging the sensor noise out of the initial tilt and
        heading: one magnetometer sample's noise is worth several degrees of
        heading), then run through them; from then on it steps per frame."""
        buf = self._raw_init.setdefault(dev, [])
        buf.append((fa, gyr, acc, mag))
        self._raw_last[dev] = (fa, gyr)
        if len(buf) < RAW_INIT_FRAMES:
            return None, None  # start-up: no quaternion yet (not a bad value)
        del self._raw_init[dev]
        f = self.raw_filter(dev)
        a0 = np.mean([b[2] for b in buf], axis=0)
        m0 = np.mean([b[3] for b in buf], axis=0)
        probe = self.raw_filter(dev)  # the filter's own initialisation, on the mean sample
        q0 = np.asarray(probe.step(np.zeros(3), a0, m0), dtype=float)
        if hasattr(f, "reset") and np.isfinite(q0).all() and abs(np.linalg.norm(q0) - 1) < 0.02:
            f.reset(q0)
        q = None
        prev = buf[0][0] - 1
        nan = np.full(3, np.nan)
        for fb, g, a, m in buf:
            for _ in range(max(0, min(fb - prev - 1, RAW_MAX_BRIDGE))):
                f.step(g, nan, nan)
            q = f.step(g, a, m)
            prev = fb
        self._raw_filters[dev] = f
        return self._raw_out(f, q)

    def _complete(self, f, slot):
        if slot.mask is not None:
            need = ((slot.mask >> self._bits) & 1).astype(bool)
        elif self.frontier - self._first_frame <= self.window:
            return False  # the device set is not known yet: wait for FRAME_END or the window
        else:
            need = self.last_seen >= f - self.expect_frames
        return bool(np.all(slot.arrived | ~need))

    def _emit_ready(self):
        if self.next_emit is None:
            return
        while self.next_emit <= self.frontier:
            f = self.next_emit
            slot = self.pending.get(f)
            if self.frontier > f + self.window or (slot is not None and self._complete(f, slot)):
                self._emit_one()
            else:
                break

    def _emit_one(self):
        f = self.next_emit
        slot = self.pending.pop(f, None)
        if slot is None:
            slot = _Slot(self.n)
        v = slot.valid
        self.hold_quat[v] = slot.quat[v]
        acc_ok = slot.acc is not None and slot.acc_ok
        if acc_ok:
            self.hold_acc = np.array(slot.acc, dtype=float)
        self._ftotal += self.first_seen >= 0
        self._fvalid += v
        self._recent[self._recent_n % len(self._recent)] = v
        self._recent_n += 1
        contact = np.where(v, slot.contact, -1).astype(np.int8)
        uv = slot.uacc_ok
        self.hold_uacc[uv] = slot.uacc[uv]
        self._out.append((f, self.hold_quat.copy(), v.copy(), self.hold_acc.copy(), acc_ok, contact, self.hold_uacc.copy(), uv.copy()))
        self.next_emit = f + 1
        self.frames_emitted += 1

    def _take_out(self) -> FrameBlock:
        out, self._out = self._out, []
        raw, self._out_raw = self._out_raw, []
        if not out:
            b = FrameBlock.empty(self.n)
            b.raw = raw
            return b
        return FrameBlock(
            frame_index=np.array([o[0] for o in out], np.int64),
            quat=np.stack([o[1] for o in out]),
            valid=np.stack([o[2] for o in out]),
            acc=np.stack([o[3] for o in out]),
            acc_valid=np.array([o[4] for o in out], bool),
            contact_bits=np.stack([o[5] for o in out]),
            done_time=np.full(len(out), self._now),
            raw=raw,
            unit_acc=np.stack([o[6] for o in out]),
            unit_acc_valid=np.stack([o[7] for o in out]),
        )

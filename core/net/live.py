"""Live tracking: the network's frames → posture + pelvis position, as they arrive.

:class:`LiveTracker` runs a :class:`core.net.reader.SerialReader` whose
reader thread, for every assembled frame, computes the segment orientations
(``q_dev ⊗ conj(q_mount)``, :meth:`core.take.Take.segment_quat`), the
posture (:meth:`core.body.BodyModel.fk`) and the pelvis world acceleration
(``a = R f + g``), steps a position tracker (:func:`core.trackers.
make_tracker`; the tracker is optional — without one only the posture is
live) and queues a :class:`LiveBlock`.  A consumer (the Blender add-on's
timer) drains it with :meth:`LiveTracker.get`, which never blocks.

A frame whose pelvis sample (quaternion or accelerometer) is missing is
passed to the tracker as ``valid=False`` (predict only); the frame clock is
the TDMA counter (``dt = Δframe / rate``), never host time.  Until a unit
is first heard its segment holds its rest pose relative to its parent
(:func:`core.take.hold_rest_pose`, the rule of a segment without a unit),
not the identity quaternion the assembler holds for it (there is no
look-ahead to take its first sample, as a batch read of a short leading
gap does).  A tracker that
uses every unit's accelerometer (``uses_units``: ``body``) also gets the
per-unit signals of each frame (:class:`core.trackers.body_inputs.
LiveUnitSignals`, the same quantities :func:`core.trackers.track_take` feeds
it from a take), so the live path and a Bake of the captured take agree.
"""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass

import numpy as np

from .. import quat as Q
from ..body import BodyModel
from ..take import GRAVITY, PELVIS, hold_rest_pose
from .reader import DropOldestQueue, SerialReader



@dataclass
class LiveBlock:
    """k tracked frames: frame_index (k,); seg_quat (k, 15, 4) segment world
    orientations; valid (k, 15); pos (k, 3) pelvis world position, m (NaN
    without a tracker); anchor (k,) int (-1 none); contact_prob (k, P) or
    None; done_time (k,) perf_counter when the frame's last bytes were read;
    ready_time (k,) perf_counter when the tracked frame was queued; late_s
    (k, 15) or None: SlimeVR units' lateness (:class:`core.net.slimevr.SlimeBlock`)."""

    frame_index: np.ndarray
    seg_quat: np.ndarray
    valid: np.ndarray
    pos: np.ndarray
    anchor: np.ndarray
    contact_prob: np.ndarray | None
    done_time: np.ndarray
    ready_time: np.ndarray
    late_s: np.ndarray | None = None  # (k, 15) SlimeVR: how long after each frame's time each unit's next sample came

    def __len__(self):
        return len(self.frame_index)


def available_trackers():
    """Names of the trackers that can run live ([] if core.trackers is missing)."""
    try:
        from ..trackers import TRACKERS
    except ImportError:
        return []
    return [n for n, cls in TRACKERS.items() if not getattr(cls, "needs_truth", False)]


class LiveTracker:
    """Reader + tracker pipeline (see the module docstring).

    port: device path / pyserial URL, or an open pyserial object.
    tracker: registry name (default ``core.trackers.DEFAULT_TRACKER``), or
        ``None`` for posture only.  If the trackers package cannot be
        imported, ``tracker_error`` says why and tracking is off.
    body, calibration: the performer's body model and mounting calibration
        (default: built-in body, identity mounts).
    start_pos: pelvis world position at the first frame, m.
    keep: most tracked frames queued for a consumer that does not drain.
    reader_kw: passed to :class:`SerialReader` (``baudrate``, ``start``,
        ``rate``, ``queue_frames`` — default 0: the reader queues nothing,
        this tracker consumes every frame; ``None`` keeps every assembled
        FrameBlock in ``self.reader`` as well, so that
        :func:`core.net.capture.capture` can record the same stream with
        ``reader=self.reader``).  The tracker is made once the base
        station has confirmed the frame rate (:attr:`rate`).
    fuse_raw, declination_deg: devices in raw 9-axis mode are fused on the
        host (:func:`core.net.assembler.host_raw_filter`), their output
        turned into the true-north world by the site's magnetic
        declination (degrees east); gyro_range_dps: their gyroscope range
        (°/s, None = unknown) for the filter's clipped-gyro recovery;
        acc_cal: their six-position accelerometer calibration
        ({device: :class:`core.accel_calibration.AccelCalibration`}).
    """

    def __init__(self, port, tracker="default", body=None, calibration=None, start_pos=(0.0, 0.0, 0.0), keep=4096, tracker_params=None,
                 declination_deg=0.0, fuse_raw=True, gyro_range_dps=None, acc_cal=None, placement=None, **reader_kw):
        self.body = body or BodyModel.builtin()
        mount = (calibration or {}).get("mount", np.tile(Q.IDENTITY, (15, 1)))
        self._mount_conj = Q.conj(np.asarray(mount, dtype=float).reshape(15, 4))
        self._calibration = calibration
        self._units = None    # per-unit signals for a tracker that uses them (LiveUnitSignals)
        self.tracker = None
        self.tracker_name = None
        self.tracker_error = None
        self._tracker_args = (tracker, start_pos, dict(tracker_params or {}))
        self.rate = float(reader_kw.get("rate") or 64.0)  # until the base station confirms one
        self._q = DropOldestQueue(keep)
        self.keep = keep
        self._last_frame = None
        self._last_seg = None
        self._heard = np.zeros(15, bool)   # units heard since the start (a valid sample)
        self._last_pos = np.full(3, np.nan)
        self.step_times = collections.deque(maxlen=4096)  # seconds of tracking work per frame
        from .slimevr import is_slimevr_url

        if is_slimevr_url(port):
            from .slimevr import open_url

            self.reader = open_url(port, placement=placement, rate=reader_kw.get("rate"), on_block=self._on_block,
                                   on_rate=self._start_tracker, queue_frames=reader_kw.get("queue_frames", 0))
            self.rate = self.reader.rate
            return
        if fuse_raw and "assembler" not in reader_kw:  # raw 9-axis devices: fused on the host (core.orientation_filter)
            from .assembler import host_raw_filter

            reader_kw.setdefault("raw_filter", host_raw_filter(self.rate, declination_deg, gyro_range_dps))
        if acc_cal and "assembler" not in reader_kw:  # six-position calibration of raw-mode units (orient acc-cal)
            reader_kw["acc_cal"] = acc_cal
        # the tracker consumes every frame in on_block: by default nothing is queued in the reader
        # (queue_frames=None keeps every FrameBlock there too, for capture(reader=self.reader))
        reader_kw.setdefault("queue_frames", 0)
        self.reader = SerialReader(port, on_block=self._on_block, on_rate=self._start_tracker, **reader_kw)
        self.rate = self.reader.rate

    def _start_tracker(self, rate):
        """The tracker at the rate the base station confirmed (before START)."""
        self.rate = float(rate)
        tracker, start_pos, params = self._tracker_args
        if tracker is None:
            return
        try:
            from ..trackers import DEFAULT_TRACKER, make_tracker

            name = DEFAULT_TRACKER if tracker == "default" else tracker
            self.tracker = make_tracker(name, self.body, self.rate, start_pos=start_pos, **params)
            self.tracker_name = name
            if getattr(self.tracker, "uses_units", False):   # every unit's accelerometer (the body tracker)
                from ..trackers.body_inputs import LiveUnitSignals

                self._units = LiveUnitSignals(self.body, self._calibration)
        except ImportError as exc:
            self.tracker_error = f"trackers unavailable ({exc})"

    @property
    def dropped(self) -> int:
        """Tracked blocks dropped because :meth:`get` was not called often enough."""
        return self._q.dropped_blocks

    # ------------------------------------------------------------ thread
    def _on_block(self, block):
        t0 = time.perf_counter()
        k = len(block)
        qd = Q.normalize(block.quat)
        seg = Q.mul(qd, self._mount_conj[None])
        heard = self._heard[None] | np.logical_or.accumulate(np.asarray(block.valid, bool), axis=0)
        if k:
            self._heard = heard[-1].copy()
        seg = hold_rest_pose(seg, ~heard, self.body.rest_quat)   # not heard yet: unknown, not the identity held for it
        if self._last_seg is not None:  # sign continuity across blocks too
            seg = Q.make_continuous(np.concatenate([self._last_seg[None], seg]), axis=0)[1:]
        else:
            seg = Q.make_continuous(seg, axis=0)
        self._last_seg = seg[-1].copy()
        pos = np.full((k, 3), np.nan)
        anchor = np.full(k, -1, np.int64)
        probs = None
        if self.tracker is not None:
            from ..trackers.body_inputs import tracker_unit_kw

            posture = self.body.fk(seg)
            accw = Q.rotate(qd[:, PELVIS], block.acc) + GRAVITY
            ok = block.valid[:, PELVIS] & block.acc_valid & np.isfinite(accw).all(axis=1)
            accw = np.where(np.isfinite(accw), accw, 0.0)
            units = None
            if self._units is not None and block.unit_acc is not None:
                units = self._units.block(qd, seg, block.unit_acc, block.unit_acc_valid, block.valid)
            for i in range(k):
                fi = int(block.frame_index[i])
                dt = 1.0 / self.rate if self._last_frame is None else (fi - self._last_frame) / self.rate
                self._last_frame = fi
                if not dt > 0:  # never happens with the assembler's ordered frames; survive it anyway
                    pos[i] = self._last_pos
                    continue
                ukw = {} if units is None else tracker_unit_kw(*(u[i] for u in units))
                r = self.tracker.step(posture[i], accw[i], dt, valid=bool(ok[i]), **ukw)
                pos[i] = r.pos
                anchor[i] = r.anchor
                if r.contact_prob is not None:
                    if probs is None:
                        probs = np.zeros((k, len(r.contact_prob)))
                    probs[i] = r.contact_prob
            self._last_pos = pos[-1].copy()
        now = time.perf_counter()
        self.step_times.append((now - t0) / max(k, 1))
        self._q.put(LiveBlock(block.frame_index, seg, block.valid, pos, anchor, probs, block.done_time, np.full(k, now),
                               getattr(block, "late_s", None)))

    # ---------------------------------------------------------- consumer
    def get(self) -> list:
        """Every tracked block queued since the last call (never blocks)."""
        return self._q.take_all()

    def latest_position(self):
        return self._last_pos.copy()

    def stats(self) -> dict:
        s = self.reader.stats()
        s["tracker"] = self.tracker_name
        s["position"] = self._last_pos.copy()
        s["step_time_s"] = float(np.median(self.step_times)) if self.step_times else 0.0
        return s

    @property
    def error(self):
        return self.reader.error

    def close(self):
        self.reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

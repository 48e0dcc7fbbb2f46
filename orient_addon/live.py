"""Live preview: reader thread → queue → ``bpy.app.timers`` on the main thread.

Threads and what they touch
---------------------------
* The **reader thread** (:meth:`LiveSession._run`) pulls frames from a
  *source* (the base station on a serial port through :mod:`core.net`, or a
  take replayed in real time), and does everything that needs no Blender:
  writes the frame to disk when recording (:class:`core.takefile.TakeWriter`,
  crash-safe, never only in memory), collects calibration samples, applies
  the mounting calibration, runs the position tracker's ``step``, keeps the
  per-device statistics, and puts ``(frame_index, segment quats, pelvis
  position)`` on a bounded queue.  It never touches ``bpy``.
* The **timer** (:meth:`LiveSession.tick`, main thread) drains the queue,
  keeps only the newest frame and poses the armature (one ``foreach_get`` /
  ``foreach_set`` over the pose bones): the viewport shows the latest pose,
  never a backlog.

What the two threads share, and how
* Calibration: the main thread posts a request (:meth:`start_calibration`)
  under ``_clock``; the reader thread picks it up at its next frame, owns
  the sample window alone, and publishes the result — the new
  ``calibration``, mounts and restarted tracker, swapped together — under
  the same lock, unless a newer request came in meanwhile (then the window
  that was cut short is thrown away).
* Recording: the writer is used under ``_wlock`` by both threads.
* Stopping: :meth:`stop` signals, joins, and closes the source only once the
  reader has exited; a reader still inside ``read`` closes it itself when
  it ends.  The take file is closed under ``_wlock`` either way, so it is
  complete on disk when :meth:`stop` returns.

Under ``blender -b`` timers do not run; tests call :meth:`tick` directly.

A *source* is any object with ``read(timeout) -> list[LiveFrame]`` (empty on
timeout; raises ``EOFError`` when it ends), ``close()`` and optionally
``status() -> dict`` (battery etc.).
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass

import numpy as np

from .compat import Q, assembler, body_inputs, basestation, body as B, calibration, capture, errors, reader, take as _take, takefile, trackers

GRAVITY = _take.GRAVITY
PELVIS = _take.PELVIS


class FrameSignals:
    """One frame of what :class:`core.take.Take` derives for a whole take,
    for the live path: the same building blocks (``core.quat``,
    ``BodyModel.fk``, ``core.take.GRAVITY``) in the same order as
    ``Take.segment_quat`` / ``Take.posture`` / ``Take.pelvis_acc_world``
    (core/take.py), so live and batch agree (tests/test_blender_keying.py
    checks it).  Keeps the last valid pelvis acceleration, as the batch
    path holds it over missing accelerometer samples, and which units have
    been heard: before its first sample a segment holds its rest pose
    relative to its parent (``core.take.hold_rest_pose``), not the identity
    held for its unit.
    """

    def __init__(self, body, mount):
        self.body = body
        self.mount_conj = Q.conj(np.asarray(mount, dtype=float))
        self._acc_held = np.zeros(3)
        self._heard = np.zeros(B.N_SEGMENTS, bool)

    def segments(self, quat, valid=None):
        """Segment world orientations (15, 4): ``q_dev ⊗ conj(q_mount)``;
        ``valid`` (15,) bool, this frame's received units (None: all)."""
        seg = Q.mul(Q.normalize(np.asarray(quat, dtype=float)), self.mount_conj)
        self._heard |= True if valid is None else np.asarray(valid, dtype=bool)
        if self._heard.all():
            return seg
        return _take.hold_rest_pose(seg[None], ~self._heard[None], self.body.rest_quat)[0]

    def posture(self, seg):
        """Contact points relative to the pelvis, world axes (P, 3), m."""
        return self.body.fk(seg)

    def pelvis_acc_world(self, quat, acc, acc_valid):
        """Pelvis acceleration, world frame, gravity removed (3,), m/s²:
        ``R_dev f + g``; a missing sample holds the previous valid one
        (zero before the first)."""
        if acc_valid:
            q = Q.normalize(np.asarray(quat, dtype=float)[PELVIS])
            self._acc_held = Q.rotate(q, np.asarray(acc, dtype=float)) + GRAVITY
        return self._acc_held


@dataclass
class LiveFrame:
    """One network frame: frame_index (TDMA counter, int); quat (15, 4)
    device orientations, world; valid (15,) bool; acc (3,) pelvis specific
    force, sensor frame, m/s²; acc_valid bool; contact_bits (15,) int8 or
    None; unit_acc (15, 3) every unit's specific force, sensor frames, m/s²,
    and unit_acc_valid (15,) bool, or None (a source without them)."""

    frame_index: int
    quat: np.ndarray
    valid: np.ndarray
    acc: np.ndarray
    acc_valid: bool = True
    contact_bits: np.ndarray | None = None
    unit_acc: np.ndarray | None = None
    unit_acc_valid: np.ndarray | None = None


class TakeReplaySource:
    """Replays a :class:`core.take.Take` as live frames, paced at its rate
    (``realtime=False``: as fast as asked, for tests and benchmarks)."""

    def __init__(self, take, realtime=True, loop=False):
        self.take = take
        self.realtime = realtime
        self.loop = loop
        self.k = 0
        self.t0 = None
        self.closed = False

    def read(self, timeout=0.1):
        if self.closed:
            raise EOFError("source closed")
        tk = self.take
        if self.k >= tk.n_frames:
            if not self.loop:
                raise EOFError("end of take")
            self.k = 0
            self.t0 = None
        if self.realtime:
            now = time.monotonic()
            if self.t0 is None:
                self.t0 = now - self.k / tk.rate
            due = int((now - self.t0) * tk.rate) + 1
            if due <= self.k:
                time.sleep(min(timeout, (self.k - due + 1) / tk.rate))
                return []
            stop = min(due, tk.n_frames)
        else:
            stop = min(self.k + 1, tk.n_frames)
        ua = getattr(tk, "unit_acc", None)
        out = [LiveFrame(int(tk.frame_index[i]), tk.quat[i], tk.valid[i], tk.acc[i], bool(tk.acc_valid[i]),
                         None if tk.contact_bits is None else tk.contact_bits[i],
                         None if ua is None else ua[i], None if ua is None else tk.unit_acc_valid[i])
               for i in range(self.k, stop)]
        self.k = stop
        return out

    def status(self):
        return {}

    def close(self):
        self.closed = True


def _frames_of_block(block):
    """A :class:`core.net.assembler.FrameBlock` as LiveFrames."""
    return [LiveFrame(int(block.frame_index[i]), block.quat[i], block.valid[i], block.acc[i],
                      bool(block.acc_valid[i]), block.contact_bits[i], block.unit_acc[i], block.unit_acc_valid[i])
            for i in range(len(block))]


class NetSource:
    """The base station through :class:`core.net.reader.SerialReader` (its
    own thread decodes and assembles; :meth:`read` hands over the frames).

    ``port``: device path or pyserial URL (a pty path for the simulated
    network).  Errors opening it are :class:`OrientInputError` with the fix.
    """

    def __init__(self, port, rate=64.0, baudrate=921600, keep=None):
        self.port = port
        self.rate = float(rate)
        # raw 9-axis devices (no on-board fusion) are fused on the host, one
        # streaming orientation filter each (docs/frame-assembly.md, host fusion);
        # declination 0: the take's world is magnetic-north referenced
        raw_filter = assembler.host_raw_filter(self.rate)
        self.reader = reader.SerialReader(port, baudrate=baudrate, queue_frames=None, raw_filter=raw_filter)
        # the frame rate the base station confirmed (SET_RATE's ACK), which
        # the assembler and the host raw filters already run at
        self.rate = float(self.reader.rate)
        self._keep = keep  # objects to close with the source (simulated base station)

    def read(self, timeout=0.05):
        r = self.reader
        if not r.wait(timeout):
            if r.error is not None:
                raise r.error
            if not r.alive:
                raise EOFError("reader stopped")
            return []
        block = r.get()
        if not len(block) and r.error is not None:
            raise r.error
        return _frames_of_block(block)

    def status(self):
        st = self.reader.stats()
        seg_index = {n: i for i, n in enumerate(B.SEGMENTS)}
        batt = {}
        for seg, d in (st.get("status") or {}).items():
            if isinstance(d, dict) and d.get("battery_mv") is not None:
                batt[seg_index.get(seg, seg)] = float(d["battery_mv"])
        return {
            "live": int(np.sum(st["seen"])) if st.get("seen") is not None else None,
            "rate_hz": np.asarray(st["rate_hz"], dtype=float).round(1).tolist(),
            "loss": np.asarray(st["loss"], dtype=float).round(3).tolist(),
            "battery_mv": batt,
            "crc_errors": int(st.get("crc_errors", 0)),
        }

    def close(self):
        self.reader.close()
        if self._keep is not None:
            self._keep.close()


class SimulatedNetwork:
    """A take served by :class:`core.net.basestation.BaseStation` on a
    pseudo-terminal (POSIX only), in a thread of this process; the add-on
    connects to the pty's device path like to real hardware."""

    def __init__(self, take, speed=1.0, loop=True, **faults):
        import os

        if not hasattr(os, "openpty"):
            raise OSError("the simulated network needs pseudo-terminals (Linux or macOS)")
        self.master, self.slave = os.openpty()
        try:
            import tty

            tty.setraw(self.slave)
        except (ImportError, OSError):
            pass
        os.set_blocking(self.master, False)
        self.port = os.ttyname(self.slave)
        import io

        self.station = basestation.BaseStation(take, self.master, speed=speed, loop=loop, out=io.StringIO(), **faults)
        self.thread = threading.Thread(target=self._serve, name="orient-sim-basestation", daemon=True)
        self.error = None
        self.thread.start()

    def _serve(self):
        try:
            self.station.run()
        except Exception as exc:  # reported by close()/the reader seeing the stream end
            self.error = exc

    def close(self):
        import os

        self.station.stop_requested = True
        self.thread.join(timeout=2.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


def open_serial_source(port, rate=64.0):
    """A :class:`NetSource` on a real port (raises OrientInputError)."""
    return NetSource(port, rate)


def open_simulated_source(path, speed=1.0, loop=True):
    """Serve the take at ``path`` over a pty and connect to it: returns
    (source, take)."""
    take = takefile.read_take(path)
    sim = SimulatedNetwork(take, speed=speed, loop=loop)
    try:
        src = NetSource(sim.port, take.rate, keep=sim)
    except Exception:
        sim.close()
        raise
    return src, take


class DeviceStats:
    """Per-device received rate (Hz) and loss over a sliding window of
    frames, from the frames' ``valid`` flags (reader thread)."""

    def __init__(self, rate, window_s=2.0):
        self.rate = float(rate)
        self.n = max(int(window_s * rate), 1)
        self.ring = np.zeros((self.n, B.N_SEGMENTS), dtype=bool)
        self.seen = np.zeros((self.n,), dtype=bool)
        self.k = 0
        self.frames = 0

    def add(self, valid):
        i = self.k % self.n
        self.ring[i] = valid
        self.seen[i] = True
        self.k += 1
        self.frames += 1

    def snapshot(self):
        m = max(int(self.seen.sum()), 1)
        got = self.ring[self.seen].sum(axis=0) if self.seen.any() else np.zeros(B.N_SEGMENTS)
        frac = got / m
        return {
            "live": int((self.ring[(self.k - 1) % self.n] if self.k else np.zeros(B.N_SEGMENTS, bool)).sum()),
            "rate_hz": (frac * self.rate).round(1).tolist(),
            "loss": (1.0 - frac).round(3).tolist(),
            "frames": self.frames,
        }


class LiveSession:
    """A running live preview onto one armature.

    Parameters
    ----------
    source: frame source (see module docstring).
    body: the performer's :class:`core.body.BodyModel`.
    rate: frame rate, Hz.
    solver: :class:`.keying.BoneSolver` for the target armature (main
        thread use only).
    tracker: registry name for live root motion ("default":
        :data:`core.trackers.DEFAULT_TRACKER`), or None (posture only).  A
        tracker that uses every unit's accelerometer (``uses_units``, the
        ``body`` tracker) gets them through
        :class:`core.trackers.body_inputs.LiveUnitSignals`, as
        :class:`core.net.live.LiveTracker` feeds it, so the preview tracks
        like a Bake of the recorded take.
    tracker_params: its parameters.
    calibration: ``{"mount": (15, 4), ...}`` or None (identity mounts).
    """

    TIMER_INTERVAL = 1.0 / 60.0

    def __init__(self, source, body, rate, solver=None, tracker="default", tracker_params=None,
                 calibration=None, start_pos=None, queue_size=256):
        self.source = source
        self.body = body
        self.rate = float(rate)
        self.solver = solver
        self.queue = queue.Queue(maxsize=queue_size)
        self.calibration = dict(calibration or {})
        self.calibration.setdefault("mount", np.tile(Q.IDENTITY, (B.N_SEGMENTS, 1)))
        self._signals = FrameSignals(body, self.calibration["mount"])
        self.tracker_name = trackers.DEFAULT_TRACKER if tracker == "default" else tracker
        self.tracker_params = dict(tracker_params or {})
        # default start: standing, pelvis origin above the floor (z = 0) at its rest height
        self.start_pos = (np.array([0.0, 0.0, standing_pelvis_height(body)]) if start_pos is None
                          else np.asarray(start_pos, dtype=float))
        self.tracker, self._units = self._make_tracker()
        self._unit_acc_on = False  # a unit other than the pelvis sent its acceleration: the take stores every unit's
        self.stats = DeviceStats(rate)
        self.status = {"state": "idle"}
        self.error = None
        self.writer = None
        self.record_path = None
        self.record_error = None
        self._wlock = threading.Lock()  # the writer (both threads)
        self._clock = threading.Lock()  # calibration request, result and model swap (both threads)
        self._calib_req = None  # (serial, pose, n_needed): posted by the main thread
        self._calib_serial = 0  # serial of the newest request
        self._calib = None  # (serial, pose, n_needed, quats, valid, frame indices): the reader's window
        self.calib_result = None
        self._slock = threading.Lock()
        self._source_closed = False
        self._reader_done = False  # the reader thread has finished (set under _slock)
        self._abandoned = False  # stop() returned while the reader still ran (set under _slock)
        self.last_processed = None  # frame_index of the newest frame the reader processed
        self._stop = threading.Event()
        self._thread = None
        self._timer_registered = False
        self.last_frame_index = None
        #: the newest frame's contact points, world m (P, 3), and their contact probabilities (P,)
        #: (main thread; None before the first tracked frame) — drawn by :mod:`.contacts_overlay`
        self.contacts = None
        self.applied = 0
        self.dropped = 0
        self.tick_times = []

    # ------------------------------------------------------------- control
    def _make_tracker(self, calibration=None):
        """(tracker, per-unit signals or None) from the start position; the
        per-unit signals' lever arms come from ``calibration`` (default the
        session's)."""
        if not self.tracker_name:
            return None, None
        trk = trackers.make_tracker(self.tracker_name, self.body, self.rate, start_pos=self.start_pos,
                                    **self.tracker_params)
        units = None
        if getattr(trk, "uses_units", False):
            units = body_inputs.LiveUnitSignals(self.body, self.calibration if calibration is None else calibration)
        return trk, units

    def start(self, timers=True):
        """Start the reader thread (and, in the UI, the timer)."""
        self._stop.clear()
        self._reader_done = self._abandoned = False
        self.status = {"state": "running"}  # before the thread: a short source may end at once
        self.contacts = None
        self._thread = threading.Thread(target=self._run, name="orient-live-reader", daemon=True)
        self._thread.start()
        if timers:
            import bpy

            bpy.app.timers.register(self._timer, first_interval=0.0)
            self._timer_registered = True

    def stop(self, timeout=2.0):
        """Stop reading, close the recording and the source.

        Signals the reader thread and waits up to ``timeout`` s for it.  The
        take file is closed either way (under the writer lock, so the take
        is complete on disk when this returns).  The source is closed only
        once the reader has exited: if it is still inside ``read``, it
        closes the source itself when it ends, and ``status`` says so.
        Returns True if the reader has exited."""
        self._stop.set()
        if self._timer_registered:
            import bpy

            if bpy.app.timers.is_registered(self._timer):
                bpy.app.timers.unregister(self._timer)
            self._timer_registered = False
        if self._thread is not None:
            self._thread.join(timeout=timeout)
        self.stop_recording()
        with self._slock:
            if self._thread is not None and not self._reader_done:
                self._abandoned = True  # the reader closes the source when it ends
                self.status = dict(self.status, state="stopping",
                                   message="the reader is still waiting on the source; it closes it when it ends")
                return False
            self._close_source()
        self.status = dict(self.status, state="stopped")
        return True

    def _close_source(self):
        """Close the source once (caller holds ``_slock``)."""
        if self._source_closed:
            return
        self._source_closed = True
        try:
            self.source.close()
        except OSError:
            pass

    @property
    def running(self):
        return self._thread is not None and self._thread.is_alive()

    def start_recording(self, path, header=None):
        """Write every frame from now on to ``path`` (crash-safe take file,
        flushed at least every second by the writer)."""
        with self._clock:  # the mounts in force now (the reader thread may be swapping them)
            calibration = self.calibration
        hdr = {"source": "live", "recorded_with": "orient_mocap", "start_pos": self.start_pos.tolist(),
               "calibrated": bool(calibration.get("method"))}
        hdr.update(header or {})
        w = takefile.TakeWriter(path, self.body, self.rate, calibration=calibration, header=hdr)
        with self._wlock:
            self.writer = w
            self.record_path = path
            self.record_error = None  # a new take: an earlier take's failure no longer applies

    def stop_recording(self):
        """Close the take file (idempotent).  A failure closing it (disk
        full) goes to :attr:`record_error`.  Returns the take's path."""
        with self._wlock:
            w, self.writer = self.writer, None
            if w is not None:
                try:
                    w.close(stats=self._link_stats())
                except (OSError, ValueError) as exc:
                    self._recording_failed(exc, None)
        return self.record_path

    def _link_stats(self):
        """The link's counters for the take's STAT chunk (CRC errors,
        duplicates, late packets, per-device loss), or None without a
        network source (takes previewed from a file)."""
        rd = getattr(self.source, "reader", None)
        if rd is None:
            return None
        return capture.link_stats(rd)

    def _recording_failed(self, exc, w):
        """Record ``exc`` as the recording's error, abort-close ``w`` (held
        under ``_wlock``): the frames written so far stay readable."""
        self.record_error = f"recording stopped: {exc}"
        self.status = dict(self.status, message=self.record_error)
        if w is not None:
            try:
                w.close(aborted=True)
            except (OSError, ValueError):
                pass

    def start_calibration(self, pose="T", seconds=1.0):
        """Collect ``seconds`` of frames, then compute the mounts
        (:func:`core.calibration.compute_mounts`) in the reader thread; the
        result (or the user error) appears in :attr:`calib_result`."""
        with self._clock:
            self._calib_serial += 1
            self._calib_req = (self._calib_serial, pose, max(int(round(seconds * self.rate)), 2))
            self.calib_result = None

    # ---------------------------------------------------- reader thread side
    def _run(self):
        try:
            while not self._stop.is_set():
                try:
                    frames = self.source.read(0.05)
                except EOFError:
                    self.status = dict(self.status, state="ended")
                    break
                for fr in frames:
                    self.process(fr)
        except Exception as exc:  # reported in the panel; the thread ends
            self.error = exc
            self.status = dict(self.status, state="error", message=str(exc))
        finally:
            with self._wlock:
                if self.writer is not None:
                    try:
                        self.writer.flush()
                    except (OSError, ValueError) as exc:  # disk full: report it, keep what is on disk
                        w, self.writer = self.writer, None
                        self._recording_failed(exc, w)
            with self._slock:
                self._reader_done = True
                if self._abandoned:  # stop() gave up waiting for this thread: close what it left
                    self.stop_recording()
                    self._close_source()

    def process(self, fr: LiveFrame):
        """Everything per frame that needs no Blender (reader thread)."""
        with self._wlock:
            if self.writer is not None:
                try:
                    # as core.net.capture: every unit's acceleration once a unit other than the pelvis sent one
                    if fr.unit_acc_valid is not None and not self._unit_acc_on:
                        self._unit_acc_on = bool(np.delete(np.asarray(fr.unit_acc_valid, bool), PELVIS).any())
                    ukw = ({"unit_acc": np.asarray(fr.unit_acc)[None], "unit_acc_valid": np.asarray(fr.unit_acc_valid)[None]}
                           if self._unit_acc_on else {})
                    self.writer.append([fr.frame_index], np.asarray(fr.quat)[None], np.asarray(fr.valid)[None],
                                       np.asarray(fr.acc)[None], [fr.acc_valid],
                                       None if fr.contact_bits is None else np.asarray(fr.contact_bits)[None], **ukw)
                except (OSError, ValueError) as exc:
                    # disk full, file removed, counter went backwards: stop recording, keep previewing;
                    # the frames written so far stay readable (append-only format)
                    w, self.writer = self.writer, None
                    self._recording_failed(exc, w)
        if self._calib_req is not None or self._calib is not None:
            self._collect_calibration(fr)
        sig, tracker, units = self._signals, self.tracker, self._units  # replaced only by this thread (_collect_calibration)
        seg = sig.segments(fr.quat, fr.valid)
        pos = None
        prob = None
        posture = None
        acc_w = sig.pelvis_acc_world(fr.quat, fr.acc, bool(fr.acc_valid))
        if tracker is not None:
            # as core.trackers.track_take: a frame is measured when the pelvis unit's quaternion and
            # accelerometer sample both arrived; other devices' dropouts are held quaternions
            ok = bool(fr.acc_valid) and bool(np.asarray(fr.valid)[PELVIS])
            posture = sig.posture(seg)
            ukw = {}
            if units is not None and fr.unit_acc is not None:
                u = units.block(Q.normalize(np.asarray(fr.quat, float))[None], seg[None], np.asarray(fr.unit_acc)[None],
                                np.asarray(fr.unit_acc_valid)[None], np.asarray(fr.valid)[None])
                if u is not None:
                    ukw = body_inputs.tracker_unit_kw(*(x[0] for x in u))
            r = tracker.step(posture, acc_w, 1.0 / self.rate, valid=ok, **ukw)
            pos, prob = r.pos, r.contact_prob
        self.last_processed = fr.frame_index
        self.stats.add(np.asarray(fr.valid, dtype=bool))
        if self.stats.frames % 16 == 1:
            snap = self.stats.snapshot()
            snap.update(self.source.status() if hasattr(self.source, "status") else {})
            self.status = dict(self.status, **snap)
        item = (fr.frame_index, seg, pos, prob, posture)
        try:
            self.queue.put_nowait(item)
        except queue.Full:  # the UI is behind: drop the oldest, keep the newest
            try:
                self.queue.get_nowait()
                self.dropped += 1
            except queue.Empty:
                pass
            self.queue.put_nowait(item)

    def _collect_calibration(self, fr):
        """Reader thread: take up the newest request (dropping a window cut
        short by it), add this frame, and once the window is full compute
        the mounts and publish them — unless a newer request arrived while
        computing."""
        with self._clock:
            req, self._calib_req = self._calib_req, None
        if req is not None:
            self._calib = req + ([], [], [])
        serial, pose, need, qs, vs, fis = self._calib
        qs.append(np.asarray(fr.quat, dtype=float))
        vs.append(np.asarray(fr.valid, dtype=bool))
        fis.append(int(fr.frame_index))
        if len(qs) < need:
            return
        self._calib = None
        try:
            cal = calibration.compute_mounts(np.stack(qs), self.body, pose, valid=np.stack(vs), source="live",
                                             measured=getattr(self.source, "measured", None))  # a sparse set (SlimeVR)
        except errors.OrientInputError as exc:
            cal = exc
        else:
            cal["window_frames"] = [fis[0], fis[-1]]
            sig = FrameSignals(self.body, cal["mount"])
            sig._acc_held = self._signals._acc_held.copy()
            sig._heard = self._signals._heard.copy()
            tracker, units = self._make_tracker(cal)  # restart the path from the start position
        with self._clock:
            if serial != self._calib_serial:  # superseded while computing: the new window decides
                return
            if not isinstance(cal, Exception):
                self.calibration, self._signals, self.tracker, self._units = cal, sig, tracker, units
            self.calib_result = cal

    # ------------------------------------------------------- main-thread side
    def tick(self):
        """Apply the newest queued frame to the armature (main thread).
        Returns the number of frames drained."""
        t0 = time.perf_counter()
        last = None
        n = 0
        while True:
            try:
                last = self.queue.get_nowait()
                n += 1
            except queue.Empty:
                break
        if last is not None and self.solver is not None:
            fi, seg, pos, prob, posture = last
            self.solver.apply_pose(seg, pos)
            self.last_frame_index = fi
            self.applied += 1
            if prob is not None and posture is not None and pos is not None:
                self.contacts = (np.asarray(pos) + np.asarray(posture), np.asarray(prob))
        self.tick_times.append(time.perf_counter() - t0)
        if len(self.tick_times) > 4096:
            del self.tick_times[:2048]
        return n

    def _timer(self):
        if self._stop.is_set():
            self._timer_registered = False
            return None
        if last_obj_invalid(self.solver):
            self._stop.set()
            self._timer_registered = False
            return None
        if self.tick():
            _redraw_viewports()
        return self.TIMER_INTERVAL


def standing_pelvis_height(body):
    """Height (m) of the pelvis origin above the soles in the rest pose."""
    return float(-body.rest_points()[:, 2].min())


def _redraw_viewports():
    import bpy

    wm = bpy.context.window_manager
    for win in getattr(wm, "windows", ()):
        for area in win.screen.areas:
            if area.type in {"VIEW_3D", "PROPERTIES"}:
                area.tag_redraw()


def last_obj_invalid(solver):
    """True if the target armature was deleted (its RNA is gone)."""
    if solver is None:
        return False
    try:
        solver.obj.name
    except ReferenceError:
        return True
    return False


# the one session of the UI (module level: survives panel redraws)
SESSION: LiveSession | None = None


def current():
    return SESSION


def set_current(session):
    global SESSION
    if SESSION is not None and SESSION is not session:
        SESSION.stop()
    SESSION = session

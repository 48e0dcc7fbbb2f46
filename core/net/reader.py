"""The serial reader thread: base-station bytes → frames, off the consumer's thread.

:class:`SerialReader` opens a real port (``/dev/ttyUSB0``, ``COM3``; see
:func:`list_ports`) or any pyserial URL (``loop://``, ``socket://host:port``,
a pty path), runs a daemon thread that reads whatever bytes
are waiting, decodes them (:class:`core.net.codec.StreamDecoder`, vectorised)
and assembles frames (:class:`core.net.assembler.FrameAssembler`).  Frames
go into a queue that the consumer drains without ever blocking
(:meth:`SerialReader.get`); an optional ``on_block`` callback runs in the
reader thread for work that must follow every frame at once (live
tracking).  Per-device packet rate and loss: :meth:`SerialReader.stats`.
Before START it agrees the frame rate with the base station (SET_RATE and
its ACK; a refusal is an :class:`OrientInputError`), and on closing it
sends STOP and reads on until STOP's ACK, so nothing sent is left unread.

Errors are reported in words a user can act on: a missing port lists the
ports that exist, a permission error names the dialout group, a port that
vanishes mid-stream (cable pulled) ends the thread with
:class:`PortVanishedError` in :attr:`SerialReader.error` — frames already
received stay in the queue.
"""

from __future__ import annotations

import collections
import errno
import os
import sys
import threading
import time

import numpy as np

from ..body import SEGMENTS
from ..errors import OrientInputError
from .assembler import FrameAssembler, FrameBlock
from .codec import StreamDecoder, encode_packet
from .protocol import BASE_ID, AckResult, PacketType

#: The network's frame rates (protocol §4, SET_RATE), the host's preference first.
NETWORK_RATES = (64, 32, 16)


class PortVanishedError(OSError):
    """The serial port stopped working mid-stream (cable pulled, base station
    reset, the serving process exited)."""

    def __init__(self, port, detail=""):
        self.port = port
        super().__init__(f"{port}: the serial port went away ({detail or 'cable pulled or base station reset'})")


def list_ports():
    """Serial ports on this machine: [(device, description), ...]."""
    try:
        from serial.tools import list_ports as lp

        return [(p.device, p.description) for p in lp.comports()]
    except Exception:  # pragma: no cover - platform without enumeration
        return []


def _is_url(port: str) -> bool:
    return "://" in port


def _permission_fix():
    if sys.platform.startswith("linux"):
        return "read/write permission: add your user to the dialout group (sudo usermod -aG dialout $USER), then log out and in again"
    if sys.platform == "darwin":
        return "read/write permission on the port (check that no other program holds it)"
    return "access to the port (close other programs using it)"


def open_port(port: str, baudrate: int = 921600, timeout: float = 0.05):
    """Open ``port`` (device path or pyserial URL) with pyserial.

    Raises :class:`OrientInputError` with the fix for a missing port, a
    permission problem or a busy port.
    """
    import serial

    port = os.fspath(port)
    try:
        return serial.serial_for_url(port, baudrate=baudrate, timeout=timeout, write_timeout=1.0)
    except PermissionError:
        raise OrientInputError(port, None, _permission_fix(), "permission denied") from None
    except (serial.SerialException, OSError, ValueError) as exc:
        err = getattr(exc, "errno", None)
        text = str(exc)
        if err == errno.EACCES or "Permission denied" in text:
            raise OrientInputError(port, None, _permission_fix(), "permission denied") from None
        if err == errno.EBUSY or "busy" in text.lower():
            raise OrientInputError(port, None, "a free port (another program has it open; close it)", "port busy") from None
        if err == errno.ENOENT or "No such file" in text or "could not open port" in text:
            avail = ", ".join(d for d, _ in list_ports()) or "none found"
            raise OrientInputError(port, None, f"an existing serial port or pyserial URL (ports here: {avail}; is the base station plugged in?)", "no such port") from None
        if _is_url(port):
            raise OrientInputError(port, None, "a pyserial URL such as loop:// or socket://HOST:PORT", text) from None
        raise OrientInputError(port, None, "a serial port that opens", text) from None


class DropOldestQueue:
    """A thread-safe FIFO of blocks (anything with ``len``) holding at most
    ``limit`` items (frames) for a consumer that may not drain: when over,
    the oldest whole blocks go (never the newest), counted in
    :attr:`dropped` (items) and :attr:`dropped_blocks`.  ``limit=None``:
    unbounded; ``limit=0``: nothing is kept (every block counts as dropped)."""

    def __init__(self, limit=None):
        self.limit = limit
        self._q = collections.deque()
        self._n = 0
        self._lock = threading.Lock()
        self.dropped = 0
        self.dropped_blocks = 0

    def put(self, block):
        with self._lock:
            self._q.append(block)
            self._n += len(block)
            if self.limit is not None:
                while self._q and self._n > self.limit and (len(self._q) > 1 or self.limit == 0):
                    old = self._q.popleft()
                    self._n -= len(old)
                    self.dropped += len(old)
                    self.dropped_blocks += 1

    def take_all(self) -> list:
        """Every block queued so far, oldest first; the queue is emptied."""
        with self._lock:
            out = list(self._q)
            self._q.clear()
            self._n = 0
        return out


class SerialReader:
    """Reader thread (see the module docstring).

    Parameters
    ----------
    port: device path or pyserial URL, or an already open pyserial object.
    baudrate: line speed (≥ 460800 for 15 devices at 64 Hz that all send
        their acceleration, ≥ 230400 otherwise; see ``docs/radio-budget.md``);
        ignored by ptys and sockets.
    start: send START after opening (and STOP on :meth:`close`).
    on_block: optional ``f(FrameBlock)`` called in the reader thread for
        every non-empty block, before it is queued.
    idle_flush: seconds without bytes after which pending frames are
        emitted anyway (the stream stopped: nothing more will come).
    assembler: a :class:`FrameAssembler` (default: 15 devices, 64 Hz).
    queue_frames: most frames kept queued for a consumer that does not
        drain (oldest dropped, counted in ``stats()['queue_dropped']``);
        ``None`` = unbounded (capture); ``0`` = nothing queued (the
        ``on_block`` callback consumes every frame: live tracking).
    rate: TDMA frame rate to request, Hz.  With ``start`` the reader sends
        SET_RATE and waits for the base station's ACK before START: a
        refusal or no reply raises :class:`OrientInputError`; ``None``
        asks for 64, then 32, then 16 Hz and keeps the first one accepted
        (a base station serving a 32 Hz take refuses 64).  The confirmed
        rate is :attr:`rate` (and the assembler's frame clock).  Without
        ``start`` nothing is sent and the rate is ``rate`` (default 64 Hz).
    on_rate: optional ``f(rate)`` called once the rate is known, before
        START (so that a consumer can set up per-rate state).
    reply_timeout: seconds to wait for each ACK.
    acc_cal: for the default assembler, the six-position accelerometer
        calibration of raw-mode units ({device: AccelCalibration}).
    raw_filter: for the default assembler, the factory that fuses raw-mode
        devices on the host (:func:`core.net.assembler.host_raw_filter`);
        ``None``: raw samples are passed on, their quaternions invalid.
    """

    def __init__(self, port, baudrate=921600, start=True, on_block=None, idle_flush=0.25, assembler=None, queue_frames=None, rate=None,
                 raw_filter=None, on_rate=None, reply_timeout=2.0, acc_cal=None):
        self.port_name = port if isinstance(port, str) else getattr(port, "port", "<port>")
        self.ser = open_port(port, baudrate) if isinstance(port, (str, os.PathLike)) else port
        self.decoder = StreamDecoder()
        self.assembler = assembler or FrameAssembler(rate=rate or 64.0, raw_filter=raw_filter, acc_cal=acc_cal)
        self.on_block = on_block
        self.idle_flush = idle_flush
        self.queue_frames = queue_frames
        self._q = DropOldestQueue(None if queue_frames is None else int(queue_frames))
        self._wlock = threading.Lock()
        self._stop = threading.Event()
        self._new = threading.Event()
        self.error: BaseException | None = None
        self.replies = collections.deque(maxlen=64)  # ACK / DEVICE_LIST packets from the base
        self._n_replies = 0  # replies seen so far (the deque forgets old ones)
        self._reply_cv = threading.Condition()
        self.t_start = time.perf_counter()
        self.last_bytes_time = self.t_start
        self._send_start = start
        self._thread = threading.Thread(target=self._run, name=f"orient-reader {self.port_name}", daemon=True)
        self._thread.start()  # running before any command: it reads the ACKs
        if start:
            try:
                self.rate = self._negotiate_rate(rate, reply_timeout)
            except BaseException:
                self._send_start = False  # nothing started: no STOP
                self.close()
                raise
        else:
            self.rate = float(rate) if rate is not None else self.assembler.rate
        self.rate_confirmed = bool(start)  # the base station acknowledged SET_RATE self.rate
        self.assembler.set_rate(self.rate)
        if on_rate is not None:
            on_rate(self.rate)
        if start:
            self.send(PacketType.START)

    # --------------------------------------------------------- commands
    def send(self, ptype, dev=BASE_ID, values=()):
        """Send a host → base command (START, STOP, SET_RATE, LIST, IDENTIFY)."""
        data = encode_packet(ptype, dev, 0, 0, 0, list(values))
        with self._wlock:
            try:
                self.ser.write(data)
                self.ser.flush()
            except Exception as exc:  # the port may be gone; the read side reports it
                if self.error is None:
                    self.error = PortVanishedError(self.port_name, str(exc))

    def request(self, ptype, dev=BASE_ID, values=(), timeout=2.0):
        """Send a command and wait up to ``timeout`` s for its ACK: the
        :class:`AckResult`, or ``None`` if none came (the reader thread
        must be running; it files the replies)."""
        with self._reply_cv:
            n0 = self._n_replies
        self.send(ptype, dev, values)
        deadline = time.monotonic() + timeout
        with self._reply_cv:
            while True:
                new = min(self._n_replies - n0, len(self.replies))
                for typ, vals, _ in list(self.replies)[len(self.replies) - new:]:
                    if typ == int(PacketType.ACK) and vals[0] == int(ptype):
                        try:
                            return AckResult(vals[1])
                        except ValueError:
                            return AckResult.BAD_ARGUMENT  # an unknown result code: not an acceptance
                n0 += new
                left = deadline - time.monotonic()
                if left <= 0 or self.error is not None or not self._thread.is_alive():
                    return None
                self._reply_cv.wait(min(left, 0.05))

    def _negotiate_rate(self, rate, timeout):
        """SET_RATE and its ACK (see the class docstring) → the confirmed rate, Hz."""
        wanted = [int(rate)] if rate is not None else list(NETWORK_RATES)
        res = None
        for r in wanted:
            res = self.request(PacketType.SET_RATE, values=[r], timeout=timeout)
            if res is None:
                if self.error is not None:
                    raise self.error
                raise OrientInputError(self.port_name, "SET_RATE", f"the base station's ACK within {timeout:g} s (is this a base station, "
                                       "powered and plugged in?)", "no reply")
            if res == AckResult.OK:
                return float(r)
        why = res.name.lower().replace("_", " ")
        if rate is None:
            raise OrientInputError(self.port_name, "SET_RATE", "a base station that accepts 64, 32 or 16 Hz", f"all refused ({why})")
        ok = [r for r in NETWORK_RATES if r != int(rate) and self.request(PacketType.SET_RATE, values=[r], timeout=timeout) == AckResult.OK]
        accepts = (", ".join(f"{r} Hz" for r in ok) + ", or no --rate") if ok else "none of 64, 32, 16 Hz"
        raise OrientInputError("--rate", None, f"a frame rate the base station at {self.port_name} accepts ({accepts})",
                               f"{int(rate)} Hz refused ({why})")

    # ------------------------------------------------------- consumer
    def get(self) -> FrameBlock:
        """Every frame queued so far, at once (possibly none).  Never blocks."""
        blocks = self._q.take_all()
        return FrameBlock.concat(blocks) if blocks else FrameBlock.empty()

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s for new frames (for consumers that want
        to sleep; the add-on's timer uses :meth:`get`)."""
        ok = self._new.wait(timeout)
        self._new.clear()
        return ok

    @property
    def queue_dropped(self) -> int:
        """Frames dropped from a bounded queue that was not drained (never
        counts frames handed to ``on_block`` with ``queue_frames=0``)."""
        return self._q.dropped if self.queue_frames else 0

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def stats(self) -> dict:
        """Per-device rate (Hz) and loss over the recent window, cumulative
        counters, and decoder damage counts."""
        a = self.assembler
        rate, loss, seen = a.recent()
        return {
            "devices_seen": int(seen.sum()),
            "seen": seen,
            "rate_hz": rate,
            "loss": loss,
            "loss_total": np.array([d.loss for d in a.dev]),
            "frames": a.frames_emitted,
            "packets": self.decoder.stats.packets,
            "bytes": self.decoder.stats.bytes,
            "crc_errors": self.decoder.stats.crc_errors,
            "framing_errors": self.decoder.stats.framing_errors,
            "duplicates": sum(d.duplicates for d in a.dev),
            "late": sum(d.late for d in a.dev),
            "bad_values": sum(d.bad_values for d in a.dev),
            "outliers": a.outliers,
            "discontinuities": a.discontinuities,
            "queue_dropped": self.queue_dropped,
            "status": {SEGMENTS[i]: d.status for i, d in enumerate(a.dev) if d.status},
        }

    def close(self, timeout=2.0):
        """Stop the thread (sending STOP first if we sent START, and reading
        on until its ACK — which the base station sends after everything it
        streamed before stopping — for at most 1 s) and close the port.
        The frames assembled so far, and those still pending, end up in the
        queue: drain it with :meth:`get` after closing.  Idempotent."""
        if self._send_start and self.error is None and not self._stop.is_set() and self._thread.is_alive():
            self.request(PacketType.STOP, timeout=min(1.0, timeout))
        self._stop.set()
        self._thread.join(timeout)
        try:
            self.ser.close()
        except Exception:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ---------------------------------------------------------- thread
    def _push(self, block: FrameBlock):
        if not len(block) and not block.raw:
            return
        if self.on_block is not None and len(block):
            self.on_block(block)
        if self.queue_frames != 0:
            self._q.put(block)
        self._new.set()

    def feed(self, data: bytes, now=None):
        """Decode and assemble ``data`` (also usable without the thread)."""
        now = time.perf_counter() if now is None else now
        pk = self.decoder.feed(data)
        if len(pk):
            rep = np.isin(pk.type, [int(PacketType.ACK), int(PacketType.DEVICE_LIST)])
            if rep.any():
                sub = pk.select(rep)
                with self._reply_cv:
                    for j in range(len(sub)):
                        self.replies.append((int(sub.type[j]), sub.values[j, :2].tolist(), sub.listed.get(j)))
                        self._n_replies += 1
                    self._reply_cv.notify_all()
        block = self.assembler.feed(pk, now)
        self._push(block)

    def _run(self):
        ser = self.ser
        try:
            while not self._stop.is_set():
                try:
                    data = ser.read(1)
                    if data:
                        n = ser.in_waiting
                        if n:
                            data += ser.read(n)
                except Exception as exc:  # serial.SerialException, OSError (EIO)
                    if self._stop.is_set():
                        break
                    raise PortVanishedError(self.port_name, str(exc).split(":")[0] or type(exc).__name__) from exc
                now = time.perf_counter()
                if data:
                    self.last_bytes_time = now
                    self.feed(data, now)
                elif now - self.last_bytes_time > self.idle_flush and self.assembler.pending:
                    self._push(self.assembler.flush(now))
        except PortVanishedError as exc:
            self.error = exc
        except BaseException as exc:  # a bug: keep it for the consumer to re-raise
            self.error = exc
        finally:
            try:
                self._push(self.assembler.flush(time.perf_counter()))
            except Exception:
                pass
            self._new.set()

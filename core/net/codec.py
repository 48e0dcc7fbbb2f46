"""Encoder and vectorised decoder of the base-station byte stream.

Wire format (``docs/protocol.md``, :mod:`core.net.protocol`): each packet is
``COBS(header ‖ payload ‖ CRC16) ‖ 0x00``.  The decoder never raises on bad
bytes: a damaged packet is dropped and counted (:class:`DecodeStats`), and
decoding resumes at the next ``0x00``.  Only :func:`decode_bytes` with
``strict=True`` raises, :class:`core.errors.OrientInputError` with the byte
offset of the first damaged packet.

Both directions are vectorised over packets: :func:`encode_packets` builds
all bodies of one type as a matrix, CRCs and COBS-stuffs them column by
column; :class:`StreamDecoder` splits a byte buffer at its zeros, gathers
the segments into a padded matrix and decodes, checks and parses them all
at once (no per-packet Python loop).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

from ..errors import OrientInputError
from . import cobs
from .crc import crc16, crc16_rows
from .protocol import (
    ACC_SCALE,
    BASE_ID,
    CRC_SIZE,
    HEADER_SIZE,
    MAX_DEVICES,
    NO_VALUE,
    PAYLOAD_SIZE,
    QUAT_NORM_TOL,
    QUAT_SCALE,
    SATURATED,
    PacketType,
)

#: Number of int32 value columns in a :class:`Packets` batch.
N_VALUES = 9
_MAX_LISTED = MAX_DEVICES
_MAX_BODY = HEADER_SIZE + 1 + 3 * _MAX_LISTED  # DEVICE_LIST with 16 entries
_MIN_ENC = HEADER_SIZE + CRC_SIZE + 1
_MAX_ENC = _MAX_BODY + CRC_SIZE + 1
#: Longest run of bytes without a delimiter the decoder keeps (then it is
#: garbage and dropped).
MAX_PENDING = 4 * _MAX_ENC

# lookup: type byte -> expected decoded length (body + CRC), -1 unknown,
# -2 variable (DEVICE_LIST)
_SIZE_LUT = np.full(256, -1, dtype=np.int64)
for _t, _n in PAYLOAD_SIZE.items():
    _SIZE_LUT[int(_t)] = HEADER_SIZE + _n + CRC_SIZE
_SIZE_LUT[int(PacketType.DEVICE_LIST)] = -2
#: types whose value columns are little-endian int16 fields
_I16_TYPES = (PacketType.QUAT, PacketType.QUAT_ACC, PacketType.RAW9)


@dataclass
class Packets:
    """A batch of decoded packets, in stream order.

    type, dev, frame16 (TDMA counter mod 65536), seq (mod 256), flags: (n,);
    values (n, 9) int32: QUAT → 0..3 quaternion × 32767; QUAT_ACC → 0..3 quat,
    4..6 acc; RAW9 → gyr 0..2, acc 3..5, mag 6..8; STATUS → battery mV,
    link quality, rssi dBm, error bits; FRAME_END → device mask; ACK →
    command, result; SET_RATE → rate Hz.
    offset (n,): byte offset of the packet's first byte in the stream.
    listed: {row: [(id, mode, capabilities), ...]} for DEVICE_LIST packets.
    """

    type: np.ndarray
    dev: np.ndarray
    frame16: np.ndarray
    seq: np.ndarray
    flags: np.ndarray
    values: np.ndarray
    offset: np.ndarray
    listed: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.type)

    @classmethod
    def empty(cls):
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z, z, z, z, np.zeros((0, N_VALUES), np.int32), z)

    @classmethod
    def concat(cls, batches):
        batches = [b for b in batches if len(b)]
        if not batches:
            return cls.empty()
        listed = {}
        base = 0
        for b in batches:
            listed.update({base + k: v for k, v in b.listed.items()})
            base += len(b)
        return cls(
            *(np.concatenate([getattr(b, f) for b in batches]) for f in ("type", "dev", "frame16", "seq", "flags", "values", "offset")),
            listed=listed,
        )

    def select(self, mask):
        idx = np.flatnonzero(mask)
        remap = {int(i): j for j, i in enumerate(idx)}
        return Packets(
            self.type[idx], self.dev[idx], self.frame16[idx], self.seq[idx], self.flags[idx], self.values[idx], self.offset[idx],
            listed={remap[k]: v for k, v in self.listed.items() if k in remap},
        )


@dataclass
class DecodeStats:
    """Counters of a decoder: bytes seen, packets decoded, and damage.

    crc_errors: segments of a plausible length whose CRC failed;
    framing_errors: segments of impossible length, bad COBS, unknown type
    or a length that does not match the type; garbage_bytes: bytes dropped
    in damaged segments (and overlong runs without a delimiter), and the
    partial first packet of a stream joined mid-packet (``partial_start``;
    not counted as an error).
    """

    bytes: int = 0
    packets: int = 0
    crc_errors: int = 0
    framing_errors: int = 0
    garbage_bytes: int = 0
    first_error_offset: int | None = None
    partial_start: bool = False  # the stream was joined mid-packet

    @property
    def damaged(self) -> int:
        return self.crc_errors + self.framing_errors


# ------------------------------------------------------------ fixed point
def quat_to_fixed(q) -> np.ndarray:
    """(…, 4) float quaternions → int16 (× 32767, rounded).  Non-finite
    quaternions, and those with a component beyond ±1 (not unit), become
    all :data:`NO_VALUE` (a device reporting garbage)."""
    q = np.asarray(q, dtype=float)
    bad = ~np.isfinite(q).all(axis=-1, keepdims=True)
    v = np.rint(np.where(bad, 0.0, q) / QUAT_SCALE)
    bad |= (np.abs(v) > SATURATED).any(axis=-1, keepdims=True)  # |component| > 1: not a unit quaternion
    return np.where(bad, NO_VALUE, v).astype(np.int16)


def fixed_to_quat(v):
    """int16 fixed point (…, 4) → (quat float (…, 4), ok (…,) bool).  Not ok: a
    :data:`NO_VALUE` component or a norm more than :data:`QUAT_NORM_TOL`
    from 1 (zero, garbage)."""
    v = np.asarray(v)
    q = v.astype(float) * QUAT_SCALE
    n = np.sqrt(np.sum(q * q, axis=-1))
    ok = ~(v == NO_VALUE).any(axis=-1) & (np.abs(n - 1.0) <= QUAT_NORM_TOL)
    return q, ok


def acc_to_fixed(a) -> np.ndarray:
    """(…, 3) m/s² → int16 at :data:`ACC_SCALE`.  Non-finite components
    become :data:`NO_VALUE`; out-of-range ones saturate at ±32767."""
    a = np.asarray(a, dtype=float)
    bad = ~np.isfinite(a)
    v = np.clip(np.rint(np.where(bad, 0.0, a) / ACC_SCALE), -SATURATED, SATURATED)
    return np.where(bad, NO_VALUE, v).astype(np.int16)


def fixed_to_acc(v, scale=ACC_SCALE):
    """int (…, 3) → (float (…, 3) in m/s² (or ``scale`` units), ok (…,)).
    Not ok: any axis :data:`NO_VALUE` or saturated (±32767)."""
    v = np.asarray(v)
    ok = ~((v == NO_VALUE) | (np.abs(v) >= SATURATED)).any(axis=-1)
    return v.astype(float) * scale, ok


# --------------------------------------------------------------- encoding
def _bodies(ptype, dev, frame16, seq, flags, values):
    ptype = PacketType(ptype)
    n = len(dev)
    size = HEADER_SIZE + PAYLOAD_SIZE[ptype]
    body = np.zeros((n, size), dtype=np.uint8)
    body[:, 0] = int(ptype)
    body[:, 1] = np.asarray(dev, dtype=np.int64) & 0xFF
    f = np.asarray(frame16, dtype=np.int64) & 0xFFFF
    body[:, 2] = f & 0xFF
    body[:, 3] = f >> 8
    body[:, 4] = np.asarray(seq, dtype=np.int64) & 0xFF
    body[:, 5] = np.asarray(flags, dtype=np.int64) & 0xFF
    v = np.asarray(values, dtype=np.int64).reshape(n, -1)
    if ptype in _I16_TYPES:
        k = PAYLOAD_SIZE[ptype] // 2
        u = v[:, :k] & 0xFFFF
        body[:, HEADER_SIZE::2] = u & 0xFF
        body[:, HEADER_SIZE + 1 :: 2] = u >> 8
    elif ptype == PacketType.STATUS:
        body[:, 6] = v[:, 0] & 0xFF
        body[:, 7] = (v[:, 0] >> 8) & 0xFF
        body[:, 8] = v[:, 1] & 0xFF
        body[:, 9] = v[:, 2] & 0xFF
        body[:, 10] = v[:, 3] & 0xFF
    elif ptype in (PacketType.FRAME_END, PacketType.SET_RATE):
        body[:, 6] = v[:, 0] & 0xFF
        body[:, 7] = (v[:, 0] >> 8) & 0xFF
    elif ptype == PacketType.ACK:
        body[:, 6] = v[:, 0] & 0xFF
        body[:, 7] = v[:, 1] & 0xFF
    return body


def _frame_rows(body):
    """body (n, m) → wire rows (n, m + 4): COBS(body ‖ CRC) ‖ 0x00."""
    n, m = body.shape
    crc = crc16_rows(body, np.full(n, m))
    full = np.concatenate([body, (crc & 0xFF).astype(np.uint8)[:, None], (crc >> 8).astype(np.uint8)[:, None]], axis=1)
    enc = cobs.encode_rows(full)
    return np.concatenate([enc, np.zeros((n, 1), np.uint8)], axis=1)


def encode_packets(types, dev, frame16, seq, flags, values) -> tuple[bytes, np.ndarray]:
    """Encode a batch of fixed-size packets, in the given order.

    types, dev, frame16, seq, flags (n,); values (n, ≥ k) ints as in
    :class:`Packets`.  Returns ``(stream bytes, offsets (n + 1,))`` where
    packet i occupies ``stream[offsets[i]:offsets[i+1]]`` (its trailing
    delimiter included).  Vectorised per packet type.
    """
    types = np.asarray(types, dtype=np.int64).reshape(-1)
    n = len(types)
    dev, frame16, seq, flags = (np.broadcast_to(np.asarray(x, dtype=np.int64), (n,)) for x in (dev, frame16, seq, flags))
    values = np.asarray(values, dtype=np.int64)
    if values.ndim == 1:
        values = np.broadcast_to(values, (n, values.shape[0]))
    values = values.reshape(n, -1)
    if values.shape[1] < N_VALUES:
        values = np.concatenate([values, np.zeros((n, N_VALUES - values.shape[1]), np.int64)], axis=1)
    wire_len = np.zeros(n, dtype=np.int64)
    for t in np.unique(types):
        wire_len[types == t] = HEADER_SIZE + PAYLOAD_SIZE[PacketType(int(t))] + CRC_SIZE + 2
    offsets = np.concatenate([[0], np.cumsum(wire_len)])
    out = np.zeros(int(offsets[-1]), dtype=np.uint8)
    for t in np.unique(types):
        sel = np.flatnonzero(types == t)
        rows = _frame_rows(_bodies(int(t), dev[sel], frame16[sel], seq[sel], flags[sel], values[sel]))
        idx = offsets[sel][:, None] + np.arange(rows.shape[1])[None, :]
        out[idx] = rows
    return out.tobytes(), offsets


def encode_packet(ptype, dev=BASE_ID, frame16=0, seq=0, flags=0, values=()) -> bytes:
    """One packet (any type, incl. commands) as wire bytes."""
    v = list(values) + [0] * (N_VALUES - len(values))
    return encode_packets([int(ptype)], [dev], [frame16], [seq], [flags], [v])[0]


def encode_device_list(entries, frame16=0, seq=0) -> bytes:
    """DEVICE_LIST reply: entries = [(id, mode, capabilities), ...]."""
    entries = list(entries)[:_MAX_LISTED]
    body = bytes([int(PacketType.DEVICE_LIST), BASE_ID, frame16 & 0xFF, (frame16 >> 8) & 0xFF, seq & 0xFF, 0, len(entries)])
    body += b"".join(bytes([i & 0xFF, m & 0xFF, c & 0xFF]) for i, m, c in entries)
    c = crc16(body)
    return cobs.encode(body + bytes([c & 0xFF, c >> 8])) + b"\x00"


# --------------------------------------------------------------- decoding
class StreamDecoder:
    """Incremental decoder of the byte stream: :meth:`feed` bytes as they
    arrive, get every complete packet back.  Never raises on bad input;
    damaged segments are counted in :attr:`stats`.  A stream that starts
    mid-packet costs at most that first partial packet."""

    def __init__(self, midstream=True):
        """midstream: the stream may have been joined mid-packet (a serial
        port opened while the base station streams), so a bad first segment
        is a partial packet, not an error."""
        self._rem = b""
        self._pos = 0  # stream offset of self._rem[0]
        self.stats = DecodeStats()
        self._started = not midstream

    def feed(self, data: bytes) -> Packets:
        if data:
            self.stats.bytes += len(data)
        buf = self._rem + bytes(data)
        if not buf:
            return Packets.empty()
        if len(buf) <= 1024:  # a live read: finding the zeros in Python is cheaper
            zl = []
            i = buf.find(0)
            while i >= 0:
                zl.append(i)
                i = buf.find(0, i + 1)
            z = np.array(zl, dtype=np.int64)
            arr = None
        else:
            arr = np.frombuffer(buf, dtype=np.uint8)
            z = np.flatnonzero(arr == 0)
        if len(z) == 0:
            if len(buf) > MAX_PENDING:
                self._drop(len(buf), self._pos)
                self._pos += len(buf)
                self._rem = b""
                self._started = True
            else:
                self._rem = buf
            return Packets.empty()
        starts = np.concatenate([[0], z[:-1] + 1])
        lens = z - starts
        base = self._pos
        self._rem = buf[z[-1] + 1 :]
        self._pos = base + int(z[-1]) + 1
        if len(starts) <= SCALAR_MAX:
            pk, bad_mask = decode_segments_scalar(buf, starts, lens, base)
        else:
            pk, bad_mask = decode_segments(np.frombuffer(buf, dtype=np.uint8) if arr is None else arr, starts, lens, base)
        if bad_mask.any():
            nbad = lens[bad_mask]
            self.stats.garbage_bytes += int(nbad.sum())
            if not self._started and bad_mask[0]:
                # the first segment of a stream joined mid-packet is a partial
                # packet, not damage: its bytes count as garbage only
                bad_mask = bad_mask.copy()
                bad_mask[0] = False
                self.stats.partial_start = True
            plausible = (lens >= _MIN_ENC) & (lens <= _MAX_ENC) & bad_mask
            self.stats.crc_errors += int(plausible.sum())
            self.stats.framing_errors += int((bad_mask & ~plausible).sum())
            if self.stats.first_error_offset is None and bad_mask.any():
                self.stats.first_error_offset = int(base + starts[bad_mask][0])
        self._started = True
        self.stats.packets += len(pk)
        return pk

    def _drop(self, n, pos):
        self.stats.garbage_bytes += n
        self.stats.framing_errors += 1
        if self.stats.first_error_offset is None:
            self.stats.first_error_offset = int(pos)

    @property
    def pending(self) -> int:
        """Bytes held waiting for their delimiter."""
        return len(self._rem)


def decode_segments(arr: np.ndarray, starts: np.ndarray, lens: np.ndarray, base: int = 0):
    """Decode the delimiter-free segments ``arr[starts[i]:starts[i]+lens[i]]``.

    Returns ``(Packets, bad)`` where bad (len(starts),) marks non-empty
    segments that were not a valid packet.  Empty segments (consecutive
    zeros: idle fill) are neither packets nor damage.
    """
    plausible = (lens >= _MIN_ENC) & (lens <= _MAX_ENC)
    idx = np.flatnonzero(plausible)
    bad = (lens > 0) & ~plausible
    if len(idx) == 0:
        return Packets.empty(), bad
    s = starts[idx]
    L = lens[idx]
    m = int(L.max())
    cols = np.arange(m)
    gather = np.minimum(s[:, None] + cols[None, :], len(arr) - 1)
    mat = np.where(cols[None, :] < L[:, None], arr[gather], 0).astype(np.uint8)
    data, ok = cobs.decode_rows(mat, L)
    dlen = L - 1
    width = max(data.shape[1], HEADER_SIZE + 2 * N_VALUES)
    if data.shape[1] < width:
        data = np.concatenate([data, np.zeros((len(idx), width - data.shape[1]), np.uint8)], axis=1)
    r = np.arange(len(idx))
    crc_rx = data[r, dlen - 2].astype(np.int64) | (data[r, dlen - 1].astype(np.int64) << 8)
    ok &= crc16_rows(data, dlen - 2).astype(np.int64) == crc_rx
    ptype = data[:, 0].astype(np.int64)
    expect = _SIZE_LUT[ptype]
    is_list = expect == -2
    expect = np.where(is_list, HEADER_SIZE + 1 + 3 * data[:, 6].astype(np.int64) + CRC_SIZE, expect)
    ok &= (expect == dlen) & ~(is_list & (data[:, 6] > _MAX_LISTED))
    dev = data[:, 1].astype(np.int64)
    ok &= (dev < MAX_DEVICES) | (dev == BASE_ID)
    bad[idx[~ok]] = True
    g = np.flatnonzero(ok)
    d = data[g]
    ptype = ptype[g]
    u16 = lambda c: d[:, c].astype(np.int64) | (d[:, c + 1].astype(np.int64) << 8)  # noqa: E731
    values = np.zeros((len(g), N_VALUES), dtype=np.int32)
    i16 = (d[:, HEADER_SIZE : HEADER_SIZE + 2 * N_VALUES : 2].astype(np.uint16) | (d[:, HEADER_SIZE + 1 : HEADER_SIZE + 2 * N_VALUES : 2].astype(np.uint16) << 8)).view(np.int16)
    is16 = np.isin(ptype, [int(t) for t in _I16_TYPES])
    nfield = np.zeros(len(g), dtype=np.int64)
    for t in _I16_TYPES:
        nfield[ptype == int(t)] = PAYLOAD_SIZE[t] // 2
    values[is16] = np.where(np.arange(N_VALUES)[None, :] < nfield[is16, None], i16[is16], 0)
    st = ptype == int(PacketType.STATUS)
    if st.any():
        values[st, 0] = u16(6)[st]
        values[st, 1] = d[st, 8]
        values[st, 2] = d[st, 9].astype(np.int8)
        values[st, 3] = d[st, 10]
    w = np.isin(ptype, [int(PacketType.FRAME_END), int(PacketType.SET_RATE)])
    values[w, 0] = u16(6)[w]
    a = ptype == int(PacketType.ACK)
    values[a, 0] = d[a, 6]
    values[a, 1] = d[a, 7]
    listed = {}
    for j in np.flatnonzero(ptype == int(PacketType.DEVICE_LIST)):
        k = int(d[j, 6])
        e = d[j, 7 : 7 + 3 * k].reshape(k, 3)
        listed[int(j)] = [tuple(int(x) for x in row) for row in e]
    pk = Packets(
        type=ptype,
        dev=dev[g],
        frame16=u16(2),
        seq=d[:, 4].astype(np.int64),
        flags=d[:, 5].astype(np.int64),
        values=values,
        offset=base + s[g],
        listed=listed,
    )
    return pk, bad


#: Batches of at most this many segments take the scalar path (lower
#: latency for the live stream's one-packet reads; identical results).
SCALAR_MAX = 8
_I16X9 = struct.Struct("<9h")
_HDR = struct.Struct("<BBHBB")


def decode_segments_scalar(buf: bytes, starts, lens, base: int = 0):
    """:func:`decode_segments` for a few segments, in plain Python (the
    numpy version's fixed cost dominates for one packet).  Same results."""
    n = len(starts)
    bad = np.zeros(n, bool)
    rows = []
    listed = {}
    for i in range(n):
        L = int(lens[i])
        if L == 0:
            continue
        if not (_MIN_ENC <= L <= _MAX_ENC):
            bad[i] = True
            continue
        s0 = int(starts[i])
        d = cobs.decode(buf[s0 : s0 + L])
        if d is None or len(d) < HEADER_SIZE + CRC_SIZE or crc16(d[:-2]) != (d[-2] | (d[-1] << 8)):
            bad[i] = True
            continue
        t, dev, f16, seq, fl = _HDR.unpack_from(d)
        exp = int(_SIZE_LUT[t])
        if exp == -2:
            k = d[6]
            exp = HEADER_SIZE + 1 + 3 * k + CRC_SIZE if k <= _MAX_LISTED else -1
        if exp != len(d) or not (dev < MAX_DEVICES or dev == BASE_ID):
            bad[i] = True
            continue
        v = [0] * N_VALUES
        if t in _I16_INT:
            k = PAYLOAD_SIZE[PacketType(t)] // 2
            v[:k] = struct.unpack_from(f"<{k}h", d, HEADER_SIZE)
        elif t == _T_STATUS:
            v[0], v[1], v[2], v[3] = struct.unpack_from("<HBbB", d, HEADER_SIZE)
        elif t in (_T_END, _T_RATE):
            v[0] = d[6] | (d[7] << 8)
        elif t == _T_ACK:
            v[0], v[1] = d[6], d[7]
        elif t == _T_LIST:
            listed[len(rows)] = [tuple(d[7 + 3 * j : 10 + 3 * j]) for j in range(d[6])]
        rows.append((t, dev, f16, seq, fl, v, base + s0))
    if not rows:
        return Packets.empty(), bad
    cols = list(zip(*rows))
    pk = Packets(
        type=np.array(cols[0], np.int64), dev=np.array(cols[1], np.int64), frame16=np.array(cols[2], np.int64),
        seq=np.array(cols[3], np.int64), flags=np.array(cols[4], np.int64), values=np.array(cols[5], np.int32).reshape(-1, N_VALUES),
        offset=np.array(cols[6], np.int64), listed=listed,
    )
    return pk, bad


_I16_INT = tuple(int(t) for t in _I16_TYPES)
_T_STATUS, _T_END, _T_RATE, _T_ACK, _T_LIST = (int(PacketType.STATUS), int(PacketType.FRAME_END), int(PacketType.SET_RATE),
                                                int(PacketType.ACK), int(PacketType.DEVICE_LIST))


def decode_bytes(data: bytes, path="<stream>", strict=False) -> tuple[Packets, DecodeStats]:
    """Decode a whole recorded byte stream (e.g. a dump of a serial port).

    Lenient by default (damage is dropped and counted); with ``strict=True``
    a damaged packet raises :class:`OrientInputError` naming its byte offset.
    A final segment without its delimiter counts as damage.
    """
    dec = StreamDecoder(midstream=False)
    pk = dec.feed(data)
    if dec.pending:
        dec._drop(dec.pending, dec._pos)
    if strict and dec.stats.first_error_offset is not None:
        raise OrientInputError(path, f"byte {dec.stats.first_error_offset}", "a COBS-framed packet with a valid CRC (docs/protocol.md)")
    return pk, dec.stats

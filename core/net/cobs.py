"""Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999).

COBS removes every zero byte from a packet at a cost of one byte per 254, so
that a single ``0x00`` can delimit packets on the serial line: a reader that
starts mid-stream, or meets corrupted bytes, resynchronises at the next zero.

Orient packets are shorter than 254 bytes (:data:`MAX_DATA`), so the 0xFF
"254 bytes, no zero" code never occurs in a valid stream and an encoded
packet is exactly one byte longer than its data.  The batch functions
(:func:`encode_rows`, :func:`decode_rows`) work on many packets at once,
vectorised over packets.
"""

from __future__ import annotations

import numpy as np

#: Longest packet (data bytes, before stuffing) this implementation handles.
MAX_DATA = 253


def encode(data: bytes) -> bytes:
    """COBS-encode one packet (no trailing delimiter); ``len(data) <= 253``."""
    data = bytes(data)
    if len(data) > MAX_DATA:
        raise ValueError(f"packet of {len(data)} bytes is longer than {MAX_DATA}")
    out = bytearray()
    for block in data.split(b"\x00"):
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def decode(enc: bytes) -> bytes | None:
    """Decode one COBS packet (no delimiter).  ``None`` if it is malformed
    (a zero byte inside, a code running past the end, a 0xFF code)."""
    enc = bytes(enc)
    out = bytearray()
    i = 0
    n = len(enc)
    if n == 0:
        return None
    while i < n:
        c = enc[i]
        if c == 0 or c == 0xFF or i + c > n:
            return None
        block = enc[i + 1 : i + c]
        if 0 in block:
            return None
        out += block
        i += c
        if i < n:
            out.append(0)
    return bytes(out)


def encode_rows(rows: np.ndarray) -> np.ndarray:
    """COBS-encode n packets of equal length m: (n, m) uint8 → (n, m + 1).

    Vectorised: the code byte before each block is the distance to the next
    zero (or to the end of the packet), found by a reversed running minimum.
    """
    rows = np.asarray(rows, dtype=np.uint8)
    n, m = rows.shape
    if m > MAX_DATA:
        raise ValueError(f"packets of {m} bytes are longer than {MAX_DATA}")
    pos = np.arange(m + 1)
    ext = np.concatenate([rows, np.zeros((n, 1), np.uint8)], axis=1)
    idx = np.where(ext == 0, pos, m + 1)
    nz = np.minimum.accumulate(idx[:, ::-1], axis=1)[:, ::-1]  # next zero at or after j
    out = np.empty((n, m + 1), dtype=np.uint8)
    out[:, 0] = nz[:, 0] + 1
    zero = rows == 0
    # for a zero at data position j the code is nz(j+1) - j
    out[:, 1:] = np.where(zero, nz[:, 1:] - pos[None, :m], rows)
    return out


def decode_rows(enc: np.ndarray, lengths: np.ndarray):
    """Decode n COBS packets held left-aligned in an (n, m) uint8 matrix.

    ``lengths[i]`` is the encoded length of row i (no delimiter, no zero
    bytes inside).  Returns ``(data, ok)``: data (n, m - 1) uint8 with row i's
    first ``lengths[i] - 1`` bytes decoded, and ok (n,) bool, False where the
    code chain does not end exactly at the packet's end (corruption).

    Vectorised over rows: each step follows every row's code chain by one
    code byte, so the number of steps is one more than the most zeros in
    any packet.
    """
    enc = np.asarray(enc, dtype=np.uint8)
    n, m = enc.shape
    lengths = np.asarray(lengths, dtype=np.int64)
    is_code = np.zeros((n, m + 256), dtype=bool)
    p = np.zeros(n, dtype=np.int64)
    rows = np.arange(n)
    active = lengths > 0
    padded = np.zeros((n, m + 256), dtype=np.uint8)
    padded[:, :m] = enc
    bad = np.zeros(n, dtype=bool)
    while active.any():
        c = padded[rows, p].astype(np.int64)
        bad |= active & ((c == 0) | (c == 0xFF))
        c = np.where(c == 0, 1, c)
        p = np.where(active, p + c, p)
        active &= p < lengths
        is_code[rows[active], p[active]] = True
    ok = (p == lengths) & ~bad & (lengths > 0)
    data = np.where(is_code[:, 1:m], 0, enc[:, 1:m]).astype(np.uint8)
    return data, ok

"""CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout).

The per-packet check of the Orient base-station protocol
(``docs/protocol.md``).  It detects every error burst of 16 bits or less and
all odd numbers of bit errors.  ``crc16(b"123456789") == 0x29B1``.

:func:`crc16_rows` computes the CRC of many packets at once, vectorised over
packets (one numpy step per byte column), for the batch decoder.
"""

from __future__ import annotations

import numpy as np

POLY = 0x1021
INIT = 0xFFFF


def _make_table():
    table = np.zeros(256, dtype=np.uint16)
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ POLY) if c & 0x8000 else (c << 1)
        table[b] = c & 0xFFFF
    return table


TABLE = _make_table()
_TABLE_LIST = TABLE.tolist()


def crc16(data: bytes, crc: int = INIT) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (bytes-like)."""
    t = _TABLE_LIST
    for b in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ t[((crc >> 8) ^ b) & 0xFF]
    return crc


def crc16_rows(rows: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """CRC of each row's first ``lengths[i]`` bytes.

    rows: (n, m) uint8; lengths: (n,) int with ``0 <= lengths <= m``.
    Returns (n,) uint16.  Vectorised over rows; loops over the m columns.
    """
    rows = np.asarray(rows, dtype=np.uint8)
    n, m = rows.shape
    lengths = np.asarray(lengths)
    crc = np.full(n, INIT, dtype=np.uint16)
    if n == 0:
        return crc
    for j in range(min(m, int(lengths.max(initial=0)))):
        active = lengths > j
        nxt = ((crc << 8) & 0xFFFF).astype(np.uint16) ^ TABLE[((crc >> 8) ^ rows[:, j]) & 0xFF]
        crc = np.where(active, nxt, crc).astype(np.uint16)
    return crc

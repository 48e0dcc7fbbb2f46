"""Fuzz the take reader: mutated bytes of a real small take.

Whatever the bytes, :func:`core.takefile.read_take` either returns a Take or
raises :class:`OrientInputError` — nothing else escapes.  Two mutators: raw
byte damage (mostly caught by the CRCs) and structure-aware damage inside a
chunk's payload with the CRC recomputed, which reaches the JSON, record and
array-table parsers behind the CRC check.  ``ORIENT_FUZZ_EXAMPLES`` raises
the example count for long runs (see bench/bench_takefile.py --fuzz).
"""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core import takefile as TF
from core.errors import OrientInputError
from core.take import Take

from test_takefile import chunk_offsets, make_take

N_EXAMPLES = int(os.environ.get("ORIENT_FUZZ_EXAMPLES", "1500"))


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    t = make_take(n=12, seed=3)
    t.raw.times = t.raw.times[:8]
    for k in ("gyr", "acc", "mag", "valid"):
        setattr(t.raw, k, getattr(t.raw, k)[:8])
    p = d / "small.otake"
    TF.write_take(p, t, deterministic=True)
    return p.read_bytes(), d / "mut.otake"


def _check(path, data):
    try:
        r = TF.parse_take(data, str(path))
    except OrientInputError as exc:
        msg = str(exc)
        assert msg.startswith(str(path)) and "\n" not in msg
        return None
    assert isinstance(r, Take)
    assert r.quat.shape == (r.n_frames, 15, 4) and np.all(np.isfinite(r.quat))
    return r


edits = st.lists(
    st.tuples(st.sampled_from(["set", "insert", "delete", "truncate"]), st.integers(0, 10**6), st.integers(0, 255)),
    min_size=1, max_size=6,
)


@settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(edits=edits)
def test_fuzz_bytes(sample, edits):
    data, path = sample
    b = bytearray(data)
    for op, pos, val in edits:
        if not b:
            break
        i = pos % len(b)
        if op == "set":
            b[i] = val
        elif op == "insert":
            b[i:i] = bytes([val]) * (1 + val % 7)
        elif op == "delete":
            del b[i:i + 1 + val % 13]
        else:
            del b[i:]
    _check(path, bytes(b))


@settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(which=st.integers(0, 100), edits=edits, json_edit=st.booleans(), text=st.text(max_size=12))
def test_fuzz_payloads_with_valid_crc(sample, which, edits, json_edit, text):
    data, path = sample
    chunks = chunk_offsets(data)
    tag, off, size = chunks[which % len(chunks)]
    payload = bytearray(data[off + 8: off + size - 4])
    if json_edit and tag in (b"HEAD", b"ENDS", b"RAWI", b"TRTH"):
        # splice text into the JSON so it often stays JSON but with wrong values
        i = edits[0][1] % max(len(payload), 1)
        payload[i:i + edits[0][2] % 9] = text.encode("utf-8")
    else:
        for op, pos, val in edits:
            if not payload:
                break
            i = pos % len(payload)
            if op == "set":
                payload[i] = val
            elif op == "insert":
                payload[i:i] = bytes([val]) * (1 + val % 7)
            elif op == "delete":
                del payload[i:i + 1 + val % 13]
            else:
                del payload[i:]
    head = struct.pack("<4sI", tag, len(payload))
    crc = zlib.crc32(bytes(payload), zlib.crc32(head))
    new = data[:off] + head + bytes(payload) + struct.pack("<I", crc) + data[off + size:]
    _check(path, new)


def test_fuzz_known_bad_values_inside_valid_chunks(sample):
    """Hand-picked semantic damage behind a valid CRC."""
    data, path = sample
    chunks = chunk_offsets(data)
    tag, off, size = chunks[0]
    import json

    head = json.loads(data[off + 8: off + size - 4])

    def with_head(h):
        payload = json.dumps(h).encode()
        hd = struct.pack("<4sI", b"HEAD", len(payload))
        return data[:off] + hd + payload + struct.pack("<I", zlib.crc32(payload, zlib.crc32(hd))) + data[off + size:]

    for key, val in [("rate", "fast"), ("rate", 0), ("body", None), ("body", []), ("calibration", {"mount": [1, 2]}),
                     ("header", [1]), ("n_devices", 16)]:
        h = dict(head)
        h[key] = val
        path.write_bytes(with_head(h))
        with pytest.raises(OrientInputError, match="byte 20"):
            TF.read_take(path)

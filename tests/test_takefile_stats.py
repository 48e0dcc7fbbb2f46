"""The take format's optional closing statistics (``STAT`` chunk,
``TakeWriter.close(stats=...)`` → ``take.header["link_stats"]``)."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from core.body import BodyModel
from core.errors import OrientInputError
from core import takefile as TF

STATS = {"packets": 1234, "crc_errors": 3, "late": 2, "duplicates": 7, "seq_gaps": 11,
         "devices": [{"id": d, "loss": d / 100.0} for d in range(15)]}


def _write(path, stats=None, n=70):
    w = TF.TakeWriter(path, BodyModel.builtin(), 64.0, header={"source": "test"})
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 15, 1))
    w.append(np.arange(n), q, np.ones((n, 15), bool), np.zeros((n, 3)), np.ones(n, bool))
    w.close(stats=stats)


def _chunks(data):
    pos, out = TF.PREAMBLE.size, []
    while pos < len(data):
        tag, ln = TF.CHUNK_HEAD.unpack_from(data, pos)
        out.append((tag, pos, ln))
        pos += TF.CHUNK_OVERHEAD + ln
    return out


def test_stats_round_trip_as_link_stats(tmp_path):
    p = tmp_path / "s.otake"
    _write(p, STATS)
    tk = TF.read_take(p)
    assert tk.header["link_stats"] == STATS  # exactly what was given (JSON round trip)
    assert tk.n_frames == 70 and "recovered" not in tk.header and "skipped_chunks" not in tk.header
    tags = [c[0] for c in _chunks(p.read_bytes())]
    assert tags[-2:] == [b"STAT", b"ENDS"]  # just before ENDS, once


def test_file_without_stats_reads_as_before(tmp_path):
    p = tmp_path / "plain.otake"
    _write(p)
    tk = TF.read_take(p)
    assert "link_stats" not in tk.header
    assert b"STAT" not in [c[0] for c in _chunks(p.read_bytes())]


def test_older_reader_skips_stat_as_unknown(tmp_path, monkeypatch):
    """A reader that does not know STAT (simulated by renaming the tag, CRC
    recomputed) skips it: the chunk is additive."""
    p = tmp_path / "s.otake"
    _write(p, STATS)
    data = bytearray(p.read_bytes())
    for tag, pos, ln in _chunks(bytes(data)):
        if tag == b"STAT":
            data[pos:pos + 4] = b"STAX"
            crc = zlib.crc32(bytes(data[pos:pos + 8 + ln]))
            struct.pack_into("<I", data, pos + 8 + ln, crc)
    tk = TF.parse_take(bytes(data), "old.otake")
    assert tk.header["skipped_chunks"] == ["STAX"] and "link_stats" not in tk.header
    assert tk.n_frames == 70


def test_bad_stat_json_names_the_byte(tmp_path):
    p = tmp_path / "s.otake"
    _write(p, {"x": 1})
    data = bytearray(p.read_bytes())
    for tag, pos, ln in _chunks(bytes(data)):
        if tag == b"STAT":
            data[pos + 8:pos + 8 + ln] = b"[" * ln  # not a JSON object
            struct.pack_into("<I", data, pos + 8 + ln, zlib.crc32(bytes(data[pos:pos + 8 + ln])))
            at = pos + 8
    with pytest.raises(OrientInputError, match=f"byte {at}"):
        TF.parse_take(bytes(data), "bad.otake")


def test_unserialisable_stats_raise_and_leave_the_writer_open(tmp_path):
    p = tmp_path / "x.otake"
    w = TF.TakeWriter(p, BodyModel.builtin(), 64.0)
    w.append([0], np.tile([1.0, 0, 0, 0], (1, 15, 1)), np.ones((1, 15), bool), np.zeros((1, 3)), [True])
    with pytest.raises(TypeError):
        w.close(stats={"obj": object()})
    w.close()  # still closable cleanly
    tk = TF.read_take(p)
    assert tk.n_frames == 1 and "recovered" not in tk.header and "link_stats" not in tk.header

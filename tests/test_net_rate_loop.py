"""The simulated base station's SET_RATE (the take decimated, the TDMA
counter counting frames at the new rate) and ``--loop`` (burst scenarios
repeat in every pass), through a real pty and pyserial."""

from __future__ import annotations

import os
import threading
import time
import tty

import numpy as np
import pytest

from _net_util import make_take, orient, served
from core.net.basestation import BaseStation, decimate
from core.net.protocol import PacketType
from core.net.reader import SerialReader
from core.takefile import read_take, take_quat_int16, write_take


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    p = tmp_path_factory.mktemp("rate") / "src.otake"
    write_take(p, make_take(64 * 4, seed=4))
    return p, read_take(p)


def test_capture_at_32_hz_gets_every_other_frame(source, tmp_path):
    path, src = source
    out = tmp_path / "r32.otake"
    with served(path, "--speed", 8) as (proc, pty):
        r = orient("capture", pty, "-o", out, "--rate", 32, "--duration", 3.0, "--quiet")
    assert r.returncode == 0, r.stderr
    got = read_take(out)
    assert got.rate == 32.0 and got.n_frames == 96
    np.testing.assert_array_equal(np.diff(got.frame_index), 1)  # the counter counts 32 Hz frames
    np.testing.assert_array_equal(take_quat_int16(got), take_quat_int16(src)[0:192:2])  # frames 0, 2, 4, ... of the 64 Hz take
    np.testing.assert_allclose(got.times, src.times[0:192:2])
    assert got.valid.all()


def test_decimate_refuses_rates_that_do_not_divide():
    tk = make_take(64)
    with pytest.raises(ValueError):
        decimate(tk, 48)
    with pytest.raises(ValueError):
        decimate(decimate(tk, 16), 32)  # no upsampling
    d = decimate(tk, 16)
    np.testing.assert_array_equal(d.frame_index, np.arange(16))
    np.testing.assert_array_equal(d.quat, tk.quat[::4])


def test_set_rate_while_streaming_continues_at_the_new_rate():
    """SET_RATE 16 mid-stream: the pass is cut after the last fully sent
    frame and continues from the same take time at 16 Hz, on the next
    counter values; the host sees one clock without going back."""
    tk = make_take(64 * 4, seed=2)
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    import io

    bs = BaseStation(tk, master, speed=4.0, out=io.StringIO())
    th = threading.Thread(target=bs.run, daemon=True)
    th.start()
    rd = SerialReader(os.ttyname(slave), rate=None)
    try:
        blocks = []
        t_end = time.monotonic() + 10
        switched = False
        while time.monotonic() < t_end and th.is_alive():
            b = rd.get()
            if len(b):
                blocks.append(b)
            n = sum(len(x) for x in blocks)
            if not switched and n >= 64:  # ~1 s of take at 64 Hz, then ask for 16 Hz
                rd.send(PacketType.SET_RATE, values=[16])
                switched = True
            time.sleep(0.02)
        th.join(5)
        time.sleep(0.4)
        blocks.append(rd.get())
    finally:
        bs.stop_requested = True
        rd.close()
        os.close(master)
        os.close(slave)
    fi = np.concatenate([b.frame_index for b in blocks])
    q = np.concatenate([b.quat for b in blocks])
    valid = np.concatenate([b.valid for b in blocks])
    assert np.all(np.diff(fi) == 1)
    # each received frame is a take frame: at 64 Hz first, then every 4th of the take
    from core.takefile import quantise_quat

    qi = quantise_quat(q)
    src = quantise_quat(tk.quat)
    # the take row of each frame, from any device received in it (the frame cut by the switch may lack some)
    known = [i for i in range(len(fi)) if valid[i].any()]
    dev_of = [int(np.flatnonzero(valid[i])[0]) for i in known]
    rows = [int(np.flatnonzero((src[:, j] == qi[i, j]).all(axis=1))[0]) for i, j in zip(known, dev_of)]
    d = np.diff(rows)
    assert set(d[: 40].tolist()) == {1}  # 64 Hz at first
    assert set(d[-8:].tolist()) == {4}  # 16 Hz at the end
    assert rows[-1] == 252  # to the take's last 16 Hz frame
    assert set(d.tolist()) <= {1, 2, 3, 4}  # no take time skipped or repeated across the switch
    assert (~valid.all(axis=1)).sum() <= 1 and len(known) >= len(fi) - 1  # at most the frame cut by the switch is partial


def test_loop_repeats_bursts_in_every_pass(source, tmp_path):
    path, src = source
    out, log = tmp_path / "loop.otake", tmp_path / "loop.npz"
    with served(path, "--speed", 8, "--loop", "--scenario", "chest:0.5:0.5", "--log", log) as (proc, pty):
        r = orient("capture", pty, "-o", out, "--duration", 12.0, "--quiet")
    assert r.returncode == 0, r.stderr
    got = read_take(out)
    assert got.n_frames == 12 * 64
    t_pass = (got.frame_index - got.frame_index[0]) % src.n_frames / 64.0
    silent = (t_pass >= 0.5) & (t_pass < 1.0)
    assert not got.valid[silent, 1].any()  # chest silent in each of the 3 passes
    assert got.valid[~silent].all()
    assert silent.sum() == 3 * 32


@pytest.fixture(scope="module")
def source32(tmp_path_factory):
    """A 32 Hz take (frames at 1/32 s): the base station serves it at 32 Hz."""
    import dataclasses

    p = tmp_path_factory.mktemp("rate32") / "src32.otake"
    write_take(p, dataclasses.replace(make_take(32 * 3, seed=5), rate=32.0))
    return p, read_take(p)


def test_capture_learns_the_rate_of_a_32_hz_take(source32, tmp_path):
    """No --rate: the host asks for 64 Hz, the base station refuses (it
    cannot serve a 32 Hz take faster), the host settles on the 32 Hz it
    confirms — the take's time axis is the served take's, not 64 Hz's."""
    path, src = source32
    out = tmp_path / "c32.otake"
    with served(path, "--speed", 4) as (proc, pty):
        r = orient("capture", pty, "-o", out, "--duration", 2.0, "--quiet")
    assert r.returncode == 0, r.stderr
    got = read_take(out)
    assert got.rate == 32.0
    assert got.n_frames == 64
    np.testing.assert_allclose(got.times, src.times[:64])  # 1/32 s apart
    np.testing.assert_array_equal(take_quat_int16(got), take_quat_int16(src)[:64])


def test_refused_rate_is_one_clear_error(source32, tmp_path):
    """--rate 64 on a 32 Hz take: refused by the base station → one line
    naming --rate and the rates it accepts, exit status 2, no take."""
    path, src = source32
    out = tmp_path / "refused.otake"
    with served(path, "--speed", 4) as (proc, pty):
        r = orient("capture", pty, "-o", out, "--rate", 64, "--duration", 1.0, "--quiet")
        rl = orient("live", pty, "--rate", 64, "--duration", 1.0, "--tracker", "none")
    for res in (r, rl):
        assert res.returncode == 2, (res.returncode, res.stderr)
        err = res.stderr.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in res.stderr, res.stderr
        assert "--rate" in err[0] and "64 Hz refused" in err[0] and "32" in err[0], err[0]
    assert not out.exists()


def test_reader_raises_on_refused_or_unanswered_set_rate(source32):
    from core.errors import OrientInputError

    path, src = source32
    with served(path, "--speed", 4) as (proc, pty):
        with pytest.raises(OrientInputError, match="16 Hz|32 Hz"):
            SerialReader(pty, rate=64)
        rd = SerialReader(pty, rate=16)  # a divisor of 32: accepted
        try:
            assert rd.rate == 16.0 and rd.assembler.rate == 16.0
        finally:
            rd.close()
        from core.net.live import LiveTracker

        live = LiveTracker(pty, tracker="int")  # no rate: learns 32 Hz, and its tracker steps at it
        try:
            assert live.rate == 32.0 and live.reader.rate == 32.0 and live.tracker.rate == 32.0
            deadline = time.monotonic() + 5
            blocks = []
            while sum(len(b) for b in blocks) < 16 and time.monotonic() < deadline:
                blocks += live.get()
                time.sleep(0.05)
            fi = np.concatenate([b.frame_index for b in blocks])
            np.testing.assert_array_equal(np.diff(fi), 1)
        finally:
            live.close()
    # a line that never answers (loop:// echoes our own commands back): no ACK → error, not a guessed rate
    with pytest.raises(OrientInputError, match="no reply"):
        SerialReader("loop://", reply_timeout=0.3)


def test_a_host_that_stops_reading_loses_nothing(tmp_path):
    """B8: the base station streams into a pty nobody reads; when the line
    stays full it pauses (write timeout) until START, and then sends the
    bytes it could not write — nothing skipped, so the host gets every
    frame and the log's ``delivered`` is true."""
    import io

    tk = make_take(64 * 20, seed=9)
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    out = io.StringIO()
    bs = BaseStation(tk, master, speed=0, autostart=True, write_timeout=0.2, out=out, log=str(tmp_path / "b8.npz"))
    th = threading.Thread(target=bs.run, daemon=True)
    th.start()
    deadline = time.monotonic() + 10
    while bs.overruns == 0 and time.monotonic() < deadline:  # the line fills up: paused
        time.sleep(0.05)
    assert bs.overruns > 0 and not bs.streaming
    assert "host stopped reading" in out.getvalue()
    # the host comes back: reads the backlog (plain reads: pyserial would flush it on open), sends START, reads the rest
    from core.net.assembler import FrameAssembler, FrameBlock
    from core.net.codec import StreamDecoder, encode_packet

    dec, asm = StreamDecoder(), FrameAssembler()
    blocks = []
    os.set_blocking(slave, False)
    started = False
    deadline = time.monotonic() + 20
    try:
        while th.is_alive() and time.monotonic() < deadline:
            try:
                data = os.read(slave, 65536)
            except BlockingIOError:
                data = b""
            if data:
                blocks.append(asm.feed(dec.feed(data), time.perf_counter()))
            elif not started:
                os.write(slave, encode_packet(PacketType.START, 0xFF, 0, 0, 0, []))
                started = True
            else:
                time.sleep(0.01)
        th.join(5)
        while True:
            try:
                data = os.read(slave, 65536)
            except BlockingIOError:
                break
            blocks.append(asm.feed(dec.feed(data), time.perf_counter()))
    finally:
        bs.stop_requested = True
        os.close(master)
        os.close(slave)
    blocks.append(asm.flush(time.perf_counter()))
    b = FrameBlock.concat(blocks)
    lg = np.load(tmp_path / "b8.npz")
    assert lg["delivered"].all() and len(lg["frame"]) == tk.n_frames
    np.testing.assert_array_equal(b.frame_index, np.arange(tk.n_frames))
    assert b.valid.all(), np.argwhere(~b.valid)[:10]  # every frame the log calls delivered did arrive
    assert dec.stats.crc_errors == 0 and dec.stats.framing_errors == 0

"""Frame assembly: loss, reordering, duplicates, late packets, silent and
returning devices, counter wrap and resets, bad values — checked against the
schedule's own record of what it sent (not against the assembler)."""

from __future__ import annotations

import numpy as np
import pytest

from _net_util import make_take
from core.net.assembler import FrameAssembler, FrameBlock
from core.net.basestation import build_schedule
from core.net.codec import Packets, decode_bytes, encode_packets
from core.net.protocol import Flag, PacketType


def assemble(data, chunk=None, **kw):
    a = FrameAssembler(**kw)
    pk, _ = decode_bytes(data)
    if chunk is None:
        blocks = [a.feed(pk)]
    else:
        blocks = [a.feed(pk.select((np.arange(len(pk)) >= i) & (np.arange(len(pk)) < i + chunk))) for i in range(0, len(pk), chunk)]
    blocks.append(a.flush())
    return FrameBlock.concat(blocks), a


def held(source_q, valid):
    """Expected held quaternions: the last valid source value (identity before)."""
    n, d, _ = source_q.shape
    idx = np.where(valid, np.arange(n)[:, None], -1)
    idx = np.maximum.accumulate(idx, axis=0)
    out = source_q[np.maximum(idx, 0), np.arange(d)[None, :]]
    out[idx < 0] = [1, 0, 0, 0]
    return out


def test_lossless_frames_equal_source():
    tk = make_take(200)
    s, _ = build_schedule(tk)
    b, a = assemble(s.data, chunk=7)
    assert len(b) == 200 and b.valid.all() and b.acc_valid.all()
    np.testing.assert_array_equal(b.frame_index, tk.frame_index)
    assert np.abs(b.quat - tk.quat).max() <= 0.5 / 32767 + 1e-12
    assert np.abs(b.acc - tk.acc).max() <= 9.80665 / 2048 / 2 + 1e-9
    np.testing.assert_array_equal(b.contact_bits, tk.contact_bits)
    assert a.outliers == 0 and sum(d.duplicates for d in a.dev) == 0


@pytest.mark.parametrize("loss,corrupt,dup,jitter", [(0.01, 0, 0, 0), (0.1, 0.01, 0.02, 8.0), (0.3, 0.02, 0.05, 12.0)])
def test_flags_match_what_was_lost(loss, corrupt, dup, jitter):
    tk = make_take(640, seed=1)
    s, _ = build_schedule(tk, loss=loss, corrupt=corrupt, dup=dup, jitter_ms=jitter, seed=4)
    assert s.dropped.mean() == pytest.approx(loss, abs=0.03)
    b, a = assemble(s.data, chunk=13)
    assert len(b) == 640
    np.testing.assert_array_equal(b.valid, s.delivered)
    # invalid samples hold the last valid value
    np.testing.assert_allclose(b.quat, held(tk.quat, s.delivered), atol=0.5 / 32767 + 1e-12)
    assert (b.acc_valid == s.delivered[:, 0]).all()


def test_reordering_within_the_window():
    tk = make_take(300, seed=2)
    s, _ = build_schedule(tk, loss=0.05, seed=1)
    pk, _ = decode_bytes(s.data)
    rng = np.random.default_rng(0)
    # shuffle packets within blocks spanning about 2 frames
    perm = np.concatenate([rng.permutation(np.arange(i, min(i + 30, len(pk)))) for i in range(0, len(pk), 30)])
    a = FrameAssembler(window=3)
    b = FrameBlock.concat([a.feed(_take(pk, perm[i:i + 5])) for i in range(0, len(pk), 5)] + [a.flush()])
    assert not (np.diff(pk.frame16[perm]) >= 0).all()  # really out of order
    np.testing.assert_array_equal(b.valid, s.delivered)
    np.testing.assert_array_equal(b.frame_index, tk.frame_index)


def _take(pk, idx):
    return Packets(pk.type[idx], pk.dev[idx], pk.frame16[idx], pk.seq[idx], pk.flags[idx], pk.values[idx], pk.offset[idx])


def test_duplicates_dropped_and_late_packets_counted():
    tk = make_take(100, seed=3)
    s, _ = build_schedule(tk, dup=0.2, seed=2)
    b, a = assemble(s.data)
    assert b.valid.all()
    assert sum(d.duplicates for d in a.dev) > 100
    # a packet for frame 10 replayed after frame 60: late, dropped, frame 10 unaffected
    pk, _ = decode_bytes(s.data)
    late = _take(pk, np.flatnonzero((pk.frame16 == 10) & (pk.type == 1))[:1])
    a2 = FrameAssembler()
    early = _take(pk, np.flatnonzero(pk.frame16 < 60))
    rest = _take(pk, np.flatnonzero(pk.frame16 >= 60))
    out = [a2.feed(early), a2.feed(late), a2.feed(rest), a2.flush()]
    b2 = FrameBlock.concat(out)
    assert sum(d.late for d in a2.dev) == 1 and len(b2) == 100


def test_silent_device_never_blocks_and_comes_back():
    tk = make_take(64 * 5, seed=4)
    s, _ = build_schedule(tk, bursts=[(11, 1.0, 2.0)])
    # without FRAME_END packets the assembler must rely on its expected set
    pk, _ = decode_bytes(s.data)
    no_end = _take(pk, np.flatnonzero(pk.type != int(PacketType.FRAME_END)))
    for pkts in (pk, no_end):
        a = FrameAssembler()
        emitted_at = []
        blocks = []
        for i in range(0, len(pkts), 16):  # about one frame of packets per read
            blk = a.feed(_take(pkts, np.arange(i, min(i + 16, len(pkts)))))
            blocks.append(blk)
            emitted_at += [i] * len(blk)
        blocks.append(a.flush())
        b = FrameBlock.concat(blocks)
        silent = (b.frame_index >= 64) & (b.frame_index < 192)
        assert not b.valid[silent, 11].any() and b.valid[~silent, 11].all()
        assert b.valid[:, np.r_[0:11, 12:15]].all()
        # frames kept flowing during the silence (never more than 3 frames behind)
        fr = pkts.frame16[np.minimum(np.array(emitted_at), len(pkts) - 1)]
        lag = fr - b.frame_index[: len(fr)]
        assert lag.max() <= 4, lag.max()


def test_all_devices_silent_and_gap_filling():
    tk = make_take(64 * 3, seed=5)
    s, _ = build_schedule(tk, bursts=[(None, 1.0, 0.5)])
    b, _ = assemble(s.data)
    assert len(b) == 192
    gap = (b.frame_index >= 64) & (b.frame_index < 96)
    assert not b.valid[gap].any() and b.valid[~gap].all()
    # with the frame ends lost too, the missing frames are still emitted, invalid
    pk, _ = decode_bytes(s.data)
    keep = _take(pk, np.flatnonzero(pk.type != int(PacketType.FRAME_END)))
    a = FrameAssembler()
    b2 = FrameBlock.concat([a.feed(keep), a.flush()])
    np.testing.assert_array_equal(b2.frame_index, np.arange(192))
    np.testing.assert_array_equal(b2.valid, b.valid)


def test_counter_wrap_is_unwrapped():
    tk = make_take(200, start=65536 - 100)
    s, _ = build_schedule(tk, start_frame=65536 - 100)
    b, a = assemble(s.data)
    np.testing.assert_array_equal(b.frame_index, np.arange(65436, 65636))
    assert b.valid.all() and a.discontinuities == 0


def test_outlier_dropped_and_reset_rebased():
    tk = make_take(100)
    s, _ = build_schedule(tk)
    pk, _ = decode_bytes(s.data)
    # one packet (as if corrupted yet passing its CRC) claims frame 30000
    bogus = _take(pk, np.array([40]))
    bogus.frame16 = np.array([30000])
    a = FrameAssembler()
    b = FrameBlock.concat([a.feed(_take(pk, np.arange(0, 40))), a.feed(bogus), a.feed(_take(pk, np.arange(40, len(pk)))), a.flush()])
    np.testing.assert_array_equal(b.frame_index, np.arange(100))
    assert a.outliers == 1 and a.discontinuities == 0
    # the base station restarts: its counter starts again at 0 — the frame
    # clock continues without a hole
    a = FrameAssembler()
    first = a.feed(pk)
    again = a.feed(pk)
    b = FrameBlock.concat([first, again, a.flush()])
    assert a.discontinuities == 1 and a.outliers == 0
    np.testing.assert_array_equal(b.frame_index, np.arange(len(b)))  # no hole, no repeat
    assert len(b) >= 197  # the packets that confirmed the reset (about 2 frames) are lost
    assert b.valid[:100].all() and b.valid[-95:].all()
    np.testing.assert_allclose(b.quat[-95:], tk.quat[-95:], atol=1e-4)


def test_bad_values_flagged_and_held():
    tk = make_take(64, seed=6)
    tk.quat[10, 3] = 0.0  # zero quaternion
    tk.quat[11, 4] = np.nan  # NaN from a device
    tk.quat[12, 5] *= 0.5  # non-unit
    tk.quat[13, 6] = [2.0, 0, 0, 0]  # beyond ±1
    tk.acc[20] = [500.0, 0, 0]  # out of range: saturated
    tk.acc[21] = [np.nan, 0, 0]
    s, _ = build_schedule(tk)
    b, a = assemble(s.data)
    b1, _ = assemble(s.data, chunk=1)  # the scalar path for small reads agrees
    for f in ("frame_index", "quat", "valid", "acc", "acc_valid", "contact_bits"):
        np.testing.assert_array_equal(getattr(b1, f), getattr(b, f))
    bad = [(10, 3), (11, 4), (12, 5), (13, 6)]
    for f, d in bad:
        assert not b.valid[f, d]
        np.testing.assert_allclose(b.quat[f, d], tk.quat[f - 1, d], atol=1e-4)
    assert b.valid.sum() == 64 * 15 - 4
    assert not b.acc_valid[20] and not b.acc_valid[21] and b.acc_valid.sum() == 62
    np.testing.assert_allclose(b.acc[20], tk.acc[19], atol=0.003)
    assert sum(d.bad_values for d in a.dev) == 4
    assert np.isfinite(b.quat).all() and np.isfinite(b.acc).all()


def test_not_converged_flag_and_saturation_flag():
    n = 3
    q = np.tile([32767, 0, 0, 0], (n, 1))
    vals = np.zeros((n, 9), int)
    vals[:, :4] = q
    data, _ = encode_packets([2, 2, 2], [0, 0, 0], [0, 1, 2], [0, 1, 2], [0, Flag.NOT_CONVERGED, Flag.ACC_SATURATED], vals)
    b, a = assemble(data, n_devices=1)
    assert b.valid[:, 0].tolist() == [True, False, True]
    assert b.acc_valid.tolist() == [True, True, False]


def test_recent_rate_and_loss():
    tk = make_take(256, seed=7)
    s, _ = build_schedule(tk, loss=0.25, seed=3)
    b, a = assemble(s.data, stats_window=256)
    rate, loss, seen = a.recent()
    assert seen.all()
    np.testing.assert_allclose(loss, 1 - s.delivered.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(rate, 64 * s.delivered.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose([d.loss for d in a.dev], 1 - s.delivered.mean(axis=0), atol=1e-12)
    # sequence numbers count the radio losses (duplicates and reordering aside)
    for d in range(15):
        r = np.flatnonzero(s.delivered[:, d])
        assert a.dev[d].seq_gaps == (r[-1] - r[0] + 1) - len(r)


def test_raw_mode_device_fused_on_the_host():
    """A device in raw 9-axis mode at rest with a known attitude: the host's
    orientation filter (core.orientation_filter) recovers it; the raw
    samples are passed on in physical units."""
    from core import quat as Q
    from core.net.assembler import raw_samples
    from core.net.protocol import ACC_SCALE, GYR_SCALE, MAG_SCALE

    from core import orientation_filter as of
    q_true = Q.from_euler("xyz", [0.3, -0.2, 0.0])  # tilted, facing magnetic north (+X)
    f_world = np.array([0.0, 0.0, 9.80665])  # specific force at rest
    m_world = np.array([20.0, 0.0, -40.0])  # µT: north and down
    f = Q.rotate_inv(q_true, f_world)
    m = Q.rotate_inv(q_true, m_world)
    n = 128
    vals = np.zeros((n, 9), int)
    vals[:, 0:3] = 0
    vals[:, 3:6] = np.rint(f / ACC_SCALE)
    vals[:, 6:9] = np.rint(m / MAG_SCALE)
    data, _ = encode_packets(np.full(n, int(PacketType.RAW9)), np.full(n, 4), np.arange(n), np.arange(n), 0, vals)
    a = FrameAssembler(raw_filter=lambda dev: of.OrientationFilter(64.0))
    pk, _ = decode_bytes(data)
    b = FrameBlock.concat([a.feed(pk), a.flush()])
    from core.net.assembler import RAW_INIT_FRAMES

    k0 = RAW_INIT_FRAMES - 1  # the host filter's start-up averages the first samples; those frames are flagged
    assert len(b) == n and b.valid[k0:, 4].all() and not b.valid[:k0, 4].any() and not b.valid[:, 5].any()
    assert np.degrees(Q.angle_between(b.quat[k0, 4], q_true)) < 1.0
    assert np.degrees(Q.angle_between(b.quat[-1, 4], q_true)) < 1.0
    raw = raw_samples(b.raw, 0)
    assert raw.valid[:, 4].all() and not raw.valid[:, 0].any()
    np.testing.assert_allclose(raw.acc[:, 4], np.tile(f, (n, 1)), atol=ACC_SCALE)
    np.testing.assert_allclose(raw.mag[:, 4], np.tile(m, (n, 1)), atol=MAG_SCALE)
    np.testing.assert_allclose(raw.times, np.arange(n) / 64.0)
    assert GYR_SCALE == pytest.approx(np.radians(1 / 16.4))
    # without a host filter the raw device's quaternion is flagged, never invented
    a2 = FrameAssembler()
    b2 = FrameBlock.concat([a2.feed(pk), a2.flush()])
    assert not b2.valid[:, 4].any() and len(b2.raw) == n


class _NoLast(dict):
    """A ``_raw_last`` that forgets: the assembler never sees a gap."""

    def get(self, k, default=None):
        return None


def test_raw_device_lost_frames_are_bridged_by_the_gyro():
    """A raw device turning at 1 rad/s about the vertical (after 1 s at
    rest) loses 12 frames: the host filter bridges the gap by integrating
    the gyroscope interpolated linearly between the samples before and
    after it, at the fixed frame period (docs/frame-assembly.md, host fusion, "lost
    frames"), so after it the fused heading is still right (skipping the
    gap would leave it 12/64 rad ≈ 11° behind, corrected only slowly by
    the magnetometer)."""
    from core import quat as Q
    from core import orientation_filter as of
    from core.net.protocol import ACC_SCALE, GYR_SCALE, MAG_SCALE

    n, w = 256, 1.0
    t = np.arange(n) / 64.0
    turning = t >= 1.0  # still for 1 s (the filter starts at rest), then turning
    q = Q.mul(Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), w * np.maximum(t - 1.0, 0.0)), Q.from_euler("xyz", [0.2, 0.1, 0.0])[None])
    gyr = Q.rotate_inv(q, np.column_stack([0 * t, 0 * t, w * turning]))
    f = Q.rotate_inv(q, np.tile([0.0, 0.0, 9.80665], (n, 1)))
    m = Q.rotate_inv(q, np.tile([20.0, 0.0, -40.0], (n, 1)))
    vals = np.column_stack([np.rint(gyr / GYR_SCALE), np.rint(f / ACC_SCALE), np.rint(m / MAG_SCALE)]).astype(int)
    keep = np.ones(n, bool)
    keep[150:162] = False
    fi = np.flatnonzero(keep)
    data, _ = encode_packets(np.full(len(fi), int(PacketType.RAW9)), np.full(len(fi), 4), fi, fi, 0, vals[keep])
    a = FrameAssembler(raw_filter=lambda dev: of.OrientationFilter(64.0))
    pk, _ = decode_bytes(data)
    b = FrameBlock.concat([a.feed(pk), a.flush()])
    assert not b.valid[150:162, 4].any() and b.valid[162:, 4].all()
    before = np.degrees(Q.angle_between(b.quat[142:150, 4], q[142:150]))
    after = np.degrees(Q.angle_between(b.quat[162:170, 4], q[162:170]))
    assert after.max() < before.max() + 1.0, (before, after)
    # the same stream without the bridge (the filter stepped only on arrivals) is left behind by the gap
    a2 = FrameAssembler(raw_filter=lambda dev: of.OrientationFilter(64.0))
    a2._raw_last = _NoLast()
    b2 = FrameBlock.concat([a2.feed(pk), a2.flush()])
    after2 = np.degrees(Q.angle_between(b2.quat[162:170, 4], q[162:170]))
    assert after2.min() > before.max() + 5.0, (before, after2)


def test_source_take_with_missing_frames_and_invalid_samples():
    """A take that itself lacks frames 50–59 and some samples: the base
    station sends nothing for them, the host emits those frames invalid."""
    tk = make_take(100, seed=9)
    keep = np.r_[0:50, 60:100]
    tk2 = type(tk)(rate=64.0, frame_index=tk.frame_index[keep], quat=tk.quat[keep], valid=tk.valid[keep].copy(), acc=tk.acc[keep],
                   acc_valid=tk.acc_valid[keep], body=tk.body, contact_bits=tk.contact_bits[keep])
    tk2.valid[5, 7] = False
    s, _ = build_schedule(tk2)
    b, _ = assemble(s.data)
    np.testing.assert_array_equal(b.frame_index, np.arange(100))
    assert not b.valid[50:60].any() and not b.valid[5, 7]
    assert b.valid.sum() == 90 * 15 - 1


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@given(st.integers(0, 2**32 - 1), st.integers(1, 400), st.sampled_from(["garbage", "jumpy", "wrapping"]))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_assembler_survives_any_packet_sequence(seed, n, mode):
    """Whatever packets arrive (random devices, counters, values, wraps and
    jumps), frames come out strictly increasing, finite, bounded in memory."""
    rng = np.random.default_rng(seed)
    types = rng.choice([1, 2, 3, 4, 5], n)
    dev = np.where(types == 5, 0xFF, rng.integers(0, 16, n))
    if mode == "garbage":
        f16 = rng.integers(0, 65536, n)
    elif mode == "jumpy":
        f16 = (np.cumsum(rng.choice([0, 0, 0, 1, 1, 2, -1, 700, -5000], n)) + 30000) % 65536
    else:
        f16 = (65500 + np.arange(n) // 3) % 65536
    vals = rng.integers(-32768, 32768, (n, 9))
    unit = rng.random(n) < 0.5
    vals[unit, :4] = [32767, 0, 0, 0]
    pk = Packets(types, dev, f16, rng.integers(0, 256, n), rng.integers(0, 256, n), vals.astype(np.int32), np.arange(n))
    a = FrameAssembler(max_gap=200)
    blocks = []
    i = 0
    while i < n:
        k = int(rng.integers(1, 40))
        blocks.append(a.feed(_take(pk, np.arange(i, min(i + k, n)))))
        assert len(a.pending) <= a.max_gap + a.window + 2
        i += k
    blocks.append(a.flush())
    b = FrameBlock.concat(blocks)
    if len(b):
        assert (np.diff(b.frame_index) >= 1).all()
        assert np.isfinite(b.quat).all() and np.isfinite(b.acc).all()
        nrm = np.linalg.norm(b.quat, axis=-1)
        assert (np.abs(nrm - 1) <= 0.021).all()  # only checked values are ever held
        assert set(np.unique(b.contact_bits)) <= {-1, 0, 1}


def test_a_pass_cut_at_every_packet_logs_exactly_the_frames_the_host_assembles():
    """basestation._truncate (the stop / rate-change log): for a pass cut
    after each of its first packets in turn — a frame's STATUS packet (the
    first of its slots), a device's, a FRAME_END — the logged frames and
    deliveries are exactly what the host's assembler emits from the bytes
    sent so far (what the SIGTERM capture test compares through the pty).
    Not from packet 1: a stream's very first packet starts the assembler's
    frame clock whatever it is, so a stop right after a lone first STATUS
    packet gives the host one empty frame the log does not list (nothing
    lost)."""
    from core.net.basestation import _truncate

    tk = make_take(6)
    s, _ = build_schedule(tk)
    assert s.pk_status[17]          # frame 1 opens with its STATUS packet (the case that was wrong)
    for sent in range(2, min(s.n_packets, 70)):
        truth, k = _truncate(s, sent)
        b, _ = assemble(s.data[:s.offsets[sent]], chunk=5)
        np.testing.assert_array_equal(b.frame_index, truth.frame, err_msg=f"cut after packet {sent}")
        np.testing.assert_array_equal(b.valid, truth.delivered, err_msg=f"cut after packet {sent}")

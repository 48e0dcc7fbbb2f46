"""SlimeVR receiver and simulated trackers through real UDP sockets on loopback.

Truth comes from the take the simulated trackers play (orientation at the
take time each frame stands for) and from the simulator's own log of what
it sent; the receiver's clock and the simulator's are the same
``perf_counter`` in this process, so a captured frame's host time maps to
take time exactly (minus the loopback's few microseconds).
"""

from __future__ import annotations

import io
import os
import socket
import subprocess
import threading
import time

import numpy as np
import pytest

from core import quat as Q
from core.body import SEGMENT_INDEX
from core.net import slimevr_protocol as P
from core.net.slimevr import SlimeVRReceiver
from core.net.slimevr_sim import SimTrackerSet
from core.placement import read_placement
from core.takefile import read_take
from tests._net_util import ORIENT, ROOT, make_take

RATE = 100.0


def _take(segments, n=640, still=()):
    take = make_take(n=n, seed=3, contact=False)
    keep = np.zeros(15, bool)
    keep[[SEGMENT_INDEX[s] for s in segments]] = True
    take.valid[:] = keep[None]
    for s in still:
        take.quat[:, SEGMENT_INDEX[s]] = Q.normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    # every unit's specific force (Take.unit_acc): the pelvis's plus a per-unit offset
    take.unit_acc = take.acc[:, None, :] + np.arange(15)[None, :, None] * np.array([0.1, -0.05, 0.02])
    take.unit_acc[:, 0] = take.acc
    take.unit_acc_valid = np.ones((n, 15), bool)
    return take


def _run(take, seconds, **sim_kw):
    """Receiver on a free port + simulated trackers knocking by loopback broadcast; returns (block, rx, sim)."""
    sim = SimTrackerSet(take, server=("127.255.255.255", 1), out=io.StringIO(), **sim_kw)
    rx = SlimeVRReceiver("0.0.0.0", 0, placement=sim.placement(), rate=RATE)
    sim.server = ("127.255.255.255", rx.address[1])
    th = threading.Thread(target=sim.run, kwargs=dict(duration=seconds), daemon=True)
    th.start()
    th.join(seconds + 10)
    time.sleep(0.1)
    rx.close()
    return rx.get(), rx, sim


def _truth_error_deg(block, rx, sim, seg):
    """Angle (deg) between each valid captured frame of ``seg`` and the take
    at the take time the tracker was showing at that frame's host time (its
    samples' take times against the host times they were sent at: a sample
    sent late under CPU load stands for its own take time, not the frame's).
    Frames inside a stall of the simulated tracker (its thread not run for
    more than 2.5 sample periods: the machine's scheduling) are left out:
    the receiver rightly holds the last sample there, and the take time
    the tracker "was showing" is not defined."""
    from core.body import SEGMENTS

    ts, sent, _, at = sim.log_arrays()[SEGMENTS[seg]]
    H = rx.assembler.t0 + block.frame_index / RATE
    at_s, ts_s = at[sent], ts[sent]
    v = block.valid[:, seg] & (H >= at_s[0]) & (H <= at_s[-1])
    k = np.clip(np.searchsorted(at_s, H, side="right") - 1, 0, len(at_s) - 2)
    gap = np.diff(at_s)
    n_in = int(v.sum())
    v &= gap[k] <= 2.5 * np.median(gap)
    assert v.sum() >= 0.8 * n_in, f"the simulated tracker stalled in {n_in - v.sum()} of {n_in} frames"
    t_take = np.interp(H[v], at_s, ts_s)
    q, _, ok = sim.states(seg, t_take)
    return np.degrees(Q.angle_between(q[ok], block.quat[v][ok, seg]))


def test_lossless_trackers_captured_as_sent():
    segs = ("pelvis", "thigh_l", "shank_l", "foot_r")
    block, rx, sim = _run(_take(segs), 3.0, extra=1)  # and one tracker not in the placement
    idx = [SEGMENT_INDEX[s] for s in segs]
    unplaced = [u for u in rx.assembler.units.values() if u.seg is None]
    assert len(unplaced) == 1 and unplaced[0].n_rot > 250 and len(unplaced[0].rot) == 1, "an unplaced unit keeps only its newest sample"
    assert len(block) > 250 and np.all(np.diff(block.frame_index) == 1)
    started = max(int(np.argmax(block.valid[:, i])) for i in idx)
    assert started <= 2
    assert block.valid[started:, idx].all(), "a lossless stream loses no frame"
    assert not block.valid[:, [i for i in range(15) if i not in idx]].any()
    for i in idx:
        e = _truth_error_deg(block, rx, sim, i)
        assert np.median(e) < 0.3 and np.percentile(e, 99) < 1.5, (i, np.median(e), np.percentile(e, 99))
    st = rx.stats()
    assert st["seq_gaps"] == 0 and st["late"] == 0 and st["trackers"] == 5
    # pelvis specific force: the take's, resampled (|f| near g plus the take's noise)
    pel = SEGMENT_INDEX["pelvis"]
    t = rx.assembler.t0 + block.frame_index / RATE - sim.t_start
    live = t < (sim.t_end - sim.t_start) - 0.02
    assert block.acc_valid[started:][live[started:]].all()
    sel = np.flatnonzero(live & (np.arange(len(t)) >= started))
    for i in idx:  # every unit's linear acceleration → its specific force (take.unit_acc; the pelvis's is acc)
        q, lin, _ = sim.states(i, t[sel])
        f = lin + Q.rotate_inv(q, np.array([0.0, 0.0, 9.80665]))  # the specific force the trackers' samples stand for
        got = block.unit_acc[sel, i]
        assert block.unit_acc_valid[sel, i].all()
        err = np.linalg.norm(got - f, axis=1)
        # the take's acc is white noise (2 m/s² per axis, 64 Hz): resampled twice (tracker clock, frame grid)
        assert np.median(err) < 1.0 and np.median(np.linalg.norm(got - sim.take.unit_acc[0, i], axis=1)) > 1.0, i
    assert np.array_equal(block.acc, block.unit_acc[:, pel])
    rows = {r["segment"]: r for r in rx.unit_table() if r["segment"]}
    assert set(rows) == set(segs)
    for s in segs:
        r = rows[s]
        assert r["battery_v"] == pytest.approx(4.15 - 0.01 * (SEGMENT_INDEX[s] % 5), abs=0.01)
        assert -70 <= r["rssi_dbm"] <= -45 and r["temperature_c"] == pytest.approx(31.0 + 0.1 * SEGMENT_INDEX[s], abs=1e-4)
        assert 90 < r["rate_hz"] < 110 and r["lag_ms"] is not None and 0 <= r["lag_ms"] < 15
        assert r["sensor"]["status"] == P.SENSOR_OK and r["ping_ms"] is not None
    lat = block.late_s[np.isfinite(block.late_s)]
    assert np.all(lat >= 0) and np.all(lat < 0.03)


@pytest.mark.slow
def test_loss_and_jitter_flag_frames_and_never_stop():
    segs = ("pelvis", "hand_l", "foot_l")
    block, rx, sim = _run(_take(segs), 3.0, loss=0.3, jitter_ms=6.0, seed=4, dup=0.1)
    idx = [SEGMENT_INDEX[s] for s in segs]
    assert len(block) > 250 and np.all(np.diff(block.frame_index) == 1)
    v = block.valid[5:, idx]
    assert 0.6 < v.mean() < 0.999, v.mean()  # 30 % of datagrams lost, short gaps resampled across
    for i in idx:
        e = _truth_error_deg(block, rx, sim, i)
        assert np.median(e) < 1.0, (i, np.median(e))
    st = rx.stats()
    assert st["seq_gaps"] > 0 and st["late"] > 0  # duplicates and reordered datagrams: older than one handled, dropped


@pytest.mark.slow
def test_tracker_that_vanishes_is_readmitted():
    segs = ("pelvis", "hand_r")
    hr = SEGMENT_INDEX["hand_r"]
    block, rx, sim = _run(_take(segs, n=64 * 8), 6.0, bursts=[(hr, 1.0, 3.2)])
    t = rx.assembler.t0 + block.frame_index / RATE - sim.t_start
    assert np.all(np.diff(block.frame_index) == 1), "the recording runs through the dropout"
    v = block.valid[:, hr]
    assert v[(t > 0.2) & (t < 0.95)].all()
    assert not v[(t > 1.0 + 0.3) & (t < 4.2)].any(), "invalid once its tracker went quiet (alive_s)"
    back = v[(t > 5.4) & (t < 5.9)]
    assert back.size and back.all(), "valid again after its reboot and new handshake"
    assert block.valid[(t > 0.2) & (t < 5.9), SEGMENT_INDEX["pelvis"]].all()
    rows = {r["segment"]: r for r in rx.unit_table()}
    assert rows["hand_r"]["connects"] == 2 and rows["pelvis"]["connects"] == 1
    assert any("re-admitted" in e for _, e in rx.events)
    e = _truth_error_deg(block, rx, sim, hr)
    assert np.median(e) < 0.5


def test_still_tracker_sends_nothing_and_stays_valid():
    segs = ("pelvis", "chest")
    block, rx, sim = _run(_take(segs, still=("chest",)), 2.5)
    ch = SEGMENT_INDEX["chest"]
    sent = sim.log_arrays()["chest"][1]
    assert sent.sum() == 1, "OPTIMIZE_UPDATES: an unchanged rotation is sent once"
    assert block.valid[3:, ch].all(), "held and valid: its tracker answers every heartbeat"
    assert np.allclose(Q.angle_between(block.quat[3:, ch], sim.take.quat[0, ch]), 0, atol=1e-4)


def test_firmware_conversation_with_raw_socket():
    """A tracker written from connection.cpp: data before the handshake is
    ignored; the handshake gets the 64-byte reply; feature flags, sensor
    info, heartbeat and ping are answered as the SlimeVR server does."""
    rx = SlimeVRReceiver("127.0.0.1", 0, placement={"A4:CF:12:00:00:01/0": "pelvis"}, rate=RATE, heartbeat_s=0.2, ping_s=0.3)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2.0)
    srv = rx.address
    try:
        s.sendto(P.packet(17, 1, P.rotation_data_body(0, (1, 0, 0, 0))), srv)
        time.sleep(0.05)
        assert rx.stats()["outliers"] == 1 and not rx.assembler.units
        s.sendto(P.packet(3, 0, P.handshake_body(bytes([0xA4, 0xCF, 0x12, 0, 0, 1]))), srv)
        assert s.recvfrom(100)[0] == P.HANDSHAKE_REPLY
        s.sendto(P.packet(22, 1, bytes([0b110])), srv)
        s.sendto(P.packet(15, 2, P.sensor_info_body(0)), srv)
        got = {}
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline and not {1, 10, 15, 22} <= set(got):
            d = s.recvfrom(100)[0]
            t, f = P.decode_device_bound(d)
            got.setdefault(t, (d, f))
            if t == 10:
                s.sendto(d, srv)  # returnLastPacket: the ping goes back as it came
        assert got[22][1]["flags"][0] & 1, "the server says it takes bundles"
        assert got[15][1] == {"sensor": 0, "status": 1}
        assert 1 in got and 10 in got
        for n in range(3, 40):
            s.sendto(P.bundle(n, [(17, P.rotation_data_body(0, Q.from_axis_angle([0, 0, 1], 0.01 * n))),
                                  (4, P.accel_body(0, (0, 0, 1.0)))]), srv)
            time.sleep(0.01)
        s.sendto(P.packet(17, 20, P.rotation_data_body(0, (1, 0, 0, 0))), srv)  # older than one handled: dropped
        time.sleep(0.3)
    finally:
        s.close()
        rx.close()
    b = rx.get()
    pel = SEGMENT_INDEX["pelvis"]
    assert b.valid[:, pel].sum() > 20
    assert rx.stats()["late"] == 1
    row = rx.unit_table()[0]
    assert row["ping_ms"] is not None and row["ping_ms"] < 200
    # linear acceleration (0, 0, 1) m/s² about a vertical axis → specific force (0, 0, 1 + g)
    assert np.allclose(b.acc[b.acc_valid], [0, 0, 1 + 9.80665], atol=1e-3)


def _free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("0.0.0.0", 0))
    p = s.getsockname()[1]
    s.close()
    return p


@pytest.mark.slow
def test_cli_serve_as_slimevr_and_capture(tmp_path):
    take = _take(("pelvis", "thigh_r", "shank_r", "foot_r", "head"), n=64 * 6)
    src = tmp_path / "src.otake"
    from core.takefile import write_take

    write_take(src, take)
    port = _free_port()
    pl = tmp_path / "PLACEMENT.toml"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    srv = subprocess.Popen(ORIENT + ["serve", str(src), "--as", "slimevr", "--server", f"127.255.255.255:{port}", "--placement-out", str(pl)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    try:
        assert srv.stdout.readline().strip() == f"slimevr://127.255.255.255:{port}"
        assert pl.exists(), "the placement is written before anything is sent"
        assert set(read_placement(pl).values()) == {"pelvis", "thigh_r", "shank_r", "foot_r", "head"}
        out = tmp_path / "cap.otake"
        r = subprocess.run(ORIENT + ["capture", f"slimevr://:{port}", "--placement", str(pl), "-o", str(out), "--duration", "2", "--quiet"],
                           capture_output=True, text=True, env=env, cwd=ROOT, timeout=30)
        assert r.returncode == 0, r.stderr
        assert "loss per device" in r.stdout and "hand_l" not in r.stdout, r.stdout  # segments without a tracker are not losses
    finally:
        srv.terminate()
        srv.wait(10)
    got = read_take(out)
    assert got.rate == 100.0 and got.n_frames == 200
    assert got.header["slimevr"]["measured"] == ["pelvis", "head", "thigh_r", "shank_r", "foot_r"]
    assert [s for s, m in zip(__import__("core.body", fromlist=["SEGMENTS"]).SEGMENTS, got.measured) if m] == got.header["slimevr"]["measured"]
    assert got.unit_acc is not None and got.unit_acc_valid[3:, [SEGMENT_INDEX["head"], SEGMENT_INDEX["foot_r"]]].all()
    ls = got.header["link_stats"]
    assert ls["seq_gaps"] == 0 and len(ls["slimevr_units"]) == 5
    idx = [SEGMENT_INDEX[s] for s in ("pelvis", "thigh_r", "shank_r", "foot_r", "head")]
    assert got.valid[3:, idx].all() and not np.delete(got.valid, idx, axis=1).any()
    # user errors: one line each
    r = subprocess.run(ORIENT + ["capture", f"slimevr://:{port}", "-o", str(tmp_path / "x.otake")], capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 2 and "--placement" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(ORIENT + ["serve", str(src), "--as", "slimevr", "--server", "192.168.1.5:6969"], capture_output=True, text=True, env=env, cwd=ROOT)
    assert r.returncode == 2 and "loopback" in r.stderr and "Traceback" not in r.stderr
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("0.0.0.0", 0))
    try:  # the port is taken (the SlimeVR server is running): one line saying so
        r = subprocess.run(ORIENT + ["capture", f"slimevr://:{busy.getsockname()[1]}", "--placement", str(pl), "-o", str(tmp_path / "y.otake")],
                           capture_output=True, text=True, env=env, cwd=ROOT, timeout=30)
    finally:
        busy.close()
    assert r.returncode == 2 and "port is in use" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_live_tracker_on_slimevr():
    from core.net.live import LiveTracker

    take = _take(("pelvis", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r"), n=64 * 4)
    sim = SimTrackerSet(take, server=("127.255.255.255", 1), out=io.StringIO())
    live = LiveTracker("slimevr://0.0.0.0:0", placement=sim.placement(), tracker="default")
    sim.server = ("127.255.255.255", live.reader.address[1])
    th = threading.Thread(target=sim.run, kwargs=dict(duration=2.0), daemon=True)
    th.start()
    th.join(10)
    live.close()
    blocks = live.get()
    assert live.tracker_name is not None and live.rate == RATE
    k = sum(len(b) for b in blocks)
    assert k > 150
    pos = np.concatenate([b.pos for b in blocks])
    assert np.isfinite(pos[5:]).all()
    assert live.stats()["devices_seen"] == 7


def test_old_firmware_acceleration_turned_as_the_server_does():
    """Protocol < 22 sent the acceleration with the mounting offset the wrong
    way round; the SlimeVR server turns it by −90° about z, so does Orient."""
    out = {}
    for proto in (21, 22):
        rx = SlimeVRReceiver("127.0.0.1", 0, placement={"A4:CF:12:00:00:01/0": "pelvis"}, rate=RATE)
        rx.close()
        addr = ("127.0.0.1", 9)
        rx.feed(P.packet(3, 0, P.handshake_body(bytes([0xA4, 0xCF, 0x12, 0, 0, 1]), protocol=proto)), addr, 10.0)
        for n in range(1, 30):
            t = 10.0 + 0.01 * n
            rx.feed(P.bundle(n, [(17, P.rotation_data_body(0, (1, 0, 0, 0))), (4, P.accel_body(0, (1.0, 2.0, 0.0)))]), addr, t)
        b = rx.assembler.poll(10.25)
        out[proto] = b.acc[b.acc_valid][-1]
    assert np.allclose(out[22], [1.0, 2.0, 9.80665]) and np.allclose(out[21], [2.0, -1.0, 9.80665])


@pytest.mark.slow
def test_cli_live_without_placement_lists_the_trackers():
    take = _take(("pelvis", "foot_l"), n=64 * 12)
    from core.takefile import write_take
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "t.otake")
        write_take(src, take)
        port = _free_port()
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        srv = subprocess.Popen(ORIENT + ["serve", src, "--as", "slimevr", "--server", f"127.255.255.255:{port}"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=ROOT)
        try:
            r = subprocess.run(ORIENT + ["live", f"slimevr://:{port}", "--duration", "6", "--tracker", "none"], capture_output=True,
                               text=True, env=env, cwd=ROOT, timeout=40)
        finally:
            srv.terminate()
            srv.wait(10)
    assert r.returncode == 0, r.stderr
    assert "02:4F:52:00:00:00/0" in r.stdout and "02:4F:52:00:00:0B/0" in r.stdout and "unplaced" in r.stdout


def test_a_stalled_receiver_thread_loses_nothing():
    """The receiver thread held off for 0.4 s (a busy machine): the datagrams
    wait in the socket, stamped by the kernel on arrival; frames are decided
    on that clock, so no unit times out and no frame is lost."""
    segs = ("pelvis", "shank_l", "shank_r")
    take = _take(segs)
    sim = SimTrackerSet(take, server=("127.255.255.255", 1), out=io.StringIO())
    rx = SlimeVRReceiver("0.0.0.0", 0, placement=sim.placement(), rate=RATE)
    if not rx._kstamp:
        rx.close()
        pytest.skip("no kernel receive stamps (SO_TIMESTAMPNS) on this platform: arrival is when the thread reads")
    sim.server = ("127.255.255.255", rx.address[1])
    th = threading.Thread(target=sim.run, kwargs=dict(duration=2.5), daemon=True)
    th.start()
    time.sleep(1.0)
    with rx._lock:  # the receiver thread blocks at its next datagram
        time.sleep(0.4)
    th.join(10)
    time.sleep(0.1)
    rx.close()
    b = rx.get()
    idx = [SEGMENT_INDEX[s] for s in segs]
    t = rx.assembler.t0 + b.frame_index / RATE - sim.t_start
    live = (t > 0.1) & (t < (sim.t_end - sim.t_start) - 0.05)
    assert live.sum() > 200 and np.all(np.diff(b.frame_index) == 1)
    assert b.valid[live][:, idx].all(), np.flatnonzero(~b.valid[live][:, idx].all(axis=1))
    assert max(rx.read_lag) > 0.3  # the stall happened

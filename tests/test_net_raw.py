"""Raw 9-axis devices end to end, through a real pty and pyserial:
``orient serve --raw-devices`` sends RAW9 packets from a simulated take's
raw samples, ``orient capture`` fuses them on the host with
core.orientation_filter.OrientationFilter and stores the raw samples.

Truth: the source take.  Its quaternions were fused by the same filter on
the same sensor samples inside the simulation, but not identically:

* the simulated device filter runs at the raw rate (256 Hz, every sample)
  while the wire carries one sample per 64 Hz frame, so the host integrates
  the gyro over 15.6 ms steps from one sample each;
* the simulated filter started 5 s earlier, in a still warm-up that is not
  in the take, from one (noisy) magnetometer sample, and its heading
  converges with tau_mag = 15 s; the host filter starts from the mean of
  its first 16 samples.  The start-up heading difference (a few degrees per
  device, constant over a short take) dominates.

Measured (walk after 1.5 s still, orient3, seed 3; upperarm_r, forearm_l,
shank_r; host filter told the ADXRS300's ±300 °/s with --gyro-range, as the
on-board one knows it): median 2.0 / 4.6 / 1.9°, max 2.7 / 5.7 / 7.4° — so
the test allows a median of 5° and a maximum of 8° per device.  (Without
--gyro-range the host does not recover from the shank's clipped swing
rates while the on-board filter does: shank_r median 6.1°, max 43°.)  The raw samples
must equal the source's to the wire's rounding (half an LSB)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from _net_util import orient, served
from core import quat as Q
from core.net.assembler import RAW_INIT_FRAMES
from core.net.basestation import device_gyro_calibration
from core.net.protocol import ACC_SCALE, GYR_SCALE, MAG_SCALE
from core.takefile import read_take, take_quat_int16, write_take

RAW = {"upperarm_r": 6, "forearm_l": 4, "shank_r": 13}
#: The source is simulated with the orient3 preset, whose ADXRS300 gyros clip
#: at ±300 °/s; its on-board filters know it, so the host's must too.
GYRO_RANGE_DPS = 300


def _angle_deg(a, b):
    return np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0)))


@pytest.fixture(scope="module")
def raw_source(tmp_path_factory):
    from core.performer import perform
    from core.sim import simulate

    c = perform("walk")
    n0 = int(1.5 * c.rate)  # the performer stands still for 1.5 s first (as for a T-pose), then walks
    clip = dataclasses.replace(
        c, times=np.concatenate([np.arange(n0) / c.rate, c.times + n0 / c.rate]),
        pelvis_pos=np.concatenate([np.repeat(c.pelvis_pos[:1], n0, 0), c.pelvis_pos]),
        seg_quat=np.concatenate([np.repeat(c.seg_quat[:1], n0, 0), c.seg_quat]), joint_pos=None, contacts_ref=None)
    tk = simulate(clip, noise="orient3", seed=3, raw=True, duration=4.0)
    p = tmp_path_factory.mktemp("raw") / "raw_source.otake"
    write_take(p, tk)
    return p, read_take(p), tk.header["noise_params"]["field"]["declination"]


def test_serve_raw_devices_capture_fuses_them_on_the_host(raw_source, tmp_path):
    path, src, declination = raw_source
    out = tmp_path / "raw_cap.otake"
    with served(path, "--speed", 8, "--raw-devices", ",".join(RAW)) as (proc, pty):
        r = orient("capture", pty, "-o", out, "--duration", src.n_frames / 64, "--quiet", "--declination", declination,
                   "--gyro-range", GYRO_RANGE_DPS)
    assert r.returncode == 0, r.stderr
    got = read_take(out)
    np.testing.assert_array_equal(got.frame_index, src.frame_index)
    raw_ids = sorted(RAW.values())
    fused = np.zeros(15, bool)
    fused[raw_ids] = True
    # the devices that fuse on board: exactly the wire values, as without raw mode
    np.testing.assert_array_equal(take_quat_int16(got)[:, ~fused], take_quat_int16(src)[:, ~fused])
    assert got.valid[:, ~fused].all()
    # raw devices: fused on the host; the filter's start-up frames are flagged, then every frame is valid
    k0 = RAW_INIT_FRAMES - 1
    assert not got.valid[:k0, fused].any() and got.valid[k0:, fused].all()
    for name, d in RAW.items():
        e = _angle_deg(got.quat[k0:, d], src.quat[k0:, d])
        assert np.median(e) < 5.0 and e.max() < 8.0, (name, np.median(e), e.max())
    assert got.header["raw_fusion"]["declination_deg"] == declination
    # the raw samples stored: one per frame per raw device, equal to the source's at the wire's rounding
    raw = got.raw
    assert raw is not None and raw.rate == 64.0
    np.testing.assert_allclose(raw.times, src.times)
    assert raw.valid[:, fused].all() and not raw.valid[:, ~fused].any()
    k = np.searchsorted(src.raw.times, src.times + 1e-9, side="right") - 1  # the sample each frame carried
    cal = device_gyro_calibration(src)  # the device's power-up gyro offset, removed on board
    for d in raw_ids:
        assert np.abs(raw.gyr[:, d] - (src.raw.gyr[k, d] - cal[d])).max() <= GYR_SCALE / 2 + 1e-9
        assert np.abs(raw.acc[:, d] - src.raw.acc[k, d]).max() <= ACC_SCALE / 2 + 1e-9
        assert np.abs(raw.mag[:, d] - src.raw.mag[k, d]).max() <= MAG_SCALE / 2 + 1e-9
    ls = got.header["link_stats"]
    assert ls["crc_errors"] == 0 and ls["bad_values"] == 0  # the filter's start-up frames are not bad values
    assert [ls["devices"][d]["packets"] for d in raw_ids] == [src.n_frames] * 3


def test_live_fuses_raw_devices(raw_source):
    """LiveTracker (orient live, the add-on) fuses raw devices too: their
    segment orientations are live after the filter's start-up."""
    from core.net.live import LiveTracker

    path, src, declination = raw_source
    with served(path, "--speed", 4, "--raw-devices", "forearm_l") as (proc, pty):
        live = LiveTracker(pty, tracker=None, declination_deg=declination)
        try:
            blocks, t_end = [], time.monotonic() + 10
            while sum(len(b) for b in blocks) < 128 and time.monotonic() < t_end:
                time.sleep(0.05)
                blocks += live.get()
        finally:
            live.close()
    fi = np.concatenate([b.frame_index for b in blocks])
    valid = np.concatenate([b.valid for b in blocks])
    seg = np.concatenate([b.seg_quat for b in blocks])
    k0 = RAW_INIT_FRAMES - 1
    assert len(fi) >= 128 and not valid[:k0, 4].any() and valid[k0:, 4].all()
    want = src.segment_quat()[fi - src.frame_index[0]]
    e = _angle_deg(seg[k0:, 4], want[k0:, 4])
    assert np.median(e) < 5.0 and e.max() < 8.0, (np.median(e), e.max())


def test_raw_devices_without_fusion_are_flagged_not_invented(raw_source, tmp_path):
    """Capture without host fusion (the library's fuse_raw=False): the raw
    devices' quaternions are invalid, their raw samples still stored."""
    import threading

    from core.net.capture import capture

    path, src, _ = raw_source
    with served(path, "--speed", 8, "--raw-devices", "6") as (proc, pty):
        summ = capture(pty, tmp_path / "nofuse.otake", duration=2.0, fuse_raw=False, stop=threading.Event())
    got = read_take(tmp_path / "nofuse.otake")
    assert summ.frames == 128 and not got.valid[:, 6].any() and got.valid[:, :6].all()
    assert got.raw.valid[:, 6].all() and "raw_fusion" not in got.header


def test_serve_raw_devices_needs_raw_samples(tmp_path):
    from _net_util import make_take

    p = tmp_path / "noraw.otake"
    write_take(p, make_take(64))
    r = orient("serve", p, "--raw-devices", "head")
    assert r.returncode != 0 and "orient simulate --raw" in r.stderr and "Traceback" not in r.stderr
    r = orient("serve", p, "--raw-devices", "nose")
    assert r.returncode != 0 and "--raw-devices" in r.stderr and "nose" in r.stderr and "Traceback" not in r.stderr


def test_lossy_raw_devices_flags_match_and_fusion_survives(raw_source, tmp_path):
    """10 % radio loss on the raw devices, and a 0.5 s burst on forearm_l:
    their frames are flagged exactly where the server dropped them (plus the
    filter's start-up).  The host filter bridges short gaps with the gyro
    interpolated across them, so under random loss it stays close to the
    on-board result (measured, seeds 7-9: median <= 5.2 deg, max <= 8.7 deg).
    A 0.5 s silence while the arm swings cannot be bridged: the device
    comes back about 20-25 deg off and converges with the filter's
    correction time constants (tilt 3 s, heading 15 s) — the robustness
    that fusing on board buys (docs/frame-assembly.md)."""
    path, src, declination = raw_source
    out, log = tmp_path / "raw_lossy.otake", tmp_path / "raw_drops.npz"
    with served(path, "--speed", 8, "--raw-devices", ",".join(RAW), "--loss", 0.1, "--scenario", "forearm_l:2.0:0.5",
                "--seed", 7, "--log", log) as (proc, pty):
        r = orient("capture", pty, "-o", out, "--duration", src.n_frames / 64, "--quiet", "--declination", declination,
                   "--gyro-range", GYRO_RANGE_DPS)
        proc.wait(10)
    assert r.returncode == 0, r.stderr
    got = read_take(out)
    delivered = np.load(log)["delivered"]
    assert delivered.shape == got.valid.shape and (~delivered[:, 4]).sum() >= 32
    for name, d in RAW.items():
        started = np.cumsum(delivered[:, d]) >= RAW_INIT_FRAMES
        np.testing.assert_array_equal(got.valid[:, d], delivered[:, d] & started, err_msg=name)
        np.testing.assert_array_equal(got.raw.valid[:, d], delivered[:, d], err_msg=name)
        v = got.valid[:, d]
        e = _angle_deg(got.quat[v, d], src.quat[v, d])
        if name == "forearm_l":  # the burst: bounded, not bridged
            before = v & (got.times < 2.0)
            eb = _angle_deg(got.quat[before, d], src.quat[before, d])
            assert np.median(eb) < 6.0 and eb.max() < 10.0, (np.median(eb), eb.max())
            assert e.max() < 30.0, e.max()
        else:
            assert np.median(e) < 5.0 and e.max() < 10.0, (name, np.median(e), e.max())


def test_gyro_range_option_is_checked(tmp_path):
    r = orient("capture", tmp_path / "no-such-port", "-o", tmp_path / "x.otake", "--gyro-range", "-300")
    assert r.returncode != 0 and "--gyro-range" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr

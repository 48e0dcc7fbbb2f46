"""How long ``orient import`` takes on a long recording.

    PYTHONPATH=$PWD .venv/bin/python bench/bench_import_speed.py [--case all|mtmanager|mvnx|mvnxclip|csvwrite]
        [--minutes 10] [--mvnx-frames 11200] [--repeat 2]

``mtmanager``: a synthetic MT Manager export of 9 units × N minutes at
100 Hz (the NeuRA layout: PacketCounter, an empty SampleTimeFine, Acc, Gyr,
Mag, Quat).  Prints the seconds spent reading the files
(``core.recording.read_units``) and the whole import
(``core.importer.import_recording``: reading, grid, leg-unit headings,
standing calibration), best of ``--repeat``.  The motion: 5 s still, then
each unit swinging about its own axis (orientation exp(½ ω(t)), specific
force Rᵀ (0, 0, g), gyro ω) — the figures are about time, not accuracy.

``mvnx``: the real MVN export ``../shared/data/xsens/test_mocap.mvnx``
(112 frames, 23 segments, 11 sensors) with its normal frames repeated
(renumbered index and time) to ``--mvnx-frames`` frames, written to a
temporary file; prints the seconds of ``core.mocap.mvnx.parse_document``
(the XML alone), of ``core.recording.mvnx_sensors.sensors_of_document``
(the sensor data of that parsed document) and of ``read_units`` (both),
best of ``--repeat``.  Skipped, saying so, when the shared data is absent.

``mvnxclip``: the same long file read by the segment (truth) reader:
seconds of ``parse_document``, of ``core.mocap.mvnx.clip_of_document``
(the segment data of that parsed document, into a Clip) and of
``read_mvnx`` (both), best of ``--repeat``.

``csvwrite``: ``core.recording.csv_unit.write_unit_csv`` of one unit, N
minutes at 100 Hz, all 14 columns (random values, a NaN row and a NaN
column), best of ``--repeat``.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import quat as Q  # noqa: E402
from core.importer import import_recording  # noqa: E402
from core.mocap import mvnx as mvnx_reader  # noqa: E402
from core.mocap.mvnx import parse_document  # noqa: E402
from core.placement import write_placement  # noqa: E402
from core.recording import read_units  # noqa: E402
from core.recording.csv_unit import write_unit_csv  # noqa: E402
from core.recording.mvnx_sensors import sensors_of_document  # noqa: E402

UNITS = {"00B40B91": "pelvis", "00B40C45": "thigh_l", "00B40C44": "shank_l", "00B40C55": "foot_l",
         "00B40C3C": "thigh_r", "00B40C47": "shank_r", "00B40C48": "foot_r", "00B40BA5": None, "00B40C35": None}
COLUMNS = "PacketCounter,SampleTimeFine,Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,Gyr_Z,Mag_X,Mag_Y,Mag_Z,Quat_q0,Quat_q1,Quat_q2,Quat_q3"


def write_export(folder, minutes, rate=100.0):
    """Write the 9 unit files; returns their paths and the placement path."""
    n = int(minutes * 60 * rate)
    t = np.arange(n) / rate
    paths = []
    for k, serial in enumerate(UNITS):
        axis = np.zeros(3)
        axis[k % 3] = 1.0
        amp, f = 0.6 + 0.05 * k, 0.9 + 0.03 * k
        ang = np.where(t > 5.0, amp * np.sin(2 * np.pi * f * (t - 5.0)), 0.0)
        w = np.where(t[:, None] > 5.0, axis * (amp * 2 * np.pi * f * np.cos(2 * np.pi * f * (t - 5.0)))[:, None], 0.0)
        q = Q.from_axis_angle(np.broadcast_to(axis, (n, 3)), ang)
        acc = Q.rotate_inv(q, np.broadcast_to([0.0, 0.0, 9.80665], (n, 3)))
        mag = Q.rotate_inv(q, np.broadcast_to([0.45, 0.0, -0.9], (n, 3)))
        counter = (1000 + np.arange(n)) % 65536
        body = np.column_stack([acc, w, mag, q])
        p = Path(folder) / f"long-000_{serial}.txt"
        with open(p, "w") as fh:
            fh.write("// Start Time: Unknown\n// Update Rate: 100.0Hz\n// Filter Profile: human (46.1)\n")
            fh.write(COLUMNS + "\n")
            lines = [f"{c},," + ",".join(f"{v:.6f}" for v in row) for c, row in zip(counter.tolist(), body.tolist())]
            fh.write("\n".join(lines) + "\n")
        paths.append(p)
    pp = Path(folder) / "PLACEMENT.toml"
    write_placement(pp, {u: s for u, s in UNITS.items() if s})
    return paths, pp


MVNX = ROOT.parent / "shared" / "data" / "xsens" / "test_mocap.mvnx"
_FRAME = re.compile(r"[ \t]*<frame [^>]*type=\"normal\".*?</frame>\n", re.S)


def write_long_mvnx(path, n_frames, source=MVNX):
    """``source`` with its normal frames repeated to ``n_frames`` frames
    (index k, time round(1000 k / rate) ms); returns the frame rate."""
    text = source.read_text(encoding="utf-8")
    frames = _FRAME.findall(text)
    rate = float(re.search(r'frameRate="([0-9.]+)"', text).group(1))
    a, b = text.index(frames[0]), text.rindex(frames[-1]) + len(frames[-1])
    out = []
    for k in range(n_frames):
        f = frames[k % len(frames)]
        f = re.sub(r' time="[^"]*"', f' time="{round(1000 * k / rate)}"', f, count=1)
        out.append(re.sub(r' index="[^"]*"', f' index="{k}"', f, count=1))
    Path(path).write_text(text[:a] + "".join(out) + text[b:], encoding="utf-8")
    return rate


def bench_mvnx(n_frames, repeat):
    if not MVNX.exists():
        print(f"mvnx: skipped, reference data not available: {MVNX}")
        return
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "long.mvnx"
        write_long_mvnx(p, n_frames)
        xml, sensors, read = [], [], []
        for _ in range(repeat):
            s = time.perf_counter()
            root, subject = parse_document(p)
            xml.append(time.perf_counter() - s)
            s = time.perf_counter()
            sensors_of_document(p, root, subject)
            sensors.append(time.perf_counter() - s)
            del root, subject
            s = time.perf_counter()
            units = read_units([p])
            read.append(time.perf_counter() - s)
        size = p.stat().st_size / 1e6
    print(f"mvnx: {len(units)} sensors x {units[0].n_samples} frames ({size:.0f} MB): parse_document "
          f"{min(xml):.2f} s, sensors_of_document {min(sensors):.2f} s, read_units {min(read):.2f} s, best of {repeat}")


def bench_mvnx_clip(n_frames, repeat):
    if not MVNX.exists():
        print(f"mvnxclip: skipped, reference data not available: {MVNX}")
        return
    clip_of_document = getattr(mvnx_reader, "clip_of_document", None)   # absent before the split
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "long.mvnx"
        write_long_mvnx(p, n_frames)
        xml, segs, read = [], [], []
        for _ in range(repeat):
            s = time.perf_counter()
            root, subject = parse_document(p)
            xml.append(time.perf_counter() - s)
            if clip_of_document is not None:
                s = time.perf_counter()
                clip_of_document(p, root, subject)
                segs.append(time.perf_counter() - s)
            del root, subject
            s = time.perf_counter()
            clip = mvnx_reader.read_mvnx(p)
            read.append(time.perf_counter() - s)
        size = p.stat().st_size / 1e6
    seg = f"{min(segs):.2f} s" if segs else "n/a"
    print(f"mvnxclip: {clip.joint_pos.shape[1]} segments x {clip.n_frames} frames ({size:.0f} MB): parse_document "
          f"{min(xml):.2f} s, clip_of_document {seg}, read_mvnx {min(read):.2f} s, best of {repeat}")


def bench_mtmanager(minutes, repeat):
    with tempfile.TemporaryDirectory() as d:
        paths, pp = write_export(d, minutes)
        rows = sum(1 for _ in open(paths[0])) - 4
        read, full = [], []
        for _ in range(repeat):
            s = time.perf_counter()
            read_units(paths)
            read.append(time.perf_counter() - s)
            s = time.perf_counter()
            take = import_recording(paths, pp, facing=0.0, calibrate_from=(0.5, 4.5))
            full.append(time.perf_counter() - s)
    print(f"mtmanager: {len(paths)} units x {rows} rows ({minutes:g} min at 100 Hz): read_units {min(read):.2f} s, "
          f"import_recording {min(full):.2f} s ({take.n_frames} frames), best of {repeat}")


def bench_csv_write(minutes, repeat):
    n = int(minutes * 60 * 100)
    rng = np.random.default_rng(0)
    t = 1.7e9 + np.arange(n) / 100.0
    q, a, g, m = (rng.normal(size=(n, k)) for k in (4, 3, 3, 3))
    a[5], m[:, 2] = np.nan, np.nan
    best = []
    with tempfile.TemporaryDirectory() as d:
        for _ in range(repeat):
            s = time.perf_counter()
            write_unit_csv(Path(d) / "u.csv", t, q, a, g, m)
            best.append(time.perf_counter() - s)
    print(f"csvwrite: 1 unit x {n} rows x 14 columns ({minutes:g} min at 100 Hz): write_unit_csv "
          f"{min(best):.2f} s, best of {repeat}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("all", "mtmanager", "mvnx", "mvnxclip", "csvwrite"), default="all")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--mvnx-frames", type=int, default=11200)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args(argv)
    if a.case in ("all", "mvnx"):
        bench_mvnx(a.mvnx_frames, a.repeat)
    if a.case in ("all", "mvnxclip"):
        bench_mvnx_clip(a.mvnx_frames, a.repeat)
    if a.case in ("all", "mtmanager"):
        bench_mtmanager(a.minutes, a.repeat)
    if a.case in ("all", "csvwrite"):
        bench_csv_write(a.minutes, a.repeat)


if __name__ == "__main__":
    main()

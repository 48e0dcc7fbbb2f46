"""``orient import`` with a user's mistakes: each is one ``OrientInputError``
line naming the file or option, never a traceback or a machine-sized
allocation (docs/import.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core.errors import OrientInputError
from core.importer import import_recording
from core.placement import write_placement
from core.recording.csv_unit import write_unit_csv

ROOT = Path(__file__).resolve().parents[1]


def _orient(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


def _still_unit(path, times):
    """A unit lying still, level: identity orientation, +g on its z axis."""
    n = len(times)
    write_unit_csv(path, times, np.tile([1.0, 0, 0, 0], (n, 1)), np.tile([0.0, 0, 9.80665], (n, 1)))


def _placement(tmp_path, units):
    pp = tmp_path / "PLACEMENT.toml"
    write_placement(pp, units)
    return pp


def test_glitched_time_is_an_error_not_a_huge_grid(tmp_path):
    """One sample whose time jumps 30 years ahead would size the recording
    grid at ~10^11 frames; it is an error naming the file and the sample."""
    t = np.arange(500) / 100.0
    t[-1] = 1e9
    _still_unit(tmp_path / "hips.csv", t)
    pp = _placement(tmp_path, {"hips": "pelvis"})
    with pytest.raises(OrientInputError) as exc:
        import_recording([tmp_path / "hips.csv"], pp, facing=0.0)
    msg = str(exc.value)
    assert "hips.csv" in msg and "sample 500" in msg and "gaps under 60 s" in msg, msg


def test_units_of_different_recordings_are_an_error(tmp_path):
    """Two units on unrelated clocks (one from 0 s, one on a Unix-time clock)
    do not overlap: an error, not a grid spanning 54 years."""
    _still_unit(tmp_path / "hips.csv", np.arange(500) / 100.0)
    _still_unit(tmp_path / "lthigh.csv", 1.7e9 + np.arange(500) / 100.0)
    pp = _placement(tmp_path, {"hips": "pelvis", "lthigh": "thigh_l"})
    with pytest.raises(OrientInputError) as exc:
        import_recording([tmp_path / "hips.csv", tmp_path / "lthigh.csv"], pp, facing=0.0)
    assert "units of one recording" in str(exc.value), str(exc.value)


def test_loss_shorter_than_the_limit_is_still_imported(tmp_path):
    """A 30 s hole in one unit is loss (invalid samples), not an error."""
    t = np.arange(1000) / 100.0
    t[600:] += 30.0
    _still_unit(tmp_path / "hips.csv", t)
    pp = _placement(tmp_path, {"hips": "pelvis"})
    take = import_recording([tmp_path / "hips.csv"], pp, facing=0.0, calibrate_from=(0.5, 4.0))
    assert take.n_frames == 1000 + 3000
    assert (~take.valid[:, 0]).sum() == 3000


def test_unit_csv_writer_keeps_a_unix_time_clock(tmp_path):
    """``write_unit_csv`` writes values exactly: 10 ms steps on a Unix-time
    clock (1.7e9 s) come back as 10 ms steps, one sample each."""
    from core.recording.csv_unit import read_unit_csv

    t = 1.7e9 + np.arange(200) / 100.0
    _still_unit(tmp_path / "u.csv", t)
    u = read_unit_csv(tmp_path / "u.csv")
    assert u.rate == pytest.approx(100.0, rel=1e-6)
    assert np.all(np.diff(u.index) == 1) and u.n_samples == 200


@pytest.mark.parametrize("option, value", [
    ("--facing", "nan"), ("--facing", "inf"), ("--rate", "inf"), ("--rate", "1e7"), ("--rate", "0.001"),
    ("--height", "nan"), ("--height", "inf"), ("--calibrate-from", "0.5:inf"),
])
def test_out_of_range_options_are_one_line(tmp_path, option, value):
    """``--facing nan`` wrote NaN into the header (a JSON traceback),
    ``--rate inf`` overflowed, ``--rate 1e7`` asked for 112 GiB, ``--rate
    0.001`` blamed ``--calibrate-from``: each is one line naming the option."""
    _still_unit(tmp_path / "hips.csv", np.arange(500) / 100.0)
    pp = _placement(tmp_path, {"hips": "pelvis"})
    out = tmp_path / "x.otake"
    r = _orient("import", tmp_path / "hips.csv", "--placement", pp, f"{option}={value}", "--facing=0"
                if option != "--facing" else "--calibrate-from=0.5:4", "-o", out)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and option in r.stderr, r.stderr
    assert not out.exists()


@pytest.mark.parametrize("option, kwargs", [
    ("--rate", {"rate": float("inf")}), ("--rate", {"rate": float("-inf")}), ("--rate", {"rate": float("nan")}),
    ("--rate", {"rate": 0.0}), ("--rate", {"rate": -50.0}), ("--rate", {"rate": 1e7}), ("--rate", {"rate": 0.001}),
    ("--rate", {"rate": "60"}), ("--rate", {"rate": True}),
    ("--height", {"height": float("inf")}), ("--height", {"height": float("nan")}), ("--height", {"height": 0.0}),
    ("--height", {"height": 3.0}), ("--height", {"height": "tall"}),
    ("--height", {"height": float("inf"), "body": True}),
    ("--calibrate-from", {"calibrate_from": (float("nan"), 3.0)}),
    ("--calibrate-from", {"calibrate_from": (0.5, float("inf"))}),
    ("--calibrate-from", {"calibrate_from": (3.0, 1.0)}), ("--calibrate-from", {"calibrate_from": (2.0, 2.0)}),
    ("--calibrate-from", {"calibrate_from": (-1.0, 2.0)}), ("--calibrate-from", {"calibrate_from": (1.0,)}),
    ("--calibrate-from", {"calibrate_from": "0.5:3"}), ("--calibrate-from", {"calibrate_from": 3.0}),
    ("--facing", {"facing": float("nan")}), ("--facing", {"facing": float("-inf")}),
    ("--orientation", {"orientation": "gyro"}),
])
def test_import_api_refuses_out_of_range_options(tmp_path, option, kwargs):
    """The import API (not only the command line) refuses each option out
    of its range with one OrientInputError naming the option, before any
    file is read: ``rate=inf`` overflowed a frame count, ``height=inf``
    with a BODY.toml without a height built an infinite body, a NaN
    window calibrated on nothing."""
    _still_unit(tmp_path / "hips.csv", np.arange(500) / 100.0)
    pp = _placement(tmp_path, {"hips": "pelvis"})
    kwargs = dict(kwargs)
    if kwargs.pop("body", False):
        kwargs["body_path"] = tmp_path / "BODY.toml"
        kwargs["body_path"].write_text("[body]\nfoot = 0.25\n")
    kwargs.setdefault("facing", 0.0)
    kwargs.setdefault("calibrate_from", (0.5, 4.0))
    with pytest.raises(OrientInputError) as exc:
        import_recording([tmp_path / "hips.csv"], pp, **kwargs)
    assert exc.value.path == option, str(exc.value)
    with pytest.raises(OrientInputError) as exc:       # before any file is read
        import_recording([tmp_path / "absent.csv"], tmp_path / "absent.toml", **kwargs)
    assert exc.value.path == option, str(exc.value)


def test_import_api_takes_one_path_as_one_file(tmp_path):
    """A single path (str or Path) is one file, not a list of its
    characters; no file at all is one error."""
    _still_unit(tmp_path / "hips.csv", np.arange(500) / 100.0)
    pp = _placement(tmp_path, {"hips": "pelvis"})
    for one in (tmp_path / "hips.csv", str(tmp_path / "hips.csv")):
        take = import_recording(one, pp, calibrate=False)
        assert take.n_frames == 500 and take.header["files"] == ["hips.csv"]
    with pytest.raises(OrientInputError, match="at least one recording file"):
        import_recording([], pp)


def test_import_api_accepts_the_range_ends(tmp_path):
    """The ends of each range are accepted: rate 1 and 1000 Hz, height 0.5
    and 2.5 m, a window starting at 0 s."""
    _still_unit(tmp_path / "hips.csv", np.arange(500) / 100.0)
    pp = _placement(tmp_path, {"hips": "pelvis"})
    for kw in ({"rate": 1.0}, {"rate": 1000}, {"rate": np.float32(60.0)}):
        take = import_recording([tmp_path / "hips.csv"], pp, calibrate=False, **kw)
        assert take.rate == float(kw["rate"])
    for h in (0.5, 2.5):
        take = import_recording([tmp_path / "hips.csv"], pp, height=h, facing=0.0, calibrate_from=(0.0, 4.0))
        assert take.header["body_source"] == f"builtin, height {h:.3f} m"
        assert take.calibration["window_s"] == [0.0, 4.0]


@pytest.mark.parametrize("cell", ["x", "1.0.2", "1,0 # note"])
def test_unit_csv_non_numeric_value_is_an_error_not_loss(tmp_path, cell):
    """An empty value is a missing sample; a garbled one names its line and
    column instead of passing as loss (genfromtxt reads both as NaN)."""
    from core.recording.csv_unit import read_unit_csv

    rows = ["time,qw,qx,qy,qz,ax,ay,az"] + [f"{i / 100},1,0,0,0,0,0,9.8" for i in range(5)]
    rows[3] = f"0.02,1,0,{cell},0,0,9.8" if "," in cell else f"0.02,1,0,{cell},0,0,0,9.8"
    rows[4] = "0.03,1,0,,0,0,0,9.8"      # empty: a missing sample, fine
    p = tmp_path / "u.csv"
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(OrientInputError) as exc:
        read_unit_csv(p)
    msg = str(exc.value)
    assert "line 4, column" in msg and "a number" in msg, msg
    rows[3] = "0.02,1,0,,0,0,0,9.8"
    p.write_text("\n".join(rows) + "\n")
    u = read_unit_csv(p)
    assert np.isnan(u.quat[2:4, 2]).all() and np.isfinite(u.quat[[0, 1, 4], 2]).all()


@pytest.mark.parametrize("blank", ["   ", ""])   # with spaces anywhere: the regex path; none: str.replace
def test_parse_rows_reads_empties_blanks_comments_and_crlf(blank):
    """The one-pass reader of both text formats: an empty value (first,
    middle or last, runs of them) is NaN, blank / whitespace / comment lines
    are skipped and line numbers still name the file's lines."""
    from core.recording import parse_rows

    text = f",1,2\r\n{blank}\r\n#note\r\n3,,4\r\n5,6,\r\n\r\n7,8,9\r\n,,"
    rows = parse_rows("f.csv", text, 10, 3, comment="#")
    want = np.array([[np.nan, 1, 2], [3, np.nan, 4], [5, 6, np.nan], [7, 8, 9], [np.nan] * 3])
    assert np.array_equal(rows.data, want, equal_nan=True)
    assert [rows.line(i) for i in range(5)] == [10, 13, 14, 16, 17]
    with pytest.raises(OrientInputError, match=r"f.csv: line 14: expected 3 comma-separated values"):
        parse_rows("f.csv", text.replace("5,6,", "5,6"), 10, 3, comment="#")


def test_mt_manager_non_numeric_value_is_an_error(tmp_path):
    """An MT Manager row with a garbled value names the line and column (it
    used to pass as a missing sample)."""
    from core.recording import read_units

    p = tmp_path / "rec_00B40B91.txt"
    p.write_text("// Update Rate: 100.0Hz\nPacketCounter,SampleTimeFine,Quat_q0,Quat_q1,Quat_q2,Quat_q3\n"
                 "1,,1,0,0,0\n2,,1,0,0,0\n3,,1,0,0?,0\n")
    with pytest.raises(OrientInputError, match=r"line 5, column 5: expected a number"):
        read_units([p])
    p.write_text(p.read_text().replace("0?", ""))
    (u,) = read_units([p])
    assert u.unit_id == "00B40B91" and np.isnan(u.quat[2, 2]) and u.index.tolist() == [1, 2, 3]

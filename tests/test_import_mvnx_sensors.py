"""The MVNX sensor reader (``core/recording/mvnx_sensors.py``): exact values
of a small hand-written MVNX, the real MVN export against an independent
parse, and each malformed frame as one ``OrientInputError`` naming the
file, the frame (index and time) and what was expected (docs/import.md)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from core.errors import OrientInputError
from core.recording import read_units
from core.recording.mvnx_sensors import read_mvnx_sensors

from conftest import shared_path

G = 9.80665
S2 = np.sqrt(0.5)

#: Two sensors, three normal frames at 60 Hz (an identity frame first, which
#: carries no sensor data and is not part of the recording).
#: Frame 10: Pelvis level (quaternion written unnormalised, 2 0 0 0), T8 turned
#: +90° about Z; frame 11: Pelvis +90° about X; frame 12: both level.
FRAMES = {
    10: ("2 0 0 0  {c} 0 0 {c}", "0.5 -0.25 1.0  1 2 3", "0.1 0.2 0.3  0.4 0.5 0.6"),
    11: ("{c} {c} 0 0  1 0 0 0", "0 0 0  0 0 -9.80665", "1 0 0  0 1 0"),
    12: ("1 0 0 0  1 0 0 0", "0 0 0  0 0 0", "0 0 1  0 0 1"),
}


def _mvnx(path, frames=None, *, ns=True, drop=(), replace=None, rate="60", index=None):
    """Write a small MVNX: ``drop`` = {(frame, field)} left out, ``replace`` =
    {(frame, field): text}, ``index`` = {frame: attribute text} (None: no
    attribute)."""
    frames = FRAMES if frames is None else frames
    replace, index = replace or {}, index or {}
    fields = ("sensorOrientation", "sensorFreeAcceleration", "sensorMagneticField")
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<mvnx version="4"%s>' % (' xmlns="http://www.xsens.com/mvn/mvnx"' if ns else ""),
           f'<subject label="test" frameRate="{rate}" configuration="FullBody">',
           '<segments><segment label="Pelvis" id="1"/><segment label="T8" id="2"/></segments>',
           '<sensors><sensor label="Pelvis"/><sensor label="T8"/></sensors>',
           '<frames segmentCount="2" sensorCount="2">',
           '<frame time="0" tc="00:00:00:00" ms="0" type="identity"><orientation>1 0 0 0 1 0 0 0</orientation>'
           '<position>0 0 0 0 0 0</position></frame>']
    for k, (n, texts) in enumerate(frames.items()):
        ix = index.get(n, str(n))
        attr = "" if ix is None else f' index="{ix}"'
        out.append(f'<frame time="{round(1000 * k / 60)}"{attr} type="normal">')
        out.append('<orientation>1 0 0 0 1 0 0 0</orientation><position>0 0 0 0 0 0</position>')
        for name, text in zip(fields, texts):
            if (n, name) in drop:
                continue
            text = replace.get((n, name), text).format(c=repr(S2))
            out.append(f"<{name}>{text}</{name}>")
        out.append("</frame>")
    out += ["</frames>", "</subject>", "</mvnx>"]
    path.write_text("\n".join(out), encoding="utf-8")
    return path


@pytest.mark.parametrize("ns", [True, False])
def test_small_mvnx_exact_values(tmp_path, ns):
    """Values worked by hand: quaternions normalised, specific force
    f = Rᵀ (a_free − g) with g = (0, 0, −9.80665), magnetometer as written,
    the frame index from the ``index`` attribute; with and without the MVNX
    namespace."""
    units = read_units([_mvnx(tmp_path / "small.mvnx", ns=ns)])
    assert [u.unit_id for u in units] == ["Pelvis", "T8"]
    pel, t8 = units
    for u in units:
        assert u.rate == 60.0 and u.format == "mvnx" and u.gyr is None
        np.testing.assert_array_equal(u.index, [10, 11, 12])
        assert u.index.dtype == np.int64
    np.testing.assert_allclose(pel.quat, [[1, 0, 0, 0], [S2, S2, 0, 0], [1, 0, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(t8.quat, [[S2, 0, 0, S2], [1, 0, 0, 0], [1, 0, 0, 0]], atol=1e-15)
    # frame 10: Pelvis level: f = a + (0, 0, g); T8 +90° about Z: Rᵀ (x, y, z) = (y, −x, z)
    # frame 11: Pelvis +90° about X: Rᵀ (x, y, z) = (x, z, −y); T8 in free fall: f = 0
    np.testing.assert_allclose(pel.acc, [[0.5, -0.25, 1.0 + G], [0, G, 0], [0, 0, G]], atol=1e-12)
    np.testing.assert_allclose(t8.acc, [[2, -1, 3 + G], [0, 0, 0], [0, 0, G]], atol=1e-12)
    np.testing.assert_array_equal(pel.mag, [[0.1, 0.2, 0.3], [1, 0, 0], [0, 0, 1]])
    np.testing.assert_array_equal(t8.mag, [[0.4, 0.5, 0.6], [0, 1, 0], [0, 0, 1]])


def test_small_mvnx_missing_fields(tmp_path):
    """A frame without ``sensorMagneticField``: no magnetometer for the file
    (the other quantities kept); frames without an ``index`` attribute are
    numbered by position."""
    units = read_mvnx_sensors(_mvnx(tmp_path / "m.mvnx", drop={(11, "sensorMagneticField")}))
    assert all(u.mag is None for u in units)
    np.testing.assert_allclose(units[0].acc[2], [0, 0, G], atol=1e-12)
    units = read_mvnx_sensors(_mvnx(tmp_path / "i.mvnx", index={10: None, 11: None, 12: None}))
    np.testing.assert_array_equal(units[0].index, [0, 1, 2])


def test_values_over_several_lines(tmp_path):
    """A field written over several lines, tab-separated or with blank
    padding reads the same as on one line."""
    plain = read_mvnx_sensors(_mvnx(tmp_path / "a.mvnx"))
    spread = read_mvnx_sensors(_mvnx(tmp_path / "b.mvnx", replace={
        (11, "sensorOrientation"): "\n  {c}\t{c}  0 0\n 1 0 0 0\n",
        (12, "sensorFreeAcceleration"): "0\t0\t0\r\n0 0 0  "}))
    for a, b in zip(plain, spread):
        for f in ("index", "quat", "acc", "mag"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


@pytest.mark.parametrize("edit, where, expected, found", [
    ({"replace": {(11, "sensorOrientation"): "1 0 0 0 1 0 0"}}, "frame 11 (time 17 ms)",
     "8 sensorOrientation values (2 sensors)", "7 values"),
    ({"replace": {(12, "sensorFreeAcceleration"): "0 0 0 0 0 0 0"}}, "frame 12 (time 33 ms)",
     "6 sensorFreeAcceleration values (2 sensors)", "7 values"),
    ({"replace": {(10, "sensorMagneticField"): ""}}, "frame 10 (time 0 ms)",
     "6 sensorMagneticField values (2 sensors)", "0 values"),
    ({"replace": {(n, "sensorMagneticField"): "1 2 3 4 5 6 7" for n in FRAMES}}, "frame 10 (time 0 ms)",
     "6 sensorMagneticField values (2 sensors)", "7 values"),
    ({"replace": {(12, "sensorMagneticField"): "1 2 3\n4 5"}}, "frame 12 (time 33 ms)",
     "6 sensorMagneticField values (2 sensors)", "5 values"),
    ({"replace": {(11, "sensorOrientation"): "1 0 0 0 1 0 0 1e999"}}, "frame 11 (time 17 ms)",
     "8 sensorOrientation values (2 sensors), all finite", "1e999"),
    ({"replace": {(11, "sensorFreeAcceleration"): "0 0 0 0 0 x9"}}, "frame 11 (time 17 ms)",
     "6 sensorFreeAcceleration values (2 sensors)", "'x9' in <sensorFreeAcceleration>"),
    ({"replace": {(12, "sensorOrientation"): "1 0 0 0 nan 0 0 0"}}, "frame 12 (time 33 ms)",
     "8 sensorOrientation values (2 sensors), all finite", "nan"),
    ({"drop": {(12, "sensorOrientation")}}, "frame 12 (time 33 ms)",
     "a <sensorOrientation> element", "missing"),
    ({"drop": {(10, "sensorFreeAcceleration")}}, "frame 10 (time 0 ms)",
     "a <sensorFreeAcceleration> element", "missing"),
    ({"index": {11: "ten"}}, "frame ten (time 17 ms)", "an integer frame index", "ten"),
    ({"index": {12: "1e300"}}, "frame 1e300 (time 33 ms)", "an integer frame index", "1e300"),
    ({"index": {12: "11"}}, "frame 11 (time 33 ms)", "a frame index after 11", "11"),
])
def test_malformed_frame_is_one_clear_error(tmp_path, edit, where, expected, found):
    """Each malformed frame: one OrientInputError naming the file, the frame
    by its index and time, what was expected and what was found."""
    path = _mvnx(tmp_path / "bad.mvnx", **edit)
    with pytest.raises(OrientInputError) as exc:
        read_units([path])
    e = exc.value
    assert e.path == str(path) and e.position == where, str(e)
    assert e.expected.startswith(expected), str(e)
    assert str(e.found) == found, str(e)


def test_file_level_errors(tmp_path):
    """No frame rate, no normal frames: errors naming the file."""
    with pytest.raises(OrientInputError, match="frame rate"):
        read_units([_mvnx(tmp_path / "r.mvnx", rate="0")])
    with pytest.raises(OrientInputError, match="frames of type normal"):
        read_units([_mvnx(tmp_path / "n.mvnx", frames={})])


def test_real_mvnx_equals_an_independent_parse():
    """The real MVN export (112 frames, 11 sensors) against a frame-by-frame
    parse written here with ElementTree and scipy's rotations: quaternions
    normalised, f = Rᵀ (a_free − g), magnetometer and frame index as written."""
    path = shared_path("xsens", "test_mocap.mvnx")
    units = read_units([path])
    ns = "{http://www.xsens.com/mvn/mvnx}"
    sub = ET.parse(path).getroot().find(ns + "subject")
    labels = [s.get("label") for s in sub.find(ns + "sensors")]
    frames = [f for f in sub.find(ns + "frames") if f.get("type") == "normal"]
    assert [u.unit_id for u in units] == labels and len(frames) == 112

    def field(name, w):
        return np.array([[float(v) for v in f.find(ns + name).text.split()] for f in frames]).reshape(
            len(frames), len(labels), w)

    q, a, m = field("sensorOrientation", 4), field("sensorFreeAcceleration", 3), field("sensorMagneticField", 3)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    index = [int(f.get("index")) for f in frames]
    for s, u in enumerate(units):
        assert u.rate == 60.0 and u.n_samples == 112
        np.testing.assert_array_equal(u.index, index)
        np.testing.assert_allclose(u.quat, q[:, s], rtol=0, atol=1e-15)
        r = Rotation.from_quat(q[:, s][:, [1, 2, 3, 0]])          # scipy: x, y, z, w
        want = r.inv().apply(a[:, s] - [0.0, 0.0, -G])
        np.testing.assert_allclose(u.acc, want, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(u.mag, m[:, s])

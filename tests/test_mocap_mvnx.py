"""The MVNX segment reader (``core/mocap/mvnx.py`` ``read_mvnx``, parsed over
all frames at once by ``core/mocap/mvnx_frames.py``): exact values of a
small hand-written MVNX, the real MVN export against an independent
frame-by-frame parse, and each malformed frame as one ``OrientInputError``
naming the file, the frame (index and time), what was expected and what was
found."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from conftest import shared_path
from core.body import SEGMENT_INDEX
from core.errors import OrientInputError
from core.mocap.mvnx import read_mvnx

C = np.sqrt(0.5)

#: Three segments (Pelvis → T8 → Head), three normal frames at 60 Hz after
#: an identity frame (the calibration pose: not part of the recording).
#: Frame 10: all level (the pelvis quaternion written unnormalised, 2 0 0 0);
#: frame 11: pelvis turned +90° about Z; frame 12: all level again, moved.
FRAMES = {
    10: ("2 0 0 0  1 0 0 0  1 0 0 0", "0 0 1  0 0 1.3  0 0 1.6", "1 0"),
    11: ("{c} 0 0 {c}  1 0 0 0  1 0 0 0", "0.1 0 1  0.1 0 1.3  0.1 0 1.6", "0 1"),
    12: ("1 0 0 0  1 0 0 0  1 0 0 0", "0.2 -0.05 1  0.2 -0.05 1.3  0.2 -0.05 1.6", "0.4 0.6"),
}
FIELDS = ("orientation", "position", "footContacts")


def _mvnx(path, *, ns=True, drop=(), replace=None, attrs=None, rate="60", sep=None):
    """Write the small MVNX: ``drop`` = {(frame, field)} left out,
    ``replace`` = {(frame, field): text}, ``attrs`` = {frame: attribute
    text of the <frame> element} (default ``time="…" index="…"``), ``sep``
    replaces the double spaces between segments (e.g. a newline)."""
    replace, attrs = replace or {}, attrs or {}
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<mvnx version="4"%s>' % (' xmlns="http://www.xsens.com/mvn/mvnx"' if ns else ""),
           f'<subject label="test" frameRate="{rate}" segmentCount="3" configuration="Custom">',
           '<segments>',
           '<segment label="Pelvis" id="1"><points><point label="jL5"><pos_b>0 0 0.1</pos_b></point>'
           '<point label="pSacrum"><pos_b>-0.1 0 -0.02</pos_b></point></points></segment>',
           '<segment label="T8" id="2"><points><point label="jL5"><pos_b>0 0 0</pos_b></point>'
           '<point label="jC1"><pos_b>0 0 0.3</pos_b></point></points></segment>',
           '<segment label="Head" id="3"><points><point label="jC1"><pos_b>0 0 0</pos_b></point>'
           '<point label="pTopOfHead"><pos_b>0 0 0.2</pos_b></point></points></segment>',
           '</segments>',
           '<sensors><sensor label="Pelvis"/><sensor label="T8"/></sensors>',
           '<joints><joint label="jL5T8"><connector1>Pelvis/jL5</connector1><connector2>T8/jL5</connector2></joint>'
           '<joint label="jC1Head"><connector1>T8/jC1</connector1><connector2>Head/jC1</connector2></joint></joints>',
           '<footContactDefinition><contactDefinition index="1" label="LeftFoot_Toe"/>'
           '<contactDefinition index="0" label="LeftFoot_Heel"/></footContactDefinition>',
           '<frames segmentCount="3">',
           '<frame time="0" tc="00:00:00:00" ms="0" type="identity"><orientation>1 0 0 0 1 0 0 0 1 0 0 0</orientation>'
           '<position>0 0 1 0 0 1.3 0 0 1.6</position></frame>']
    for k, (n, texts) in enumerate(FRAMES.items()):
        a = attrs.get(n, f'time="{round(1000 * k / 60)}" index="{n}"')
        out.append(f'<frame {a} type="normal">')
        for name, text in zip(FIELDS, texts):
            if (n, name) in drop:
                continue
            text = replace.get((n, name), text).format(c=repr(C))
            if sep is not None:
                text = text.replace("  ", sep)
            out.append(f"<{name}>{text}</{name}>")
        out.append("</frame>")
    out += ["</frames>", "</subject>", "</mvnx>"]
    path.write_text("\n".join(out), encoding="utf-8")
    return path


@pytest.mark.parametrize("ns", [True, False])
def test_small_mvnx_exact_values(tmp_path, ns):
    """Values worked by hand: times index / rate from the first frame,
    segment positions as written, quaternions normalised, contacts ordered
    by their definition index and > 0.5, MVN points in the world; with and
    without the MVNX namespace."""
    clip = read_mvnx(_mvnx(tmp_path / "small.mvnx", ns=ns))
    assert clip.n_frames == 3 and clip.rate == pytest.approx(60.0)
    assert np.allclose(clip.times, [0.0, 1 / 60, 2 / 60], rtol=0, atol=1e-15) and clip.times.dtype == np.float64
    assert clip.joint_names == ["Pelvis", "T8", "Head"]
    x, y = np.array([0.0, 0.1, 0.2]), np.array([0.0, 0.0, -0.05])
    want = np.stack([np.stack([x, y, np.full(3, z)], 1) for z in (1.0, 1.3, 1.6)], 1)
    assert clip.joint_pos.dtype == np.float64 and np.array_equal(clip.joint_pos, want)
    assert np.array_equal(clip.pelvis_pos, want[:, 0])
    assert np.allclose(clip.seg_quat[:, SEGMENT_INDEX["pelvis"]], [[1, 0, 0, 0], [C, 0, 0, C], [1, 0, 0, 0]],
                       atol=1e-12)
    assert np.allclose(clip.seg_quat[:, SEGMENT_INDEX["chest"]], [1, 0, 0, 0], atol=1e-12)
    assert list(clip.contacts_ref) == ["LeftFoot_Heel", "LeftFoot_Toe"]
    assert clip.contacts_ref["LeftFoot_Heel"].tolist() == [True, False, False]
    assert clip.contacts_ref["LeftFoot_Toe"].tolist() == [False, True, True]
    # sacrum: pos_b in the pelvis frame; turned 90° about Z in frame 11
    b = clip.body
    assert np.allclose(b.point_local[b.point_index("sacrum")], [-0.1, 0.0, -0.02], atol=1e-9)
    m = clip.meta
    assert (m["format"], m["configuration"], m["frame_rate"], m["mvnx_version"]) == ("mvnx", "Custom", 60.0, "4")
    assert m["segments_without_sensor"] == ["Head"]
    assert set(m["missing_segments"]) == {"upperarm_l", "forearm_l", "hand_l", "upperarm_r", "forearm_r",
                                          "hand_r", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r"}


def _same_clip(a, b):
    assert np.array_equal(a.times, b.times) and np.array_equal(a.joint_pos, b.joint_pos)
    assert np.array_equal(a.pelvis_pos, b.pelvis_pos) and np.array_equal(a.seg_quat, b.seg_quat)
    assert {k: v.tolist() for k, v in a.contacts_ref.items()} == {k: v.tolist() for k, v in b.contacts_ref.items()}


@pytest.mark.parametrize("sep", ["\n", "\t", " \n\t "])
def test_values_over_lines_or_tabs(tmp_path, sep):
    """Whitespace between values may be newlines or tabs (numpy's row
    reader refuses a row over several lines: the fallback reads it)."""
    _same_clip(read_mvnx(_mvnx(tmp_path / "a.mvnx", sep=sep)), read_mvnx(_mvnx(tmp_path / "b.mvnx")))


def test_times_without_index_or_rate(tmp_path):
    """Without an ``index`` (or a frame rate) a frame's time is its ``time``
    attribute, ms; without either, its place among all frames, ms."""
    no_index = {10: 'time="100"', 11: 'time="125"', 12: 'time="160"'}
    clip = read_mvnx(_mvnx(tmp_path / "t.mvnx", attrs=no_index))
    assert np.allclose(clip.times, [0.0, 0.025, 0.060], atol=1e-15)
    clip = read_mvnx(_mvnx(tmp_path / "r.mvnx", rate="0"))       # times 0, 17, 33 ms
    assert np.allclose(clip.times, [0.0, 0.017, 0.033], atol=1e-15)
    mixed = {10: 'index="10"', 11: 'time="40"', 12: 'index="12"'}  # 10/60 s, 0.040 s, 12/60 s
    clip = read_mvnx(_mvnx(tmp_path / "m.mvnx", attrs={**mixed, 11: 'time="180"'}))
    assert np.allclose(clip.times, [0.0, 0.180 - 10 / 60, 2 / 60], atol=1e-15)
    clip = read_mvnx(_mvnx(tmp_path / "p.mvnx", attrs={10: "", 11: "", 12: ""}))  # places 1, 2, 3 (identity is 0)
    assert np.allclose(clip.times, [0.0, 0.001, 0.002], atol=1e-15)


BAD = {
    "position count": (dict(replace={(11, "position"): "0.1 0 1  0.1 0 1.3  0.1 0"}),
                       "frame 11 (time 17 ms): expected 9 position values (3 segments), found '8 values'"),
    "orientation count": (dict(replace={(12, "orientation"): "1 0 0 0  1 0 0 0  1 0 0 0  1"}),
                          "frame 12 (time 33 ms): expected 12 orientation values (3 segments), found '13 values'"),
    "empty orientation": (dict(replace={(10, "orientation"): ""}),
                          "frame 10 (time 0 ms): expected 12 orientation values (3 segments), found '0 values'"),
    "not a number": (dict(replace={(11, "orientation"): "{c} 0 0 {c}  1 0 0 0  1 0 x1 0"}),
                     "frame 11 (time 17 ms): expected 12 orientation values (3 segments), "
                     "found \"'x1' in <orientation>\""),
    "comma decimal": (dict(replace={(12, "position"): "0,2 -0.05 1  0.2 -0.05 1.3  0.2 -0.05 1.6"}),
                      "frame 12 (time 33 ms): expected 9 position values (3 segments), found \"'0,2' in <position>\""),
    "infinite": (dict(replace={(11, "position"): "0.1 0 1  0.1 inf 1.3  0.1 0 1.6"}),
                 "frame 11 (time 17 ms): expected 9 position values (3 segments), all finite, found 'inf'"),
    "nan": (dict(replace={(12, "orientation"): "1 0 0 0  nan 0 0 0  1 0 0 0"}),
            "frame 12 (time 33 ms): expected 12 orientation values (3 segments), all finite, found 'nan'"),
    "missing position": (dict(drop={(12, "position")}),
                         "frame 12 (time 33 ms): expected a <position> element (9 position values (3 segments)), "
                         "found 'missing'"),
    "missing contacts": (dict(drop={(11, "footContacts")}),
                         "frame 11 (time 17 ms): expected a <footContacts> element (2 foot contact flags), "
                         "found 'missing'"),
    "contact count": (dict(replace={(10, "footContacts"): "1"}),
                      "frame 10 (time 0 ms): expected 2 foot contact flags, found '1 values'"),
    "bad index": (dict(attrs={11: 'time="17" index="1x"'}),
                  "frame 1x (time 17 ms): expected an integer frame index, found '1x'"),
    "infinite index": (dict(attrs={12: 'time="33" index="inf"'}),
                       "frame inf (time 33 ms): expected an integer frame index, found 'inf'"),
    "bad time": (dict(attrs={10: 'time="0"', 11: 'time="abc"', 12: 'time="33"'}),
                 "frame 1 (time abc ms): expected a frame time in ms, found 'abc'"),
    "repeated index": (dict(attrs={12: 'time="33" index="11"'}),
                       "frame 2: expected a time after the previous frame's 0.0166667 s, found '0.0166667 s'"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_malformed_frame_names_its_position(tmp_path, case):
    kw, msg = BAD[case]
    p = _mvnx(tmp_path / "bad.mvnx", **kw)
    with pytest.raises(OrientInputError) as e:
        read_mvnx(p)
    assert str(e.value) == f"{p}: {msg}"


def test_real_export_against_a_frame_by_frame_parse():
    """test_mocap.mvnx (MVN Analyze, 23 segments, 112 frames): positions,
    times and contacts equal a separate ElementTree walk of the normal
    frames; orientations equal theirs normalised (up to the sign the clip
    keeps continuous)."""
    path = shared_path("xsens", "test_mocap.mvnx")
    clip = read_mvnx(path)
    ns = "{http://www.xsens.com/mvn/mvnx}"
    subject = ET.parse(path).getroot().find(ns + "subject")
    frames = [f for f in subject.find(ns + "frames") if f.get("type") == "normal"]
    labels = [s.get("label") for s in subject.find(ns + "segments")]
    rate = float(subject.get("frameRate"))

    def values(tag):
        return np.array([[float(v) for v in f.find(ns + tag).text.split()] for f in frames])

    n, S = len(frames), len(labels)
    assert (clip.n_frames, clip.joint_names) == (n, labels)
    assert np.array_equal(clip.joint_pos, values("position").reshape(n, S, 3))
    index = np.array([int(f.get("index")) for f in frames])
    assert np.allclose(clip.times, (index - index[0]) / rate, rtol=0, atol=1e-12)
    defs = sorted(subject.find(ns + "footContactDefinition"), key=lambda d: int(d.get("index")))
    contacts = values("footContacts") > 0.5
    assert list(clip.contacts_ref) == [d.get("label") for d in defs]
    for i, d in enumerate(defs):
        assert np.array_equal(clip.contacts_ref[d.get("label")], contacts[:, i])
    q = values("orientation").reshape(n, S, 4)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    pel = clip.seg_quat[:, SEGMENT_INDEX["pelvis"]]
    assert np.allclose(np.abs(np.sum(pel * q[:, labels.index("Pelvis")], -1)), 1.0, atol=1e-12)


def test_real_export_repeated_frames(tmp_path):
    """The real export's normal frames repeated three times (renumbered):
    each repeat carries the same segment positions and contacts."""
    path = shared_path("xsens", "test_mocap.mvnx")
    text = path.read_text(encoding="utf-8")
    frames = re.findall(r"[ \t]*<frame [^>]*type=\"normal\".*?</frame>\n", text, re.S)
    a, b = text.index(frames[0]), text.rindex(frames[-1]) + len(frames[-1])
    out = []
    for k in range(3 * len(frames)):
        f = re.sub(r' index="[^"]*"', f' index="{k}"', frames[k % len(frames)], count=1)
        out.append(re.sub(r' time="[^"]*"', f' time="{round(1000 * k / 60)}"', f, count=1))
    long = tmp_path / "long.mvnx"
    long.write_text(text[:a] + "".join(out) + text[b:], encoding="utf-8")
    one, three = read_mvnx(path), read_mvnx(long)
    n = one.n_frames
    assert three.n_frames == 3 * n
    assert np.array_equal(three.joint_pos, np.concatenate([one.joint_pos] * 3))
    assert np.allclose(three.times, np.arange(3 * n) / 60.0, rtol=0, atol=1e-12)
    for k, v in one.contacts_ref.items():
        assert np.array_equal(three.contacts_ref[k], np.tile(v, 3))

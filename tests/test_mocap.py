"""Mocap readers against truth that does not come from the readers:
hand-computed rotations, the same CMU take in two formats, DeepMimic clips
with known properties, and malformed files with known error positions."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from conftest import shared_path
from core import quat as Q
from core.body import SEGMENT_INDEX, SEGMENTS
from core.errors import OrientInputError
from core.mocap import crop, detect_format, load_mocap
from core.mocap.bvh import bvh_world, parse_bvh, read_bvh

# ------------------------------------------------------------------ helpers
Rx90 = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
Ry90 = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)
Rz90 = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)


def zup(v):
    """Hand mapping Y-up → Z-up: (x, y, z) → (x, −z, y)."""
    v = np.asarray(v, float)
    return np.array([v[..., 0], -v[..., 2], v[..., 1]]).T if v.ndim > 1 else np.array([v[0], -v[2], v[1]])


ROT3 = "CHANNELS 3 Zrotation Xrotation Yrotation"


def humanoid_bvh(frames, root="ROOT Hips", root_channels="CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
                 arm_channels=ROT3, extra_root=None, unit=1.0, knee_channels=ROT3):
    """A small humanoid BVH (cm-sized numbers × unit).  ``frames``: rows of
    channel values (list of lists).  Joint order: see the text."""
    u = unit

    def o(x, y, z):
        return f"OFFSET {x * u:g} {y * u:g} {z * u:g}"

    legs = ""
    for side, sx in (("Left", 1), ("Right", -1)):
        legs += f"""
  JOINT {side}UpLeg
  {{
    {o(sx * 10, -5, 0)}
    {ROT3}
    JOINT {side}Leg
    {{
      {o(0, -42, 0)}
      {knee_channels}
      JOINT {side}Foot
      {{
        {o(0, -40, 0)}
        {ROT3}
        JOINT {side}ToeBase
        {{
          {o(0, -6, 12)}
          {ROT3}
          End Site
          {{
            {o(0, 0, 6)}
          }}
        }}
      }}
    }}
  }}"""
    arms = ""
    for side, sx in (("Left", 1), ("Right", -1)):
        arms += f"""
      JOINT {side}Shoulder
      {{
        {o(sx * 3, 20, 0)}
        {ROT3}
        JOINT {side}Arm
        {{
          {o(sx * 15, 0, 0)}
          {arm_channels}
          JOINT {side}ForeArm
          {{
            {o(sx * 28, 0, 0)}
            {ROT3}
            JOINT {side}Hand
            {{
              {o(sx * 25, 0, 0)}
              {ROT3}
              End Site
              {{
                {o(sx * 18, 0, 0)}
              }}
            }}
          }}
        }}
      }}"""
    body = f"""
  {o(0, 0, 0) if extra_root else o(0, 95, 0)}
  {root_channels}{legs}
  JOINT Spine
  {{
    {o(0, 10, 0)}
    {ROT3}
    JOINT Spine1
    {{
      {o(0, 15, 0)}
      {ROT3}
      JOINT Neck
      {{
        {o(0, 22, 0)}
        {ROT3}
        JOINT Head
        {{
          {o(0, 8, 0)}
          {ROT3}
          End Site
          {{
            {o(0, 20, 0)}
          }}
        }}
      }}{arms}
    }}
  }}"""
    if extra_root:
        text = f"HIERARCHY\n{extra_root}\n{{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition Zposition\n  JOINT Hips\n  {{{body}\n  }}\n}}\n"
    else:
        text = f"HIERARCHY\n{root}\n{{{body}\n}}\n"
    text += f"MOTION\nFrames: {len(frames)}\nFrame Time: 0.0083333\n"
    text += "".join(" ".join(f"{v:g}" for v in row) + "\n" for row in frames)
    return text


def n_channels(text):
    return sum(int(line.split()[1]) for line in text.splitlines() if line.strip().startswith("CHANNELS"))


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def column(text, joint, channel):
    """Motion column index of a joint's channel, counted by hand from the text."""
    col = 0
    current = None
    for line in text.splitlines():
        s = line.split()
        if s[:1] in (["ROOT"], ["JOINT"]):
            current = s[1]
        if s[:1] == ["CHANNELS"]:
            for k, c in enumerate(s[2:]):
                if current == joint and c == channel:
                    return col + k
            col += int(s[1])
    raise KeyError((joint, channel))


# ------------------------------------------------------------ BVH analytic
@pytest.mark.parametrize(
    "order, expected",
    [
        # R = R_first · R_second · R_third applied to e = (1, 2, 3), by hand
        ("Zrotation Xrotation Yrotation", (-1, 3, 2)),  # Rz Rx Ry e
        ("Xrotation Yrotation Zrotation", (3, -2, 1)),  # Rx Ry Rz e
        ("Yrotation Xrotation Zrotation", (1, -3, 2)),  # Ry Rx Rz e
    ],
)
def test_channel_orders_90_degrees(tmp_path, order, expected):
    # check the hand arithmetic with explicit matrices first
    mats = {"X": Rx90, "Y": Ry90, "Z": Rz90}
    axes = [c[0] for c in order.split()]
    R = mats[axes[0]] @ mats[axes[1]] @ mats[axes[2]]
    assert np.allclose(R @ [1, 2, 3], expected)
    text = f"""HIERARCHY
ROOT base
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {order}
  End Site
  {{
    OFFSET 1 2 3
  }}
}}
MOTION
Frames: 1
Frame Time: 0.01
10 20 30 90 90 90
"""
    d = parse_bvh(text, "t.bvh")
    pos, q, ends = bvh_world(d)
    assert np.allclose(pos[0, 0], [10, 20, 30])
    assert np.allclose(ends[0, 0], np.add([10, 20, 30], expected), atol=1e-9)


def test_humanoid_positions_and_orders_by_hand(tmp_path):
    text = humanoid_bvh([], arm_channels="CHANNELS 3 Xrotation Yrotation Zrotation")
    nch = n_channels(text)
    row = np.zeros(nch)
    row[column(text, "Hips", "Xposition")] = 5.0
    row[column(text, "Hips", "Yposition")] = 90.0
    row[column(text, "Hips", "Zposition")] = -20.0
    row[column(text, "Hips", "Yrotation")] = 90.0  # turn the body: Ry90
    row[column(text, "LeftArm", "Zrotation")] = -90.0  # left arm down (XYZ order joint)
    row[column(text, "LeftLeg", "Xrotation")] = 90.0  # knee bent 90°
    line = " ".join(f"{v:g}" for v in row) + "\n"
    p = write(tmp_path, "h.bvh", text.replace("Frames: 0", "Frames: 2") + line + line)
    clip = read_bvh(p, scale=0.01)
    names = clip.joint_names
    J = {n: clip.joint_pos[0, names.index(n)] for n in names}
    hips = np.array([5, 90, -20.0])
    # by hand, Y-up cm: Ry90 maps (x,y,z) → (z, y, −x)
    ry = lambda v: np.array([v[2], v[1], -v[0]], float)  # noqa: E731
    chest = hips + ry([0, 25, 0])
    l_sh = chest + ry([3, 20, 0])  # LeftShoulder
    l_arm = l_sh + ry([15, 0, 0])
    # LeftArm local Rz(-90): x → −y ; elbow = arm + Ry90 · Rz(−90) · (28, 0, 0)
    l_elbow = l_arm + ry([0, -28, 0])
    l_hip = hips + ry([10, -5, 0])
    l_knee = l_hip + ry([0, -42, 0])
    # LeftLeg Rx90: y → z ; ankle = knee + Ry90 · Rx90 · (0, −40, 0) = knee + Ry90 (0, 0, −40)
    l_ankle = l_knee + ry([0, 0, -40])
    for name, v in [("Hips", hips), ("Spine1", chest), ("LeftArm", l_arm), ("LeftForeArm", l_elbow),
                    ("LeftUpLeg", l_hip), ("LeftLeg", l_knee), ("LeftFoot", l_ankle)]:
        assert np.allclose(J[name], zup(v) * 0.01, atol=1e-9), name
    # segment mapping and pelvis path
    assert clip.meta["segment_joints"]["chest"] == "Spine1"
    assert clip.meta["segment_joints"]["hand_l"] == "LeftHand"
    assert np.allclose(clip.pelvis_pos[0], zup(hips) * 0.01)
    # rigid chains map exactly
    for s in ("thigh_l", "shank_l", "foot_l", "forearm_l", "hand_l"):
        assert clip.meta["fit_residual_m"][s] < 1e-9
    # segment orientation of the turned pelvis: Ry90 in Y-up = Rz90 in Z-up
    assert np.degrees(Q.angle_between(clip.seg_quat[0, 0], Q.from_axis_angle([0, 0, 1], np.pi / 2))) < 1e-6


def test_position_channels_on_a_child_replace_the_offset(tmp_path):
    text = humanoid_bvh([], arm_channels="CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation")
    nch = n_channels(text)
    row = np.zeros(nch)
    row[column(text, "Hips", "Yposition")] = 95.0
    row[column(text, "LeftArm", "Xposition")] = 20.0  # OFFSET says 15
    row[column(text, "LeftArm", "Yposition")] = 1.0
    row[column(text, "LeftArm", "Zposition")] = 2.0
    text = text.replace("Frames: 0", "Frames: 1") + " ".join(f"{v:g}" for v in row) + "\n"
    clip = read_bvh(write(tmp_path, "p.bvh", text), scale="cm")
    J = dict(zip(clip.joint_names, clip.joint_pos[0]))
    l_sh = np.array([0, 95 + 25 + 20, 0]) + [3, 0, 0]
    assert np.allclose(J["LeftArm"], zup(l_sh + [20, 1, 2]) * 0.01)


def test_ground_projection_root_is_not_the_pelvis(tmp_path):
    text = humanoid_bvh([], extra_root="ROOT Reference")
    nch = n_channels(text)
    row = np.zeros(nch)
    row[column(text, "Reference", "Xposition")] = 100.0  # root moves on the floor
    row[column(text, "Hips", "Yposition")] = 93.0
    text = text.replace("Frames: 0", "Frames: 1") + " ".join(f"{v:g}" for v in row) + "\n"
    clip = read_bvh(write(tmp_path, "g.bvh", text))
    assert clip.meta["segment_joints"]["pelvis"] == "Hips"
    assert np.allclose(clip.pelvis_pos[0], zup([100, 93, 0]) * 0.01)


@pytest.mark.parametrize("unit, expected", [(1.0, 0.01), (0.01, 1.0), (10.0, 0.001), (1 / 5.6444, 0.056444)])
def test_unit_detection(tmp_path, unit, expected):
    text = humanoid_bvh([], unit=unit)
    row = np.zeros(n_channels(text))
    text = text.replace("Frames: 0", "Frames: 1") + " ".join(f"{v:g}" for v in row) + "\n"
    clip = read_bvh(write(tmp_path, "u.bvh", text))
    assert clip.meta["scale_m_per_unit"] == pytest.approx(expected, rel=1e-3)
    # the skeleton comes out ~1.8 m tall whatever the file unit
    assert 1.6 < clip.body.height() < 2.0


def _walkish_rows(text, n, tpose=False, seed=0):
    rng = np.random.default_rng(seed)
    nch = n_channels(text)
    t = np.arange(n) / 120.0
    rows = 5.0 * np.sin(2 * np.pi * 1.0 * t[:, None] + rng.uniform(0, 6, nch)) + rng.uniform(-3, 3, nch)
    rows[:, column(text, "Hips", "Yposition")] = 95.0
    if tpose:
        rows[0] = 0.0
        rows[0, column(text, "Hips", "Yposition")] = 95.0
        rows[0, column(text, "LeftArm", "Zrotation")] = 21.0
        rows[0, column(text, "RightArm", "Zrotation")] = -21.0
        rows[1:, column(text, "LeftArm", "Zrotation")] -= 60.0
    return rows


@pytest.mark.parametrize("tpose", [True, False])
def test_added_tpose_frame_detected(tmp_path, tpose):
    text = humanoid_bvh([])
    rows = _walkish_rows(text, 50, tpose=tpose)
    text = text.replace("Frames: 0", "Frames: 50") + "".join(" ".join(f"{v:.4f}" for v in r) + "\n" for r in rows)
    clip = read_bvh(write(tmp_path, "t.bvh", text))
    assert clip.meta["dropped_tpose_frames"] == (1 if tpose else 0)
    assert clip.n_frames == (49 if tpose else 50)
    forced = read_bvh(write(tmp_path, "t.bvh", text), drop_tpose=False)
    assert forced.n_frames == 50


# -------------------------------------------------------- malformed BVH
def _good_text(n=3):
    text = humanoid_bvh([])
    rows = _walkish_rows(text, n)
    return text.replace("Frames: 0", f"Frames: {n}") + "".join(" ".join(f"{v:.4f}" for v in r) + "\n" for r in rows)


def test_truncated_motion_block(tmp_path):
    text = _good_text(5)
    lines = text.splitlines()
    cut = "\n".join(lines[:-2]) + "\n"
    with pytest.raises(OrientInputError, match=r"line %d: expected 5 frames.*truncated" % (len(lines) - 1)):
        read_bvh(write(tmp_path, "t.bvh", cut))


def test_wrong_channel_count_names_the_line(tmp_path):
    text = _good_text(5)
    lines = text.splitlines()
    lines[-3] = lines[-3] + " 1.0"
    nch = n_channels(text)
    with pytest.raises(OrientInputError, match=rf"line {len(lines) - 2}: expected {nch} channel values \(frame 2\)"):
        read_bvh(write(tmp_path, "t.bvh", "\n".join(lines) + "\n"))


def test_bad_number_and_bad_hierarchy(tmp_path):
    text = _good_text(3)
    lines = text.splitlines()
    lines[-1] = lines[-1].replace(lines[-1].split()[4], "abc", 1)
    with pytest.raises(OrientInputError, match=rf"line {len(lines)}: expected numbers"):
        read_bvh(write(tmp_path, "a.bvh", "\n".join(lines) + "\n"))
    bad = text.replace("OFFSET 0 -42 0", "OFFSET 0 -42", 1)
    ln = next(i for i, s in enumerate(text.splitlines(), 1) if "OFFSET 0 -42 0" in s)
    with pytest.raises(OrientInputError, match=rf"line {ln + 1}: expected 3 numbers after OFFSET"):
        read_bvh(write(tmp_path, "b.bvh", bad))
    bad = text.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation", 1)
    with pytest.raises(OrientInputError, match=r"line 5: expected 6 distinct channel names.*Wrotation"):
        read_bvh(write(tmp_path, "c.bvh", bad))
    with pytest.raises(OrientInputError, match="MOTION"):
        read_bvh(write(tmp_path, "d.bvh", text.split("MOTION")[0]))
    with pytest.raises(OrientInputError, match="HIERARCHY"):
        read_bvh(write(tmp_path, "e.bvh", "hello\n"))
    with pytest.raises(OrientInputError, match="humanoid"):
        read_bvh(write(tmp_path, "f.bvh", text.replace("LeftForeArm", "LeftThing")))


# ---------------------------------------------------------- CMU shared data
@pytest.fixture(scope="module")
def cmu_bvh():
    return read_bvh(shared_path("cmu", "16_15.bvh"))


@pytest.fixture(scope="module")
def cmu_amc():
    return load_mocap(shared_path("cmu", "16_15.amc"))


def test_cmu_bvh_units_and_shape(cmu_bvh):
    assert cmu_bvh.n_frames == 471
    # "Frame Time: 0.00833333" is 1/120 s printed with 8 digits
    assert cmu_bvh.rate == 120.0 and cmu_bvh.meta["frame_rate"] == 120.0
    assert crop(cmu_bvh, 2.0).duration == 2.0
    assert cmu_bvh.meta["scale_m_per_unit"] == 0.01  # MotionBuilder: centimetres
    assert cmu_bvh.meta["dropped_tpose_frames"] == 0
    assert 1.6 < cmu_bvh.body.height() < 1.9
    # a 471-frame (3.9 s) walk covers several metres, feet reach the floor
    assert 3.5 < cmu_bvh.horizontal_distance() < 5.0
    pw = cmu_bvh.points_world()
    for side in "lr":
        for k in ("heel", "toe"):
            i = cmu_bvh.body.point_index(f"{k}_{side}")
            assert -0.02 < pw[:, i, 2].min() < 0.04


def test_amc_and_bvh_are_the_same_take(cmu_bvh, cmu_amc):
    """16_15.bvh (MotionBuilder conversion) vs the original ASF/AMC: no
    alignment is needed — same origin, axes and units once both are in
    metres Z-up.  The AMC's left arm is a dropout (all zeros) in its first
    two frames, which the conversion filled differently for its first 8
    frames; per-joint agreement is checked from frame 8 on, the pelvis path
    and the overall RMS on all frames."""
    assert cmu_amc.n_frames == cmu_bvh.n_frames
    d = cmu_amc.pelvis_pos - cmu_bvh.pelvis_pos
    assert np.sqrt(np.mean(np.sum(d**2, -1))) < 0.02
    ia = {n: i for i, n in enumerate(cmu_amc.joint_names)}
    ib = {n: i for i, n in enumerate(cmu_bvh.joint_names)}
    common = [n for n in cmu_amc.joint_names if n in ib]
    assert len(common) >= 30
    e = cmu_amc.joint_pos[:, [ia[n] for n in common]] - cmu_bvh.joint_pos[:, [ib[n] for n in common]]
    err = np.linalg.norm(e, axis=-1)
    assert np.sqrt(np.mean(err**2)) < 0.02
    per_joint = np.sqrt(np.mean(err[8:] ** 2, axis=0))
    assert per_joint.max() < 0.02, dict(zip(common, per_joint.round(4)))
    # and the reduced 15-segment bodies agree too
    pa = cmu_amc.points_world()
    pb = cmu_bvh.points_world()
    assert cmu_amc.body.point_names == cmu_bvh.body.point_names
    # every contact point (heels, knees, elbows, shoulders...) within 1 cm:
    # the canonical rest pose removes the two files' different rest poses
    per_point = np.sqrt(np.mean(np.sum((pa[8:] - pb[8:]) ** 2, -1), axis=0))
    assert per_point.max() < 0.01, dict(zip(cmu_amc.body.point_names, per_point.round(4)))


def test_cmu_reduction_residuals(cmu_bvh, cmu_amc):
    for clip in (cmu_bvh, cmu_amc):
        r = clip.meta["fit_residual_m"]
        for s in ("thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r"):
            assert r[s] < 1e-6  # the leg chain maps 1:1
        for s in ("end:foot_l", "end:foot_r"):
            assert r[s] < 0.015  # the toes bend relative to the foot
        for s in ("hand_l", "hand_r", "head"):
            assert r[s] < 0.03  # lowerback/upperback/neck/clavicles bend
        # no contact candidate at the pelvis origin (lowerback, hip joints)
        assert np.all(np.linalg.norm(clip.body.rest_points(), axis=1) >= 0.02)
        for k in ("heel_l", "ball_l", "toe_l", "knee_r", "palm_r", "elbow_l", "shoulder_r", "mid_back", "end:head"):
            assert k in clip.body.point_names


def test_cgspeed_tpose_dropped_and_cmu_units():
    clip = load_mocap(shared_path("cmu", "16_35.bvh"))
    assert clip.meta["dropped_tpose_frames"] == 1
    assert clip.n_frames == 162
    assert clip.meta["scale_m_per_unit"] == pytest.approx(0.0254 / 0.45)
    assert clip.meta["segment_joints"]["chest"] == "Spine1"
    assert clip.meta["segment_joints"]["thigh_l"] == "LeftUpLeg"
    assert 0.9 < clip.pelvis_pos[:, 2].mean() < 1.1  # hips ~1 m above the floor
    # a run: about 3-4 m covered in 1.35 s
    assert 2.5 < clip.horizontal_distance() < 5.0


# ----------------------------------------------------------------- ASF/AMC
def test_amc_errors(tmp_path):
    asf = shared_path("cmu", "16.asf")
    text = shared_path("cmu", "16_15.amc").read_text()
    lines = text.splitlines()[:80]
    bad = list(lines)
    bad[10] = "lbogus 1 2 3"
    (tmp_path / "16.asf").write_text(asf.read_text())
    p = write(tmp_path, "16_1.amc", "\n".join(bad) + "\n")
    with pytest.raises(OrientInputError, match=r"line 11: expected a bone of 16.asf, found 'lbogus'"):
        load_mocap(p)
    bad = list(lines)
    bad[8] = "lowerneck 1 2"
    with pytest.raises(OrientInputError, match=r"line 9: expected 3 values for lowerneck"):
        load_mocap(write(tmp_path, "16_2.amc", "\n".join(bad) + "\n"))
    # truncated: the last frame stops half-way
    cut = "\n".join(lines[:40]) + "\n"
    with pytest.raises(OrientInputError, match="truncated AMC"):
        load_mocap(write(tmp_path, "16_3.amc", cut))
    with pytest.raises(OrientInputError, match="ASF skeleton"):
        load_mocap(_lonely(tmp_path, lines))


def test_asf_errors(tmp_path):
    text = shared_path("cmu", "16.asf").read_text()
    lines = text.splitlines()
    ln = next(i for i, s in enumerate(lines) if s.strip().startswith("direction"))
    bad = list(lines)
    bad[ln] = "     direction 0.5 x 0.2"
    (tmp_path / "16.asf").write_text("\n".join(bad) + "\n")
    amc = tmp_path / "16_15.amc"
    amc.write_text(shared_path("cmu", "16_15.amc").read_text())
    with pytest.raises(OrientInputError, match=rf"16.asf: line {ln + 1} \(the skeleton of .*16_15.amc\): expected 3 numbers for direction"):
        load_mocap(amc)
    bad = list(lines)
    k = next(i for i, s in enumerate(lines) if s.strip().startswith("lfemur ltibia"))
    bad[k] = "    lfemur ltibiaX"
    (tmp_path / "16.asf").write_text("\n".join(bad) + "\n")
    with pytest.raises(OrientInputError, match=rf"line {k + 1} \(the skeleton of .*\): expected known bones as hierarchy children, found 'ltibiaX'"):
        load_mocap(amc)


def _lonely(tmp_path, lines):
    d = tmp_path / "empty"
    d.mkdir()
    p = d / "7_1.amc"
    p.write_text("\n".join(lines) + "\n")
    return p


# --------------------------------------------------------------- DeepMimic
DM = ("walk", "run", "jump", "roll", "cartwheel", "crawl", "backflip", "long_walk1")


@pytest.fixture(scope="module")
def character():
    return shared_path("deepmimic", "character_humanoid3d.txt")


def _feet_min(clip):
    idx = [i for i, n in enumerate(clip.body.point_names)
           if n.startswith(("heel_", "toe_", "ball_")) or n in ("joint:foot_l", "joint:foot_r")]
    return clip.points_world()[:, idx, 2].min(axis=1)


@pytest.mark.parametrize("name", DM)
def test_deepmimic_clips_load(character, name):
    clip = load_mocap(shared_path("deepmimic", f"humanoid3d_{name}.txt"), character=character)
    assert clip.rate == pytest.approx(120.0)
    assert clip.body.point_names.count("heel_l") == 1
    assert all(v < 1e-9 for v in clip.meta["fit_residual_m"].values())  # the humanoid maps 1:1
    # feet stay near the floor (kinematic retargets penetrate a few cm at most)
    assert _feet_min(clip).min() > -0.10
    if name == "long_walk1":
        # ~30 m walked, round and round within a few metres of the start
        far = np.linalg.norm(clip.pelvis_pos[:, :2] - clip.pelvis_pos[0, :2], axis=1).max()
        assert 28.0 < clip.horizontal_distance() < 33.0 and 1.5 < far < 10.0
        assert clip.duration == pytest.approx(32.78, abs=0.05)


def test_deepmimic_walk_feet_on_floor_and_geometry(character):
    clip = load_mocap(shared_path("deepmimic", "humanoid3d_walk.txt"), character=character)
    fm = _feet_min(clip)
    assert abs(fm[:12].min()) < 0.03  # the lowest foot point is at the floor
    b = clip.body
    # foot box (BodyDefs): sole 5 cm below the ankle, heel 4.35 cm behind, toe 13.35 cm ahead
    heel = b.point_local[b.point_index("heel_l")]
    toe = b.point_local[b.point_index("toe_l")]
    assert np.allclose(heel, [-0.0435, 0.0, -0.05], atol=1e-9)
    assert np.allclose(toe, [0.1335, 0.0, -0.05], atol=1e-9)
    # hand sphere: palm 4 cm beyond the wrist along the forearm
    assert np.allclose(b.point_local[b.point_index("palm_r")], [0, 0, -0.04], atol=1e-9)
    # the wrist is fixed: hand orientation = forearm orientation
    assert np.allclose(np.abs(np.sum(clip.seg_quat[:, SEGMENT_INDEX["hand_l"]] * clip.seg_quat[:, SEGMENT_INDEX["forearm_l"]], -1)), 1.0)


def _synthetic_dm(tmp_path, character, n=31, dt=1 / 30, v=1.5, loop="wrap", yaw_rate=0.0):
    """A DeepMimic clip standing still in the rest pose while the root moves
    at v m/s along +x (and optionally yaws)."""
    rows = []
    for k in range(n):
        t = k * dt
        a = yaw_rate * t
        row = [dt, v * t, 0.9, 0.0, np.cos(a / 2), 0.0, np.sin(a / 2), 0.0]
        row += [1, 0, 0, 0] * 2  # chest, neck
        for _ in range(2):  # right then left: hip, knee, ankle, shoulder, elbow
            row += [1, 0, 0, 0, 0.3, 1, 0, 0, 0, 1, 0, 0, 0, 0.2]
        rows.append(row)
    p = tmp_path / "syn.txt"
    p.write_text(json.dumps({"Loop": loop, "Frames": rows}))
    return p


def test_deepmimic_tiling_continues_root_path(tmp_path, character):
    p = _synthetic_dm(tmp_path, character)
    clip = load_mocap(p, character=character, duration=5.0)
    assert clip.meta["cycles"] == 5
    assert clip.duration == pytest.approx(5.0)
    # a root moving at 1.5 m/s along +x: Y-up x → Z-up x, height 0.9 m
    assert np.allclose(clip.pelvis_pos[:, 0], 1.5 * clip.times, atol=1e-9)
    assert np.allclose(clip.pelvis_pos[:, 1:], [0.0, 0.9], atol=1e-9)
    # knee revolute axis z (Y-up) = −y (Z-up): the shank tilts back
    q_sh = clip.seg_quat[0, SEGMENT_INDEX["shank_l"]]
    assert np.allclose(q_sh, Q.from_axis_angle([0, -1, 0], 0.3), atol=1e-9) or \
        np.allclose(-q_sh, Q.from_axis_angle([0, -1, 0], 0.3), atol=1e-9)


def _stance_skate(clip):
    """Median horizontal speed (m/s) of the lowest body point while it is
    within 2 cm of the floor."""
    pw = clip.points_world()
    z = pw[:, :, 2]
    low = np.argmin(z, axis=1)[:-1]
    i = np.arange(len(low))
    v = np.linalg.norm(pw[i + 1, low, :2] - pw[i, low, :2], axis=-1) * clip.rate
    return float(np.median(v[z[i, low] < z.min() + 0.02]))


def test_deepmimic_tiled_walk_keeps_feet_planted(character):
    """The walk does not close exactly (the last keyframe is up to 28° off
    the first in single joints); the seam correction must not make the
    planted foot slide (the trackers' truth)."""
    path = shared_path("deepmimic", "humanoid3d_walk.txt")
    raw = load_mocap(path, character=character)
    tiled = load_mocap(path, character=character, duration=10.0)
    assert max(tiled.meta["loop_closure_deg"].values()) > 20.0
    assert _stance_skate(tiled) < 1.5 * _stance_skate(raw) + 0.005
    # seams are smooth: no angular-rate spike beyond the clip's own peak
    def peak_rate(c):
        w = Q.to_rotvec(Q.mul(Q.conj(c.seg_quat[:-1]), c.seg_quat[1:])) * c.rate
        return np.linalg.norm(w, axis=-1).max()
    assert peak_rate(tiled) < 1.05 * peak_rate(raw)
    # it walks straight on: ~0.98 m/s along +x
    assert 9.0 < tiled.pelvis_pos[-1, 0] < 10.5 and abs(tiled.pelvis_pos[-1, 1]) < 0.6


def test_deepmimic_tiling_with_yaw(tmp_path, character):
    # 90° of yaw per 1 s cycle while moving along the body's x: a square path
    p = _synthetic_dm(tmp_path, character, n=31, dt=1 / 30, v=0.0, yaw_rate=np.pi / 2)
    clip = load_mocap(p, character=character, duration=4.0, cycle_yaw=90.0)
    yaw = np.unwrap(2 * np.arctan2(clip.seg_quat[:, 0, 3], clip.seg_quat[:, 0, 0]))
    assert np.allclose(yaw - yaw[0], np.pi / 2 * clip.times, atol=1e-6)


def test_deepmimic_sparse_keyframes_interpolated(character):
    raw = load_mocap(shared_path("deepmimic", "humanoid3d_backflip.txt"), character=character, rate=None)
    dense = load_mocap(shared_path("deepmimic", "humanoid3d_backflip.txt"), character=character)
    assert raw.rate == pytest.approx(16.0, rel=1e-3)
    assert dense.rate == pytest.approx(120.0)
    # the dense clip passes through the keyframes (every 7.5 samples → check exact multiples of 1/8 s)
    k = np.arange(0, raw.n_frames, 2)  # keyframes at multiples of 0.125 s = 15 samples
    assert np.allclose(dense.pelvis_pos[k * 15 // 2], raw.pelvis_pos[k], atol=1e-9)
    ang = Q.angle_between(dense.seg_quat[k * 15 // 2], raw.seg_quat[k])
    assert np.degrees(ang).max() < 1e-6
    # and is C²-smooth: no acceleration spikes at the keyframes, unlike a
    # piecewise-linear interpolation of the same keyframes
    acc = np.diff(dense.pelvis_pos, 2, axis=0) * 120.0**2
    lin = np.stack([np.interp(dense.times, raw.times, raw.pelvis_pos[:, i]) for i in range(3)], -1)
    acc_lin = np.diff(lin, 2, axis=0) * 120.0**2
    assert np.abs(acc).max() < 0.25 * np.abs(acc_lin).max()


def test_deepmimic_errors(tmp_path, character):
    p = write(tmp_path, "bad.txt", '{"Loop": "wrap", "Frames": [[1, 2,\n 3]')
    with pytest.raises(OrientInputError, match=r"line 2 column \d+: expected valid JSON"):
        load_mocap(p, character=character, fmt="deepmimic")
    p = write(tmp_path, "short.txt", json.dumps({"Loop": "none", "Frames": [[0.1] * 44, [0.1] * 43]}))
    with pytest.raises(OrientInputError, match=r"frame 1: expected 44 numbers"):
        load_mocap(p, character=character)
    with pytest.raises(OrientInputError, match="character"):
        load_mocap(shared_path("deepmimic", "humanoid3d_walk.txt"))
    with pytest.raises(OrientInputError, match="one-shot"):
        load_mocap(shared_path("deepmimic", "humanoid3d_long_walk1.txt"), character=character, duration=60)


# --------------------------------------------------------------------- MVNX
def test_mvnx_sample():
    clip = load_mocap(shared_path("xsens", "test_mocap.mvnx"))
    assert clip.n_frames == 112
    assert clip.rate == pytest.approx(60.0)
    assert clip.meta["configuration"] == "UpperBody"
    assert "LeftUpperLeg" in clip.meta["segments_without_sensor"]
    assert set(clip.contacts_ref) == {"LeftFoot_Heel", "LeftFoot_Toe", "RightFoot_Heel", "RightFoot_Toe"}
    assert all(v.shape == (112,) and v.dtype == bool for v in clip.contacts_ref.values())
    # segment positions are reproduced by the 15-segment FK: exactly for the
    # 1:1 limbs, within a few mm where the MVN spine (L5..T12, Neck) bends
    r = clip.meta["fit_residual_m"]
    assert max(r[s] for s in ("thigh_l", "shank_l", "foot_l", "end:foot_r")) < 1e-5
    assert max(r[s] for s in ("hand_l", "hand_r", "head")) < 0.01
    # MVN points: heel on the foot, 8.5 cm below the ankle (pos_b of pLeftHeelFoot)
    b = clip.body
    assert np.allclose(b.point_local[b.point_index("heel_l")], [-0.035942, 0.0, -0.08487], atol=1e-6)
    assert clip.joint_pos.shape == (112, 23, 3)
    # quaternion convention (segment → global): the wrist seen from the
    # forearm and the elbow from the upper arm are fixed points
    j = clip.joints_world()
    for parent, child in (("forearm_l", "hand_l"), ("upperarm_r", "forearm_r")):
        a, c = SEGMENT_INDEX[parent], SEGMENT_INDEX[child]
        local = Q.rotate_inv(clip.seg_quat[:, a], j[:, c] - j[:, a])
        src = clip.joint_pos[:, clip.joint_names.index(clip.meta["segment_joints"][child])]
        local_src = Q.rotate_inv(clip.seg_quat[:, a], src - clip.joint_pos[:, clip.joint_names.index(
            clip.meta["segment_joints"][parent])])
        assert np.abs(local_src - local_src.mean(0)).max() < 1e-3
        assert np.allclose(local, local_src.mean(0), atol=1e-9)


MVNX_NO_LEGS = """<?xml version="1.0" encoding="UTF-8"?>
<mvnx version="4" xmlns="http://www.xsens.com/mvn/mvnx">
<subject label="s" frameRate="60" segmentCount="{S}" configuration="Custom">
<segments>{segs}</segments>
<sensors>{sensors}</sensors>
<joints>{joints}</joints>
<frames segmentCount="{S}">{frames}</frames>
</subject></mvnx>
"""


def _mvnx_no_legs(n=4, bad_frame=None):
    segs = ["Pelvis", "T8", "Head", "LeftUpperArm", "LeftForeArm", "LeftHand",
            "RightUpperArm", "RightForeArm", "RightHand"]
    parent = [None, "Pelvis", "T8", "T8", "LeftUpperArm", "LeftForeArm", "T8", "RightUpperArm", "RightForeArm"]
    off = [(0, 0, 0), (0, 0, 0.3), (0, 0, 0.25), (0, 0.18, 0.2), (0, 0.3, 0), (0, 0.25, 0),
           (0, -0.18, 0.2), (0, -0.3, 0), (0, -0.25, 0)]
    pos = {}
    for s, p, o in zip(segs, parent, off):
        pos[s] = (np.zeros(3) if p is None else pos[p]) + o
    pos = {k: v + [0, 0, 1.0] for k, v in pos.items()}
    seg_xml = "".join(f'<segment label="{s}" id="{i + 1}"><points><point label="j"><pos_b>0 0 0</pos_b></point></points></segment>'
                      for i, s in enumerate(segs))
    joints = "".join(f"<joint label='j{i}'><connector1>{p}/j</connector1><connector2>{s}/j</connector2></joint>"
                     for i, (s, p) in enumerate(zip(segs, parent)) if p)
    frames = ""
    for k in range(n):
        o = " ".join("1 0 0 0" for _ in segs)
        p = " ".join(f"{v[0] + 0.01 * k} {v[1]} {v[2]}" for v in pos.values())
        if k == bad_frame:
            p = p.rsplit(" ", 1)[0]
        frames += f'<frame time="{17 * k}" index="{k}" type="normal"><orientation>{o}</orientation><position>{p}</position></frame>'
    return MVNX_NO_LEGS.format(S=len(segs), segs=seg_xml, sensors="".join(f'<sensor label="{s}"/>' for s in segs),
                               joints=joints, frames=frames)


def test_mvnx_without_legs(tmp_path):
    clip = load_mocap(write(tmp_path, "nolegs.mvnx", _mvnx_no_legs()))
    assert set(clip.meta["missing_segments"]) == {"thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r"}
    assert "parent's orientation" in clip.meta["note"]
    # missing segments follow their parent (the pelvis) rigidly
    for s in ("thigh_l", "foot_r"):
        assert np.allclose(clip.seg_quat[:, SEGMENT_INDEX[s]], clip.seg_quat[:, 0])
    assert clip.joints_world()[0, SEGMENT_INDEX["foot_l"], 2] < 0.3  # legs hang below the pelvis
    assert np.allclose(clip.pelvis_pos[:, 0], 0.01 * np.arange(4))


def test_mvnx_errors(tmp_path):
    with pytest.raises(OrientInputError, match=r"b.mvnx: frame 2 \(time 34 ms\): expected 27 position values \(9 segments\), found '26 values'"):
        load_mocap(write(tmp_path, "b.mvnx", _mvnx_no_legs(bad_frame=2)))
    text = _mvnx_no_legs()
    cut = text[: len(text) // 2]
    with pytest.raises(OrientInputError, match=r"line \d+ column \d+: expected well-formed MVNX XML"):
        load_mocap(write(tmp_path, "c.mvnx", cut))


# ------------------------------------------------------------ dispatching
def test_dispatch_and_errors(tmp_path, character):
    assert detect_format(shared_path("cmu", "16_15.bvh")) == "bvh"
    assert detect_format(shared_path("cmu", "16_15.amc")) == "amc"
    assert detect_format(shared_path("deepmimic", "humanoid3d_walk.txt")) == "deepmimic"
    assert detect_format(shared_path("xsens", "test_mocap.mvnx")) == "mvnx"
    with pytest.raises(OrientInputError, match="ASF skeleton"):
        load_mocap(shared_path("cmu", "16.asf"))
    with pytest.raises(OrientInputError, match="no such file"):
        load_mocap(tmp_path / "nope.bvh")
    with pytest.raises(OrientInputError, match="byte 0: expected a BVH"):
        load_mocap(write(tmp_path, "x.dat", "garbage"))
    with pytest.raises(OrientInputError, match="options for bvh"):
        load_mocap(shared_path("cmu", "16_15.bvh"), rate=3)
    with pytest.raises(OrientInputError, match="option scale"):
        load_mocap(shared_path("cmu", "16_15.bvh"), scale="furlong")
    c = load_mocap(shared_path("cmu", "16_15.bvh"), duration=1.0)
    assert c.duration == pytest.approx(1.0, abs=1e-2) and c.joint_pos.shape[0] == c.n_frames
    with pytest.raises(OrientInputError, match="only DeepMimic loops"):
        crop(c, 100.0)
    assert SEGMENTS[0] == "pelvis"


# ------------------------------------------------------- joint-name matching
def _tree(root, pelvis, spine, chest, neck, head, clav, up, fore, hand, fingers, hipj, thigh, shank, foot, toe):
    """(names, parents, expected {segment: name}) of a humanoid rig whose
    joint names follow a pattern with ``{S}`` = side word."""
    names, parents = [], []

    def add(n, p):
        names.append(n)
        parents.append(names.index(p) if p is not None else -1)
        return n

    top = add(root, None) if root else None
    pel = add(pelvis, top)
    prev = pel
    for sp in spine:
        prev = add(sp, prev)
    ch = add(chest, prev)
    nk = add(neck, ch)
    add(head, nk)
    exp = {"pelvis": pelvis, "chest": chest, "head": head}
    for S, s in (("L", "l"), ("R", "r")):
        side = {"L": ("Left", "L", "l"), "R": ("Right", "R", "r")}[S]
        f = lambda t: t.format(S=side[0], s=side[1], c=side[2])  # noqa: E731
        p = add(f(clav), ch) if clav else ch
        u = add(f(up), p)
        fa = add(f(fore), u)
        h = add(f(hand), fa)
        if fingers:
            add(f(fingers), h)
        q = add(f(hipj), pel) if hipj else pel
        t = add(f(thigh), q)
        sh = add(f(shank), t)
        ft = add(f(foot), sh)
        if toe:
            add(f(toe), ft)
        exp.update({f"upperarm_{s}": u, f"forearm_{s}": fa, f"hand_{s}": h, f"thigh_{s}": t,
                    f"shank_{s}": sh, f"foot_{s}": ft})
    return names, parents, exp


RIGS = {
    "mixamo": ("", "mixamorig:Hips", ["mixamorig:Spine", "mixamorig:Spine1"], "mixamorig:Spine2", "mixamorig:Neck",
               "mixamorig:Head", "mixamorig:{S}Shoulder", "mixamorig:{S}Arm", "mixamorig:{S}ForeArm",
               "mixamorig:{S}Hand", "mixamorig:{S}HandIndex1", None, "mixamorig:{S}UpLeg", "mixamorig:{S}Leg",
               "mixamorig:{S}Foot", "mixamorig:{S}ToeBase"),
    "biped": ("Bip01", "Bip01 Pelvis", ["Bip01 Spine", "Bip01 Spine1"], "Bip01 Spine2", "Bip01 Neck", "Bip01 Head",
              "Bip01 {s} Clavicle", "Bip01 {s} UpperArm", "Bip01 {s} Forearm", "Bip01 {s} Hand",
              "Bip01 {s} Finger0", None, "Bip01 {s} Thigh", "Bip01 {s} Calf", "Bip01 {s} Foot", "Bip01 {s} Toe0"),
    "smpl": ("", "Pelvis", ["Spine1", "Spine2"], "Spine3", "Neck", "Head", "{s}_Collar", "{s}_Shoulder",
             "{s}_Elbow", "{s}_Wrist", "{s}_Hand", None, "{s}_Hip", "{s}_Knee", "{s}_Ankle", "{s}_Foot"),
    "cmu_asf": ("", "root", ["lowerback", "upperback"], "thorax", "lowerneck", "head", "{c}clavicle",
                "{c}humerus", "{c}radius", "{c}wrist", "{c}hand", "{c}hipjoint", "{c}femur", "{c}tibia",
                "{c}foot", "{c}toes"),
    "xsens": ("", "Pelvis", ["L5", "L3", "T12"], "T8", "Neck", "Head", "{S}Shoulder", "{S}UpperArm",
              "{S}ForeArm", "{S}Hand", None, None, "{S}UpperLeg", "{S}LowerLeg", "{S}Foot", "{S}Toe"),
    "ground_root": ("Reference", "Hips", ["Spine"], "Chest", "Neck", "Head", "{S}Shoulder", "{S}Arm",
                    "{S}ForeArm", "{S}Hand", None, "{c}HipJoint", "{S}UpLeg", "{S}Leg", "{S}Foot", None),
}


@pytest.mark.parametrize("rig", sorted(RIGS))
def test_segment_matching_across_naming_schemes(rig):
    from core.mocap._common import match_segments

    names, parents, exp = _tree(*RIGS[rig])
    seg, extra = match_segments(names, parents)
    got = {s: names[j] for s, j in zip(SEGMENTS, seg)}
    assert got == exp


# --------------------------------------- independent references for the FK
@pytest.mark.parametrize("seed", range(6))
def test_bvh_rotation_orders_match_scipy_intrinsic_euler(seed):
    """Any BVH channel order is the intrinsic Euler sequence of scipy."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    order = "".join(rng.permutation(list("XYZ")))
    ang = rng.uniform(-180, 180, (4, 3))
    off = rng.uniform(-5, 5, 3)
    chans = " ".join(f"{a}rotation" for a in order)
    text = (f"HIERARCHY\nROOT r\n{{\n OFFSET 0 0 0\n CHANNELS 3 {chans}\n End Site\n {{\n  OFFSET {off[0]} {off[1]} {off[2]}\n }}\n}}\n"
            f"MOTION\nFrames: 4\nFrame Time: 0.01\n" + "".join(" ".join(map(str, a)) + "\n" for a in ang))
    _, q, ends = bvh_world(parse_bvh(text))
    ref = Rotation.from_euler(order, ang, degrees=True).apply(off)
    assert np.allclose(ends[:, 0], ref, atol=1e-9)


def test_asf_axis_and_dof_convention_by_hand(tmp_path):
    """A bone whose local frame C is the global frame turned 90° about z:
    its local x is the global y, so ``rx 90`` turns it about the global y.
    Direction (1, 0, 0), length 2: end (2, 0, 0) → Ry90 (2, 0, 0) = (0, 0, −2)."""
    from core.mocap.asf_amc import amc_world, read_amc_values, read_asf

    asf = write(tmp_path, "t.asf", _ASF_ONE_BONE.format(**_ASF_ONE_BONE_FIELDS))
    skel = read_asf(asf)
    assert skel.length_unit_m == pytest.approx(0.0254)
    amc = write(tmp_path, "t.amc", ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 1 2 3 0 0 0\nb 90\n2\nroot 1 2 3 0 90 0\nb 0\n")
    vals, numbers = read_amc_values(amc, skel)
    assert numbers == [1, 2]
    start, W, ends, leaves = amc_world(skel, vals)
    assert np.allclose(start[:, 1], [[1, 2, 3], [1, 2, 3]])
    assert np.allclose(ends[0, 0], np.add([1, 2, 3], [0, 0, -2]), atol=1e-9)
    # frame 2: the root turned 90° about y carries the bone the same way
    assert np.allclose(ends[1, 0], np.add([1, 2, 3], [0, 0, -2]), atol=1e-9)


def test_crop_covers_a_duration_between_frames(cmu_bvh):
    """``--duration`` is honoured once: the loader's crop keeps the frame
    after a non-frame-aligned duration, so simulate() of the same duration
    fits in the cropped clip (it used to refuse it as too long)."""
    from core.sim import simulate

    d = 2.016  # between the 120 Hz frames 2.00833 and 2.01667 s
    c = crop(cmu_bvh, d)
    assert c.n_frames == 243 and c.times[-1] == pytest.approx(242 / 120) and c.duration >= d
    assert crop(cmu_bvh, 2.0).n_frames == 241  # frame-aligned: exactly 2 s
    take = simulate(c, "ideal", duration=d)
    # 64 Hz frames up to 2.016 s: 0 … 129/64 = 2.015625 s
    assert take.n_frames == 130 and take.times[-1] == pytest.approx(129 / 64)
    # the truth at the last frame lies between the clip's frames around it
    p = take.truth.pelvis_pos[-1]
    lo, hi = cmu_bvh.pelvis_pos[241], cmu_bvh.pelvis_pos[242]
    assert np.all(p >= np.minimum(lo, hi) - 2e-3) and np.all(p <= np.maximum(lo, hi) + 2e-3)


def test_deepmimic_duration_between_frames_is_covered(tmp_path, character):
    from core.sim import simulate

    p = _synthetic_dm(tmp_path, character)  # 1 s loop, root at 1.5 m/s
    d = 2.3456  # not on the 120 Hz grid
    clip = load_mocap(p, character=character, duration=d)
    assert clip.times[-1] == pytest.approx(np.ceil(d * 120) / 120) and clip.duration >= d
    assert np.allclose(np.diff(clip.times), 1 / 120)
    take = simulate(clip, "ideal", duration=d)
    assert take.n_frames == int(np.floor(d * 64)) + 1
    assert np.allclose(take.truth.pelvis_pos[:, 0], 1.5 * take.times, atol=1e-6)
    # a one-shot clip asked for its full length, which is not on the 120 Hz
    # grid (30 keyframe steps of 1/29 s): uniform frames, the last one less
    # than a frame beyond the last keyframe, on the same straight path
    one = _synthetic_dm(tmp_path, character, dt=1 / 29, loop="none")
    c1 = load_mocap(one, character=character, duration=30 / 29)
    assert np.allclose(np.diff(c1.times), 1 / 120) and c1.duration >= 30 / 29
    assert 0 < c1.meta["extrapolated_s"] < 1 / 120
    assert np.allclose(c1.pelvis_pos[:, 0], 1.5 * c1.times, atol=1e-9)
    take = simulate(c1, "ideal", duration=30 / 29)
    assert take.times[-1] <= 30 / 29 and take.n_frames == int(np.floor(30 / 29 * 64)) + 1


_ASF_ONE_BONE = """:version 1.10
:units
  mass 1.0
  length 1.0
  angle deg
:root
   order {root_order}
   axis {root_axis}
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name b
     direction 1 0 0
     length 2
     axis {axis}
    dof {dof}
  end
:hierarchy
  begin
    root b
  end
"""
#: The fields of _ASF_ONE_BONE for a bone whose frame is the global one
#: turned 90° about z, with one dof (rx).
_ASF_ONE_BONE_FIELDS = {"root_order": "TX TY TZ RX RY RZ", "root_axis": "XYZ", "axis": "0 0 90 XYZ", "dof": "rx"}


@pytest.mark.parametrize("field, value, where, expected", [
    ("axis", "0 0 90 XXY", "line 17", "no axis twice in a row"),
    ("root_axis", "ZZX", ":root axis", "no axis twice in a row"),
    ("dof", "rx ry rx ry", "line 18", "each dof at most once"),
    ("root_order", "TX TY TZ RX RZ", ":root order", "do not repeat an axis in a row"),
])
def test_asf_euler_orders_scipy_cannot_take_are_input_errors(tmp_path, field, value, where, expected):
    """Axis orders are composed by core.quat.from_euler (scipy), which
    refuses an axis twice in a row: such files are named, not a traceback."""
    from core.mocap.asf_amc import read_asf

    fields = dict(_ASF_ONE_BONE_FIELDS)
    if field == "root_order":
        fields["root_axis"] = "XYX"  # legal alone; without RY the used axes are X X
    fields[field] = value
    asf = write(tmp_path, "t.asf", _ASF_ONE_BONE.format(**fields))
    with pytest.raises(OrientInputError, match=rf"t.asf: {re.escape(where)}: expected .*{expected}"):
        read_asf(asf)


# ------------------------------------- readers validate before building
@pytest.mark.parametrize("value", ["nan", "inf", "-1e400"])
def test_bvh_non_finite_value_names_line_and_frame(tmp_path, value):
    text = _good_text(4)
    lines = text.splitlines()
    row = lines[-2].split()
    row[5] = value  # frame 2, a rotation channel
    lines[-2] = " ".join(row)
    with pytest.raises(OrientInputError, match=rf"t.bvh: line {len(lines) - 1}: expected finite numbers \(frame 2\)"):
        read_bvh(write(tmp_path, "t.bvh", "\n".join(lines) + "\n"))


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
def test_bvh_overflowing_skeleton_is_an_input_error(tmp_path):
    """Finite numbers whose forward kinematics overflows (a 1e308 offset on a
    1e308 root position) are caught before the clip is built, with the
    frame and the joint."""
    text = _good_text(3)
    lines = text.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().startswith("JOINT Spine"))
    lines[k + 2] = "    OFFSET 0 1e308 0"
    row = lines[-1].split()
    row[1] = "1e308"  # root Yposition, last frame
    lines[-1] = " ".join(row)
    with pytest.raises(OrientInputError, match=r"t.bvh: frame 2: expected finite source joint positions, found 'Spine: nan/inf'"):
        load_mocap(write(tmp_path, "t.bvh", "\n".join(lines) + "\n"), scale=1.0)


@pytest.mark.parametrize("dt", [-0.1, 0.0])
def test_deepmimic_non_positive_dt_names_the_frame(tmp_path, character, dt):
    rows = json.loads(_synthetic_dm(tmp_path, character, loop="none").read_text())["Frames"]
    rows[7][0] = dt
    p = write(tmp_path, "neg.txt", json.dumps({"Loop": "none", "Frames": rows}))
    with pytest.raises(OrientInputError, match=rf"neg.txt: frame 7: expected a positive frame duration dt, found '{dt}'"):
        load_mocap(p, character=character)


def test_deepmimic_non_finite_value(tmp_path, character):
    text = _synthetic_dm(tmp_path, character, loop="none").read_text()
    rows = json.loads(text)["Frames"]
    rows[4][9] = 1e400  # json.dumps writes Infinity
    p = write(tmp_path, "inf.txt", json.dumps({"Loop": "none", "Frames": rows}))
    with pytest.raises(OrientInputError, match=r"inf.txt: frame 4: expected finite numbers"):
        load_mocap(p, character=character)


def test_mvnx_zero_quaternion_and_repeated_time(tmp_path):
    text = _mvnx_no_legs()
    zero = text.replace('index="2" type="normal"><orientation>1 0 0 0 1 0 0 0',
                        'index="2" type="normal"><orientation>1 0 0 0 0 0 0 0', 1)
    assert zero != text
    with pytest.raises(OrientInputError, match=r"z.mvnx: frame 2: expected a non-zero segment orientation quaternion, found 'T8: zero'"):
        load_mocap(write(tmp_path, "z.mvnx", zero))
    nan = text.replace('index="1" type="normal"><orientation>1 0 0 0', 'index="1" type="normal"><orientation>NaN 0 0 0', 1)
    with pytest.raises(OrientInputError, match=r"n.mvnx: frame 1 \(time 17 ms\): expected 36 orientation values \(9 segments\), all finite, found 'NaN'"):
        load_mocap(write(tmp_path, "n.mvnx", nan))
    rep = text.replace('index="3"', 'index="2"', 1)
    with pytest.raises(OrientInputError, match=r"r.mvnx: frame 3: expected a time after the previous frame's"):
        load_mocap(write(tmp_path, "r.mvnx", rep))


def test_check_motion_shapes_times_and_values():
    from core.mocap._common import check_motion

    t = np.arange(4) / 10.0
    pos = np.zeros((4, 2, 3))
    q = np.tile([1.0, 0, 0, 0], (4, 2, 1))
    names = ["a", "b"]
    check_motion("f", t, pos, q, names)
    with pytest.raises(OrientInputError, match=r"f: expected source joint positions of shape \(4 frames, 2 joints, 3\)"):
        check_motion("f", t, pos[:, :1], q, names)
    with pytest.raises(OrientInputError, match=r"f: frame 2: expected a time after the previous frame's 0.1 s, found '0.1 s'"):
        check_motion("f", [0, 0.1, 0.1, 0.3], pos, q, names)
    with pytest.raises(OrientInputError, match=r"f: frame 3: expected a finite frame time"):
        check_motion("f", [0, 0.1, 0.2, np.nan], pos, q, names)
    bad = pos.copy()
    bad[1, 1, 2] = np.inf
    with pytest.raises(OrientInputError, match=r"f: frame 1: expected finite source joint positions, found 'b: nan/inf'"):
        check_motion("f", t, bad, q, names)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_asf_multi_angle_axis_and_dofs_analytic(tmp_path):
    """Acclaim convention by hand: ``axis ax ay az XYZ`` is C = Rz(az) Ry(ay)
    Rx(ax) (fixed axes, X first), the motion ``rx ry rz`` is E = Rz Ry Rx in
    the bone's frame, and the bone's world direction is C E Cᵀ d.
    Non-trivial angles on all three axes, so an order or sign mix-up moves
    the end.  (Only XYZ, the order every CMU skeleton uses: for other orders
    readers differ on whether the three angles are x, y, z or follow the
    letters; ours follows the letters.)"""
    order = "XYZ"
    from core.mocap.asf_amc import amc_world, read_amc_values, read_asf

    ax, ay, az = 30.0, -50.0, 70.0
    a, b, c = 25.0, 40.0, -65.0
    d = np.array([0.6, -0.48, 0.64])  # unit direction, global rest axes
    fields = {"root_order": "TX TY TZ RX RY RZ", "root_axis": "XYZ", "axis": f"{ax} {ay} {az} {order}",
              "dof": "rx ry rz"}
    text = _ASF_ONE_BONE.format(**fields).replace("direction 1 0 0", "direction " + " ".join(map(str, d)))
    skel = read_asf(write(tmp_path, "t.asf", text))
    amc = write(tmp_path, "t.amc", f":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\nb {a} {b} {c}\n")
    vals, _ = read_amc_values(amc, skel)
    start, W, ends, leaves = amc_world(skel, vals)
    R = {"X": _rx, "Y": _ry, "Z": _rz}
    ang = dict(zip("XYZ", np.radians([ax, ay, az])))
    Cm = np.eye(3)
    for letter in order:  # first letter applied first: C = R_last … R_first
        Cm = R[letter](ang[letter]) @ Cm
    E = _rz(np.radians(c)) @ _ry(np.radians(b)) @ _rx(np.radians(a))
    expected = 2.0 * Cm @ E @ Cm.T @ d
    np.testing.assert_allclose(ends[0, 0], expected, atol=1e-9)
    # and the world orientation itself
    np.testing.assert_allclose(Q.to_matrix(W[0, 1]), Cm @ E @ Cm.T, atol=1e-9)
    # a plain reversed reading of the axis order would land elsewhere
    Crev = np.eye(3)
    for letter in order[::-1]:
        Crev = R[letter](ang[letter]) @ Crev
    assert np.linalg.norm(2.0 * Crev @ E @ Crev.T @ d - expected) > 0.1


def test_deepmimic_sphere_points_lie_on_the_trunk_spheres(character):
    """``sphere_points=True``: points on the back half of the root, chest and
    neck spheres (BodyDefs: diameters 0.18 / 0.22 / 0.205 m), each at the
    sphere's radius from its centre in the rest pose and over the whole
    clip; without the option there are none."""
    path = shared_path("deepmimic", "humanoid3d_roll.txt")
    plain = load_mocap(path, character=character)
    clip = load_mocap(path, character=character, sphere_points=True)
    assert not any("_sphere" in n for n in plain.body.point_names)
    b = clip.body
    # the other points are unchanged
    for i, n in enumerate(plain.body.point_names):
        assert np.allclose(b.point_local[b.point_index(n)], plain.body.point_local[i], atol=1e-12)
    rest_j, rest_p = b.rest_joints(), b.rest_points()
    world_j, world_p = clip.joints_world(), clip.points_world()
    for seg, (r, up) in {"pelvis": (0.09, 0.07), "chest": (0.11, 0.12), "head": (0.1025, 0.175)}.items():
        s = SEGMENT_INDEX[seg]
        idx = [i for i, n in enumerate(b.point_names) if n.startswith(f"{seg}_sphere")]
        assert len(idx) == 53  # pole + rings at 20, 40, 60, 80° of 6, 12, 17, 18 points
        assert all(b.point_segment[i] == s for i in idx)
        centre_local = np.array([0.0, 0.0, up])  # Y-up attach (0, up, 0) → Z-up
        centre = rest_j[s] + Q.rotate(b.rest_quat[s], centre_local)
        d = np.linalg.norm(rest_p[idx] - centre, axis=1)
        assert np.allclose(d, r, atol=1e-9), (seg, d.min(), d.max())
        # the back half: no point ahead of the centre (+x is forward in DeepMimic)
        assert np.all(b.point_local[idx, 0] <= 1e-12)
        assert b.point_local[idx[0]] == pytest.approx([-r, 0.0, up], abs=1e-12)
        c_t = world_j[:, s] + Q.rotate(clip.seg_quat[:, s], centre_local)
        d_t = np.linalg.norm(world_p[:, idx] - c_t[:, None], axis=-1)
        assert np.allclose(d_t, r, atol=1e-9)
        # spread: every point has a neighbour within ~20° and none closer than 10°
        u = (b.point_local[idx] - centre_local) / r
        ang = np.degrees(np.arccos(np.clip(u @ u.T, -1, 1))) + np.eye(len(idx)) * 1e3
        assert 10.0 < ang.min() and ang.min(axis=1).max() < 21.0

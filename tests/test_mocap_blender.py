"""Our BVH reader against Blender's own importer (``bpy.ops.import_anim.bvh``
from the bpy wheel), run once in a subprocess (bpy is heavy and owns
process-global state).  Blender's armature is Z-up with its default axes
(forward −Z, up Y → the same (x, y, z) → (x, −z, y) as ours); we compare
the world-space heads of its pose bones with our ``Clip.joint_pos`` at
several frames, Blender imported with ``global_scale`` = our scale."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import shared_path
from core.mocap.bvh import read_bvh
from test_mocap import column, humanoid_bvh, n_channels

pytestmark = pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="bpy (Blender as a module) not installed")

SCRIPT = r"""
import json, sys
import bpy
jobs = json.loads(sys.stdin.read())
out = []
for job in jobs:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=job["path"], global_scale=job["scale"], rotate_mode="NATIVE",
                            update_scene_fps=False, update_scene_duration=True, use_fps_scale=False)
    ob = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"][0]
    res = {}
    for f in job["frames"]:
        bpy.context.scene.frame_set(f + 1)  # Blender frame 1 = file frame 0
        res[str(f)] = {pb.name: list(ob.matrix_world @ pb.head) for pb in ob.pose.bones}
    out.append(res)
print("JSON" + json.dumps(out))
"""


def _mixed_orders_bvh(path):
    """A humanoid with ZXY, XYZ and YXZ joints, position channels on an arm,
    and a moving root — 3 frames of arbitrary angles."""
    text = humanoid_bvh([], arm_channels="CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation",
                        knee_channels="CHANNELS 3 Xrotation Yrotation Zrotation")
    nch = n_channels(text)
    rng = np.random.default_rng(3)
    rows = rng.uniform(-120, 120, (3, nch))
    for j in ("Hips",):
        rows[:, column(text, j, "Xposition")] = [0, 10, -30]
        rows[:, column(text, j, "Yposition")] = [95, 90, 99]
        rows[:, column(text, j, "Zposition")] = [0, 5, 12]
    rows[:, column(text, "LeftArm", "Xposition")] = [15, 20, 10]
    rows[:, column(text, "LeftArm", "Yposition")] = [0, 3, -2]
    rows[:, column(text, "LeftArm", "Zposition")] = [0, -4, 1]
    text = text.replace("Frames: 0", "Frames: 3") + "".join(" ".join(f"{v:.5f}" for v in r) + "\n" for r in rows)
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def blender(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bl")
    jobs = {
        "cmu_walk": dict(path=str(shared_path("cmu", "16_15.bvh")), scale=0.01, frames=[0, 1, 100, 250, 470]),
        "cgspeed_run": dict(path=str(shared_path("cmu", "16_35.bvh")), scale=0.0254 / 0.45, frames=[0, 1, 2, 80, 162]),
        "mixed": dict(path=str(_mixed_orders_bvh(tmp / "mixed.bvh")), scale=0.01, frames=[0, 1, 2]),
    }
    r = subprocess.run([sys.executable, "-c", SCRIPT], input=json.dumps(list(jobs.values())),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads(r.stdout.split("JSON", 1)[1])
    return {k: (job, res) for (k, job), res in zip(jobs.items(), data)}


def _max_error(clip, res, frame_offset=0):
    idx = {n: i for i, n in enumerate(clip.joint_names)}
    worst = 0.0
    n = 0
    for f, bones in res.items():
        for name, head in bones.items():
            e = np.linalg.norm(np.asarray(head) - clip.joint_pos[int(f) - frame_offset, idx[name]])
            worst = max(worst, e)
            n += 1
    return worst, n


def test_cmu_walk_matches_blender(blender):
    job, res = blender["cmu_walk"]
    clip = read_bvh(job["path"])  # detected: centimetres → 0.01, as given to Blender
    assert clip.meta["scale_m_per_unit"] == job["scale"]
    worst, n = _max_error(clip, res)
    assert n == 5 * 29  # the 29 joints of the MotionBuilder conversion
    assert worst < 1e-3, worst


def test_cgspeed_run_matches_blender_with_and_without_tpose(blender):
    job, res = blender["cgspeed_run"]
    clip = read_bvh(job["path"], drop_tpose=False)
    worst, n = _max_error(clip, res)
    assert n == 5 * 31 and worst < 1e-3, worst
    # with the T-pose frame dropped, our frame k is the file's frame k + 1
    dropped = read_bvh(job["path"])
    assert dropped.meta["dropped_tpose_frames"] == 1
    later = {f: v for f, v in res.items() if int(f) >= 1}
    worst, _ = _max_error(dropped, later, frame_offset=1)
    assert worst < 1e-3, worst


def test_mixed_channel_orders_and_child_positions_match_blender(blender):
    job, res = blender["mixed"]
    clip = read_bvh(job["path"], scale=job["scale"], drop_tpose=False)
    worst, n = _max_error(clip, res)
    assert n == 3 * 21 and worst < 1e-3, worst

"""The extension and the batch commands under a real Blender binary.

Everything else runs Blender as the PyPI ``bpy`` module; here it is
Debian 13's own ``blender`` package (4.3, on the system Python 3.13), in
the chroot that ``tools/blender_chroot.sh`` builds (``make
test-blender-binary`` builds it and runs this file).  Inside the chroot:

1. the built zip is installed the way Blender does it, ``blender -b
   --command extension install-file -r user_default --enable``, into a
   throwaway ``BLENDER_USER_RESOURCES``;
2. ``blender -b -c orient convert`` (the command the extension registers)
   converts a sample take to .blend and .fbx, and again with ``--jobs 2``
   (worker processes of Blender's own binary) next to a corrupt take;
3. ``blender -b -P scripts/orient_convert.py --`` (the repository's
   script, no extension) does the same with another take and the corrupt
   one.

Exit status, per-file progress lines and the summary are checked, and the
outputs are checked against what is not the code under test: the .blend
is opened with the host's bpy module and Blender's own evaluation (pose
after ``frame_set``) is compared with the take's segment orientations and
the core's tracked pelvis path (computed on the host), and with the .blend
that the host's ``orient convert`` (bpy module) makes of the same take; the
.fbx is read back with Blender's FBX importer and compared with the host's.

Skips (with the reason) when the chroot is not built or this is not root;
with ``ORIENT_REQUIRE_BLENDER_BINARY=1`` (CI) those are failures instead.
Every mount lives in a private mount namespace and ends with the command.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from core.trackers import DEFAULT_TRACKER

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "blender_chroot.sh"
CHROOT = Path(os.environ.get("ORIENT_BLENDER_CHROOT", ROOT / ".blender-trixie"))
REQUIRED = os.environ.get("ORIENT_REQUIRE_BLENDER_BINARY") == "1"
GUEST = "/mnt/orient-test"          # the test's work folder inside the chroot
GUEST_REPO = "/mnt/orient-repo"     # the repository, read-only

pytestmark = pytest.mark.blender_binary

#: agreement between the real binary's output and the truth / the bpy module's
MM, DEG = 1e-3, 0.5


def _unavailable(reason):
    if REQUIRED:
        pytest.fail(reason + "; ORIENT_REQUIRE_BLENDER_BINARY=1, so this is a failure")
    pytest.skip(reason)


def run_chroot(args, binds=(), ro_binds=(), timeout=600):
    """Run ``args`` inside the chroot (tools/blender_chroot.sh run): a
    CompletedProcess.  On timeout the whole process group is killed (the
    mounts go with the namespace)."""
    cmd = [str(TOOL), "run"]
    for h, g in binds:
        cmd += ["-b", f"{h}:{g}"]
    for h, g in ro_binds:
        cmd += ["-r", f"{h}:{g}"]
    cmd += ["--", *args]
    env = dict(os.environ, ORIENT_BLENDER_CHROOT=str(CHROOT))
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
        raise AssertionError(f"timed out after {timeout} s: {' '.join(args)}\n{out[-2000:]}\n{err[-2000:]}")
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)


@pytest.fixture(scope="module")
def chroot():
    if sys.platform != "linux":
        _unavailable("the Blender chroot is Linux only")
    if not (CHROOT / ".orient-ready").is_file():
        _unavailable(f"no Debian Blender chroot at {CHROOT} (build it: sudo tools/blender_chroot.sh, "
                     f"or make test-blender-binary)")
    if os.geteuid() != 0:
        _unavailable("entering the Blender chroot needs root (chroot, mount)")
    if shutil.which("unshare") is None:
        _unavailable("needs unshare (util-linux)")
    return CHROOT


@pytest.fixture(scope="module")
def ext_zip():
    """dist/orient_mocap-*-linux_x64.zip, built by tools/build_extension.py
    (offline when every wheel it needs is cached)."""
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--offline"], cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    if r.returncode != 0 and "no cached" in (r.stdout + r.stderr):
        r = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py")], cwd=ROOT,
                           capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"extension build failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    zips = sorted((ROOT / "dist").glob("orient_mocap-*-linux_x64.zip"))
    assert len(zips) == 1, zips
    return zips[0]


@pytest.fixture(scope="module")
def work(chroot, ext_zip, tmp_path_factory):
    """The test folder (bound at GUEST): the zip, the inputs, and the
    extension installed by Blender itself into GUEST/user."""
    d = tmp_path_factory.mktemp("blender_binary")
    os.chmod(d, 0o755)
    shutil.copy2(ext_zip, d / ext_zip.name)
    (d / "in").mkdir()
    for name in ("walk", "run", "handstand"):
        shutil.copy2(ROOT / "sample_data" / f"{name}.otake", d / "in" / f"{name}.otake")
    # a take cut short inside its header chunk: unreadable
    (d / "in" / "broken.otake").write_bytes((ROOT / "sample_data" / "roll.otake").read_bytes()[:3000])
    r = blender(d, ["-b", "--command", "extension", "install-file", "-r", "user_default", "--enable",
                    f"{GUEST}/{ext_zip.name}"])
    text = r.stdout + r.stderr
    assert r.returncode == 0 and "incompatible" not in text, f"install-file failed ({r.returncode}):\n{text}"
    site = list((d / "user" / "extensions" / ".local" / "lib").glob("python3.*/site-packages/scipy"))
    assert site, f"Blender extracted no scipy wheel:\n{text}"
    return d


def blender(d, args, user="user", repo=False, timeout=600):
    """``blender ARGS`` in the chroot with ``d`` at GUEST and Blender's
    user resources in ``d/<user>`` (throwaway HOME as well)."""
    env = ["env", f"BLENDER_USER_RESOURCES={GUEST}/{user}", f"HOME={GUEST}/home", "PYTHONDONTWRITEBYTECODE=1"]
    ro = [(ROOT, GUEST_REPO)] if repo else []
    return run_chroot(env + ["blender", *args], binds=[(d, GUEST)], ro_binds=ro, timeout=timeout)


def host_convert(take, out, formats="blend,fbx"):
    """The host's ``orient convert`` (the bpy module) of ``take``."""
    cmd = [sys.executable, "-m", "orient_cli", "convert"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run(cmd + [str(take), "-o", str(out), "--format", formats], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"host orient convert failed:\n{r.stdout}\n{r.stderr}"


def wheels_in_place(d):
    """The extension's wheels Blender extracted at install are still there.
    (A fresh scene from ``read_factory_settings`` resets the preferences,
    which disables the extension, and Blender then deletes its wheels: the
    next start re-extracts them, and with ``--jobs 2`` one worker deleted
    scipy while the other was importing it — "No module named
    'scipy.sparse._matrix'".  convert uses ``read_homefile`` since 10abd91.)"""
    site = list((d / "user" / "extensions" / ".local" / "lib").glob("python3.*/site-packages"))
    return bool(site) and (site[0] / "scipy" / "__init__.py").is_file()


def check_progress(r, ok, failed=()):
    """Exit status, one progress line per file, the summary and one error
    line per failed file (and no traceback)."""
    text = r.stdout + r.stderr
    assert "Traceback" not in text, text
    n = len(ok) + len(failed)
    for name in ok:
        assert re.search(rf"^\[\d+/{n}\] \S*/{re.escape(name)}: ok \(\d+ frames, [\d.]+ s\)$", r.stdout, re.M), \
            f"no progress line for {name}:\n{r.stdout}"
        assert re.search(rf"^{re.escape(name)}\s+\d+\s+[\d.]+ s\s+{re.escape(DEFAULT_TRACKER)}\s+\S", r.stdout, re.M), \
            r.stdout
    for name in failed:
        assert re.search(rf"^\[\d+/{n}\] \S*/{re.escape(name)}: FAILED \(.+\)$", r.stdout, re.M), r.stdout
    summary = f"{len(ok)} of {n} converted" + (f", {len(failed)} failed" if failed else "")
    assert re.search(rf"^{summary}$", r.stdout, re.M), f"no summary {summary!r}:\n{r.stdout}"
    errors = [ln for ln in r.stderr.splitlines() if ": error: " in ln]
    assert len(errors) == len(failed), f"expected {len(failed)} error line(s):\n{r.stderr}"
    for name, line in zip(failed, errors):
        assert name in line and "HEAD" in line, line          # says which file and what is wrong with it
    assert r.returncode == (1 if failed else 0), f"exit {r.returncode}:\n{text}"


# ------------------------------------------------- verification (host bpy)
VERIFY = r"""
import json, sys
import numpy as np
import bpy
sys.path.insert(0, ROOT)
from core import quat as Q
from core.body import SEGMENT_INDEX
from core.takefile import read_take
from core.trackers import DEFAULT_TRACKER, track_take

def blend_motion(path):
    bpy.ops.wm.open_mainfile(filepath=path)
    sc = bpy.context.scene
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    obj = arms[0]
    bones = [b for b in SEGMENT_INDEX if b in obj.pose.bones]
    frames = list(range(sc.frame_start, sc.frame_end + 1))
    heads, rots = [], []
    for f in frames:
        sc.frame_set(f)
        heads.append(list(obj.matrix_world @ obj.pose.bones["pelvis"].head))
        r = []
        for b in bones:
            m = np.array(obj.matrix_world @ obj.pose.bones[b].matrix)[:3, :3]
            rest = np.array(obj.data.bones[b].matrix_local)[:3, :3]
            r.append(Q.from_matrix(m @ rest.T))
        rots.append(r)
    ad = obj.animation_data
    return dict(n_arm=len(arms), frames=frames, fps=sc.render.fps / sc.render.fps_base, bones=bones,
                action=bool(ad and ad.action), heads=np.array(heads), rots=np.array(rots),
                tracker=obj.get("orient_tracker"))

def fbx_motion(path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.fbx(filepath=path)
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    obj = arms[0]
    act = obj.animation_data.action if obj.animation_data else None
    f0, f1 = (int(round(x)) for x in act.frame_range) if act else (0, -1)
    sc = bpy.context.scene
    names = sorted(b.name for b in obj.pose.bones)
    heads, mats = [], []
    for f in range(f0, f1 + 1):
        sc.frame_set(f)
        heads.append([list(obj.matrix_world @ obj.pose.bones[n].head) for n in names])
        mats.append([np.array(obj.matrix_world @ obj.pose.bones[n].matrix)[:3, :3] for n in names])
    return dict(n_arm=len(arms), n_frames=f1 - f0 + 1, names=names, heads=np.array(heads),
                quats=Q.from_matrix(np.array(mats)))

out = {}
for case in CASES:
    take = read_take(case["take"])
    tracked = track_take(take, tracker=DEFAULT_TRACKER).pos
    seg = take.segment_quat()
    got = blend_motion(case["blend"])
    idx = [SEGMENT_INDEX[b] for b in got["bones"]]
    n = len(got["frames"])
    res = dict(n_arm=got["n_arm"], action=got["action"], n_frames=n, take_frames=int(take.n_frames),
               fps=got["fps"], rate=float(take.rate), n_bones=len(got["bones"]), tracker=got["tracker"])
    if n == take.n_frames:
        res["pelvis_vs_tracker_mm"] = 1e3 * float(np.linalg.norm(got["heads"] - tracked, axis=1).max())
        res["rot_vs_take_deg"] = float(np.degrees(Q.angle_between(got["rots"], seg[:, idx])).max())
    if case.get("host_blend"):
        ref = blend_motion(case["host_blend"])
        res["same_frames_as_host"] = ref["frames"] == got["frames"] and ref["bones"] == got["bones"]
        if res["same_frames_as_host"]:
            res["pelvis_vs_host_mm"] = 1e3 * float(np.linalg.norm(got["heads"] - ref["heads"], axis=1).max())
            res["rot_vs_host_deg"] = float(np.degrees(Q.angle_between(got["rots"], ref["rots"])).max())
    if case.get("fbx"):
        a, b = fbx_motion(case["fbx"]), fbx_motion(case["host_fbx"])
        res["fbx"] = dict(n_arm=a["n_arm"], n_frames=a["n_frames"], host_n_frames=b["n_frames"],
                          n_bones=len(a["names"]), same_bones=a["names"] == b["names"])
        if a["names"] == b["names"] and a["n_frames"] == b["n_frames"]:
            res["fbx"]["head_vs_host_mm"] = 1e3 * float(np.linalg.norm(a["heads"] - b["heads"], axis=2).max())
            res["fbx"]["rot_vs_host_deg"] = float(np.degrees(Q.angle_between(a["quats"], b["quats"])).max())
            p = a["names"].index("pelvis") if "pelvis" in a["names"] else None
            if p is not None and a["n_frames"] == take.n_frames:
                # the FBX's pelvis path against the tracked one, up to the exporter's axis and unit conversion
                # read back by the importer: the travelled distance must agree
                d_fbx = float(np.linalg.norm(np.diff(a["heads"][:, p], axis=0), axis=1).sum())
                d_trk = float(np.linalg.norm(np.diff(tracked, axis=0), axis=1).sum())
                res["fbx"]["path_length_ratio"] = d_fbx / d_trk
    out[case["name"]] = res
json.dump(out, open(OUT, "w"))
"""


def verify(cases, tmp_path):
    pytest.importorskip("bpy", reason="verifying the outputs needs the bpy module on the host (pip install bpy)")
    out = tmp_path / "verify.json"
    code = f"ROOT = {str(ROOT)!r}\nCASES = {cases!r}\nOUT = {str(out)!r}\n" + VERIFY
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0 and out.exists(), f"verification failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return json.loads(out.read_text())


def check_blend(res, host=True):
    assert res["n_arm"] == 1 and res["action"] and res["tracker"] == DEFAULT_TRACKER, res
    assert res["n_frames"] == res["take_frames"] and res["fps"] == pytest.approx(res["rate"]), res
    assert res["n_bones"] == 15, res
    assert res["pelvis_vs_tracker_mm"] < 1.0, res          # the core's tracked path, computed here
    assert res["rot_vs_take_deg"] < DEG, res                # the take's segment orientations
    if host:
        assert res["same_frames_as_host"], res
        assert res["pelvis_vs_host_mm"] < 1.0 and res["rot_vs_host_deg"] < DEG, res


# ------------------------------------------------------------------ tests
def test_cli_command_converts_a_take_like_the_bpy_module(work, tmp_path):
    """``blender -b -c orient convert`` with the installed extension: the
    .blend and .fbx agree with the truth and with the bpy module's."""
    r = blender(work, ["-b", "-c", "orient", "convert", f"{GUEST}/in/walk.otake", "-o", f"{GUEST}/out_c",
                       "--format", "blend,fbx"])
    check_progress(r, ok=["walk.otake"])
    assert (work / "out_c" / "walk.blend").is_file() and (work / "out_c" / "walk.fbx").is_file()
    assert wheels_in_place(work), "the conversion removed the extension's wheels (scipy) from disk"
    host_convert(work / "in" / "walk.otake", tmp_path / "host")
    res = verify([dict(name="walk", take=str(work / "in" / "walk.otake"), blend=str(work / "out_c" / "walk.blend"),
                       host_blend=str(tmp_path / "host" / "walk.blend"), fbx=str(work / "out_c" / "walk.fbx"),
                       host_fbx=str(tmp_path / "host" / "walk.fbx"))], tmp_path)["walk"]
    print("walk (blender -c orient):", json.dumps(res))
    check_blend(res)
    fbx = res["fbx"]
    assert fbx["n_arm"] == 1 and fbx["n_bones"] == 15 and fbx["same_bones"], fbx
    assert fbx["n_frames"] == fbx["host_n_frames"] == res["take_frames"], fbx
    assert fbx["head_vs_host_mm"] < 1.0 and fbx["rot_vs_host_deg"] < DEG, fbx
    assert fbx["path_length_ratio"] == pytest.approx(1.0, abs=0.01), fbx


def test_cli_command_jobs_with_a_corrupt_take(work, tmp_path):
    """``--jobs 2`` (workers are Blender's own binary): the corrupt take
    fails with one error line, the others convert, exit status 1."""
    r = blender(work, ["-b", "-c", "orient", "convert", f"{GUEST}/in/run.otake", f"{GUEST}/in/broken.otake",
                       f"{GUEST}/in/walk.otake", "-o", f"{GUEST}/out_j", "--format", "blend", "--jobs", "2"])
    check_progress(r, ok=["run.otake", "walk.otake"], failed=["broken.otake"])
    assert sorted(p.name for p in (work / "out_j").iterdir()) == ["run.blend", "walk.blend"]
    assert wheels_in_place(work), "the conversion removed the extension's wheels (scipy) from disk"
    res = verify([dict(name="run", take=str(work / "in" / "run.otake"), blend=str(work / "out_j" / "run.blend"))],
                 tmp_path)["run"]
    print("run (blender -c orient --jobs 2):", json.dumps(res))
    check_blend(res, host=False)


def test_plain_script_with_a_corrupt_take(work, tmp_path):
    """``blender -b -P scripts/orient_convert.py --`` from the repository
    (no extension installed: Debian's python3-scipy): one good take, one
    corrupt; exit status 1, the good one's outputs agree with the truth."""
    r = blender(work, ["-b", "-P", f"{GUEST_REPO}/scripts/orient_convert.py", "--", f"{GUEST}/in/handstand.otake",
                       f"{GUEST}/in/broken.otake", "-o", f"{GUEST}/out_p", "--format", "blend,fbx"],
                user="user_plain", repo=True)
    check_progress(r, ok=["handstand.otake"], failed=["broken.otake"])
    assert sorted(p.name for p in (work / "out_p").iterdir()) == ["handstand.blend", "handstand.fbx"]
    res = verify([dict(name="handstand", take=str(work / "in" / "handstand.otake"),
                       blend=str(work / "out_p" / "handstand.blend"))], tmp_path)["handstand"]
    print("handstand (blender -P):", json.dumps(res))
    check_blend(res, host=False)

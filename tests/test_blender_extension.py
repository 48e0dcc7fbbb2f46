"""The built extension, installed the way Blender installs it, on the real
bpy wheel: enable, panel and operators registered, import a take, compare
the pelvis head with the tracker, save, reopen, compare again; user errors
become reports, not tracebacks; the live path through the simulated
network over a real pty with the timer driven by the test.

Everything Blender runs in a subprocess with a throwaway
``BLENDER_USER_RESOURCES`` (so the user's own Blender config is never
touched and the add-on is imported only from the installed zip).
"""

import glob
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("bpy", reason="needs the bpy wheel (pip install bpy==5.0.1)")

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.blender

# ---------------------------------------------------------------- the zip


@pytest.fixture(scope="module")
def ext_zip():
    """Build dist/orient_mocap-*-linux_x64.zip with tools/build_extension.py
    (offline when the wheels are cached)."""
    if sys.platform != "linux":
        pytest.skip("the test installs the linux-x64 build")
    cached = len(glob.glob(str(ROOT / "wheels" / "*.whl"))) >= 9   # pyserial + scipy × 4 platforms × cp311/cp313
    cmd = [sys.executable, str(ROOT / "tools" / "build_extension.py")] + (["--offline"] if cached else [])
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        if not cached and ("pip" in r.stderr or "download" in r.stderr):
            why = f"cannot fetch the wheels the extension bundles (offline?): {r.stderr.strip()[-300:]}"
            if os.environ.get("CI") == "true":  # CI must build and test the extension, never skip it
                raise AssertionError(why)
            pytest.skip(why + " — run tools/build_extension.py once online, or this test is not run")
        raise AssertionError(f"build failed:\n{r.stdout}\n{r.stderr}")
    zips = glob.glob(str(ROOT / "dist" / "orient_mocap-*-linux_x64.zip"))
    assert len(zips) == 1, zips
    return zips[0]


def run_blender(script, tmp_path, *args, timeout=240):
    """Run ``script`` in a fresh Python with bpy, the extension installed
    from the zip into ``tmp_path/user``; returns the JSON it writes."""
    env = dict(os.environ)
    env["BLENDER_USER_RESOURCES"] = str(tmp_path / "user")
    env.pop("PYTHONPATH", None)
    out = tmp_path / "result.json"
    code = PRELUDE + textwrap.dedent(script) + "\nwith open(sys.argv[2], 'w') as f:\n    json.dump(OUT, f)\n"
    path = tmp_path / "script.py"
    path.write_text(code)
    r = subprocess.run([sys.executable, str(path), *map(str, args[:1]), str(out), *map(str, args[1:])],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise AssertionError(f"blender script failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-6000:]}")
    return json.loads(out.read_text())


PRELUDE = textwrap.dedent('''
    import importlib, json, os, sys
    import numpy as np
    import bpy
    OUT = {}
    ZIP = sys.argv[1]
    WORK = os.path.dirname(sys.argv[2])
    bpy.ops.extensions.package_install_files(filepath=ZIP, repo="user_default", enable_on_install=True)
    PKG = "bl_ext.user_default.orient_mocap"
    ext = importlib.import_module(PKG)
    C = lambda name: importlib.import_module(PKG + ".core." + name)
    A = lambda name: importlib.import_module(PKG + ".orient_addon." + name)

    def walk_take(seconds=6.0, noise="orient3", seed=1, still=0.0):
        """A simulated walk: legs and arms swinging, pelvis moving 1 m/s,
        after ``still`` seconds standing in the T-pose."""
        Q, body_mod, clip_mod = C("quat"), C("body"), C("clip")
        body = body_mod.BodyModel.builtin()
        rate = 128.0
        t = np.arange(int(seconds * rate) + 1) / rate
        S = body_mod.SEGMENT_INDEX
        n = len(t)
        q = np.tile(Q.IDENTITY, (n, 15, 1))
        w = 2 * np.pi * 0.9
        ramp = np.clip((t - still) / 1.0, 0, 1)
        for side, ph in (("l", 0.0), ("r", np.pi)):
            hip = 0.45 * ramp * np.sin(w * t + ph)
            knee = 0.5 * ramp * np.clip(np.sin(w * t + ph + 1.2), 0, None)
            q[:, S["thigh_" + side]] = Q.from_axis_angle([1, 0, 0], hip)
            q[:, S["shank_" + side]] = Q.from_axis_angle([1, 0, 0], hip - knee)
            q[:, S["foot_" + side]] = q[:, S["shank_" + side]]
            arm = Q.mul(Q.from_axis_angle([1, 0, 0], -0.3 * ramp * np.sin(w * t + ph)),
                        Q.from_axis_angle([0, 1, 0], (1.2 if side == "l" else -1.2) * ramp))
            for s in ("upperarm_", "forearm_", "hand_"):
                q[:, S[s + side]] = arm
        pel = np.stack([np.zeros(n), -np.cumsum(ramp) / rate, 0.98 + 0.02 * np.sin(2 * w * t) * ramp], axis=1)
        clip = clip_mod.Clip(t, pel, q, body, name="walk")
        return C("sim").simulate(clip, noise=noise, seed=seed, rate=64.0)

    class CheckingLayout:
        """Stands in for UILayout in a headless draw(): every prop, search,
        operator and list it is asked to show must exist."""

        def __init__(self, log):
            self.log = log

        def _sub(self, *a, **k):
            return CheckingLayout(self.log)

        row = column = box = split = grid_flow = column_flow = _sub
        use_property_split = False

        def prop(self, data, name, **k):
            assert name in data.bl_rna.properties, (type(data).__name__, name)
            self.log.append("prop:" + name)

        def prop_search(self, data, name, sdata, sname, **k):
            assert name in data.bl_rna.properties, name
            assert sname in sdata.bl_rna.properties, sname
            self.log.append("search:" + name)

        def operator(self, idname, **k):
            mod, op = idname.split(".")
            assert hasattr(getattr(bpy.ops, mod), op), idname
            assert getattr(getattr(bpy.ops, mod), op).poll is not None
            self.log.append("op:" + idname)

        def template_list(self, cls, _id, data, name, adata, aname, **k):
            assert hasattr(bpy.types, cls), cls
            assert name in data.bl_rna.properties and aname in adata.bl_rna.properties
            self.log.append("list:" + name)

        def label(self, **k):
            self.log.append("label")

        def separator(self, **k):
            pass

    def draw_panels(names):
        log = []
        for n in names:
            cls = getattr(bpy.types, n)
            fake = type("P", (), {})()
            fake.layout = CheckingLayout(log)
            if cls.poll(bpy.context):
                cls.draw(fake, bpy.context)
        return log

    def pelvis_heads(obj, frames):
        out = []
        sc = bpy.context.scene
        for f in frames:
            sc.frame_set(int(f))
            dg = bpy.context.evaluated_depsgraph_get()
            ev = obj.evaluated_get(dg)
            root = [b for b in ev.pose.bones if b.parent is None][0]
            out.append(list(ev.matrix_world @ root.head))
        return out
''')

# ------------------------------------------------------------------ tests


def sample_take():
    """A take from sample_data/ when the repository has one (else None:
    the test simulates a walk)."""
    found = sorted(glob.glob(str(ROOT / "sample_data" / "*.otake")))
    return found[0] if found else ""


def test_install_enable_import_save_reopen(ext_zip, tmp_path):
    sample = sample_take()
    res = run_blender('''
        OUT["ext_file"] = ext.__file__
        OUT["core_file"] = C("quat").__file__
        OUT["enabled"] = PKG in bpy.context.preferences.addons
        OUT["panels"] = [n for n in ("ORIENT_PT_main", "ORIENT_PT_target", "ORIENT_PT_calibration",
                                     "ORIENT_PT_tracker", "ORIENT_PT_tracker_advanced", "ORIENT_PT_record")
                         if hasattr(bpy.types, n)]
        OUT["ops"] = sorted(dir(bpy.ops.orient))
        ops_mod = A("ops")
        OUT["no_tooltip"] = [c.bl_idname for c in ops_mod.CLASSES if not getattr(c, "bl_description", "")]
        OUT["default_tracker"] = bpy.context.scene.orient.tracker
        OUT["in_import_menu"] = any(getattr(f, "__name__", "") == "menu_import"
                                    for f in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize())
        if len(sys.argv) > 3 and sys.argv[3]:
            path = sys.argv[3]
            take = C("takefile").read_take(path)
        else:
            take = walk_take()
            path = os.path.join(WORK, "walk.otake")
            C("takefile").write_take(path, take)
        stem = os.path.splitext(os.path.basename(path))[0]
        OUT["stem"] = stem
        # user errors: reports, no traceback
        errs = {}
        for name, p in (("missing", os.path.join(WORK, "nope.otake")), ("garbage", os.path.join(WORK, "bad.otake"))):
            if name == "garbage":
                open(p, "wb").write(b"not a take at all" * 10)
            try:
                bpy.ops.orient.import_take(filepath=p)
                errs[name] = None
            except RuntimeError as e:
                errs[name] = str(e)
        OUT["errors"] = errs
        # 1) one frame per take sample
        sc = bpy.context.scene
        sc.orient.frame_rate_mode = "TAKE"
        assert bpy.ops.orient.import_take(filepath=path) == {"FINISHED"}
        ob = sc.orient.target
        act = ob.animation_data.action
        OUT["fps"] = [sc.render.fps, sc.render.fps_base]
        OUT["action"] = act.name
        OUT["range"] = list(act.frame_range)
        OUT["n_take"] = int(take.n_frames)
        tr = C("trackers").track_take(C("takefile").read_take(path))
        frames = [1, 2, 100, 200, int(take.n_frames)]
        OUT["frames"] = frames
        OUT["track"] = tr.pos[[f - 1 for f in frames]].tolist()
        OUT["heads"] = pelvis_heads(ob, frames)
        # the stored mounting calibration is applied: bones follow take.segment_quat()
        segq = take.segment_quat()
        errs = []
        for f in frames[1:]:
            bpy.context.scene.frame_set(f)
            ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
            for s_i, bn in ((9, "thigh_l"), (7, "forearm_r"), (2, "head")):
                d = (ev.matrix_world @ ev.pose.bones[bn].matrix).to_quaternion() @ \
                    (ob.matrix_world @ ob.data.bones[bn].matrix_local).to_quaternion().inverted()
                errs.append(float(np.degrees(C("quat").angle_between([d.w, d.x, d.y, d.z], segq[f - 1, s_i]))))
        OUT["seg_err_deg"] = max(errs)
        OUT["mount_angle_deg"] = float(np.degrees(C("quat").angle_between(take.calibration["mount"], C("quat").IDENTITY)).max())
        OUT["contact_props"] = sorted(k for k in ob.keys() if k.startswith("contact_"))[:3]
        # 2) same take, resampled to a 24 fps scene, onto the same armature
        sc.render.fps, sc.render.fps_base = 24, 1.0
        sc.orient.frame_rate_mode = "KEEP"
        assert bpy.ops.orient.import_take(filepath=path) == {"FINISHED"}
        act24 = ob.animation_data.action
        OUT["range24"] = list(act24.frame_range)
        f24 = [1, 25, 61, int(act24.frame_range[1])]
        OUT["f24"] = f24
        t = (np.array(f24) - 1) / 24.0
        OUT["track24"] = np.stack([np.interp(t, take.times, tr.pos[:, i]) for i in range(3)], 1).tolist()
        OUT["heads24"] = pelvis_heads(ob, f24)
        OUT["nla"] = sorted(s.action.name for tk in ob.animation_data.nla_tracks for s in tk.strips)
        blend = os.path.join(WORK, "saved.blend")
        bpy.ops.wm.save_as_mainfile(filepath=blend)
        bpy.ops.wm.open_mainfile(filepath=blend)
        ob2 = bpy.data.objects[ob.name] if False else [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
        OUT["reopened_action"] = ob2.animation_data.action.name
        OUT["heads24_reopened"] = pelvis_heads(ob2, f24)
        OUT["actions_reopened"] = sorted(a.name for a in bpy.data.actions)
        OUT["action_users_reopened"] = [a.users for a in bpy.data.actions]
        sc = bpy.context.scene
        sc.orient.target = ob2
        logs = {}
        for src in ("LIVE", "TAKE", "SIM"):
            sc.orient.source = src
            logs[src] = draw_panels(["ORIENT_PT_main", "ORIENT_PT_target", "ORIENT_PT_calibration",
                                     "ORIENT_PT_tracker", "ORIENT_PT_tracker_advanced", "ORIENT_PT_record"])
        OUT["draw"] = logs
        OUT["tracker_params"] = sorted(A("tracker_ui").advanced_values(sc.orient))
        sc.orient.tracker = "ctkf"
        OUT["ctkf_params"] = sorted(A("tracker_ui").advanced_values(sc.orient))
        ob2.orient_map.preset = "MIXAMO"
        OUT["mixamo_mapped"] = sum(1 for it in ob2.orient_map.items if it.bone)
        ob2.orient_map.preset = "AUTO"
        OUT["auto_mapped"] = sum(1 for it in ob2.orient_map.items if it.bone)
        # recalibrate on import: a take whose stored mounts are wrong (identity),
        # starting with 1 s in a T-pose
        t2 = walk_take(seconds=3.0, noise="ideal", still=1.2)
        truth_seg = t2.truth.seg_quat
        t2.calibration = {"mount": np.tile(C("quat").IDENTITY, (15, 1))}
        p2 = os.path.join(WORK, "uncalibrated.otake")
        C("takefile").write_take(p2, t2)
        sc.orient.target = None
        sc.orient.frame_rate_mode = "TAKE"
        assert bpy.ops.orient.import_take(filepath=p2, recalibrate="T") == {"FINISHED"}
        ob3 = sc.orient.target
        errs = []
        for f in (10, 100, 150, 190):
            sc.frame_set(f)
            ev = ob3.evaluated_get(bpy.context.evaluated_depsgraph_get())
            for s_i, bn in ((9, "thigh_l"), (4, "forearm_l"), (12, "thigh_r")):
                d = (ev.matrix_world @ ev.pose.bones[bn].matrix).to_quaternion() @ \
                    (ob3.matrix_world @ ob3.data.bones[bn].matrix_local).to_quaternion().inverted()
                errs.append(float(np.degrees(C("quat").angle_between([d.w, d.x, d.y, d.z], truth_seg[f - 1, s_i]))))
        OUT["recal_err_deg"] = max(errs)
        # the remaining panel buttons
        live = A("live")
        sc.orient.take_path = p2
        OUT["preview"] = list(bpy.ops.orient.preview_take())
        import time
        time.sleep(0.3)
        OUT["preview_drained"] = live.current().tick()
        OUT["disconnect"] = list(bpy.ops.orient.disconnect())
        OUT["refresh"] = list(bpy.ops.orient.refresh_ports())
        OUT["n_ports"] = len(bpy.context.window_manager.orient_ports)
        OUT["create"] = list(bpy.ops.orient.create_armature(height=1.6))
        made = sc.orient.target
        OUT["created_bones"] = [b.name for b in made.data.bones]
        OUT["created_roots"] = [b.name for b in made.data.bones if b.parent is None]
        top = max(b.tail_local[2] for b in made.data.bones)
        OUT["created_height"] = float(top)
        for it in made.orient_map.items:
            it.bone = ""
        OUT["detect"] = list(bpy.ops.orient.bonemap_detect())
        OUT["detected"] = sum(1 for it in made.orient_map.items if it.bone)
    ''', tmp_path, ext_zip, sample)
    user = str(tmp_path / "user")
    stem = res["stem"]
    assert res["ext_file"].startswith(user) and res["core_file"].startswith(user)
    assert res["enabled"]
    assert len(res["panels"]) == 6
    for op in ("import_take", "bake", "create_armature", "bonemap_detect", "connect", "disconnect", "preview_take",
               "simulate", "record", "stop_record", "calibrate", "refresh_ports"):
        assert op in res["ops"]
    assert res["no_tooltip"] == []
    from core.trackers import DEFAULT_TRACKER

    assert res["default_tracker"] == DEFAULT_TRACKER
    assert res["in_import_menu"]
    assert "nope.otake" in res["errors"]["missing"] and "Traceback" not in res["errors"]["missing"]
    assert "bad.otake" in res["errors"]["garbage"] and "Traceback" not in res["errors"]["garbage"]
    assert res["fps"] == [64, 1.0]
    assert res["action"] == stem
    assert res["range"] == [1.0, float(res["n_take"])]
    import numpy as np

    d = np.linalg.norm(np.array(res["heads"]) - np.array(res["track"]), axis=1)
    assert d.max() < 0.01, d
    # the tracker really moved the pelvis: not a trivial match
    assert np.linalg.norm(np.array(res["track"][-1]) - res["track"][0]) > (3.0 if not sample else 0.2)
    n24 = int(np.floor((res["n_take"] - 1) / 64.0 * 24 + 1e-9)) + 1
    assert res["range24"] == [1.0, float(n24)]
    d24 = np.linalg.norm(np.array(res["heads24"]) - np.array(res["track24"]), axis=1)
    assert d24.max() < 0.01, d24
    assert res["contact_props"]
    assert res["seg_err_deg"] < 0.1 and res["mount_angle_deg"] > 10  # mounts matter, and were applied
    assert res["nla"] == [stem, stem + ".001"]
    assert res["reopened_action"] == stem + ".001"
    d_re = np.linalg.norm(np.array(res["heads24_reopened"]) - np.array(res["track24"]), axis=1)
    assert d_re.max() < 0.01
    assert res["actions_reopened"] == [stem, stem + ".001"]
    assert all(u >= 1 for u in res["action_users_reopened"])  # both survive the save (NLA users)
    draw = res["draw"]
    assert "search:port" in draw["LIVE"] and "op:orient.connect" in draw["LIVE"]
    assert "op:orient.import_take" in draw["TAKE"] and "prop:take_path" in draw["TAKE"]
    assert "op:orient.preview_take" in draw["TAKE"]
    assert "op:orient.simulate" in draw["SIM"]
    for log in draw.values():
        assert "list:items" in log and "op:orient.calibrate" in log and "op:orient.bake" in log
        assert "op:orient.record" in log and "prop:tracker" in log and "prop:contact_sensitivity" in log
        assert "prop:root_motion" in log and "prop:sigma_acc" in log
    assert res["ctkf_params"] and "tau" in res["ctkf_params"]
    assert res["recal_err_deg"] < 1.0, res["recal_err_deg"]
    assert res["preview"] == ["FINISHED"] and res["disconnect"] == ["FINISHED"]
    assert 5 <= res["preview_drained"] <= 40  # ~0.3 s of a 64 Hz take, paced in real time
    assert res["refresh"] == ["FINISHED"] and res["create"] == ["FINISHED"] and res["detect"] == ["FINISHED"]
    assert len(res["created_bones"]) == 15 and res["created_roots"] == ["pelvis"]
    assert abs(res["created_height"] - 1.6) < 0.01  # head top at the requested height, soles on z = 0
    assert res["detected"] == 15
    assert res["mixamo_mapped"] < 5 and res["auto_mapped"] == 15  # only "head" matches case-blind


def test_live_preview_through_simulated_network(ext_zip, tmp_path):
    """A take served by the simulated base station on a real pty, read by
    the core's serial reader, tracked in the reader thread, recorded to
    disk; the test drives the timer function and checks the armature
    follows the served take."""
    res = run_blender('''
        import time
        live, keying, armature, bonemap = A("live"), A("keying"), A("armature"), A("bonemap")
        take = walk_take(seconds=4.0, noise="ideal", still=1.5)
        path = os.path.join(WORK, "served.otake")
        C("takefile").write_take(path, take)
        ob = armature.create_body_armature(bpy.context, take.body)
        solver = keying.BoneSolver(ob, bonemap.PRESETS["BUILTIN"], take.body.rest_quat)
        src, served = live.open_simulated_source(path, speed=1.0, loop=False)
        OUT["port"] = src.port
        # no calibration on the wire: the performer stands in a T-pose first
        sess = live.LiveSession(src, served.body, served.rate, solver, tracker="contact")
        live.set_current(sess)            # as orient.connect / orient.simulate do
        sess.start_calibration("T", 1.0)
        sess.start(timers=False)          # no timers without a window: the test ticks
        rec = os.path.join(WORK, "live.otake")
        t_end = time.monotonic() + 8.0
        checks = []
        while time.monotonic() < t_end and sess.running:
            time.sleep(1 / 30)
            n_new = sess.tick()
            if sess.calib_result is None:
                continue
            if sess.writer is None and sess.record_path is None:
                sess.start_recording(rec)   # calibrated: record, the take carries the mounts
                continue
            if n_new and len(checks) < 40:
                dg = bpy.context.evaluated_depsgraph_get()
                ev = ob.evaluated_get(dg)
                pb = ev.pose.bones["thigh_l"]
                rest = ob.data.bones["thigh_l"].matrix_local.to_quaternion()
                d = pb.matrix.to_quaternion() @ rest.inverted()
                k = int(np.searchsorted(served.frame_index, sess.last_frame_index))
                want = served.truth.seg_quat[k, 9]   # the simulation's truth, not the take's mounts
                checks.append(float(np.degrees(C("quat").angle_between([d.w, d.x, d.y, d.z], want))))
        status = dict(sess.status)
        OUT["timer_running"] = sess._timer()     # what bpy.app.timers would call
        sess.stop()
        OUT["timer_after"] = sess._timer()
        OUT["draw_live"] = draw_panels(["ORIENT_PT_main"])
        OUT["checks"] = checks
        OUT["applied"] = sess.applied
        OUT["ticks_ms"] = float(np.percentile(np.array(sess.tick_times) * 1e3, 95))
        OUT["status_live"] = status.get("live")
        OUT["status_rate"] = status.get("rate_hz")
        OUT["battery"] = status.get("battery_mv")
        OUT["error"] = repr(sess.error) if sess.error else None
        back = C("takefile").read_take(rec)
        OUT["recorded"] = int(back.n_frames)
        ls = back.header.get("link_stats") or {}
        OUT["link_stats_devices"] = len(ls.get("devices", []))
        OUT["link_stats_frames"] = int(ls.get("frames", -1))
        OUT["link_stats_keys"] = sorted(ls)
        OUT["served"] = int(served.n_frames)
        OUT["calib"] = repr(sess.calib_result) if isinstance(sess.calib_result, Exception) else "ok"
        OUT["mount_err_deg"] = float(np.degrees(C("quat").angle_between(back.calibration["mount"], served.calibration["mount"])).max())
        OUT["thigh_moved_deg"] = float(np.degrees(C("quat").angle_between(served.truth.seg_quat[:, 9], served.truth.seg_quat[:1, 9])).max())
        # the same through the operators (the glue the panel buttons call)
        live.set_current(None)
        sc = bpy.context.scene
        sc.orient.target = ob
        sc.orient.sim_take_path = path
        sc.orient.record_dir = os.path.join(WORK, "takes")
        assert bpy.ops.orient.simulate() == {"FINISHED"}
        s2 = live.current()
        OUT["op_session"] = s2 is not None and s2.running
        time.sleep(0.5)
        assert bpy.ops.orient.record() == {"FINISHED"}
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            time.sleep(1 / 30)
            s2.tick()
        assert bpy.ops.orient.stop_record() == {"FINISHED"}
        assert bpy.ops.orient.disconnect() == {"FINISHED"}
        op_take_path = sc.orient.take_path
        assert bpy.ops.orient.simulate() == {"FINISHED"}
        s3 = live.current()
        bpy.ops.wm.read_homefile(use_empty=True)        # loading a file stops the session
        OUT["stopped_on_load"] = live.current() is None and not s3.running
        OUT["op_applied"] = s2.applied
        OUT["op_take_frames"] = int(C("takefile").read_take(op_take_path).n_frames)
        OUT["op_after"] = live.current() is None
        OUT["rec_match"] = bool(np.allclose(back.quat, served.quat[np.searchsorted(served.frame_index, back.frame_index)], atol=2e-4))
        # disabling the add-on mid-recording stops the capture; the take is complete on disk
        ob2 = armature.create_body_armature(bpy.context, take.body)
        sc = bpy.context.scene
        sc.orient.target, sc.orient.sim_take_path = ob2, path
        sc.orient.record_dir = os.path.join(WORK, "takes2")
        assert bpy.ops.orient.simulate() == {"FINISHED"}
        s4 = live.current()
        assert bpy.ops.orient.record() == {"FINISHED"}
        t_end = time.monotonic() + 5.0
        while time.monotonic() < t_end and s4.stats.frames < 40:
            time.sleep(0.02)
        rec4 = sc.orient.take_path
        bpy.ops.preferences.addon_disable(module=PKG)
        OUT["disabled_stopped"] = not s4.running and s4.writer is None
        t4 = C("takefile").read_take(rec4)
        OUT["disabled_take"] = {"frames": int(t4.n_frames), "complete": "recovered" not in t4.header
                                and not t4.header.get("aborted"), "seen": int(s4.stats.frames)}
    ''', tmp_path, ext_zip)
    print("live:", {k: res[k] for k in ("applied", "ticks_ms", "status_live", "recorded", "served", "battery")},
          "max err deg", max(res["checks"]))
    assert res["error"] is None
    assert res["port"].startswith("/dev/")
    assert res["applied"] >= 30, res
    assert len(res["checks"]) >= 20 and max(res["checks"]) < 0.5, res["checks"]
    assert res["status_live"] == 15
    assert "op:orient.disconnect" in res["draw_live"] and res["draw_live"].count("label") >= 16
    assert all(55 < r < 70 for r in res["status_rate"]), res["status_rate"]
    assert len(res["battery"]) == 15 and all(3000 < v < 4500 for v in res["battery"].values())  # mV
    assert res["stopped_on_load"]
    assert res["op_session"] and res["op_after"] and res["op_applied"] > 10
    assert 40 <= res["op_take_frames"] <= 130, res["op_take_frames"]  # ~1.5 s at 64 Hz
    assert res["timer_running"] == pytest.approx(1 / 60) and res["timer_after"] is None
    assert res["calib"] == "ok"
    assert res["mount_err_deg"] < 0.5, res["mount_err_deg"]
    assert res["thigh_moved_deg"] > 20  # the checked segment really moves
    assert res["recorded"] >= 0.4 * res["served"] and res["rec_match"]
    # the link's counters travel with the take (STAT chunk): all 15 devices
    assert res["link_stats_devices"] == 15 and res["link_stats_frames"] > 0, res["link_stats_keys"]
    assert res["disabled_stopped"]
    dt = res["disabled_take"]
    assert dt["complete"] and dt["frames"] >= 30 and dt["frames"] <= dt["seen"], dt


def test_preferences_give_new_scenes_their_defaults(ext_zip, tmp_path):
    """The add-on's preferences (record folder, port, tracker, body height)
    reach a file opened afterwards, Record's folder when the .blend is
    unsaved, and Create Body Armature."""
    res = run_blender('''
        prefs = bpy.context.preferences.addons[PKG].preferences
        prefs.tracker, prefs.port, prefs.body_height = "ctkf", "/dev/ttyFAKE0", 1.5
        prefs.record_dir = os.path.join(WORK, "rec")
        blend = os.path.join(WORK, "other.blend")
        sc = bpy.data.scenes.new("made elsewhere")
        bpy.ops.wm.save_as_mainfile(filepath=blend)
        bpy.ops.wm.read_homefile(use_empty=True)
        OUT["folder_unsaved"] = A("preferences").record_folder(bpy.context.scene.orient)
        bpy.ops.wm.open_mainfile(filepath=blend)
        s = bpy.data.scenes["made elsewhere"].orient
        OUT["tracker"], OUT["port"] = s.tracker, s.port
        with bpy.context.temp_override(scene=bpy.data.scenes["made elsewhere"]):
            bpy.ops.orient.create_armature("INVOKE_DEFAULT")
            ob = bpy.context.scene.orient.target
            OUT["height"] = A("armature").body_of(ob).height()
    ''', tmp_path, ext_zip)
    assert res["tracker"] == "ctkf" and res["port"] == "/dev/ttyFAKE0"
    assert res["folder_unsaved"] == str(tmp_path / "rec")
    assert abs(res["height"] - 1.5) < 0.02, res["height"]

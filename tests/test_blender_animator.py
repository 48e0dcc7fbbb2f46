"""The animator's add-on on the bpy wheel: live preview against Bake on an
A-pose rig, re-baking, root motion on the bone / the object / in place and
its smoothing, the CLI's ``--root-motion`` and ``--root-smoothing``.

Truth is what Blender itself evaluates (``matrix_world @ pose_bone.matrix``
after ``frame_set`` or a depsgraph update), compared between two paths that
must agree (live vs bake; the three root-motion modes give one world pose),
and the take's own tracked path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="needs the bpy wheel (pip install bpy==5.0.1)")

from core import quat as Q  # noqa: E402
from core.takefile import read_take  # noqa: E402
from orient_addon import importer, keying, live, retarget  # noqa: E402

pytestmark = pytest.mark.blender

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "sample_data" / "walk.otake"


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


def world_pose(obj, bones):
    """{bone: (world quaternion (4,), world head (3,))} of the evaluated pose."""
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    out = {}
    for b in bones:
        m = ev.matrix_world @ ev.pose.bones[b].matrix
        q = m.to_quaternion()
        out[b] = (np.array([q.w, q.x, q.y, q.z]), np.array(m.translation))
    return out


def angle_deg(a, b):
    return float(np.degrees(Q.angle_between(np.asarray(a), np.asarray(b))))


def test_live_preview_matches_bake_on_an_a_pose_rigify_metarig():
    """The live preview of a take on Blender's own Rigify metarig (A-ish
    rest, its rolls and spine chain) poses every mapped bone as the baked
    Action does, within 1° (before: 31–50° off in the arms, 11° in the
    pelvis — the live path took the rig's rest for Orient's T-pose), and the
    pelvis head moves as the bake's retargeted root path does."""
    take = read_take(WALK)
    obj = retarget.build_rig_template(bpy.context, "rigify", take.body)
    res = importer.import_take(bpy.context, str(WALK), target=obj, frame_rate_mode="TAKE", key_contacts=False)
    bmap = importer.target_bone_map(obj)
    bones = sorted(set(bmap.values()))
    assert len(bones) == 15
    check = list(range(0, take.n_frames, 97))
    baked = {}
    for k in check:
        bpy.context.scene.frame_set(int(res.frames[k]))
        baked[k] = world_pose(obj, bones)

    obj.animation_data.action = None          # the live pose must not be overwritten by the Action
    for pb in obj.pose.bones:
        pb.rotation_quaternion = (1, 0, 0, 0)
        pb.location = (0, 0, 0)
    solver = importer.live_solver(obj, take.body)   # what orient.connect / simulate / preview use
    src = live.TakeReplaySource(take, realtime=False)
    sess = live.LiveSession(src, take.body, take.rate, solver, tracker="contact", calibration=take.calibration)
    worst, pelvis_err = 0.0, 0.0
    k_rig = solver.retarget.scale
    for k in range(take.n_frames):
        for fr in src.read():
            sess.process(fr)
        item = sess.queue.queue[-1]
        sess.tick()
        if k in check:
            bpy.context.view_layer.update()
            got = world_pose(obj, bones)
            for b in bones:
                worst = max(worst, angle_deg(got[b][0], baked[k][b][0]))
            # the head moves by k × (live path − batch path) from the baked one
            root = solver.root_bone
            expect = baked[k][root][1] + k_rig * (np.asarray(item[2]) - res.pelvis_pos[k])
            pelvis_err = max(pelvis_err, float(np.linalg.norm(got[root][1] - expect)))
    print(f"live vs bake on the Rigify metarig: worst bone {worst:.4f} deg, pelvis head {1000 * pelvis_err:.3f} mm")
    assert worst < 1.0
    assert pelvis_err < 1e-3


def test_rebake_leaves_one_set_of_contact_markers():
    """Baking the same take three times with contact markers on leaves the
    markers of one bake (before: 20 → 40 → 60), and a bake with markers off
    leaves none of an earlier take's."""
    counts = []
    for _ in range(3):
        importer.import_take(bpy.context, str(WALK), contact_markers=True, key_contacts=False)
        counts.append(len(bpy.context.scene.timeline_markers))
    assert counts[0] > 2 and counts == [counts[0]] * 3, counts
    bpy.context.scene.timeline_markers.new("my own marker", frame=5)
    importer.import_take(bpy.context, str(WALK), contact_markers=False, key_contacts=False)
    assert [m.name for m in bpy.context.scene.timeline_markers] == ["my own marker"]


def _bake_modes(target_factory, take_path=WALK):
    """Bake the take with each root-motion mode on a fresh target; returns
    {mode: (obj, ImportResult)}."""
    out = {}
    for mode in ("BONE", "OBJECT", "IN_PLACE"):
        obj = target_factory(mode)
        r = importer.import_take(bpy.context, str(take_path), target=obj, frame_rate_mode="TAKE",
                                 key_contacts=False, root_motion=mode, name=f"walk_{mode}")
        out[mode] = (r.obj, r)
    return out


@pytest.mark.parametrize("rig", ["orient", "mixamo"])
def test_root_motion_modes_give_one_world_pose(rig):
    """BONE, OBJECT and IN_PLACE on Orient's armature and on a retargeted
    Mixamo-style rig: OBJECT gives the same world pose as BONE (every bone
    within 0.05°, the pelvis head within 1 mm) with the object carrying the
    ground path (its origin stays on its own height, follows the path within
    the sway) and the heading; IN_PLACE keeps the rotations and the height,
    the pelvis stays near its start, and pelvis + the keyed removed path
    (``orient_root_x/_y``) is BONE's pelvis."""
    take = read_take(WALK)

    def factory(mode):
        if rig == "orient":
            return None
        o = retarget.build_rig_template(bpy.context, "mixamo", take.body, name=f"mixamo_{mode}")
        return o

    baked = _bake_modes(factory)
    objs = {m: v[0] for m, v in baked.items()}
    res = baked["BONE"][1]
    bmap = importer.target_bone_map(objs["BONE"])
    bones = sorted(set(bmap.values()))
    root = [b for s, b in bmap.items() if s == "pelvis"][0]
    frames = res.frames
    worst_rot, worst_obj, worst_inplace_rot = 0.0, 0.0, 0.0
    sway, inplace_extent, removed_err = 0.0, 0.0, 0.0
    start_head = None
    for k in range(0, len(frames), 23):
        bpy.context.scene.frame_set(int(frames[k]))
        pose = {m: world_pose(o, bones) for m, o in objs.items()}
        for b in bones:
            worst_rot = max(worst_rot, angle_deg(pose["OBJECT"][b][0], pose["BONE"][b][0]))
            worst_inplace_rot = max(worst_inplace_rot, angle_deg(pose["IN_PLACE"][b][0], pose["BONE"][b][0]))
        hb, ho, hi = pose["BONE"][root][1], pose["OBJECT"][root][1], pose["IN_PLACE"][root][1]
        worst_obj = max(worst_obj, float(np.linalg.norm(ho - hb)))
        ob = objs["OBJECT"].evaluated_get(bpy.context.evaluated_depsgraph_get())
        origin = np.array(ob.matrix_world.translation)
        sway = max(sway, float(np.linalg.norm((hb - origin)[:2])))
        assert abs(origin[2] - 0.0) < 1e-6
        if start_head is None:
            start_head = hi
        inplace_extent = max(inplace_extent, float(np.linalg.norm((hi - start_head)[:2])))
        oi = objs["IN_PLACE"]
        removed = np.array([oi.evaluated_get(bpy.context.evaluated_depsgraph_get())[k2] for k2 in keying.ROOT_KEYS[:2]])
        removed_err = max(removed_err, float(np.linalg.norm(hi[:2] + removed - hb[:2])))
        assert abs(hi[2] - hb[2]) < 1e-4
    travelled = float(np.linalg.norm((res.pelvis_pos[-1] - res.pelvis_pos[0])[:2]))
    print(f"{rig}: OBJECT vs BONE rot {worst_rot:.4f} deg, head {1000 * worst_obj:.3f} mm; sway {sway:.3f} m; "
          f"IN_PLACE extent {inplace_extent:.3f} m over {travelled:.2f} m walked; removed-path err "
          f"{1000 * removed_err:.3f} mm")
    assert travelled > 2.0
    assert worst_rot < 0.05 and worst_obj < 1e-3
    assert worst_inplace_rot < 0.05
    assert sway < 0.4                      # the object follows the path; the pelvis keeps only its sway (0.19 m)
    assert inplace_extent < 0.4            # 0.31 m (smoothing lag when the walk starts) of 7.3 m walked
    assert removed_err < 1e-3
    # the object turns with the performer: its heading key is the pelvis' twist about Z
    act = objs["OBJECT"].animation_data.action
    assert act["orient_root_motion"] == "OBJECT"


SMOOTHINGS = (0.0, 0.1, 0.4, 1.0)


@pytest.mark.parametrize("rig", ["orient", "mixamo"])
def test_root_smoothing_moves_sway_between_object_and_pelvis_bone(rig):
    """OBJECT with *Root smoothing* 0 puts the whole horizontal pelvis path
    on the object (the pelvis bone's horizontal offset from the object's
    origin ≈ 0); larger values leave more sway on the bone (its RMS
    horizontal offset grows with the value); and for every value the world
    pose of every bone is the BONE bake's (Blender's evaluated pose: within
    0.05°, the pelvis head within 1 mm).  The value is recorded on the
    Action.  IN_PLACE with 0 leaves the pelvis no horizontal motion."""
    take = read_take(WALK)

    def bake(mode, smoothing):
        target = None if rig == "orient" else retarget.build_rig_template(
            bpy.context, "mixamo", take.body, name=f"mixamo_{mode}_{smoothing}")
        return importer.import_take(bpy.context, str(WALK), target=target, frame_rate_mode="TAKE",
                                    key_contacts=False, root_motion=mode, root_smoothing=smoothing,
                                    name=f"walk_{mode}_{smoothing}")

    ref = bake("BONE", 0.4)
    objs = {sm: bake("OBJECT", sm).obj for sm in SMOOTHINGS}
    flat = bake("IN_PLACE", 0.0).obj
    for sm, o in objs.items():
        assert o.animation_data.action["orient_root_smoothing"] == pytest.approx(sm)
    assert "orient_root_smoothing" not in ref.action       # BONE has no ground path to smooth
    bmap = importer.target_bone_map(ref.obj)
    bones = sorted(set(bmap.values()))
    root = bmap["pelvis"]
    offsets = {sm: [] for sm in SMOOTHINGS}
    worst_rot, worst_head, flat_extent, start = 0.0, 0.0, 0.0, None
    for f in ref.frames[::7]:
        bpy.context.scene.frame_set(int(f))
        truth = world_pose(ref.obj, bones)
        for sm, o in objs.items():
            pose = world_pose(o, bones)
            worst_rot = max(worst_rot, max(angle_deg(pose[b][0], truth[b][0]) for b in bones))
            worst_head = max(worst_head, max(float(np.linalg.norm(pose[b][1] - truth[b][1])) for b in bones))
            origin = np.array(o.evaluated_get(bpy.context.evaluated_depsgraph_get()).matrix_world.translation)
            offsets[sm].append((pose[root][1] - origin)[:2])
        head = world_pose(flat, [root])[root][1]
        start = head if start is None else start
        flat_extent = max(flat_extent, float(np.linalg.norm((head - start)[:2])))
    rms = {sm: float(np.sqrt(np.mean(np.sum(np.square(v), axis=1)))) for sm, v in offsets.items()}
    peak0 = float(np.max(np.linalg.norm(offsets[0.0], axis=1)))
    print(f"{rig}: pelvis-bone horizontal RMS offset from the object by smoothing "
          + ", ".join(f"{sm:g} s: {100 * r:.2f} cm" for sm, r in rms.items())
          + f"; 0 s peak {1000 * peak0:.3f} mm; world pose vs BONE {worst_rot:.4f} deg, "
            f"{1000 * worst_head:.3f} mm; IN_PLACE 0 s extent {1000 * flat_extent:.3f} mm")
    assert peak0 < 1e-3
    assert all(rms[a] < rms[b] for a, b in zip(SMOOTHINGS, SMOOTHINGS[1:])), rms
    assert rms[1.0] > 0.05                       # a smooth root leaves centimetres of sway on the bone
    assert worst_rot < 0.05 and worst_head < 1e-3
    assert flat_extent < 1e-3


def test_root_smoothing_in_the_sidebar_and_the_import_dialog(addon):
    """Bake reads the scene's *Root smoothing* (shown next to Root for
    OBJECT / IN_PLACE only; Export › Folder of takes passes it on to
    ``orient convert``), ``orient.import_take`` has its own (taken from the
    scene when the dialog opens): both reach the baked Action, and 0 puts
    the whole path on the object."""
    s = bpy.context.scene.orient
    s.take_path, s.frame_rate_mode = str(WALK), "TAKE"
    s.root_motion = "BONE"
    assert ("root_smoothing" in [n for _, n in draw("ORIENT_PT_record", bpy.context)]) is False
    s.root_motion = "OBJECT"
    assert "root_smoothing" in [n for _, n in draw("ORIENT_PT_record", bpy.context)]
    assert s.root_smoothing == pytest.approx(0.4)
    s.root_smoothing = 0.1
    from orient_addon import export_op

    assert export_op.convert_options(bpy.context, "//export/").root_smoothing == pytest.approx(0.1)  # Export › Folder
    assert bpy.ops.orient.bake() == {"FINISHED"}
    assert s.target.animation_data.action["orient_root_smoothing"] == pytest.approx(0.1)
    s.target = None
    assert bpy.ops.orient.import_take(filepath=str(WALK), root_motion="OBJECT", root_smoothing=0.0) == {"FINISHED"}
    obj = s.target
    assert obj.animation_data.action["orient_root_smoothing"] == 0.0
    worst = 0.0
    for f in range(bpy.context.scene.frame_start, bpy.context.scene.frame_end + 1, 17):
        bpy.context.scene.frame_set(f)
        head = world_pose(obj, ["pelvis"])["pelvis"][1]
        worst = max(worst, float(np.linalg.norm((head - np.array(obj.matrix_world.translation))[:2])))
    assert worst < 1e-3


def test_rebake_in_bone_mode_after_object_mode_puts_the_object_back():
    """An OBJECT bake animates the armature object; baking BONE on it
    afterwards restores the object's own transform (kept in
    ``orient_base_matrix``) and the pelvis follows the path again."""
    r1 = importer.import_take(bpy.context, str(WALK), frame_rate_mode="TAKE", key_contacts=False,
                              root_motion="OBJECT")
    obj = r1.obj
    bpy.context.scene.frame_set(int(r1.frames[-1]))
    assert np.linalg.norm(np.array(obj.matrix_world.translation)[:2]) > 1.0
    r2 = importer.import_take(bpy.context, str(WALK), target=obj, frame_rate_mode="TAKE", key_contacts=False,
                              root_motion="BONE")
    bpy.context.scene.frame_set(int(r2.frames[-1]))
    assert np.allclose(np.array(obj.matrix_world), np.eye(4), atol=1e-6)
    head = world_pose(obj, ["pelvis"])["pelvis"][1]
    assert np.linalg.norm(head - r2.pelvis_pos[-1]) < 1e-3


def test_cli_root_motion_option(tmp_path, capsys):
    """``orient convert --root-motion object|in-place`` (in process, the
    add-on's entry) writes the object channels / the removed-path channels;
    a wrong value is one line naming the option."""
    from orient_addon import convert

    assert convert.main([str(WALK), "-o", str(tmp_path / "obj"), "--format", "blend",
                         "--root-motion", "object"]) == 0
    assert convert.main([str(WALK), "-o", str(tmp_path / "inp"), "--format", "blend",
                         "--root-motion", "in-place", "--rig", "mixamo"]) == 0
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "obj" / "walk.blend"))
    obj = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
    paths = {fc.data_path for fc in _fcurves(obj.animation_data.action)}
    assert {"location", "rotation_quaternion"} <= paths
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "inp" / "walk.blend"))
    obj = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
    paths = {fc.data_path for fc in _fcurves(obj.animation_data.action)}
    assert {f'["{k}"]' for k in keying.ROOT_KEYS} <= paths and "location" not in paths
    capsys.readouterr()
    assert convert.main([str(WALK), "-o", str(tmp_path / "bad"), "--root-motion", "sideways"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--root-motion" in err[0] and "in-place" in err[0], err


def _object_path(blend):
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    obj = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
    curves = {fc.array_index: fc for fc in _fcurves(obj.animation_data.action) if fc.data_path == "location"}
    xy = np.array([[curves[i].keyframe_points[k].co[1] for i in (0, 1)]
                   for k in range(len(curves[0].keyframe_points))])
    return obj, obj.animation_data.action, xy


def test_cli_root_smoothing_option(tmp_path, capsys):
    """``orient convert --root-smoothing 0.1`` reaches the output file: the
    object and the Action record 0.1 and the object's keyed ground path is
    not the default 0.4's (it follows the pelvis more closely: more of the
    path's wiggle); a bad value is one error line naming the option, no
    traceback."""
    from orient_addon import convert

    for name, extra in (("default", []), ("s01", ["--root-smoothing", "0.1"])):
        assert convert.main([str(WALK), "-o", str(tmp_path / name), "--format", "blend",
                             "--root-motion", "object", *extra]) == 0
    obj, act, xy_def = _object_path(tmp_path / "default" / "walk.blend")
    assert obj["orient_root_smoothing"] == pytest.approx(0.4) and act["orient_root_smoothing"] == pytest.approx(0.4)
    obj, act, xy_01 = _object_path(tmp_path / "s01" / "walk.blend")
    assert obj["orient_root_smoothing"] == pytest.approx(0.1) and act["orient_root_smoothing"] == pytest.approx(0.1)
    assert obj["orient_root_motion"] == "OBJECT"
    diff = float(np.max(np.linalg.norm(xy_01 - xy_def, axis=1)))
    wiggle = [float(np.sum(np.linalg.norm(np.diff(xy, 2, axis=0), axis=1))) for xy in (xy_def, xy_01)]
    with capsys.disabled():
        print(f"object path 0.1 s vs 0.4 s: max {100 * diff:.2f} cm apart; 2nd-difference length "
              f"{wiggle[1]:.4f} vs {wiggle[0]:.4f} m")
    assert diff > 0.01 and wiggle[1] > 1.5 * wiggle[0]
    for bad in ("-0.2", "soft", "nan", "1e6"):
        capsys.readouterr()
        assert convert.main([str(WALK), "-o", str(tmp_path / "bad"), "--root-motion", "object",
                             "--root-smoothing", bad]) == 2
        cap = capsys.readouterr()
        err = cap.err.strip().splitlines()
        assert len(err) == 1 and "--root-smoothing" in err[0] and "seconds" in err[0], err
        assert "Traceback" not in cap.err + cap.out
    assert not (tmp_path / "bad").exists()


def _fcurves(act):
    if hasattr(act, "layers") and len(act.layers):
        out = []
        for layer in act.layers:
            for strip in layer.strips:
                for bag in strip.channelbags:
                    out += list(bag.fcurves)
        return out
    return list(act.fcurves)


# ------------------------------------------------------------------ the sidebar
class RecordingLayout:
    """Stands in for UILayout in a headless ``draw()``: records every
    property it is asked to show as (owner type, property name); every one
    must exist on its owner."""

    def __init__(self, log):
        self.log = log
        self.use_property_split = False

    def _sub(self, *a, **k):
        return RecordingLayout(self.log)

    row = column = box = split = grid_flow = column_flow = _sub

    def prop(self, data, name, **k):
        assert name in data.bl_rna.properties, (type(data).__name__, name)
        self.log.append((data, name))

    def prop_search(self, data, name, *a, **k):
        self.prop(data, name)

    def operator(self, idname, **k):
        self.log.append((None, idname))

    def template_list(self, *a, **k):
        pass

    def label(self, **k):
        self.log.append((None, "label:" + k.get("text", "")))

    def separator(self, **k):
        pass


def draw(panel_name, context):
    cls = getattr(bpy.types, panel_name)
    fake = type("P", (), {})()
    log = []
    fake.layout = RecordingLayout(log)
    cls.draw(fake, context)
    return log


@pytest.fixture
def addon():
    import orient_addon

    orient_addon.register()
    yield orient_addon
    orient_addon.unregister()


def test_a_new_scenes_tracker_panel_shows_curated_controls_and_typed_advanced(addon):
    """A scene made after the add-on is enabled (no tracker change, no
    Reset) shows the curated controls, and the Advanced sub-panel shows the
    default tracker's parameters with their real types (before: an
    empty panel until the tracker was changed; then all 37 as float fields)."""
    from core.trackers import DEFAULT_TRACKER, tracker_parameters

    scene = bpy.data.scenes.new("fresh")
    with bpy.context.temp_override(scene=scene):
        ctx = bpy.context
        assert ctx.scene.orient.tracker == DEFAULT_TRACKER
        main = [name for _, name in draw("ORIENT_PT_tracker", ctx)]
        adv = draw("ORIENT_PT_tracker_advanced", ctx)
    for name in ("tracker", "offline_smoothing", "floor_levels", "contact_sensitivity"):
        assert name in main, main
    fields = {name: data.bl_rna.properties[name] for data, name in adv if data is not None}
    assert fields, adv
    declared = tracker_parameters(DEFAULT_TRACKER)
    for name, rna in fields.items():
        d = declared[name]
        want = "BOOLEAN" if isinstance(d, bool) else "INT" if isinstance(d, int) else \
            "FLOAT" if isinstance(d, float) else "STRING"
        assert rna.type == want, (name, rna.type, d)
        group = getattr(scene.orient.params, DEFAULT_TRACKER)
        assert getattr(group, name) == pytest.approx(d) if want != "STRING" else getattr(group, name) == d
    assert {"n_rollback", "sigma_acc"} <= set(fields)
    assert ("sigma_e" in fields) == (DEFAULT_TRACKER == "body")            # body's own evidence scale
    assert bool({"fixed_label", "two_pass"} & set(fields)) == (DEFAULT_TRACKER == "contact")   # contact's opt-ins
    # the declared units and ranges (core.trackers.body.BodyParams, contact.ContactParams)
    assert fields["sigma_acc"].unit == "ACCELERATION" and fields["r_pos"].unit == "LENGTH"
    assert fields["t_newfloor"].unit == "TIME_ABSOLUTE" and fields["slip_v"].unit == "VELOCITY"
    assert "(m/s²/√s)" in fields["sigma_bias"].name
    if DEFAULT_TRACKER == "body":                                          # body's own (BodyParams)
        assert fields["w_min"].hard_min == 0.0 and fields["w_min"].hard_max == 1.0
        assert fields["sigma_e"].unit == "ACCELERATION"
    else:                                                                  # contact's opt-ins (ContactParams)
        assert fields["two_pass"].type == "BOOLEAN" and fields["tp_vertical"].type == "BOOLEAN"
    assert fields["sigma_acc"].hard_min == 0.0 and fields["n_rollback"].hard_min == 0
    assert not {"p_lock", "p_release", "max_floors"} & set(fields)        # set by the curated controls


def test_curated_controls_reach_the_tracker(addon):
    """Floor levels, contact sensitivity and an Advanced field arrive in
    the tracker the operators make; offline smoothing changes the baked
    path (the RTS smoother) and the CTKF's own parameters are its own."""
    from core.trackers import make_tracker
    from orient_addon import ops

    s = bpy.context.scene.orient
    s.tracker = "contact"
    s.floor_levels = "ONE"
    s.contact_sensitivity = 1.0
    s.params.contact.n_rollback = 0
    p = ops._params(s)
    assert p["max_floors"] == 1 and p["n_rollback"] == 0
    assert p["p_lock"] == pytest.approx(0.65) and p["p_release"] == pytest.approx(0.15)
    take = read_take(WALK)
    tr = make_tracker("contact", take.body, take.rate, **p)
    tp = tr.params
    assert tp.max_floors == 1 and tp.p_lock == pytest.approx(0.65) and tp.n_rollback == 0
    bpy.ops.orient.reset_tracker_params()
    assert s.params.contact.n_rollback == tracker_parameters_default("contact", "n_rollback")
    s.floor_levels, s.contact_sensitivity = "SEVERAL", 0.5
    s.take_path = str(WALK)
    s.frame_rate_mode = "TAKE"
    ends = []
    for smooth in (False, True):
        s.offline_smoothing = smooth
        assert bpy.ops.orient.bake() == {"FINISHED"}
        obj = s.target
        bpy.context.scene.frame_set(bpy.context.scene.frame_end - 200)
        ends.append(world_pose(obj, ["pelvis"])["pelvis"][1])
    assert np.linalg.norm(ends[0] - ends[1]) > 1e-3
    s.tracker = "ctkf"
    assert not s.offline_smoothing
    assert set(ops._params(s)) <= set(tracker_parameters_all("ctkf"))
    # body runs the same inner filter: the curated controls reach it too
    s.tracker = "body"
    s.floor_levels = "ONE"
    p = ops._params(s)
    assert p["max_floors"] == 1 and set(p) <= set(tracker_parameters_all("body"))
    assert make_tracker("body", take.body, take.rate, **p)._engine.params.max_floors == 1


def tracker_parameters_default(tracker, name):
    from core.trackers import tracker_parameters

    return tracker_parameters(tracker)[name]


def tracker_parameters_all(tracker):
    from core.trackers import tracker_parameters

    return tracker_parameters(tracker)


# ------------------------------------------------------------------ export
def test_export_this_take_fbx_and_bvh(addon, tmp_path):
    """Export › This take writes the baked Action with the preset (the
    functions orient convert writes with): the FBX reads back with Blender's
    importer over the same frames, the BVH parses."""
    s = bpy.context.scene.orient
    s.take_path, s.frame_rate_mode = str(WALK), "TAKE"
    assert bpy.ops.orient.bake() == {"FINISHED"}
    s.export_dir = str(tmp_path)
    assert bpy.ops.orient.export() == {"FINISHED"}
    s.export_format = "BVH"
    assert bpy.ops.orient.export() == {"FINISHED"}
    fbx, bvh = tmp_path / "walk.fbx", tmp_path / "walk.bvh"
    assert fbx.stat().st_size > 10000 and bvh.read_text().startswith("HIERARCHY")
    n = bpy.context.scene.frame_end - bpy.context.scene.frame_start + 1
    assert f"Frames: {n}" in bvh.read_text()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.fbx(filepath=str(fbx))
    act = [a for a in bpy.data.actions][0]
    lo, hi = act.frame_range
    assert int(round(hi - lo)) + 1 == n


def test_export_folder_job_and_cancel(addon, tmp_path):
    """Export › Folder of takes: one orient convert worker converts every
    take (a corrupt one fails alone, with one line); cancelling kills the
    worker and keeps the files already written."""
    import shutil

    from orient_addon import export_op

    takes = tmp_path / "takes"
    takes.mkdir()
    for name in ("walk", "run"):
        shutil.copy(ROOT / "sample_data" / f"{name}.otake", takes / f"{name}.otake")
    (takes / "broken.otake").write_bytes(b"not a take")
    s = bpy.context.scene.orient
    s.export_scope, s.export_folder, s.export_format = "FOLDER", str(takes), "BVH"
    files = export_op.folder_takes(s.export_folder)
    job = export_op.FolderJob(files, export_op.convert_options(bpy.context, str(tmp_path / "out")))
    t0 = __import__("time").monotonic()
    while not job.poll():
        assert __import__("time").monotonic() - t0 < 300
        __import__("time").sleep(0.1)
    job.close()
    by = {Path(r.file).name: r for r in job.results}
    assert by["walk.otake"].ok and by["run.otake"].ok and not by["broken.otake"].ok
    assert "broken.otake" in by["broken.otake"].error and "\n" not in by["broken.otake"].error
    assert (tmp_path / "out" / "walk.bvh").exists() and (tmp_path / "out" / "run.bvh").exists()
    job2 = export_op.FolderJob(files, export_op.convert_options(bpy.context, str(tmp_path / "out2")))
    job2.cancel()
    assert job2.proc.poll() is not None


# ------------------------------------------------------------ maps, countdown, contacts
def test_bone_map_file_round_trip_onto_another_rig(addon, tmp_path):
    """A bone map edited on one rig, saved to a file, loads onto another rig
    with the same names (a missing bone is reported and left unmapped); a
    file that is not a bone map is one clear error."""
    from orient_addon import bonemap, props

    take = read_take(WALK)
    a = retarget.build_rig_template(bpy.context, "mixamo", take.body, name="rig_a")
    b = retarget.build_rig_template(bpy.context, "mixamo", take.body, name="rig_b")
    s = bpy.context.scene.orient
    s.target = a
    bpy.ops.orient.bonemap_detect()
    a.orient_map.items[[it.segment for it in a.orient_map.items].index("chest")].bone = "mixamorig:Spine2"
    path = tmp_path / "studio.json"
    assert bpy.ops.orient.bonemap_save(filepath=str(path)) == {"FINISHED"}
    s.target = b
    assert bpy.ops.orient.bonemap_load(filepath=str(path)) == {"FINISHED"}
    assert props.get_map(b.orient_map) == props.get_map(a.orient_map)
    assert props.get_map(b.orient_map)["chest"] == "mixamorig:Spine2"
    (tmp_path / "bad.json").write_text('{"format": "something else"}')
    with pytest.raises(Exception) as exc:
        bonemap.load_file(tmp_path / "bad.json")
    assert "orient-bonemap" in str(exc.value) and "bad.json" in str(exc.value)
    (tmp_path / "seg.json").write_text('{"format": "orient-bonemap", "map": {"tail": "Tail"}}')
    with pytest.raises(Exception, match="map.tail"):
        bonemap.load_file(tmp_path / "seg.json")
    with pytest.raises(RuntimeError, match="orient-bonemap"):      # the operator's one-line report
        bpy.ops.orient.bonemap_load(filepath=str(tmp_path / "bad.json"))


def test_calibration_countdown_then_window():
    """The countdown runs its action once, when the time is up (a fake
    clock), and says how many seconds are left meanwhile."""
    from orient_addon.countdown import Countdown

    now = [100.0]
    fired = []
    cd = Countdown(3, lambda: fired.append(now[0]), clock=lambda: now[0])
    assert cd.text().startswith("Calibrating in 3 s")
    now[0] = 101.2
    assert not cd.poll() and cd.text().startswith("Calibrating in 2 s") and not fired
    now[0] = 103.0
    assert cd.poll() and fired == [103.0]
    now[0] = 104.0
    assert cd.poll() and fired == [103.0]


def test_live_contacts_overlay_sits_on_the_floor():
    """While the live preview runs the walk, the points the tracker has in
    contact are the feet's, on the floor (z within 5 cm of 0, the tracker's
    floor), at the pelvis path's horizontal place; on a retargeted rig they
    scale with the rig."""
    from orient_addon import armature, contacts_overlay

    take = read_take(WALK)
    obj = armature.create_body_armature(bpy.context, take.body)
    solver = importer.live_solver(obj, take.body)
    src = live.TakeReplaySource(take, realtime=False)
    sess = live.LiveSession(src, take.body, take.rate, solver, tracker="contact", calibration=take.calibration)
    zs, names = [], set()
    for k in range(take.n_frames):
        for fr in src.read():
            sess.process(fr)
        sess.tick()
        if k % 16 == 0 and k > 64:
            pts, prob = contacts_overlay.overlay_points(sess)
            on = prob >= contacts_overlay.IN_CONTACT
            zs += list(pts[on, 2])
            names |= set(contacts_overlay.in_contact_names(sess))
    assert len(zs) > 10
    az = np.abs(zs)
    print(f"contact points: {len(az)}, |z| median {np.median(az):.3f} m, p90 {np.percentile(az, 90):.3f}, max {az.max():.3f}")
    assert np.median(az) < 0.03 and az.max() < 0.15
    assert names and all(any(w in n for w in ("heel", "ball", "toe", "foot")) for n in names), names


# ------------------------------------------------------------------ foot locking
@pytest.mark.parametrize("tracker", ["contact", "body"])
def test_foot_lock_holds_planted_feet_on_a_smaller_mixamo_rig(tracker):
    """Foot locking on a Mixamo-style rig 0.9× the performer: measured on
    Blender's evaluated pose (every 2nd frame), the planted point of each
    foot slides < 1 cm/s while in contact (unlocked ≈ 10 cm/s), with either
    tracker's probabilities — the step where the anchor changes counted
    too; the pelvis goes down by at most ~1 cm (to keep the planted foot
    within the leg's reach) and never up; the feet keep their world
    rotation, and the knees bend the same way as without the lock."""
    import sys as _sys

    _sys.path.insert(0, str(ROOT / "bench"))
    from bench_foot_lock import ankle_paths, scaled_mixamo

    from core.trackers import track_take
    from orient_addon import footlock

    take = read_take(WALK)
    prob = track_take(take, tracker).contact_prob
    names = list(take.body.point_names)
    posture = take.body.fk(take.segment_quat())
    out = {}
    for lock in (False, True):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        rig = scaled_mixamo(bpy, take.body, 0.9, "mixamo")
        r = importer.import_take(bpy.context, str(WALK), target=rig, frame_rate_mode="TAKE", key_contacts=False,
                                 foot_lock=lock, tracker=tracker)
        m = importer.target_bone_map(rig)
        bones = [m[f"{s}_{side}"] for side in "lr" for s in ("thigh", "shank", "foot")]
        k = float(r.action["orient_retarget_scale"])
        heads = ankle_paths(bpy, rig, bones, r.frames[::2])
        rots = {}
        sc = bpy.context.scene
        for f in r.frames[::40]:
            sc.frame_set(int(f))
            rots[int(f)] = world_pose(rig, [m["foot_l"], m["foot_r"]])
        skate = []
        for side in "lr":
            c = footlock.contact_mask(prob, names, side)[::2]
            idx = [names.index(p) for p in footlock.FOOT_POINTS[side]]
            rel = (posture[:, idx] - posture[:, names.index(f"joint:foot_{side}")][:, None])[::2]
            pts = heads[m[f"foot_{side}"]][:, None] + k * rel
            anchor = np.argmax(prob[::2][:, idx], axis=1)
            skate.append(footlock.anchor_skate(pts, anchor, c, take.rate / 2)[1])
        out[lock] = (skate, heads, rots, m)
    before, after = np.mean(out[False][0]), np.mean(out[True][0])
    print(f"foot skate on the 0.9x Mixamo rig: {100 * before:.1f} cm/s -> {100 * after:.2f} cm/s")
    assert before > 0.05 and after < 0.01
    hips_free, hips_locked = out[False][1][out[False][3]["thigh_l"]], out[True][1][out[True][3]["thigh_l"]]
    drop = hips_free[:, 2] - hips_locked[:, 2]
    print(f"pelvis drop: max {1000 * drop.max():.1f} mm")
    assert drop.min() > -1e-4 and drop.max() < 0.015
    assert np.abs(hips_free[:, :2] - hips_locked[:, :2]).max() < 1e-4
    m = out[True][3]
    for f, pose in out[True][2].items():
        for b in (m["foot_l"], m["foot_r"]):
            assert angle_deg(pose[b][0], out[False][2][f][b][0]) < 0.05
    for side in "lr":
        axes = []
        for lock in (False, True):
            h = out[lock][1]
            hip, knee, ankle = h[m[f"thigh_{side}"]], h[m[f"shank_{side}"]], h[m[f"foot_{side}"]]
            axes.append(np.cross(knee - hip, ankle - knee))
        bent = np.linalg.norm(axes[0], axis=1) > 0.02 * 0.2
        same = np.einsum("ni,ni->n", axes[0][bent], axes[1][bent]) > 0
        assert same.mean() > 0.98, same.mean()

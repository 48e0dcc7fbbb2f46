"""orient_addon.keying on the real bpy wheel: what Blender evaluates after
keying must be the motion we keyed.

Truth here is independent of the keying maths: Blender's own depsgraph
evaluation of the pose (pose-bone world matrices after ``frame_set``) is
compared with the segment orientations and pelvis path we fed in.
"""

import threading

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="needs the bpy wheel (pip install bpy==5.0.1)")

from core import quat as Q  # noqa: E402
from core.body import N_SEGMENTS, SEGMENTS, SEGMENT_INDEX, BodyModel  # noqa: E402
from core.take import MAX_BRIDGED_GAP, Take  # noqa: E402
from core.takefile import read_take  # noqa: E402
from orient_addon import armature, bonemap, importer, keying, live  # noqa: E402

pytestmark = pytest.mark.blender


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


def smooth_motion(n, seed=0):
    rng = np.random.default_rng(seed)
    rv = np.cumsum(rng.normal(size=(n, N_SEGMENTS, 3)) * 0.04, axis=0)
    seg = Q.from_rotvec(rv)
    pel = np.cumsum(rng.normal(size=(n, 3)) * 0.01, axis=0) + [0.3, -0.2, 1.0]
    return seg, pel


def world_delta(obj_eval, rest_obj, bone):
    """The bone's world rotation away from its world rest, (w,x,y,z)."""
    pb = obj_eval.pose.bones[bone]
    posed = (obj_eval.matrix_world @ pb.matrix).to_quaternion()
    rest = (rest_obj.matrix_world @ rest_obj.data.bones[bone].matrix_local).to_quaternion()
    d = posed @ rest.inverted()
    return np.array([d.w, d.x, d.y, d.z])


def evaluate(obj, frame):
    bpy.context.scene.frame_set(frame)
    dg = bpy.context.evaluated_depsgraph_get()
    return obj.evaluated_get(dg)


def test_builtin_armature_follows_segments_and_path():
    n = 300
    seg, pel = smooth_motion(n)
    ob = armature.create_body_armature(bpy.context)
    ob.location = (1.0, 2.0, 0.5)
    ob.rotation_euler = (0.0, 0.0, 0.7)  # a moved, turned armature object
    bpy.context.view_layer.update()
    frames = 1 + np.arange(n)
    act = keying.key_motion(ob, frames, seg, pel, bonemap.PRESETS["BUILTIN"], "walk_01")
    assert act.name == "walk_01"
    ad = ob.animation_data
    assert ad.action == act
    if hasattr(act, "slots"):
        assert ad.action_slot is not None and ad.action_slot == act.slots[0]
        bag = act.layers[0].strips[0].channelbag(act.slots[0])
        fcurves = bag.fcurves
    else:
        fcurves = act.fcurves
    assert len(fcurves) == 15 * 4 + 3
    assert all(len(fc.keyframe_points) == n for fc in fcurves)
    assert tuple(act.frame_range) == (1.0, float(n))
    worst_deg, worst_m = 0.0, 0.0
    for f in (1, 2, 77, 150, 299, 300):
        ev = evaluate(ob, f)
        for s, name in enumerate(SEGMENTS):
            d = world_delta(ev, ob, name)
            worst_deg = max(worst_deg, float(np.degrees(Q.angle_between(d, seg[f - 1, s]))))
        head = np.array(ev.matrix_world @ ev.pose.bones["pelvis"].head)
        worst_m = max(worst_m, float(np.linalg.norm(head - pel[f - 1])))
    assert worst_deg < 0.1
    assert worst_m < 1e-4
    # the root bone is the pelvis and the only root
    roots = [b.name for b in ob.data.bones if b.parent is None]
    assert roots == ["pelvis"]


def build_foreign_rig(prefix="mixamorig:"):
    """A Mixamo-named rig with odd bone rolls, extra unmapped bones (spine
    between hips and chest, neck, toes) and bones pointing other ways."""
    arm = bpy.data.armatures.new("Foreign")
    ob = bpy.data.objects.new("Foreign", arm)
    bpy.context.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    eb = arm.edit_bones
    rng = np.random.default_rng(5)

    def bone(name, head, tail, parent=None):
        b = eb.new(prefix + name)
        b.head, b.tail = head, tail
        b.roll = float(rng.uniform(-np.pi, np.pi))
        if parent:
            b.parent = eb[prefix + parent]
        return b

    bone("Hips", (0, 0, 1.0), (0, 0.05, 1.1))
    bone("Spine", (0, 0, 1.1), (0, 0, 1.2), "Hips")
    bone("Spine1", (0, 0, 1.2), (0, 0, 1.35), "Spine")
    bone("Neck", (0, 0, 1.45), (0, 0, 1.55), "Spine1")
    bone("Head", (0, 0, 1.55), (0, -0.05, 1.75), "Neck")
    for side, sx in (("Left", 1), ("Right", -1)):
        bone(f"{side}Shoulder", (sx * 0.05, 0, 1.4), (sx * 0.15, 0, 1.4), "Spine1")
        bone(f"{side}Arm", (sx * 0.15, 0, 1.4), (sx * 0.4, -0.1, 1.2), f"{side}Shoulder")  # A-pose-ish
        bone(f"{side}ForeArm", (sx * 0.4, -0.1, 1.2), (sx * 0.6, -0.2, 1.0), f"{side}Arm")
        bone(f"{side}Hand", (sx * 0.6, -0.2, 1.0), (sx * 0.65, -0.25, 0.95), f"{side}ForeArm")
        bone(f"{side}UpLeg", (sx * 0.1, 0, 0.95), (sx * 0.1, 0, 0.5), "Hips")
        bone(f"{side}Leg", (sx * 0.1, 0, 0.5), (sx * 0.1, 0.02, 0.08), f"{side}UpLeg")
        bone(f"{side}Foot", (sx * 0.1, 0.02, 0.08), (sx * 0.1, -0.12, 0.02), f"{side}Leg")
        bone(f"{side}ToeBase", (sx * 0.1, -0.12, 0.02), (sx * 0.1, -0.2, 0.02), f"{side}Foot")
    bpy.ops.object.mode_set(mode="OBJECT")
    return ob


def test_foreign_rig_autodetect_and_unmapped_intermediates():
    ob = build_foreign_rig()
    pid, bmap, score = bonemap.detect([b.name for b in ob.data.bones])
    assert pid == "MIXAMO" and score == 15
    n = 120
    seg, pel = smooth_motion(n, seed=3)
    keying.key_motion(ob, 1 + np.arange(n), seg, pel, bmap, "foreign")
    worst = 0.0
    for f in (1, 60, 120):
        ev = evaluate(ob, f)
        for s_name, bone in bmap.items():
            d = world_delta(ev, ob, bone)
            worst = max(worst, float(np.degrees(Q.angle_between(d, seg[f - 1, SEGMENT_INDEX[s_name]]))))
        # an unmapped bone (Spine) turns with its mapped ancestor (Hips)
        d_spine = world_delta(ev, ob, "mixamorig:Spine")
        assert np.degrees(Q.angle_between(d_spine, seg[f - 1, 0])) < 0.1
        head = np.array(ev.matrix_world @ ev.pose.bones["mixamorig:Hips"].head)
        assert np.linalg.norm(head - pel[f - 1]) < 1e-4
    assert worst < 0.1


def test_resample_to_scene_rate_analytic():
    """A constant-rate spin sampled at 64 Hz keyed onto a 24 fps scene: at
    scene frame f the pelvis must have turned ω·(f − 1)/24 exactly (linear
    key interpolation is exact at keys, and keys sit on scene frames)."""
    rate, dur, omega = 64.0, 2.0, 1.3  # rad/s about world Z
    t = np.arange(int(dur * rate) + 1) / rate
    seg = np.tile(Q.IDENTITY, (len(t), N_SEGMENTS, 1))
    seg[:, 0] = Q.from_axis_angle([0, 0, 1], omega * t)
    pel = np.stack([0.5 * t, np.zeros_like(t), np.full_like(t, 1.0)], axis=1)
    frames, times = keying.motion_frames(t, 24.0, 1.0, resample_to_scene=True)
    assert len(frames) == 49 and frames[-1] == 49
    q, p, _ = keying.resample(t, seg, pel, times)
    ob = armature.create_body_armature(bpy.context)
    keying.key_motion(ob, frames, q, p, bonemap.PRESETS["BUILTIN"], "spin")
    for f in (1, 13, 30, 49):
        ev = evaluate(ob, f)
        d = world_delta(ev, ob, "pelvis")
        want = Q.from_axis_angle([0, 0, 1], omega * (f - 1) / 24.0)
        assert np.degrees(Q.angle_between(d, want)) < 0.05
        head = np.array(ev.matrix_world @ ev.pose.bones["pelvis"].head)
        assert abs(head[0] - 0.5 * (f - 1) / 24.0) < 1e-5


def test_contacts_as_custom_properties_and_markers():
    n = 50
    seg, pel = smooth_motion(n)
    names = ["heel_l", "joint:shank_r"]
    prob = np.stack([np.linspace(0, 1, n), np.linspace(1, 0, n)], axis=1)
    ob = armature.create_body_armature(bpy.context)
    keying.key_motion(ob, 1 + np.arange(n), seg, pel, bonemap.PRESETS["BUILTIN"], "c",
                      contact_prob=prob, point_names=names)
    ev = evaluate(ob, 26)
    assert ev[keying.contact_key("heel_l")] == pytest.approx(prob[25, 0], abs=1e-6)
    assert ev[keying.contact_key("joint:shank_r")] == pytest.approx(prob[25, 1], abs=1e-6)
    anchor = np.r_[np.zeros(20, int), np.ones(30, int)]
    added = keying.add_contact_markers(bpy.context.scene, 1 + np.arange(n), anchor, names)
    assert added == 2
    marks = sorted((m.frame, m.name) for m in bpy.context.scene.timeline_markers)
    assert marks == [(1, "contact: heel_l"), (21, "contact: joint:shank_r")]


def test_two_takes_side_by_side_in_nla():
    seg, pel = smooth_motion(40)
    ob = armature.create_body_armature(bpy.context)
    a1 = keying.key_motion(ob, 1 + np.arange(40), seg, pel, bonemap.PRESETS["BUILTIN"], "take_a")
    a2 = keying.key_motion(ob, 1 + np.arange(40), seg[::-1], pel[::-1], bonemap.PRESETS["BUILTIN"], "take_b")
    assert ob.animation_data.action == a2
    stashed = {s.action.name for t in ob.animation_data.nla_tracks for s in t.strips}
    assert stashed == {"take_a", "take_b"}
    assert all(t.mute for t in ob.animation_data.nla_tracks)
    assert a1.users >= 1 and a2.users >= 1


def test_importer_retargets_onto_foreign_rig():
    """orient_addon.importer on a rig that is not Orient's (A-pose arms, odd
    rolls, extra bones): limbs point where the source segments point."""
    body = BodyModel.builtin()
    n = 128
    seg, _ = smooth_motion(n, seed=9)
    f = np.array([0.0, 0.0, 9.80665])  # standing still: specific force = −g
    acc = np.tile(f, (n, 1))
    take = Take(64.0, np.arange(n), seg, np.ones((n, N_SEGMENTS), bool), acc, np.ones(n, bool), body)
    ob = build_foreign_rig()
    bpy.context.scene.render.fps = 64
    res = importer.import_take(bpy.context, "/takes/mem_walk.otake", take=take, target=ob,
                               frame_rate_mode="TAKE")
    assert res.action.name == "mem_walk" and res.n_frames == n
    rest_dirs = {"thigh_l": (0, 0, -1), "forearm_r": (-1, 0, 0), "upperarm_l": (1, 0, 0)}
    bone = {"thigh_l": "mixamorig:LeftUpLeg", "forearm_r": "mixamorig:RightForeArm",
            "upperarm_l": "mixamorig:LeftArm"}
    worst = 0.0
    for fr in (1, 64, 128):
        ev = evaluate(ob, fr)
        for s, d0 in rest_dirs.items():
            pb = ev.pose.bones[bone[s]]
            v = np.array(ev.matrix_world @ pb.tail) - np.array(ev.matrix_world @ pb.head)
            want = Q.rotate(seg[fr - 1, SEGMENT_INDEX[s]], np.array(d0, float))
            cos = np.dot(v, want) / np.linalg.norm(v)
            worst = max(worst, float(np.degrees(np.arccos(np.clip(cos, -1, 1)))))
    assert worst < 2.0, worst


def test_users_own_action_is_stashed_not_lost():
    ob = armature.create_body_armature(bpy.context)
    ob.pose.bones["chest"].rotation_quaternion = (0.9, 0.1, 0.0, 0.0)
    ob.pose.bones["chest"].keyframe_insert("rotation_quaternion", frame=1)
    mine = ob.animation_data.action
    seg, pel = smooth_motion(20)
    keying.key_motion(ob, 1 + np.arange(20), seg, pel, bonemap.PRESETS["BUILTIN"], "take")
    assert ob.animation_data.action.name == "take"
    stashed = [s.action for t in ob.animation_data.nla_tracks for s in t.strips]
    assert mine in stashed and mine.users >= 1


def test_live_session_tick_and_recording_failure(tmp_path):
    """LiveSession without threads or network: process() frames as the
    reader thread would, tick() as the timer would.  The pose is the newest
    frame's; a recording that fails (frame counter going backwards) stops
    with a message while the preview goes on."""
    body = BodyModel.builtin()
    n = 40
    seg, _ = smooth_motion(n, seed=4)
    acc = np.tile([0.0, 0.0, 9.80665], (n, 1))
    take = Take(64.0, np.arange(n), seg, np.ones((n, N_SEGMENTS), bool), acc, np.ones(n, bool), body)
    ob = armature.create_body_armature(bpy.context, body)
    solver = keying.BoneSolver(ob, bonemap.PRESETS["BUILTIN"], body.rest_quat)
    src = live.TakeReplaySource(take, realtime=False)
    sess = live.LiveSession(src, body, 64.0, solver, tracker=None)
    path = tmp_path / "rec.otake"
    sess.start_recording(str(path))
    for _ in range(30):
        for fr in src.read():
            sess.process(fr)
    assert sess.tick() == 30  # drained everything, applied the newest
    ev = evaluate(ob, bpy.context.scene.frame_current)
    d = world_delta(ev, ob, "forearm_l")
    assert np.degrees(Q.angle_between(d, seg[29, SEGMENT_INDEX["forearm_l"]])) < 0.01
    sess.process(live.LiveFrame(5, seg[5], np.ones(N_SEGMENTS, bool), acc[5], True))  # counter backwards
    assert sess.writer is None and "recording stopped" in sess.record_error
    for fr in src.read():
        sess.process(fr)
    assert sess.tick() == 2 and sess.last_frame_index == 30  # preview goes on
    back = read_take(str(path))
    assert back.n_frames == 30 and np.array_equal(back.frame_index, np.arange(30))


# ------------------------------------------------------------------ live path

SACRUM = Q.from_matrix(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))


def still_t_pose_take(seconds, mount, heading=0.4, rate=64.0):
    """The performer standing still in the T-pose, facing ``heading`` (rad
    about +Z): the built-in body rests in a T-pose with every segment frame
    on the world axes, so each segment is that yaw; devices read
    ``q_seg ⊗ q_mount``."""
    body = BodyModel.builtin()
    n = int(seconds * rate)
    seg = np.tile(Q.from_axis_angle([0, 0, 1], heading), (n, N_SEGMENTS, 1))
    acc = np.tile([0.0, 0.0, 9.80665], (n, 1))
    acc = Q.rotate_inv(Q.mul(seg[:, 0], mount[0]), acc)  # specific force in the pelvis sensor's frame
    return Take(rate, np.arange(n), Q.mul(seg, mount[None]), np.ones((n, N_SEGMENTS), bool), acc,
                np.ones(n, bool), body)


def wait_for(cond, timeout=10.0):
    import time

    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_live_frame_signals_equal_take_batch():
    """live's per-frame segments, posture and pelvis acceleration equal
    Take.segment_quat()/posture()/pelvis_acc_world() on the same take, also
    with missing accelerometer samples and a calibration — except where the
    batch path bridges a short dropout (core.take.MAX_BRIDGED_GAP: it can
    look ahead): there live holds the last valid sample, batch interpolates
    between its neighbours, and before the first sample live has zero,
    batch the first sample."""
    rng = np.random.default_rng(11)
    body = BodyModel.builtin()
    n = 96
    seg, _ = smooth_motion(n, seed=6)
    mount = Q.positive_w(Q.normalize(rng.normal(size=(N_SEGMENTS, 4))))
    acc = rng.normal(size=(n, 3)) * 3.0
    acc_valid = rng.random(n) > 0.2
    acc_valid[0] = False  # nothing to hold yet: zero
    take = Take(64.0, np.arange(n), Q.mul(seg, mount[None]), np.ones((n, N_SEGMENTS), bool), acc, acc_valid,
                body, calibration={"mount": mount})
    sig = live.FrameSignals(body, mount)
    s_live = np.stack([sig.segments(take.quat[i]) for i in range(n)])
    a_live = np.stack([sig.pelvis_acc_world(take.quat[i], take.acc[i], take.acc_valid[i]).copy()
                       for i in range(n)])
    p_live = np.stack([sig.posture(s_live[i]) for i in range(n)])
    s_take = take.segment_quat()
    sign = np.sign(np.sum(s_live * s_take, axis=-1, keepdims=True))  # q and −q: the same rotation
    assert np.abs(s_live - sign * s_take).max() < 1e-12
    assert np.abs(p_live - take.posture()).max() < 1e-12
    a_take = take.pelvis_acc_world()
    # batch's bridged rows, by hand: an invalid row with valid rows on both
    # sides at most MAX_BRIDGED_GAP · rate rows apart (no TDMA gaps here)
    max_gap = int(round(MAX_BRIDGED_GAP * 64.0))
    ok = np.flatnonzero(acc_valid)
    bridged = np.zeros(n, bool)
    expect = a_live.copy()
    for p0, p1 in zip(ok[:-1], ok[1:]):
        if 1 < p1 - p0 <= max_gap + 1:
            for k in range(p0 + 1, p1):
                bridged[k] = True
                u = (k - p0) / (p1 - p0)
                expect[k] = (1 - u) * a_live[p0] + u * a_live[p1]
    assert bridged.sum() > 5 and not bridged.all()
    expect[:ok[0]] = a_live[ok[0]]                                    # a short run before the first sample: batch takes it
    np.testing.assert_allclose(a_take, expect, atol=1e-12)            # equal where not bridged, interpolated where
    held = np.maximum.accumulate(np.where(acc_valid, np.arange(n), 0))
    np.testing.assert_array_equal(a_live[bridged], a_live[held[bridged]])  # live holds
    assert np.all(a_live[0] == 0.0) and np.abs(a_live[~acc_valid][1:]).max() > 0  # held, not zeroed


def test_live_frame_signals_a_unit_not_heard_yet_holds_its_rest_pose():
    """Live preview: until the chest and head units are first heard their
    segments hold the rest pose relative to the parent (the chest: the
    pelvis's orientation, rest poses being the identity here; the head:
    the chest's), as the batch Take does over a leading silence longer
    than MAX_BRIDGED_GAP — not the identity stored for them."""
    body = BodyModel.builtin()
    n = 40
    seg, _ = smooth_motion(n, seed=7)
    rng = np.random.default_rng(3)
    mount = Q.positive_w(Q.normalize(rng.normal(size=(N_SEGMENTS, 4))))
    valid = np.ones((n, N_SEGMENTS), bool)
    chest, head = SEGMENT_INDEX["chest"], SEGMENT_INDEX["head"]
    valid[:20, [chest, head]] = False
    quat = Q.mul(seg, mount[None])
    quat[:20, [chest, head]] = Q.IDENTITY                        # what the capture stores before a unit's first sample
    take = Take(64.0, np.arange(n), quat, valid, np.zeros((n, 3)), np.ones(n, bool), body, calibration={"mount": mount})
    sig = live.FrameSignals(body, mount)
    s_live = np.stack([sig.segments(quat[i], valid[i]) for i in range(n)])
    deg = lambda a, b: np.degrees(Q.angle_between(a, b))  # noqa: E731
    assert deg(s_live[:20, chest], seg[:20, SEGMENT_INDEX["pelvis"]]).max() < 1e-4
    assert deg(s_live[:20, head], seg[:20, SEGMENT_INDEX["pelvis"]]).max() < 1e-4
    assert deg(s_live[20:, [chest, head]], seg[20:, [chest, head]]).max() < 1e-4
    assert deg(s_live, take.segment_quat()).max() < 1e-4


def test_live_calibration_requested_again_mid_window():
    """Calibrate clicked repeatedly while frames flow through the reader
    thread: the reader survives, the result is the newest request's (its
    pose, a window that starts after the request) and the mounts are the
    true ones."""
    rng = np.random.default_rng(12)
    mount = Q.positive_w(Q.normalize(rng.normal(size=(N_SEGMENTS, 4))))
    mount[0] = Q.mul(SACRUM, Q.from_axis_angle([0, 0, 1], 0.3))  # pelvis unit on the sacrum
    take = still_t_pose_take(30.0, mount)
    sess = live.LiveSession(live.TakeReplaySource(take, realtime=True), take.body, take.rate, None,
                            tracker="contact")
    sess.start(timers=False)
    try:
        sess.start_calibration("N", 2.0)  # would be rejected: the performer is in a T-pose
        assert wait_for(lambda: sess.last_processed is not None and sess.last_processed > 10)
        fi0 = None
        for _ in range(25):  # a burst of clicks, each mid-window of the one before
            fi0 = sess.last_processed
            sess.start_calibration("T", 0.25)
            wait_for(lambda: False, timeout=0.004)
        assert wait_for(lambda: sess.calib_result is not None)
        cal = sess.calib_result
        assert sess.error is None and sess.running
        assert isinstance(cal, dict), cal
        assert cal["method"] == "T-pose"
        assert cal["window_frames"][0] > fi0 and cal["window_frames"][1] - cal["window_frames"][0] == 15
        assert np.degrees(Q.angle_between(cal["mount"], mount)).max() < 0.01
        assert sess.calibration is cal
    finally:
        sess.stop()
    assert not sess.running


class _FlushFailsWriter:
    def __init__(self):
        self.appended = 0
        self.aborted = None

    def append(self, *a):
        self.appended += 1

    def flush(self):
        raise OSError(28, "No space left on device")

    def close(self, aborted=False):
        self.aborted = aborted


def test_live_final_flush_failure_reported():
    """The reader's last flush fails (disk full): the thread still ends
    cleanly, the error is in record_error, the writer is abort-closed."""
    take = still_t_pose_take(0.5, np.tile(Q.IDENTITY, (N_SEGMENTS, 1)))
    sess = live.LiveSession(live.TakeReplaySource(take, realtime=False), take.body, take.rate, None, tracker=None)
    w = _FlushFailsWriter()
    sess.writer, sess.record_path = w, "/nowhere/full.otake"
    sess.start(timers=False)
    sess._thread.join(5.0)
    assert not sess.running
    assert sess.status["state"] == "ended" and sess.error is None
    assert w.appended == take.n_frames
    assert "No space left on device" in sess.record_error and w.aborted is True
    assert sess.writer is None
    assert sess.stop()


class _BlockingSource:
    """``n_before`` frames, then a read that blocks until ``release`` is
    set (a port stuck in read)."""

    def __init__(self, take, n_before):
        self.inner = live.TakeReplaySource(take, realtime=False)
        self.n_before = n_before
        self.blocked, self.release = threading.Event(), threading.Event()
        self.closed_by = None

    def read(self, timeout=0.05):
        if self.inner.k >= self.n_before:
            self.blocked.set()
            self.release.wait()
            return []
        return self.inner.read(timeout)

    def close(self):
        self.closed_by = threading.current_thread().name


def test_live_stop_closes_source_only_after_reader_exits(tmp_path):
    take = still_t_pose_take(20.0, np.tile(Q.IDENTITY, (N_SEGMENTS, 1)))
    src = _BlockingSource(take, 50)
    sess = live.LiveSession(src, take.body, take.rate, None, tracker=None)
    path = tmp_path / "stuck.otake"
    sess.start_recording(str(path))
    sess.start(timers=False)
    assert src.blocked.wait(5.0) and sess.stats.frames == 50
    assert sess.stop(timeout=0.2) is False  # the reader is stuck in read
    assert sess.status["state"] == "stopping" and src.closed_by is None  # source left to the reader
    back = read_take(str(path))  # the take is complete on disk already
    assert "recovered" not in back.header and back.n_frames == sess.stats.frames
    src.release.set()
    sess._thread.join(5.0)
    assert not sess.running and src.closed_by == "orient-live-reader"


@pytest.mark.parametrize("how", ["disable", "revert"])
def test_live_take_complete_when_addon_disabled_or_file_reverted(tmp_path, how):
    """Disabling the add-on (unregister) or reverting the .blend
    mid-recording stops the capture and leaves a complete take on disk."""
    import orient_addon

    orient_addon.register()
    registered = True
    try:
        if how == "revert":
            blend = tmp_path / "scene.blend"
            bpy.ops.wm.save_as_mainfile(filepath=str(blend))
        take = still_t_pose_take(30.0, np.tile(Q.IDENTITY, (N_SEGMENTS, 1)))
        sess = live.LiveSession(live.TakeReplaySource(take, realtime=True), take.body, take.rate, None,
                                tracker="contact")
        live.set_current(sess)
        path = tmp_path / "live.otake"
        sess.start_recording(str(path))
        sess.start(timers=False)
        assert wait_for(lambda: sess.stats.frames >= 20)
        if how == "disable":
            orient_addon.unregister()
            registered = False
        else:
            bpy.ops.wm.revert_mainfile()
        assert live.current() is None and not sess.running and sess.writer is None
        back = read_take(str(path))
        assert "recovered" not in back.header and not back.header.get("aborted")
        assert back.n_frames >= 20 and back.n_frames == sess.stats.frames
        assert np.array_equal(back.frame_index, np.arange(back.n_frames))
        assert np.degrees(Q.angle_between(back.quat, take.quat[:back.n_frames])).max() < 0.05  # int16 on disk
    finally:
        live.set_current(None)
        if registered:
            orient_addon.unregister()


def test_local_float32_quat_helpers_equal_core_quat():
    """keying keeps float32 variants of conj(a) ⊗ b and make_continuous for
    speed; they must agree with core.quat."""
    rng = np.random.default_rng(13)
    a = Q.normalize(rng.normal(size=(200, 15, 4)))
    b = Q.normalize(rng.normal(size=(200, 15, 4)))
    got = keying._conj_mul(a.astype(np.float32), b.astype(np.float32))
    assert got.dtype == np.float32
    assert np.abs(got - Q.mul(Q.conj(a), b)).max() < 1e-6
    r = (a * np.where(rng.random((200, 15, 1)) < 0.5, -1.0, 1.0)).astype(np.float32)
    want = Q.make_continuous(r.astype(float), axis=0)
    out = keying._make_continuous_inplace(r)
    assert out is r and np.abs(r - want).max() < 1e-6


def test_connect_and_simulate_operators(tmp_path):
    """The Connect and Start Simulated Network operators (one shared body):
    user mistakes are one-line errors and leave no session; a take served
    over the simulated network previews live and Disconnect ends it."""
    import orient_addon
    from core.takefile import TakeWriter

    orient_addon.register()
    try:
        s = bpy.context.scene.orient
        s.port = ""
        with pytest.raises(RuntimeError, match="serial port"):
            bpy.ops.orient.connect()
        s.port = str(tmp_path / "no_such_port")
        with pytest.raises(RuntimeError, match="no_such_port"):
            bpy.ops.orient.connect()
        assert live.current() is None
        take = still_t_pose_take(4.0, np.tile(Q.IDENTITY, (N_SEGMENTS, 1)))
        path = tmp_path / "served.otake"
        with TakeWriter(str(path), take.body, take.rate) as w:
            w.append(take.frame_index, take.quat, take.valid, take.acc, take.acc_valid)
        s.sim_take_path = str(path)
        s.target = None
        with pytest.raises(RuntimeError, match="target armature"):
            bpy.ops.orient.simulate()
        assert live.current() is None
        s.sim_take_path = str(tmp_path / "missing.otake")
        with pytest.raises(RuntimeError, match="missing.otake"):
            bpy.ops.orient.simulate()
        s.sim_take_path = str(path)
        s.target = armature.create_body_armature(bpy.context)
        assert bpy.ops.orient.simulate() == {"FINISHED"}
        sess = live.current()
        assert sess is not None and sess.running
        assert wait_for(lambda: sess.stats.frames >= 10)
        assert sess.tick() > 0 and sess.last_frame_index is not None
        assert bpy.ops.orient.disconnect() == {"FINISHED"}
        assert live.current() is None and not sess.running
    finally:
        live.set_current(None)
        orient_addon.unregister()


def test_live_body_tracker_preview_equals_bake_of_recorded_take(tmp_path):
    """The add-on's live preview with the ``body`` tracker on a take
    with every unit's accelerometer, served losslessly over the simulated
    network and recorded by the session: the preview's pelvis path equals
    ``track_take(recorded, "body")`` (what Bake computes) within 1e-6 m —
    the preview feeds every unit's acceleration to the tracker and the
    recording stores them (without either, the path is the pelvis alone's,
    which differs by more than 1 mm)."""
    import pathlib

    from core.trackers import track_take

    path = pathlib.Path(__file__).resolve().parents[1] / "sample_data" / "walk.otake"
    served = read_take(str(path))
    assert served.unit_acc is not None
    src, take = live.open_simulated_source(str(path), speed=4.0, loop=False)
    sess = live.LiveSession(src, take.body, src.rate, None, tracker="body", calibration=take.calibration,
                            queue_size=1 << 16)
    assert sess.tracker_name == "body"
    rec = tmp_path / "rec.otake"
    sess.start_recording(str(rec))
    sess.start(timers=False)
    try:
        assert wait_for(lambda: sess.stats.frames >= served.n_frames, timeout=60.0)
    finally:
        sess.stop()
    items = []
    while not sess.queue.empty():
        items.append(sess.queue.get_nowait())
    assert sess.dropped == 0 and len(items) == served.n_frames
    fi = np.array([it[0] for it in items])
    pos = np.stack([it[2] for it in items])
    got = read_take(str(rec))
    assert got.unit_acc is not None and got.valid.all() and got.unit_acc_valid.all()
    np.testing.assert_array_equal(fi, got.frame_index)
    ref = track_take(got, "body")
    np.testing.assert_allclose(pos, ref.pos, atol=1e-6, rtol=0)
    got.unit_acc = None
    alone = track_take(got, "body")
    assert np.abs(alone.pos - ref.pos).max() > 1e-3


def test_tracker_menu_labels_follow_the_default_tracker():
    """The tracker menu lists the default first, labelled "(default)", and
    no other tracker says so."""
    from core.trackers import DEFAULT_TRACKER, TRACKERS
    from orient_addon import props

    items = props._tracker_items(None, None)
    assert [it[0] for it in items][0] == DEFAULT_TRACKER and {it[0] for it in items} == set(TRACKERS)
    assert [it[0] for it in items if "(default)" in it[1]] == [DEFAULT_TRACKER]
    assert all(n in props.TRACKER_LABELS for n in TRACKERS)

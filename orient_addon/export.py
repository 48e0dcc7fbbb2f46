"""FBX and BVH export with presets that game-engine importers expect.

Every choice is explained in ``docs/export-presets.md``; the short version:

=========  =======  =========  ===========  =====================================
preset     up/fwd   units      root node    for
=========  =======  =========  ===========  =====================================
unity      Y / -Z   metres     scale 1      Unity (Y-up; FBX All scaling, so the
                    (FBX m)                 root imports at scale 1, not 100)
unreal     Z / -Y   cm data    "root",      Unreal (cm, Z-up: the file is already
           front    (FBX cm)   scale 1, no  in UE's import axis system, so no
                               rotation     axis conversion and no 0.01/100 scale
                                            lands on the root bone)
mixamo     Y / -Z   cm data    "Armature",  Mixamo-style files (Y-up, cm) for
                    (FBX cm)   scale 1      pipelines built around Mixamo FBX
generic    Y / -Z   Blender    Blender's    DCC interchange with Blender's own
                    defaults   defaults     defaults (round-trips into Blender)
=========  =======  =========  ===========  =====================================

All presets: no leaf bones, no keyframe simplification, every bone baked on
every frame, only the take's Action (not the NLA stash), keys forced at the
first and last frame, bone axes Y/X (Blender's, which its importer and the
engines' importers read back without re-orientation).

Animation is written by the fast path (:func:`export_fbx` ``fast=True``):
Blender's exporter writes the file from two frames and every frame's curves
are filled in from the Action with numpy, after checking the two frames
against the exporter's own values; anything the fast path cannot reproduce
falls back to the exporter's frame-by-frame bake.

The centimetre presets scale the armature data and its location keys by
100 and set the scene's unit scale to 0.01 for the duration of the export
(the same recipe as Epic's Send to Unreal "automatically scale bones"),
then restore everything: the bone data in the file is in centimetres and
the root carries no scale.  Blender's exporter on its own only ever puts
unit scale on the root node or in ``UnitScaleFactor``.
"""

from __future__ import annotations

import contextlib
import os

#: FBX export presets: exporter keyword arguments plus Orient's own keys
#: (``_centimetres``: bake a ×100 into the data; ``_root_name``: name of the
#: FBX root node, i.e. the armature object during export).
COMMON = dict(
    object_types={"ARMATURE", "MESH"},
    use_selection=True,
    add_leaf_bones=False,
    primary_bone_axis="Y",
    secondary_bone_axis="X",
    armature_nodetype="NULL",
    use_armature_deform_only=False,
    bake_anim=True,
    bake_anim_use_all_bones=True,
    bake_anim_use_nla_strips=False,
    bake_anim_use_all_actions=False,
    bake_anim_force_startend_keying=True,
    bake_anim_step=1.0,
    bake_anim_simplify_factor=0.0,
    use_custom_props=False,
    bake_space_transform=False,
    path_mode="AUTO",
)

PRESETS = {
    "unity": dict(COMMON, axis_forward="-Z", axis_up="Y", global_scale=1.0, apply_unit_scale=True,
                  apply_scale_options="FBX_SCALE_ALL", _centimetres=False, _root_name=None),
    "unreal": dict(COMMON, axis_forward="Y", axis_up="Z", global_scale=1.0, apply_unit_scale=True,
                   apply_scale_options="FBX_SCALE_NONE", _centimetres=True, _root_name="root"),
    "mixamo": dict(COMMON, axis_forward="-Z", axis_up="Y", global_scale=1.0, apply_unit_scale=True,
                   apply_scale_options="FBX_SCALE_NONE", _centimetres=True, _root_name="Armature"),
    "generic": dict(COMMON, axis_forward="-Z", axis_up="Y", global_scale=1.0, apply_unit_scale=True,
                    apply_scale_options="FBX_SCALE_NONE", _centimetres=False, _root_name=None),
}
PRESET_NAMES = tuple(PRESETS)

#: What each preset's FBX file should declare (checked by the tests by
#: parsing the written file): UnitScaleFactor (cm per file unit), up axis
#: (0=X 1=Y 2=Z) and sign, front axis and sign, root node scale.
EXPECTED_FILE = {
    "unity": dict(unit=100.0, up=(1, 1), front=(2, 1), root_scale=1.0),
    "unreal": dict(unit=1.0, up=(2, 1), front=(1, -1), root_scale=1.0),
    "mixamo": dict(unit=1.0, up=(1, 1), front=(2, 1), root_scale=1.0),
    "generic": dict(unit=1.0, up=(1, 1), front=(2, 1), root_scale=100.0),
}


def _ensure_fbx():
    import addon_utils

    for mod in ("io_scene_fbx", "io_anim_bvh"):
        addon_utils.enable(mod, default_set=False)


def _action_fcurves(obj):
    """F-curves of the object's active Action (slotted on 4.4+)."""
    ad = obj.animation_data
    if ad is None or ad.action is None:
        return []
    act = ad.action
    slot = getattr(ad, "action_slot", None)
    if slot is not None:
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(act, slot)
        return list(bag.fcurves) if bag is not None else []
    return list(getattr(act, "fcurves", []))


@contextlib.contextmanager
def _selected_only(context, obj):
    view_layer = context.view_layer
    prev_active = view_layer.objects.active
    prev_sel = [o for o in context.scene.objects if o.select_get()]
    for o in prev_sel:
        o.select_set(False)
    obj.select_set(True)
    for child in obj.children:
        if child.type == "MESH":
            child.select_set(True)
    view_layer.objects.active = obj
    try:
        yield
    finally:
        for o in context.scene.objects:
            o.select_set(False)
        for o in prev_sel:
            if o.name in context.scene.objects:
                o.select_set(True)
        view_layer.objects.active = prev_active


@contextlib.contextmanager
def centimetre_rig(context, obj, factor=100.0):
    """Temporarily express ``obj`` in centimetres: armature data and child
    meshes ×``factor``, every ``location`` key of its Action ×``factor``, the
    object's own translation ×``factor``, scene unit scale ÷``factor``.  The
    world-space result is unchanged in metres; restored on exit."""
    from mathutils import Matrix

    scene = context.scene
    units = scene.unit_settings
    saved_units = (units.system, units.scale_length)
    S = Matrix.Scale(factor, 4)
    Si = Matrix.Scale(1.0 / factor, 4)
    meshes = [c for c in obj.children if c.type == "MESH"]
    fcurves = [fc for fc in _action_fcurves(obj) if fc.data_path.endswith("location")]
    import numpy as np

    saved_co = []
    for fc in fcurves:
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        saved_co.append(co.copy())
        co[1::2] *= factor
        fc.keyframe_points.foreach_set("co", co)
        fc.update()
    saved_loc = obj.location.copy()
    saved_children = [(m, m.matrix_parent_inverse.copy(), m.matrix_basis.copy()) for m in meshes]
    obj.data.transform(S)
    for m, mpi, mb in saved_children:
        m.data.transform(S)
        m.matrix_parent_inverse = _scaled_translation(mpi, factor)
        m.matrix_basis = _scaled_translation(mb, factor)
    obj.location = saved_loc * factor
    units.system = "METRIC"
    units.scale_length = 1.0 / factor
    _refresh(context, obj, meshes)
    try:
        yield
    finally:
        units.system, units.scale_length = saved_units
        obj.location = saved_loc
        obj.data.transform(Si)
        for m, mpi, mb in saved_children:
            m.data.transform(Si)
            m.matrix_parent_inverse = mpi
            m.matrix_basis = mb
        for fc, co in zip(fcurves, saved_co):
            fc.keyframe_points.foreach_set("co", co)
            fc.update()
        _refresh(context, obj, meshes)


def _scaled_translation(m, factor):
    out = m.copy()
    out.translation = m.translation * factor
    return out


def _refresh(context, obj, meshes):
    """Tag edited data so the depsgraph (which the exporters read) sees it."""
    obj.data.update_tag()
    obj.update_tag(refresh={"OBJECT", "DATA", "TIME"})
    for m in meshes:
        m.data.update_tag()
    context.view_layer.update()
    context.scene.frame_set(context.scene.frame_current)


@contextlib.contextmanager
def _renamed(obj, name):
    if not name or obj.name == name:
        yield
        return
    import bpy

    old = obj.name
    other = bpy.data.objects.get(name)
    if other is not None:
        other.name = name + ".orient_tmp"
    obj.name = name
    try:
        yield
    finally:
        obj.name = old
        if other is not None:
            other.name = name


def root_node_name(obj, preset):
    """Name the armature node gets in the file (None: keep the object's).
    Unreal: ``root`` (it becomes the root bone, the Mannequin layout) unless
    the rig already has a bone called ``root`` — then ``Armature``, which
    Unreal drops, so the rig's own root bone is the root and no two nodes
    share a name."""
    name = PRESETS[preset]["_root_name"]
    if name and name in obj.data.bones:
        return "Armature"
    return name


def export_fbx(context, obj, path, preset="unity", frame_start=None, frame_end=None, fast=True, **overrides):
    """Export armature ``obj`` (and its child meshes) with its active
    Action to ``path`` using a preset (see :data:`PRESETS`).  Frame range:
    the scene's unless given.  Returns the path.

    ``fast`` (default): when the pose comes only from quaternion/location
    keys on every frame (what Orient's keying writes), Blender's exporter
    writes the file from two frames and every frame's curves are filled in
    from the Action with numpy — the same file structure, and the two
    exported frames are checked against the numpy values before anything
    is written.  Anything else (constraints, drivers, sparse keys, other
    rotation modes) falls back to the exporter's frame-by-frame bake;
    :data:`LAST_FBX_ANIMATION` says which path ran."""
    import bpy

    if preset not in PRESETS:
        from .compat import OrientInputError

        raise OrientInputError("--preset", None, "one of " + ", ".join(PRESET_NAMES), preset)
    _ensure_fbx()
    opts = {k: v for k, v in PRESETS[preset].items() if not k.startswith("_")}
    opts.update(overrides)
    scene = context.scene
    saved = (scene.frame_start, scene.frame_end)
    if frame_start is not None:
        scene.frame_start = int(frame_start)
    if frame_end is not None:
        scene.frame_end = int(frame_end)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    cm = centimetre_rig(context, obj) if PRESETS[preset]["_centimetres"] else contextlib.nullcontext()
    try:
        with _selected_only(context, obj), cm, _renamed(obj, root_node_name(obj, preset)):
            sel = [obj] + [c for c in obj.children if c.type == "MESH"]
            with context.temp_override(active_object=obj, object=obj, selected_objects=sel):
                global LAST_FBX_ANIMATION
                fs, fe = scene.frame_start, scene.frame_end
                LAST_FBX_ANIMATION = "baked"
                if fast and fe - fs >= 2 and opts.get("bake_anim", True) and opts.get("bake_anim_step", 1.0) == 1.0:
                    try:
                        _fast_animation(context, obj, path, opts, fs, fe)
                        LAST_FBX_ANIMATION = "fast"
                    except _NotFast as exc:
                        LAST_FBX_ANIMATION = f"baked ({exc})"
                    finally:
                        scene.frame_start, scene.frame_end = fs, fe
                if not LAST_FBX_ANIMATION.startswith("fast"):
                    bpy.ops.export_scene.fbx(filepath=os.fspath(path), **opts)
    finally:
        scene.frame_start, scene.frame_end = saved
    return path


@contextlib.contextmanager
def y_up_rig(context, obj):
    """Temporarily turn the armature data −90° about X (Blender's Z-up,
    facing −Y → BVH's customary Y-up, facing +Z).  Pose keys are relative
    to the rest bones, so the whole animation turns with the data; nothing
    else changes.  Blender's BVH exporter writes armature space, so this is
    what makes its file Y-up; restored on exit."""
    from mathutils import Matrix

    R = Matrix.Rotation(-1.5707963267948966, 4, "X")
    obj.data.transform(R)
    _refresh(context, obj, [])
    try:
        yield
    finally:
        obj.data.transform(R.inverted())
        _refresh(context, obj, [])


def export_bvh(context, obj, path, frame_start=None, frame_end=None, global_scale=1.0, y_up=True):
    """Export armature ``obj``'s animation as BVH with Blender's exporter.

    ``y_up`` (default): the file is Y-up with the performer facing +Z, the
    BVH convention (CMU, MotionBuilder) that Blender's BVH importer reads
    with its default axes; ``y_up=False`` writes Blender's Z-up armature
    space.  Metres × ``global_scale``; root translation only; rotations in
    each bone's native order.  Returns the path."""
    import bpy

    _ensure_fbx()
    scene = context.scene
    fs = int(scene.frame_start if frame_start is None else frame_start)
    fe = int(scene.frame_end if frame_end is None else frame_end)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    turn = y_up_rig(context, obj) if y_up else contextlib.nullcontext()
    with _selected_only(context, obj), turn:
        with context.temp_override(active_object=obj, object=obj, selected_objects=[obj]):
            bpy.ops.export_anim.bvh(filepath=os.fspath(path), frame_start=fs, frame_end=fe,
                                    global_scale=float(global_scale), rotate_mode="NATIVE",
                                    root_transform_only=True)
    return path


# ------------------------------------------------------- fast FBX animation
#: How the last :func:`export_fbx` wrote its animation: "fast" (curves from
#: the Action, see :func:`_fast_animation`) or "baked" (Blender's exporter
#: sampled every frame).
LAST_FBX_ANIMATION = None


class _NotFast(Exception):
    """The fast path does not apply (constraints, drivers, sparse keys...)."""


def _animated(idblock) -> bool:
    """``idblock`` (object, mesh, shape keys...) has animation data of its
    own: an Action, drivers or NLA tracks."""
    ad = getattr(idblock, "animation_data", None) if idblock is not None else None
    return ad is not None and (ad.action is not None or len(ad.drivers) > 0 or len(ad.nla_tracks) > 0)


def _other_animation(obj):
    """Why a node of the exported file may move other than through the
    armature Action's pose-bone keys — or "" if nothing does.  The fast
    path only checks such nodes on its two exported frames, so any of
    these sends the export to the normal bake: object-level F-curves in the
    Action (other than custom properties ``["..."]``, which are not
    exported), constraints on the object, animation on the armature data,
    on an ancestor, or on an exported child mesh (object, mesh data, shape
    keys) or constraints on it."""
    for fc in _action_fcurves(obj):
        if not fc.data_path.startswith(('pose.bones["', '["')):
            return f"object-level keys on {obj.name}: {fc.data_path}"
    if len(obj.constraints):
        return f"constraints on {obj.name}"
    if _animated(obj.data):
        return f"animation on the armature data {obj.data.name}"
    p = obj.parent
    while p is not None:
        if _animated(p) or len(p.constraints):
            return f"animated parent {p.name}"
        p = p.parent
    for c in obj.children:
        if c.type != "MESH":           # only meshes are exported (COMMON object_types)
            continue
        if _animated(c) or len(c.constraints) or _animated(c.data) or \
                _animated(getattr(c.data, "shape_keys", None)):
            return f"{c.name} has its own animation"
    return ""


def _pose_basis_arrays(obj, fs, fe):
    """Pose-bone basis matrices (N, B, 4, 4) on frames fs..fe from the
    active Action's keys, which must sit on every frame (the keying writes
    exactly that); bone order = ``obj.data.bones``.  Raises _NotFast when the
    pose depends on anything else (constraints, drivers, Euler/axis-angle
    keys, keys off the frames)."""
    import numpy as np
    from .compat import Q

    ad = obj.animation_data
    if ad is None or ad.action is None or len(getattr(ad, "drivers", ())) or any(
            len(pb.constraints) for pb in obj.pose.bones):
        raise _NotFast("constraints or drivers")
    other = _other_animation(obj)
    if other:
        raise _NotFast(other)
    if ad.nla_tracks and any(not t.mute for t in ad.nla_tracks):
        raise _NotFast("unmuted NLA tracks")
    frames = np.arange(fs, fe + 1, dtype=np.float64)
    n = len(frames)
    names = [b.name for b in obj.data.bones]
    idx = {nm: i for i, nm in enumerate(names)}
    rot = np.empty((n, len(names), 4))
    loc = np.empty((n, len(names), 3))
    scl = np.empty((n, len(names), 3))
    for i, pb in enumerate(obj.pose.bones):
        m = pb.matrix_basis
        t, r, s = m.decompose()
        rot[:, idx[pb.name]] = (r.w, r.x, r.y, r.z)
        loc[:, idx[pb.name]] = tuple(t)
        scl[:, idx[pb.name]] = tuple(s)
    for fc in _action_fcurves(obj):
        path = fc.data_path
        if not path.startswith('pose.bones["'):
            continue
        bone, _, prop = path[len('pose.bones["'):].partition('"].')
        if bone not in idx:
            continue
        if prop not in ("rotation_quaternion", "location", "scale") or fc.mute:
            raise _NotFast(f"keys on {path}")
        if prop == "rotation_quaternion" and obj.pose.bones[bone].rotation_mode != "QUATERNION":
            raise _NotFast("quaternion keys on a non-quaternion bone")
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)     # Blender's own type: a plain copy
        fc.keyframe_points.foreach_get("co", co)
        co = co.astype(np.float64)
        kf, kv = co[0::2], co[1::2]
        if len(fc.modifiers):
            raise _NotFast("F-curve modifiers")
        lo = np.searchsorted(kf, fs - 1e-4)
        if len(kf) < lo + n or not np.allclose(kf[lo:lo + n], frames, atol=1e-4):
            raise _NotFast(f"{path}: keys not on every frame {fs}..{fe}")
        v = kv[lo:lo + n]
        b, c = idx[bone], fc.array_index
        if prop == "rotation_quaternion":
            rot[:, b, c] = v
        elif prop == "location":
            loc[:, b, c] = v
        else:
            scl[:, b, c] = v
    R = Q.to_matrix(Q.normalize(rot)) * scl[..., None, :]
    M = np.zeros((n, len(names), 4, 4))
    M[..., :3, :3] = R
    M[..., :3, 3] = loc
    M[..., 3, 3] = 1.0
    return names, M


def _local_arrays(obj, names, basis):
    """FBX local transforms (N, B, 4, 4): parent-bone-relative pose matrices
    ``(R_p⁻¹ R_b) · basis_b`` (armature-relative for root bones) — what the
    exporter writes with bone axes Y/X (no bone correction)."""
    import numpy as np

    bones = obj.data.bones
    rest = np.array([np.array(bones[nm].matrix_local) for nm in names])
    rel = rest.copy()
    for i, nm in enumerate(names):
        p = bones[nm].parent
        if p is not None:
            rel[i] = np.linalg.inv(rest[names.index(p.name)]) @ rest[i]
    return rel[None] @ basis


def _euler_xyz_deg(Rm):
    """Blender 'XYZ' Euler angles (degrees) of rotation matrices (N, ..., 3, 3)
    (``R = Rz(z) Ry(y) Rx(x)``), continuous along N so that consecutive keys
    interpolate the short way — what Blender's own bake writes
    (``Matrix.to_euler('XYZ', previous)``, i.e. ``mat3_normalized_to_compatible_eul``).

    Every matrix has two Euler solutions, ``(x, y, z)`` with |y| ≤ 90° and
    ``(x + 180°, 180° − y, z + 180°)``; a motion through ±90° pitch goes
    continuously from one to the other, so per-component unwrapping of the
    first alone would flip 180° on two axes there.  Frame 0 takes the
    solution with the smaller angles (as Blender does without a previous
    Euler), and each later frame the solution nearest (sum of wrapped
    component differences) the one chosen on the previous frame: a two-state
    scan on precomputed (frames, matrices) boolean arrays, vectorised over
    frames (:func:`_branch_scan`) unless some frame is gimbal-locked (then a
    Python loop over frames); the angles themselves are closed form.
    Then each component is unwrapped by whole turns.  At gimbal lock
    (|cos y| < 1e-6, only x ∓ z is defined) z keeps the previous frame's
    value (0 on frame 0) and x carries the rest."""
    import numpy as np

    Rm = np.asarray(Rm, dtype=np.float64)
    shape = Rm.shape[:-2]
    R = Rm.reshape((shape[0], -1, 3, 3))
    r00, r10, r20 = R[..., 0, 0], R[..., 1, 0], R[..., 2, 0]
    r21, r22 = R[..., 2, 1], R[..., 2, 2]
    cy = np.hypot(r00, r10)
    lock = cy < 1e-6
    x_lock = np.arctan2(-R[..., 1, 2], R[..., 1, 1])
    e1 = np.stack([np.where(lock, x_lock, np.arctan2(r21, r22)), np.arctan2(-r20, cy),
                   np.where(lock, 0.0, np.arctan2(r10, r00))], axis=-1)
    e2 = np.stack([np.where(lock, x_lock, np.arctan2(-r21, -r22)), np.where(lock, e1[..., 1], np.arctan2(-r20, -cy)),
                   np.where(lock, 0.0, np.arctan2(-r10, -r00))], axis=-1)

    def dist(a, b):                      # sum over components of |a − b| modulo whole turns
        d = np.mod(a - b + np.pi, 2.0 * np.pi) - np.pi
        return np.abs(d).sum(axis=-1)

    to_b_from_a = dist(e2[1:], e1[:-1]) < dist(e1[1:], e1[:-1])       # (N-1, M)
    to_b_from_b = dist(e2[1:], e2[:-1]) < dist(e1[1:], e2[:-1])
    use_b = np.empty(R.shape[:2], dtype=bool)
    use_b[0] = np.abs(e2[0]).sum(axis=-1) < np.abs(e1[0]).sum(axis=-1)
    lock_row = lock.any(axis=1).tolist()
    up = -r20 > 0                        # lock at y = +90° (x − z fixed) or −90° (x + z fixed)
    if not any(lock_row):                # no gimbal lock: the same recursion as a scan, without the loop
        use_b = _branch_scan(use_b[0], to_b_from_a, to_b_from_b)
        lock_row = []
    for n in range(1, len(lock_row)):    # the recursive choice, on precomputed arrays
        use_b[n] = np.where(use_b[n - 1], to_b_from_b[n - 1], to_b_from_a[n - 1])
        if lock_row[n - 1]:              # the previous frame's (locked) angles were re-chosen below
            m = lock[n - 1]
            prev = e1[n - 1, m]
            use_b[n, m] = dist(e2[n, m], prev) < dist(e1[n, m], prev)
        if lock_row[n]:                  # locked: keep the previous z, x carries the rest
            m = lock[n]
            prev = np.where(use_b[n - 1, m, None], e2[n - 1, m], e1[n - 1, m])
            z = prev[:, 2]
            x = x_lock[n, m] + np.where(up[n, m], z, -z)
            e1[n, m] = e2[n, m] = np.stack([x, e1[n, m, 1], z], axis=-1)
    e = np.where(use_b[..., None], e2, e1)
    return np.degrees(np.unwrap(e, axis=0)).reshape(shape + (3,))


def _branch_scan(first, to_b_from_a, to_b_from_b):
    """``use[n] = to_b_from_b[n-1] if use[n-1] else to_b_from_a[n-1]``
    (``use[0] = first``) for every column at once, without a loop over
    frames — exactly the loop's booleans.  Each step maps the previous
    state through one of four functions: constant (both inputs equal),
    identity (False from a, True from b) or negation (True from a, False
    from b); so ``use[n]`` is the value set by the last constant step at or
    before ``n`` (``first`` if none), flipped once per negation since."""
    import numpy as np

    a, b = np.asarray(to_b_from_a, dtype=bool), np.asarray(to_b_from_b, dtype=bool)
    n = len(a) + 1
    const = np.empty((n,) + a.shape[1:], dtype=bool)
    const[0] = True
    const[1:] = a == b
    val = np.empty_like(const)
    val[0] = first
    val[1:] = a
    neg = np.zeros(const.shape, dtype=np.int64)
    neg[1:] = a & ~b
    steps = np.arange(n).reshape((n,) + (1,) * (const.ndim - 1))
    last = np.maximum.accumulate(np.where(const, steps, 0), axis=0)
    negs = np.cumsum(neg, axis=0)
    flips = (negs - np.take_along_axis(negs, last, axis=0)) % 2 == 1
    return np.take_along_axis(val, last, axis=0) ^ flips


def _euler_matrix(e_rad):
    """Rotation matrices (..., 3, 3) of Blender 'XYZ' Euler angles (radians):
    ``Rz(z) Ry(y) Rx(x)`` (scipy's extrinsic 'xyz')."""
    import numpy as np

    x, y, z = np.moveaxis(np.asarray(e_rad, dtype=np.float64), -1, 0)
    cx, sx, cy, sy, cz, sz = np.cos(x), np.sin(x), np.cos(y), np.sin(y), np.cos(z), np.sin(z)
    return np.stack([np.stack([cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx], -1),
                     np.stack([sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx], -1),
                     np.stack([-sy, cy * sx, cy * cx], -1)], -2)


def _rotation_gap_deg(e1_deg, e2_deg):
    """Angle (degrees) between the rotations of two sets of 'XYZ' Euler
    angles, from the Frobenius distance of their matrices
    (``|R1 − R2|_F = 2√2 sin(θ/2)``, well conditioned for small angles)."""
    import numpy as np

    d = _euler_matrix(np.radians(e1_deg)) - _euler_matrix(np.radians(e2_deg))
    s = np.sqrt(np.einsum("...ij,...ij->...", d, d)) / (2.0 * np.sqrt(2.0))
    return np.degrees(2.0 * np.arcsin(np.clip(s, 0.0, 1.0)))


def _fast_animation(context, obj, path, opts, fs, fe):
    """Export with Blender's exporter on two frames only, then write every
    frame's curves from the Action in numpy into the file (same nodes,
    curve nodes and connections as the exporter made).  The two exported
    frames are checked against the numpy values first (any difference in
    convention → _NotFast, and the caller bakes normally)."""
    import bpy
    import numpy as np
    from io_scene_fbx import encode_bin, fbx_utils, parse_fbx

    names, basis = _pose_basis_arrays(obj, fs, fe)
    local = _local_arrays(obj, names, basis)                    # (N, B, 4, 4)
    n = local.shape[0]
    scene = context.scene
    scene.frame_start, scene.frame_end = fs, fs + 1
    bpy.ops.export_scene.fbx(filepath=os.fspath(path), **opts)
    root, version = parse_fbx.parse(os.fspath(path))

    def find(e, key):
        return [c for c in e.elems if c.id == key]

    objects = find(root, b"Objects")[0]
    by_id = {e.props[0]: e for e in objects.elems if e.props}
    model_name = {e.props[0]: e.props[1].split(b"\x00")[0].decode() for e in objects.elems if e.id == b"Model"}
    node_of = {}       # curve-node id -> (model id, property)
    chan_of = {}       # curve id -> (curve-node id, channel)
    for c in find(find(root, b"Connections")[0], b"C"):
        if c.props[0] != b"OP":
            continue
        child, parent, prop = c.props[1], c.props[2], c.props[3]
        ce, pe = by_id.get(child), by_id.get(parent)
        if ce is None or pe is None:
            continue
        if ce.id == b"AnimationCurveNode" and pe.id == b"Model":
            node_of[child] = (parent, prop)
        elif ce.id == b"AnimationCurve" and pe.id == b"AnimationCurveNode":
            chan_of[child] = (parent, prop)
    bidx = {nm: i for i, nm in enumerate(names)}
    Rm = local[..., :3, :3]
    S = np.linalg.norm(Rm, axis=-2)
    T = local[..., :3, 3]
    E = _euler_xyz_deg(Rm / S[..., None, :])
    values = {b"Lcl Translation": T, b"Lcl Rotation": E, b"Lcl Scaling": S}
    axis = {b"d|X": 0, b"d|Y": 1, b"d|Z": 2}
    fps = scene.render.fps / scene.render.fps_base
    ktime = fbx_utils.FBX_KTIME
    new_curves = {}
    t_two = None
    for cid, (nid, ch) in chan_of.items():
        e = by_id[cid]
        kids = {k.id: k for k in e.elems}
        kt = np.asarray(kids[b"KeyTime"].props[0], dtype=np.int64)
        kv = np.asarray(kids[b"KeyValueFloat"].props[0], dtype=np.float64)
        if len(kt) != 2:
            raise _NotFast("the two-frame export did not key two frames")
        t_two = kt if t_two is None else t_two
        mid, prop = node_of.get(nid, (None, None))
        name = model_name.get(mid)
        if name in bidx and prop in values:
            col = values[prop][:, bidx[name], axis[ch]]
            if prop == b"Lcl Rotation":
                continue  # checked below, as rotations
            # float32 arithmetic in the exporter: relative to the node's size
            tol = 2e-5 * max(1.0, float(np.abs(values[prop][:2, bidx[name]]).max()))
            if not np.allclose(col[:2], kv, atol=tol):
                raise _NotFast(f"{name} {prop.decode()} {ch.decode()} differs from the exporter's: {col[:2]} vs {kv}")
            new_curves[cid] = col
        else:
            if not np.allclose(kv[0], kv[1], atol=1e-6):
                raise _NotFast(f"animated node {name!r} not from the Action")
            new_curves[cid] = np.full(n, kv[0])
    # rotations: compare as rotations (Euler branches may differ), then
    # write ours (continuous over the whole take)
    rot_curves = {}
    for cid, (nid, ch) in chan_of.items():
        mid, prop = node_of.get(nid, (None, None))
        if prop == b"Lcl Rotation" and model_name.get(mid) in bidx:
            rot_curves.setdefault(mid, {})[axis[ch]] = cid
    for mid, chans in rot_curves.items():
        b = bidx[model_name[mid]]
        if len(chans) != 3:
            raise _NotFast("a rotation curve node without three curves")
        theirs = np.stack([np.asarray({k.id: k for k in by_id[chans[a]].elems}[b"KeyValueFloat"].props[0],
                                      dtype=np.float64) for a in range(3)], axis=1)
        # 0.01°: a convention mismatch shows as degrees; the exporter's own
        # float32 matrix → Euler step near gimbal lock differs from ours by
        # ~1e-3° (roll.otake's upperarm_l at Y = −90.3°: 1.1e-3°)
        if _rotation_gap_deg(theirs, E[:2, b]).max() > 1e-2:
            raise _NotFast(f"{model_name[mid]} rotation differs from the exporter's")
        for a in range(3):
            new_curves[chans[a]] = E[:, b, a]
    # times: the exporter's own formula on every frame
    frames = np.arange(fs, fe + 1, dtype=np.float64)
    t_all = (frames / fps * ktime).astype(np.int64)
    if t_two is not None and not np.array_equal(t_all[:2], t_two):
        t_zero = ((frames - fs) / fps * ktime).astype(np.int64)
        if not np.array_equal(t_zero[:2], t_two):
            raise _NotFast("key times follow another convention")
        t_all = t_zero
    _write_patched(path, root, version, new_curves, t_all, encode_bin)


def _write_patched(path, root, version, new_curves, times, encode_bin):
    """Write the exporter's two-frame file again with the new curves and
    the time span, patching its bytes (:func:`_patched_bytes`): byte for
    byte what re-encoding the parsed tree writes
    (:func:`_write_patched_reencode`, which the tests compare it with) in
    a fraction of the time.  ``root`` and ``encode_bin`` are unused (the
    re-encoder's signature)."""
    with open(os.fspath(path), "rb") as fh:
        data = fh.read()
    out = _patched_bytes(data, version, new_curves, times)
    with open(os.fspath(path), "wb") as fh:
        fh.write(out)


_FBX_HEAD = 27          # b"Kaydara FBX Binary  \x00\x1a\x00" + uint32 version


def _fbx_array(code, values):
    """One array property's bytes after its type code, as encode_bin writes
    them: (count, encoding, byte length) + data, zlib level 1 above 128 bytes."""
    import struct
    import zlib

    import numpy as np

    dtype = {b"l": "<i8", b"f": "<f4", b"i": "<i4", b"d": "<f8"}.get(code)
    if dtype is None:
        raise _NotFast(f"unknown FBX array type {code!r}")
    a = np.ascontiguousarray(values, dtype=dtype)
    raw = a.tobytes()
    if len(raw) <= 128:
        return struct.pack("<3I", a.size, 0, len(raw)) + raw
    if code == b"l":                    # every curve shares the key times: compress them once
        packed = _PACKED_TIMES.get(raw)
        if packed is None:
            comp = zlib.compress(raw, 1)
            packed = struct.pack("<3I", a.size, 1, len(comp)) + comp
            _PACKED_TIMES.clear()
            _PACKED_TIMES[raw] = packed
        return packed
    comp = zlib.compress(raw, 1)
    return struct.pack("<3I", a.size, 1, len(comp)) + comp


_PACKED_TIMES = {}


def _fbx_props(data, ps, pe):
    """[(type code, start, end)] of the properties in ``data[ps:pe]``
    (the value's bytes, after the type code)."""
    import struct

    fixed = {b"Y": 2, b"C": 1, b"B": 1, b"I": 4, b"F": 4, b"D": 8, b"L": 8, b"Z": 1}
    out = []
    i = ps
    while i < pe:
        code = data[i:i + 1]
        i += 1
        if code in fixed:
            size = fixed[code]
        elif code in (b"S", b"R"):
            size = 4 + struct.unpack_from("<I", data, i)[0]
        elif code in (b"f", b"d", b"l", b"i", b"b", b"c"):
            size = 12 + struct.unpack_from("<3I", data, i)[2]
        else:
            raise _NotFast(f"unknown FBX property type {code!r}")
        out.append((code, i, i + size))
        i += size
    if i != pe:
        raise _NotFast("FBX property list does not add up")
    return out


def _patched_bytes(data, version, new_curves, times):
    """The FBX file ``data`` (as encode_bin wrote it) with every
    AnimationCurve whose id is in ``new_curves`` given the keys ``times`` /
    ``new_curves[id]`` (KeyTime, KeyValueFloat, KeyAttrRefCount), the
    time-span properties (``P`` LocalStart ... TimeSpanStop; LocalTime,
    ReferenceTime) set to the first and last time, everything else copied
    as it is; element end offsets (absolute in FBX) recomputed."""
    import struct

    import numpy as np

    meta = struct.Struct("<3I" if version < 7500 else "<3Q")
    msize = meta.size
    t0, t1 = int(times[0]), int(times[-1])
    n = len(times)
    span = {b"LocalStart": t0, b"ReferenceStart": t0, b"TimeSpanStart": t0,
            b"LocalStop": t1, b"ReferenceStop": t1, b"TimeSpanStop": t1}
    span = {struct.pack("<I", len(k)) + k: v for k, v in span.items()}
    q = struct.Struct("<q")
    times_arr = np.asarray(times, dtype=np.int64)
    chunks = []
    size = 0                                      # bytes in chunks so far (= output offset)

    def put(b):
        nonlocal size
        chunks.append(b)
        size += len(b)

    def elem(pos, curve):
        """Copy (patched) the element at ``pos``; returns the input offset after it."""
        nonlocal size
        end, nprops, plen = meta.unpack_from(data, pos)
        nlen = data[pos + msize]
        name = data[pos + msize + 1:pos + msize + 1 + nlen]
        ps = pos + msize + 1 + nlen
        pe = ps + plen
        props = data[ps:pe]
        if curve is not None and name in (b"KeyTime", b"KeyValueFloat", b"KeyAttrRefCount"):
            v = {b"KeyTime": times_arr, b"KeyValueFloat": curve, b"KeyAttrRefCount": [n]}[name]
            props = b"".join(code + _fbx_array(code, v) for code, _, _ in _fbx_props(data, ps, pe))
        elif name == b"P" and nprops and data[ps:ps + 1] == b"S":
            plist = _fbx_props(data, ps, pe)
            key = data[plist[0][1]:plist[0][2]]
            if key in span and plist[-1][0] == b"L":
                a = plist[-1][1]
                props = data[ps:a] + q.pack(span[key]) + data[a + 8:pe]
        elif name in (b"LocalTime", b"ReferenceTime") and nprops == 2:
            plist = _fbx_props(data, ps, pe)
            if not all(c == b"L" for c, _, _ in plist):
                raise _NotFast(f"{name.decode()} is not two KTime values")
            props = b"L" + q.pack(t0) + b"L" + q.pack(t1)
        sub = None
        if name == b"AnimationCurve" and nprops and data[ps:ps + 1] == b"L":
            sub = new_curves.get(q.unpack_from(data, ps + 1)[0])
        head = len(chunks)
        put(bytes(msize))                         # the header, filled in once the end is known
        put(data[pos + msize:ps])                 # name length + name
        put(props)
        i = pe
        while i < end:
            if meta.unpack_from(data, i)[0] == 0:  # block sentinel
                put(data[i:i + msize + 1])
                i += msize + 1
            else:
                i = elem(i, sub if sub is not None else curve)
        if i != end:
            raise _NotFast("FBX element end offset does not add up")
        chunks[head] = meta.pack(size, nprops, len(props))
        return end

    put(data[:_FBX_HEAD])
    i = _FBX_HEAD
    while meta.unpack_from(data, i)[0] != 0:
        i = elem(i, None)
    # root sentinel, footer id + 4 zero bytes, zero padding to a multiple of
    # 16 (16 if already aligned), version, 120 zero bytes, magic (encode_bin.write)
    foot = i + msize + 1 + 20

    def pad(ofs):
        return ((ofs + 15) & ~15) - ofs or 16

    if len(data) - foot - 140 != pad(foot):
        raise _NotFast("FBX footer not as encode_bin writes it")
    put(data[i:foot])
    put(bytes(pad(size)))
    put(data[-140:])
    return b"".join(chunks)


def _write_patched_reencode(path, root, version, new_curves, times, encode_bin):
    """Re-encode the parsed file with the new curves and the time span
    (the slower reference for :func:`_write_patched`)."""
    import numpy as np

    t0, t1 = int(times[0]), int(times[-1])
    n = len(times)
    span_props = {b"LocalStart": t0, b"ReferenceStart": t0, b"TimeSpanStart": t0,
                  b"LocalStop": t1, b"ReferenceStop": t1, b"TimeSpanStop": t1}

    def conv(src, dst_parent, curve=None):
        e = encode_bin.FBXElem(src.id)
        override = None
        if curve is not None:
            override = {b"KeyTime": np.asarray(times, dtype=np.int64),
                        b"KeyValueFloat": np.asarray(curve, dtype=np.float32),
                        b"KeyAttrRefCount": np.array([n], dtype=np.int32)}.get(src.id)
        props = list(src.props)
        if src.id == b"P" and props and props[0] in span_props and src.props_type[-1:] == b"L":
            props[-1] = span_props[props[0]]
        if src.id in (b"LocalTime", b"ReferenceTime") and len(props) == 2:
            props = [t0, t1]
        for v, t in zip(props, src.props_type):
            if override is not None:
                v = override
            _add(e, t, v)
        for c in src.elems:
            cid = src.props[0] if (src.id == b"AnimationCurve" and src.props) else None
            conv(c, e, new_curves.get(cid) if cid is not None and cid in new_curves else curve)
        dst_parent.elems.append(e)
        return e

    out = encode_bin.FBXElem(b"")
    for c in root.elems:
        conv(c, out)
    encode_bin.write(os.fspath(path), out, version)


_COMPRESSED = {}


def _add(e, t, v):
    import numpy as np

    code = bytes([t]) if isinstance(t, int) else t
    if code == b"B":
        e.add_bool(bool(v))
    elif code == b"C":
        e.add_char(v if isinstance(v, bytes) else bytes([v]))
    elif code == b"Z":
        e.add_int8(int(v))
    elif code == b"Y":
        e.add_int16(int(v))
    elif code == b"I":
        e.add_int32(int(v))
    elif code == b"L":
        e.add_int64(int(v))
    elif code == b"F":
        e.add_float32(float(v))
    elif code == b"D":
        e.add_float64(float(v))
    elif code == b"R":
        e.add_bytes(bytes(v))
    elif code == b"S":
        e.add_string(bytes(v))
    elif code == b"i":
        e.add_int32_array(np.asarray(v, dtype=np.int32))
    elif code == b"l":
        a = np.ascontiguousarray(v, dtype="<i8")
        if a.size > 64 and hasattr(e, "props_type") and hasattr(e, "props"):
            # every curve shares the same key times: compress them once
            raw = a.tobytes()
            packed = _COMPRESSED.get(raw)
            if packed is None:
                import struct
                import zlib

                comp = zlib.compress(raw, 1)
                packed = struct.pack("<3I", a.size, 1, len(comp)) + comp
                _COMPRESSED.clear()
                _COMPRESSED[raw] = packed
            e.props_type.append(b"l"[0])
            e.props.append(packed)
        else:
            e.add_int64_array(a)
    elif code == b"f":
        e.add_float32_array(np.asarray(v, dtype=np.float32))
    elif code == b"d":
        e.add_float64_array(np.asarray(v, dtype=np.float64))
    elif code == b"b":
        e.add_bool_array(np.asarray(v, dtype=bool))
    elif code == b"c":
        e.add_byte_array(np.asarray(v, dtype=np.uint8))
    else:
        raise _NotFast(f"unknown FBX property type {code!r}")

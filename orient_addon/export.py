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


def export_fbx(context, obj, path, preset="unity", frame_start=None, frame_end=None, **overrides):
    """Export armature ``obj`` (and its child meshes) with its active
    Action to ``path`` using a preset (see :data:`PRESETS`).  Frame range:
    the scene's unless given.  Returns the path."""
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

"""The body-model armature: one bone per segment, root bone = pelvis.

Built from a :class:`core.body.BodyModel` in its rest pose: each bone's head
is its segment's origin (proximal joint), its tail the child's origin along
the limb (or the leaf's end site), so the pelvis bone's head is the pelvis
origin the trackers locate.  Blender metres, Z-up, the body facing −Y with
its left side on +X (Blender's front view), soles on z = 0.

The segment frames (``body.rest_quat``) and the bones' rest frames
(``bone.matrix_local``: Y along the bone) differ; :mod:`.keying` maps one to
the other through the rest pose, so any bone roll works.
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Vector

from .compat import body as B

#: Which segment a bone's tail points at (else the leaf's end site).
TAIL_CHILD = {
    "pelvis": "chest", "chest": "head",
    "upperarm_l": "forearm_l", "forearm_l": "hand_l",
    "upperarm_r": "forearm_r", "forearm_r": "hand_r",
    "thigh_l": "shank_l", "shank_l": "foot_l",
    "thigh_r": "shank_r", "shank_r": "foot_r",
}

#: Custom property on the armature object storing its body model (JSON).
BODY_PROP = "orient_body"


def rest_layout(body):
    """Heads and tails (15, 3) in armature space, metres, soles at z = 0."""
    j = body.rest_joints()
    pts = body.rest_points()
    ends = body.rest_ends()
    lift = -min(float(pts[:, 2].min()), float(j[:, 2].min()),
                min((float(v[2]) for v in ends.values()), default=0.0))
    heads = j + np.array([0.0, 0.0, lift])
    tails = np.empty_like(heads)
    for s, name in enumerate(B.SEGMENTS):
        if name in TAIL_CHILD:
            tails[s] = heads[B.SEGMENT_INDEX[TAIL_CHILD[name]]]
        elif name in ends:
            tails[s] = ends[name] + np.array([0.0, 0.0, lift])
        else:
            tails[s] = heads[s] + np.array([0.0, 0.0, 0.1])
        if name.startswith("foot_") and np.linalg.norm(tails[s] - heads[s]) < 1e-3:
            tails[s] = heads[s] + np.array([0.0, -0.1, 0.0])
    return heads, tails


def create_body_armature(context, body=None, name="Orient Body"):
    """A new armature object for ``body`` (default: the built-in body),
    linked to the active collection and made active.  Bones are named after
    the segments; the pelvis is the only root.  Returns the object."""
    import json

    if body is None:
        body = B.BodyModel.builtin()
    heads, tails = rest_layout(body)
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    context.collection.objects.link(obj)
    obj[BODY_PROP] = json.dumps(body.to_dict())
    view_layer = context.view_layer
    prev_active = view_layer.objects.active
    view_layer.objects.active = obj
    obj.select_set(True)
    with context.temp_override(active_object=obj, object=obj, selected_objects=[obj],
                               selected_editable_objects=[obj]):
        bpy.ops.object.mode_set(mode="EDIT")
        try:
            ebones = arm.edit_bones
            made = []
            for s, seg in enumerate(B.SEGMENTS):
                eb = ebones.new(seg)
                eb.head = Vector(heads[s])
                eb.tail = Vector(tails[s])
                eb.roll = 0.0
                made.append(eb)
            for s, p in enumerate(B.PARENTS):
                if p >= 0:
                    made[s].parent = made[p]
                    made[s].use_connect = bool(np.linalg.norm(heads[s] - tails[p]) < 1e-6)
        finally:
            bpy.ops.object.mode_set(mode="OBJECT")
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    if prev_active is None:
        view_layer.objects.active = obj
    return obj


def body_of(obj):
    """The body model stored on an armature made by
    :func:`create_body_armature`, else None."""
    import json

    raw = obj.get(BODY_PROP) if obj is not None else None
    if not raw:
        return None
    try:
        return B.BodyModel.from_dict(json.loads(raw))
    except (KeyError, ValueError, TypeError):
        return None

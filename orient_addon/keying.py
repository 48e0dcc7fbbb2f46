"""Takes into Actions, fast: bulk keyframes from segment orientations.

Maths (all quaternions (w, x, y, z), local → world; Blender's armature
space = the armature object's local frame)
------------------------------------------------------------------------
For a mapped bone ``b`` carrying segment ``s``:

* ``B_b``: the bone's rest orientation in armature space
  (``bone.matrix_local``).
* ``q_rest[s]``: the segment's world orientation that the armature's rest
  pose stands for (``body.rest_quat`` for Orient's own armature; a
  retargeter passes the foreign rig's rest, see :mod:`.retarget`).
* ``D_s(t) = q_seg[s](t) ⊗ conj(q_rest[s])``: how far the segment has turned
  from rest, in the world; expressed in armature space through the object's
  rotation ``O``: ``D' = conj(O) ⊗ D ⊗ O``.
* The posed bone must turn the same: its armature-space orientation is
  ``P_b = D'_s ⊗ B_b``.  Blender composes
  ``P_b = P_parent ⊗ conj(B_parent) ⊗ B_b ⊗ r_b`` (``r_b`` = the pose bone's
  ``rotation_quaternion``), and an unkeyed bone between two mapped ones
  inherits its mapped ancestor's ``D'`` — so, with ``a`` the nearest mapped
  ancestor (``D'_a = 1`` if none)::

      r_b = conj(B_b) ⊗ conj(D'_a) ⊗ D'_s ⊗ B_b

* Root translation: the pelvis bone's head must sit at the tracked pelvis
  origin ``p(t)`` (world, metres).  With ``h = O⁻¹ p`` in armature space and
  the bone's rest head ``H``, its ``location`` is ``conj(B) (h − H)``
  (ancestors of the pelvis bone, if any, are assumed unposed).

Keys are written in bulk — ``keyframe_points.add(n)``, ``foreach_set('co')``,
``foreach_set('interpolation')`` (LINEAR: the samples are the data; Bezier
overshoots between mocap samples), ``fcurve.update()`` — into a slotted
Action on Blender 4.4+ (slot assigned, so the keys show), or the legacy
``action.fcurves`` on 4.2–4.3.  Every take gets its own Action, also stashed
on a muted NLA track so takes live side by side.
"""

from __future__ import annotations

import numpy as np

from .compat import Q, body as B, root_motion as RM, slotted_actions

#: Group (Graph Editor folder) for the contact-probability channels.
CONTACT_GROUP = "Orient contacts"
#: Custom-property key prefix for contact probabilities on the armature object.
CONTACT_PREFIX = "contact_"
#: Group of the removed root path's channels (``root_motion='IN_PLACE'``).
ROOT_GROUP = "Orient root motion"
#: Custom properties carrying the removed root path (IN_PLACE): x, y (m) and heading (rad).
ROOT_KEYS = ("orient_root_x", "orient_root_y", "orient_root_heading")
#: Object property holding the armature's own world matrix (16 floats) once
#: root motion has been keyed on the object (its transform is animated then).
BASE_KEY = "orient_base_matrix"
#: NLA track name Blender itself uses for stashed actions.
STASH_TRACK = "[Action Stash]"


def contact_key(point_name: str) -> str:
    """Custom-property name carrying a contact point's probability."""
    return CONTACT_PREFIX + point_name.replace(":", "_")


# ------------------------------------------------------------------ solver
class BoneSolver:
    """Segment world orientations → pose-bone local rotations for one
    armature object (see the module docstring for the maths).

    ``bone_map``: {segment name: bone name}; segments missing from the
    armature are skipped.  ``seg_rest``: (15, 4) segment world orientations
    the rest pose stands for (default identity = Orient's own body).
    """

    def __init__(self, obj, bone_map: dict, seg_rest=None, base_matrix=None):
        self.obj = obj
        self.base_matrix = None if base_matrix is None else np.asarray(base_matrix, dtype=float).reshape(4, 4)
        #: optional ``(seg_quat (N, 15, 4), pelvis (N, 3)) -> (N, 3)`` world pelvis head for
        #: :meth:`apply_pose` (a retargeted rig's root path, :class:`.retarget.RetargetMap`)
        self.root_transform = None
        bones = obj.data.bones
        self.seg_rest = (np.tile(Q.IDENTITY, (B.N_SEGMENTS, 1)) if seg_rest is None
                         else Q.normalize(np.asarray(seg_rest, dtype=float)).reshape(B.N_SEGMENTS, 4))
        pairs = [(B.SEGMENT_INDEX[s], b) for s, b in bone_map.items()
                 if b and s in B.SEGMENT_INDEX and b in bones]
        pairs.sort()
        self.segments = np.array([p[0] for p in pairs], dtype=np.int64)
        self.bone_names = [p[1] for p in pairs]
        if not pairs:
            raise ValueError("no segment of the bone map matches a bone of this armature")
        idx = {b: k for k, b in enumerate(self.bone_names)}
        self.rest_rot = np.empty((len(pairs), 4))
        self.rest_head = np.empty((len(pairs), 3))
        self.ancestor = np.full(len(pairs), -1, dtype=np.int64)
        for k, name in enumerate(self.bone_names):
            bone = bones[name]
            q = bone.matrix_local.to_quaternion()
            self.rest_rot[k] = (q.w, q.x, q.y, q.z)
            self.rest_head[k] = tuple(bone.head_local)
            p = bone.parent
            while p is not None and p.name not in idx:
                p = p.parent
            if p is not None:
                self.ancestor[k] = idx[p.name]
        pel = B.SEGMENT_INDEX["pelvis"]
        self.root = int(np.flatnonzero(self.segments == pel)[0]) if pel in self.segments else -1
        self.update_object_transform()

    @property
    def root_bone(self):
        return self.bone_names[self.root] if self.root >= 0 else None

    def update_object_transform(self):
        """Re-read the armature object's world transform (call if it moved)."""
        if self.base_matrix is not None:
            mw = self.base_matrix
            self.obj_rot = Q.from_matrix(_rotation_part(mw))
            self.obj_inv = np.linalg.inv(mw)
        else:
            mw = self.obj.matrix_world
            q = mw.to_quaternion()
            self.obj_rot = np.array([q.w, q.x, q.y, q.z])
            self.obj_inv = np.array(mw.inverted())
        self._M = self._rot_matrix()

    def rotations(self, seg_quat):
        """Pose-bone ``rotation_quaternion`` (N, K, 4) for segment world
        orientations (N, 15, 4); sign-continuous over frames.

        Folding the constants: with ``D_s = conj(O) q_s conj(R_s) O`` the
        formula of the module docstring becomes
        ``r_b = [conj(B) conj(O) R_a] ⊗ (conj(q_a) ⊗ q_s) ⊗ [conj(R_s) O B]``
        (``R`` = ``seg_rest``; ``q_a = R_a = 1`` without a mapped ancestor),
        i.e. one quaternion product per frame and bone and one fixed 4 × 4
        matrix per bone (left and right products are linear maps).
        """
        q = np.asarray(seg_quat, dtype=np.float32)
        q = q / np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]
        qs = q[:, self.segments]
        has = self.ancestor >= 0
        if has.any():
            qa = q[:, self.segments[np.maximum(self.ancestor, 0)]]
            rel = _conj_mul(qa, qs)
            rel[:, ~has] = qs[:, ~has]
        else:
            rel = qs
        r = np.einsum("kij,nkj->nki", self._M.astype(np.float32), rel)
        _make_continuous_inplace(r)
        return r

    def _rot_matrix(self):
        """Per-bone 4 × 4 matrices M_k with r = M_k rel (see rotations)."""
        O = self.obj_rot
        Bq = self.rest_rot
        rest_s = self.seg_rest[self.segments]
        rest_a = np.where((self.ancestor >= 0)[:, None], self.seg_rest[self.segments[np.maximum(self.ancestor, 0)]],
                          Q.IDENTITY)
        left = Q.mul(Q.mul(Q.conj(Bq), Q.conj(O)[None]), rest_a)
        right = Q.mul(Q.mul(Q.conj(rest_s), O[None]), Bq)
        return np.einsum("kij,kjl->kil", _left_matrix(left), _right_matrix(right))

    def root_location(self, pelvis_pos, root_scale: float = 1.0, root_offset=(0.0, 0.0, 0.0)):
        """Pelvis bone ``location`` (N, 3) putting its head at
        ``pelvis_pos * root_scale + root_offset`` (world, metres)."""
        if self.root < 0:
            return None
        p = np.asarray(pelvis_pos, dtype=float) * float(root_scale) + np.asarray(root_offset, dtype=float)
        h = p @ self.obj_inv[:3, :3].T + self.obj_inv[:3, 3]
        return Q.rotate_inv(self.rest_rot[self.root], h - self.rest_head[self.root])

    def root_location_moving(self, pelvis_world, obj_matrices):
        """Pelvis bone ``location`` (N, 3) putting its head at
        ``pelvis_world`` (N, 3) under an armature object whose world matrix
        changes every frame (``obj_matrices`` (N, 4, 4); root motion on the
        object)."""
        inv = np.linalg.inv(np.asarray(obj_matrices, dtype=float))
        p = np.asarray(pelvis_world, dtype=float)
        h = np.einsum("nij,nj->ni", inv[:, :3, :3], p) + inv[:, :3, 3]
        return Q.rotate_inv(self.rest_rot[self.root], h - self.rest_head[self.root])

    def turn_roots(self, rot, heading):
        """Pose rotations ``rot`` (N, K, 4) for an armature object turned by
        ``heading`` (N,) rad about world +Z on top of its rest rotation
        ``O``: bones without a mapped ancestor get
        ``r' = conj(B) conj(O) conj(Y) O B ⊗ r`` (``Y`` the heading turn)
        so their world orientation is unchanged; the others are relative
        to their ancestor and need nothing."""
        out = np.array(rot, dtype=float, copy=True)
        roots = np.flatnonzero(self.ancestor < 0)
        if not len(roots):
            return out
        Y = RM.heading_quat(heading)                                     # (N, 4)
        Bq = self.rest_rot[roots]                                        # (R, 4)
        O = self.obj_rot
        left = Q.mul(Q.conj(Bq), Q.conj(O)[None])[None]                  # (1, R, 4)
        right = Q.mul(O[None], Bq)[None]                                 # (1, R, 4)
        L = Q.mul(Q.mul(left, Q.conj(Y)[:, None]), right)                # (N, R, 4)
        out[:, roots] = Q.mul(L, out[:, roots])
        return Q.make_continuous(out, axis=0)

    def apply_pose(self, seg_quat, pelvis_pos=None, root_scale: float = 1.0):
        """Pose the armature now (no keys): one frame (15, 4) and (3,).
        Main thread only.  Cost: two ``foreach_get``/``foreach_set`` calls
        over the pose bones plus a few small numpy products."""
        pbones = self.obj.pose.bones
        n = len(pbones)
        rot = np.empty(n * 4, dtype=np.float32)
        pbones.foreach_get("rotation_quaternion", rot)
        rot = rot.reshape(n, 4)
        order = self._pose_order()
        rot[order] = self.rotations(np.asarray(seg_quat, dtype=float)[None])[0]
        pbones.foreach_set("rotation_quaternion", rot.ravel())
        if pelvis_pos is not None and self.root >= 0:
            p = np.asarray(pelvis_pos, dtype=float)[None]
            if self.root_transform is not None:
                p = self.root_transform(np.asarray(seg_quat, dtype=float)[None], p)
            pbones[self.root_bone].location = self.root_location(p, root_scale)[0]
        self.obj.update_tag()  # foreach_set sends no update: tag the pose for re-evaluation

    def _pose_order(self):
        cache = getattr(self, "_order", None)
        if cache is None:
            names = [pb.name for pb in self.obj.pose.bones]
            cache = self._order = np.array([names.index(b) for b in self.bone_names], dtype=np.int64)
        return cache


# Kept local (not core.quat): float32 without float64 temporaries, 3.3x faster than Q.mul(Q.conj(a), b) on a
# 10-min take (16 vs 54 ms CPU, bench/bench_keying.py); tests/test_blender_keying.py checks it equals core.quat.
def _conj_mul(a, b):
    """conj(a) ⊗ b for (…, 4) arrays, written out (fewer temporaries than
    ``Q.mul(Q.conj(a), b)``)."""
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b))
    out[..., 0] = aw * bw + ax * bx + ay * by + az * bz
    out[..., 1] = aw * bx - ax * bw - ay * bz + az * by
    out[..., 2] = aw * by + ax * bz - ay * bw - az * bx
    out[..., 3] = aw * bz - ax * by + ay * bx - az * bw
    return out


# Kept local: in place in float32 (7 vs 26 ms CPU for Q.make_continuous + cast); checked against core.quat in tests.
def _make_continuous_inplace(r):
    """Flip signs along axis 0 so consecutive quaternions have dot ≥ 0."""
    if len(r) < 2:
        return r
    dots = np.einsum("nki,nki->nk", r[1:], r[:-1])
    flips = np.cumprod(np.where(dots < 0, np.float32(-1), np.float32(1)).astype(r.dtype), axis=0)
    r[1:] *= flips[..., None]
    return r


def _rotation_part(m):
    """The rotation of a 4 × 4 (or 3 × 3) matrix without shear (scale
    divided out of its columns)."""
    r = np.asarray(m, dtype=float)[:3, :3]
    return r / np.linalg.norm(r, axis=0)[None, :]


def _left_matrix(a):
    """(…, 4, 4) L with a ⊗ x = L x (Hamilton, w first)."""
    w, x, y, z = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, -z, y], -1),
                     np.stack([y, z, w, -x], -1), np.stack([z, -y, x, w], -1)], -2)


def _right_matrix(b):
    """(…, 4, 4) R with x ⊗ b = R x (Hamilton, w first)."""
    w, x, y, z = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, z, -y], -1),
                     np.stack([y, -z, w, x], -1), np.stack([z, y, -x, w], -1)], -2)


# ------------------------------------------------------------- take → arrays
def resample(times, seg_quat, pelvis_pos, new_times, contact_prob=None):
    """Resample a motion at ``new_times`` (s): slerp orientations, linear
    positions and probabilities; times outside the take clamp to its ends.
    Vectorised over frames and segments."""
    t = np.asarray(times, dtype=float)
    nt = np.clip(np.asarray(new_times, dtype=float), t[0], t[-1])
    i = np.clip(np.searchsorted(t, nt, side="right") - 1, 0, len(t) - 1)
    j = np.minimum(i + 1, len(t) - 1)
    span = np.where(j > i, t[j] - t[i], 1.0)
    f = np.where(j > i, (nt - t[i]) / span, 0.0)
    q = Q.make_continuous(np.asarray(seg_quat, dtype=float), axis=0)
    fq = np.broadcast_to(f[:, None], q[i].shape[:-1])
    q_out = Q.slerp(q[i], q[j], fq)
    p = np.asarray(pelvis_pos, dtype=float)
    p_out = p[i] + f[:, None] * (p[j] - p[i])
    c_out = None
    if contact_prob is not None:
        c = np.asarray(contact_prob, dtype=float)
        c_out = c[i] + f[:, None] * (c[j] - c[i])
    return q_out, p_out, c_out


def motion_frames(take_times, fps: float, frame_start: float = 1.0, resample_to_scene: bool = True,
                  take_rate: float | None = None):
    """Frame numbers and the take time of each.

    ``resample_to_scene``: keep the scene's ``fps`` and sample the take at
    every scene frame (``t = (f - frame_start) / fps``); otherwise one frame
    per take sample (the caller sets the scene to the take's rate)."""
    t = np.asarray(take_times, dtype=float)
    if resample_to_scene:
        n = int(np.floor(t[-1] * fps + 1e-9)) + 1 if len(t) else 0
        k = np.arange(n, dtype=float)
        return frame_start + k, k / float(fps)
    rate = float(take_rate) if take_rate else (len(t) - 1) / t[-1]
    return frame_start + np.round(t * rate), t


# ------------------------------------------------------------ action writing
def _new_action(obj, name):
    import bpy

    act = bpy.data.actions.new(name)
    slot = None
    if slotted_actions():
        slot = act.slots.new(id_type="OBJECT", name=obj.name)
    return act, slot


def ensure_channelbag(act, slot):
    """The slot's channelbag in the Action's first layer/keyframe strip,
    created if needed (``bpy_extras.anim_utils.action_ensure_channelbag_for_slot``
    where it exists — Blender 5.0 — else the same through the layer API of
    4.4 and 4.5)."""
    from bpy_extras import anim_utils

    fn = getattr(anim_utils, "action_ensure_channelbag_for_slot", None)
    if fn is not None:
        return fn(act, slot)
    layer = act.layers[0] if len(act.layers) else act.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def _fcurve_factory(act, slot):
    if slot is not None:
        bag = ensure_channelbag(act, slot)
        groups = {}

        def new(path, index, group):
            try:
                return bag.fcurves.new(path, index=index, group_name=group)
            except TypeError:  # Blender 4.4: no group_name; group the curve by hand
                fc = bag.fcurves.new(path, index=index)
                if group:
                    if group not in groups:
                        groups[group] = bag.groups.get(group) or bag.groups.new(group)
                    fc.group = groups[group]
                return fc
    else:
        def new(path, index, group):  # Blender 4.2–4.3
            return act.fcurves.new(path, index=index, action_group=group)
    return new


def write_channels(act, slot, frames, channels, progress=None):
    """Bulk-key ``channels`` [(data_path, index, group, values (N,))] at
    ``frames`` (N,) into ``act``.  ``progress(fraction)`` is called now and
    then."""
    frames = np.asarray(frames, dtype=np.float32)
    n = len(frames)
    new = _fcurve_factory(act, slot)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    interp = np.full(n, 1, dtype=np.int32)  # LINEAR (enum value 1)
    total = max(len(channels), 1)
    for c, (path, index, group, values) in enumerate(channels):
        fc = new(path, index, group)
        kp = fc.keyframe_points
        kp.add(n)
        co[1::2] = values
        kp.foreach_set("co", co)
        kp.foreach_set("interpolation", interp)
        fc.update()
        if progress is not None and (c % 8 == 0 or c == total - 1):
            progress((c + 1) / total)
    return act


def _stash(ad, act, slot, frame_start):
    track = ad.nla_tracks.new()
    track.name = STASH_TRACK
    strip = track.strips.new(act.name, int(round(frame_start)), act)
    if slot is not None and getattr(strip, "action_slot", None) != slot:
        try:
            strip.action_slot = slot
        except (AttributeError, TypeError, RuntimeError):
            pass
    track.mute = True
    return track


def _in_nla(ad, act):
    return any(st.action == act for tr in ad.nla_tracks for st in tr.strips)


def assign_action(obj, act, slot, stash: bool = True, frame_start: float = 1.0):
    """Make ``act`` the object's active Action (slot assigned on 4.4+) and,
    if ``stash``, also put it on its own muted NLA track named like
    Blender's stash so every imported take stays reachable.  An active
    Action it replaces is stashed the same way if no NLA strip holds it
    (as Blender does when a new Action replaces one), so it is never lost
    on save."""
    ad = obj.animation_data or obj.animation_data_create()
    prev = ad.action
    if stash and prev is not None and prev != act and not _in_nla(ad, prev):
        prev_slot = getattr(ad, "action_slot", None)
        _stash(ad, prev, prev_slot, prev.frame_range[0])
    ad.action = act
    if slot is not None:
        ad.action_slot = slot
    if stash:
        _stash(ad, act, slot, frame_start)
    return ad


def ensure_contact_props(obj, point_names):
    """Float custom properties (0–1, shown in the Graph Editor) for each
    contact point on the armature object; returns their keys."""
    keys = []
    for name in point_names:
        key = contact_key(name)
        if key not in obj.keys():
            obj[key] = 0.0
        try:
            obj.id_properties_ui(key).update(min=0.0, max=1.0, soft_min=0.0, soft_max=1.0,
                                             description=f"Orient contact probability of {name}")
        except (TypeError, AttributeError):
            pass
        keys.append(key)
    return keys


def clear_contact_markers(scene, prefix="contact: "):
    """Remove the contact markers (named ``prefix…``); returns how many."""
    old = [m for m in scene.timeline_markers if m.name.startswith(prefix)]
    for m in old:
        scene.timeline_markers.remove(m)
    return len(old)


def add_contact_markers(scene, frames, anchor, point_names, prefix="contact: "):
    """Timeline markers where the tracker's anchor point changes (one per
    change, named after the new anchor).  The markers an earlier bake left
    (named ``prefix…``) are removed first, so a re-bake leaves one set.
    Returns the number added."""
    clear_contact_markers(scene, prefix)
    a = np.asarray(anchor)
    if a.size == 0:
        return 0
    change = np.flatnonzero(np.r_[True, a[1:] != a[:-1]])
    for k in change:
        idx = int(a[k])
        label = point_names[idx] if 0 <= idx < len(point_names) else "none"
        scene.timeline_markers.new(prefix + label, frame=int(round(float(frames[k]))))
    return len(change)


def base_matrix(obj):
    """The armature object's own world matrix (4 × 4): the one saved when
    root motion was last keyed on the object (its transform is animated
    then), else its current ``matrix_world``."""
    m = obj.get(BASE_KEY)
    if m is not None and len(m) == 16:
        return np.asarray(list(m), dtype=float).reshape(4, 4)
    return np.array(obj.matrix_world, dtype=float)


def _scene_fps(obj):
    import bpy

    sc = obj.users_scene[0] if getattr(obj, "users_scene", None) else bpy.context.scene
    return sc.render.fps / sc.render.fps_base


def key_motion(obj, frames, seg_quat, pelvis_pos, bone_map, name, *, seg_rest=None,
               contact_prob=None, point_names=None, root_scale=1.0, root_offset=(0.0, 0.0, 0.0),
               stash=True, progress=None, measured=None, root_motion="BONE", fps=None,
               root_smooth=RM.DEFAULT_SMOOTH_S):
    """Key a motion into a new Action on armature ``obj``.

    frames (N,) frame numbers; seg_quat (N, 15, 4) segment world
    orientations; pelvis_pos (N, 3) world metres (or None: no root motion);
    bone_map {segment: bone}; contact_prob (N, P) in [0, 1] with
    point_names (P,) → custom properties; measured (15,) bool or None
    (all): only the bones of measured segments are keyed (the others keep
    their rest pose relative to their parent, as ``take.segment_quat``
    holds them), and the Action's ``orient_unmeasured`` lists the rest;
    returns the Action.

    root_motion: ``'BONE'`` (the pelvis bone carries the path), ``'OBJECT'``
    (the armature object carries the ground path and heading, keyed as its
    ``location`` / ``rotation_quaternion``; the pelvis keeps height and sway)
    or ``'IN_PLACE'`` (no horizontal motion; the removed path keyed as the
    custom properties :data:`ROOT_KEYS`), see :mod:`core.root_motion`.
    ``fps``: the frames' rate (default the scene's), ``root_smooth``: the
    ground path's Gaussian sigma (s, ≥ 0; OBJECT and IN_PLACE only, recorded
    as the Action's ``orient_root_smoothing``).  The object's own transform
    is kept in ``obj[BASE_KEY]`` once it is animated, and restored for every
    bake.
    """
    mode = RM.parse_mode(root_motion, "root_motion")
    root_smooth = RM.parse_smoothing(root_smooth, "root_smoothing")
    M0 = base_matrix(obj)
    if BASE_KEY in obj.keys():
        obj.matrix_world = _to_blender_matrix(M0)   # a BONE/IN_PLACE bake after an OBJECT one
    solver = BoneSolver(obj, bone_map, seg_rest, base_matrix=M0)
    frames = np.asarray(frames, dtype=float)
    rot = solver.rotations(seg_quat)
    keyed = np.ones(B.N_SEGMENTS, bool) if measured is None else np.asarray(measured, bool).reshape(B.N_SEGMENTS)
    channels = []
    obj_channels = []
    loc = None
    if pelvis_pos is not None and solver.root >= 0:
        p_world = np.asarray(pelvis_pos, dtype=float) * float(root_scale) + np.asarray(root_offset, dtype=float)
        if mode == "BONE":
            loc = solver.root_location(p_world)
        else:
            pel = B.SEGMENT_INDEX["pelvis"]
            delta = Q.mul(Q.normalize(np.asarray(seg_quat, dtype=float)[:, pel]), Q.conj(solver.seg_rest[pel])[None])
            split = RM.split_root_motion(p_world, delta, fps or _scene_fps(obj), mode, root_smooth)
            if mode == "OBJECT":
                mats = RM.object_transforms(split, M0)
                loc = solver.root_location_moving(split.pelvis, mats)
                rot = solver.turn_roots(rot, split.heading).astype(np.float32)
                q_obj = Q.make_continuous(Q.mul(RM.heading_quat(split.heading), solver.obj_rot[None]), axis=0)
                obj_channels += [("location", i, "Object Transforms", mats[:, i, 3]) for i in range(3)]
                obj_channels += [("rotation_quaternion", i, "Object Transforms", q_obj[:, i]) for i in range(4)]
            else:
                loc = solver.root_location(split.pelvis)
                for key in ROOT_KEYS:
                    if key not in obj.keys():
                        obj[key] = 0.0
                vals = (split.removed[:, 0], split.removed[:, 1], split.heading)
                obj_channels += [(f'["{k}"]', 0, ROOT_GROUP, v) for k, v in zip(ROOT_KEYS, vals)]
    rot = np.asarray(rot, dtype=np.float32)
    for k, bone in enumerate(solver.bone_names):
        if not keyed[solver.segments[k]]:
            continue
        path = f'pose.bones["{bone}"].rotation_quaternion'
        for i in range(4):
            channels.append((path, i, bone, rot[:, k, i]))
    if loc is not None:
        loc = loc.astype(np.float32)
        path = f'pose.bones["{solver.root_bone}"].location'
        for i in range(3):
            channels.append((path, i, solver.root_bone, loc[:, i]))
    channels += [(pth, i, g, np.asarray(v, dtype=np.float32)) for pth, i, g, v in obj_channels]
    if contact_prob is not None and point_names:
        keys = ensure_contact_props(obj, point_names)
        cp = np.asarray(contact_prob, dtype=np.float32)
        for p, key in enumerate(keys):
            channels.append((f'["{key}"]', 0, CONTACT_GROUP, cp[:, p]))
    for pb_name in solver.bone_names:
        obj.pose.bones[pb_name].rotation_mode = "QUATERNION"
    if mode == "OBJECT":
        obj[BASE_KEY] = [float(v) for v in M0.ravel()]
        obj.rotation_mode = "QUATERNION"
    act, slot = _new_action(obj, name)
    write_channels(act, slot, frames, channels, progress)
    act.use_frame_range = False
    assign_action(obj, act, slot, stash=stash, frame_start=float(frames[0]) if len(frames) else 1.0)
    act["orient_frames"] = int(len(frames))
    act["orient_root_motion"] = mode
    if mode != "BONE":
        act["orient_root_smoothing"] = float(root_smooth)
    act["orient_unmeasured"] = ", ".join(B.SEGMENTS[i] for i in np.flatnonzero(~keyed))
    return act


def _to_blender_matrix(m):
    from mathutils import Matrix

    return Matrix([list(r) for r in np.asarray(m, dtype=float)])

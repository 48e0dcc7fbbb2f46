"""Retargeting: Orient's 15-segment motion onto any armature.

The target rig may differ from Orient's body model in rest pose (A-pose vs
T-pose), bone rolls, bone count (spine chains, clavicles, fingers, a
``root`` bone at the floor), names, proportions, and its object transform
(e.g. Mixamo FBX imports at 0.01 scale with a 90° rotation).  The method
transfers *world-space* segment rotations through the two rest poses:

1. **Rest alignment.**  For every mapped bone ``b`` (segment ``s``), its
   world rest rotation ``r_b`` is first turned about the vertical so that
   the rig faces the way the source body faces (``Y_f``, found from the
   hip line), then swung by the shortest rotation ``A_b`` that lays the bone
   along the source segment's rest direction ``d_s`` (proximal joint →
   child joint or end site).  The *aligned rest* ``a_b = A_b ⊗ Y_f* ⊗ r_b``
   is the target bone as it would sit if the rig stood in the source's rest
   pose; it keeps the rig's own roll (the shortest swing changes no twist),
   which is what keeps limbs from twisting.
2. **Motion.**  The source's world delta from its rest,
   ``D_s(n) = q_s(n) ⊗ q_s0*``, is applied in the world:
   ``q_b(n) = D_s(n) ⊗ a_b``  — i.e. target world rotation = source segment
   world rotation ⊗ (rest offset ``q_s0* ⊗ a_b`` between the two rest
   frames).  Bone directions therefore follow the source's segment
   directions exactly, whatever the rigs' rests and rolls.
3. **Unmapped bones** (extra spine links, clavicles, fingers, twist bones)
   keep their rest relation to their parent (identity pose basis).
4. **Root motion** is scaled by the ratio of leg lengths ``k = L_target /
   L_source`` (hip height above the sole in each rest pose):
   ``p_t(n) = o + k p_s(n) + D_pelvis(n) e`` where ``o`` is the rig object's
   origin and ``e`` the (un-yawed) rest offset between the target's pelvis
   bone head and the scaled source pelvis origin.  Feet then land where the
   source's feet land, scaled by ``k``, when the rig's proportions match the
   performer's; differences in proportion show up as foot offsets (no IK).
5. **Pose basis.**  Blender composes ``M_b = M_p · (R_p⁻¹ R_b) · basis_b``,
   so the keyed ``rotation_quaternion`` is
   ``basis_b = r_b* ⊗ r_p ⊗ q_p(n)* ⊗ q_b(n)`` and the root bone's
   ``location`` is ``R_b⁻¹ (head_arm(n) − rest_head_arm)`` in armature units.
   These keys are made in one place, :func:`orient_addon.keying.key_motion`
   (the importer's solver), fed the segment rests
   :func:`effective_seg_rest` that reproduce step 2 and the root path
   ``p_t`` of step 4.

The maths is numpy only (:func:`retarget_arrays` on a :class:`RigRest`), so
it is testable without Blender; :func:`rig_rest_from_object` reads a rest
description from a Blender armature and :func:`apply_retarget` keys the
result through :mod:`orient_addon.keying`.

Frames and units: world Z-up, metres, seconds; quaternions (w, x, y, z)
rotating local → world (see ``docs/architecture.md``).  Bone local frames are
Blender's (Y along the bone, X/Z set by the roll).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .compat import Q, body as _body, OrientInputError
from . import bonemap as _bonemap

SEGMENTS = _body.SEGMENTS
SEGMENT_INDEX = _body.SEGMENT_INDEX
PARENTS = _body.PARENTS
N_SEGMENTS = _body.N_SEGMENTS

#: The child whose origin defines a segment's direction (chest → head; the
#: leaves use their end site).
DIRECTION_CHILD = {
    "pelvis": "chest", "chest": "head",
    "upperarm_l": "forearm_l", "forearm_l": "hand_l",
    "upperarm_r": "forearm_r", "forearm_r": "hand_r",
    "thigh_l": "shank_l", "shank_l": "foot_l",
    "thigh_r": "shank_r", "shank_r": "foot_r",
}


@dataclass
class RigRest:
    """A target armature's rest pose, in world space (no bpy objects).

    names (B,) bone names, parents precede children; parents (B,) int
    (-1 = no parent); rest_rot (B, 4) world rest rotations (bone local →
    world, object transform included, scale removed); head / tail (B, 3)
    world rest positions, metres; connected (B,) bool (Blender ignores
    ``location`` on connected bones); obj_matrix (4, 4) the armature
    object's world matrix (armature space → world, may carry scale);
    rest_arm (B, 4, 4) ``bone.matrix_local`` (armature space).
    """

    names: list
    parents: np.ndarray
    rest_rot: np.ndarray
    head: np.ndarray
    tail: np.ndarray
    obj_matrix: np.ndarray
    rest_arm: np.ndarray
    connected: np.ndarray = None

    def __post_init__(self):
        self.names = list(self.names)
        self.parents = np.asarray(self.parents, dtype=int)
        self.rest_rot = Q.normalize(np.asarray(self.rest_rot, dtype=float))
        self.head = np.asarray(self.head, dtype=float)
        self.tail = np.asarray(self.tail, dtype=float)
        self.obj_matrix = np.asarray(self.obj_matrix, dtype=float)
        self.rest_arm = np.asarray(self.rest_arm, dtype=float)
        if self.connected is None:
            self.connected = np.zeros(len(self.names), bool)
        self.connected = np.asarray(self.connected, dtype=bool)
        self.index = {n: i for i, n in enumerate(self.names)}

    @classmethod
    def from_armature_space(cls, names, parents, matrix_local, length, obj_matrix=None, connected=None):
        """Build from Blender-style data: ``matrix_local`` (B, 4, 4) bone rest
        matrices in armature space, ``length`` (B,) bone lengths (armature
        units), ``obj_matrix`` (4, 4) the object's world matrix."""
        M = np.asarray(matrix_local, dtype=float)
        O = np.eye(4) if obj_matrix is None else np.asarray(obj_matrix, dtype=float)
        R_obj, _ = _polar(O[:3, :3])
        rest_rot = Q.from_matrix(R_obj[None] @ M[:, :3, :3])
        head = (O[:3, :3] @ M[:, :3, 3].T).T + O[:3, 3]
        tail_arm = M[:, :3, 3] + M[:, :3, 1] * np.asarray(length, dtype=float)[:, None]
        tail = (O[:3, :3] @ tail_arm.T).T + O[:3, 3]
        return cls(names, parents, rest_rot, head, tail, O, M, connected)


@dataclass
class RetargetResult:
    """The retarget's world-space targets (the keys themselves are made by
    :func:`orient_addon.keying.key_motion` from :func:`effective_seg_rest`
    and ``root_world``, see :func:`apply_retarget`).

    root_bone: the bone that carries root motion; world_quat (N, B, 4) every
    rig bone's world rotation per frame; root_world (N, 3) the root bone's
    world head, metres; scale: the leg-length ratio ``k``; mapping:
    {segment: bone}; info: the yaw and the aligned rest rotations.
    """

    root_bone: str
    world_quat: np.ndarray
    root_world: np.ndarray
    scale: float
    mapping: dict
    info: dict = field(default_factory=dict)


def _polar(m):
    """Rotation and scale factors of a 3×3 matrix (columns normalised)."""
    s = np.linalg.norm(m, axis=0)
    s = np.where(s > 0, s, 1.0)
    R = m / s
    u, _, vt = np.linalg.svd(R)
    R = u @ vt
    if np.linalg.det(R) < 0:
        u[:, -1] *= -1
        R = u @ vt
    return R, s


def source_rest_directions(body):
    """Unit rest directions (15, 3) of every segment in world axes
    (proximal joint → :data:`DIRECTION_CHILD` origin, or the end site for
    head/hands/feet); NaN rows where a segment has no direction."""
    j = body.rest_joints()
    ends = body.rest_ends()
    d = np.full((N_SEGMENTS, 3), np.nan)
    for s, name in enumerate(SEGMENTS):
        if name in DIRECTION_CHILD:
            v = j[SEGMENT_INDEX[DIRECTION_CHILD[name]]] - j[s]
        elif name in ends:
            v = ends[name] - j[s]
        else:
            continue
        n = np.linalg.norm(v)
        if n > 1e-6:
            d[s] = v / n
    return d


def _yaw_to(v_from, v_to):
    """Rotation about world Z taking the horizontal part of ``v_from`` onto
    that of ``v_to``."""
    a = np.arctan2(v_to[1], v_to[0]) - np.arctan2(v_from[1], v_from[0])
    return Q.from_axis_angle([0.0, 0.0, 1.0], a)


def target_direction(rig: RigRest, b: int, segment: str, mapping: dict):
    """The rig's rest vector (world) that stands for a segment's direction:
    from bone ``b``'s head to the head of the bone mapped to the segment's
    :data:`DIRECTION_CHILD` (e.g. hips → spine bone carrying the chest), or,
    for leaves (head, hands, feet), to the farthest tail of ``b``'s
    sub-tree (toe tip, finger tip, head top).  Using these rather than the
    bone's own axis keeps intermediate bones (toe, extra spine links) where
    they belong."""
    child = DIRECTION_CHILD.get(segment)
    if child and mapping.get(child) in rig.index:
        return rig.head[rig.index[mapping[child]]] - rig.head[b]
    sub = [b] + [c for c in range(len(rig.names)) if _is_descendant(rig, c, b)]
    d = rig.tail[sub] - rig.head[b]
    return d[np.argmax(np.linalg.norm(d, axis=1))]


def rig_leg_length(rig: RigRest, mapping: dict) -> float:
    """Hip height above the lowest point of the feet in the rig's rest pose
    (world metres), mean of both legs; the hips are the thigh bones' heads."""
    hips = [rig.head[rig.index[mapping[k]], 2] for k in ("thigh_l", "thigh_r") if k in mapping]
    if not hips:
        raise OrientInputError("--rig", None, "a bone map with thigh_l/thigh_r bones", sorted(mapping))
    feet = [k for k in ("foot_l", "foot_r", "shank_l", "shank_r") if k in mapping]
    low = []
    for k in feet:
        i = rig.index[mapping[k]]
        kids = [c for c in range(len(rig.names)) if _is_descendant(rig, c, i)]
        pts = np.concatenate([rig.head[[i] + kids], rig.tail[[i] + kids]])
        low.append(pts[:, 2].min())
    sole = min(low) if low else rig.obj_matrix[2, 3]
    return float(np.mean(hips) - sole)


def _is_descendant(rig, c, i):
    p = rig.parents[c]
    while p >= 0:
        if p == i:
            return True
        p = rig.parents[p]
    return False


@dataclass
class RetargetMap:
    """The per-rig constants of a retarget (steps 1 and 4 of the module
    docstring), so the same retarget runs over a whole take
    (:func:`retarget_arrays`) or one live frame at a time
    (:meth:`root_world` inside :meth:`orient_addon.keying.BoneSolver.apply_pose`).

    mapping: {segment: bone} (bones of the rig only); bone_seg: {rig bone
    index: segment index}; yaw (4,) the facing turn ``Y_f``; aligned (B, 4)
    the aligned rests ``a_b``; scale ``k``; origin (3,) the rig object's
    origin; e (3,) the pelvis offset; root_bone: the bone carrying root
    motion; root_segment: its segment index; src_rest (15, 4) the source
    body's segment rests.
    """

    mapping: dict
    bone_seg: dict
    yaw: np.ndarray
    aligned: np.ndarray
    scale: float
    origin: np.ndarray
    e: np.ndarray
    root_bone: str
    root_segment: int
    src_rest: np.ndarray
    leg_length_source: float

    def root_world(self, seg_quat, pelvis_pos):
        """World head (N, 3) of the root bone: ``o + k p + D_root e`` for
        segment rotations (N, 15, 4) and the source pelvis path (N, 3)."""
        q = Q.normalize(np.asarray(seg_quat, dtype=float))
        d_root = Q.mul(q[:, self.root_segment], Q.conj(self.src_rest[self.root_segment])[None])
        return self.origin + self.scale * np.asarray(pelvis_pos, dtype=float) + Q.rotate(d_root, self.e)


def retarget_map(body, rig: RigRest, mapping: dict, scale=None, root_segment="pelvis") -> RetargetMap:
    """The constants of retargeting ``body``'s motion onto ``rig`` (see
    :class:`RetargetMap`); raises OrientInputError without a root bone."""
    mapping = {s: b for s, b in mapping.items() if b and b in rig.index}
    if root_segment not in mapping:
        raise OrientInputError("--rig", None, f"a bone for the {root_segment} segment in the bone map",
                               ", ".join(sorted(mapping)) or "no mapped bones")
    bone_seg = {rig.index[b]: SEGMENT_INDEX[s] for s, b in mapping.items()}

    # 1. rest alignment -------------------------------------------------
    src_dir = source_rest_directions(body)
    jr = body.rest_joints()
    if "thigh_l" in mapping and "thigh_r" in mapping:
        lr_src = jr[SEGMENT_INDEX["thigh_l"]] - jr[SEGMENT_INDEX["thigh_r"]]
        lr_tgt = rig.head[rig.index[mapping["thigh_l"]]] - rig.head[rig.index[mapping["thigh_r"]]]
        yaw = _yaw_to(lr_tgt, lr_src)          # takes the rig's facing onto the source's
    else:
        yaw = Q.IDENTITY.copy()
    aligned = Q.mul(yaw[None], rig.rest_rot)    # un-yawed rig rest (B, 4)
    for b, s in bone_seg.items():
        t_dir = Q.rotate(yaw, target_direction(rig, b, SEGMENTS[s], mapping))
        if np.isfinite(src_dir[s, 0]) and np.linalg.norm(t_dir) > 1e-9:
            aligned[b] = Q.mul(Q.from_two_vectors(t_dir, src_dir[s]), aligned[b])

    # 4. root motion constants ---------------------------------------------
    L_src = body.leg_length()
    k = float(scale) if scale is not None else rig_leg_length(rig, mapping) / L_src
    root_b = rig.index[mapping[root_segment]]
    origin = rig.obj_matrix[:3, 3]
    # source rest pelvis origin above the floor: the sole is the lowest rest point
    sole = body.rest_points()[:, 2].min()
    p_src0 = np.array([0.0, 0.0, -sole])          # pelvis origin relative to the floor point under it
    head0 = Q.rotate(yaw, rig.head[root_b] - origin)
    e = head0 - k * p_src0
    return RetargetMap(dict(mapping), bone_seg, yaw, aligned, k, np.array(origin, dtype=float), e,
                       rig.names[root_b], SEGMENT_INDEX[root_segment], np.array(body.rest_quat, dtype=float),
                       float(L_src))


def retarget_arrays(body, seg_quat, pelvis_pos, rig: RigRest, mapping: dict, scale=None, root_segment="pelvis"):
    """Retarget a motion onto a rig (see the module docstring for the maths).

    Parameters
    ----------
    body: core.body.BodyModel, the source performer (rest pose, proportions).
    seg_quat: (N, 15, 4) source segment world rotations.
    pelvis_pos: (N, 3) source pelvis origin in the world, metres.
    rig: the target's rest description.
    mapping: {segment: bone name} (see :mod:`orient_addon.bonemap`).
    scale: root-motion scale; default the leg-length ratio.

    Returns a :class:`RetargetResult`.  Vectorised over frames; the loop
    runs over the rig's bones only.
    """
    seg_quat = Q.normalize(np.asarray(seg_quat, dtype=float))
    n = len(seg_quat)
    rm = retarget_map(body, rig, mapping, scale=scale, root_segment=root_segment)

    # 2-3. world rotations per bone, parents first -------------------------
    delta = Q.mul(seg_quat, Q.conj(rm.src_rest)[None])          # (N, 15, 4) D_s(n)
    B = len(rig.names)
    world = np.empty((n, B, 4))
    for b in range(B):
        p = rig.parents[b]
        if b in rm.bone_seg:
            world[:, b] = Q.mul(delta[:, rm.bone_seg[b]], rm.aligned[b][None])
        elif p >= 0:
            rel = Q.mul(Q.conj(rig.rest_rot[p]), rig.rest_rot[b])
            world[:, b] = Q.mul(world[:, p], rel[None])
        else:
            world[:, b] = rig.rest_rot[b]
    # (the facing correction lives in ``aligned`` only: the rig follows the
    # source's world heading and path, whichever way it was built facing)

    # 4. root motion ---------------------------------------------------------
    root_world = rm.root_world(seg_quat, pelvis_pos)
    # (pose-basis quaternions and the root bone's location keys are made in
    # one place, keying.key_motion, from effective_seg_rest and root_world)
    return RetargetResult(rm.root_bone, world, root_world, rm.scale, dict(rm.mapping),
                          {"leg_length_source": rm.leg_length_source, "yaw": rm.yaw, "aligned": rm.aligned})


def effective_seg_rest(result: RetargetResult, rig: RigRest, body):
    """The segment rest orientations (15, 4) that make
    :func:`orient_addon.keying.key_motion` reproduce this retarget:
    ``X_s = r_b ⊗ a_b* ⊗ q_s0`` (so that ``q_s ⊗ X_s* ⊗ r_b = D_s ⊗ a_b``).
    Unmapped segments keep the body's rest."""
    out = np.array(body.rest_quat, dtype=float, copy=True)
    aligned = result.aligned if isinstance(result, RetargetMap) else result.info["aligned"]
    for s, bname in result.mapping.items():
        b = rig.index[bname]
        a_b = aligned[b]
        out[SEGMENT_INDEX[s]] = Q.mul(Q.mul(rig.rest_rot[b], Q.conj(a_b)), body.rest_quat[SEGMENT_INDEX[s]])
    return Q.normalize(out)


# ------------------------------------------------------------------ bpy side
def rig_rest_from_object(obj) -> RigRest:
    """Read an armature object's rest pose (bone order = parents first)."""
    bones = list(obj.data.bones)
    order = []
    seen = set()

    def visit(b):
        order.append(b)
        seen.add(b.name)
        for c in b.children:
            visit(c)

    for b in bones:
        if b.parent is None:
            visit(b)
    index = {b.name: i for i, b in enumerate(order)}
    names = [b.name for b in order]
    parents = [index[b.parent.name] if b.parent is not None else -1 for b in order]
    ml = np.array([np.array(b.matrix_local) for b in order])
    length = np.array([b.length for b in order])
    connected = np.array([bool(b.use_connect) for b in order])
    from . import keying

    # the object's own transform (saved once root motion animates it, see keying.base_matrix)
    return RigRest.from_armature_space(names, parents, ml, length, keying.base_matrix(obj), connected)


def resolve_mapping(obj, preset=None) -> dict:
    """{segment: bone} for an armature: a preset name from
    :data:`orient_addon.bonemap.PRESETS` (case-insensitive) or, with None,
    the best auto-detected preset.  Raises OrientInputError if fewer than
    the pelvis and both legs are found."""
    names = [b.name for b in obj.data.bones]
    if preset is None or str(preset).upper() == "AUTO":
        pid, mapping, score = _bonemap.detect(names)
    else:
        pid = str(preset).upper()
        if pid not in _bonemap.PRESETS:
            raise OrientInputError("--rig", None, "a bone-map preset (" + ", ".join(
                p.lower() for p in _bonemap.PRESETS) + ")", preset)
        mapping = _bonemap.resolve(_bonemap.PRESETS[pid], names)
    needed = ("pelvis", "thigh_l", "thigh_r")
    missing = [s for s in needed if s not in mapping]
    if missing:
        raise OrientInputError(f"armature {obj.name!r}", None,
                               f"bones for {', '.join(missing)} (bone map {pid.lower()})",
                               ", ".join(names[:8]) + (" ..." if len(names) > 8 else ""))
    return mapping


def live_solver(obj, body, mapping):
    """A :class:`orient_addon.keying.BoneSolver` that poses ``obj`` live
    exactly as :func:`apply_retarget` keys it: the effective segment rests
    of the retarget and its root path (:meth:`RetargetMap.root_world`)."""
    from . import keying

    rig = rig_rest_from_object(obj)
    rm = retarget_map(body, rig, mapping)
    solver = keying.BoneSolver(obj, rm.mapping, effective_seg_rest(rm, rig, body), base_matrix=keying.base_matrix(obj))
    solver.root_transform = rm.root_world
    solver.retarget = rm
    return solver


def apply_retarget(obj, body, frames, seg_quat, pelvis_pos, name, mapping=None, preset=None, scale=None,
                   contact_prob=None, point_names=None, stash=True, measured=None, root_motion="BONE", fps=None,
                   progress=None, foot_lock_prob=None, root_smooth=None):
    """Retarget a motion onto armature ``obj`` and key it into a new Action
    (through :func:`orient_addon.keying.key_motion`, bulk keys, slotted on
    4.4+).  Returns ``(action, RetargetResult)``.

    frames (N,) frame numbers; seg_quat (N, 15, 4) source segment world
    rotations; pelvis_pos (N, 3) source pelvis world path, metres;
    measured (15,) bool or None: key only these segments' bones
    (:func:`orient_addon.keying.key_motion`).  ``foot_lock_prob`` (N, P):
    the tracker's contact probabilities — the feet are IK-locked where they
    are in contact (:mod:`.footlock`).  ``root_smooth``: the ground path's
    Gaussian sigma (s) for ``root_motion`` OBJECT / IN_PLACE (None: the
    default, :data:`core.root_motion.DEFAULT_SMOOTH_S`).
    """
    from . import keying

    if mapping is None:
        mapping = resolve_mapping(obj, preset)
    rig = rig_rest_from_object(obj)
    res = retarget_arrays(body, seg_quat, pelvis_pos, rig, mapping, scale=scale)
    seg_rest = effective_seg_rest(res, rig, body)
    if foot_lock_prob is not None:
        from . import footlock

        rm = retarget_map(body, rig, mapping, scale=scale)
        seg_quat, res.root_world, lock = footlock.apply_foot_lock(
            rig, rm, body, seg_quat, res.root_world, foot_lock_prob, fps or keying._scene_fps(obj))
        res.info["foot_lock"] = lock
    act = keying.key_motion(obj, frames, seg_quat, res.root_world, res.mapping, name, seg_rest=seg_rest,
                            contact_prob=contact_prob, point_names=point_names, stash=stash, measured=measured,
                            root_motion=root_motion, fps=fps, progress=progress,
                            root_smooth=keying.RM.DEFAULT_SMOOTH_S if root_smooth is None else root_smooth)
    act["orient_retarget_scale"] = float(res.scale)
    return act, res


# ------------------------------------------------------------ rig templates
def _template_points(body):
    """Named rest points of ``body`` (world, soles on z = 0, T-pose)."""
    j = body.rest_joints()
    ends = body.rest_ends()
    pts = body.rest_points()
    lift = np.array([0.0, 0.0, -min(float(pts[:, 2].min()), float(j[:, 2].min()))])
    P = {f"j:{s}": j[i] + lift for i, s in enumerate(SEGMENTS)}
    P.update({f"end:{k}": v + lift for k, v in ends.items()})
    for side in "lr":
        P[f"ball_{side}"] = pts[body.point_index(f"ball_{side}")] + lift
    c, h = P["j:chest"], P["j:head"]
    P["neckbase"] = c + 0.8 * (h - c)
    P["floor"] = np.zeros(3)
    P["floor_fwd"] = np.array([0.0, -0.2 * body.height(), 0.0])
    for a, b, t in (("pelvis", "chest", 1 / 3), ("pelvis", "chest", 2 / 3), ("chest", "head", 0.4)):
        P[f"{a}>{b}@{t:.2f}"] = P[f"j:{a}"] + t * (P[f"j:{b}"] - P[f"j:{a}"])
    return P


def _limbs(fmt, parent_of_arm, names):
    """Arm and leg bones for both sides: ``names`` = (clavicle, upperarm,
    forearm, hand, thigh, shank, foot, toe) stems; ``fmt(stem, side)``."""
    out = []
    for side in "lr":
        cl, ua, fa, ha, th, sh, ft, to = (fmt(n, side) for n in names)
        out += [
            (cl, parent_of_arm, "neckbase", f"j:upperarm_{side}"),
            (ua, cl, f"j:upperarm_{side}", f"j:forearm_{side}"),
            (fa, ua, f"j:forearm_{side}", f"j:hand_{side}"),
            (ha, fa, f"j:hand_{side}", f"end:hand_{side}"),
            (th, None, f"j:thigh_{side}", f"j:shank_{side}"),
            (sh, th, f"j:shank_{side}", f"j:foot_{side}"),
            (ft, sh, f"j:foot_{side}", f"ball_{side}"),
            (to, ft, f"ball_{side}", f"end:foot_{side}"),
        ]
    return out


def template_spec(preset: str):
    """(bone, parent, head point, tail point) rows of a rig template."""
    if preset == "mixamo":
        m = "mixamorig:"
        trunk = [
            (m + "Hips", None, "j:pelvis", "pelvis>chest@0.33"),
            (m + "Spine", m + "Hips", "pelvis>chest@0.33", "j:chest"),
            (m + "Spine1", m + "Spine", "j:chest", "chest>head@0.40"),
            (m + "Spine2", m + "Spine1", "chest>head@0.40", "neckbase"),
            (m + "Neck", m + "Spine2", "neckbase", "j:head"),
            (m + "Head", m + "Neck", "j:head", "end:head"),
        ]
        side = {"l": "Left", "r": "Right"}
        limbs = _limbs(lambda n, s: m + side[s] + n, m + "Spine2",
                       ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase"))
        limbs = [(b, p or m + "Hips", h, t) for b, p, h, t in limbs]
        return trunk + limbs
    if preset == "unreal":
        trunk = [
            ("root", None, "floor", "floor_fwd"),
            ("pelvis", "root", "j:pelvis", "pelvis>chest@0.33"),
            ("spine_01", "pelvis", "pelvis>chest@0.33", "pelvis>chest@0.67"),
            ("spine_02", "spine_01", "pelvis>chest@0.67", "j:chest"),
            ("spine_03", "spine_02", "j:chest", "neckbase"),
            ("neck_01", "spine_03", "neckbase", "j:head"),
            ("head", "neck_01", "j:head", "end:head"),
        ]
        limbs = _limbs(lambda n, s: f"{n}_{s}", "spine_03",
                       ("clavicle", "upperarm", "lowerarm", "hand", "thigh", "calf", "foot", "ball"))
        limbs = [(b, p or "pelvis", h, t) for b, p, h, t in limbs]
        return trunk + limbs
    raise OrientInputError("--rig", None, "one of " + ", ".join(("mixamo", "unreal", "rigify")), preset)


def build_rig_template(context, preset: str, body, name=None):
    """A target rig for ``--rig PRESET``, sized for ``body``:

    * ``mixamo`` — Mixamo bone names and hierarchy (Hips, Spine…Spine2,
      Neck, Head, Shoulder/Arm/ForeArm/Hand, UpLeg/Leg/Foot/ToeBase), T-pose;
    * ``unreal`` — Unreal Mannequin names (root at the floor, pelvis,
      spine_01…03, neck_01, head, clavicle/upperarm/lowerarm/hand,
      thigh/calf/foot/ball), T-pose;
    * ``rigify`` — Blender's own Rigify human metarig (its A-ish rest pose,
      rolls, spine chain and fingers), added with the bundled Rigify add-on.

    Returns the armature object (linked to the scene, at the origin)."""
    import bpy
    from mathutils import Vector

    preset = preset.lower()
    if preset == "rigify":
        import addon_utils

        addon_utils.enable("rigify", default_set=False)
        with context.temp_override():
            bpy.ops.object.armature_human_metarig_add()
        obj = context.view_layer.objects.active
        if bpy.context.object and bpy.context.object.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        obj.name = name or "rigify_metarig"
        return obj
    spec = template_spec(preset)
    P = _template_points(body)
    arm = bpy.data.armatures.new(name or f"{preset}_rig")
    obj = bpy.data.objects.new(name or f"{preset}_rig", arm)
    context.scene.collection.objects.link(obj)
    view_layer = context.view_layer
    view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        made = {}
        for bone, parent, h, t in spec:
            eb = arm.edit_bones.new(bone)
            eb.head = Vector(P[h])
            eb.tail = Vector(P[t])
            eb.roll = 0.0
            if parent:
                eb.parent = made[parent]
            made[bone] = eb
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    return obj

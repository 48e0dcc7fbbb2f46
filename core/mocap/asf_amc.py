"""Acclaim ASF/AMC reader (the CMU Graphics Lab originals).

ASF (skeleton): ``:units`` (``length`` is the inverse of the length unit in
inches when ``mass 1.0`` as in CMU — ``length 0.45`` → 1 unit = (1/0.45) in =
0.05644 m; ``angle deg|rad``), ``:root`` (``order`` of the AMC root values,
``axis`` order of the root rotation, rest ``position`` / ``orientation``),
``:bonedata`` (``direction`` unit vector and ``length`` in the rest pose,
global axes; ``axis a b c ORDER`` — the bone's local frame C in global axes;
``dof`` — the order of the AMC values), ``:hierarchy``.

AMC (motion): a frame number line, then one line per bone with its dof
values (degrees).  Forward kinematics, per bone ``b`` with parent ``p``::

    M_b   = C_b · E_b(dof values) · C_bᵀ          (global axes, rest-relative)
    W_b   = W_p · M_b                               (W_root = C_r E_r C_rᵀ)
    end_b = start_b + length_b · W_b · direction_b, start_b = end_p

where ``E`` applies the listed dofs in order (``rx ry rz`` → Rz·Ry·Rx) and
``C`` the ``axis`` angles in their order (``XYZ`` → Rz·Ry·Rx).  The segment
orientation we report is ``W_b`` (rest-relative: source local frames are
world-aligned in the ASF rest pose, like BVH), mapped Y-up → Z-up.
Source joint positions are bone *starts* named by the bone (the convention
of the CMU BVH conversions, whose joint ``lfemur`` sits at the hip), plus the
root and the ends of leaf bones (``"<bone>.end"``).

Reference: Acclaim ASF/AMC file format specification (Acclaim Entertainment
1994), as distributed with the CMU database (mocap.cs.cmu.edu).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import quat as Q
from ..errors import OrientInputError
from . import _common as C

def _euler_order_ok(order: str) -> bool:
    """An Euler axis order of X/Y/Z letters with no axis twice in a row
    (what :func:`core.quat.from_euler` accepts), e.g. ``XYZ`` or ``ZXZ``."""
    return bool(re.fullmatch(r"[XYZ]{3}", order)) and order[0] != order[1] and order[1] != order[2]


_DOF_AXIS = {"rx": "X", "ry": "Y", "rz": "Z", "tx": "X", "ty": "Y", "tz": "Z", "l": None}


@dataclass
class ASFSkeleton:
    """A parsed ASF skeleton.  Index 0 is the root."""

    names: list
    parents: list
    direction: np.ndarray  # (J, 3) unit, global rest axes
    length: np.ndarray  # (J,) ASF length units
    axis_q: np.ndarray  # (J, 4) C_b
    dofs: list  # per bone: list of 'rx'/'ry'/'rz'/...
    root_order: list  # e.g. ['TX','TY','TZ','RX','RY','RZ']
    root_axis: str
    root_position: np.ndarray
    length_unit_m: float
    angle_deg: bool
    path: str = ""
    meta: dict = field(default_factory=dict)


def _read_text(path, what):
    try:
        return Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise OrientInputError(path, None, f"a readable {what} file", e.strerror or str(e)) from None


def _floats(path, ln, parts, k, what):
    try:
        v = [float(x) for x in parts]
    except ValueError:
        raise OrientInputError(path, f"line {ln}", what, " ".join(parts)) from None
    if len(v) != k or not np.all(np.isfinite(v)):
        raise OrientInputError(path, f"line {ln}", what, " ".join(parts))
    return v


def read_asf(path) -> ASFSkeleton:
    """Parse an ASF file; :class:`OrientInputError` names the line."""
    path = Path(path)
    lines = _read_text(path, "ASF").splitlines()
    section = None
    units = {"mass": 1.0, "length": 1.0, "angle": "deg"}
    root = {"order": ["TX", "TY", "TZ", "RX", "RY", "RZ"], "axis": "XYZ", "position": [0, 0, 0],
            "orientation": [0, 0, 0]}
    bones = []
    cur = None
    hierarchy = []
    saw_bonedata = False
    for ln, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith(":"):
            key = line.split()[0][1:].lower()
            section = key
            if key == "bonedata":
                saw_bonedata = True
            continue
        parts = line.split()
        kw = parts[0].lower()
        if section == "units":
            if kw in ("mass", "length"):
                units[kw] = _floats(path, ln, parts[1:2], 1, f"a number for {kw}")[0]
            elif kw == "angle":
                units["angle"] = parts[1].lower() if len(parts) > 1 else "deg"
        elif section == "root":
            if kw == "order":
                root["order"] = [p.upper() for p in parts[1:]]
            elif kw == "axis":
                root["axis"] = parts[1].upper() if len(parts) > 1 else "XYZ"
            elif kw in ("position", "orientation"):
                root[kw] = _floats(path, ln, parts[1:], 3, f"3 numbers for root {kw}")
        elif section == "bonedata":
            if kw == "begin":
                cur = {"line": ln, "dof": [], "axis": ([0.0, 0.0, 0.0], "XYZ")}
            elif kw == "end":
                if cur is None:
                    raise OrientInputError(path, f"line {ln}", "'begin' before 'end'", line)
                for req in ("name", "direction", "length"):
                    if req not in cur:
                        raise OrientInputError(path, f"line {ln}", f"'{req}' in the bone starting at line {cur['line']}", "end")
                bones.append(cur)
                cur = None
            elif cur is None:
                raise OrientInputError(path, f"line {ln}", "'begin' before bone data", line)
            elif kw == "name":
                if len(parts) < 2:
                    raise OrientInputError(path, f"line {ln}", "a bone name", line)
                cur["name"] = parts[1]
            elif kw == "id":
                pass
            elif kw == "direction":
                d = np.array(_floats(path, ln, parts[1:4], 3, "3 numbers for direction"))
                cur["direction"] = d / (np.linalg.norm(d) or 1.0)
            elif kw == "length":
                cur["length"] = _floats(path, ln, parts[1:2], 1, "a number for length")[0]
            elif kw == "axis":
                order = parts[4].upper() if len(parts) > 4 else "XYZ"
                if not _euler_order_ok(order):
                    raise OrientInputError(path, f"line {ln}", "an axis order like XYZ (no axis twice in a row)", order)
                cur["axis"] = (_floats(path, ln, parts[1:4], 3, "3 axis angles"), order)
            elif kw == "dof":
                d = [p.lower() for p in parts[1:]]
                for x in d:
                    if x not in _DOF_AXIS:
                        raise OrientInputError(path, f"line {ln}", "dof names rx ry rz tx ty tz l", x)
                if len(set(d)) != len(d):
                    raise OrientInputError(path, f"line {ln}", "each dof at most once", " ".join(d))
                cur["dof"] = d
            # limits / bodymass / cofmass: not needed
        elif section == "hierarchy":
            if kw in ("begin", "end"):
                continue
            hierarchy.append((ln, parts))
    if not saw_bonedata or not bones:
        raise OrientInputError(path, None, "an ASF file with a :bonedata section", "no bones")
    names = ["root"] + [b["name"] for b in bones]
    if len(set(names)) != len(names):
        raise OrientInputError(path, None, "unique bone names", ", ".join(names))
    index = {n: i for i, n in enumerate(names)}
    parent = [-1] * len(names)
    for ln, parts in hierarchy:
        if parts[0] not in index:
            raise OrientInputError(path, f"line {ln}", "a known bone as hierarchy parent", parts[0])
        for ch in parts[1:]:
            if ch not in index:
                raise OrientInputError(path, f"line {ln}", "known bones as hierarchy children", ch)
            parent[index[ch]] = index[parts[0]]
    unattached = [names[i] for i in range(1, len(names)) if parent[i] < 0]
    if unattached:
        raise OrientInputError(path, ":hierarchy", "every bone attached to the tree", ", ".join(unattached))
    # order so that parents precede children
    order, seen = [], set()

    def visit(i, depth=0):
        if depth > len(names):
            raise OrientInputError(path, ":hierarchy", "a tree without cycles", names[i])
        if i in seen:
            return
        if parent[i] >= 0:
            visit(parent[i], depth + 1)
        seen.add(i)
        order.append(i)

    for i in range(len(names)):
        visit(i)
    remap = {old: new for new, old in enumerate(order)}
    angle_deg = not units["angle"].startswith("rad")
    to_rad = np.pi / 180.0 if angle_deg else 1.0
    direction = np.zeros((len(names), 3))
    length = np.zeros(len(names))
    axis_q = np.tile(Q.IDENTITY, (len(names), 1))
    dofs = [[] for _ in names]
    root_axis = root["axis"]
    if not _euler_order_ok(root_axis):
        raise OrientInputError(path, ":root axis", "an axis order like XYZ (no axis twice in a row)", root_axis)
    used = "".join(ax for ax in root_axis if "R" + ax in root["order"])
    if any(a == b for a, b in zip(used, used[1:])):
        raise OrientInputError(path, ":root order", f"root rotations that do not repeat an axis in a row "
                               f"in the axis order {root_axis}", " ".join(root["order"]))
    axis_q[0] = Q.from_euler(root_axis.lower(), np.asarray(root["orientation"]) * to_rad)
    for b in bones:
        i = index[b["name"]]
        direction[i] = b["direction"]
        length[i] = b["length"]
        ang, ordr = b["axis"]
        axis_q[i] = Q.from_euler(ordr.lower(), np.asarray(ang) * to_rad)
        dofs[i] = b["dof"]
    perm = np.array(order)
    # CMU convention: length unit = inches / length (mass 1.0)
    length_unit_m = 0.0254 / units["length"] if units["length"] > 0 else C.CMU_UNIT_M
    return ASFSkeleton(
        names=[names[i] for i in perm],
        parents=[remap[parent[i]] if parent[i] >= 0 else -1 for i in perm],
        direction=direction[perm], length=length[perm], axis_q=axis_q[perm],
        dofs=[dofs[i] for i in perm], root_order=root["order"], root_axis=root_axis,
        root_position=np.asarray(root["position"], dtype=float), length_unit_m=length_unit_m,
        angle_deg=angle_deg, path=os.fspath(path),
        meta={"asf_units": units},
    )


def read_amc_values(path, skel: ASFSkeleton):
    """Parse an AMC file into per-bone value arrays {bone: (N, k)}.

    Every frame must list each bone that has dofs at most once, with as many
    numbers as its dofs; bones absent from a frame keep zero (CMU files omit
    none).  Raises :class:`OrientInputError` with the line number.
    """
    path = Path(path)
    text = _read_text(path, "AMC")
    lines = text.splitlines()
    index = {n: i for i, n in enumerate(skel.names)}
    width = {n: (len(skel.root_order) if n == "root" else len(skel.dofs[i])) for n, i in index.items()}
    # header: lines starting with '#' or ':' before the first frame number
    k = 0
    while k < len(lines) and (not lines[k].strip() or lines[k].lstrip()[:1] in ("#", ":")):
        k += 1
    # collect (frame, bone, values) — one pass over lines
    frames = []
    cur = None
    for ln in range(k + 1, len(lines) + 1):
        s = lines[ln - 1].strip()
        if not s:
            continue
        parts = s.split()
        if len(parts) == 1 and parts[0].isdigit():
            cur = {}
            frames.append((ln, int(parts[0]), cur))
            continue
        if cur is None:
            raise OrientInputError(path, f"line {ln}", "a frame number before bone values", s)
        bone = parts[0]
        if bone not in index:
            raise OrientInputError(path, f"line {ln}", f"a bone of {os.path.basename(skel.path)}", bone)
        if bone in cur:
            raise OrientInputError(path, f"line {ln}", f"bone {bone} once per frame", bone)
        w = width[bone]
        if len(parts) - 1 != w:
            raise OrientInputError(path, f"line {ln}", f"{w} values for {bone}", f"{len(parts) - 1} values")
        cur[bone] = (ln, parts[1:])
    if not frames:
        raise OrientInputError(path, f"line {k + 1}", "AMC frames (a frame number then bone lines)", "no frames")
    n = len(frames)
    last_ln, _, last = frames[-1]
    # a frame cut short at the end of the file is a truncated file
    need = [b for b in index if width[b] > 0 and b in frames[0][2]]
    if n > 1 and set(last) != set(need):
        missing = sorted(set(need) - set(last))
        if missing:
            raise OrientInputError(path, f"line {last_ln}", f"values for every bone in frame {frames[-1][1]} "
                                   "(truncated AMC)", "missing " + ", ".join(missing[:4]))
    values = {}
    for bone, w in width.items():
        if w == 0:
            continue
        arr = np.zeros((n, w))
        rows, toks = [], []
        for fi, (_, _, fr) in enumerate(frames):
            if bone in fr:
                rows.append(fi)
                toks.extend(fr[bone][1])
        if rows:
            try:
                arr[rows] = np.array(toks, dtype=float).reshape(len(rows), w)
            except ValueError:
                for fi in rows:
                    ln, t = frames[fi][2][bone]
                    _floats(path, ln, t, w, f"{w} numbers for {bone}")
                raise
        if not np.all(np.isfinite(arr)):
            fi = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
            raise OrientInputError(path, f"line {frames[fi][2][bone][0]}", f"finite numbers for {bone}", "nan/inf")
        values[bone] = arr
    return values, [f[1] for f in frames]


def amc_world(skel: ASFSkeleton, values):
    """World start positions (N, J, 3) and rest-relative orientations
    (N, J, 4) of every bone, plus leaf-bone ends (N, E, 3) and their bone
    indices: ASF units, the file's Y-up axes."""
    J = len(skel.names)
    n = next(iter(values.values())).shape[0]
    to_rad = np.pi / 180.0 if skel.angle_deg else 1.0
    W = np.zeros((n, J, 4))
    start = np.zeros((n, J, 3))
    end = np.zeros((n, J, 3))
    rv = values.get("root", np.zeros((n, len(skel.root_order))))
    root_t = np.zeros((n, 3))  # AMC root translation is absolute (the ASF rest position is not added)
    rot_angles, rot_order = [], ""
    for k, ch in enumerate(skel.root_order):
        if ch.startswith("T"):
            root_t[:, "XYZ".index(ch[1])] = rv[:, k]
    # the root rotation applies its axes in the ':root axis' order
    for ax in skel.root_axis:
        key = "R" + ax
        if key in skel.root_order:
            rot_angles.append(rv[:, skel.root_order.index(key)])
            rot_order += ax
    Er = Q.from_euler(rot_order.lower(), np.stack(rot_angles, -1) * to_rad) if rot_order else np.tile(Q.IDENTITY, (n, 1))
    Cr = np.broadcast_to(skel.axis_q[0], (n, 4))
    W[:, 0] = Q.mul(Q.mul(Cr, Er), Q.conj(Cr))
    start[:, 0] = root_t
    end[:, 0] = root_t
    for j in range(1, J):
        p = skel.parents[j]
        dof = skel.dofs[j]
        rots = [(i, d) for i, d in enumerate(dof) if d.startswith("r")]
        if rots and skel.names[j] in values:
            v = values[skel.names[j]]
            E = Q.from_euler("".join(_DOF_AXIS[d] for _, d in rots).lower(),
                             np.stack([v[:, i] for i, _ in rots], -1) * to_rad)
        else:
            E = np.tile(Q.IDENTITY, (n, 1))
        Cb = np.broadcast_to(skel.axis_q[j], (n, 4))
        M = Q.mul(Q.mul(Cb, E), Q.conj(Cb))
        W[:, j] = Q.mul(W[:, p], M)
        start[:, j] = end[:, p]
        L = skel.length[j]
        if "l" in dof and skel.names[j] in values:
            L = L + values[skel.names[j]][:, dof.index("l")][:, None]
        end[:, j] = start[:, j] + L * Q.rotate(W[:, j], skel.direction[j])
    leaves = [j for j in range(1, J) if j not in skel.parents]
    return start, W, end[:, leaves], leaves


def read_amc(path, skeleton=None, scale=None, name=None, joint_map=None, rate=120.0):
    """Read an AMC motion with its ASF skeleton into a :class:`Clip`.

    ``skeleton``: the ASF path or an :class:`ASFSkeleton`; default the
    ``.asf`` beside the AMC — ``16_15.amc`` → ``16.asf`` (CMU naming,
    subject_trial), else the only ``.asf`` in the folder.
    ``scale``: metres per ASF length unit (default from ``:units length``).
    ``rate``: frames per second (AMC files do not say; the CMU database
    records at 120 Hz).
    """
    path = Path(path)
    if skeleton is None:
        skeleton = find_asf(path)
    if isinstance(skeleton, ASFSkeleton):
        skel = skeleton
    else:
        try:
            skel = read_asf(skeleton)
        except OrientInputError as e:  # name the motion file too
            pos = f"{e.position} " if e.position else ""
            raise OrientInputError(e.path, f"{pos}(the skeleton of {os.fspath(path)})", e.expected, e.found) from None
    values, frame_numbers = read_amc_values(path, skel)
    sc = C.parse_scale(scale, path) or skel.length_unit_m
    try:
        rate = float(rate)
    except (TypeError, ValueError):
        rate = float("nan")
    if not (rate > 0 and np.isfinite(rate)):
        raise OrientInputError(path, "option rate", "a positive frame rate in Hz", rate)
    start, W, ends, leaves = amc_world(skel, values)
    pos, qw = C.yup_to_zup(start * sc, W)
    ends = C.yup_to_zup(ends * sc)
    seg_joint, extra = C.match_segments(skel.names, skel.parents, path, joint_map)
    leaf_index = {j: e for e, j in enumerate(leaves)}

    def tip_of(j):
        while j not in leaf_index:
            kids = [k for k, p in enumerate(skel.parents) if p == j]
            j = kids[0]
        return ends[:, leaf_index[j]]

    end_traj = {"head": tip_of(seg_joint[C.SEGMENT_INDEX["head"]])}
    for side in ("l", "r"):
        f = extra[f"finger_{side}"]
        end_traj[f"hand_{side}"] = tip_of(f if f >= 0 else seg_joint[C.SEGMENT_INDEX[f"hand_{side}"]])
        t = extra[f"toe_{side}"]
        end_traj[f"foot_{side}"] = tip_of(t if t >= 0 else seg_joint[C.SEGMENT_INDEX[f"foot_{side}"]])
    names_all = list(skel.names) + [f"{skel.names[j]}.end" for j in leaves]
    meta = {"format": "asf/amc", "skeleton": skel.path, "scale_m_per_unit": sc,
            "units": f"{sc:.6g} m per ASF length unit", "frame_rate": rate,
            "first_frame_number": frame_numbers[0], **skel.meta}
    return C.reduce_to_body(
        np.arange(pos.shape[0]) / rate, skel.names, skel.parents, pos, qw, seg_joint,
        ends=end_traj, name=name or path.stem, source=f"amc:{os.fspath(path)}", meta=meta,
        joint_names=names_all, joint_pos=np.concatenate([pos, ends], axis=1), path=path,
    )


def find_asf(amc_path) -> Path:
    """The ASF skeleton for an AMC file (CMU ``<subject>_<trial>.amc`` →
    ``<subject>.asf``; else a same-stem or the only ``.asf`` beside it)."""
    amc_path = Path(amc_path)
    d = amc_path.parent
    cands = [d / (amc_path.stem.split("_")[0] + ".asf"), amc_path.with_suffix(".asf")]
    for c in cands:
        if c.exists():
            return c
    asfs = sorted(d.glob("*.asf"))
    if len(asfs) == 1:
        return asfs[0]
    raise OrientInputError(amc_path, None, "an ASF skeleton beside the AMC (or pass skeleton=)",
                           f"{len(asfs)} .asf files in {d}")

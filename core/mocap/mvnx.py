"""Xsens MVNX reader (MVN Analyze / Studio XML export, version 4).

Uses per frame the segment ``position`` (3 per segment, metres) and
``orientation`` (4 per segment, quaternion w, x, y, z rotating the segment
frame into the global frame) of the ``type="normal"`` frames, and
``footContacts`` (labels from ``footContactDefinition``) as reference
contacts (``Clip.contacts_ref``).  The MVN global frame is already Z-up,
right-handed, metres (X forward at the reset, Y left).  MVN segment frames
are aligned with the global frame in the calibration pose
(``type="identity"`` frame), so they are world-aligned at rest like every
other reader's.  Segment points (``pos_b``, the segment frame) give the
surface contact candidates (heel, ball, toe tip, patella, olecranon, palm,
top of hand, acromion, sacrum, spinal processes, top and back of head).

Segment mapping: Pelvis → pelvis, T8 → chest (the neck and shoulders branch
from it), Head → head, Left/RightUpperArm, ForeArm, Hand, UpperLeg, LowerLeg,
Foot → the limbs; the Toe segments carry the toe tip.  A configuration that
lacks segments (e.g. a custom upper-body export without legs) gets each
missing canonical segment rigidly attached to its parent with the
proportions of :meth:`BodyModel.builtin` scaled to the performer, and
``clip.meta["missing_segments"]`` says which.  Segments that are present but
carry no sensor (MVN "UpperBody": the legs follow the pelvis) are listed in
``clip.meta["segments_without_sensor"]``.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from operator import methodcaller
from pathlib import Path

import numpy as np

from .. import quat as Q
from ..body import PARENTS, SEGMENT_INDEX, SEGMENTS, BodyModel
from ..errors import OrientInputError
from . import _common as C
from . import mvnx_frames as F

_MVN_SEGMENT = {
    "pelvis": "Pelvis", "chest": "T8", "head": "Head",
    "upperarm_l": "LeftUpperArm", "forearm_l": "LeftForeArm", "hand_l": "LeftHand",
    "upperarm_r": "RightUpperArm", "forearm_r": "RightForeArm", "hand_r": "RightHand",
    "thigh_l": "LeftUpperLeg", "shank_l": "LeftLowerLeg", "foot_l": "LeftFoot",
    "thigh_r": "RightUpperLeg", "shank_r": "RightLowerLeg", "foot_r": "RightFoot",
}
#: Orient point name → (canonical segment, MVN point label; {S} = Left/Right)
_POINTS = {
    "heel_{s}": ("foot_{s}", "p{S}HeelFoot"),
    "ball_{s}": ("foot_{s}", "p{S}PivotFoot"),
    "ball_{s}_in": ("foot_{s}", "p{S}FirstMetatarsal"),
    "ball_{s}_out": ("foot_{s}", "p{S}FifthMetatarsal"),
    "knee_{s}": ("shank_{s}", "p{S}Patella"),
    "elbow_{s}": ("forearm_{s}", "p{S}Olecranon"),
    "palm_{s}": ("hand_{s}", "p{S}HandPalm"),
    "shoulder_{s}": ("chest", "p{S}Acromion"),
}
_CENTRAL_POINTS = {
    "sacrum": ("pelvis", "pSacrum"),
    "mid_back": ("chest", "pT8SpinalProcess"),
    "upper_back": ("chest", "pC7SpinalProcess"),
    "back_of_head": ("head", "pBackOfHead"),
}
_ENDS = {"head": "pTopOfHead", "hand_l": "pLeftTopOfHand", "hand_r": "pRightTopOfHand",
         "foot_l": "pLeftToe", "foot_r": "pRightToe"}


def _local(tag):
    return tag.rsplit("}", 1)[-1]


def _child(el, name):
    for c in el:
        if _local(c.tag) == name:
            return c
    return None


def _children(el, name):
    return [c for c in el if _local(c.tag) == name]


def _numbers(path, text, k, where, what):
    try:
        v = np.array((text or "").split(), dtype=float)
    except ValueError:
        raise OrientInputError(path, where, what, (text or "")[:40]) from None
    if v.size != k or not np.all(np.isfinite(v)):
        raise OrientInputError(path, where, what, f"{v.size} values")
    return v


def _number(path, text, where, what):
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise OrientInputError(path, where, what, text) from None
    if not np.isfinite(v):
        raise OrientInputError(path, where, what, text)
    return v


def parse_document(path):
    """``(root, subject)`` elements of an MVNX file; malformed XML, a
    document that is not ``<mvnx>`` or one without ``<subject>`` raise
    :class:`OrientInputError` (with the line for XML errors).  Shared by
    this reader and :mod:`core.recording.mvnx_sensors`."""
    path = Path(path)
    try:
        tree = ET.parse(path)
    except OSError as e:
        raise OrientInputError(path, None, "a readable MVNX file", e.strerror or str(e)) from None
    except ET.ParseError as e:
        line, col = e.position
        raise OrientInputError(path, f"line {line} column {col}", "well-formed MVNX XML", str(e).split(":")[0]) from None
    except (LookupError, ValueError, UnicodeError) as e:  # e.g. a bad encoding="..." declaration
        raise OrientInputError(path, "line 1", "well-formed MVNX XML in a known encoding", str(e)) from None
    root = tree.getroot()
    if _local(root.tag) != "mvnx":
        raise OrientInputError(path, None, "an <mvnx> document", f"<{_local(root.tag)}>")
    subject = _child(root, "subject")
    if subject is None:
        raise OrientInputError(path, None, "a <subject> element", "none")
    return root, subject


def normal_frames(subject):
    """The ``type="normal"`` ``<frame>`` elements (the recording; the
    identity / T-pose frames are left out) and the frame rate, Hz (0 if the
    subject does not give one)."""
    frames_el = _child(subject, "frames")
    if frames_el is None:
        return None, 0.0
    frames = [f for f in _children(frames_el, "frame") if f.get("type", "normal") == "normal"]
    try:
        rate = float(subject.get("frameRate", "0") or "0")
    except ValueError:
        rate = 0.0
    return frames, rate if np.isfinite(rate) else 0.0


def read_mvnx(path, name=None):
    """Read an MVNX file into a :class:`core.clip.Clip` (see the module
    docstring).  Malformed XML or missing data raise
    :class:`OrientInputError` with the line (XML errors) or the frame
    (index and time)."""
    path = Path(path)
    root, subject = parse_document(path)
    return clip_of_document(path, root, subject, name=name)


def _frame_times(path, frames, positions, rate):
    """(N,) frame times, s, from 0: ``index / rate`` (rate in Hz), or the
    ``time`` attribute (ms) for a frame without an index or when the file
    gives no rate (``positions``: each frame's place among all ``<frame>``
    elements, its time when it has neither)."""
    idx = list(map(methodcaller("get", "index"), frames))
    if rate > 0 and None not in idx:   # the usual MVNX export
        t = F.attribute_floats(path, frames, idx, "an integer frame index") / rate
        return t - t[0]
    by_index = [i is not None and rate > 0 for i in idx]
    t = F.attribute_floats(path, frames, [f.get("time", str(p)) if not u else "0"
                                          for f, p, u in zip(frames, positions, by_index)], "a frame time in ms") / 1000.0
    if any(by_index):
        t_index = F.attribute_floats(path, frames, [i if u else "0" for i, u in zip(idx, by_index)],
                                     "an integer frame index") / rate
        t = np.where(by_index, t_index, t)
    return t - t[0]


def clip_of_document(path, root, subject, name=None):
    """The :class:`core.clip.Clip` of an MVNX document already parsed by
    :func:`parse_document` (``path`` names it in errors and the clip's
    source).  The frame fields (``orientation``, ``position``,
    ``footContacts``) are looked up in the namespace of the ``<frame>``
    elements (the MVNX namespace, or none) and parsed over all frames at
    once (:mod:`core.mocap.mvnx_frames`)."""
    path = Path(path)
    seg_el = _child(subject, "segments")
    if seg_el is None:
        raise OrientInputError(path, "<subject>", "a <segments> list", "none")
    seg_names, seg_points = [], []
    for s in _children(seg_el, "segment"):
        seg_names.append(s.get("label"))
        pts = {}
        pe = _child(s, "points")
        for p in (_children(pe, "point") if pe is not None else []):
            pb = _child(p, "pos_b")
            pts[p.get("label")] = _numbers(path, pb.text if pb is not None else "", 3,
                                           f"segment {s.get('label')} point {p.get('label')}", "3 numbers in pos_b")
        seg_points.append(pts)
    S = len(seg_names)
    if S == 0:
        raise OrientInputError(path, "<segments>", "at least one segment", "none")
    sidx = {n: i for i, n in enumerate(seg_names)}
    # tree from the joints' connectors (parent segment / point → child)
    parent = [-1] * S
    joints_el = _child(subject, "joints")
    for j in (_children(joints_el, "joint") if joints_el is not None else []):
        c1, c2 = _child(j, "connector1"), _child(j, "connector2")
        if c1 is None or c2 is None:
            continue
        a, b = (c1.text or "").split("/")[0].strip(), (c2.text or "").split("/")[0].strip()
        if a in sidx and b in sidx:
            parent[sidx[b]] = sidx[a]
    sensors_el = _child(subject, "sensors")
    sensors = [s.get("label") for s in _children(sensors_el, "sensor")] if sensors_el is not None else []
    contact_labels = []
    fcd = _child(subject, "footContactDefinition")
    if fcd is not None:
        defs = sorted(_children(fcd, "contactDefinition"),
                      key=lambda d: _number(path, d.get("index", "0"), "<contactDefinition>", "an integer index"))
        contact_labels = [d.get("label") for d in defs]
    frames_el = _child(subject, "frames")
    if frames_el is None:
        raise OrientInputError(path, "<subject>", "a <frames> element", "none")
    rate = _number(path, subject.get("frameRate", "0") or "0", "<subject frameRate>", "a frame rate in Hz")
    all_frames = _children(frames_el, "frame")
    positions = [k for k, f in enumerate(all_frames) if f.get("type", "normal") == "normal"]
    frames = [all_frames[k] for k in positions]
    n = len(frames)
    if n == 0:
        raise OrientInputError(path, "<frames>", "frames of type normal", "none")
    tag = frames[0].tag
    ns = tag[:tag.index("}") + 1] if tag.startswith("{") else ""
    ori = F.field(path, frames, ns + "orientation", 4 * S, f"{4 * S} orientation values ({S} segments)")
    pos = F.field(path, frames, ns + "position", 3 * S, f"{3 * S} position values ({S} segments)")
    cont = None
    if contact_labels:
        cont = F.field(path, frames, ns + "footContacts", len(contact_labels),
                       f"{len(contact_labels)} foot contact flags")
    times, posw, quat = C.check_motion(path, _frame_times(path, frames, positions, rate), pos.reshape(n, S, 3),
                                       ori.reshape(n, S, 4), seg_names, what="segment")
    quat = Q.normalize(quat)
    # ---- canonical segments (synthesise missing ones)
    missing = [s for s in SEGMENTS if _MVN_SEGMENT[s] not in sidx]
    if "pelvis" in missing:
        raise OrientInputError(path, "<segments>", "a Pelvis segment", ", ".join(seg_names[:8]))
    names = list(seg_names)
    parents = list(parent)
    all_pos, all_q = posw, quat
    seg_joint = np.zeros(len(SEGMENTS), dtype=np.int64)
    meta = {"format": "mvnx", "configuration": subject.get("configuration"),
            "frame_rate": rate, "mvnx_version": root.get("version"),
            "segments_without_sensor": [s for s in seg_names if sensors and s not in sensors]}
    if missing:
        # builtin proportions scaled to the performer (pelvis-to-head height)
        H = 1.75
        if "Head" in sidx:
            H = float(np.median(posw[:, sidx["Head"], 2] - posw[:, sidx["Pelvis"], 2])) / (0.870 - 0.560)
        ref = BodyModel.builtin(height=float(np.clip(H, 1.2, 2.2)))
        P = [posw[:, i] for i in range(S)]
        R = [quat[:, i] for i in range(S)]
        for s in SEGMENTS:  # parents precede children
            k = SEGMENT_INDEX[s]
            if _MVN_SEGMENT[s] in sidx:
                seg_joint[k] = sidx[_MVN_SEGMENT[s]]
                continue
            pj = int(seg_joint[PARENTS[k]])
            R.append(R[pj])
            P.append(P[pj] + Q.rotate(R[pj], ref.offsets[k]))
            names.append(f"(missing) {s}")
            parents.append(pj)
            seg_joint[k] = len(names) - 1
        all_pos, all_q = np.stack(P, 1), np.stack(R, 1)
        meta["missing_segments"] = missing
        meta["note"] = ("missing segments follow their parent's orientation, with builtin proportions "
                        f"scaled to a {ref.height():.2f} m performer")
    else:
        seg_joint[:] = [sidx[_MVN_SEGMENT[s]] for s in SEGMENTS]
    if meta["segments_without_sensor"]:
        meta.setdefault("note", "")
        meta["note"] = (meta["note"] + "; " if meta["note"] else "") + (
            "segments without a sensor follow MVN's model (UpperBody: legs rigid with the pelvis)")
    # ---- points: world trajectories of MVN segment points
    def traj(label, segs=None):
        for i, pts in enumerate(seg_points):
            if label in pts and (segs is None or seg_names[i] in segs):
                return posw[:, i] + Q.rotate(quat[:, i], pts[label])
        return None

    ends = {}
    for leaf, label in _ENDS.items():
        if _MVN_SEGMENT[leaf] in sidx:
            t = traj(label)
            if t is not None:
                ends[leaf] = t
    extra = {}
    for side, S_ in (("l", "Left"), ("r", "Right")):
        for k, (seg, label) in _POINTS.items():
            seg = seg.format(s=side)
            if _MVN_SEGMENT[seg] in sidx:
                t = traj(label.format(S=S_))
                if t is not None:
                    extra[k.format(s=side)] = (seg, t)
    for k, (seg, label) in _CENTRAL_POINTS.items():
        if _MVN_SEGMENT[seg] in sidx:
            t = traj(label)
            if t is not None:
                extra[k] = (seg, t)
    contacts = None
    if contact_labels:
        cf = cont > 0.5
        contacts = {lab: cf[:, i] for i, lab in enumerate(contact_labels)}
    return C.reduce_to_body(
        times, names, parents, all_pos, all_q, seg_joint, ends=ends, extra_points=extra,
        forward=np.array([1.0, 0.0, 0.0]), name=name or path.stem, source=f"mvnx:{os.fspath(path)}",
        meta=meta, joint_names=seg_names, joint_pos=posw, contacts_ref=contacts, path=path,
    )

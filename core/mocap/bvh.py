"""BVH (Biovision hierarchy) reader.

General BVH: any channel order per joint, position channels on any joint,
a root that is not the pelvis (e.g. a ground-projection ``Reference`` joint
above the hips: the pelvis is found as the joint both legs hang from), units
chosen by ``scale`` (metres per file unit, or "m" / "cm" / "mm" / "inch" /
"cmu") or detected from the rest skeleton's height, and the cgspeed CMU
conversions whose frame 0 is an added T-pose (detected and dropped).

Semantics (the same as Blender's ``import_anim.bvh``, so that our world joint
positions equal the heads of its pose bones):

* a joint's transform relative to its parent is ``T(t) · R``, where ``t`` is
  its OFFSET, or, for each position channel it has, that channel's value
  replacing the corresponding OFFSET component;
* rotation channels compose in the order listed: ``Zrotation Xrotation
  Yrotation`` is ``R = Rz · Rx · Ry`` (intrinsic Z, X, Y), angles in degrees;
* the file's Y-up world maps to Orient's Z-up world by (x, y, z) → (x, −z, y)
  (Blender's default ``axis_forward='-Z', axis_up='Y'``); source local frames
  are mapped with the world, so they are world-aligned in the rest pose.

Differences from Blender: Blender sets a missing position component of a
joint with only one or two position channels to 0; we keep the OFFSET
component (the only reading under which such a file's rest pose is its
OFFSETs).  Blender also scales by ``global_scale`` only; pass the same value
as ``scale`` to compare.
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

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
#: Unit axis of each rotation channel's letter.
_AXIS = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


@dataclass
class BVHData:
    """A parsed BVH file in file units, Y-up as written."""

    names: list
    parents: list
    offsets: np.ndarray  # (J, 3)
    channels: list  # per joint: list of channel names
    chan_start: list  # per joint: column of its first channel
    end_parent: list  # end sites: parent joint index
    end_offset: np.ndarray  # (E, 3)
    frame_time: float
    motion: np.ndarray  # (N, C)
    motion_line: int  # line number of the first motion row (1-based)
    meta: dict = field(default_factory=dict)


def _tokens_with_lines(lines):
    for ln, line in enumerate(lines, start=1):
        for tok in line.split():
            yield ln, tok


def parse_bvh(text: str, path="<bvh>") -> BVHData:
    """Parse BVH text; raises :class:`OrientInputError` with the line number
    of the first problem."""
    lines = text.splitlines()
    # locate MOTION
    motion_idx = None
    for i, line in enumerate(lines):
        if line.strip().upper() == "MOTION" or line.strip().upper().startswith("MOTION "):
            motion_idx = i
            break
    head_lines = lines if motion_idx is None else lines[:motion_idx]
    toks = list(_tokens_with_lines(head_lines))
    if not toks or toks[0][1].upper() != "HIERARCHY":
        ln = toks[0][0] if toks else 1
        raise OrientInputError(path, f"line {ln}", "the keyword HIERARCHY (not a BVH file?)",
                               toks[0][1] if toks else "an empty file")
    names, parents, offsets, channels, chan_start = [], [], [], [], []
    end_parent, end_offset = [], []
    stack = []  # joint index or -2 for an end site
    ncol = 0
    i = 1

    def need(k, what):
        """Tokens up to toks[i + k] must exist."""
        if i + k >= len(toks):
            last = toks[-1][0] if toks else 1
            raise OrientInputError(path, f"line {last}", what, "the end of the HIERARCHY block")

    def number(k, what):
        ln, tok = toks[k]
        try:
            v = float(tok)
        except ValueError:
            raise OrientInputError(path, f"line {ln}", what, tok) from None
        if not np.isfinite(v):
            raise OrientInputError(path, f"line {ln}", what, tok)
        return v

    while i < len(toks):
        ln, tok = toks[i]
        key = tok.upper()
        if key in ("ROOT", "JOINT"):
            need(2, "a joint name and '{'")
            if key == "ROOT" and stack:
                raise OrientInputError(path, f"line {ln}", "ROOT only at the top level", tok)
            if key == "JOINT" and (not stack or stack[-1] < 0):
                raise OrientInputError(path, f"line {ln}", "JOINT inside a joint's braces", tok)
            name = toks[i + 1][1]
            if toks[i + 2][1] != "{":
                raise OrientInputError(path, f"line {toks[i + 2][0]}", f"'{{' after joint {name}", toks[i + 2][1])
            if name in names:
                raise OrientInputError(path, f"line {ln}", "unique joint names", name)
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append(None)
            channels.append([])
            chan_start.append(ncol)
            stack.append(len(names) - 1)
            i += 3
        elif key == "END":
            need(2, "'Site {' after End")
            if not stack or stack[-1] < 0:
                raise OrientInputError(path, f"line {ln}", "End Site inside a joint", tok)
            if toks[i + 1][1].upper() != "SITE" or toks[i + 2][1] != "{":
                raise OrientInputError(path, f"line {ln}", "'End Site {'", " ".join(t for _, t in toks[i:i + 3]))
            end_parent.append(stack[-1])
            end_offset.append(None)
            stack.append(-2)
            i += 3
        elif key == "OFFSET":
            need(3, "OFFSET followed by 3 numbers")
            if not stack:
                raise OrientInputError(path, f"line {ln}", "OFFSET inside a joint", tok)
            v = [number(i + k, "3 numbers after OFFSET") for k in (1, 2, 3)]
            if stack[-1] == -2:
                end_offset[-1] = v
            else:
                offsets[stack[-1]] = v
            i += 4
        elif key == "CHANNELS":
            need(1, "CHANNELS followed by a count")
            if not stack or stack[-1] < 0:
                raise OrientInputError(path, f"line {ln}", "CHANNELS inside a joint", tok)
            cnt_tok = toks[i + 1][1]
            if not re.fullmatch(r"\d+", cnt_tok) or not (0 <= int(cnt_tok) <= 6):
                raise OrientInputError(path, f"line {toks[i + 1][0]}", "a channel count 0-6", cnt_tok)
            cnt = int(cnt_tok)
            need(1 + cnt, f"{cnt} channel names")
            chans = []
            for k in range(cnt):
                cl, ct = toks[i + 2 + k]
                canon = next((c for c in _CHANNELS if c.lower() == ct.lower()), None)
                if canon is None or canon in chans:
                    raise OrientInputError(path, f"line {cl}",
                                           f"{cnt} distinct channel names from " + ", ".join(_CHANNELS), ct)
                chans.append(canon)
            j = stack[-1]
            channels[j] = chans
            chan_start[j] = ncol
            ncol += cnt
            i += 2 + cnt
        elif tok == "}":
            if not stack:
                raise OrientInputError(path, f"line {ln}", "a matching '{' for this '}'", tok)
            top = stack.pop()
            if top == -2:
                if end_offset[-1] is None:
                    raise OrientInputError(path, f"line {ln}", "an OFFSET in the End Site", tok)
            elif offsets[top] is None:
                raise OrientInputError(path, f"line {ln}", f"an OFFSET in joint {names[top]}", tok)
            i += 1
        else:
            raise OrientInputError(path, f"line {ln}", "ROOT, JOINT, End Site, OFFSET, CHANNELS or '}'", tok)
    if stack:
        raise OrientInputError(path, f"line {toks[-1][0]}", "a closing '}' for every joint", "the end of the hierarchy")
    if not names:
        raise OrientInputError(path, "line 2", "a ROOT joint", "no joints")
    if sum(1 for p in parents if p < 0) != 1:
        raise OrientInputError(path, None, "exactly one ROOT joint", f"{sum(1 for p in parents if p < 0)} roots")
    # ------------------------------------------------------------- MOTION
    if motion_idx is None:
        raise OrientInputError(path, f"line {len(lines)}", "a MOTION block after the hierarchy", "the end of the file")
    k = motion_idx + 1

    def header(keyword, k):
        while k < len(lines) and not lines[k].strip():
            k += 1
        if k >= len(lines):
            raise OrientInputError(path, f"line {k + 1}", f"'{keyword}' (truncated MOTION block)", "the end of the file")
        line = lines[k].strip()
        m = re.fullmatch(re.escape(keyword) + r"\s*:?\s*(\S+)", line, flags=re.IGNORECASE)
        if not m:
            raise OrientInputError(path, f"line {k + 1}", f"'{keyword} <number>'", line)
        return m.group(1), k + 1

    val, k = header("Frames", k)
    if not re.fullmatch(r"\d+", val):
        raise OrientInputError(path, f"line {k}", "a whole number of frames", val)
    n_frames = int(val)
    val, k = header("Frame Time", k)
    try:
        frame_time = float(val)
    except ValueError:
        raise OrientInputError(path, f"line {k}", "a frame time in seconds", val) from None
    if not (frame_time > 0 and np.isfinite(frame_time)):
        raise OrientInputError(path, f"line {k}", "a positive frame time in seconds", val)
    rows = lines[k:]
    first_line = k + 1
    # drop trailing blank lines; blank lines inside the block are errors
    while rows and not rows[-1].strip():
        rows.pop()
    meta = {}
    if len(rows) < n_frames:
        raise OrientInputError(
            path, f"line {first_line + len(rows)}",
            f"{n_frames} frames of motion as declared (truncated MOTION block: {len(rows)} found)",
            "the end of the file")
    if len(rows) > n_frames:
        meta["extra_rows_ignored"] = len(rows) - n_frames
        rows = rows[:n_frames]
    counts = np.fromiter((len(r.split()) for r in rows), dtype=np.int64, count=len(rows))
    bad = np.flatnonzero(counts != ncol)
    if len(bad):
        b = int(bad[0])
        raise OrientInputError(path, f"line {first_line + b}",
                               f"{ncol} channel values (frame {b})", f"{counts[b]} values")
    try:
        motion = np.array(" ".join(rows).split(), dtype=float).reshape(n_frames, ncol)
    except ValueError:
        for b, r in enumerate(rows):
            try:
                np.array(r.split(), dtype=float)
            except ValueError:
                bad_tok = next(t for t in r.split() if not _is_float(t))
                raise OrientInputError(path, f"line {first_line + b}", f"numbers (frame {b})", bad_tok) from None
        raise
    if not np.all(np.isfinite(motion)):
        b = int(np.flatnonzero(~np.all(np.isfinite(motion), axis=1))[0])
        raise OrientInputError(path, f"line {first_line + b}", f"finite numbers (frame {b})", "nan/inf")
    return BVHData(names, parents, np.asarray(offsets, dtype=float), channels, chan_start,
                   end_parent, np.asarray(end_offset, dtype=float).reshape(-1, 3), frame_time,
                   motion, first_line, meta)


def _is_float(t):
    try:
        float(t)
        return True
    except ValueError:
        return False


def bvh_local(data: BVHData, motion=None):
    """Per-joint local rotations (N, J, 4) and translations (N, J, 3), file
    units, Y-up, from the channel values (``motion`` defaults to all)."""
    m = data.motion if motion is None else motion
    n, J = m.shape[0], len(data.names)
    q = np.zeros((n, J, 4))
    q[..., 0] = 1.0
    t = np.broadcast_to(data.offsets, (n, J, 3)).copy()
    for j, chans in enumerate(data.channels):
        c0 = data.chan_start[j]
        for k, ch in enumerate(chans):
            col = m[:, c0 + k]
            axis = ch[0]
            if ch.endswith("position"):
                t[:, j, "XYZ".index(axis)] = col
            else:
                q[:, j] = Q.mul(q[:, j], Q.from_axis_angle(_AXIS[axis], np.radians(col)))
    return q, t


def bvh_world(data: BVHData, motion=None):
    """World positions (N, J, 3) and orientations (N, J, 4) of every joint,
    plus end-site positions (N, E, 3): file units, the file's Y-up axes."""
    q, t = bvh_local(data, motion)
    pos, qw = C.world_from_local(data.parents, q, t)
    ends = pos[:, data.end_parent] + Q.rotate(qw[:, data.end_parent], data.end_offset) \
        if len(data.end_parent) else np.zeros((pos.shape[0], 0, 3))
    return pos, qw, ends


def _rest_height(data: BVHData):
    """Height of the rest skeleton (OFFSETs only) in file units."""
    n = len(data.names)
    pos = np.zeros((n, 3))
    for j, p in enumerate(data.parents):
        pos[j] = data.offsets[j] + (pos[p] if p >= 0 else 0.0)
    pts = [pos]
    if len(data.end_parent):
        pts.append(pos[data.end_parent] + data.end_offset)
    allp = np.concatenate(pts)
    return float(allp[:, 1].max() - allp[:, 1].min())


def read_bvh(path, scale=None, drop_tpose="auto", joint_map=None, name=None):
    """Read a BVH file into a :class:`core.clip.Clip`.

    Parameters
    ----------
    scale: metres per file unit (float or unit name); ``None`` detects it
        from the rest skeleton's height (:func:`_common.guess_scale`).
    drop_tpose: "auto" drops a converter-added T-pose frame 0
        (:func:`_common.is_added_tpose`); True / False force it.
    joint_map: {segment: joint name} overrides the automatic mapping.

    The clip keeps every source joint (``joint_names``/``joint_pos``, world
    Z-up metres) and the end sites as ``"<parent>.end"``.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise OrientInputError(path, None, "a readable BVH file", e.strerror or str(e)) from None
    data = parse_bvh(text, path)
    meta = dict(data.meta)
    sc = C.parse_scale(scale, path)
    if sc is None:
        h = _rest_height(data)
        sc, unit = C.guess_scale(h)
        meta["units"] = f"{unit} (detected from rest height {h:.4g} file units)"
    else:
        meta["units"] = f"{sc} m per file unit (given)"
    meta["scale_m_per_unit"] = sc
    rot_cols = [data.chan_start[j] + k for j, ch in enumerate(data.channels)
                for k, c in enumerate(ch) if c.endswith("rotation")]
    motion = data.motion
    dropped = 0
    if drop_tpose is True or (drop_tpose == "auto" and C.is_added_tpose(motion[:, rot_cols])):
        if motion.shape[0] < 2:
            raise OrientInputError(path, f"line {data.motion_line}", "frames after the T-pose frame 0", "only one frame")
        motion = motion[1:]
        dropped = 1
    meta["dropped_tpose_frames"] = dropped
    meta["format"] = "bvh"
    meta["frame_time"] = data.frame_time
    pos, qw, ends = bvh_world(data, motion)
    pos, qw = C.yup_to_zup(pos * sc, qw)
    ends = C.yup_to_zup(ends * sc)
    seg_joint, extra = C.match_segments(data.names, data.parents, path, joint_map)
    end_traj = {}
    ends_by_parent = {}
    for e, p in enumerate(data.end_parent):
        ends_by_parent.setdefault(p, []).append(e)

    def tip_of(j):
        """End-site trajectory below joint j (first end of its first chain)."""
        while True:
            if j in ends_by_parent:
                return ends[:, ends_by_parent[j][0]]
            kids = [k for k, p in enumerate(data.parents) if p == j]
            if not kids:
                return pos[:, j]
            j = kids[0]

    head = seg_joint[C.SEGMENT_INDEX["head"]]
    end_traj["head"] = tip_of(head)
    for side in ("l", "r"):
        f = extra[f"finger_{side}"]
        end_traj[f"hand_{side}"] = tip_of(f if f >= 0 else seg_joint[C.SEGMENT_INDEX[f"hand_{side}"]])
        t = extra[f"toe_{side}"]
        end_traj[f"foot_{side}"] = tip_of(t if t >= 0 else seg_joint[C.SEGMENT_INDEX[f"foot_{side}"]])
    n = pos.shape[0]
    names_all = list(data.names)
    for p in data.end_parent:  # "<parent>.end", "<parent>.end2", ... for several end sites
        base, k = f"{data.names[p]}.end", 1
        while (base if k == 1 else f"{base}{k}") in names_all:
            k += 1
        names_all.append(base if k == 1 else f"{base}{k}")
    joint_pos = np.concatenate([pos, ends], axis=1)
    stem = name or path.stem
    # "Frame Time" is printed with few digits (0.00833333 for 1/120 s): a
    # rate within 1e-4 of a whole number of Hz is taken as that rate
    rate = 1.0 / data.frame_time
    if abs(rate - round(rate)) < 1e-4 * rate:
        times = np.arange(n) / round(rate)
        meta["frame_rate"] = float(round(rate))
    else:
        times = np.arange(n) * data.frame_time
        meta["frame_rate"] = rate
    return C.reduce_to_body(
        times, data.names, data.parents, pos, qw, seg_joint,
        ends=end_traj, name=stem, source=f"bvh:{os.fspath(path)}", meta=meta,
        joint_names=names_all, joint_pos=joint_pos, path=path,
    )

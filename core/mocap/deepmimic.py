"""DeepMimic humanoid motion reader (xbpeng/DeepMimic ``data/motions``).

A motion file is JSON: ``{"Loop": "wrap"|"none", "Frames": [[dt, root_pos(3),
root_quat(4), joint params...], ...]}`` — metres, Y up, quaternions
(w, x, y, z) local to the parent joint, revolute joints (knees, elbows) one
angle in radians about the joint frame's z axis.  The joint order and each
joint's parameter count come from the character file (``Skeleton.Joints``:
``spherical`` 4, ``revolute`` 1, ``fixed`` 0 — the wrists — and the root 7);
``dt`` is the time from a frame to the next (the last row's is unused).

Segment mapping (1:1): root → pelvis, chest → chest, neck → head, hips →
thighs, knees → shanks, ankles → feet, shoulders → upper arms, elbows →
forearms, wrists (fixed) → hands, so a hand has its forearm's orientation.
Contact geometry comes from the character's ``BodyDefs``: the foot boxes give
heel and toe corners at the sole, the hand spheres the palms and finger
ends, the neck sphere the head top, the root and chest spheres the back.

Looped clips (``"Loop": "wrap"``) are tiled to a requested duration: cycle
``c`` is the first cycle moved by ``T^c``, where ``T`` is the horizontal
rigid motion (yaw about the vertical and horizontal translation) taking the
root of the first frame to the root of the last frame — so the root path
and the heading continue across seams (as DeepMimic's own
``cKinCharacter`` cycle offsets do).  Keyframes are then interpolated to a
dense rate with C² splines: ``scipy.interpolate.CubicSpline`` for the root
position and revolute angles, ``scipy.spatial.transform.RotationSpline``
(continuous angular rate and acceleration) for every joint rotation.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import RotationSpline

from .. import quat as Q
from ..errors import OrientInputError
from . import _common as C

_SEGMENT_OF = {
    "pelvis": "root", "chest": "chest", "head": "neck",
    "upperarm_l": "left_shoulder", "forearm_l": "left_elbow", "hand_l": "left_wrist",
    "upperarm_r": "right_shoulder", "forearm_r": "right_elbow", "hand_r": "right_wrist",
    "thigh_l": "left_hip", "shank_l": "left_knee", "foot_l": "left_ankle",
    "thigh_r": "right_hip", "shank_r": "right_knee", "foot_r": "right_ankle",
}
_WIDTH = {"none": 7, "spherical": 4, "revolute": 1, "fixed": 0}

#: Dense output rate (Hz) the keyframes are interpolated to by default.
DEFAULT_RATE = 120.0


def _load_json(path, what):
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise OrientInputError(path, None, f"a readable {what}", e.strerror or str(e)) from None
    except UnicodeDecodeError as e:
        raise OrientInputError(path, f"byte {e.start}", f"a UTF-8 JSON {what}", "undecodable bytes") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise OrientInputError(path, f"line {e.lineno} column {e.colno}", f"valid JSON ({what})", e.msg) from None


def read_character(path):
    """Parse a DeepMimic character file.

    Returns ``dict(names, parents, types, attach (J, 3) Y-up metres,
    attach_theta (J, 3), bodies {joint name: body def})``.
    """
    d = _load_json(path, "DeepMimic character file")
    try:
        joints = d["Skeleton"]["Joints"]
        joints = sorted(joints, key=lambda j: int(j["ID"]))
        names = [str(j["Name"]) for j in joints]
        parents = [int(j["Parent"]) for j in joints]
        types = [str(j["Type"]).lower() for j in joints]
        attach = np.array([[float(j["AttachX"]), float(j["AttachY"]), float(j["AttachZ"])] for j in joints])
        theta = np.array([[float(j.get("AttachThetaX", 0)), float(j.get("AttachThetaY", 0)),
                           float(j.get("AttachThetaZ", 0))] for j in joints])
    except (KeyError, TypeError, ValueError) as e:
        raise OrientInputError(path, "Skeleton.Joints",
                               "joints with ID, Name, Parent, Type, AttachX/Y/Z", repr(e)) from None
    for i, (p, t) in enumerate(zip(parents, types)):
        if t not in _WIDTH:
            raise OrientInputError(path, f"joint {names[i]}", "Type none/spherical/revolute/fixed", t)
        if p >= i:
            raise OrientInputError(path, f"joint {names[i]}", "a parent listed before its child", p)
    missing = [v for v in _SEGMENT_OF.values() if v not in names]
    if missing:
        raise OrientInputError(path, "Skeleton.Joints", "the DeepMimic humanoid's joints",
                               "missing " + ", ".join(missing))
    bodies = {}
    for b in d.get("BodyDefs", []):
        try:
            bodies[str(b["Name"])] = {
                "shape": str(b["Shape"]).lower(),
                "attach": np.array([float(b["AttachX"]), float(b["AttachY"]), float(b["AttachZ"])]),
                "param": np.array([float(b.get("Param0", 0)), float(b.get("Param1", 0)), float(b.get("Param2", 0))]),
            }
        except (KeyError, TypeError, ValueError) as e:
            raise OrientInputError(path, "BodyDefs", "bodies with Name, Shape, AttachX/Y/Z, Param0-2", repr(e)) from None
    return {"names": names, "parents": parents, "types": types, "attach": attach,
            "attach_theta": theta, "bodies": bodies}


def _joint_frames(char, frames, path):
    """Local rotations (N, J, 4) and root positions (N, 3) from motion rows."""
    n = frames.shape[0]
    J = len(char["names"])
    q = np.zeros((n, J, 4))
    q[..., 0] = 1.0
    col = 1
    root_pos = None
    for j, t in enumerate(char["types"]):
        w = _WIDTH[t]
        v = frames[:, col:col + w]
        if t == "none":
            root_pos = v[:, :3]
            q[:, j] = v[:, 3:7]
        elif t == "spherical":
            q[:, j] = v
        elif t == "revolute":
            q[:, j] = Q.from_axis_angle([0.0, 0.0, 1.0], v[:, 0])
        col += w
        th = char["attach_theta"][j]
        if np.any(th != 0):
            # DeepMimic: child frame = parent · R(AttachTheta) · R(joint);
            # the rest rotation is removed again after FK (see read_deepmimic)
            q[:, j] = Q.mul(np.broadcast_to(Q.from_euler("xyz", th), (n, 4)), q[:, j])
    norms = np.linalg.norm(q, axis=-1)
    bad = np.argwhere(norms < 1e-6)
    if len(bad):
        f, j = bad[0]
        raise OrientInputError(path, f"frame {f}", f"a non-zero quaternion for {char['names'][j]}", "zeros")
    return Q.normalize(q), root_pos


def _yaw(q_root):
    """Heading angle (rad, about +Y) of root orientations (…, 4), Y-up."""
    f = Q.rotate(q_root, np.array([1.0, 0.0, 0.0]))
    return np.arctan2(-f[..., 2], f[..., 0])


def procrustes_yaw(first_pos, last_pos):
    """Yaw (rad, about +Y) of the horizontal rigid motion that best maps the
    joint positions of the first frame (J, 3) onto those of the last."""
    a = first_pos[:, [0, 2]] - first_pos[:, [0, 2]].mean(0)
    b = last_pos[:, [0, 2]] - last_pos[:, [0, 2]].mean(0)
    return float(np.arctan2(np.sum(a[:, 1] * b[:, 0] - a[:, 0] * b[:, 1]), np.sum(a * b)))


def tile_cycles(times, root_pos, q_local, n_cycles, cycle_yaw=0.0, contact_fk=None):
    """Repeat one wrap cycle ``n_cycles`` times (keyframes, Y-up).

    ``times`` (K,): the last keyframe is where the next cycle starts.  Cycle
    ``c`` is moved by ``T^c`` with ``T(x) = H (x − p0h) + p_endh`` — ``H`` a
    rotation of ``cycle_yaw`` radians about the vertical, ``p0h`` / ``p_endh``
    the horizontal root positions of the first and last keyframe
    (DeepMimic's own cycle offset is the translation with ``cycle_yaw = 0``).

    The recorded clips do not close exactly (their last keyframe differs
    from the first pose by up to ~30° in single joints), so the mismatch is
    distributed over the cycle before tiling, making the seams continuous:
    every joint rotation gets ``q_k ⊗ exp((t_k/T − ½) Δ)`` with
    ``Δ = log(q_lastᵀ q_target)`` (target: the first frame's rotation; for
    the root ``H`` times it), and the root position a linear ramp to
    ``T(p_first)``.  Changing joint angles would make planted feet (hands,
    knees) slide, so with ``contact_fk`` (root positions, local rotations →
    world contact points (K, P, 3)) the root is moved to keep them where
    they were (:func:`plant_correction`); the cycle's translation follows.
    Returns times, root positions, local rotations for
    ``n_cycles·(K−1) + 1`` keyframes and the per-joint closure angles (rad).
    """
    K = len(times)
    period = times[-1] - times[0]
    H = Q.from_axis_angle([0.0, 1.0, 0.0], float(cycle_yaw))
    # ---- loop closure
    target = q_local[0].copy()
    target[0] = Q.mul(H, q_local[0, 0])
    delta = Q.to_rotvec(Q.mul(Q.conj(q_local[-1]), target))  # (J, 3)
    w = ((times - times[0]) / period - 0.5)[:, None, None]
    q_new = Q.normalize(Q.mul(q_local, Q.from_rotvec(w * delta[None])))
    if contact_fk is not None:
        root_pos = root_pos + plant_correction(times, contact_fk(root_pos, q_local), contact_fk(root_pos, q_new))
    q_local = q_new
    p0h = root_pos[0] * [1.0, 0.0, 1.0]
    peh = root_pos[-1] * [1.0, 0.0, 1.0]
    p_target = Q.rotate(H, root_pos[0] - p0h) + peh
    root_pos = root_pos + ((times - times[0]) / period)[:, None] * (p_target - root_pos[-1])
    # ---- tiling
    out_t, out_p, out_q = [], [], []
    Hc = Q.IDENTITY.copy()
    shift = np.zeros(3)  # T^c(x) = Hc (x − p0h) + p0h + shift
    for c in range(n_cycles):
        sl = slice(0, K - 1) if c < n_cycles - 1 else slice(0, K)
        out_t.append(times[sl] + c * period)
        out_p.append(Q.rotate(Hc, root_pos[sl] - p0h) + p0h + shift)
        qc = q_local[sl].copy()
        qc[:, 0] = Q.mul(np.broadcast_to(Hc, qc[:, 0].shape), qc[:, 0])
        out_q.append(qc)
        shift = Q.rotate(Hc, peh - p0h) + shift
        Hc = Q.mul(Hc, H)
    return (np.concatenate(out_t), np.concatenate(out_p), np.concatenate(out_q),
            np.linalg.norm(delta, axis=-1))


def plant_correction(times, before, after, floor_band=0.02, slow=0.2):
    """Horizontal root offsets (K, 3), Y-up, that keep the contact points
    of ``before`` (K, P, 3) planted after a pose change gave ``after``.

    The slip velocity the change adds to each point, ``d/dt (after −
    before)``, is averaged with weights ``exp(−h/floor_band) ·
    exp(−|v|/slow)`` (``h`` the point's height above the clip's lowest
    point, ``v`` its original speed: points on the floor and still count),
    negated and integrated from 0 — in flight the weights vanish and the
    offset is held, so it stays continuous.
    """
    t = np.asarray(times, float)
    y = before[..., 1]
    h = y - y.min()
    v = np.linalg.norm(np.gradient(before, t, axis=0), axis=-1)
    w = np.exp(-h / floor_band) * np.exp(-v / slow)  # (K, P)
    slip = np.gradient(after - before, t, axis=0)  # (K, P, 3)
    u = np.einsum("kp,kpi->ki", w, slip) / (w.sum(axis=1, keepdims=True) + 1e-3)
    u[:, 1] = 0.0
    off = np.zeros_like(u)
    off[1:] = -np.cumsum(0.5 * (u[1:] + u[:-1]) * np.diff(t)[:, None], axis=0)
    return off


def resample(times, root_pos, q_local, new_times):
    """C² interpolation of keyframes at ``new_times`` (within the range).

    Root position: a cubic not-a-knot spline; rotations: scipy's
    ``RotationSpline`` (as :class:`core.sim.trajectory.Trajectory`).  The
    position spline is deliberately *not* the trajectory's quintic: these
    are sparse authored keyframes (16–60 Hz), where a quintic interpolant
    swings further between them — on the shared DeepMimic clips it departs
    from the cubic by up to 12 mm (backflip) and changes the root
    acceleration by 1–7 m/s² RMS (42 on the roll), i.e. it would change
    the truth materially.  The trajectory's quintic then runs through these
    dense (120 Hz) samples, where its extra smoothness costs nothing.
    """
    pos = CubicSpline(times, root_pos, axis=0)(new_times)
    J = q_local.shape[1]
    out = np.empty((len(new_times), J, 4))
    for j in range(J):
        qj = Q.make_continuous(q_local[:, j])
        if np.allclose(qj, qj[:1], atol=1e-12):
            out[:, j] = qj[0]
            continue
        spl = RotationSpline(times, Q.to_scipy(qj))
        out[:, j] = Q.from_scipy(spl(new_times))
    return pos, out


def read_deepmimic(path, character, duration=None, rate=DEFAULT_RATE, cycle_yaw=0.0, name=None,
                   sphere_points=False):
    """Read a DeepMimic humanoid motion into a :class:`Clip`.

    Parameters
    ----------
    character: path of ``character_humanoid3d.txt`` (required).
    duration: seconds; a looped clip is tiled to cover it, any clip is cut to
        it (a one-shot clip shorter than ``duration`` is an error).  The
        clip then ends on the first output frame at or after ``duration``,
        so a simulation of ``duration`` s fits (when that frame lies beyond
        the last keyframe, by less than one frame, it continues the spline:
        ``meta["extrapolated_s"]``).
    rate: dense output rate in Hz (C² spline interpolation); ``None`` keeps
        the keyframes as they are.
    cycle_yaw: heading change per tiled cycle, degrees (default 0: the
        clips are authored straight — their root displacement per cycle is
        along one axis — and DeepMimic tiles by translation only); ``"fit"``
        takes the whole-body yaw between the first and last keyframe
        (:func:`procrustes_yaw`) for clips that really turn.
    sphere_points: also make contact candidates of points spread over the
        back half of the root, chest and neck spheres
        (:func:`sphere_surface_points`; opt-in, see docs/mocap.md).
    """
    path = Path(path)
    if character is None:
        raise OrientInputError(path, None, "a DeepMimic character file (--character / character=)", "none given")
    char = read_character(character)
    d = _load_json(path, "DeepMimic motion")
    if not isinstance(d, dict) or "Frames" not in d:
        raise OrientInputError(path, None, "a JSON object with \"Frames\" (DeepMimic motion)", type(d).__name__)
    rows = d["Frames"]
    width = 1 + sum(_WIDTH[t] for t in char["types"])
    if not isinstance(rows, list) or len(rows) < 2:
        raise OrientInputError(path, "Frames", "at least 2 frames", f"{len(rows) if isinstance(rows, list) else rows!r}")
    for i, r in enumerate(rows):
        if not isinstance(r, list) or len(r) != width:
            raise OrientInputError(path, f"frame {i}", f"{width} numbers for {os.path.basename(str(character))}",
                                   f"{len(r) if isinstance(r, list) else type(r).__name__} values")
    try:
        frames = np.array(rows, dtype=float)
    except (TypeError, ValueError):
        i = next(i for i, r in enumerate(rows) if not all(isinstance(x, (int, float)) for x in r))
        raise OrientInputError(path, f"frame {i}", "numbers only", "a non-number") from None
    if not np.all(np.isfinite(frames)):
        i = int(np.flatnonzero(~np.all(np.isfinite(frames), axis=1))[0])
        raise OrientInputError(path, f"frame {i}", "finite numbers", "nan/inf")
    dt = frames[:, 0]
    if np.any(dt[:-1] <= 0):
        i = int(np.flatnonzero(dt[:-1] <= 0)[0])
        raise OrientInputError(path, f"frame {i}", "a positive frame duration dt", dt[i])
    times = np.concatenate([[0.0], np.cumsum(dt[:-1])])
    q_local, root_pos = _joint_frames(char, frames, path)
    loop = str(d.get("Loop", "none")).lower() == "wrap"
    meta = {"format": "deepmimic", "character": os.fspath(character), "loop": d.get("Loop", "none"),
            "keyframes": len(rows), "keyframe_rate": float((len(rows) - 1) / times[-1])}
    if duration is not None:
        duration = float(duration)
        if not (duration > 0 and np.isfinite(duration)):
            raise OrientInputError(path, "option duration", "a positive duration in seconds", duration)
        if loop and duration > times[-1]:
            n_cycles = int(np.ceil(duration / times[-1] - 1e-9))
            if cycle_yaw == "fit":
                tr = np.broadcast_to(char["attach"], (len(times),) + char["attach"].shape).copy()
                tr[:, 0] = root_pos
                p_fk, _ = C.world_from_local(char["parents"], q_local, tr)
                yaw = procrustes_yaw(p_fk[0], p_fk[-1])
            else:
                try:
                    yaw = np.radians(float(cycle_yaw))
                except (TypeError, ValueError):
                    raise OrientInputError(path, "option cycle_yaw", "degrees per cycle or 'fit'", cycle_yaw) from None
            points = _plant_points(char)

            def contact_fk(rp, ql):
                tr = np.broadcast_to(char["attach"], (len(rp),) + char["attach"].shape).copy()
                tr[:, 0] = rp
                P, W = C.world_from_local(char["parents"], ql, tr)
                return np.concatenate([P[:, j, None] + Q.rotate(W[:, j, None], loc) for j, loc in points], axis=1)

            times, root_pos, q_local, closure = tile_cycles(times, root_pos, q_local, n_cycles, yaw, contact_fk)
            meta["cycles"] = n_cycles
            meta["cycle_yaw_deg"] = float(np.degrees(yaw))
            meta["loop_closure_deg"] = {n: round(float(np.degrees(a)), 3) for n, a in zip(char["names"], closure)}
        elif duration > times[-1] + 1e-9:
            raise OrientInputError(path, "option duration",
                                   f"at most {times[-1]:.3f} s for a one-shot clip (Loop: {d.get('Loop')})",
                                   duration)
    end = times[-1] if duration is None else min(duration, times[-1])
    if rate is not None:
        rate = float(rate)
        if not (rate > 0):
            raise OrientInputError(path, "option rate", "a positive rate in Hz", rate)
        if duration is None:  # whole frames within the keyframes
            new_t = np.arange(int(np.floor(end * rate + 1e-9)) + 1) / rate
        else:  # cover the requested duration (the last frame at or after it)
            new_t = np.arange(int(np.ceil(end * rate - 1e-9)) + 1) / rate
            if new_t[-1] > times[-1] + 1e-9:
                # the duration reaches the last keyframe between two output
                # frames: that one frame (< 1/rate later) continues the last
                # spline piece, keeping the frames uniform (a shorter last
                # step would stop the simulator's low-pass, which needs a
                # uniform rate)
                meta["extrapolated_s"] = float(new_t[-1] - times[-1])
        root_pos, q_local = resample(times, root_pos, q_local, new_t)
        times = new_t
        meta["rate"] = rate
        meta["interpolation"] = "C2: CubicSpline (root position, revolute angles), RotationSpline (rotations)"
    else:
        keep = times <= end + 1e-9
        n_keep = int(np.count_nonzero(keep))
        if times[n_keep - 1] < end - 1e-9 and n_keep < len(times):
            keep[n_keep] = True  # cover the duration with the next keyframe
        times, root_pos, q_local = times[keep], root_pos[keep], q_local[keep]
    trans = np.broadcast_to(char["attach"], (len(times),) + char["attach"].shape).copy()
    trans[:, 0] = root_pos
    pos, qw = C.world_from_local(char["parents"], q_local, trans)
    theta = char["attach_theta"]
    if np.any(theta != 0):
        # report rest-relative orientations (segment frames world-aligned at
        # rest): q ⊗ q_rest*, q_rest from FK of the AttachTheta rotations alone
        q_th = Q.from_euler("xyz", theta)[None]
        _, q_rest = C.world_from_local(char["parents"], q_th, char["attach"][None])
        qw = Q.mul(qw, Q.conj(q_rest))
    pos, qw = C.yup_to_zup(pos, qw)
    names = char["names"]
    idx = {n: i for i, n in enumerate(names)}
    seg_joint = np.array([idx[_SEGMENT_OF[s]] for s in C.SEGMENTS])
    ends, extra = _contact_geometry(char, sphere_points=sphere_points)
    return C.reduce_to_body(
        times, names, char["parents"], pos, qw, seg_joint,
        ends={k: pos[:, idx[_SEGMENT_OF[k]]] + Q.rotate(qw[:, idx[_SEGMENT_OF[k]]], v) for k, v in ends.items()},
        extra_points=extra, forward=np.array([1.0, 0.0, 0.0]),
        name=name or path.stem.replace("humanoid3d_", ""), source=f"deepmimic:{os.fspath(path)}",
        meta=meta, loop=loop, path=path,
    )


def _plant_points(char):
    """Points that can be planted on the floor, per joint: (joint index,
    (k, 3) offsets in its frame, Y-up) — foot-box sole corners, hand-sphere
    bottoms, knees."""
    idx = {n: i for i, n in enumerate(char["names"])}
    out = []
    for side in ("left", "right"):
        foot = char["bodies"].get(f"{side}_ankle")
        if foot is not None and foot["shape"] == "box":
            c, (sx, sy, sz) = foot["attach"], foot["param"]
            corners = [[c[0] + a * sx / 2, c[1] - sy / 2, c[2] + b * sz / 2] for a in (-1, 1) for b in (-1, 1)]
            out.append((idx[f"{side}_ankle"], np.array(corners)))
        else:
            out.append((idx[f"{side}_ankle"], np.zeros((1, 3))))
        hand = char["bodies"].get(f"{side}_wrist")
        r = hand["param"][0] / 2 if hand is not None and hand["shape"] == "sphere" else 0.0
        out.append((idx[f"{side}_wrist"], np.array([[0.0, -r, 0.0]])))
        out.append((idx[f"{side}_knee"], np.zeros((1, 3))))
    return out


#: Trunk spheres that get surface points with ``sphere_points=True``: body
#: (joint) name → segment.
SPHERE_BODIES = {"root": "pelvis", "chest": "chest", "neck": "head"}


def sphere_directions(step_deg=20.0, max_deg=90.0):
    """Unit vectors (k, 3), Y-up character axes, covering the cap within
    ``max_deg`` of the backward axis (−x) at about ``step_deg`` spacing:
    the pole, then rings at ``step_deg``, 2·``step_deg``, … from it, each
    with ``round(360° sin(ring) / step_deg)`` points."""
    out = [[-1.0, 0.0, 0.0]]
    n_rings = int(np.floor(max_deg / step_deg + 1e-9))
    for i in range(1, n_rings + 1):
        a = np.radians(i * step_deg)
        m = max(1, int(round(360.0 * np.sin(a) / step_deg)))
        # rings start at the top (+y) so the sagittal great circle is sampled
        phi = 2.0 * np.pi * np.arange(m) / m
        for f in phi:
            out.append([-np.cos(a), np.sin(a) * np.cos(f), np.sin(a) * np.sin(f)])
    return np.array(out)


def sphere_surface_points(char, step_deg=20.0, max_deg=90.0):
    """Points on the back half of the root, chest and neck spheres
    (``{name: (segment, (3,) local Z-up position)}``): centre (the body's
    attach point) + radius · :func:`sphere_directions`.  A sphere rolling
    without slipping has its lowest material point at rest, and one within
    θ of it has moved only ~rθ³/6 horizontally."""
    M = C.yup_to_zup
    dirs = sphere_directions(step_deg, max_deg)
    out = {}
    for jn, seg in SPHERE_BODIES.items():
        b = char["bodies"].get(jn)
        if b is None or b["shape"] != "sphere":
            continue
        r = b["param"][0] / 2
        for i, u in enumerate(dirs):
            out[f"{seg}_sphere{i:02d}"] = (seg, M(b["attach"] + r * u))
    return out


def _contact_geometry(char, sphere_points=False):
    """End sites and surface points (segment local frames, Z-up axes, metres)
    from the character's BodyDefs.  DeepMimic sizes: box Param0-2 are the
    full x/y/z extents, a sphere's Param0 its diameter."""
    M = C.yup_to_zup
    b = char["bodies"]
    ends, extra = {}, {}

    def body(name):
        return b.get(name)

    neck = body("neck")
    if neck is not None and neck["shape"] == "sphere":
        ends["head"] = M(neck["attach"] + [0.0, neck["param"][0] / 2, 0.0])
        extra["back_of_head"] = ("head", M(neck["attach"] + [-neck["param"][0] / 2, 0.0, 0.0]))
        extra["forehead"] = ("head", M(neck["attach"] + [neck["param"][0] / 2, 0.0, 0.0]))
    root = body("root")
    if root is not None and root["shape"] == "sphere":
        extra["sacrum"] = ("pelvis", M(root["attach"] + [-root["param"][0] / 2, 0.0, 0.0]))
    chest = body("chest")
    if chest is not None and chest["shape"] == "sphere":
        extra["mid_back"] = ("chest", M(chest["attach"] + [-chest["param"][0] / 2, 0.0, 0.0]))
        extra["upper_back"] = ("chest", M(chest["attach"] + [-0.8 * chest["param"][0] / 2, 0.6 * chest["param"][0] / 2, 0.0]))
    for side, jside in (("l", "left"), ("r", "right")):
        foot = body(f"{jside}_ankle")
        if foot is not None and foot["shape"] == "box":
            c, (sx, sy, sz) = foot["attach"], foot["param"]
            sole = c[1] - sy / 2
            heel_x, toe_x = c[0] - sx / 2, c[0] + sx / 2
            ends[f"foot_{side}"] = M([toe_x, sole, c[2]])
            extra[f"heel_{side}"] = (f"foot_{side}", M([heel_x, sole, c[2]]))
            extra[f"ball_{side}"] = (f"foot_{side}", M([heel_x + 0.75 * sx, sole, c[2]]))
            for tag, x in (("heel", heel_x), ("toe", toe_x)):
                for edge, z in (("in", -1.0), ("out", 1.0)):
                    # right foot: +z is outward (the right hip is at +z)
                    zz = c[2] + (z if side == "r" else -z) * sz / 2
                    extra[f"{tag}_{side}_{edge}"] = (f"foot_{side}", M([x, sole, zz]))
        hand = body(f"{jside}_wrist")
        if hand is not None and hand["shape"] == "sphere":
            r = hand["param"][0] / 2
            tip = hand["attach"] + [0.0, -r, 0.0]
            ends[f"hand_{side}"] = M(tip)
            extra[f"palm_{side}"] = (f"hand_{side}", M(tip))
    if sphere_points:
        extra.update(sphere_surface_points(char))
    return ends, extra

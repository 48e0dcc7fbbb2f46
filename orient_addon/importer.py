"""Take → tracker → Action: the synchronous path behind ``orient.import_take``
(and Bake).  Usable headless: no UI, no timers.

Steps: :func:`core.takefile.read_take` (its stored calibration
``take.calibration["mount"]`` is applied by ``take.segment_quat()``;
optionally a fresh T/N-pose calibration from the take's first seconds),
:func:`core.trackers.track_take` for the pelvis path, then
:func:`.keying.key_motion` onto the target armature (created from the take's
body model when there is none), at the scene's rate (resampled) or at the
take's rate (the scene's rate is set to it).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from . import armature, bonemap, keying
from .compat import OrientInputError, calibration, root_motion as _root_motion, takefile, trackers


@dataclass
class ImportResult:
    obj: object
    action: object
    n_frames: int
    frame_start: int
    frame_end: int
    tracker: str
    frames: np.ndarray = field(repr=False, default=None)
    pelvis_pos: np.ndarray = field(repr=False, default=None)
    info: dict = field(default_factory=dict)


def take_name(path) -> str:
    return os.path.splitext(os.path.basename(os.fspath(path)))[0] or "take"


def target_bone_map(obj) -> dict:
    """The armature's bone map: its edited map if it has one, else
    auto-detected (stored on the object so the user can edit it)."""
    from . import props

    group = getattr(obj, "orient_map", None)  # None when the add-on's properties are not registered
    m = props.get_map(group) if group is not None and len(group.items) else {}
    if not m:
        _, m, _ = bonemap.detect([b.name for b in obj.data.bones])
        if group is not None:
            props.set_map(group, m)
    return m


def live_solver(obj, body):
    """The solver the live preview poses ``obj`` with — the same keys Bake
    makes: Orient's own armature through its body's rests, any other rig
    through :func:`orient_addon.retarget.live_solver` (rest alignment, root
    scale and offset), so an A-pose rig previews as it bakes."""
    m = target_bone_map(obj)
    own = armature.body_of(obj)
    if own is not None:
        return keying.BoneSolver(obj, m, own.rest_quat, base_matrix=keying.base_matrix(obj))
    from . import retarget

    return retarget.live_solver(obj, body, m)


def import_take(context, filepath, tracker=None, tracker_params=None, frame_rate_mode="KEEP",
                target=None, key_contacts=True, contact_markers=False, calibrate=None,
                calib_seconds=1.0, name=None, progress=None, take=None, root_motion="BONE", smooth=False,
                foot_lock=False, root_smoothing=_root_motion.DEFAULT_SMOOTH_S):
    """Import one take onto ``target`` (None: create Orient's armature).

    ``calibrate``: None (use the take's stored calibration) or "T"/"N" to
    recompute the mounts from the first ``calib_seconds`` of the take.
    ``root_motion``: ``'BONE'``, ``'OBJECT'`` or ``'IN_PLACE'``
    (:func:`orient_addon.keying.key_motion`); ``root_smoothing``: the
    Gaussian sigma (s, ≥ 0) of the ground path and heading for OBJECT and
    IN_PLACE (:mod:`core.root_motion`).  ``smooth``: the tracker's
    offline smoother (``track_take(smooth=True)``).  ``foot_lock``: hold
    each foot where the tracker has it in contact (two-bone IK on the rig,
    :mod:`orient_addon.footlock`).
    ``progress(fraction)`` in [0, 1].  Raises OrientInputError for bad
    files or options; returns an :class:`ImportResult`.
    """
    scene = context.scene
    step = progress or (lambda f: None)
    if take is None:
        try:
            take = takefile.read_take(filepath)
        except FileNotFoundError:
            raise OrientInputError(filepath, None, "an existing take file", "no such file") from None
        except IsADirectoryError:
            raise OrientInputError(filepath, None, "a take file", "a directory") from None
        except PermissionError:
            raise OrientInputError(filepath, None, "a readable file", "permission denied") from None
    if take.n_frames < 2:
        raise OrientInputError(filepath, None, "a take with at least 2 frames", take.n_frames)
    step(0.05)
    if calibrate:
        calibration.calibrate_take(take, 0.0, calib_seconds, calibrate)
    root_motion = _root_motion.parse_mode(root_motion, "root_motion")
    root_smoothing = _root_motion.parse_smoothing(root_smoothing, "root_smoothing")
    tracker = tracker or trackers.DEFAULT_TRACKER
    params = dict(tracker_params or {})
    if smooth:
        params["smooth"] = True
    res = trackers.track_take(take, tracker=tracker, **params)
    step(0.45)
    seg = take.segment_quat()
    prob = res.contact_prob if (key_contacts or foot_lock) else None
    if frame_rate_mode == "TAKE":
        fps = float(take.rate)
        scene.render.fps = int(round(fps))
        scene.render.fps_base = round(fps) / fps if fps > 0 else 1.0
        frames, times = keying.motion_frames(take.times, fps, scene.frame_start, resample_to_scene=False,
                                             take_rate=take.rate)
        q, p, c = seg, res.pos, prob
    else:
        fps = scene.render.fps / scene.render.fps_base
        frames, times = keying.motion_frames(take.times, fps, scene.frame_start, resample_to_scene=True)
        q, p, c = keying.resample(take.times, seg, res.pos, times, prob)
    obj = target
    if obj is None:
        obj = armature.create_body_armature(context, take.body, name=f"Orient {take_name(filepath)}")
        from . import props

        if hasattr(obj, "orient_map"):
            props.set_map(obj.orient_map, bonemap.PRESETS["BUILTIN"])
    bmap = target_bone_map(obj)
    own_body = armature.body_of(obj)
    step(0.5)
    lock_prob = c if foot_lock else None
    if not key_contacts:
        c = None
    names = list(take.body.point_names) if c is not None else None
    if own_body is None or foot_lock:
        # a rig of another shape (A-pose, other rolls and proportions): retarget
        from . import retarget

        act, _ = retarget.apply_retarget(obj, take.body, frames, q, p, name or take_name(filepath),
                                         mapping=bmap, contact_prob=c, point_names=names, measured=take.measured,
                                         root_motion=root_motion, fps=fps, progress=lambda f: step(0.5 + 0.5 * f),
                                         foot_lock_prob=lock_prob, root_smooth=root_smoothing)
    else:
        act = keying.key_motion(
            obj, frames, q, p, bmap, name or take_name(filepath), seg_rest=own_body.rest_quat,
            contact_prob=c, point_names=names, progress=lambda f: step(0.5 + 0.5 * f), measured=take.measured,
            root_motion=root_motion, fps=fps, root_smooth=root_smoothing)
    act["orient_take"] = os.fspath(filepath)
    act["orient_tracker"] = str(tracker)
    keying.clear_contact_markers(scene)   # the markers describe the take just baked, no other
    if contact_markers and res.anchor is not None:
        anchor = res.anchor
        if frame_rate_mode != "TAKE":
            idx = np.clip(np.searchsorted(take.times, times, side="right") - 1, 0, take.n_frames - 1)
            anchor = res.anchor[idx]
        keying.add_contact_markers(scene, frames, anchor, list(take.body.point_names))
    scene.frame_end = int(frames[-1])
    step(1.0)
    return ImportResult(obj, act, len(frames), int(frames[0]), int(frames[-1]), str(tracker),
                        frames=frames, pelvis_pos=p, info=dict(res.info) if res.info else {})

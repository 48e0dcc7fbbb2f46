"""Foot skate before/after foot locking, measured on Blender's own pose.

For each sample take and each target rig (Orient's armature, and a
Mixamo-style rig retargeted from the performer scaled by ``--scale``, which
is where proportions differ and feet slide), the take is baked twice —
without and with ``foot_lock`` — and Blender's evaluated pose
(``matrix_world @ pose_bone.head`` after ``frame_set``) gives each ankle's
world path; the foot's contact points follow it (the source's offsets
from the ankle, scaled by the retarget).  Skate = horizontal path length
of the planted point (the foot point most likely in contact, while it
stays the same and the foot is in contact: the tracker's probabilities,
the lock's hysteresis), both feet summed (m), and per second of contact
(cm/s, mean of the feet).  "truth contacts": the same slide where the
simulation's truth labels (``take.truth.contacts``) have the foot down,
the planted point being the lowest truly-in-contact foot point — a check
that does not come from the tracker the lock uses.  ``--detail`` adds,
per foot and locked take, the diagnosis: how often the anchor changes
within a contact and how much of the slide happens at those frames.

    PYTHONPATH=$PWD .venv/bin/python bench/bench_foot_lock.py [--takes walk,run] [--scale 0.9] \
        [--tracker contact|body] [--detail]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def scaled_mixamo(bpy, body, k, name):
    """A Mixamo-named T-pose rig of the performer's shape scaled by ``k``
    (built by the add-on's template builder on a scaled body)."""
    from core.body import BodyModel
    from orient_addon import retarget

    small = BodyModel.builtin(body.height() * k)
    return retarget.build_rig_template(bpy.context, "mixamo", small, name=name)


def ankle_paths(bpy, obj, bones, frames):
    out = {b: np.empty((len(frames), 3)) for b in bones}
    sc = bpy.context.scene
    for i, f in enumerate(frames):
        sc.frame_set(int(f))
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        for b in bones:
            out[b][i] = tuple(ev.matrix_world @ ev.pose.bones[b].head)
    return out


def anchor_changes(points, anchor, contact):
    """Frames where the anchor changes within a contact: how many, the
    horizontal step (m) of the new anchor point there summed and at most."""
    i = np.flatnonzero(contact[1:] & contact[:-1] & (anchor[1:] != anchor[:-1])) + 1
    step = np.linalg.norm(points[i, anchor[i], :2] - points[i - 1, anchor[i], :2], axis=1)
    return len(i), float(step.sum()), float(step.max()) if len(i) else 0.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--takes", default="walk,run,handstand,roll")
    ap.add_argument("--scale", type=float, default=0.9, help="Mixamo rig size / performer size (default 0.9)")
    ap.add_argument("--tracker", default=None, help="tracker whose contacts the lock uses (default: the add-on's)")
    ap.add_argument("--detail", action="store_true", help="per foot: anchor changes and the slide at them")
    args = ap.parse_args(argv)
    import bpy

    from core.takefile import read_take
    from orient_addon import footlock, importer
    from orient_addon.footlock import contact_mask

    rows = []
    for name in args.takes.split(","):
        path = ROOT / "sample_data" / f"{name}.otake"
        take = read_take(path)
        for rig in ("orient", "mixamo"):
            res = {}
            for lock in (False, True):
                bpy.ops.wm.read_factory_settings(use_empty=True)
                target = None if rig == "orient" else scaled_mixamo(bpy, take.body, args.scale, "mixamo")
                t0 = time.perf_counter()
                r = importer.import_take(bpy.context, str(path), target=target, frame_rate_mode="TAKE",
                                         key_contacts=True, foot_lock=lock,
                                         tracker=args.tracker)
                dt = time.perf_counter() - t0
                m = importer.target_bone_map(r.obj)
                feet = {s: m[f"foot_{s}"] for s in "lr"}
                paths = ankle_paths(bpy, r.obj, list(feet.values()), r.frames)
                from core.trackers import track_take

                prob = track_take(take, tracker=r.tracker).contact_prob
                k = float(r.action.get("orient_retarget_scale", 1.0))
                posture = take.body.fk(take.segment_quat())
                names = list(take.body.point_names)
                tot, rate_, truth_rate = [], [], []
                details = []
                truth = np.asarray(take.truth.contacts, dtype=bool) if take.truth is not None else None
                for s, b in feet.items():
                    c = contact_mask(prob, names, s)
                    idx = [names.index(p) for p in footlock.FOOT_POINTS[s]]
                    rel = posture[:, idx] - posture[:, names.index(f"joint:foot_{s}")][:, None]
                    pts = paths[b][:, None] + k * rel          # the foot's points on the rig (Blender's ankle)
                    anchor = np.argmax(prob[:, idx], axis=1)
                    a, v = footlock.anchor_skate(pts, anchor, c, take.rate)
                    tot.append(a)
                    rate_.append(v)
                    if args.detail and lock:
                        details.append((s, *anchor_changes(pts, anchor, c), a))
                    if truth is not None:
                        # against the simulation's truth labels: the foot is in contact where one of its
                        # points truly is; the planted point is the lowest truly-in-contact one on the rig
                        tc = truth[:, idx]
                        z = np.where(tc, pts[..., 2], np.inf)
                        truth_rate.append(footlock.anchor_skate(pts, np.argmin(z, axis=1), tc.any(axis=1),
                                                                take.rate)[1])
                res[lock] = (sum(tot), float(np.mean(rate_)), dt,
                             float(np.mean(truth_rate)) if truth_rate else float("nan"))
            rows.append((name, rig, res[False], res[True]))
            print(f"{name:10s} {rig:7s} skate {res[False][0]:.3f} m ({100 * res[False][1]:.1f} cm/s) -> "
                  f"{res[True][0]:.3f} m ({100 * res[True][1]:.1f} cm/s); truth contacts "
                  f"{100 * res[False][3]:.1f} -> {100 * res[True][3]:.1f} cm/s; bake {res[False][2]:.2f} s -> "
                  f"{res[True][2]:.2f} s", flush=True)
            for side, n_ch, at_ch, max_ch, total in details if args.detail else ():
                print(f"    locked, foot {side}: {n_ch} anchor changes in contact, slide at them {100 * at_ch:.2f} cm "
                      f"(max {100 * max_ch:.2f} cm), elsewhere {100 * (total - at_ch):.2f} cm", flush=True)
    return rows


if __name__ == "__main__":
    main()

"""Units silent at the start of a take, through the real network path.

The performer's walk and run (``core.performer``, ``orient3`` noise) are
served by the simulated base station over a real pseudo-terminal with the
chest and head units silent from the start for each of ``--durations``
seconds (``bursts``), captured into a take (the capture stores the identity
quaternion for a unit before its first sample), and read back.  Prints per
clip and seed:

* the frame-0 posture error (cm) of the points on the chest and head
  against the simulator's truth (``take.body.fk(take.truth.seg_quat)``):
  lossless, then per silence the reading of the take
  (:meth:`core.take.Take.posture`) and what the stored identity gives;
* the tracker's (default ``DEFAULT_TRACKER``) final pelvis error (m),
  lossless and per silence.

Usage: ``python bench/bench_lead_gap.py [--seeds 0 1 2] [--clips walk run]
[--durations 0.08 0.2 2] [--speed 16] [--tracker contact]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import quat as Q  # noqa: E402
from core.body import SEGMENT_INDEX  # noqa: E402
from core.net.capture import serve_and_capture  # noqa: E402
from core.performer import perform  # noqa: E402
from core.sim import simulate  # noqa: E402
from core.trackers import DEFAULT_TRACKER, track_take  # noqa: E402

SILENT = [SEGMENT_INDEX["chest"], SEGMENT_INDEX["head"]]


def trunk_cm(take, posture0):
    truth0 = take.body.fk(take.truth.seg_quat[:1])[0]
    on = np.isin(take.body.point_segment, SILENT)
    return 100.0 * float(np.linalg.norm(posture0 - truth0, axis=1)[on].max())


def final_m(take, tracker):
    r = track_take(take, tracker)
    return float(np.linalg.norm(r.pos[-1] - take.truth.pelvis_pos[-1]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--clips", nargs="+", default=["walk", "run"])
    ap.add_argument("--durations", type=float, nargs="+", default=[0.08, 0.2, 2.0])
    ap.add_argument("--speed", type=float, default=16.0)
    ap.add_argument("--tracker", default=DEFAULT_TRACKER)
    a = ap.parse_args(argv)
    d = Path(tempfile.mkdtemp())
    print(f"tracker {a.tracker}; frame-0 trunk error cm (read / stored identity); final error m")
    for name in a.clips:
        for s in a.seeds:
            src = simulate(perform(name), noise="orient3", seed=s)
            ll, _ = serve_and_capture(src, d / "c.otake", speed=a.speed, seed=1)
            cells = [f"lossless {trunk_cm(ll, ll.posture()[0]):.1f} cm, {final_m(ll, a.tracker):.2f} m"]
            for dur in a.durations:
                got, _ = serve_and_capture(src, d / "c.otake", speed=a.speed, seed=1,
                                           bursts=[(dev, 0.0, dur) for dev in SILENT])
                stored = got.body.fk(Q.mul(Q.normalize(got.quat[:1]), Q.conj(got.calibration["mount"])[None]))[0]
                cells.append(f"{dur:g} s {trunk_cm(got, got.posture()[0]):.1f} / {trunk_cm(got, stored):.1f} cm, "
                             f"{final_m(got, a.tracker):.2f} m")
            print(f"{name} seed {s}: " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()

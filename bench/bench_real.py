"""The real score: the NeuRA S02 walk (real Xsens MTw units, Vicon truth).

Imports the recording's nine MT Manager exports with ``orient import``
(``PLACEMENT`` below: pelvis, thighs, shanks and feet; the two extra shank
units are left out), tracks the take with the default ``contact`` tracker,
its offline smoother, the paper's CTKF and the lowest-point and
integration baselines, and scores every pelvis path with
:mod:`core.evaluate_real` — beside Xsens MVN's own reconstruction of the
same trial (its BVH, frames matched by horizontal speed cross-correlation)
scored the same way.

    ORIENT_SHARED_DATA=/path/to/shared/data .venv/bin/python bench/bench_real.py \
        [--height 1.73] [--body BODY.toml] [--import-arg=--ARG ...] [--tracker-param NAME=VALUE ...]

``bench/bench_accuracy.py`` calls :func:`accuracy_section` for the "Real
sensors" section of ``docs/accuracy.md``.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from core import evaluate_real as R  # noqa: E402
from core.evaluate import DEFAULT_DATA  # noqa: E402

#: Unit serial → Orient segment (the dataset README's placement).
PLACEMENT = {
    "00B40B91": "pelvis",
    "00B40C45": "thigh_l", "00B40C3C": "thigh_r",
    "00B40C44": "shank_l", "00B40C47": "shank_r",
    "00B40C55": "foot_l", "00B40C48": "foot_r",
}
#: The other pair of shank units, strapped near the ankles.
ANKLE_SHANKS = {"00B40BA5": "shank_l", "00B40C35": "shank_r"}
#: The performer's stature (m) given to the importer: Xsens MVN's own body
#: model of the trial (its BVH skeleton: floor to hips 0.95 m + hips to the
#: top of the head 0.78 m).
HEIGHT = 1.73
#: (row name, tracker, smooth); the default tracker first.
#: (row name, tracker, offline smoother[, tracker parameters]); ``body`` is the default.
RUNS = (("body", "body", False), ("body, foot_ins=2 (opt-in)", "body", False, {"foot_ins": 2}),
        ("contact", "contact", False), ("contact+rts", "contact", True), ("ctkf", "ctkf", False),
        ("lp", "lp", False), ("int", "int", False))


def data_dir(base=None) -> Path:
    return Path(base) if base is not None else DEFAULT_DATA / R.NEURA_DIR


def importer_available() -> bool:
    """Whether this tree's ``orient`` has the ``import`` command."""
    import argparse

    from core import cli

    subs = [a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return any("import" in a.choices for a in subs)


def placement_toml(ankle_shanks=False) -> str:
    """The placement; ``ankle_shanks``: the shanks' units near the ankles instead."""
    p = dict(PLACEMENT)
    if ankle_shanks:
        p = {k: v for k, v in p.items() if not v.startswith("shank")} | ANKLE_SHANKS
    return "[placement]\n" + "".join(f'{k} = "{v}"\n' for k, v in p.items())


def import_take(out, d=None, height=HEIGHT, body=None, extra=(), ankle_shanks=False):
    """Run ``orient import`` on the raw exports; returns the take's path."""
    d = data_dir(d)
    out = Path(out)
    placement = out.parent / "PLACEMENT.toml"
    placement.write_text(placement_toml(ankle_shanks), encoding="utf-8")
    files = sorted(str(p) for p in (d / "rawimu").glob("*.txt"))
    cmd = [sys.executable, "-m", "core", "import", *files, "--placement", str(placement), "-o", str(out)]
    if body is not None:
        cmd += ["--body", str(body)]
    elif height is not None:
        cmd += ["--height", str(height)]
    cmd += list(extra)
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                       env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    if p.returncode != 0:
        raise RuntimeError(f"orient import failed ({p.returncode}): {p.stderr.strip()}")
    return out


def measured_body_toml(ref, height=HEIGHT) -> str:
    """``BODY.toml`` text with the performer's lower body measured on Vicon's
    joint positions over the window (medians; both sides averaged): thigh
    ``?FEP``–``?FEO``, shank ``?FEO``–``?TIO``, hip width ``LFEP``–``RFEP``,
    ankle height and ankle → toe marker (horizontal) over the labelled
    stance frames, pelvis height of ``PELV`` above the hip joints' midpoint."""
    v = ref.vicon

    def med(a, b, sel=slice(None), horiz=False):
        d = (v[a] - v[b])[sel]
        return float(np.median(np.linalg.norm(d[:, :2] if horiz else d, axis=1)))

    dims = {
        "thigh": np.mean([med("LFEP", "LFEO"), med("RFEP", "RFEO")]),
        "shank": np.mean([med("LFEO", "LTIO"), med("RFEO", "RTIO")]),
        "hip_width": med("LFEP", "RFEP"),
        "ankle_height": np.mean([np.median(v["LTIO"][ref.steps[:, 0], 2]), np.median(v["RTIO"][ref.steps[:, 1], 2])]),
        "foot": np.mean([med("LTOE", "LTIO", ref.steps[:, 0], True), med("RTOE", "RTIO", ref.steps[:, 1], True)]),
        "pelvis_height": float(np.median(ref.pelvis[:, 2] - 0.5 * (v["LFEP"][:, 2] + v["RFEP"][:, 2]))),
    }
    return "[body]\n" + f"height = {height:g}\n" + "".join(f"{k} = {x:.4f}\n" for k, x in dims.items())


def tracker_contacts(res, body):
    """(N, 2) bool stance [left, right]: contact probability of a foot point
    > 0.5 (:func:`core.evaluate_real.foot_contacts`); for trackers without
    probabilities (LP) the anchor on a foot point; None for Int."""
    if res.contact_prob is not None:
        return R.foot_contacts(res.contact_prob, body)
    anchor = np.asarray(res.anchor)
    if not (anchor >= 0).any():
        return None
    return np.stack([np.isin(anchor, body.points_on(s)) for s in ("foot_l", "foot_r")], axis=1)


def hips_forward(take):
    """(N, 3) the take's horizontal facing from its posture's hip joints."""
    post, b = take.posture(), take.body
    return R.forward_from_hips(post[:, b.point_index("joint:thigh_l")], post[:, b.point_index("joint:thigh_r")])


def score_take(take, ref, runs=RUNS, params=None):
    """Track ``take`` with each run and score it: list of
    :class:`core.evaluate_real.RealScore` (``extra["result"]`` the track, ``extra["seconds"]`` CPU)."""
    from core.trackers import track_take

    params = params or {}
    out = []
    for name, tracker, smooth, *own in runs:
        kw = dict(own[0]) if own else {}
        if tracker in ("contact", "body"):
            kw.update(params)
        t0 = time.process_time()
        res = track_take(take, tracker, smooth=smooth, **kw)
        el = time.process_time() - t0
        s = R.score_path(name, take.times, res.pos, ref, tracker_contacts(res, take.body))
        s.extra.update(result=res, seconds=el, same=R.score_path(
            name, take.times, res.pos, ref, forward=hips_forward(take), forward_offset=R.pelv_forward_offset(ref)))
        out.append(s)
    return out


def run_all(d=None, height=HEIGHT, body=None, extra=(), params=None, runs=RUNS, ankle_shanks=False):
    """``(scores, note)``: Xsens MVN's row, then each tracker's on the
    imported take (none, with the reason in ``note``, when this tree has
    no ``orient import``)."""
    d = data_dir(d)
    ref = R.load_neura_reference(d)
    scores = [R.score_mvn_bvh(ref, d / R.NEURA_MVN_BVH)]
    scores[0].extra["same"] = R.score_mvn_bvh(ref, d / R.NEURA_MVN_BVH, same_point=True)
    if not importer_available():
        return scores, "`orient import` is not on this tree: only Xsens MVN's row"
    from core.takefile import read_take

    with tempfile.TemporaryDirectory() as tmp:
        path = import_take(Path(tmp) / "neura_s02_walk.otake", d, height, body, extra, ankle_shanks)
        take = read_take(path)
    scores += score_take(take, ref, runs, params)
    return scores, ""


def _f(x, fmt):
    return "–" if x is None or not math.isfinite(x) else format(x, fmt)


def markdown_table(scores) -> str:
    lines = ["| path | final h (m) | % of path | RMS h (m) | final v (m) | yaw fit (°) | "
             "foot contact precision | foot contact recall | % of path, PELV point | RMS h (m), PELV point |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in scores:
        same = s.extra.get("same")
        sp = (_f(same.pct, ".2f"), f"{same.rms_h:.3f}") if same is not None else ("–", "–")
        lines.append(f"| {s.name} | {s.final_h:.3f} | {_f(s.pct, '.2f')} | {s.rms_h:.3f} | {s.final_v:+.3f} | "
                     f"{s.yaw_deg:.1f} | {_f(s.precision, '.2f')} | {_f(s.recall, '.2f')} | {sp[0]} | {sp[1]} |")
    return "\n".join(lines)


def accuracy_section(d=None) -> list:
    """The "Real sensors" section of docs/accuracy.md (lines)."""
    head = ["## Real sensors", ""]
    d = data_dir(d)
    if not R.data_available(d):
        return head + [f"Not run: the NeuRA walk is not at `{d}`.", ""]
    scores, note = run_all(d)
    mvn = scores[0]
    return head + [
        "The NeuRA S02 walk (`../shared/data/real_imu/neura_s02_walk`): nine real Xsens MTw units (seven used: "
        "pelvis, thighs, shanks, feet), 100 Hz, imported with `orient import` (`--height "
        f"{HEIGHT:g}`) and tracked with the defaults; scored by `core/evaluate_real.py` on the Vicon window "
        f"(raw rows {R.NEURA_WINDOW[0]}–{R.NEURA_WINDOW[1]}, {mvn.dist:.2f} m of pelvis path) after a yaw + "
        f"translation fit on its first {R.FIT_SECONDS:g} s. Foot contact: a foot point's contact probability "
        "> 0.5 against the reviewed stance labels. Xsens MVN: its own BVH of the trial, frames matched by "
        f"horizontal speed cross-correlation (lag {mvn.extra['lag']:+d} frames, r = {mvn.extra['corr']:.3f}). "
        "Target: the default tracker ≤ 2 % and RMS ≤ 0.08 m. Rerun: `bench/bench_real.py`. "
        "The last two columns score the point Vicon's `PELV` marks on each path: "
        f"{100 * R.pelv_forward_offset(R.load_neura_reference(d)):.1f} cm in front of the hip joints "
        "(measured on Vicon), along the path's own facing from its hip joints — a tracker's pelvis origin "
        "and MVN's `Hips` sit over the hip joints, 10 cm apart from `PELV` after the turn for that alone "
        "(`core/evaluate_real.py`, item 4). What limits it, measured: `docs/experiments/real-walk.md`.",
        "",
        markdown_table(scores),
        "",
    ] + ([note, ""] if note else [])


def main(argv=None):
    from core.trackers import parse_tracker_params

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", help="the neura_s02_walk folder (default under ../shared/data)")
    ap.add_argument("--height", type=float, default=HEIGHT, help=f"stature given to the importer (m, {HEIGHT})")
    ap.add_argument("--body", help="BODY.toml given to the importer instead of --height")
    ap.add_argument("--vicon-body", action="store_true",
                    help="give the importer the lower body measured on Vicon (measured_body_toml)")
    ap.add_argument("--ankle-shanks", action="store_true", help="the shank units near the ankles instead")
    ap.add_argument("--import-arg", action="append", default=[], help="extra argument to orient import")
    ap.add_argument("--tracker-param", action="append", default=[], help="contact / body tracker NAME=VALUE")
    args = ap.parse_args(argv)
    d = data_dir(args.data)
    if not R.data_available(d):
        print(f"the NeuRA walk is not at {d} (set ORIENT_SHARED_DATA)")
        return 1
    t0 = time.perf_counter()
    body = args.body
    tmp = None
    if args.vicon_body:
        tmp = tempfile.TemporaryDirectory()
        body = Path(tmp.name) / "BODY.toml"
        body.write_text(measured_body_toml(R.load_neura_reference(d), args.height), encoding="utf-8")
        print(body.read_text(encoding="utf-8"))
    scores, note = run_all(d, args.height, body, args.import_arg, parse_tracker_params(args.tracker_param),
                           ankle_shanks=args.ankle_shanks)
    print(markdown_table(scores))
    if note:
        print(note)
    mvn = scores[0]
    print(f"\nMVN frame lag {mvn.extra['lag']:+d} (r = {mvn.extra['corr']:.3f}); path {mvn.dist:.2f} m; "
          f"{time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

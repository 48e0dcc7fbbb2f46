"""Headless batch conversion: takes (or mocap files) → .blend / .fbx / .bvh.

One code path for every entry point — ``orient convert`` (the project's
command line, with the ``bpy`` module), ``blender -b -c orient convert``
(:mod:`.cli_command`) and ``blender -b -P scripts/orient_convert.py --``.
Everything here is synchronous: no timers, no modal operators (neither runs
under ``blender -b``).

Per file, in a fresh empty scene (``read_homefile(use_empty=True,
use_factory_startup=True)``: the factory startup file, emptied; unlike
``read_factory_settings`` it leaves the preferences and the enabled
extensions — this one included — alone, and costs ~10 ms instead of
~100–300 ms):

1. the take is read (:func:`core.takefile.read_take`), or a mocap file
   (BVH, ASF/AMC, DeepMimic, MVNX) is loaded (:func:`core.mocap.load_mocap`)
   and simulated into a take (:func:`core.sim.simulate`) — pipeline tests;
2. the pelvis path is tracked (:func:`core.trackers.track_take`);
3. the motion is keyed: onto Orient's body armature through the add-on's
   importer (:func:`orient_addon.importer.import_take` → ``keying``), or
   retargeted onto a rig (``--rig mixamo|unreal|rigify`` templates or
   ``--rig FILE.blend:Armature``) through :mod:`.retarget`;
4. the take's metadata go on the armature object as custom properties;
5. outputs are written: ``.blend`` (Action assigned, slot assigned, frame
   range set), ``.fbx`` (:mod:`.export` preset), ``.bvh``.

``--jobs N`` runs N worker processes (spawned, never forked: bpy is not
fork-safe) — the same Python for the ``bpy`` module, or Blender's own
binary with ``-b --factory-startup`` when running inside Blender
(:class:`.worker_pool.WorkerPool`).  Each worker converts one file at a
time, in a fresh scene, as the parent hands them out (one JSON line on its
stdin per file, one ``ORIENT_RESULT {json}`` line back); a worker that
crashes fails only the file it was on.  With
the bpy 4.2 *module* (pip wheel) a single file is converted in one such
worker too, because that bpy segfaults at interpreter exit once the
add-on's properties were registered (:func:`bpy_exit_crashes`).
"""

from __future__ import annotations

import glob
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .compat import OrientInputError, mocap, root_motion as _root_motion, sim, takefile, trackers
from .worker_pool import RESULT_TAG, WorkerDied, WorkerPool

FORMATS = ("blend", "fbx", "bvh")
TAKE_EXT = (".otake",)
MOCAP_EXT = (".bvh", ".amc", ".json", ".txt", ".mvnx")
RIG_TEMPLATES = ("builtin", "mixamo", "unreal", "rigify")


@dataclass
class ConvertOptions:
    """What to do with every input (all JSON-serialisable, for workers).

    outdir: output folder; formats: subset of :data:`FORMATS`; tracker:
    tracker name (None = the core's default); tracker_params: its keyword
    parameters; rig: None/"builtin", a template name or "FILE.blend:Name";
    bone_map: a bone-map preset name for a studio rig (None = auto-detect);
    fps: "take" or a number (the scene rate the take is resampled to);
    preset: FBX preset; root_motion: BONE, OBJECT or IN_PLACE
    (:func:`orient_addon.keying.key_motion`); root_smoothing: the ground
    path's Gaussian sigma for OBJECT / IN_PLACE, seconds ≥ 0
    (:mod:`core.root_motion`); foot_lock: IK-lock planted
    feet (:mod:`orient_addon.footlock`); noise / seed: simulation of mocap inputs;
    character: DeepMimic character file for .txt/.json mocap inputs;
    debug: print the full traceback of an internal error on stderr.
    """

    outdir: str
    formats: tuple = ("blend", "fbx")
    tracker: str | None = None
    tracker_params: dict = field(default_factory=dict)
    rig: str | None = None
    bone_map: str | None = None
    fps: str = "take"
    preset: str = "unity"
    root_motion: str = "BONE"
    root_smoothing: float = _root_motion.DEFAULT_SMOOTH_S
    foot_lock: bool = False
    noise: str = "orient3"
    seed: int = 0
    character: str | None = None
    debug: bool = False

    def __post_init__(self):
        fmts = self.formats.split(",") if isinstance(self.formats, str) else list(self.formats)
        fmts = [f.strip().lower().lstrip(".") for f in fmts if f.strip()]
        bad = [f for f in fmts if f not in FORMATS]
        if bad or not fmts:
            raise OrientInputError("--format", None, "a comma list of " + ", ".join(FORMATS), ",".join(bad) or "nothing")
        self.formats = tuple(dict.fromkeys(fmts))
        from . import export

        if self.preset not in export.PRESETS:
            raise OrientInputError("--preset", None, "one of " + ", ".join(export.PRESETS), self.preset)
        self.root_motion = _root_motion.parse_mode(self.root_motion)
        self.root_smoothing = _root_motion.parse_smoothing(self.root_smoothing, "--root-smoothing")
        self.fps = str(self.fps).lower()
        if self.fps != "take":
            try:
                v = float(self.fps)
            except ValueError:
                v = -1.0
            if not (0 < v <= 1000):
                raise OrientInputError("--fps", None, "'take' or a frame rate in Hz (e.g. 24, 30, 60)", self.fps)
        if self.rig and ":" not in self.rig.replace("\\", "/").rsplit("/", 1)[-1] and \
                not self.rig.lower().endswith(".blend") and self.rig.lower() not in RIG_TEMPLATES:
            raise OrientInputError("--rig", None, "one of " + ", ".join(RIG_TEMPLATES) + " or FILE.blend:ArmatureName",
                                   self.rig)


@dataclass
class FileResult:
    """The outcome of one input: what the summary table shows."""

    file: str
    ok: bool = False
    frames: int = 0
    duration: float = 0.0
    tracker: str = ""
    outputs: list = field(default_factory=list)
    seconds: float = 0.0
    error: str = ""
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)


# ------------------------------------------------------------------ inputs
def expand_inputs(patterns) -> list:
    """Files named by paths or globs, in order, without duplicates.  A
    pattern that matches nothing is a user error."""
    out = []
    for pat in patterns:
        pat = os.fspath(pat)
        hits = sorted(glob.glob(pat, recursive=True)) if glob.has_magic(pat) else [pat]
        if not hits:
            raise OrientInputError(pat, None, "at least one file matching the pattern", "no match")
        for h in hits:
            if os.path.isdir(h):
                raise OrientInputError(h, None, "a take or mocap file", "a directory")
            if h not in out:
                out.append(h)
    return out


def check_unique_stems(files) -> None:
    """Outputs are ``OUTDIR/<stem>.<format>``: two inputs with the same stem
    (``a/walk.otake`` and ``b/walk.otake``, or ``walk.bvh`` and
    ``walk.otake``) would overwrite each other — and race with ``--jobs`` —
    so they are refused before anything is converted.  Compared without
    case, as on case-insensitive file systems."""
    seen = {}
    for f in files:
        key = Path(f).stem.casefold()
        if key in seen:
            raise OrientInputError(f, None, f"a file name unique in the batch (outputs are OUTDIR/<name>.<format>, "
                                            f"and {seen[key]} has the same name: rename one)", Path(f).stem)
        seen[key] = f


def _is_take(path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(8) == takefile.MAGIC


def load_take(path, opts: ConvertOptions):
    """A :class:`core.take.Take` from a take file, or from a mocap file
    simulated with ``opts.noise`` / ``opts.seed`` (pipeline tests)."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise OrientInputError(path, None, "an existing take or mocap file", "no such file")
    if path.lower().endswith(TAKE_EXT) or _is_take(path):
        take = takefile.read_take(path)
        take.header.setdefault("path", path)
        return take, "take"
    kw = {"character": opts.character} if opts.character else {}
    clip = mocap.load_mocap(path, **kw)
    take = sim().simulate(clip, noise=opts.noise, seed=int(opts.seed))
    take.header.setdefault("source", f"{path} (simulated: noise {opts.noise}, seed {opts.seed})")
    take.header.setdefault("path", path)
    return take, "mocap"


# ------------------------------------------------------------------ scene
def _ensure_props():
    """The add-on's PropertyGroups (bone map on objects) — registered by the
    extension in Blender, registered here when running from plain bpy."""
    import bpy

    if not hasattr(bpy.types.Object, "orient_map"):
        from . import props

        props.register()


def _new_scene():
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    _ensure_props()
    return bpy.context


def _set_fps(scene, fps: float):
    r = int(round(fps))
    scene.render.fps = max(r, 1)
    scene.render.fps_base = (max(r, 1) / fps) if fps > 0 else 1.0


def _track(take, opts):
    name = opts.tracker or trackers.DEFAULT_TRACKER
    res = trackers.track_take(take, tracker=name, **dict(opts.tracker_params or {}))
    return name, res


def _motion_for_scene(context, take, res, opts):
    """Frames and the motion sampled on them (the add-on's keying helpers)."""
    from . import keying

    scene = context.scene
    seg = take.segment_quat()
    if opts.fps == "take":
        _set_fps(scene, float(take.rate))
        frames, times = keying.motion_frames(take.times, float(take.rate), scene.frame_start,
                                             resample_to_scene=False, take_rate=take.rate)
        return frames, seg, res.pos, res.contact_prob
    _set_fps(scene, float(opts.fps))
    frames, times = keying.motion_frames(take.times, float(opts.fps), scene.frame_start, resample_to_scene=True)
    q, p, c = keying.resample(take.times, seg, res.pos, times, res.contact_prob)
    return frames, q, p, c


def load_rig(context, spec, body):
    """The target armature for ``--rig``: a template built for ``body``
    (:func:`orient_addon.retarget.build_rig_template`) or an armature
    appended from ``FILE.blend:Name`` (with the objects parented to it)."""
    from . import retarget

    if spec.lower() in RIG_TEMPLATES:
        return retarget.build_rig_template(context, spec.lower(), body)
    blend, _, name = spec.rpartition(":")
    if not blend.lower().endswith(".blend"):
        blend, name = spec, ""
    if not os.path.isfile(blend):
        raise OrientInputError(blend, None, "an existing .blend file with the studio rig", "no such file")
    import bpy

    with bpy.data.libraries.load(blend, link=False) as (src, dst):
        names = list(src.objects)
        dst.objects = names
    arms = [o for o in dst.objects if o is not None and o.type == "ARMATURE"]
    if not arms:
        raise OrientInputError(blend, None, "an armature object in the file", "none")
    if not name:
        if len(arms) > 1:
            raise OrientInputError(spec, None, "FILE.blend:ArmatureName (the file has several armatures)",
                                   ", ".join(a.name for a in arms))
        name = arms[0].name
    rig = next((a for a in arms if a.name == name), None)
    if rig is None:
        raise OrientInputError(spec, None, "an armature named " + repr(name), ", ".join(a.name for a in arms))
    keep = {rig}
    for o in dst.objects:
        p = o.parent if o is not None else None
        while p is not None:
            if p == rig:
                keep.add(o)
                break
            p = p.parent
    for o in dst.objects:
        if o is None:
            continue
        if o in keep:
            context.scene.collection.objects.link(o)
        else:
            bpy.data.objects.remove(o)
    if rig.animation_data is not None:
        rig.animation_data.action = None
    context.view_layer.update()
    return rig


def _metadata(obj, take, path, kind, tracker, opts, res):
    """Provenance on the object: strings and numbers (JSON for structures)."""
    import numpy as np

    def js(v):
        def conv(x):
            if isinstance(x, np.ndarray):
                return x.round(9).tolist()
            if isinstance(x, (np.floating, np.integer)):
                return x.item()
            return str(x)

        return json.dumps(v, default=conv, sort_keys=True)

    cal = {k: v for k, v in (take.calibration or {}).items()}
    obj["orient_source"] = os.path.abspath(path)
    obj["orient_source_kind"] = kind
    obj["orient_tracker"] = tracker
    obj["orient_tracker_params"] = js(dict(opts.tracker_params or {}))
    obj["orient_calibration"] = js(cal)
    obj["orient_take_header"] = js({k: v for k, v in (take.header or {}).items()})
    obj["orient_rate"] = float(take.rate)
    obj["orient_take_frames"] = int(take.n_frames)
    obj["orient_duration"] = float(take.duration)
    obj["orient_body"] = obj.get("orient_body") or js(take.body.to_dict())
    obj["orient_root_motion"] = opts.root_motion
    if opts.root_motion != "BONE":
        obj["orient_root_smoothing"] = float(opts.root_smoothing)
    if res is not None and res.info:
        obj["orient_tracker_info"] = js({k: v for k, v in res.info.items() if np.ndim(v) == 0 or
                                         (hasattr(v, "__len__") and len(v) < 64)})


def convert_scene(context, path, opts: ConvertOptions, take=None, kind=None, timings=None):
    """Build the keyed scene for one input (steps 1–4 of the module
    docstring) in the current scene; returns ``(armature, take, tracker,
    n_frames)``."""
    from . import importer

    t0 = time.perf_counter()
    timings = {} if timings is None else timings
    if take is None:
        take, kind = load_take(path, opts)
    timings["load"] = time.perf_counter() - t0
    if take.n_frames < 2:
        raise OrientInputError(path, None, "a take with at least 2 frames", take.n_frames)
    name = importer.take_name(path)
    scene = context.scene
    scene.frame_start = 1
    rig_spec = (opts.rig or "builtin")
    if rig_spec.lower() == "builtin":
        mode = "TAKE" if opts.fps == "take" else "KEEP"
        if mode == "KEEP":
            _set_fps(scene, float(opts.fps))
        r = importer.import_take(context, path, tracker=opts.tracker, tracker_params=opts.tracker_params,
                                 frame_rate_mode=mode, key_contacts=True, contact_markers=False,
                                 name=name, take=take, root_motion=opts.root_motion, foot_lock=opts.foot_lock,
                                 root_smoothing=opts.root_smoothing)
        obj, n, tracker, res = r.obj, r.n_frames, r.tracker, None
        frames_end = r.frame_end
    else:
        from . import retarget

        tracker, res = _track(take, opts)
        frames, q, p, c = _motion_for_scene(context, take, res, opts)
        obj = load_rig(context, rig_spec, take.body)
        act, rr = retarget.apply_retarget(obj, take.body, frames, q, p, name, preset=opts.bone_map,
                                          contact_prob=c, point_names=list(take.body.point_names),
                                          root_motion=opts.root_motion, root_smooth=opts.root_smoothing,
                                          measured=take.measured,
                                          foot_lock_prob=c if opts.foot_lock else None)
        act["orient_take"] = os.fspath(path)
        act["orient_tracker"] = str(tracker)
        obj["orient_retarget_scale"] = float(rr.scale)
        obj["orient_bone_map"] = json.dumps(rr.mapping, sort_keys=True)
        n = len(frames)
        frames_end = int(frames[-1])
    scene.frame_start = 1
    scene.frame_end = int(frames_end)
    scene.frame_set(1)
    _metadata(obj, take, path, kind, tracker, opts, res)
    timings["track+key"] = time.perf_counter() - t0 - timings["load"]
    return obj, take, tracker, n


def write_outputs(context, obj, stem, opts: ConvertOptions, timings=None, notes=None) -> list:
    """Write the requested formats into ``opts.outdir``; returns the paths
    (the .blend first, then the others in ``--format`` order).  The .blend
    is always saved before any export, whatever the ``--format`` order:
    the exports restore any temporary change they make, but the saved file
    must not depend on that."""
    import bpy
    from . import export

    os.makedirs(opts.outdir, exist_ok=True)
    outs = []
    scene = context.scene
    context.view_layer.objects.active = obj
    for fmt in sorted(opts.formats, key=lambda f: f != "blend"):     # stable: blend, then as given
        t0 = time.perf_counter()
        p = os.path.join(opts.outdir, f"{stem}.{fmt}")
        if fmt == "blend":
            bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(p), check_existing=False, compress=False)
        elif fmt == "fbx":
            done = export.export_fbx(context, obj, p, opts.preset, scene.frame_start, scene.frame_end)
            if notes is not None:
                notes.append(f"fbx animation: {done.animation}")
        elif fmt == "bvh":
            export.export_bvh(context, obj, p, scene.frame_start, scene.frame_end)
        outs.append(p)
        if timings is not None:
            timings[fmt] = time.perf_counter() - t0
    return outs


def convert_file(path, opts: ConvertOptions) -> FileResult:
    """Convert one input in this process (fresh empty scene).  User errors
    become ``FileResult.error`` (one line); any other exception (a bug, or
    a file type that trips one) fails only this file, as ``"<path>:
    internal error: <type>: <message>"`` — its traceback goes to stderr
    with ``opts.debug`` only."""
    t0 = time.perf_counter()
    r = FileResult(file=os.fspath(path))
    try:
        context = _new_scene()
        r.timings["scene"] = time.perf_counter() - t0
        obj, take, tracker, n = convert_scene(context, path, opts, timings=r.timings)
        r.frames, r.duration, r.tracker = int(n), float(take.duration), str(tracker)
        stem = Path(path).stem
        r.outputs = write_outputs(context, obj, stem, opts, r.timings, r.notes)
        r.ok = True
    except OrientInputError as exc:
        r.error = str(exc)
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        r.error = f"{getattr(exc, 'filename', None) or path}: {exc.strerror or exc}"
    except Exception as exc:  # noqa: BLE001  (a bug: this file fails, the batch goes on)
        r.error = internal_error(path, exc, opts.debug)
    r.seconds = time.perf_counter() - t0
    return r


def internal_error(path, exc, debug=False) -> str:
    """The one-line report of an unexpected exception while converting
    ``path``; the traceback is printed on stderr when ``debug``."""
    if debug:
        import traceback

        traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)
    hint = "" if debug else " (run with --debug for the traceback)"
    msg = str(exc).strip().splitlines()
    return f"{os.fspath(path)}: internal error: {type(exc).__name__}: {msg[0] if msg else ''}{hint}"


# ------------------------------------------------------------ process exit
def bpy_exit_crashes() -> bool:
    """True when this process runs the ``bpy`` *module* (pip wheel, not
    Blender's own binary) of a version that segfaults at interpreter exit.

    Seen with the bpy 4.2.23 wheel: once any RNA property with a Python
    callback (``update=``, ``items=``, ``poll=`` — the add-on's
    PropertyGroups have them) has been registered, even if unregistered
    again, the process dies with SIGSEGV after Python has finalised
    (``PyGILState_Ensure`` ← ``bpy_class_free`` ← ``SpaceType::~SpaceType``
    in libc's exit handlers), i.e. after all work and output are done but
    with status -11 instead of the real one.  bpy 5.0.1 exits cleanly.
    4.3–4.5 were not tested and are treated as affected (ending such a
    process with :func:`os._exit` after flushing only skips the teardown)."""
    bpy = sys.modules.get("bpy")
    if bpy is None or getattr(bpy.app, "binary_path", ""):
        return False
    return tuple(bpy.app.version) < (5, 0, 0)


def exit_now_if_bpy_would_crash(code: int) -> None:
    """End a process that is done (a worker, a script's main) with ``code``
    straight away if :func:`bpy_exit_crashes` — stdout/stderr flushed, then
    :func:`os._exit` — so that the bpy 4.2 module's exit-time segfault does
    not replace the real status; otherwise return and let it exit normally."""
    if not bpy_exit_crashes():
        return
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(int(code))


def _props_registered() -> bool:
    bpy = sys.modules.get("bpy")
    return bpy is not None and hasattr(bpy.types.Object, "orient_map")


# ------------------------------------------------------------------ workers
#: What a worker process runs (``python -c`` / ``blender --python-expr``):
#: a constant; the module and import path come in ``ORIENT_WORKER``.
WORKER_CODE = ("import importlib, json, os, sys; w = json.loads(os.environ['ORIENT_WORKER']); "
               "sys.path[:0] = w['path']; sys.path += [p for p in w['extra_path'] if p not in sys.path]; "
               "importlib.import_module(w['module']).worker_main()")


def _worker_command():
    """Argv of a conversion worker (the protocol: :mod:`.worker_pool`):
    the ``bpy`` module's Python, or inside Blender Blender's own binary
    (``-b --factory-startup``)."""
    bpy = sys.modules.get("bpy")
    binary = (getattr(bpy.app, "binary_path", "") or "") if bpy is not None else ""
    if binary and os.path.basename(binary).lower().startswith("blender"):
        return [binary, "-b", "--factory-startup", "--python-exit-code", "1", "--python-expr", WORKER_CODE]
    return [sys.executable, "-c", WORKER_CODE]


def _worker_env():
    """The workers' environment: where to import this module from (the
    repository, or the extension's parent folder inside Blender), the
    parent's import path after it (inside Blender ``--factory-startup``
    leaves out the extension's bundled wheels, scipy), one BLAS thread
    each (the workers are the parallelism)."""
    root = Path(__file__).resolve().parent.parent          # repository / extension root
    if "." in __package__:                                  # "<...>.orient_mocap.orient_addon"
        top, module = str(root.parent), f"{root.name}.orient_addon.convert"
    else:
        top, module = str(root), "orient_addon.convert"
    env = dict(os.environ)
    env["ORIENT_WORKER"] = json.dumps({"module": module, "path": [top],
                                       "extra_path": [p for p in sys.path if p and os.path.isdir(p)]})
    env.setdefault("PYTHONUNBUFFERED", "1")
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(k, "1")
    return env


def worker_main():
    """A worker process: convert the file of each request line on stdin
    (``{"path": ..., "options": {...}}``), one answer line each, until
    stdin closes; then exit (straight away under the bpy 4.2 module)."""
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        path, opts = req["path"], ConvertOptions(**req["options"])
        try:
            r = convert_file(path, opts)
        except Exception as exc:  # noqa: BLE001  (convert_file reports its own; this is e.g. bad options)
            r = FileResult(file=path, error=internal_error(path, exc, opts.debug))
        sys.stdout.write(RESULT_TAG + json.dumps(asdict(r)) + "\n")
        sys.stdout.flush()
    exit_now_if_bpy_would_crash(0)


def run_batch(inputs, opts: ConvertOptions, jobs: int = 1, log=None) -> list:
    """Convert every input; returns the :class:`FileResult` list in input
    order.  ``log(line)`` gets one progress line per finished file.

    ``jobs`` = 1 converts here, one file after the other (except under the
    bpy 4.2 module, where one worker converts: :func:`bpy_exit_crashes`);
    ``jobs`` > 1 runs that many worker processes (:class:`.worker_pool.WorkerPool`),
    each converting one file at a time; a crashed worker fails only its
    file and is replaced."""
    log = log or (lambda s: print(s, flush=True))
    files = expand_inputs(inputs)
    check_unique_stems(files)
    results = [None] * len(files)

    def report(i, r):
        results[i] = r
        done = sum(x is not None for x in results)
        extra = f"{r.frames} frames, {r.seconds:.1f} s" if r.ok else r.error
        log(f"[{done}/{len(files)}] {r.file}: {'ok' if r.ok else 'FAILED'} ({extra})")

    if jobs <= 1 or len(files) == 1:
        import bpy  # noqa: F401  (converting here needs it, and bpy_exit_crashes looks at the loaded one)

        # Converting here under the bpy 4.2 module would register the
        # add-on's properties, and that bpy then segfaults when the process
        # exits: one worker converts instead (and ends with os._exit).
        if not (bpy_exit_crashes() and not _props_registered()):
            for i, f in enumerate(files):
                report(i, convert_file(f, opts))
            return results
        jobs = 1
    pool = WorkerPool(_worker_command(), jobs, env=_worker_env())
    requests = [{"path": os.fspath(f), "options": asdict(opts)} for f in files]
    for i, answer in pool.run(requests):
        if isinstance(answer, WorkerDied):
            answer = FileResult(file=os.fspath(files[i]), error=f"{files[i]}: {answer}", seconds=answer.seconds)
        else:
            answer = FileResult(**answer)
        report(i, answer)
    return results


def summary_table(results) -> str:
    """The end-of-run table: file, frames, duration, tracker, outputs, seconds."""
    rows = [("file", "frames", "duration", "tracker", "outputs", "seconds")]
    for r in results:
        rows.append((os.path.basename(r.file), str(r.frames) if r.ok else "-",
                     f"{r.duration:.1f} s" if r.ok else "-", r.tracker or "-",
                     ", ".join(r.outputs) if r.ok else "FAILED", f"{r.seconds:.2f}"))
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    ok = sum(r.ok for r in results)
    lines.append(f"{ok} of {len(results)} converted" + (f", {len(results) - ok} failed" if ok < len(results) else ""))
    return "\n".join(lines)


# ------------------------------------------------------------ command line
def add_arguments(p):
    """Register the convert options on an argparse parser ``p`` (the same for
    every entry point; importing this module needs no ``bpy``, so
    ``--help`` works without it)."""
    p.add_argument("inputs", nargs="+", metavar="TAKE_OR_GLOB",
                   help="take files (.otake) or mocap files (BVH, ASF/AMC, DeepMimic, MVNX; simulated into "
                        "takes first), paths or globs")
    p.add_argument("-o", "--outdir", required=True, metavar="OUTDIR", help="output folder")
    p.add_argument("--format", default="blend,fbx", help="comma list of blend, fbx, bvh (default blend,fbx)")
    p.add_argument("--tracker", default=None, help="position tracker (default: the core's default tracker)")
    p.add_argument("--tracker-param", action="append", default=[], metavar="NAME=VALUE",
                   help="tracker parameter (repeatable): a number, true/false or a word")
    p.add_argument("--rig", default=None, metavar="PRESET|FILE.blend:Armature",
                   help="retarget onto a rig: a template (mixamo, unreal, rigify) or an armature in a "
                        ".blend file; default Orient's own body armature")
    p.add_argument("--bone-map", default=None,
                   help="bone-map preset for --rig FILE (builtin, mixamo, rigify, unreal, cmu; default auto-detect)")
    p.add_argument("--fps", default="take",
                   help="'take' (one frame per take sample, default) or a rate in Hz to resample to (24, 30, 60)")
    p.add_argument("--preset", default="unity", help="FBX preset: unity, unreal, mixamo, generic (default unity)")
    p.add_argument("--root-motion", default="bone", metavar="bone|object|in-place",
                   help="where the path goes: the pelvis bone (default), the armature object (ground path "
                        "and heading; the pelvis keeps height and sway) or in-place (no horizontal motion; "
                        "the removed path keyed as the custom properties orient_root_x/_y/_heading)")
    p.add_argument("--root-smoothing", default=str(_root_motion.DEFAULT_SMOOTH_S), metavar="SECONDS",
                   help="object / in-place: Gaussian sigma of the root's ground path and heading, seconds "
                        f"from 0 to {_root_motion.MAX_SMOOTH_S:g} (default {_root_motion.DEFAULT_SMOOTH_S:g}; "
                        "0 = the raw pelvis path, larger leaves more hip sway on the pelvis bone)")
    p.add_argument("--foot-lock", action="store_true",
                   help="hold each foot's planted point where the tracker has it in contact (two-bone IK)")
    p.add_argument("--jobs", "-j", type=int, default=1, help="files converted in parallel processes (default 1)")
    p.add_argument("--noise", default="orient3", help="noise preset when simulating mocap inputs (default orient3)")
    p.add_argument("--seed", type=int, default=0, help="simulation seed for mocap inputs (default 0)")
    p.add_argument("--character", default=None, help="DeepMimic character file, for DeepMimic mocap inputs")
    p.add_argument("--debug", action="store_true",
                   help="print the full traceback of an internal error (otherwise one line per failed file)")
    return p


def options_from_args(args) -> ConvertOptions:
    params = trackers.parse_tracker_params(args.tracker_param)
    params = trackers.check_tracker_params(args.tracker or trackers.DEFAULT_TRACKER, params)
    if args.jobs < 1:
        raise OrientInputError("--jobs", None, "a positive number of processes", args.jobs)
    return ConvertOptions(outdir=args.outdir, formats=args.format, tracker=args.tracker, tracker_params=params,
                          rig=args.rig, bone_map=args.bone_map, fps=args.fps, preset=args.preset,
                          root_motion=getattr(args, "root_motion", "bone"),
                          root_smoothing=getattr(args, "root_smoothing", _root_motion.DEFAULT_SMOOTH_S),
                          foot_lock=bool(getattr(args, "foot_lock", False)),
                          noise=args.noise, seed=args.seed, character=args.character,
                          debug=bool(getattr(args, "debug", False)))


def main_args(args, log=None) -> int:
    """Run a parsed command line; prints progress and the summary table;
    returns the exit status (0 all converted, 1 any file failed)."""
    log = log or (lambda s: print(s, flush=True))
    opts = options_from_args(args)
    t0 = time.perf_counter()
    results = run_batch(args.inputs, opts, jobs=args.jobs, log=log)
    dump = os.environ.get("ORIENT_CONVERT_RESULTS")
    if dump:                                   # bench/bench_convert.py: per-file phases of the real command
        with open(dump, "w") as fh:
            json.dump([asdict(r) for r in results], fh)
    log("")
    log(summary_table(results))
    log(f"total {time.perf_counter() - t0:.1f} s")
    failed = [r for r in results if not r.ok]
    for r in failed:
        print(f"orient convert: error: {r.error}", file=sys.stderr, flush=True)
    return 1 if failed else 0


def build_parser(prog="orient convert"):
    import argparse

    class _P(argparse.ArgumentParser):
        def error(self, message):
            self.exit(2, f"{self.prog}: error: {message}\n")

    return add_arguments(_P(prog=prog, description=DESCRIPTION))


DESCRIPTION = ("Convert takes (or mocap files, simulated into takes first) into .blend, .fbx and .bvh files "
               "without opening Blender's UI.  Needs the bpy module.")


def add_parser(subparsers):
    """Register ``convert`` as a subcommand of the ``orient`` command line
    (:mod:`orient`, above the core and this layer)."""
    p = subparsers.add_parser("convert", help="convert takes into .blend/.fbx/.bvh (needs the bpy module)",
                              description=DESCRIPTION)
    add_arguments(p)
    p.set_defaults(func=lambda args: run(args, prog="orient convert"))
    return p


def _bpy_missing(jobs: int):
    """Why ``bpy`` cannot be used here (a sentence), or None.  With
    ``jobs`` > 1 the workers do the work: this process need not pay bpy's
    start-up (~0.5 s) just to wait for them, it only checks bpy is there."""
    try:
        if jobs > 1 and "bpy" not in sys.modules:
            import importlib.util

            if importlib.util.find_spec("bpy") is None:
                raise ImportError("No module named 'bpy'")
        else:
            import bpy  # noqa: F401  (Blender, or Blender as a Python module)
    except ImportError as exc:
        return ("needs Blender's Python module 'bpy' (pip install bpy, Python 3.11), or run "
                f"`blender -b -c orient convert ...` with the Orient extension installed ({exc})")
    return None


def run(args, prog="orient convert") -> int:
    """Run parsed options: user errors print one line and return 2, as
    does a missing ``bpy`` module; else 0 (all converted) or 1."""
    why = _bpy_missing(args.jobs)
    if why:
        print(f"{prog}: error: {why}", file=sys.stderr)
        return 2
    try:
        return main_args(args)
    except OrientInputError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2


def main(argv=None, prog="orient convert") -> int:
    """Parse ``argv`` and :func:`run` (``blender -c orient convert``,
    ``scripts/orient_convert.py``)."""
    return run(build_parser(prog).parse_args(argv), prog)

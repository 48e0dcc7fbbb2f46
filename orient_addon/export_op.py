"""Export from the sidebar: FBX or BVH with the engine presets, of the take
in the scene or of every take in a folder — the code ``orient convert``
runs.

* **This take**: the target armature and its active Action go through
  :func:`orient_addon.export.export_fbx` / :func:`~orient_addon.export.export_bvh`,
  the functions ``orient convert`` writes its files with.
* **Folder of takes**: every ``.otake`` in the folder is converted by one
  ``orient convert`` worker process (:func:`orient_addon.convert._worker_command`:
  Blender's own binary in Blender, the Python with ``bpy`` otherwise), with
  the sidebar's tracker, its parameters, root motion and FBX preset — the
  scene is never touched.

Run from the UI (``invoke``) the operator is modal: a timer polls the
worker, the progress bar and the panel's status line advance per file and
Esc (or the panel's Cancel) stops it, killing the worker — the files
already written stay.  Called from a script (``execute``) it runs to the
end synchronously.
"""

from __future__ import annotations

import glob
import json
import os
import subprocess
import time

import bpy
from bpy.types import Operator

from . import tracker_ui
from .compat import OrientInputError

#: The running export's state for the panel ({"done", "total", "message", "cancel"}); None when idle.
STATUS: dict | None = None


def _settings(context):
    return context.scene.orient


def folder_takes(folder) -> list:
    """The take files of a folder, sorted (one level, ``*.otake``)."""
    return sorted(glob.glob(os.path.join(bpy.path.abspath(folder), "*.otake")))


def convert_options(context, outdir):
    """The :class:`orient_addon.convert.ConvertOptions` of the sidebar's
    settings (what ``orient convert`` gets on its command line)."""
    from . import convert

    s = _settings(context)
    fmt = s.export_format.lower()
    params = tracker_ui.tracker_params(s)
    return convert.ConvertOptions(outdir=outdir, formats=(fmt,), tracker=s.tracker or None, tracker_params=params,
                                  fps="take" if s.frame_rate_mode == "TAKE" else
                                  str(context.scene.render.fps / context.scene.render.fps_base),
                                  preset=s.export_preset.lower(), root_motion=s.root_motion,
                                  root_smoothing=float(s.root_smoothing), foot_lock=bool(s.foot_lock))


def export_current(context, outdir):
    """Write the target armature's active Action; returns the path."""
    from . import export

    s = _settings(context)
    obj = s.target
    if obj is None or obj.type != "ARMATURE" or obj.animation_data is None or obj.animation_data.action is None:
        raise OrientInputError("Export", None, "a target armature with a baked Action (Bake first)",
                               obj.name if obj is not None else "no target")
    os.makedirs(outdir, exist_ok=True)
    stem = bpy.path.clean_name(obj.animation_data.action.name)
    sc = context.scene
    if s.export_format == "FBX":
        path = os.path.join(outdir, stem + ".fbx")
        export.export_fbx(context, obj, path, s.export_preset.lower(), sc.frame_start, sc.frame_end)
    else:
        path = os.path.join(outdir, stem + ".bvh")
        export.export_bvh(context, obj, path, sc.frame_start, sc.frame_end)
    return path


class FolderJob:
    """One ``orient convert`` worker process (:func:`orient_addon.convert.worker_main`)
    converting ``files`` one at a time (the :mod:`orient_addon.worker_pool`
    protocol: a request line each on stdin, a result line each on stdout),
    read without blocking so the modal operator's timer stays quick."""

    def __init__(self, files, opts):
        from . import convert

        from dataclasses import asdict

        self.files = list(files)
        self.results = []
        self.proc = subprocess.Popen(convert._worker_command(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, bufsize=1, env=convert._worker_env())
        options = asdict(opts)
        for f in self.files:      # the worker protocol of orient_addon.worker_pool: one request line each
            self.proc.stdin.write(json.dumps({"path": f, "options": options}) + "\n")
        self.proc.stdin.close()
        os.set_blocking(self.proc.stdout.fileno(), False)
        self._buf = ""

    def poll(self):
        """Read what the worker has written; returns True when it is done."""
        from . import convert

        try:
            chunk = self.proc.stdout.read()
        except (BlockingIOError, TypeError):
            chunk = None
        if chunk:
            self._buf += chunk
            *lines, self._buf = self._buf.split("\n")
            for line in lines:
                if line.startswith(convert.RESULT_TAG):
                    self.results.append(convert.FileResult(**json.loads(line[len(convert.RESULT_TAG):])))
        if len(self.results) >= len(self.files):
            return True
        if self.proc.poll() is not None and not chunk:
            for f in self.files[len(self.results):]:
                self.results.append(convert.FileResult(file=f, error=f"{f}: the converter stopped"))
            return True
        return False

    def cancel(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)

    def close(self):
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.cancel()


class ORIENT_OT_export(Operator):
    bl_idname = "orient.export"
    bl_label = "Export"
    bl_description = ("Export FBX or BVH with the chosen engine preset: the take in the scene, or every take "
                      "in a folder (converted as orient convert does; Esc cancels)")

    _timer = None
    _job = None

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "orient", None) is not None and STATUS is None

    def _outdir(self, context):
        s = _settings(context)
        out = bpy.path.abspath(s.export_dir or "//")
        if not out or out.startswith("//"):
            out = os.path.join(os.path.expanduser("~"), "orient_export")
        return out

    def _folder_files(self, context):
        files = folder_takes(_settings(context).export_folder)
        if not files:
            raise OrientInputError(bpy.path.abspath(_settings(context).export_folder) or "Takes folder", None,
                                   "a folder holding .otake files", "none")
        return files

    def execute(self, context):
        s = _settings(context)
        out = self._outdir(context)
        try:
            if s.export_scope == "CURRENT":
                path = export_current(context, out)
                self.report({"INFO"}, f"Orient: exported {path}")
                return {"FINISHED"}
            from . import convert

            files = self._folder_files(context)
            results = convert.run_batch(files, convert_options(context, out), jobs=1, log=lambda line: None)
        except OrientInputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return self._finish(results)

    def _finish(self, results):
        ok = [r for r in results if r.ok]
        bad = [r for r in results if not r.ok]
        for r in bad:
            self.report({"ERROR"}, r.error)
        self.report({"INFO"} if not bad else {"WARNING"}, f"Orient: exported {len(ok)} of {len(results)} takes")
        return {"FINISHED"} if ok or not results else {"CANCELLED"}

    def invoke(self, context, event):
        global STATUS
        s = _settings(context)
        out = self._outdir(context)
        try:
            if s.export_scope == "CURRENT":
                files = None
            else:
                files = self._folder_files(context)
                opts = convert_options(context, out)
        except OrientInputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        STATUS = {"done": 0, "total": 1 if files is None else len(files), "message": "starting", "cancel": False,
                  "t0": time.monotonic()}
        self._job = None if files is None else FolderJob(files, opts)
        wm = context.window_manager
        wm.progress_begin(0, STATUS["total"])
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        global STATUS
        if event.type == "ESC" or (STATUS is not None and STATUS.get("cancel")):
            return self._stop(context, cancelled=True)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if self._job is None:                   # this take: one export, in this process
            try:
                path = export_current(context, self._outdir(context))
            except OrientInputError as exc:
                self.report({"ERROR"}, str(exc))
                return self._stop(context, cancelled=True)
            STATUS.update(done=1, message=f"exported {os.path.basename(path)}")
            self.report({"INFO"}, f"Orient: exported {path}")
            return self._stop(context)
        done = self._job.poll()
        n = len(self._job.results)
        if n != STATUS["done"]:
            STATUS.update(done=n, message=f"{n}/{STATUS['total']}: {os.path.basename(self._job.results[-1].file)}")
            context.window_manager.progress_update(n)
            _redraw(context)
        if done:
            self._job.close()
            results = self._job.results
            self._stop(context)
            return self._finish(results)
        return {"RUNNING_MODAL"}

    def _stop(self, context, cancelled=False):
        global STATUS
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if cancelled and self._job is not None:
            self._job.cancel()
            n = len(self._job.results)
            self.report({"WARNING"}, f"Orient: export cancelled after {n} of {len(self._job.files)} takes")
        STATUS = None
        _redraw(context)
        return {"CANCELLED"} if cancelled else {"FINISHED"}


class ORIENT_OT_export_cancel(Operator):
    bl_idname = "orient.export_cancel"
    bl_label = "Cancel Export"
    bl_description = "Stop the running export (the files already written stay)"

    @classmethod
    def poll(cls, context):
        return STATUS is not None

    def execute(self, context):
        STATUS["cancel"] = True
        return {"FINISHED"}


def _redraw(context):
    for area in getattr(context.screen, "areas", ()):
        if area.type == "VIEW_3D":
            area.tag_redraw()


CLASSES = (ORIENT_OT_export, ORIENT_OT_export_cancel)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)


def unregister():
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)

"""Operators of the Orient panel.

Every operator has a tooltip (``bl_description``), is undoable where it
changes the .blend (``UNDO``), reports user mistakes with ``self.report``
(:class:`core.errors.OrientInputError` and missing files) and never shows a
traceback for them.  Long operations drive ``window_manager.progress_*`` and
report their result in the status bar.
"""

import os
import time

import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty
from bpy.types import Operator
from bpy_extras.io_utils import ExportHelper, ImportHelper

from . import armature, bonemap, countdown, importer, live, preferences, props, tracker_ui
from .compat import OrientInputError, body as B, takefile

TAKE_GLOB = "*.otake"


def _settings(context):
    return context.scene.orient


def _user_error(op, exc):
    op.report({"ERROR"}, str(exc))
    return {"CANCELLED"}


def _params(settings):
    """The tracker parameters the sidebar sets (curated controls over the
    Advanced fields, :func:`.tracker_ui.tracker_params`)."""
    return tracker_ui.tracker_params(settings)


class _Progress:
    """window_manager.progress_* wrapper (no-op without a window)."""

    def __init__(self, context):
        self.wm = context.window_manager
        self.on = bool(getattr(self.wm, "windows", None))
        if self.on:
            self.wm.progress_begin(0, 100)

    def __call__(self, f):
        if self.on:
            self.wm.progress_update(int(100 * min(max(f, 0.0), 1.0)))

    def end(self):
        if self.on:
            self.wm.progress_end()


def run_import(op, context, filepath, calibrate=None, root_motion=None, root_smoothing=None):
    """Import/Bake ``filepath`` with the scene's settings; ``root_motion`` and
    ``root_smoothing`` override the scene's (the import dialog's own)."""
    s = _settings(context)
    prog = _Progress(context)
    t0 = time.perf_counter()
    try:
        res = importer.import_take(
            context, bpy.path.abspath(filepath), tracker=s.tracker or None, tracker_params=_params(s),
            frame_rate_mode=s.frame_rate_mode, target=s.target, key_contacts=s.key_contacts,
            contact_markers=s.contact_markers, calibrate=calibrate, calib_seconds=s.calib_seconds,
            progress=prog, root_motion=root_motion or s.root_motion, foot_lock=s.foot_lock,
            root_smoothing=s.root_smoothing if root_smoothing is None else root_smoothing,
            smooth=s.offline_smoothing and tracker_ui.has_smoother(s.tracker))
    except OrientInputError as exc:
        return _user_error(op, exc)
    except ValueError as exc:  # e.g. bone map matches no bone of the armature
        return _user_error(op, exc)
    finally:
        prog.end()
    s.target = res.obj
    context.view_layer.objects.active = res.obj
    op.report({"INFO"}, f"Orient: '{res.action.name}' — {res.n_frames} frames "
                        f"({res.frame_start}–{res.frame_end}), tracker {res.tracker}, "
                        f"{time.perf_counter() - t0:.2f} s")
    return {"FINISHED"}


class ORIENT_OT_import_take(Operator, ImportHelper):
    bl_idname = "orient.import_take"
    bl_label = "Import Orient Take"
    bl_description = ("Load an Orient take, run the position tracker and key the armature "
                      "(bone rotations, root motion and contact channels) into a new Action")
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    filename_ext = ".otake"
    filter_glob: StringProperty(default=TAKE_GLOB, options={"HIDDEN"})
    recalibrate: EnumProperty(
        name="Calibration", description="Mounting calibration to apply",
        items=(("STORED", "Stored in take", "Use the calibration recorded with the take"),
               ("T", "T-pose at start", "Recompute from the take's first seconds held in a T-pose"),
               ("N", "N-pose at start", "Recompute from the take's first seconds held in an N-pose")),
        default="STORED")
    root_motion: EnumProperty(name="Root motion", description="Where the performer's path goes",
                              items=props.ROOT_MOTION_ITEMS, default="BONE")
    root_smoothing: FloatProperty(**props.ROOT_SMOOTHING_PROP)

    def invoke(self, context, event):
        self.root_motion = _settings(context).root_motion
        self.root_smoothing = _settings(context).root_smoothing
        return ImportHelper.invoke(self, context, event)

    def draw(self, context):
        s = _settings(context)
        col = self.layout.column()
        col.prop(s, "tracker")
        col.prop(s, "frame_rate_mode")
        col.prop(s, "target")
        col.prop(self, "recalibrate")
        col.prop(self, "root_motion")
        if self.root_motion != "BONE":
            col.prop(self, "root_smoothing")
        col.prop(s, "foot_lock")
        col.prop(s, "key_contacts")
        col.prop(s, "contact_markers")

    def execute(self, context):
        cal = None if self.recalibrate == "STORED" else self.recalibrate
        return run_import(self, context, self.filepath, calibrate=cal, root_motion=self.root_motion,
                          root_smoothing=self.root_smoothing)


class ORIENT_OT_bake(Operator):
    bl_idname = "orient.bake"
    bl_label = "Bake Take"
    bl_description = ("Turn the selected take (or the last recording) into an Action on the target "
                      "armature, one key per frame")
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return bool(getattr(context.scene, "orient", None) and context.scene.orient.take_path)

    def execute(self, context):
        return run_import(self, context, _settings(context).take_path)


class ORIENT_OT_create_armature(Operator):
    bl_idname = "orient.create_armature"
    bl_label = "Create Body Armature"
    bl_description = "Add Orient's 15-bone body armature (root bone = pelvis) and make it the target"
    bl_options = {"REGISTER", "UNDO"}

    height: FloatProperty(name="Height", default=1.75, min=0.5, max=2.5, unit="LENGTH",
                          description="Performer's standing height (default: the add-on's preferences)",
                          options={"SKIP_SAVE"})

    def execute(self, context):
        prefs = preferences.get(context)
        if prefs is not None and not self.properties.is_property_set("height"):
            self.height = prefs.body_height    # (a redo with another height keeps that height)
        if context.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        obj = armature.create_body_armature(context, B.BodyModel.builtin(self.height))
        props.set_map(obj.orient_map, bonemap.PRESETS["BUILTIN"])
        _settings(context).target = obj
        self.report({"INFO"}, f"Orient: created armature '{obj.name}'")
        return {"FINISHED"}


class ORIENT_OT_bonemap_apply_preset(Operator):
    bl_idname = "orient.bonemap_detect"
    bl_label = "Detect Bone Map"
    bl_description = "Fill the target armature's bone map by matching its bone names against the presets"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        t = getattr(context.scene, "orient", None) and context.scene.orient.target
        return bool(t) and t.type == "ARMATURE"

    def execute(self, context):
        obj = _settings(context).target
        pid, m, score = bonemap.detect([b.name for b in obj.data.bones])
        props.set_map(obj.orient_map, m)
        if score == 0:
            self.report({"WARNING"}, "Orient: no bone name matched a preset; fill the map by hand")
        else:
            self.report({"INFO"}, f"Orient: {pid.title()} naming, {score} of 15 segments mapped")
        return {"FINISHED"}


class ORIENT_OT_bonemap_save(Operator, ExportHelper):
    bl_idname = "orient.bonemap_save"
    bl_label = "Save Bone Map"
    bl_description = "Save the target armature's bone map to a file, to reuse it or share it with other rigs"

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        t = getattr(context.scene, "orient", None) and context.scene.orient.target
        return bool(t) and t.type == "ARMATURE"

    def execute(self, context):
        obj = _settings(context).target
        m = props.get_map(obj.orient_map)
        try:
            bonemap.save_file(self.filepath, m, obj.name)
        except OSError as exc:
            self.report({"ERROR"}, f"{self.filepath}: cannot write ({exc.strerror or exc})")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Orient: bone map ({len(m)} segments) saved to {self.filepath}")
        return {"FINISHED"}


class ORIENT_OT_bonemap_load(Operator, ImportHelper):
    bl_idname = "orient.bonemap_load"
    bl_label = "Load Bone Map"
    bl_description = "Fill the target armature's bone map from a saved file (bones it lacks are reported)"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return ORIENT_OT_bonemap_save.poll(context)

    def execute(self, context):
        obj = _settings(context).target
        try:
            m = bonemap.load_file(self.filepath)
        except OrientInputError as exc:
            return _user_error(self, exc)
        names = {b.name for b in obj.data.bones}
        missing = sorted(b for b in m.values() if b not in names)
        props.set_map(obj.orient_map, {s: b for s, b in m.items() if b in names})
        if missing:
            self.report({"WARNING"}, f"Orient: {obj.name} has no bone {', '.join(missing)} (left unmapped)")
        else:
            self.report({"INFO"}, f"Orient: bone map loaded, {len(m)} segments")
        return {"FINISHED"}


class ORIENT_OT_refresh_ports(Operator):
    bl_idname = "orient.refresh_ports"
    bl_label = "Refresh Ports"
    bl_description = "List the serial ports of this computer (the base station appears as one)"

    def execute(self, context):
        try:
            from serial.tools import list_ports
        except ImportError:
            self.report({"ERROR"}, "pyserial is missing from this build of the extension")
            return {"CANCELLED"}
        s = _settings(context)
        ports = sorted(list_ports.comports(), key=lambda p: p.device)
        coll = context.window_manager.orient_ports
        coll.clear()
        for p in ports:
            it = coll.add()
            it.name = p.device
            it.description = p.description or p.device
        if ports and not s.port:
            s.port = ports[0].device
        self.report({"INFO"}, f"Orient: {len(ports)} serial port(s)")
        return {"FINISHED"}


def _start_session(op, context, source, body, rate, calibration=None):
    s = _settings(context)
    obj = s.target
    if obj is None:
        op.report({"ERROR"}, "Pick or create a target armature first")
        return None
    try:
        solver = importer.live_solver(obj, body)
        sess = live.LiveSession(source, body, rate, solver,
                                tracker=(s.tracker or None) if s.live_root_motion else None,
                                tracker_params=_params(s), calibration=calibration)
    except (OrientInputError, ValueError) as exc:
        _user_error(op, exc)
        return None
    live.set_current(sess)
    sess.start(timers=True)
    return sess


def _connect(op, context, open_source, cannot_open, connected):
    """The body shared by Connect and Start Simulated Network: open the
    source (``open_source() -> (source, body, rate)``), start the live
    session on it, report.  A user mistake (OrientInputError) or an OS
    error opening it (``cannot_open(exc) -> message``) is a one-line report;
    the source is closed again if the session cannot start."""
    try:
        src, body, rate = open_source()
    except OrientInputError as exc:
        return _user_error(op, exc)
    except OSError as exc:
        op.report({"ERROR"}, cannot_open(exc))
        return {"CANCELLED"}
    rate = getattr(src, "rate", rate)  # a network source knows the rate the base station confirmed
    if _start_session(op, context, src, body, rate) is None:
        src.close()
        return {"CANCELLED"}
    op.report({"INFO"}, connected(src))
    return {"FINISHED"}


class ORIENT_OT_connect(Operator):
    bl_idname = "orient.connect"
    bl_label = "Connect"
    bl_description = "Open the base station's serial port and preview the performer live on the target armature"

    def execute(self, context):
        s = _settings(context)
        prefs = preferences.get(context)
        if not s.port and prefs is not None and prefs.port:
            s.port = prefs.port
        if not s.port:
            self.report({"ERROR"}, "Choose the base station's serial port (Refresh lists them)")
            return {"CANCELLED"}

        def open_source():
            src = live.open_serial_source(s.port)
            body = armature.body_of(s.target) if s.target is not None else None
            return src, body or B.BodyModel.builtin(), src.rate

        return _connect(self, context, open_source, lambda exc: f"{s.port}: cannot open ({exc.strerror or exc})",
                        lambda src: f"Orient: connected to {s.port}")


class ORIENT_OT_simulate(Operator):
    bl_idname = "orient.simulate"
    bl_label = "Start Simulated Network"
    bl_description = ("Serve a take through the simulated base station on a pseudo-terminal and "
                      "preview it live, exactly as with hardware")

    def execute(self, context):
        s = _settings(context)
        path = bpy.path.abspath(s.sim_take_path or s.take_path)
        if not path:
            self.report({"ERROR"}, "Choose a take to serve")
            return {"CANCELLED"}

        def open_source():
            src, take = live.open_simulated_source(path)
            return src, take.body, take.rate

        return _connect(self, context, open_source, lambda exc: f"cannot start the simulated network: {exc}",
                        lambda src: f"Orient: serving {os.path.basename(path)} on {getattr(src, 'port', 'a pty')}")


class ORIENT_OT_preview_take(Operator):
    bl_idname = "orient.preview_take"
    bl_label = "Preview"
    bl_description = ("Play the take on the target armature in real time, looping, without keying "
                      "(Disconnect stops it; Bake keys it)")

    @classmethod
    def poll(cls, context):
        s = getattr(context.scene, "orient", None)
        return bool(s and s.take_path) and live.current() is None

    def execute(self, context):
        s = _settings(context)
        path = bpy.path.abspath(s.take_path)
        try:
            take = takefile.read_take(path)
        except OrientInputError as exc:
            return _user_error(self, exc)
        except OSError as exc:
            self.report({"ERROR"}, f"{path}: cannot read ({exc.strerror or exc})")
            return {"CANCELLED"}
        src = live.TakeReplaySource(take, realtime=True, loop=True)
        sess = _start_session(self, context, src, take.body, take.rate, calibration=take.calibration)
        if sess is None:
            return {"CANCELLED"}
        self.report({"INFO"}, f"Orient: previewing {os.path.basename(path)}")
        return {"FINISHED"}


class ORIENT_OT_disconnect(Operator):
    bl_idname = "orient.disconnect"
    bl_label = "Disconnect"
    bl_description = "Stop the live preview (and any recording) and close the port"

    @classmethod
    def poll(cls, context):
        return live.current() is not None

    def execute(self, context):
        sess = live.current()
        path = sess.record_path if sess.writer is not None else None
        live.set_current(None)
        exited = sess.stop()
        if path and sess.record_error:
            self.report({"ERROR"}, f"Orient: {path}: {sess.record_error} (the frames before it are kept)")
        if not exited:
            self.report({"WARNING"}, "Orient: disconnected; the port closes when its last read returns")
        else:
            self.report({"INFO"}, "Orient: disconnected" + (f", take saved to {path}" if path else ""))
        return {"FINISHED"}


class ORIENT_OT_record(Operator):
    bl_idname = "orient.record"
    bl_label = "Record"
    bl_description = "Record the live stream to a take file, written to disk as frames arrive"

    @classmethod
    def poll(cls, context):
        s = live.current()
        return s is not None and s.writer is None

    def execute(self, context):
        st = _settings(context)
        folder = preferences.record_folder(st)
        try:
            os.makedirs(folder, exist_ok=True)
            name = time.strftime("take_%Y%m%d_%H%M%S.otake")
            path = os.path.join(folder, name)
            live.current().start_recording(path)
        except OSError as exc:
            self.report({"ERROR"}, f"{folder}: cannot write ({exc.strerror or exc})")
            return {"CANCELLED"}
        st.take_path = path
        if not live.current().calibration.get("method"):
            self.report({"WARNING"}, f"Orient: recording to {path} uncalibrated (identity mounts; "
                                     "calibrate first, or recalibrate on import)")
        else:
            self.report({"INFO"}, f"Orient: recording to {path}")
        return {"FINISHED"}


class ORIENT_OT_stop_record(Operator):
    bl_idname = "orient.stop_record"
    bl_label = "Stop"
    bl_description = "Stop recording and close the take file (Bake turns it into an Action)"

    @classmethod
    def poll(cls, context):
        s = live.current()
        return s is not None and s.writer is not None

    def execute(self, context):
        sess = live.current()
        path = sess.stop_recording()
        if sess.record_error:
            self.report({"ERROR"}, f"Orient: {path}: {sess.record_error} (the frames before it are kept)")
        else:
            self.report({"INFO"}, f"Orient: take saved to {path}")
        return {"FINISHED"}


class ORIENT_OT_calibrate(Operator):
    bl_idname = "orient.calibrate"
    bl_label = "Calibrate"
    bl_description = ("Capture the performer holding the chosen pose still and compute each sensor's "
                      "mounting offset; it is stored with takes recorded afterwards")

    @classmethod
    def poll(cls, context):
        return live.current() is not None

    def execute(self, context):
        s = _settings(context)
        sess = live.current()
        pose, seconds = s.calib_pose, s.calib_seconds

        def begin():
            if live.current() is sess:       # still the same session when the countdown ends
                sess.start_calibration(pose, seconds)

        if s.calib_countdown > 0:
            countdown.start(s.calib_countdown, begin)
            self.report({"INFO"}, f"Orient: calibrating in {s.calib_countdown} s: then hold the {pose}-pose still "
                                  f"for {seconds:g} s")
        else:
            begin()
            self.report({"INFO"}, f"Orient: hold the {pose}-pose still for {seconds:g} s")
        return {"FINISHED"}


class ORIENT_OT_reset_tracker_params(Operator):
    bl_idname = "orient.reset_tracker_params"
    bl_label = "Reset Parameters"
    bl_description = "Restore the chosen tracker's default parameters (the Advanced fields)"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        tracker_ui.reset(_settings(context))
        return {"FINISHED"}


CLASSES = (ORIENT_OT_import_take, ORIENT_OT_bake, ORIENT_OT_create_armature, ORIENT_OT_bonemap_apply_preset,
           ORIENT_OT_bonemap_save, ORIENT_OT_bonemap_load,
           ORIENT_OT_refresh_ports, ORIENT_OT_connect, ORIENT_OT_simulate, ORIENT_OT_preview_take,
           ORIENT_OT_disconnect,
           ORIENT_OT_record, ORIENT_OT_stop_record, ORIENT_OT_calibrate, ORIENT_OT_reset_tracker_params)


def menu_import(self, context):
    self.layout.operator(ORIENT_OT_import_take.bl_idname, text="Orient Take (.otake)")


@bpy.app.handlers.persistent
def _stop_live_on_load(*_args):
    """A new .blend is being loaded: the target armature is going away, so
    stop the live session (closing the port and any recording)."""
    sess = live.current()
    if sess is not None:
        live.set_current(None)
        sess.stop()


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.TOPBAR_MT_file_import.append(menu_import)
    bpy.app.handlers.load_pre.append(_stop_live_on_load)


def unregister():
    if _stop_live_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_stop_live_on_load)
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    sess = live.current()
    if sess is not None:
        live.set_current(None)
        sess.stop()
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)

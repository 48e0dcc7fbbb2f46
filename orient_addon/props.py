"""PropertyGroups: the panel's settings, attached by PointerProperty.

* ``Scene.orient`` (:class:`OrientSceneSettings`): source, take file,
  tracker and its parameters, calibration, recording and import options,
  and the target armature.
* ``Object.orient_map`` (:class:`OrientBoneMap`): an armature's bone map
  (one row per body segment), kept with the armature so it travels with the
  .blend.
"""


import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)
from bpy.types import PropertyGroup

from . import bonemap, tracker_ui
from .compat import body as B, root_motion as RM, trackers

TRACKER_LABELS = {
    "body": ("Whole body", "Every unit's accelerometer through the body's kinematic chain into the contact filter"),
    "contact": ("Contact", "Anchors on the point most likely in ground contact, any body part"),
    "ctkf": ("CTKF", "Young 2010 Sec. 4.4: complementary Kalman filter fusing the anchor velocity with acceleration"),
    "ict": ("ICT (truth velocity)", "Young 2010 Sec. 4.3: integration corrected with truth velocity (simulations only)"),
    "lp": ("Lowest point", "Young 2010 Sec. 4.2: the lowest point of the body is the stationary anchor"),
    "int": ("Integration", "Young 2010 Sec. 4.1: double integration of the pelvis acceleration (drifts)"),
}


def tracker_names():
    names = list(trackers.TRACKERS)
    default = default_tracker()
    names.sort(key=lambda n: (n != default, n))
    return names


def default_tracker():
    return trackers.DEFAULT_TRACKER


def tracker_label(name):
    """(menu label, tooltip) of a tracker; the label of
    :data:`core.trackers.DEFAULT_TRACKER` says "(default)"."""
    label, tip = TRACKER_LABELS.get(name, (name, f"Tracker '{name}'"))
    return (f"{label} (default)" if name == default_tracker() else label), tip


def _tracker_items(self, context):
    """Enum items of the tracker choice (computed once: draw stays cheap)."""
    cached = getattr(_tracker_items, "cache", None)
    if cached:
        return cached
    items = []
    for i, n in enumerate(tracker_names()):
        label, tip = tracker_label(n)
        items.append((n, label, tip, i))
    _tracker_items.cache = items  # Blender needs the strings kept alive
    return items


def _on_tracker(self, context):
    """A new tracker: nothing to fill (every tracker's parameters have their
    own group with defaults, :mod:`.tracker_ui`); smoothing is contact-only."""
    if not tracker_ui.has_smoother(self.tracker):
        self.offline_smoothing = False


class OrientPort(PropertyGroup):
    """A serial port found by the last scan (``name`` = device path)."""

    description: StringProperty(name="Description")


class OrientBoneMapItem(PropertyGroup):
    segment: StringProperty(name="Segment", description="Orient body segment (= WIMU id)")
    bone: StringProperty(name="Bone", description="Armature bone that follows this segment (empty: not keyed)")


def _preset_update(self, context):
    obj = self.id_data
    names = [b.name for b in obj.data.bones] if getattr(obj, "type", "") == "ARMATURE" else []
    if self.preset == "AUTO":
        _, m, _ = bonemap.detect(names)
    else:
        m = bonemap.resolve(bonemap.PRESETS[self.preset], names)
    set_map(self, m)


def set_map(group, mapping):
    group.items.clear()
    for seg in B.SEGMENTS:
        it = group.items.add()
        it.segment = seg
        it.bone = mapping.get(seg, "")


def get_map(group) -> dict:
    return {it.segment: it.bone for it in group.items if it.bone}


class OrientBoneMap(PropertyGroup):
    preset: EnumProperty(
        name="Preset", description="Fill the bone map from a naming convention",
        items=(("AUTO", "Auto-detect", "Pick the preset matching the most bone names"),) + bonemap.PRESET_ITEMS,
        default="AUTO", update=_preset_update)
    items: CollectionProperty(type=OrientBoneMapItem)
    active: IntProperty(name="Active row")


ROOT_MOTION_ITEMS = (
    ("BONE", "Pelvis bone", "The pelvis bone carries the whole path (the armature object stays put)"),
    ("OBJECT", "Armature object", "The armature object carries the ground path and heading; the pelvis bone "
                                  "keeps its height and sway (game-engine root motion)"),
    ("IN_PLACE", "In place", "No horizontal motion; the removed path is keyed as the custom properties "
                             "orient_root_x, orient_root_y and orient_root_heading for engines"),
)
#: The *Root smoothing* field (Bake's settings and ``orient.import_take``):
#: the Gaussian sigma of the ground path and heading
#: (:func:`core.root_motion.split_root_motion`), for OBJECT and IN_PLACE.
ROOT_SMOOTHING_PROP = dict(
    name="Root smoothing", default=RM.DEFAULT_SMOOTH_S, min=0.0, max=RM.MAX_SMOOTH_S, soft_max=2.0, step=5, precision=2,
    unit="TIME_ABSOLUTE",
    description=("Armature object / In place: how smooth the root's path and heading are (Gaussian sigma, "
                 "seconds). 0: the root follows every step and the pelvis bone keeps no sway; larger: a "
                 "steadier root and more of the hip sway left on the pelvis bone"))


def _armature_poll(self, obj):
    return obj.type == "ARMATURE"


class OrientSceneSettings(PropertyGroup):
    source: EnumProperty(
        name="Source", description="Where motion comes from",
        items=(("LIVE", "Live", "The WIMU base station on a serial port"),
               ("TAKE", "Take", "A recorded take file"),
               ("SIM", "Simulated", "A take served over a pseudo-terminal by the simulated network")),
        default="TAKE")
    port: StringProperty(name="Port", description="Serial device of the base station (e.g. /dev/ttyACM0, COM3)")
    take_path: StringProperty(name="Take", description="Orient take file (.otake)", subtype="FILE_PATH")
    sim_take_path: StringProperty(name="Take to serve", description="Take the simulated base station replays",
                                  subtype="FILE_PATH")
    record_dir: StringProperty(name="Record to", description="Folder for live takes (written as they arrive)",
                               subtype="DIR_PATH", default="//takes/")
    target: PointerProperty(name="Armature", type=bpy.types.Object, poll=_armature_poll,
                            description="Armature that receives the motion")
    tracker: EnumProperty(name="Tracker", description="Position tracker for the pelvis path",
                          items=_tracker_items, update=_on_tracker)
    params: PointerProperty(type=tracker_ui.OrientTrackerParams, name="Tracker parameters",
                            description="Every tracker's parameters (the Advanced sub-panel)")
    offline_smoothing: BoolProperty(
        name="Offline smoothing", default=False,
        description=("Bake only: smooth the path with the whole take, past and future samples (the contact "
                     "tracker's RTS smoother); the live preview cannot"))
    floor_levels: EnumProperty(
        name="Floor levels", description="Which floors the performer's contacts may stand on",
        items=(("ONE", "One floor", "Only the floor the performer starts on"),
               ("SEVERAL", "Several levels", "Stairs and platforms: a new level is learned where a contact "
                                             "stays still away from every known level")),
        default="SEVERAL")
    contact_sensitivity: FloatProperty(
        name="Contact sensitivity", default=0.5, min=0.0, max=1.0, subtype="FACTOR",
        description=("How readily a body point counts as planted on the floor (0.5: the tracker's defaults; "
                     "higher: locks at a lower contact probability and releases later)"))
    foot_lock: BoolProperty(
        name="Foot locking", default=False,
        description=("Bake: hold each foot's planted point where the tracker has the foot in contact "
                     "(two-bone IK on thigh and shank; the foot keeps its rotation)"))
    root_motion: EnumProperty(
        name="Root motion", description="Where the performer's path goes in the baked Action",
        items=ROOT_MOTION_ITEMS, default="BONE")
    root_smoothing: FloatProperty(**ROOT_SMOOTHING_PROP)
    frame_rate_mode: EnumProperty(
        name="Frame rate", description="How take samples map to scene frames",
        items=(("KEEP", "Keep scene rate", "Resample the take at the scene's frame rate"),
               ("TAKE", "Use take rate", "Set the scene frame rate to the take's rate (one frame per sample)")),
        default="KEEP")
    key_contacts: BoolProperty(name="Contact channels", default=True,
                               description="Key per-point contact probabilities as custom properties")
    contact_markers: BoolProperty(name="Contact markers", default=False,
                                  description="Add a timeline marker wherever the anchor point changes")
    calib_pose: EnumProperty(name="Pose", description="Pose held still during calibration",
                             items=(("T", "T-pose", "Arms straight out to the sides"),
                                    ("N", "N-pose", "Arms hanging at the sides")), default="T")
    calib_seconds: FloatProperty(name="Duration", default=1.0, min=0.25, max=5.0, unit="TIME_ABSOLUTE",
                                 description="Seconds held still")
    calib_countdown: IntProperty(name="Countdown", default=3, min=0, max=60,
                                 description="Seconds between pressing Calibrate and the start of the pose "
                                             "window, to get into place (0: at once)")
    live_root_motion: BoolProperty(name="Root motion", default=True,
                                   description="Run the tracker live and move the pelvis")
    # export (orient_addon.export_op)
    export_scope: EnumProperty(
        name="Export", description="What to export",
        items=(("CURRENT", "This take", "The target armature's baked Action"),
               ("FOLDER", "Folder of takes", "Every .otake in a folder, converted as orient convert does")),
        default="CURRENT")
    export_format: EnumProperty(name="Format", items=(("FBX", "FBX", "Game engines, DCC tools"),
                                                      ("BVH", "BVH", "Motion-capture tools")), default="FBX")
    export_preset: EnumProperty(
        name="Preset", description="FBX settings for the engine that imports the file (docs/export-presets.md)",
        items=(("UNITY", "Unity", "Y up, metres"), ("UNREAL", "Unreal", "Z up, centimetres, root node 'root'"),
               ("MIXAMO", "Mixamo", "Y up, centimetres, root node 'Armature'"),
               ("GENERIC", "Generic", "Blender's own FBX defaults")), default="UNITY")
    export_dir: StringProperty(name="To", description="Folder the exported files go to", subtype="DIR_PATH",
                               default="//export/")
    export_folder: StringProperty(name="Takes", description="Folder of .otake files to export",
                                  subtype="DIR_PATH", default="//takes/")
    # status (written by the live session on the main thread)
    status: StringProperty(name="Status", default="")


CLASSES = (OrientPort, OrientBoneMapItem, OrientBoneMap, OrientSceneSettings)


def register():
    """Register the PropertyGroups; idempotent, because the batch converter
    (:func:`orient_addon.convert._ensure_props`) registers them in a plain
    ``bpy`` process and the whole add-on may be registered after it."""
    tracker_ui.register()
    for c in CLASSES:
        if not getattr(c, "is_registered", False):
            bpy.utils.register_class(c)
    bpy.types.Scene.orient = PointerProperty(type=OrientSceneSettings)
    bpy.types.Object.orient_map = PointerProperty(type=OrientBoneMap)
    bpy.types.WindowManager.orient_ports = CollectionProperty(type=OrientPort)


def unregister():
    del bpy.types.WindowManager.orient_ports
    del bpy.types.Object.orient_map
    del bpy.types.Scene.orient
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
    tracker_ui.unregister()

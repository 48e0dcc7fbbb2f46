"""View3D › Sidebar › Orient.

``draw`` only reads properties and a status dict the live session keeps up
to date; nothing in ``draw``/``poll`` scans ports, reads files or imports
heavy modules (a heavy N-panel slows the whole viewport).
"""

from __future__ import annotations

import bpy
from bpy.types import Panel, UIList

from . import contacts_overlay, countdown, export_op, live, tracker_ui


class ORIENT_UL_bonemap(UIList):
    """One row per body segment: segment → bone (searchable)."""

    bl_idname = "ORIENT_UL_bonemap"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        obj = data.id_data
        row = layout.row(align=True)
        row.label(text=item.segment)
        if obj is not None and obj.type == "ARMATURE":
            row.prop_search(item, "bone", obj.data, "bones", text="")
        else:
            row.prop(item, "bone", text="")


class _OrientPanel:
    """Common to the Orient panels: the sidebar tab and the poll."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Orient"

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "orient", None) is not None


def prop_row(layout, data, prop, operator=None, icon="NONE", text="", **kw):
    """One aligned row: ``data.prop`` (label ``text``; None keeps the
    property's own name) and, after it, ``operator`` as an icon-only button.
    ``kw`` goes to ``prop`` (e.g. ``expand=True``).  Returns the row."""
    row = layout.row(align=True)
    if text is not None:
        kw["text"] = text
    row.prop(data, prop, **kw)
    if operator:
        row.operator(operator, text="", icon=icon)
    return row


class ORIENT_PT_main(_OrientPanel, Panel):
    bl_idname = "ORIENT_PT_main"
    bl_label = "Orient Motion Capture"

    def draw(self, context):
        s, layout = context.scene.orient, self.layout
        layout.prop(s, "source", expand=True)
        box = layout.box()
        sess = live.current()
        if s.source == "LIVE":
            row = box.row(align=True)
            row.prop_search(s, "port", context.window_manager, "orient_ports", text="Port")
            row.operator("orient.refresh_ports", text="", icon="FILE_REFRESH")
        elif s.source == "TAKE":
            box.prop(s, "take_path")
        else:
            box.prop(s, "sim_take_path")
        row = box.row(align=True)
        if sess is None:
            if s.source == "LIVE":
                row.operator("orient.connect", icon="LINKED")
            elif s.source == "SIM":
                row.operator("orient.simulate", icon="PLAY")
            else:
                row.operator("orient.import_take", text="Import…", icon="IMPORT")
                row.operator("orient.preview_take", icon="PLAY")
        else:
            row.operator("orient.disconnect", icon="UNLINKED")
            draw_status(box, sess)


def draw_status(layout, sess):
    st = sess.status
    col = layout.column(align=True)
    state = st.get("state", "")
    if state == "error":
        col.label(text=f"Error: {st.get('message', '')}", icon="ERROR")
    elif state == "stopping":
        col.label(text=st.get("message", "stopping"), icon="INFO")
    n_live = st.get("live")
    if n_live is not None:
        col.label(text=f"{n_live}/15 devices live, {st.get('frames', 0)} frames", icon="OUTLINER_DATA_LIGHTPROBE")
    rates = st.get("rate_hz")
    loss = st.get("loss")
    batt = st.get("battery_mv") or {}
    if rates:
        grid = col.grid_flow(columns=3, even_columns=True, align=True)
        for d, (r, lo) in enumerate(zip(rates, loss)):
            b = batt.get(d) if isinstance(batt, dict) else None
            extra = f" {b / 1000:.2f} V" if b is not None else ""
            grid.label(text=f"{d}: {r:.0f} Hz {100 * lo:.0f}%{extra}")
    names = contacts_overlay.in_contact_names(sess)
    if sess.contacts is not None:
        col.label(text="Contact: " + (", ".join(names) if names else "none (airborne)"), icon="SNAP_FACE")
    res = sess.calib_result
    if res is not None:
        if isinstance(res, Exception):
            col.label(text=str(res), icon="ERROR")
        else:
            col.label(text=f"Calibrated ({res.get('method', '')})", icon="CHECKMARK")
    if sess.writer is not None:
        col.label(text=f"Recording {sess.record_path}", icon="REC")
    elif getattr(sess, "record_error", None):
        col.label(text=sess.record_error, icon="ERROR")


class ORIENT_PT_target(_OrientPanel, Panel):
    bl_idname = "ORIENT_PT_target"
    bl_label = "Target"
    bl_parent_id = "ORIENT_PT_main"

    def draw(self, context):
        s, layout = context.scene.orient, self.layout
        prop_row(layout, s, "target", "orient.create_armature", icon="ADD")
        obj = s.target
        if obj is None or obj.type != "ARMATURE":
            return
        m = obj.orient_map
        prop_row(layout, m, "preset", "orient.bonemap_detect", icon="VIEWZOOM", text="Bones")
        layout.template_list("ORIENT_UL_bonemap", "", m, "items", m, "active", rows=5)
        row = layout.row(align=True)
        row.operator("orient.bonemap_load", text="Load…", icon="FILEBROWSER")
        row.operator("orient.bonemap_save", text="Save…", icon="FILE_TICK")


class ORIENT_PT_calibration(_OrientPanel, Panel):
    bl_idname = "ORIENT_PT_calibration"
    bl_label = "Calibration"
    bl_parent_id = "ORIENT_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s, layout = context.scene.orient, self.layout
        prop_row(layout, s, "calib_pose", text=None, expand=True)
        row = layout.row(align=True)
        row.prop(s, "calib_seconds")
        row.prop(s, "calib_countdown")
        cd = countdown.CURRENT
        if cd is not None:
            layout.label(text=cd.text(), icon="TIME")
        else:
            layout.operator("orient.calibrate", icon="ARMATURE_DATA")


class ORIENT_PT_tracker(_OrientPanel, Panel):
    bl_idname = "ORIENT_PT_tracker"
    bl_label = "Tracker"
    bl_parent_id = "ORIENT_PT_main"

    def draw(self, context):
        s, layout = context.scene.orient, self.layout
        prop_row(layout, s, "tracker", "orient.reset_tracker_params", icon="LOOP_BACK")
        col = layout.column()
        if tracker_ui.has_smoother(s.tracker):
            col.prop(s, "offline_smoothing")
        if s.tracker in tracker_ui.CURATED:
            col.prop(s, "floor_levels", text="Floors")
            col.prop(s, "contact_sensitivity", slider=True)
        col.prop(s, "live_root_motion")


class ORIENT_PT_tracker_advanced(_OrientPanel, Panel):
    """Every other parameter of the chosen tracker, typed, with units and
    ranges (generated from its declaration, :mod:`.tracker_ui`)."""

    bl_idname = "ORIENT_PT_tracker_advanced"
    bl_label = "Advanced"
    bl_parent_id = "ORIENT_PT_tracker"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s, layout = context.scene.orient, self.layout
        group = getattr(s.params, s.tracker, None)
        specs = tracker_ui.specs(s.tracker)
        if group is None or not specs:
            layout.label(text="No parameters")
            return
        col = layout.column(align=True)
        col.use_property_split = True
        shown = None
        for p in specs:
            if p.group and p.group != shown and shown is not None:
                col.separator()
                col.label(text=p.group.capitalize())
            shown = p.group
            col.prop(group, p.name)


class ORIENT_PT_record(_OrientPanel, Panel):
    bl_idname = "ORIENT_PT_record"
    bl_label = "Record & Bake"
    bl_parent_id = "ORIENT_PT_main"

    def draw(self, context):
        s, layout = context.scene.orient, self.layout
        layout.prop(s, "record_dir")
        row = layout.row(align=True)
        row.operator("orient.record", icon="REC")
        row.operator("orient.stop_record", icon="SNAP_FACE")
        col = layout.column(align=True)
        col.prop(s, "frame_rate_mode", text="")
        col.prop(s, "root_motion", text="Root")
        if s.root_motion != "BONE":
            col.prop(s, "root_smoothing")
        col.prop(s, "foot_lock")
        row = col.row(align=True)
        row.prop(s, "key_contacts")
        row.prop(s, "contact_markers")
        layout.operator("orient.bake", icon="ACTION")
        ad = s.target.animation_data if s.target is not None else None
        unmeasured = ad.action.get("orient_unmeasured") if ad is not None and ad.action is not None else None
        if unmeasured:
            layout.label(text=f"Not measured (rest pose): {unmeasured}", icon="INFO")


class ORIENT_PT_export(_OrientPanel, Panel):
    bl_idname = "ORIENT_PT_export"
    bl_label = "Export"
    bl_parent_id = "ORIENT_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s, layout = context.scene.orient, self.layout
        layout.prop(s, "export_scope", expand=True)
        if s.export_scope == "FOLDER":
            layout.prop(s, "export_folder")
        layout.prop(s, "export_dir")
        row = layout.row(align=True)
        row.prop(s, "export_format", expand=True)
        if s.export_format == "FBX":
            layout.prop(s, "export_preset")
        st = export_op.STATUS
        if st is None:
            layout.operator("orient.export", icon="EXPORT")
        else:
            row = layout.row(align=True)
            row.label(text=f"{st['done']}/{st['total']} {st.get('message', '')}", icon="TIME")
            row.operator("orient.export_cancel", text="", icon="CANCEL")


CLASSES = (ORIENT_UL_bonemap, ORIENT_PT_main, ORIENT_PT_target, ORIENT_PT_calibration, ORIENT_PT_tracker,
           ORIENT_PT_tracker_advanced, ORIENT_PT_record, ORIENT_PT_export)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)


def unregister():
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)

"""Orient Motion Capture — Blender extension root.

The repository root is the extension root: Blender imports this package as
``bl_ext.<repository>.orient_mocap`` and calls :func:`register`.  The UI and
keying live in :mod:`.orient_addon`; the bpy-free core is the sibling
package :mod:`.core` (all its imports are relative).
"""


def register():
    from . import orient_addon

    orient_addon.register()


def unregister():
    from . import orient_addon

    orient_addon.unregister()

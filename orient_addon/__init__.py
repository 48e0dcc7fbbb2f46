"""Orient Blender add-on (the thin bpy layer over the bpy-free core).

Modules: :mod:`.props` (settings), :mod:`.ops` (operators), :mod:`.panel`
(View3D › Sidebar › Orient), :mod:`.keying` (take → Action, bulk keys),
:mod:`.armature` (the body-model armature), :mod:`.bonemap` (presets,
auto-detect), :mod:`.importer` (take → tracker → Action), :mod:`.live`
(reader thread → queue → timer), :mod:`.compat` (reaching ``core`` both
inside the extension and from the repository).
"""

_MODULES = ("props", "ops", "panel")


def _mods():
    import importlib

    return [importlib.import_module(f"{__name__}.{m}") for m in _MODULES]


def register():
    for m in _mods():
        m.register()


def unregister():
    for m in reversed(_mods()):
        m.unregister()

"""Reach the bpy-free core from the Blender layer, in both layouts.

* Installed as an extension the package is ``bl_ext.<repo>.orient_mocap``
  and the core is its sibling sub-package ``…orient_mocap.core``
  (``from .. import core``).
* Run from the repository (tests, benchmarks) ``orient_addon`` is top level
  and the core is the top-level package ``core``.

Use :func:`core_module` (``core_module("takefile")``) rather than importing
``core`` directly, so that both layouts work.
"""

from __future__ import annotations

import importlib

# "orient_addon" (repo) or "bl_ext.user_default.orient_mocap.orient_addon"
_PARENT = __package__.rpartition(".")[0]
CORE_NAME = f"{_PARENT}.core" if _PARENT else "core"

core = importlib.import_module(CORE_NAME)


def core_module(name: str):
    """Import ``core.<name>`` (e.g. ``"takefile"``, ``"trackers"``)."""
    return importlib.import_module(f"{CORE_NAME}.{name}")


def has_core_module(name: str) -> bool:
    """True if ``core.<name>`` can be imported (other parts of the core land
    at different times; the UI greys out what is not there)."""
    try:
        core_module(name)
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.startswith(CORE_NAME):
            return False
        raise
    return True


Q = core_module("quat")
body = core_module("body")
errors = core_module("errors")
OrientInputError = errors.OrientInputError


def blender_version():
    import bpy

    return tuple(bpy.app.version)


def slotted_actions() -> bool:
    """Blender 4.4+ has slotted (layered) Actions; 5.0 removed Action.fcurves."""
    return blender_version() >= (4, 4, 0)

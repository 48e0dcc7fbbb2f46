"""``blender -b -c orient convert ...``: the extension's command-line command.

Registered with :func:`bpy.utils.register_cli_command` (Blender 4.2+) by the
add-on's ``register()`` — call :func:`register` / :func:`unregister` from
there.  The handler receives the arguments after ``-c orient`` and returns
the process exit status.  Sub-commands: ``convert`` (see
:mod:`orient_addon.convert`; the same code path as ``orient convert``).
"""

from __future__ import annotations

import sys

COMMAND = "orient"
_handle = None

USAGE = ("usage: blender -b -c orient convert TAKE_OR_GLOB... -o OUTDIR [--format blend,fbx,bvh] "
         "[--tracker NAME] [--rig PRESET|FILE.blend:Armature] [--fps N|take] "
         "[--preset unity|unreal|mixamo|generic] [--jobs N]")


def handle(argv) -> int:
    """The command handler: ``argv`` are the arguments after ``-c orient``."""
    argv = list(argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(USAGE)
        return 0 if argv else 2
    sub, rest = argv[0], argv[1:]
    if sub != "convert":
        print(f"blender -c orient: error: unknown command {sub!r} (expected: convert)", file=sys.stderr)
        return 2
    from . import convert

    try:
        return convert.main(rest, prog="blender -c orient convert")
    except SystemExit as exc:          # argparse --help / usage errors
        return int(exc.code or 0)


def register():
    """Register ``orient`` as a Blender command-line command (no-op on
    Blender builds without ``register_cli_command``, i.e. before 4.2)."""
    global _handle
    import bpy

    reg = getattr(bpy.utils, "register_cli_command", None)
    if reg is not None and _handle is None:
        _handle = reg(COMMAND, handle)


def unregister():
    global _handle
    import bpy

    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None

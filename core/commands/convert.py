"""``orient convert``: takes (or mocap files) → .blend / .fbx / .bvh, headless.

The work is done by :mod:`orient_addon.convert` with the ``bpy`` module (the
same code path as ``blender -b -c orient convert`` and
``blender -b -P scripts/orient_convert.py --``).  ``core`` never imports
``bpy``: the Blender layer is imported lazily inside :func:`run`, and a
missing ``bpy`` is one clear line, not a traceback.  The options are
defined here (plain argparse) and shared by every entry point.
"""

from __future__ import annotations

import importlib
import sys

#: Shown when the Blender layer cannot be imported.
NO_BPY = ("orient convert needs Blender's Python module 'bpy' (pip install bpy, Python 3.11), "
          "or run `blender -b -c orient convert ...` with the Orient extension installed")


def add_arguments(p):
    """Register the convert options on an argparse parser ``p``."""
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
    p.add_argument("--jobs", "-j", type=int, default=1, help="files converted in parallel processes (default 1)")
    p.add_argument("--noise", default="orient3", help="noise preset when simulating mocap inputs (default orient3)")
    p.add_argument("--seed", type=int, default=0, help="simulation seed for mocap inputs (default 0)")
    p.add_argument("--character", default=None, help="DeepMimic character file, for DeepMimic mocap inputs")
    return p


def add_parser(subparsers):
    p = subparsers.add_parser(
        "convert", help="convert takes into .blend/.fbx/.bvh (needs the bpy module)",
        description="Convert takes (or mocap files, simulated into takes first) into .blend, .fbx and "
                    ".bvh files without opening Blender's UI.  Needs the bpy module.")
    add_arguments(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    try:
        import bpy  # noqa: F401  (Blender as a Python module)
    except ImportError:
        print(f"orient: error: {NO_BPY}", file=sys.stderr)
        return 2
    try:
        conv = importlib.import_module("orient_addon.convert")
    except ImportError as exc:
        print(f"orient: error: the Blender layer (orient_addon) is not importable: {exc}", file=sys.stderr)
        return 2
    return conv.main_args(args)

"""Batch conversion as a plain Blender script, for older habits:

    blender -b -P scripts/orient_convert.py -- TAKE_OR_GLOB... -o OUTDIR [options]

The arguments after ``--`` are those of ``orient convert`` (run with
``--help`` to list them).  Uses the repository's ``orient_addon`` and
``core`` next to this script — the same code path as ``orient convert`` and
``blender -b -c orient convert``.  Exit status: 0 all converted, 1 some
file failed, 2 bad options.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    from orient_addon import convert

    try:
        return convert.main(argv, prog="orient_convert.py")
    except SystemExit as exc:
        return int(exc.code or 0)


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    bpy = sys.modules.get("bpy")
    if bpy is not None and getattr(bpy.app, "binary_path", ""):
        # Blender keeps running after a -P script unless told; leave with the status
        os._exit(code)
    # Run with the bpy module (python scripts/orient_convert.py -- ...): the
    # 4.2 wheel segfaults at interpreter exit once the add-on's properties
    # were registered; end with the real status (see convert.bpy_exit_crashes)
    from orient_addon import convert

    convert.exit_now_if_bpy_would_crash(code)
    sys.exit(code)

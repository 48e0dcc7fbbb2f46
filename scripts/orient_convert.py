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
    # Blender keeps running after a -P script unless told; leave with the status
    os._exit(code) if "bpy" in sys.modules and getattr(sys.modules["bpy"].app, "binary_path", "") else sys.exit(code)

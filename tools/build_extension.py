#!/usr/bin/env python3
"""Build the Orient Blender extension: dist/orient_mocap-<version>-<platform>.zip.

Steps
1. Collect the wheels the core needs and Blender lacks, for every platform
   Blender ships on and every Python it runs (``pip download
   --only-binary=:all: --platform ... --python-version 3.11|3.13
   --no-deps``): pyserial (pure Python) and scipy (one wheel per platform
   and Python).  numpy ships with Blender.  Wheels are cached in
   ``wheels/`` (git-ignored); nothing is pip-installed at run time.
   Blender (4.2 and later) extracts only the wheels whose tags match the
   running Python and platform, and refuses to enable an extension whose
   wheels name no matching Python ("This Python version (3.13) isn't
   compatible with (3.11)") — hence cp313 beside cp311: Linux distributions
   build Blender on their system Python (Debian 13's Blender 4.3 runs
   Python 3.13; tests/test_blender_binary.py installs the zip there).
2. Stage only what the extension needs (root ``__init__.py``, the manifest,
   ``orient_addon/``, ``core/``, ``wheels/``) in a temporary folder and
   write the ``wheels`` list, ``platforms`` and ``version`` (from
   ``core.__version__``) into the *staged* ``blender_manifest.toml`` — the
   tracked manifest is only read, so a build leaves the tree clean.
3. Run Blender's own
   extension builder from the ``bpy`` wheel (``blender_ext.py build
   --split-platforms``, one zip per platform), then ``validate`` each zip.

Usage: ``.venv/bin/python tools/build_extension.py [--offline] [--no-split]``
(``--offline``: use the wheels already in ``wheels/``).  Prints the zips.
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WHEELS = os.path.join(ROOT, "wheels")
MANIFEST = os.path.join(ROOT, "blender_manifest.toml")

#: Blender's official 4.2–5.0 builds run CPython 3.11; distributions'
#: builds run their system Python (3.13 in Debian 13 "trixie").
PYTHON_VERSIONS = ("3.11", "3.13")
#: scipy 1.15.x: cp311 and cp313 wheels for all four platforms and it
#: accepts the numpy Blender bundles (1.26 in 4.2 LTS; scipy 1.15 needs
#: numpy >= 1.23.5) and Debian 13's numpy 2.2.
REQUIREMENTS = {"pyserial": "pyserial==3.5", "scipy": "scipy==1.15.3"}
#: Blender platform → pip --platform tags (most specific first; pip takes
#: any listed).
PLATFORMS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_12_0_arm64", "macosx_11_0_arm64"],
    "macos-x64": ["macosx_10_13_x86_64", "macosx_10_9_x86_64"],
}
STAGE = ("__init__.py", "blender_manifest.toml", "orient_addon", "core", "wheels")


def blender_ext():
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        sys.exit("build_extension: the bpy wheel is not installed in this Python (pip install bpy==5.0.1)")
    base = list(spec.submodule_search_locations)[0]
    hits = glob.glob(os.path.join(base, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not hits:
        sys.exit(f"build_extension: blender_ext.py not found under {base}")
    return sorted(hits)[-1]


def wheel_for(dist, platform, python):
    """The cached wheel of ``dist`` usable on ``platform`` with CPython
    ``python`` ("3.11"), or None."""
    pat = dist.replace("-", "_")
    cp = "cp" + python.replace(".", "")
    for w in sorted(glob.glob(os.path.join(WHEELS, f"{pat}-*.whl"))):
        name = os.path.basename(w)
        if name.endswith("-none-any.whl"):
            return w
        py_tag = name[:-4].split("-")[-3]
        if cp in py_tag.split(".") and any(tag in name for tag in PLATFORMS[platform]):
            return w
    return None


def download(offline=False):
    os.makedirs(WHEELS, exist_ok=True)
    for dist, req in REQUIREMENTS.items():
        for plat, tags in PLATFORMS.items():
            for py in PYTHON_VERSIONS:
                if wheel_for(dist, plat, py):
                    continue
                if offline:
                    sys.exit(f"build_extension: no cached {dist} wheel for {plat}, Python {py} in {WHEELS} "
                             f"(run without --offline)")
                cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "--no-deps",
                       "--python-version", py, "--implementation", "cp", "--dest", WHEELS, req]
                for t in tags:
                    cmd += ["--platform", t]
                print("build_extension:", " ".join(cmd[3:]), flush=True)
                subprocess.run(cmd, check=True)
                if not wheel_for(dist, plat, py):
                    sys.exit(f"build_extension: pip found no {req} wheel for {plat}, Python {py}")
    wheels = sorted({os.path.basename(wheel_for(d, p, py))
                     for d in REQUIREMENTS for p in PLATFORMS for py in PYTHON_VERSIONS})
    # drop stale wheels of other versions so the staged folder matches the manifest
    for w in glob.glob(os.path.join(WHEELS, "*.whl")):
        if os.path.basename(w) not in wheels:
            os.remove(w)
    return wheels


def toml_list(items):
    if not items:
        return "[]"
    return "[\n" + "".join(f'  "{x}",\n' for x in items) + "]"


def write_manifest(wheels, dest):
    """Write the manifest for the build to ``dest`` (a path in the staging
    folder): the tracked :data:`MANIFEST` with ``version``, ``platforms``
    and ``wheels`` filled in.  The tracked file itself is never written.
    Returns the version."""
    if os.path.abspath(dest) == os.path.abspath(MANIFEST):
        raise ValueError("write_manifest: the generated manifest goes into the staging folder, not the tree")
    sys.path.insert(0, ROOT)
    from core import __version__

    text = open(MANIFEST, encoding="utf-8").read()
    text = re.sub(r'(?m)^version = "[^"]*"', f'version = "{__version__}"', text, count=1)
    for key, items in (("platforms", list(PLATFORMS)), ("wheels", [f"./wheels/{w}" for w in wheels])):
        line = f"{key} = " + toml_list(items)
        text, n = re.subn(rf"(?ms)^{key} = \[.*?\]", lambda m: line, text, count=1)
        if not n:                              # not in the tracked manifest: add it before the first table
            head, sep, tail = text.partition("\n[")
            text = head.rstrip("\n") + "\n" + line + "\n" + (("\n[" + tail) if sep else "")
    with open(dest, "w", encoding="utf-8") as f:
        f.write(text)
    return __version__


def stage(dest):
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache")
    for item in STAGE:
        src = os.path.join(ROOT, item)
        if os.path.isdir(src):
            shutil.copytree(src, os.path.join(dest, item), ignore=ignore)
        else:
            shutil.copy2(src, os.path.join(dest, item))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--offline", action="store_true", help="use only wheels already in wheels/")
    ap.add_argument("--no-split", action="store_true", help="one zip for all platforms (large)")
    ap.add_argument("--output-dir", default=os.path.join(ROOT, "dist"))
    args = ap.parse_args(argv)
    wheels = download(args.offline)
    tool = blender_ext()
    os.makedirs(args.output_dir, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="orient_ext_") as tmp:
        src = os.path.join(tmp, "orient_mocap")
        os.makedirs(src)
        stage(src)
        version = write_manifest(wheels, os.path.join(src, "blender_manifest.toml"))
        for old in glob.glob(os.path.join(args.output_dir, f"orient_mocap-{version}*.zip")):
            os.remove(old)
        cmd = [sys.executable, tool, "build", "--source-dir", src, "--output-dir", args.output_dir]
        if not args.no_split:
            cmd.append("--split-platforms")
        subprocess.run(cmd, check=True)
    zips = sorted(glob.glob(os.path.join(args.output_dir, f"orient_mocap-{version}*.zip")))
    if not zips:
        sys.exit("build_extension: the builder produced no zip")
    for z in zips:
        subprocess.run([sys.executable, tool, "validate", z], check=True)
        print(f"built {os.path.relpath(z, ROOT)} ({os.path.getsize(z) / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except subprocess.CalledProcessError as exc:
        sys.exit(f"build_extension: failed ({exc.returncode}): {' '.join(map(str, exc.cmd[1:3]))}")

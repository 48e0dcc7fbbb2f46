#!/usr/bin/env python3
"""Batch conversion timed under a real Blender binary (Debian 13's 4.3, in
the chroot of tools/blender_chroot.sh), against Blender's own BVH importer
in the same binary.

    sudo .venv/bin/python tools/bench_blender_binary.py               # the 4 sample takes
    sudo .venv/bin/python tools/bench_blender_binary.py --minutes 4   # + 4 one-minute takes (bench_convert's)

The extension zip (``dist/orient_mocap-*-linux_x64.zip``, run ``make
extension`` first) is installed by Blender (``--command extension
install-file --enable``) into a throwaway user folder.  Then, per set of
takes, every figure a whole ``blender`` process, start-up included:

A. ``blender -b -c orient convert TAKES -o OUT --format blend,fbx --jobs J``
   (also ``--format blend``); wall clock, and the per-file seconds of its
   summary table;
B. ``blender -b --factory-startup --python-expr`` importing the same motions
   as BVH (the takes converted with ``--format bvh``, untimed) with
   ``bpy.ops.import_anim.bvh``, each into a fresh empty scene, in J
   processes; wall clock and the operator's own time per file.

Plus ``blender -b --factory-startup --python-expr pass`` (start-up alone).
One-minute takes come from bench/bench_convert.py's analytic motion.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "blender_chroot.sh"
GUEST = "/mnt/orient-bench"

BVH_WORKER = r"""
import json, sys, time
import bpy
files = json.loads(sys.argv[sys.argv.index("--") + 1])
out = []
for f in files:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    t0 = time.perf_counter()
    bpy.ops.import_anim.bvh(filepath=f, frame_start=1, use_fps_scale=False, update_scene_fps=True,
                            update_scene_duration=True)
    out.append(time.perf_counter() - t0)
print("BVH_TIMES " + json.dumps(out), flush=True)
"""


def chroot_cmd(d, args):
    return [str(TOOL), "run", "-b", f"{d}:{GUEST}", "--", "env", f"BLENDER_USER_RESOURCES={GUEST}/user",
            f"HOME={GUEST}/home", "OMP_NUM_THREADS=1", "OPENBLAS_NUM_THREADS=1", "blender", *args]


def cpu_children():
    """CPU seconds (user + system) of every finished child process so far
    (Blender and its workers: each waits for its own), so that a figure
    does not depend on what else the machine is running."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


CPU = {}         # last run's CPU seconds, by kind


def run(d, args, check=True):
    t0 = time.perf_counter()
    c0 = cpu_children()
    r = subprocess.run(chroot_cmd(d, args), capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    CPU["run"] = cpu_children() - c0
    if check and r.returncode != 0:
        sys.exit(f"bench_blender_binary: blender {' '.join(args[:4])} ... failed ({r.returncode}):\n"
                 f"{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return wall, r


def per_file_seconds(stdout):
    """The seconds column of ``orient convert``'s summary table."""
    rows = re.findall(r"^\S+\.otake\s+\d+\s+[\d.]+ s\s+\S+\s+.+?\s+([\d.]+)$", stdout, re.M)
    return [float(x) for x in rows]


def convert(d, names, out, formats, jobs):
    args = ["-b", "-c", "orient", "convert", *[f"{GUEST}/in/{n}" for n in names], "-o", f"{GUEST}/{out}",
            "--format", formats, "--jobs", str(jobs)]
    wall, r = run(d, args)
    cpu = CPU["run"]
    secs = per_file_seconds(r.stdout)
    assert len(secs) == len(names), r.stdout
    shutil.rmtree(d / out, ignore_errors=True)
    return wall, secs, cpu


def bvh_import(d, bvhs, jobs):
    chunks = [bvhs[i::jobs] for i in range(jobs) if bvhs[i::jobs]]
    t0 = time.perf_counter()
    c0 = cpu_children()
    procs = [subprocess.Popen(chroot_cmd(d, ["-b", "--factory-startup", "--python-exit-code", "1",
                                             "--python-expr", BVH_WORKER, "--",
                                             json.dumps([f"{GUEST}/bvh/{b}" for b in c])]),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in chunks]
    times = []
    for p in procs:
        out, err = p.communicate(timeout=3600)
        line = [ln for ln in out.splitlines() if ln.startswith("BVH_TIMES ")]
        if p.returncode or not line:
            sys.exit(f"bench_blender_binary: BVH import failed ({p.returncode}):\n{out[-1500:]}\n{err[-1500:]}")
        times += json.loads(line[0][len("BVH_TIMES "):])
    return time.perf_counter() - t0, times, cpu_children() - c0


def bench_set(d, label, names, jobs, repeats):
    from core.takefile import read_take

    minutes = sum(read_take(d / "in" / n).duration for n in names) / 60.0
    # the equivalent BVH files (untimed): the same motions, converted
    shutil.rmtree(d / "bvh", ignore_errors=True)
    wall, r = run(d, ["-b", "-c", "orient", "convert", *[f"{GUEST}/in/{n}" for n in names], "-o", f"{GUEST}/bvh",
                      "--format", "bvh", "--jobs", str(jobs)])
    bvhs = sorted(p.name for p in (d / "bvh").glob("*.bvh"))
    assert len(bvhs) == len(names), bvhs
    rows = {}
    for _ in range(repeats):                       # A B A B ...: background load hits both alike
        for key, fn in (("A  -c orient convert (.blend+.fbx)", lambda: convert(d, names, "o1", "blend,fbx", jobs)),
                        ("A' -c orient convert (.blend)", lambda: convert(d, names, "o2", "blend", jobs)),
                        ("B  --python-expr import_anim.bvh", lambda: bvh_import(d, bvhs, jobs))):
            w, per, cpu = fn()
            rows.setdefault(key, ([], [], []))
            rows[key][0].append(w)
            rows[key][1].extend(per)
            rows[key][2].append(cpu)
    print(f"\n{label}: {len(names)} takes, {minutes:.2f} min of capture, --jobs {jobs}, {repeats} run(s) each "
          f"(mean wall; per file: A from the summary table, B the operator alone)")
    for key, (walls, per, cpus) in rows.items():
        w = statistics.mean(walls)
        print(f"  {key:38s} wall {w:6.1f} s  ({w / minutes:5.2f} s per capture-minute)   "
              f"per file {statistics.mean(per):.2f} s   CPU {statistics.mean(cpus):5.1f} s (all processes)")
    k = list(rows)
    a, b = statistics.mean(rows[k[0]][0]), statistics.mean(rows[k[2]][0])
    ca, cb = statistics.mean(rows[k[0]][2]), statistics.mean(rows[k[2]][2])
    print(f"  ratio A/B wall {a / b:.2f}, CPU {ca / cb:.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=int, default=0, help="also N one-minute takes (bench_convert's motion)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--keep", action="store_true")
    ap.add_argument("--zip", help="the extension zip to install (default: the one in dist/); e.g. an older build "
                                  "for a before/after comparison")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    if os.geteuid() != 0:
        sys.exit("bench_blender_binary: needs root (the chroot)")
    zips = [Path(a.zip)] if a.zip else sorted((ROOT / "dist").glob("orient_mocap-*-linux_x64.zip"))
    if len(zips) != 1 or not zips[0].is_file():
        sys.exit("bench_blender_binary: build the extension first (make extension)")
    subprocess.run([str(TOOL), "build"], check=True)
    d = Path(tempfile.mkdtemp(prefix="orient_bench_binary_"))
    os.chmod(d, 0o755)
    try:
        shutil.copy2(zips[0], d / zips[0].name)
        (d / "in").mkdir()
        samples = sorted(p.name for p in (ROOT / "sample_data").glob("*.otake"))
        for n in samples:
            shutil.copy2(ROOT / "sample_data" / n, d / "in" / n)
        w, r = run(d, ["-b", "--command", "extension", "install-file", "-r", "user_default", "--enable",
                       f"{GUEST}/{zips[0].name}"])
        print(f"blender: {r.stdout.strip().splitlines()[-1]}; extension installed in {w:.1f} s")
        starts, starts_ext, cpu, cpu_ext = [], [], [], []
        for _ in range(3):
            starts.append(run(d, ["-b", "--factory-startup", "--python-expr", "pass"])[0])
            cpu.append(CPU["run"])
            starts_ext.append(run(d, ["-b", "--python-expr", "pass"])[0])
            cpu_ext.append(CPU["run"])
        print(f"start-up alone: {statistics.median(starts):.2f} s (factory), "
              f"{statistics.median(starts_ext):.2f} s (with the extension enabled); CPU "
              f"{statistics.median(cpu):.2f} / {statistics.median(cpu_ext):.2f} s")
        bench_set(d, "sample takes", samples, 1, a.repeats)
        bench_set(d, "sample takes", samples, a.jobs, a.repeats)
        if a.minutes:
            sys.path.insert(0, str(ROOT / "bench"))
            import bench_convert

            t0 = time.perf_counter()
            (d / "m").mkdir()
            takes, what = bench_convert.make_takes(d / "m", a.minutes, min(2, a.minutes))
            for p in takes:
                shutil.copy2(p, d / "in" / f"minute_{p.name}")
            print(f"\n(one-minute takes: {what}, simulated in {time.perf_counter() - t0:.1f} s)")
            bench_set(d, "one-minute takes", [f"minute_{p.name}" for p in takes], a.jobs, a.repeats)
        return 0
    finally:
        if a.keep:
            print(f"kept {d}")
        else:
            shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())

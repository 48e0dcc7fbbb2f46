"""Regenerate ``sample_data/`` bit for bit: ``python -m core.sample_data [DIR]``.

Each sample take is a motion of the synthetic performer
(:func:`core.performer.perform`) simulated with the ``consumer`` noise
preset (a current MEMS 9-axis part after a still power-up calibration, see
:mod:`core.sim.presets`) at 64 Hz with a fixed seed and no packet loss, the
truth stored alongside.  Files are written with a deterministic header (no
write time), so the same code always gives the same bytes.

:data:`SAMPLES` lists name → (motion, noise preset, seed).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys

#: take name -> (performer motion, noise preset, seed)
SAMPLES = {
    "walk": ("walk", "consumer", 101),
    "run": ("run", "consumer", 102),
    "roll": ("roll", "consumer", 103),
    "handstand": ("handstand", "consumer", 104),
}
RATE = 64.0


def make_take(name):
    """The sample take ``name`` as an in-memory :class:`core.take.Take`."""
    from .performer import perform
    from .sim import simulate

    motion, noise, seed = SAMPLES[name]
    clip = perform(motion)
    # authored motion is exact: no low-pass of "noisy" samples (cutoff=None)
    take = simulate(clip, noise=noise, seed=seed, rate=RATE, loss=0.0, cutoff=None)
    take.header["sample"] = {"motion": motion, "generator": "python -m core.sample_data"}
    return take


def available():
    """Sample names whose motion the performer can make."""
    from .performer import BUILDERS

    return [n for n, (m, _, _) in SAMPLES.items() if m in BUILDERS]


def write_samples(out_dir, names=None):
    """Write ``<out_dir>/<name>.otake`` for each sample; returns {path: sha256}."""
    from .takefile import write_take

    os.makedirs(out_dir, exist_ok=True)
    out = {}
    for name in names or available():
        path = os.path.join(out_dir, f"{name}.otake")
        write_take(path, make_take(name), deterministic=True)
        with open(path, "rb") as f:
            out[path] = hashlib.sha256(f.read()).hexdigest()
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m core.sample_data", description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="sample_data", help="output folder (default sample_data)")
    ap.add_argument("--only", nargs="*", help="sample names (default: all)")
    a = ap.parse_args(argv)
    for path, digest in write_samples(a.out, a.only).items():
        print(f"{path}  {os.path.getsize(path) / 1e6:.2f} MB  sha256 {digest[:16]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

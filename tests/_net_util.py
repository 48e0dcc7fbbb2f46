"""Helpers for the network tests: hand-built takes and a served pty."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from core import quat as Q
from core.body import BodyModel
from core.take import Take

ROOT = Path(__file__).resolve().parents[1]
ORIENT = [sys.executable, "-m", "core"]


def make_take(n=320, seed=0, contact=True, start=0, smooth=True):
    """A take of n frames: smoothly rotating devices (distinct per device),
    a pelvis specific force near gravity, foot contact bits on the feet."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 64.0
    if smooth:
        axis = rng.normal(size=(15, 3))
        rate = rng.uniform(0.2, 2.0, 15)
        q0 = Q.normalize(rng.normal(size=(15, 4)))
        q = Q.mul(Q.from_axis_angle(axis[None], rate[None] * t[:, None]), q0[None])
    else:
        q = Q.normalize(rng.normal(size=(n, 15, 4)))
    acc = np.array([0.0, 0.0, 9.80665]) + rng.normal(size=(n, 3)) * 2.0
    cb = None
    if contact:
        cb = np.full((n, 15), -1, np.int8)
        cb[:, 11] = (np.sin(2 * np.pi * t) > 0).astype(np.int8)
        cb[:, 14] = (np.sin(2 * np.pi * t) <= 0).astype(np.int8)
    return Take(rate=64.0, frame_index=start + np.arange(n), quat=q, valid=np.ones((n, 15), bool), acc=acc,
                acc_valid=np.ones(n, bool), body=BodyModel.builtin(), contact_bits=cb, header={"source": "test"})


@contextlib.contextmanager
def served(take_path, *args, env=None):
    """``orient serve TAKE ARGS`` in a subprocess; yields (proc, pty path)."""
    p = subprocess.Popen(ORIENT + ["serve", str(take_path), *map(str, args)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    try:
        path = p.stdout.readline().strip()
        assert path.startswith("/dev/"), (path, p.stderr.read() if p.poll() is not None else "")
        yield p, path
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
        try:
            p.communicate(timeout=5)  # reads what is left and closes both pipes
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()


def orient(*args, timeout=60, **kw):
    return subprocess.run(ORIENT + list(map(str, args)), capture_output=True, text=True, cwd=ROOT, timeout=timeout, **kw)

"""Per-unit accelerometer offsets learned through the joints
(core/unit_offsets.py): an analytic jointed chain with known offsets, and a
simulated ``consumer`` take whose drawn offsets the simulator exposes."""

from __future__ import annotations

import numpy as np
import pytest

from core import quat as Q
from core.unit_offsets import GRAVITY, estimate_offsets, second_difference

G = 9.80665


def _rotvec(t, amp, freq, phase):
    """(len(t), 3) rotation vectors: a sum of sines per axis (rad)."""
    return np.stack([amp[i] * np.sin(2 * np.pi * freq[i] * t + phase[i]) for i in range(3)], axis=-1)


def chain(t, n_seg=3):
    """A chain of ``n_seg`` rigid segments joined end to end (0.4 m
    apart along each parent's x axis): root translation and every segment's
    orientation closed-form functions of time.  Returns a function
    ``t → (unit positions (…, K, 3) world, sensor quats (…, K, 4), root
    position (…, 3))`` with each unit at a lever arm on its segment."""
    rng = np.random.default_rng(5)
    amps = rng.uniform(0.4, 1.0, (n_seg, 3))
    freqs = rng.uniform(0.15, 0.6, (n_seg, 3))
    phases = rng.uniform(0, 2 * np.pi, (n_seg, 3))
    lever = rng.uniform(-0.08, 0.08, (n_seg, 3))
    mount = Q.normalize(rng.normal(size=(n_seg, 4)))
    joint = np.array([0.4, 0.0, 0.0])

    def at(tt):
        tt = np.asarray(tt, float)
        root = np.stack([0.8 * np.sin(0.7 * tt), 0.5 * np.cos(0.4 * tt), 0.1 * np.sin(1.9 * tt)], axis=-1)
        q = np.stack([Q.from_rotvec(_rotvec(tt, amps[s], freqs[s], phases[s])) for s in range(n_seg)], axis=-2)
        origin = [np.zeros(tt.shape + (3,))]
        for s in range(1, n_seg):
            origin.append(origin[-1] + Q.rotate(q[..., s - 1, :], joint))
        origin = np.stack(origin, axis=-2)
        pos = origin + Q.rotate(q, lever)
        return pos, Q.mul(q, mount), root

    return at


def chain_take(b, rate=64.0, dur=60.0, n_seg=3, noise=0.0, seed=0):
    """Device quats, measured specific force (true + offset ``b`` + white
    noise), unit positions at ``rate``: the acceleration is the exact second
    derivative of the closed-form positions (a 5-point difference with
    h = 1e-3 s on the continuous function, error ≪ 1 µg)."""
    at = chain(None, n_seg)
    t = np.arange(int(dur * rate)) / rate
    h = 1e-3
    pts = [at(t + k * h) for k in (-2, -1, 0, 1, 2)]
    world = [p[0] + p[2][..., None, :] for p in pts]
    acc = (-world[0] + 16 * world[1] - 30 * world[2] + 16 * world[3] - world[4]) / (12 * h * h)
    pos, qs, _ = pts[2]
    f = Q.rotate_inv(qs, acc - GRAVITY) + b[None]
    f = f + noise * np.random.default_rng(seed).standard_normal(f.shape)
    return qs, f, pos


def test_second_difference_of_a_parabola():
    t = np.arange(50) / 64.0
    u = 0.5 * 3.0 * t**2
    assert np.allclose(second_difference(u, 64.0), 3.0)


@pytest.mark.parametrize("n_seg", [2, 3])
def test_constant_offsets_recovered_through_a_joint(n_seg):
    rng = np.random.default_rng(1)
    b = rng.uniform(-0.25, 0.25, (n_seg, 3))       # ±25 mg per axis
    qs, f, pos = chain_take(b, n_seg=n_seg, noise=0.05)
    fit = estimate_offsets(qs, f, pos, 64.0)
    err = np.abs(fit.offsets - b).max()
    assert err < 0.01, (err, fit)                    # < 1 mg of ±25 mg
    assert fit.excitation.min() > 0.05
    # the zero offset is not a solution: the estimate beats it by far
    assert err < np.abs(b).max() / 20


def test_unit_that_never_rotates_relative_to_the_others_is_flagged():
    """Two units rigidly together (no joint motion): their offsets' difference
    in a fixed frame is all the data says; the excitation shows it."""
    b = np.array([[0.2, -0.1, 0.05], [-0.1, 0.2, 0.1]])
    qs, f, pos = chain_take(b, n_seg=2)
    qs = np.repeat(qs[:, :1], 2, axis=1)            # unit 1 = unit 0's orientation, same place
    f = np.repeat(f[:, :1], 2, axis=1) + (b[1] - b[0])[None, None] * np.array([0, 1])[None, :, None]
    pos = np.repeat(pos[:, :1], 2, axis=1)
    fit = estimate_offsets(qs, f, pos, 64.0)
    assert fit.excitation.max() < 0.02


def test_too_short_a_recording_is_refused():
    b = np.zeros((2, 3))
    qs, f, pos = chain_take(b, dur=1.5, n_seg=2)
    with pytest.raises(ValueError, match="usable frames"):
        estimate_offsets(qs, f, pos, 64.0)


@pytest.mark.slow
def test_simulated_consumer_take_offsets_with_true_orientations():
    """A 33 s consumer walk (dm_long_walk1): with the true device orientations
    and the scale / cross-axis terms fitted, the offsets drawn by the
    simulator (core.sim.imu.draw_errors) are recovered 3× closer than zero
    (measured 5.5 mg mean |error| of 25 mg offsets)."""
    from conftest import shared_path

    from core import evaluate as E
    from core.sim import simulate
    from core.sim.imu import draw_errors
    from core.sim.presets import get_preset
    from core.trackers.body_inputs import lever_arms, unit_positions

    shared_path("deepmimic", "humanoid3d_long_walk1.txt")
    spec = next(c for c in E.CLIPS if c.name == "dm_long_walk1")
    tk = simulate(E.load_clip(spec), noise="consumer", seed=0, rate=64.0)
    err = draw_errors(get_preset("consumer").acc, list(range(15)), 0, "acc")
    b = err.bias + err.turn_on
    mount = np.asarray(tk.header["sim"]["mount_true"], float)
    seg = tk.truth.seg_quat
    pos = unit_positions(tk.body, seg, lever_arms(tk))
    fit = estimate_offsets(Q.mul(seg, mount[None]), tk.unit_acc, pos, tk.rate, cutoff=2.0, scale=True)
    e = np.abs(fit.offsets - b).mean()
    assert e < np.abs(b).mean() / 3, e
    # the fitted matrices correct the drawn scale / cross-axis errors (±1 % / ±2 %)
    assert np.abs(np.linalg.inv(fit.matrix) - err.matrix).mean() < np.abs(err.matrix - np.eye(3)).mean() / 2

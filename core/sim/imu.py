"""IMU error models: true sensor-frame signals → what a device samples.

Model of one triaxial sensor of device ``d`` at raw sample ``k``
(``y`` measured, ``x`` true, sensor frame)::

    y_k = Qz( Sat( (I + S_d)(I + C_d) x_k + b_d + β_d(t_k) + G_d f_k + n_k ) )

* ``S_d`` diagonal scale-factor error, ``C_d`` off-diagonal cross-axis
  sensitivity (zero diagonal), each element ``±`` the preset's fraction;
* ``b_d`` constant residual offset (``±bias`` per axis, or for a hard-iron
  magnetometer offset a vector of that magnitude in a random direction),
  plus a gyroscope turn-on offset that a still power-up calibration removes
  (the residual then appears from the take's start);
* ``β_d`` bias random walk, ``β_{k+1} = β_k + σ_rw √Δt · w_k``, ``w ~ N(0,1)``;
* ``G_d f_k`` gyroscope linear-acceleration (g-) sensitivity, diagonal
  ``±g_sensitivity`` times the true specific force (gyroscopes only);
* ``n_k`` white noise, ``σ = noise_density · √(rate/2)`` (white over the
  Nyquist band) plus ``noise_rms``;
* ``Sat`` clips to ``±range``, ``Qz`` rounds to a multiple of ``lsb``.

Randomness: every device has its own ``numpy.random.Generator`` streams
derived from ``SeedSequence([seed, device, stream])``, so device ``d``'s
errors depend only on (seed, d) and not on how many devices are simulated or
in what order.  Draws are vectorised over samples; the only loop is over
the (15) devices to keep their streams independent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .presets import NoisePreset, SensorSpec

#: Stream ids inside a device's SeedSequence.
STREAM = {"params": 0, "gyr": 1, "acc": 2, "mag": 3, "loss": 4, "mount": 5, "clock": 6}


def device_rng(seed: int, device: int, stream: str) -> np.random.Generator:
    """The independent random stream ``stream`` of device ``device``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(device), STREAM[stream]]))


def random_signs(rng, shape):
    return np.where(rng.random(shape) < 0.5, -1.0, 1.0)


def random_unit_vectors(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@dataclass
class SensorErrors:
    """Drawn static errors of one sensor type for D devices.

    matrix (D, 3, 3): ``(I + S)(I + C)``; bias (D, 3) unit; g_sens (D, 3)
    (gyroscopes; zero otherwise).
    """

    matrix: np.ndarray
    bias: np.ndarray
    g_sens: np.ndarray
    turn_on: np.ndarray | None = None


def draw_errors(spec: SensorSpec, devices, seed: int, kind: str, g_sensitivity: float = 0.0) -> SensorErrors:
    """Draw the static errors of sensor ``kind`` ("gyr", "acc", "mag") for
    the listed device ids, each from its own stream."""
    D = len(devices)
    mat = np.tile(np.eye(3), (D, 1, 1))
    bias = np.zeros((D, 3))
    gs = np.zeros((D, 3))
    on = np.zeros((D, 3))
    off = ~np.eye(3, dtype=bool)
    for i, d in enumerate(devices):
        # one parameter stream per (device, sensor kind)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(d), STREAM["params"],
                                                            STREAM[kind]]))
        S = np.diag(1.0 + spec.scale * random_signs(rng, 3))
        C = np.eye(3)
        C[off] = spec.cross_axis * random_signs(rng, 6)
        mat[i] = S @ C
        if spec.bias_is_vector:
            bias[i] = spec.bias * random_unit_vectors(rng, 1)[0]
        else:
            bias[i] = spec.bias * random_signs(rng, 3)
        if kind == "gyr":
            gs[i] = g_sensitivity * random_signs(rng, 3)
        on[i] = spec.turn_on_bias * random_signs(rng, 3)
    return SensorErrors(mat, bias, gs, on)


def apply_errors(x, spec: SensorSpec, errors: SensorErrors, rate: float, devices, seed: int, kind: str,
                 specific_force=None, residual_from: int = 0):
    """Corrupt true signals ``x`` (M, D, 3) sampled at ``rate`` Hz.

    ``specific_force`` (M, D, 3), m/s², feeds the gyroscope g-sensitivity.
    The residual ``bias`` applies from sample ``residual_from`` on (after a
    still calibration window); the turn-on offset applies throughout.
    Returns the measured samples (M, D, 3) in the same units.  With an
    ideal spec the input is returned unchanged (a copy).
    """
    x = np.asarray(x, dtype=float)
    M, D, _ = x.shape
    y = np.einsum("dij,mdj->mdi", errors.matrix, x)
    if errors.turn_on is not None:
        y += errors.turn_on[None]
    y[residual_from:] += errors.bias[None]
    if specific_force is not None and np.any(errors.g_sens):
        y = y + errors.g_sens[None] * specific_force
    sigma = spec.noise_density * np.sqrt(rate / 2.0) + spec.noise_rms
    if sigma > 0 or spec.bias_rw > 0:
        for i, d in enumerate(devices):
            rng = device_rng(seed, d, kind)
            if sigma > 0:
                y[:, i] += sigma * rng.standard_normal((M, 3))
            if spec.bias_rw > 0:
                steps = spec.bias_rw * np.sqrt(1.0 / rate) * rng.standard_normal((M, 3))
                steps[0] = 0.0
                y[:, i] += np.cumsum(steps, axis=0)
    if np.isfinite(spec.range):
        np.clip(y, -spec.range, spec.range, out=y)
    if spec.lsb > 0:
        y = np.round(y / spec.lsb) * spec.lsb
    return y


def white_noise_sigma(spec: SensorSpec, rate: float) -> float:
    """Per-sample white-noise σ of ``spec`` at ``rate`` Hz (unit)."""
    return spec.noise_density * np.sqrt(rate / 2.0) + spec.noise_rms


def effective_density(spec: SensorSpec, rate: float) -> float:
    """The white-noise density (unit/√Hz) equivalent to the per-sample σ at
    ``rate`` (including ``noise_rms`` and the quantisation noise
    ``lsb/√12``) — what a still recording of this preset would show."""
    s = white_noise_sigma(spec, rate)
    s = np.sqrt(s**2 + (spec.lsb**2) / 12.0)
    return s / np.sqrt(rate / 2.0)


def clock_errors(preset: NoisePreset, devices, seed: int):
    """Per-device sample-clock frequency error ε (fraction; the device clock
    runs at ``(1 + ε)`` × nominal) and sample phase φ (s, in
    ``[0, 1/raw_rate)``).  Zero for a preset without clock error."""
    D = len(devices)
    eps = np.zeros(D)
    phase = np.zeros(D)
    if preset.clock_ppm:
        for i, d in enumerate(devices):
            rng = device_rng(seed, d, "clock")
            eps[i] = preset.clock_ppm * 1e-6 * random_signs(rng, 1)[0]
            phase[i] = rng.random() / preset.raw_rate
    return eps, phase


def mount_errors(preset: NoisePreset, devices, seed: int):
    """Residual mounting misalignment per device (D, 4): a rotation of
    ``mount_error_deg`` about a random axis drawn from the device's own
    stream (``device_rng(seed, d, "mount")``).  Only the axis is random —
    every device is off by the same angle — so the RMS angle over devices
    is exactly the preset's figure (not just on average), and the error is
    isotropic in direction."""
    from .. import quat as Q

    D = len(devices)
    out = np.tile(Q.IDENTITY, (D, 1))
    if preset.mount_error_deg:
        for i, d in enumerate(devices):
            rng = device_rng(seed, d, "mount")
            axis = random_unit_vectors(rng, 1)[0]
            out[i] = Q.from_axis_angle(axis, np.deg2rad(preset.mount_error_deg))
    return out

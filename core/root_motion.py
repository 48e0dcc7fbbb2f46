"""Where the root motion goes: on the pelvis bone, on the armature object,
or nowhere (in place).

Game pipelines want the character's path on a *root* — the armature
object, or nothing at all with the path handed over separately — rather
than on the pelvis bone.  This module splits a world pelvis path into

* a **ground path** ``c(t)`` (world metres, z = 0 relative to the start):
  the pelvis' horizontal path low-pass filtered (a zero-phase Gaussian of
  ``smooth_s`` seconds), so that the hip sway of every step stays on the
  pelvis and the root moves steadily;
* a **heading** ``ψ(t)`` (radians about world +Z): the twist about Z of the
  pelvis rotation away from its rest (swing–twist decomposition,
  ``ψ = 2 atan2(d_z, d_w)`` of ``d = q_pelvis ⊗ conj(q_rest)``), unwrapped
  and smoothed the same way;
* what the pelvis keeps: its height and the sway around the ground path.

Modes (the names of the add-on's ``root_motion`` option):

``BONE``     today's behaviour: the pelvis bone carries the whole path.
``OBJECT``   the armature object follows ``c(t)`` and turns by ``ψ(t)``;
             the pelvis bone keeps height and sway, and its heading relative
             to the object.  The world pose is the same as ``BONE``.
``IN_PLACE`` no horizontal root motion: the pelvis is moved back by
             ``c(t) − c(0)`` (it keeps height, sway and heading); the removed
             path ``c(t) − c(0)`` and ``ψ(t)`` are returned so the add-on can
             key them as custom properties for engines.

Pure numpy/scipy, vectorised over frames; quaternions (w, x, y, z), world
Z-up, metres, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat as Q
from .errors import OrientInputError

#: The modes, in the order the UI lists them.
MODES = ("BONE", "OBJECT", "IN_PLACE")
#: Default Gaussian sigma of the ground path and heading, seconds (a walking
#: stride is ≈ 1.1 s: a 0.4 s sigma keeps < 8 % of the stride-rate sway).
#: The animator's choice (``orient convert --root-smoothing``, the Bake's
#: *Root smoothing*): 0 puts the raw pelvis path on the root, larger values
#: leave more of the sway on the pelvis bone.
DEFAULT_SMOOTH_S = 0.4
#: The largest smoothing accepted, seconds: far past any stride (a 10 s sigma
#: leaves a walk's root a near-straight line) and it bounds the Gaussian's
#: kernel (4 sigma each side) for any frame rate.
MAX_SMOOTH_S = 10.0


def parse_mode(value, option="--root-motion") -> str:
    """``'bone'|'object'|'in-place'`` (any case, ``-`` or ``_``) → the mode
    name; anything else is an :class:`OrientInputError`."""
    key = str(value).strip().upper().replace("-", "_")
    if key not in MODES:
        raise OrientInputError(option, None, "one of bone, object, in-place", value)
    return key


def parse_smoothing(value, option="--root-smoothing") -> float:
    """A ground-path smoothing (Gaussian sigma, seconds): a number from 0
    (the raw pelvis path) to :data:`MAX_SMOOTH_S`; anything else is an
    :class:`OrientInputError` naming ``option``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (0.0 <= v <= MAX_SMOOTH_S):        # NaN fails too
        raise OrientInputError(option, None, f"a smoothing in seconds from 0 to {MAX_SMOOTH_S:g} "
                               f"(e.g. {DEFAULT_SMOOTH_S:g}; 0 = the raw pelvis path)", value)
    return v


@dataclass
class RootSplit:
    """The pieces of a pelvis path (N frames).

    mode: one of :data:`MODES`.
    ground: (N, 3) the smoothed horizontal path ``c(t)``, world m (z = 0).
    heading: (N,) smoothed heading ``ψ(t)``, rad about +Z (0 = rest facing).
    pelvis: (N, 3) where the pelvis bone's head goes, world m, *in the
        frame that moves with the root* for OBJECT (the caller maps it
        through the per-frame object matrix) and in the world otherwise.
    removed: (N, 3) the horizontal path taken off the pelvis (IN_PLACE),
        ``c(t) − c(0)``; zeros for the other modes.
    """

    mode: str
    ground: np.ndarray
    heading: np.ndarray
    pelvis: np.ndarray
    removed: np.ndarray


def heading_of(pelvis_delta) -> np.ndarray:
    """Twist about world +Z of rotations (N, 4) (w, x, y, z): the
    swing–twist decomposition's twist angle ``2 atan2(z, w)``, unwrapped
    over frames (rad)."""
    d = Q.normalize(np.asarray(pelvis_delta, dtype=float))
    psi = 2.0 * np.arctan2(d[:, 3], d[:, 0])
    return np.unwrap(psi)


def _smooth(x, sigma_frames):
    if sigma_frames <= 0 or len(x) < 2:
        return np.array(x, dtype=float, copy=True)
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(np.asarray(x, dtype=float), sigma_frames, axis=0, mode="nearest")


def split_root_motion(pelvis_world, pelvis_delta, rate, mode="BONE", smooth_s=DEFAULT_SMOOTH_S) -> RootSplit:
    """Split a pelvis path for ``mode`` (see the module docstring).

    pelvis_world: (N, 3) pelvis head, world m.  pelvis_delta: (N, 4) the
    pelvis rotation away from its rest (world).  rate: frames per second of
    the arrays.  smooth_s: Gaussian sigma (s) of the ground path/heading,
    ≥ 0 (0: the ground path is the pelvis' own horizontal path and the
    heading its own twist, so OBJECT leaves the pelvis bone no horizontal
    offset from the object).
    """
    mode = parse_mode(mode, "root_motion")
    smooth_s = parse_smoothing(smooth_s, "root_smoothing")
    p = np.asarray(pelvis_world, dtype=float)
    n = len(p)
    sig = smooth_s * float(rate)
    ground = np.zeros((n, 3))
    ground[:, :2] = _smooth(p[:, :2], sig)
    heading = _smooth(heading_of(pelvis_delta), sig) if n else np.zeros(0)
    removed = np.zeros((n, 3))
    if mode == "BONE":
        pelvis = p.copy()
    elif mode == "OBJECT":
        pelvis = p.copy()  # world target; the caller expresses it under the moving object
    else:
        removed[:, :2] = ground[:, :2] - ground[:1, :2]
        pelvis = p - removed
    return RootSplit(mode, ground, heading, pelvis, removed)


def object_transforms(split: RootSplit, obj_matrix):
    """Per-frame armature-object world matrices (N, 4, 4) for OBJECT mode:
    the object's origin on the ground path (its own height kept), turned by
    the heading about world +Z on top of its own rotation and scale:
    ``M(t) = T(c_x, c_y, o_z) · Rz(ψ) · R0 · S0`` with ``obj_matrix`` =
    ``T0 · R0 · S0`` (no shear)."""
    M0 = np.asarray(obj_matrix, dtype=float)
    n = len(split.heading)
    c, s = np.cos(split.heading), np.sin(split.heading)
    Rz = np.zeros((n, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    out = np.zeros((n, 4, 4))
    out[:, :3, :3] = Rz @ M0[:3, :3]
    out[:, 0, 3] = split.ground[:, 0]
    out[:, 1, 3] = split.ground[:, 1]
    out[:, 2, 3] = M0[2, 3]
    out[:, 3, 3] = 1.0
    return out


def heading_quat(heading) -> np.ndarray:
    """(N, 4) rotations about world +Z by ``heading`` (rad)."""
    h = np.asarray(heading, dtype=float)
    out = np.zeros((len(h), 4))
    out[:, 0] = np.cos(0.5 * h)
    out[:, 3] = np.sin(0.5 * h)
    return out

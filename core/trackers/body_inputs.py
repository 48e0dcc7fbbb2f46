"""Every unit's inertial signals as the whole-body tracker needs them.

From a :class:`core.take.Take` with per-unit specific force
(``take.unit_acc`` (N, 15, 3), sensor frames, m/s², and
``take.unit_acc_valid`` (N, 15)) this module gathers, per frame and unit:

* ``unit_acc`` (N, 15, 3): the unit's acceleration in the world frame with
  gravity removed, ``a = R_dev f + g`` (``g = (0, 0, −9.80665)`` m/s²;
  ``R_dev`` the device orientation, bridged across short dropouts like the
  segments' by :meth:`core.take.Take.segment_quat`); a missing sample is
  interpolated linearly (world frame, frame time) across gaps of at most
  :data:`core.take.MAX_BRIDGED_GAP` s, else held;
* ``unit_pos`` (N, 15, 3): the unit's position relative to the pelvis
  origin, world axes, metres: its segment's origin from the forward
  kinematics plus the lever arm rotated by the segment orientation;
* ``seg_quat`` (N, 15, 4): the segment orientations (w, x, y, z);
* ``unit_ok`` (N, 15) bool: rows whose acceleration *and* orientation
  were received (not bridged, not held) — the live path's flag too, so a
  tracker never takes an interpolated sample for a measured one.

Lever arms (metres, segment frames): ``take.calibration["lever"]`` when the
take has one, else the default strap-on placement of
:func:`core.sim.mounting.default_mounting` (the placement Orient's
documentation asks the user for; the simulator uses the same one).
"""

from __future__ import annotations

import numpy as np

from .. import quat as Q
from ..body import N_SEGMENTS
from ..take import GRAVITY, PELVIS


def lever_arms(take) -> np.ndarray:
    """(15, 3) sensor positions in their segments' frames, metres, of a take."""
    return mounting_levers(take.body, take.calibration)


def mounting_levers(body, calibration=None) -> np.ndarray:
    """(15, 3) sensor positions in their segments' frames, metres:
    ``calibration["lever"]`` when given, else the default strap-on
    placement for ``body`` (:func:`core.sim.mounting.default_mounting`)."""
    lever = calibration.get("lever") if calibration else None
    if lever is not None:
        return np.asarray(lever, float).reshape(N_SEGMENTS, 3)
    from ..sim.mounting import default_mounting

    return default_mounting(body)[1]


def unit_positions(body, seg_quat, lever) -> np.ndarray:
    """(…, 15, 3) unit positions relative to the pelvis origin, world axes,
    metres: each segment's origin from the forward kinematics
    (:meth:`core.body.BodyModel.joints`) plus its lever arm (15, 3),
    segment frame, rotated by the segment orientation ``seg_quat``
    (…, 15, 4)."""
    return body.joints(seg_quat) + Q.rotate(seg_quat, np.asarray(lever, float)[None])


def has_unit_acc(take) -> bool:
    """True when the take carries every unit's specific force."""
    return getattr(take, "unit_acc", None) is not None


def unit_signals(take, seg_quat=None):
    """``(unit_acc, unit_pos, seg_quat, unit_ok)`` of the module docstring
    for ``take`` (its frames on the TDMA grid: see
    :meth:`core.take.Take.on_frame_grid`).  ``seg_quat``: the take's
    :meth:`~core.take.Take.segment_quat`, if already at hand.  The world
    accelerations are :meth:`core.take.Take.unit_acc_world` (short gaps
    bridged); ``unit_ok`` is :func:`received`, not
    :meth:`~core.take.Take.unit_acc_ok` (which counts bridged rows too)."""
    seg = take.segment_quat() if seg_quat is None else np.asarray(seg_quat, float)
    return take.unit_acc_world(), unit_positions(take.body, seg, lever_arms(take)), seg, received(take)


def received(take) -> np.ndarray:
    """(N, 15) bool: frames where a unit's specific force and its
    quaternion both arrived (``take.unit_acc_valid & take.valid``, finite).
    A bridged 64 Hz walking acceleration is ~10 m/s² RMS off the true one,
    so the body tracker's centre and contact evidence use only these rows."""
    return (np.asarray(take.unit_acc_valid, bool) & np.asarray(take.valid, bool)
            & np.isfinite(take.unit_acc).all(axis=-1))


def tracker_unit_kw(a, pos, seg, ok) -> dict:
    """The keyword arguments of :meth:`core.trackers.body.BodyTracker.run`
    (arrays (N, 15, …)) or ``step`` (one row each) for the per-unit signals."""
    return {"unit_acc": a, "unit_pos": pos, "seg_quat": seg, "unit_ok": ok}


class LiveUnitSignals:
    """The same signals as :func:`unit_signals`, causally, for the live path
    (:class:`core.net.live.LiveTracker`), block by block of assembled frames.

    The world acceleration is the take's (:meth:`core.take.Take.unit_acc_world`):
    ``a = R_dev f + g``; unit positions are :func:`unit_positions`.  Without
    a look-ahead a missing sample (or one whose quaternion is missing) is
    held from the unit's last one (zero before any) and flagged not ok —
    the batch path interpolates short gaps instead, so the two agree
    exactly on a lossless stream.  Until a unit other than the pelvis has
    sent an acceleration (a network of pelvis-only units, or protocol 1),
    :meth:`block` returns None: the tracker runs on the pelvis alone, as
    the batch path does on a take stored without unit accelerations
    (:class:`core.net.capture` stores them from that frame on)."""

    def __init__(self, body, calibration=None):
        self.body = body
        self.lever = mounting_levers(body, calibration)
        self._last = np.zeros((N_SEGMENTS, 3))
        self.on = False

    def block(self, q_dev, seg, f, f_ok, q_ok):
        """q_dev (k, 15, 4) device quaternions, seg (k, 15, 4) segment
        orientations, f (k, 15, 3) specific forces (sensor frames, m/s²),
        f_ok / q_ok (k, 15) bool → ``(a, pos, seg, ok)`` (k, 15, …) or None."""
        f_ok = np.asarray(f_ok, bool)
        self.on = self.on or bool(np.delete(f_ok, PELVIS, axis=1).any())
        if not self.on:
            return None
        a = Q.rotate(q_dev, f) + GRAVITY
        ok = f_ok & np.asarray(q_ok, bool) & np.isfinite(a).all(axis=-1)
        a = a.copy()
        for i in range(len(a)):        # hold each unit's last sample (k is a few frames per block)
            a[i] = np.where(ok[i][:, None], a[i], self._last)
            self._last = a[i]
        return a, unit_positions(self.body, seg, self.lever), seg, ok

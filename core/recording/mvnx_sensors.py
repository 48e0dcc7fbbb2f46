"""The sensor data inside an Xsens MVNX file (MVN Analyze / Studio, v4).

Per ``type="normal"`` frame, for the sensors listed under
``<sensors>`` (in that order): ``sensorOrientation`` (4 per sensor,
w, x, y, z, sensor → MVN global frame: Z up, X forward at the reset),
``sensorFreeAcceleration`` (3 per sensor, m/s², global frame, gravity
removed) and ``sensorMagneticField`` (3 per sensor, sensor frame, MVN
normalised units).  The accelerometer of a :class:`UnitRecording` is the
specific force in the sensor frame, so it is rebuilt as
``f = Rᵀ (a_free − g)``, ``g = (0, 0, −9.80665)``.  MVNX has no angular
rate: ``--orientation filter`` cannot be used on it.  Unit ids are the
sensor labels (``Pelvis``, ``T8``, ``RightUpperArm``, ...).  The XML is
read by :func:`core.mocap.mvnx.parse_document`, the reader of the file's
segment data.

Vectorised over frames by :mod:`core.mocap.mvnx_frames` (one numpy
parse per field over all frames, shared with the segment reader): a
malformed frame is one :class:`OrientInputError` naming the file, the frame
(index and time) and what was expected there.
"""

from __future__ import annotations

import os
from operator import methodcaller

import numpy as np

from .. import quat as Q
from ..errors import OrientInputError
from ..mocap import mvnx as M
from ..mocap import mvnx_frames as F
from . import UnitRecording

GRAVITY = np.array([0.0, 0.0, -9.80665])
#: Largest frame index accepted (past 2**53 a frame index read as a float is
#: no longer exact).
MAX_INDEX = 2 ** 53


def _frame_index(path, frames):
    """(N,) int64 ``index`` attribute of every frame (its position when a
    frame has none), strictly increasing."""
    raw = list(map(methodcaller("get", "index"), frames))
    raw = [k if r is None else r for k, r in enumerate(raw)] if None in raw else raw
    v = F.attribute_floats(path, frames, raw, "an integer frame index")
    bad = np.flatnonzero(~(np.abs(v) < MAX_INDEX))
    if len(bad):
        k = int(bad[0])
        raise OrientInputError(path, F.where(frames, k), "an integer frame index", frames[k].get("index"))
    index = v.astype(np.int64)
    bad = np.flatnonzero(np.diff(index) <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        raise OrientInputError(path, F.where(frames, i), f"a frame index after {index[i - 1]}", int(index[i]))
    return index


def read_mvnx_sensors(path) -> list[UnitRecording]:
    """One :class:`UnitRecording` per MVNX sensor."""
    path = os.fspath(path)
    root, subject = M.parse_document(path)
    return sensors_of_document(path, root, subject)


def sensors_of_document(path, root, subject) -> list[UnitRecording]:
    """The units of an MVNX document already parsed by
    :func:`core.mocap.mvnx.parse_document` (``path`` names it in errors).
    The sensor fields are looked up in the namespace of the ``<frame>``
    elements (the MVNX namespace, or none)."""
    path = os.fspath(path)
    sensors_el = M._child(subject, "sensors")
    labels = [s.get("label") for s in M._children(sensors_el, "sensor")] if sensors_el is not None else []
    if not labels:
        raise OrientInputError(path, "<subject>", "a <sensors> list with at least one <sensor label=...>", "none")
    frames, rate = M.normal_frames(subject)
    if not frames:
        raise OrientInputError(path, "<frames>", "frames of type normal", "none")
    if not rate > 0:
        raise OrientInputError(path, "<subject frameRate>", "a frame rate in Hz", subject.get("frameRate"))
    S, N = len(labels), len(frames)
    tag = frames[0].tag
    ns = tag[:tag.index("}") + 1] if tag.startswith("{") else ""
    ori = F.field(path, frames, ns + "sensorOrientation", 4 * S,
                 f"{4 * S} sensorOrientation values ({S} sensors)").reshape(N, S, 4)
    facc = F.field(path, frames, ns + "sensorFreeAcceleration", 3 * S,
                  f"{3 * S} sensorFreeAcceleration values ({S} sensors)").reshape(N, S, 3)
    mag = F.field(path, frames, ns + "sensorMagneticField", 3 * S,
                 f"{3 * S} sensorMagneticField values ({S} sensors)", required=False)
    if mag is not None:
        mag = mag.reshape(N, S, 3)
    index = _frame_index(path, frames)
    q = Q.normalize(ori)
    f_sensor = Q.rotate_inv(q, facc - GRAVITY)
    out = []
    for s, label in enumerate(labels):
        out.append(UnitRecording(
            unit_id=label, path=path, rate=float(rate), index=index.copy(), quat=q[:, s], acc=f_sensor[:, s],
            gyr=None, mag=mag[:, s] if mag is not None else None, mag_unit="MVN normalised units (a.u.)",
            world="MVN global frame (Z up, X forward at the reset)", format="mvnx",
            meta={"configuration": subject.get("configuration"), "mvnx_version": root.get("version")}))
    return out

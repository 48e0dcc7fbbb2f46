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

Vectorised over frames: each field's text of every frame is gathered
(one C-level ``findtext`` per frame) and parsed in one numpy call
(``np.loadtxt``'s C reader, one row per frame, which checks the count of
values per row), so a malformed frame is one
:class:`OrientInputError` naming the file, the frame (index and time) and
what was expected there.
"""

from __future__ import annotations

import os
import warnings
from operator import methodcaller

import numpy as np

from .. import quat as Q
from ..errors import OrientInputError
from ..mocap import mvnx as M
from . import UnitRecording

GRAVITY = np.array([0.0, 0.0, -9.80665])
#: Largest frame index accepted (past 2**53 a frame index read as a float is
#: no longer exact).
MAX_INDEX = 2 ** 53


def _where(frames, k):
    """``frame 37 (time 617 ms)`` for the ``k``-th normal frame (error path)."""
    f = frames[k]
    idx, t = f.get("index"), f.get("time")
    return f"frame {idx if idx is not None else k}" + (f" (time {t} ms)" if t is not None else "")


def _field(path, frames, tag, width, what, required=True):
    """(N, width) float values of the ``<tag>`` child of every frame,
    parsed in one pass (numpy's C reader over the frames' texts); None
    when some frame has no such child and ``required`` is False.  A frame with another count of
    values, a value that is not a number or a non-finite one is an
    :class:`OrientInputError` naming that frame."""
    texts = list(map(methodcaller("findtext", tag), frames))
    if None in texts:
        if not required:
            return None
        k = texts.index(None)
        raise OrientInputError(path, _where(frames, k), f"a <{M._local(tag)}> element ({what})", "missing")
    n = len(texts)
    try:   # numpy's C reader, one row per frame (it checks the count per row)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # "input contained no data": reported below
            v = np.loadtxt(texts, dtype=float, comments=None, ndmin=2)
    except ValueError:
        v = None
    if v is None or v.shape != (n, width):
        # a row count off, or text the C reader refuses (a value that is not a
        # number, values over several lines): per-frame counts, then every value
        counts = np.fromiter(map(len, map(str.split, texts)), np.int64, n)
        bad = np.flatnonzero(counts != width)
        if len(bad):
            k = int(bad[0])
            raise OrientInputError(path, _where(frames, k), what, f"{counts[k]} values")
        try:
            v = np.array(" ".join(texts).split(), dtype=float).reshape(n, width)
        except ValueError:
            for k, t in enumerate(texts):   # error path only: find the frame
                for tok in t.split():
                    try:
                        float(tok)
                    except ValueError:
                        raise OrientInputError(path, _where(frames, k), what,
                                               f"{tok[:20]!r} in <{M._local(tag)}>") from None
            raise
    v = v.reshape(-1)
    bad = np.flatnonzero(~np.isfinite(v))
    if len(bad):
        k = int(bad[0]) // width
        raise OrientInputError(path, _where(frames, k), f"{what}, all finite", texts[k].split()[int(bad[0]) % width])
    return v.reshape(n, width)


def _frame_index(path, frames):
    """(N,) int64 ``index`` attribute of every frame (its position when a
    frame has none), strictly increasing."""
    raw = np.array(list(map(methodcaller("get", "index"), frames)), dtype=object)
    missing = np.equal(raw, None)
    if missing.any():
        raw[missing] = np.flatnonzero(missing)
    try:
        v = raw.astype(float)
    except ValueError:
        for k, r in enumerate(raw):   # error path only: find the frame
            try:
                float(r)
            except ValueError:
                raise OrientInputError(path, _where(frames, k), "an integer frame index", r) from None
        raise
    bad = np.flatnonzero(~(np.abs(v) < MAX_INDEX))
    if len(bad):
        k = int(bad[0])
        raise OrientInputError(path, _where(frames, k), "an integer frame index", frames[k].get("index"))
    index = v.astype(np.int64)
    bad = np.flatnonzero(np.diff(index) <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        raise OrientInputError(path, _where(frames, i), f"a frame index after {index[i - 1]}", int(index[i]))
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
    ori = _field(path, frames, ns + "sensorOrientation", 4 * S,
                 f"{4 * S} sensorOrientation values ({S} sensors)").reshape(N, S, 4)
    facc = _field(path, frames, ns + "sensorFreeAcceleration", 3 * S,
                  f"{3 * S} sensorFreeAcceleration values ({S} sensors)").reshape(N, S, 3)
    mag = _field(path, frames, ns + "sensorMagneticField", 3 * S,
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

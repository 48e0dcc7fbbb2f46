"""Per-frame values of an MVNX document, parsed over all frames at once.

An MVNX ``<frame>`` carries its data as whitespace-separated decimal text
in child elements (``<orientation>``, ``<position>``, ``<footContacts>``,
``<sensorOrientation>``, ...) and its index and time as attributes.  The
readers of the segment data (:mod:`core.mocap.mvnx`) and of the sensor data
(:mod:`core.recording.mvnx_sensors`) both go through :func:`field` and
:func:`attribute_floats`: each field's text of every frame is gathered
(one C-level ``findtext`` per frame) and parsed in one numpy call
(``np.loadtxt``'s C reader, one row per frame, which checks the count of
values per row).  Only when that call refuses the text does a per-frame
pass look for the bad frame, so a malformed frame is one
:class:`OrientInputError` naming the file, the frame (index and time),
what was expected there and what was found.
"""

from __future__ import annotations

import warnings
from operator import methodcaller

import numpy as np

from ..errors import OrientInputError


def where(frames, k):
    """``frame 37 (time 617 ms)`` for the ``k``-th of ``frames`` (the
    ``index`` attribute, or ``k`` without one; the ``time`` attribute, ms)."""
    f = frames[k]
    idx, t = f.get("index"), f.get("time")
    return f"frame {idx if idx is not None else k}" + (f" (time {t} ms)" if t is not None else "")


def _local(tag):
    return tag.rsplit("}", 1)[-1]


def field(path, frames, tag, width, what, required=True):
    """(N, width) float values of the ``<tag>`` child of every frame
    (``tag`` with its namespace, ``{uri}name``), parsed in one pass; None
    when some frame has no such child and ``required`` is False.  A frame
    without it (when required), with another count of values, with a value
    that is not a number or a non-finite one is an :class:`OrientInputError`
    naming that frame; ``what`` says what was expected (e.g. ``"92
    orientation values (23 segments)"``)."""
    texts = list(map(methodcaller("findtext", tag), frames))
    if None in texts:
        if not required:
            return None
        k = texts.index(None)
        raise OrientInputError(path, where(frames, k), f"a <{_local(tag)}> element ({what})", "missing")
    n = len(texts)
    try:   # numpy's C reader, one row per frame (it checks the count per row)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # "input contained no data": reported below
            v = np.loadtxt(texts, dtype=float, comments=None, ndmin=2)
    except ValueError:
        v = None
    if v is None or v.shape != (n, width):
        # a row count off (an empty text is skipped by the C reader), or text
        # it refuses (a value that is not a number, values over several
        # lines): per-frame counts, then every value
        counts = np.fromiter(map(len, map(str.split, texts)), np.int64, n)
        bad = np.flatnonzero(counts != width)
        if len(bad):
            k = int(bad[0])
            raise OrientInputError(path, where(frames, k), what, f"{counts[k]} values")
        try:
            v = np.array(" ".join(texts).split(), dtype=float).reshape(n, width)
        except ValueError:
            for k, t in enumerate(texts):   # error path only: find the frame
                for tok in t.split():
                    try:
                        float(tok)
                    except ValueError:
                        raise OrientInputError(path, where(frames, k), what,
                                               f"{tok[:20]!r} in <{_local(tag)}>") from None
            raise
    v = v.reshape(-1)
    bad = np.flatnonzero(~np.isfinite(v))
    if len(bad):
        k = int(bad[0]) // width
        raise OrientInputError(path, where(frames, k), f"{what}, all finite", texts[k].split()[int(bad[0]) % width])
    return v.reshape(n, width)


def attribute_floats(path, frames, values, what):
    """(N,) float of one text per frame (``values``, e.g. every frame's
    ``index`` attribute), each converted as Python's ``float`` does; a text
    that is not a number or a non-finite one is an :class:`OrientInputError`
    naming that frame (``what``: what was expected)."""
    raw = np.array(values, dtype=object)
    try:
        v = raw.astype(float)
    except (TypeError, ValueError):
        for k, r in enumerate(raw):   # error path only: find the frame
            try:
                float(r)
            except (TypeError, ValueError):
                raise OrientInputError(path, where(frames, k), what, r) from None
        raise
    bad = np.flatnonzero(~np.isfinite(v))
    if len(bad):
        k = int(bad[0])
        raise OrientInputError(path, where(frames, k), what, values[k])
    return v

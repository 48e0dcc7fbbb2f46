"""Real recordings into takes: what ``orient import`` does.

:func:`import_recording` reads the unit files (:mod:`core.recording`), keeps
the units ``PLACEMENT.toml`` places (:mod:`core.placement`), puts them on
one time axis, picks their orientation (the unit's own on-board quaternion
or Orient's device filter, :mod:`core.orientation_filter`, on the raw
samples), builds the body model (``--height`` / ``--body``), calibrates the
sensor mounting from the standing start (:func:`core.calibration.calibrate_standing`)
and returns a :class:`core.take.Take` that carries only the placed segments
(``Take.measured``).  Reference: ``docs/import.md``.

Time: the take's frame ``k`` is the recording's sample ``i0 + k`` (``i0``:
the first sample of any placed unit, t = 0), so the take's time axis is
the recording's; a sample a unit does not have (a gap in its packet
counter, an empty value) is an invalid sample (``valid`` False), bridged
by the take like radio loss.  With ``rate`` different from the recording's,
the take's frames are the recording resampled (slerp / linear) at
``k / rate``; a frame is valid where both neighbouring samples are.
Every placed unit's specific force goes on that frame grid too
(``Take.unit_acc`` / ``unit_acc_valid``: sensor frame, m/s², linear between
neighbours like ``take.acc``, whose pelvis column it is); an unplaced
segment's column is invalid.
"""

from __future__ import annotations

import math
import numbers
import os

import numpy as np

from . import quat as Q
from .body import N_SEGMENTS, SEGMENT_INDEX, SEGMENTS, BodyModel
from .errors import OrientInputError
from .placement import read_placement, segment_of
from .take import PELVIS, RawSamples, Take

ORIENTATIONS = ("onboard", "filter")
#: Default orientation source, measured on the NeuRA walk (docs/import.md).
DEFAULT_ORIENTATION = "onboard"
#: Longest run of missing samples, s, a unit may have (and the longest time
#: between one unit's end and another's start): a longer one is a clock
#: glitch or units of different recordings, not loss.
MAX_GAP_S = 60.0
#: Take rates ``rate`` may ask for, Hz (as ``orient simulate --rate``).
RATE_RANGE_HZ = (1.0, 1000.0)
#: Statures ``height`` may give, m.
HEIGHT_RANGE_M = (0.5, 2.5)


def _real(x):
    """``x`` as a finite float, or None when it is not one (bools refused)."""
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def check_options(*, height=None, calibrate_from=None, rate=None, facing=None, orientation=DEFAULT_ORIENTATION):
    """Refuse an import option out of its range, before any file is read:
    one :class:`OrientInputError` naming the option (``--rate``,
    ``--height``, ``--calibrate-from``, ``--facing``, ``--orientation``).
    ``rate``: take rate, Hz, 1 to 1000 (None: the recording's);
    ``height``: stature, m, 0.5 to 2.5; ``calibrate_from``: ``(start,
    end)`` s with 0 <= start < end, both finite; ``facing``: degrees,
    finite."""
    if orientation not in ORIENTATIONS:
        raise OrientInputError("--orientation", None, " or ".join(ORIENTATIONS), orientation)
    if rate is not None:
        r = _real(rate)
        if r is None or not (RATE_RANGE_HZ[0] <= r <= RATE_RANGE_HZ[1]):
            raise OrientInputError("--rate", None, f"a take rate between {RATE_RANGE_HZ[0]:g} and "
                                   f"{RATE_RANGE_HZ[1]:g} Hz", rate)
    if height is not None:
        h = _real(height)
        if h is None or not (HEIGHT_RANGE_M[0] <= h <= HEIGHT_RANGE_M[1]):
            raise OrientInputError("--height", None, f"the performer's stature in metres ({HEIGHT_RANGE_M[0]:g} "
                                   f"to {HEIGHT_RANGE_M[1]:g})", height)
    if calibrate_from is not None:
        try:
            start, end = (_real(v) for v in calibrate_from)
        except (TypeError, ValueError):
            start = end = None
        if start is None or end is None or not (0.0 <= start < end):
            raise OrientInputError("--calibrate-from", None, "a standing window (START, END) in seconds with "
                                   "0 <= START < END", calibrate_from)
    if facing is not None and _real(facing) is None:
        raise OrientInputError("--facing", None, "a direction in degrees", facing)


def placed_units(units, placement, placement_path="PLACEMENT.toml"):
    """``{segment index: UnitRecording}`` for the units the placement lists
    (others are ignored).  A placed unit id no file has is an error."""
    out = {}
    found = set()
    for u in units:
        seg = segment_of(placement, u.unit_id)
        if seg is None:
            continue
        out[SEGMENT_INDEX[seg]] = u
        found.add(u.unit_id.upper())
    absent = [k for k in placement if k.strip().upper() not in found]
    if absent:
        have = ", ".join(sorted(u.unit_id for u in units)) or "none"
        raise OrientInputError(placement_path, f"unit {absent[0]}", f"a unit of the recording ({have})", "not found")
    if not out:
        raise OrientInputError(placement_path, None, "at least one unit of the recording placed on a segment", "none")
    return out


def _grid(units, placed):
    rates = {u.rate for u in placed.values()}
    if len(rates) != 1:
        raise OrientInputError(next(iter(placed.values())).path, None, "units recorded at one rate",
                               ", ".join(f"{u.unit_id} {u.rate:.9g} Hz" for u in placed.values()))
    rate = rates.pop()
    for u in placed.values():   # a glitched clock would size the grid past any memory
        step = np.diff(u.index)
        j = int(np.argmax(step)) if len(step) else 0
        if len(step) and step[j] > MAX_GAP_S * rate:
            raise OrientInputError(u.path, f"sample {j + 2}", f"samples on one clock with gaps under "
                                   f"{MAX_GAP_S:g} s", f"a jump of {step[j] / rate:.6g} s")
    first = max(placed.values(), key=lambda u: int(u.index[0]))
    last = min(placed.values(), key=lambda u: int(u.index[-1]))
    if int(first.index[0]) - int(last.index[-1]) > MAX_GAP_S * rate:
        raise OrientInputError(first.path, None, f"units of one recording (sharing a clock with "
                               f"{last.unit_id}, which ends {(int(first.index[0]) - int(last.index[-1])) / rate:.6g} s "
                               f"before {first.unit_id} starts)")
    i0 = min(int(u.index[0]) for u in placed.values())
    i1 = max(int(u.index[-1]) for u in placed.values())
    return rate, i0, i1 - i0 + 1


def _fill(placed, i0, n, attr, k):
    """(n, 15, k) NaN-filled array of one quantity on the recording grid."""
    a = np.full((n, N_SEGMENTS, k), np.nan)
    for s, u in placed.items():
        v = getattr(u, attr)
        if v is not None:
            a[u.index - i0, s] = v
    return a


def _resample(times_src, q, acc, ok, times):
    """Recording-rate quaternions (M, 15, 4), specific force (M, 15, 3) and
    validity (M, 15) at ``times`` (slerp / linear between neighbours)."""
    m = len(times_src)
    j = np.clip(np.searchsorted(times_src, times, side="right") - 1, 0, m - 1)
    j1 = np.minimum(j + 1, m - 1)
    span = np.maximum(times_src[j1] - times_src[j], 1e-12)
    t = np.clip((times - times_src[j]) / span, 0.0, 1.0)
    qa, qb = q[j], q[j1]
    tt = np.broadcast_to(t[:, None], qa.shape[:2])
    qo = Q.slerp(qa, qb, tt)
    ao = (1.0 - t)[:, None, None] * acc[j] + t[:, None, None] * acc[j1]
    exact = t < 1e-9
    okk = ok[j] & (ok[j1] | exact[:, None])
    return qo, ao, okk


def make_body(height=None, body_path=None):
    """The performer's body: ``--body BODY.toml`` (measured segment lengths,
    :mod:`core.body_dimensions`) or the built-in body scaled to ``height``
    (m; default 1.75)."""
    from . import body_dimensions

    if body_path is not None:
        return body_dimensions.read_body_toml(body_path, height)
    check_options(height=height)
    return BodyModel.builtin(height=1.75 if height is None else float(height))


def measured_points_body(body, measured):
    """``body`` with only the contact candidates fixed to measured segments
    (an unmeasured segment's points would follow a rest pose, not the
    performer)."""
    keep = np.asarray(measured, bool)[body.point_segment]
    return BodyModel(body.offsets, body.rest_quat, [n for n, k in zip(body.point_names, keep) if k],
                     body.point_segment[keep], body.point_local[keep], body.end_local, body.name)


def import_recording(paths, placement_path, *, height=None, body_path=None, orientation=DEFAULT_ORIENTATION,
                     calibrate_from=None, rate=None, calibrate=True, facing=None,
                     align_units=True):
    """Read a real recording into a :class:`Take` (see the module
    docstring).  ``calibrate_from``: ``(start, end)`` s of the standing
    window, or None to find it.  ``facing``: the direction the performer
    faces while standing, degrees counter-clockwise from the recording
    world's +X, or None to take it from the first steps.
    ``align_units``: with on-board orientations, first rotate each leg
    unit's quaternions into the pelvis unit's world, by the heading offset
    its first steps show (:func:`core.unit_headings.align_leg_units`; not
    with ``orientation="filter"``, where it was measured to lose).
    ``calibrate=False`` leaves identity mounts (for callers that calibrate
    otherwise).  ``paths``: the recording files (one path alone is one file).  Options out of range are refused before any file is read
    (:func:`check_options`)."""
    from .calibration import calibrate_standing
    from .recording import read_units

    check_options(height=height, calibrate_from=calibrate_from, rate=rate, facing=facing, orientation=orientation)
    if isinstance(paths, (str, bytes, os.PathLike)):   # one file, not its characters
        paths = [paths]
    paths = list(paths)
    if not paths:
        raise OrientInputError("FILE", None, "at least one recording file", "none")
    placement = read_placement(placement_path)
    units = read_units(paths)
    placed = placed_units(units, placement, placement_path)
    if PELVIS not in placed:
        raise OrientInputError(placement_path, None, "a unit on the pelvis (the tracker needs its accelerometer)",
                               ", ".join(SEGMENTS[s] for s in sorted(placed)))
    rec_rate, i0, n = _grid(units, placed)
    measured = np.zeros(N_SEGMENTS, bool)
    measured[list(placed)] = True
    acc = _fill(placed, i0, n, "acc", 3)
    gyr = _fill(placed, i0, n, "gyr", 3)
    mag = _fill(placed, i0, n, "mag", 3)
    if orientation == "onboard":
        lacking = [u for u in placed.values() if u.quat is None]
        if lacking:
            raise OrientInputError(lacking[0].path, None, "on-board quaternions (or use --orientation filter)",
                                   "no quaternion columns")
        q = _fill(placed, i0, n, "quat", 4)
    else:
        from .orientation_filter import run_filter

        lacking = [u for u in placed.values() if u.gyr is None or u.acc is None]
        if lacking:
            raise OrientInputError(lacking[0].path, None, "gyroscope and accelerometer samples for "
                                   "--orientation filter (or use --orientation onboard)", "none")
        cols = list(placed)
        q = np.full((n, N_SEGMENTS, 4), np.nan)
        q[:, cols] = run_filter(gyr[:, cols], acc[:, cols], mag[:, cols], rec_rate)
        got = np.isfinite(gyr[:, cols]).all(axis=-1)
        q[:, cols] = np.where(got[..., None], q[:, cols], np.nan)
    ok = np.isfinite(q).all(axis=-1) & (np.abs(q).sum(axis=-1) > 0.5) & measured[None]
    q = np.where(ok[..., None], Q.normalize(np.where(ok[..., None], q, 1.0)), Q.IDENTITY)
    acc_ok = np.isfinite(acc).all(axis=-1)
    times_src = np.arange(n) / rec_rate
    take_rate = rec_rate if rate is None else float(rate)
    acc0 = np.where(acc_ok[..., None], acc, 0.0)
    if abs(take_rate - rec_rate) > 1e-9 * rec_rate:
        times = np.arange(int(np.floor(times_src[-1] * take_rate + 1e-9)) + 1) / take_rate
        q_t, a_t, ok_t = _resample(times_src, q, acc0, ok, times)
        _, _, acc_ok_t = _resample(times_src, q, acc0, acc_ok, times)
    else:
        q_t, a_t, ok_t, acc_ok_t = q, acc0, ok, acc_ok
    # held samples where invalid (as on the wire)
    from .take import hold_last_valid

    q_t = hold_last_valid(q_t, ok_t, Q.IDENTITY)
    full_body = make_body(height, body_path)
    body = measured_points_body(full_body, measured)
    raw = None
    if any(u.gyr is not None for u in placed.values()):
        raw_ok = np.isfinite(gyr).all(-1) & np.isfinite(acc).all(-1) & measured[None]
        raw = RawSamples(rate=rec_rate, times=times_src, gyr=np.nan_to_num(gyr), acc=np.nan_to_num(acc),
                         mag=np.nan_to_num(mag), valid=raw_ok)
    first = next(iter(placed.values()))
    header = {
        "source": f"import:{first.format}:{os.path.commonpath([os.path.abspath(u.path) for u in placed.values()])}",
        "files": sorted({os.path.basename(u.path) for u in placed.values()}),
        "format": first.format,
        "recording_rate_hz": rec_rate,
        "recording_first_sample": int(i0),
        "orientation": orientation,
        "units": {SEGMENTS[s]: u.unit_id for s, u in sorted(placed.items())},
        "world": first.world if orientation == "onboard" else "Orient device filter: Z up, X magnetic north",
        "raw_mag_unit": first.mag_unit,
        "ignored_units": sorted(u.unit_id for u in units if segment_of(placement, u.unit_id) is None),
        "body_source": os.fspath(body_path) if body_path is not None else f"builtin, height {full_body.height():.3f} m",
    }
    # every unit's specific force on the take's frames (sensor frame, m/s²;
    # zero where invalid); the pelvis column is ``take.acc``
    acc_valid_t = acc_ok_t & ok_t & measured[None]
    take = Take(rate=take_rate, frame_index=np.arange(len(q_t)), quat=q_t, valid=ok_t, acc=a_t[:, PELVIS],
                acc_valid=acc_valid_t[:, PELVIS], body=body, header=header, raw=raw,
                measured=measured, unit_acc=a_t, unit_acc_valid=acc_valid_t)
    if calibrate:
        src = os.fspath(paths[0]) if len(paths) == 1 else "recording"
        from .calibration import heading_from_facing

        heading = None if facing is None else heading_from_facing(body, np.radians(float(facing)))
        if align_units and orientation == "onboard":
            from .calibration import find_still_window
            from .unit_headings import align_leg_units

            window = calibrate_from if calibrate_from is not None else find_still_window(take, source=src)
            align_leg_units(take, window)
        calibrate_standing(take, window=calibrate_from, heading=heading, source=src)
    return take

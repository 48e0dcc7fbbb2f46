"""Orient's generic unit CSV: one file per unit, for any other system.

Format (``docs/import.md``)::

    # optional comment lines start with '#'
    time,qw,qx,qy,qz,ax,ay,az,gx,gy,gz,mx,my,mz
    0.00,0.7071,0,0,0.7071,0.01,-0.02,9.81,0.001,0.0,0.002,22.1,0.3,-40.2
    ...

* ``time``: seconds on a clock every unit of the recording shares (any
  origin); samples at a constant rate, which is the median time step.  A
  skipped time step is a missing sample.
* ``qw, qx, qy, qz``: orientation, sensor → world (Z up, right-handed).
* ``ax, ay, az``: accelerometer, specific force in the sensor frame, m/s²
  (+9.81 along the sensor's up axis at rest).
* optional ``gx, gy, gz`` (rad/s, sensor frame) and ``mx, my, mz``
  (sensor frame, any unit, µT preferred).

Columns may come in any order; others are ignored.  The quaternion may be
left out when the gyroscope and magnetometer are given (``--orientation
filter`` then computes it).  An empty value is a missing sample (NaN).
The unit id is the file stem.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import OrientInputError
from . import UnitRecording, parse_rows

GROUPS = {
    "quat": ("qw", "qx", "qy", "qz"),
    "acc": ("ax", "ay", "az"),
    "gyr": ("gx", "gy", "gz"),
    "mag": ("mx", "my", "mz"),
}
HEADER = "time," + ",".join(c for g in GROUPS.values() for c in g)


def read_unit_csv(path) -> UnitRecording:
    """Read one generic unit CSV (see the module docstring)."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().lstrip("\ufeff").splitlines()
    except UnicodeDecodeError as exc:
        raise OrientInputError(path, f"byte {exc.start}", "UTF-8 text (a unit CSV)") from None
    k = 0
    while k < len(lines) and (not lines[k].strip() or lines[k].lstrip().startswith("#")):
        k += 1
    if k >= len(lines):
        raise OrientInputError(path, None, f"a header line ({HEADER})", "end of file")
    names = [c.strip().lower() for c in lines[k].split(",")]
    col = {n: i for i, n in enumerate(names)}
    hl = k + 1
    if "time" not in col:
        raise OrientInputError(path, f"line {hl}", f"a 'time' column (header {HEADER})", lines[k][:40])
    has = {g: all(c in col for c in cols) for g, cols in GROUPS.items()}
    for g, cols in GROUPS.items():
        part = [c for c in cols if c in col]
        if part and not has[g]:
            raise OrientInputError(path, f"line {hl}", f"all of {', '.join(cols)}", ", ".join(part))
    if not has["acc"]:
        raise OrientInputError(path, f"line {hl}", "accelerometer columns ax, ay, az", lines[k][:40])
    if not (has["quat"] or (has["gyr"] and has["mag"])):
        raise OrientInputError(path, f"line {hl}", "quaternion columns qw, qx, qy, qz (or gyroscope and "
                               "magnetometer columns to filter)", lines[k][:40])
    rows = parse_rows(path, "\n".join(lines[k + 1:]), hl + 1, len(names), comment="#",
                      expect={col["time"]: "a time in seconds"})
    data = rows.data
    if len(data) < 2:
        raise OrientInputError(path, f"line {hl + 1}", "at least two sample lines", f"{len(data)}")
    t = data[:, col["time"]]
    bad = np.flatnonzero(~np.isfinite(t))
    if len(bad):
        raise OrientInputError(path, f"line {rows.line(int(bad[0]))}", "a time in seconds",
                               rows.text(int(bad[0])).split(",")[col["time"]])
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        raise OrientInputError(path, f"line {rows.line(i)}", f"a time after {t[i - 1]:g} s", f"{t[i]:g}")
    rate = 1.0 / float(np.median(dt))
    index = np.rint(t * rate).astype(np.int64)
    bad = np.flatnonzero(np.diff(index) <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        raise OrientInputError(path, f"line {rows.line(i)}",
                               f"samples at a constant rate ({rate:.4g} Hz, the median time step)",
                               f"time {t[i]:g} s only {1e3 * dt[i - 1]:.3g} ms after the previous sample")

    def group(g):
        return data[:, [col[c] for c in GROUPS[g]]] if has[g] else None

    stem = os.path.splitext(os.path.basename(path))[0]
    return UnitRecording(unit_id=stem, path=path, rate=float(f"{rate:.6g}"), index=index, quat=group("quat"),
                         acc=group("acc"), gyr=group("gyr"), mag=group("mag"), mag_unit="as recorded (µT preferred)",
                         world="Z up (as the CSV's quaternions)", format="csv",
                         meta={"time_origin_s": float(t[0])})


def write_unit_csv(path, times, quat=None, acc=None, gyr=None, mag=None):
    """Write one unit in the generic CSV format (for tests and converters):
    times (M,) s, quat (M, 4) w-first, acc/gyr/mag (M, 3); NaN → empty.
    Values are written exactly (shortest round-trip decimal), so a clock of
    any origin (e.g. Unix time) keeps its sample steps.  Vectorised: every
    value formatted in one ``map(repr, ...)``, rows joined by C-level
    ``map``/``zip``, no Python loop over samples."""
    cols, names = [np.asarray(times, float)[:, None]], ["time"]
    for g, a in (("quat", quat), ("acc", acc), ("gyr", gyr), ("mag", mag)):
        if a is not None:
            cols.append(np.asarray(a, float).reshape(len(times), -1))
            names += GROUPS[g]
    data = np.hstack(cols)
    flat = data.ravel()
    cells = np.array(list(map(repr, flat.tolist())) + [""], dtype=object)[:-1]  # object: no fixed width
    cells[~np.isfinite(flat)] = ""                                              # NaN / inf: an empty value
    rows = map(",".join, zip(*[iter(cells.tolist())] * data.shape[1]))
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(names) + "\n")
        if len(data):
            fh.write("\n".join(rows) + "\n")

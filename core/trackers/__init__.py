"""Position trackers: posture + pelvis acceleration → pelvis world path.

The four trackers of Young 2010 (Sections 4.2–4.3, 5) and Orient's default:

======== ============================================ =====================
name     what                                         module
======== ============================================ =====================
int      double integration of the pelvis acceleration :mod:`.integrate`
lp       lowest point algorithm (Listing 1)            :mod:`.lowest_point`
ict      idealised contact tracker (Eq. 1, true vel.)  :mod:`.ict`
ctkf     contact tracking Kalman filter (Sec. 4.3)     :mod:`.ctkf`
contact  bias states, position locks, PDA, floors,     :mod:`.contact`
         lock-out recovery, RTS smoother
body     ``contact`` on every unit's accelerometer:     :mod:`.body`
         virtual centre, per-point contact evidence
         (default, :data:`DEFAULT_TRACKER`)
======== ============================================ =====================

The ``contact`` tracker's offline (batch-only) opt-ins, functions of a
tracker: :mod:`.offline` (the backward pass, two-pass re-labelling) and
:mod:`.fixed_label` (the fixed-label smoother).  Docs:
``docs/trackers.md``, ``docs/contact-tracker.md``.

Interface (:mod:`.base`): ``make_tracker(name, body, rate, **params)``;
``tracker.step(posture (P,3), acc_world (3,), dt, valid=True) → StepResult``;
``tracker.run(posture (N,P,3), acc_world (N,3), dt, truth_vel=None) →
TrackResult``; :func:`track_take` for a :class:`core.take.Take`.
"""

from __future__ import annotations

import numpy as np

from ..errors import OrientInputError
from .base import StepResult, Tracker, TrackResult, candidate_velocities
from .body import BodyTracker
from .contact import ContactTracker
from .ctkf import CTKFTracker
from .ict import IdealContactTracker
from .integrate import IntTracker
from .lowest_point import LowestPointTracker

#: name → tracker class.
TRACKERS = {
    "int": IntTracker,
    "lp": LowestPointTracker,
    "ict": IdealContactTracker,
    "ctkf": CTKFTracker,
    "contact": ContactTracker,
    "body": BodyTracker,
}
DEFAULT_TRACKER = "body"

__all__ = ["TRACKERS", "DEFAULT_TRACKER", "make_tracker", "track_take", "start_state", "Tracker",
           "StepResult", "TrackResult", "candidate_velocities", "parse_tracker_params",
           "tracker_parameters", "check_tracker_params"]


def parse_tracker_params(items, option="--tracker-param") -> dict:
    """``["NAME=VALUE", ...]`` (the command lines' ``--tracker-param``) →
    ``{name: value}``; a value reads as int, then float, then true/false/none
    (``None``: an option off), else stays text.  An item without ``=`` is an ``OrientInputError``."""
    params = {}
    for item in items or []:
        k, sep, v = str(item).partition("=")
        if not sep or not k.strip():
            raise OrientInputError(option, None, "NAME=VALUE", item)
        params[k.strip()] = _param_value(v.strip())
    return params


def _param_value(text):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return {"true": True, "false": False, "none": None}.get(text.lower(), text)


#: Parameters a command line cannot set: the take sets them (its start).
_SET_BY_TAKE = ("start_pos", "start_vel", "measured")


def tracker_parameters(name) -> dict:
    """``{parameter: default}`` of a tracker's constructor — its own and its
    bases' as far as they are forwarded (``**kw``) — without ``body``,
    ``rate`` and the start state the take sets.  A tracker with a parameter
    dataclass (``Params``, e.g. :class:`.contact.ContactParams`) lists its
    fields, except those the tracker says it does not offer
    (``not_offered``)."""
    import dataclasses
    import inspect

    out = {}
    cls = TRACKERS[str(name).lower()]
    skip = set(getattr(cls, "not_offered", ()))
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        forwards = init is None
        if init is not None:
            for p in inspect.signature(init).parameters.values():
                if p.kind == p.VAR_KEYWORD:
                    forwards = True
                elif (p.name not in ("self", "body", "rate") + _SET_BY_TAKE and p.kind != p.VAR_POSITIONAL
                      and p.name not in skip):
                    out.setdefault(p.name, p.default)
        if dataclasses.is_dataclass(klass.__dict__.get("Params")):   # after the class's own: those win
            for f in dataclasses.fields(klass.Params):
                if f.name not in skip:
                    out.setdefault(f.name, f.default)
        if not forwards:
            break
    return out


def check_tracker_params(name, params, option="--tracker-param") -> dict:
    """The command line's tracker parameters, checked before any take is
    read: an unknown tracker or parameter name, a boolean parameter given
    anything but true/false/1/0, or a value the tracker refuses is one
    ``OrientInputError`` naming it.  Returns the parameters with booleans
    as ``bool``."""
    from ..body import BodyModel

    key = str(name).lower()
    if key not in TRACKERS:
        raise OrientInputError("--tracker", None, "one of " + ", ".join(TRACKERS), name)
    known = tracker_parameters(key)
    out = {}
    for k, v in params.items():
        if k not in known:
            raise OrientInputError(option, None, f"a parameter of the {key} tracker ({', '.join(known)})", k)
        if isinstance(known[k], bool):
            if v not in (True, False, 0, 1):
                raise OrientInputError(option, k, "true or false", v)
            v = bool(v)
        out[k] = v
    for k, v in out.items():
        try:
            TRACKERS[key](BodyModel.builtin(), 64.0, **{k: v})
        except (TypeError, ValueError) as exc:
            raise OrientInputError(option, k, f"a value the {key} tracker accepts ({exc})", v) from None
    return out


def make_tracker(name, body, rate, **params) -> Tracker:
    """A tracker by registry name (see :data:`TRACKERS`); ``params`` are the
    tracker's own (documented in its module) plus ``start_pos``/``start_vel``."""
    key = str(name).lower()
    if key not in TRACKERS:
        raise OrientInputError("--tracker", None, "one of " + ", ".join(TRACKERS), name)
    return TRACKERS[key](body, rate, **params)


def start_state(take):
    """(start_pos (3,), start_vel (3,) or None) for a take.

    Position: the truth start if the take has truth, else the header's
    ``start_pos`` (default the origin).  Velocity: the true start velocity
    when there is truth (used by Int only, see :func:`track_take`)."""
    if take.truth is not None and len(take.truth.pelvis_pos):
        return np.asarray(take.truth.pelvis_pos[0], float), np.asarray(take.truth.pelvis_vel[0], float)
    sp = take.header.get("start_pos", (0.0, 0.0, 0.0)) if take.header else (0.0, 0.0, 0.0)
    try:
        sp = np.asarray(sp, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise OrientInputError("take header", "start_pos", "3 numbers (metres)", sp) from None
    return sp, None


def _unit_kw(grid) -> dict:
    """The per-unit inputs of a tracker that uses them (``uses_units``) from
    the take on its frame grid (:meth:`core.take.Take.on_frame_grid`): {}
    when the take has no per-unit accelerations."""
    from .body_inputs import has_unit_acc, tracker_unit_kw, unit_signals

    if not has_unit_acc(grid):
        return {}
    return tracker_unit_kw(*unit_signals(grid))


def track_take(take, tracker=DEFAULT_TRACKER, smooth=False, **params) -> TrackResult:
    """Run a tracker over a :class:`core.take.Take`.

    Uses ``take.posture()`` (N, P, 3), ``take.pelvis_acc_world()`` (N, 3),
    ``dt = 1 / take.rate`` and the frames' validity: dropouts of at most
    :data:`core.take.MAX_BRIDGED_GAP` s are interpolated by the take
    (:meth:`core.take.Take.segment_quat`, ``pelvis_acc_world``) and used as
    measurements; a frame whose pelvis unit — accelerometer or quaternion —
    is missing for longer is predicted, not measured (other devices' longer
    dropouts are held quaternions, used as they are).  Frames missing from
    the take altogether get rows of their own (every device invalid,
    :meth:`core.take.Take.on_frame_grid`), so they are bridged the same way
    and the trackers see a constant dt; the result has one row per frame of
    the take.
    The first position is the truth start when present, else
    ``take.header["start_pos"]`` (default 0).  The integrating trackers —
    Int, CTKF and ``contact`` — get the true initial velocity when there is
    truth: a real take starts at rest after the T-pose, where the velocity
    is known (zero), while the evaluation clips start in mid-stride (Int
    cannot work without it, and the CTKF started at rest on a moving body
    locks onto the points beside the pelvis, whose candidate velocity is
    ≈ 0, and never leaves them).  ``contact`` then starts with a 0.1 m/s
    velocity uncertainty (``sigma_vel0``), otherwise at rest with 1 m/s.  ICT needs ``take.truth`` and refuses a take
    without it.  ``smooth=True`` applies the ``contact`` tracker's offline
    RTS smoother.
    """
    name = tracker.name if isinstance(tracker, Tracker) else str(tracker).lower()
    if name not in TRACKERS:
        raise OrientInputError("--tracker", None, "one of " + ", ".join(TRACKERS), tracker)
    start_pos, start_vel = start_state(take)
    truth_vel = None
    cls = TRACKERS[name]
    if cls.needs_truth:
        if take.truth is None or take.truth.pelvis_vel is None:
            src = take.header.get("path", "<take>") if take.header else "<take>"
            raise OrientInputError(src, None, "a simulated take with truth (ICT uses the true pelvis "
                                   "velocity; use --tracker contact or ctkf for recorded takes)",
                                   "no truth in the take")
        truth_vel = np.asarray(take.truth.pelvis_vel, dtype=float)
    params = dict(params)
    params.setdefault("start_pos", start_pos)
    if getattr(cls, "uses_units", False) and getattr(take, "measured", None) is not None:
        params.setdefault("measured", take.measured)     # segments without a unit leave the body tracker's centre
    if name in ("int", "ctkf", "contact", "body") and start_vel is not None:
        params.setdefault("start_vel", start_vel)
        if name in ("contact", "body"):
            params.setdefault("sigma_vel0", 0.1)
    trk = tracker if isinstance(tracker, Tracker) else cls(take.body, take.rate, **params)
    if isinstance(tracker, Tracker):
        trk.reset(start_pos=params["start_pos"], start_vel=params.get("start_vel"))
    if smooth and name not in ("contact", "body"):
        raise OrientInputError("--smooth", None, "the contact or body tracker (the ones with a smoother)", name)
    # frames missing from the take (no device heard) get rows of their own —
    # every device invalid — so the trackers see a constant dt and short
    # gaps are bridged like any other dropout; the result maps back
    fi = np.asarray(take.frame_index, np.int64)
    if len(fi) > 1 and np.any(np.diff(fi) <= 0):
        raise OrientInputError(take.header.get("path", "<take>") if take.header else "<take>", None,
                               "strictly increasing frame indices", "a repeated or decreasing index")
    grid, rows = take.on_frame_grid()
    posture, acc, valid = grid.tracker_inputs()
    if rows is not None and truth_vel is not None:
        truth_vel = truth_vel[np.searchsorted(rows, np.arange(rows[-1] + 1), side="right") - 1]
    kw = {"smooth": True} if smooth else {}
    if getattr(cls, "uses_units", False):
        kw.update(_unit_kw(grid))
    res = trk.run(posture, acc, 1.0 / take.rate, truth_vel=truth_vel, valid=valid, **kw)
    if rows is not None:
        m = grid.n_frames
        res = TrackResult(res.pos[rows], None if res.contact_prob is None else res.contact_prob[rows],
                          res.anchor[rows], {k: (v[rows] if isinstance(v, np.ndarray) and len(v) == m else v)
                                             for k, v in res.info.items()})
    return res

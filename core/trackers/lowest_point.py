"""LP: the lowest point algorithm, Young 2010 Listing 1 (Section 4.2.1).

Every frame the lowest point of the body becomes the anchor if it is lower
than the current anchor.  At a transition the anchor's absolute position is
moved by the difference of the old and new anchors' relative positions and
its height locked to the floor; the root (pelvis) follows from the anchor::

    if lowest != anchor:
        aPos += lowest.pos − anchor.pos
        aPos.height = floor
        anchor = lowest
    rootPosition = aPos − anchor.pos

Heights are compared in the pelvis-relative posture (the same root for all
points, so this is the same order as world heights).  At the first frame the
anchor is the lowest point and ``aPos = start_pos + p_anchor`` — the floor
level is that initial anchor height unless ``floor`` (m, world Z) is given.
"""

from __future__ import annotations

import numpy as np

from .base import StepResult, Tracker, TrackResult, _check_arrays


class LowestPointTracker(Tracker):
    """Listing 1 exactly.  Parameter ``floor`` (m): the floor height the
    anchor is locked to at transitions; ``None`` = the initial anchor's height."""

    name = "lp"

    def __init__(self, body, rate, floor=None, **kw):
        self.floor = None if floor is None else float(floor)
        super().__init__(body, rate, **kw)

    def _reset(self):
        self._anchor = -1
        self._apos = None
        self._floor = self.floor

    def _step(self, posture, acc_world, dt, valid):
        p = posture
        if self._anchor < 0:
            self._anchor = int(np.argmin(p[:, 2]))
            self._apos = self.start_pos + p[self._anchor]
            if self._floor is None:
                self._floor = float(self._apos[2])
        else:
            lowest = self._anchor
            low_h = p[lowest, 2]
            for j in range(p.shape[0]):  # Listing 1: strict '<', first wins
                if p[j, 2] < low_h:
                    lowest, low_h = j, p[j, 2]
            if lowest != self._anchor:
                self._apos = self._apos + (p[lowest] - p[self._anchor])
                self._apos[2] = self._floor
                self._anchor = lowest
        return StepResult(self._apos - p[self._anchor], None, self._anchor)

    def run(self, posture, acc_world, dt=None, truth_vel=None, valid=None) -> TrackResult:
        """Vectorised Listing 1.

        The listing's anchor is always the lowest point (a strictly lower
        point replaces it), except on exact height ties where the current
        anchor is kept; ties fall back to the streaming loop.
        """
        p, _ = _check_arrays(posture, acc_world, self.n_points)
        n = p.shape[0]
        if n == 0:
            return TrackResult(np.zeros((0, 3)), None, np.zeros(0, np.int64), {})
        z = p[:, :, 2]
        zmin = z.min(axis=1)
        if np.any(np.sum(z == zmin[:, None], axis=1) > 1):
            return super().run(p, acc_world, dt, truth_vel, valid)
        self.reset()
        anchor = np.argmin(z, axis=1)
        idx = np.arange(n)
        switch = np.zeros(n, bool)
        switch[1:] = anchor[1:] != anchor[:-1]
        inc = np.zeros((n, 3))
        ks = idx[switch]
        inc[ks] = p[ks, anchor[ks]] - p[ks, anchor[ks - 1]]
        inc[0] = self.start_pos + p[0, anchor[0]]
        apos = np.cumsum(inc, axis=0)
        floor = float(apos[0, 2]) if self.floor is None else self.floor
        after = np.cumsum(switch) > 0
        apos[after, 2] = floor
        pos = apos - p[idx, anchor]
        self._anchor, self._apos, self._floor, self.k = int(anchor[-1]), apos[-1].copy(), floor, n
        return TrackResult(pos, None, anchor.astype(np.int64), {"floor": floor})

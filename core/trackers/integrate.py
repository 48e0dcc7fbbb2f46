"""Int: double integration of the pelvis acceleration (Young 2010, Section 5).

The baseline the paper shows to be "a hopeless endeavour" on its own
(Section 4): any residual acceleration error (gravity leaked through a tilt
error of 1 mrad is ≈ 0.01 m/s²) grows quadratically in position.

Integration is trapezoidal in both stages::

    v_k = v_{k−1} + (a_{k−1} + a_k) dt / 2
    x_k = x_{k−1} + (v_{k−1} + v_k) dt / 2

with ``x_0 = start_pos`` (m) and ``v_0 = start_vel`` (m/s).  Double
integration needs an initial velocity; :func:`core.trackers.track_take`
gives Int the true one when the take has truth (as the paper's simulation
does), otherwise it starts at rest.
"""

from __future__ import annotations

import numpy as np

from .base import StepResult, Tracker, TrackResult, _check_arrays


class IntTracker(Tracker):
    """Double integration; no contacts, no anchor (``anchor`` is −1)."""

    name = "int"

    def _reset(self):
        self._x = self.start_pos.copy()
        self._v = self.start_vel.copy()
        self._a = None

    def _step(self, posture, acc_world, dt, valid):
        a = np.asarray(acc_world, dtype=float).reshape(3)
        if self._a is not None:
            v_new = self._v + (self._a + a) * (0.5 * dt)
            self._x = self._x + (self._v + v_new) * (0.5 * dt)
            self._v = v_new
        self._a = a
        return StepResult(self._x.copy(), None, -1)

    def run(self, posture, acc_world, dt=None, truth_vel=None, valid=None) -> TrackResult:
        """Vectorised: two cumulative sums (same sums, same order as ``step``)."""
        posture, acc = _check_arrays(posture, acc_world, self.n_points, valid, self.dt)
        dt = self.dt if dt is None else float(dt)
        n = acc.shape[0]
        self.reset()
        if n == 0:
            return TrackResult(np.zeros((0, 3)), None, np.zeros(0, np.int64), {"vel": np.zeros((0, 3))})
        dv = np.empty((n, 3))
        dv[0] = self.start_vel
        dv[1:] = (acc[:-1] + acc[1:]) * (0.5 * dt)
        v = np.cumsum(dv, axis=0)
        dx = np.empty((n, 3))
        dx[0] = self.start_pos
        dx[1:] = (v[:-1] + v[1:]) * (0.5 * dt)
        x = np.cumsum(dx, axis=0)
        # leave the streaming state where step() would have it
        self._x, self._v, self._a, self.k = x[-1].copy(), v[-1].copy(), acc[-1].copy(), n
        return TrackResult(x, None, np.full(n, -1, np.int64), {"vel": v})

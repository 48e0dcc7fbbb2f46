"""ICT: the idealised contact tracker (Young 2010, Sections 4.3 and 5).

The anchor is chosen by Equation 1 with the *true* pelvis velocity::

    j(k) = argmin_j ‖v̂(k) − v_j(k)‖,   v_j(k) = −(p_j(k) − p_j(k−1)) / dt

and the pelvis moves with the chosen anchor (the root follows the anchor,
as in Listing 1, which is ``x_k = x_{k−1} + v_j(k) dt``).  ``v_j`` is the
mean velocity over ``[t_{k−1}, t_k]``, so ``v̂`` is the true velocity at
the middle of that interval, ``(v_true(k−1) + v_true(k)) / 2``.

Simulation only: it needs :attr:`core.take.Truth.pelvis_vel`.  It is not an
upper bound (the model's points are not the true contact points, and in
flight it follows whichever point is slowest).
"""

from __future__ import annotations

import numpy as np

from .base import StepResult, Tracker, TrackResult, _check_arrays, candidate_velocities


class IdealContactTracker(Tracker):
    name = "ict"
    needs_truth = True

    def _reset(self):
        self._x = self.start_pos.copy()
        self._p = None
        self._vt = None

    def _step(self, posture, acc_world, dt, valid, truth_vel=None):
        if truth_vel is None:
            raise ValueError("ICT needs the true pelvis velocity every frame (truth_vel=...)")
        vt = np.asarray(truth_vel, dtype=float).reshape(3)
        anchor = -1
        if self._p is not None:
            vj = -(posture - self._p) / dt
            ref = 0.5 * (self._vt + vt)
            anchor = int(np.argmin(np.sum((vj - ref) ** 2, axis=1)))
            self._x = self._x + vj[anchor] * dt
        self._p = posture.copy()
        self._vt = vt
        return StepResult(self._x.copy(), None, anchor)

    def run(self, posture, acc_world, dt=None, truth_vel=None, valid=None) -> TrackResult:
        p, _ = _check_arrays(posture, acc_world, self.n_points)
        if truth_vel is None:
            raise ValueError("ICT needs the true pelvis velocity (truth_vel=...)")
        dt = self.dt if dt is None else float(dt)
        vt = np.asarray(truth_vel, dtype=float).reshape(p.shape[0], 3)
        n = p.shape[0]
        self.reset()
        if n == 0:
            return TrackResult(np.zeros((0, 3)), None, np.zeros(0, np.int64), {})
        vj = candidate_velocities(p, dt)
        ref = np.zeros_like(vt)
        ref[1:] = 0.5 * (vt[:-1] + vt[1:])
        anchor = np.argmin(np.sum((vj - ref[:, None, :]) ** 2, axis=2), axis=1)
        anchor[0] = -1
        idx = np.arange(n)
        dx = np.empty((n, 3))
        dx[0] = self.start_pos
        dx[1:] = vj[idx[1:], anchor[1:]] * dt
        x = np.cumsum(dx, axis=0)
        self._x, self._p, self._vt, self.k = x[-1].copy(), p[-1].copy(), vt[-1].copy(), n
        return TrackResult(x, None, anchor.astype(np.int64), {})

"""A Python-driven closed loop over the compiled step, with no per-step copies.

``Build.simulate`` runs a whole stretch in one C call. When Python must act
between steps (pushes, contact events, a user callback), :class:`StepLoop`
calls the compiled ``closed_loop`` once per step from Python at close to the C
loop's speed: a ring of ``ring`` zero-copy bound calls, call ``j`` reading
state row ``j`` and desired-sample row ``j`` and writing state row ``j + 1`` and
log row ``j``. A step is then a single bound-call trigger; the ring is copied
into the trajectory arrays once per ``ring`` steps.

Between steps, :attr:`StepLoop.state` is the live plant state ``(q, q', tau)``
(rad, rad/s, N m) that the next step reads: modify it in place to apply an event.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from zmpguard.runtime.loading.library import Build

__all__ = ["StepLoop"]


class StepLoop:
    """Step the compiled closed loop from Python.

    Args:
        build: a loaded build (``zmpguard.runtime.library.Build``).
        xp0: initial plant state (3n,).
        des: desired samples (4n, n_steps), column k for step k.
        p: controller parameters by ``build.param_layout``.
        ring: number of bound calls in the ring (steps between copies).

    After ``n_steps`` calls of :meth:`step`, :meth:`result` returns
    ``(xp, log)`` shaped like ``Build.simulate``'s: (3n, n_steps + 1) and
    (n_log, n_steps).
    """

    def __init__(self, build: Build, xp0: np.ndarray, des: np.ndarray, p: np.ndarray, ring: int = 16) -> None:
        n = build.n
        self.n_steps = int(np.shape(des)[1])
        self._nx, self._nlog = 3 * n, int(build.n_log)
        self._R = max(1, min(int(ring), max(self.n_steps, 1)))
        # Row-major rings: each row is one contiguous vector a bound call can use.
        self._X = np.zeros((self._R + 1, self._nx))
        self._L = np.zeros((self._R, self._nlog))
        self._D = np.zeros((self._R, 4 * n))
        self._des = np.ascontiguousarray(np.asarray(des, dtype=float).T)  # (n_steps, 4n) rows
        self._p = np.ascontiguousarray(p, dtype=float)
        f = build.function("closed_loop")
        # a bound call's trigger keeps its buffer and arrays alive
        self._trig = [f.bind(self._X[j], self._D[j], self._p, outputs=[self._X[j + 1], self._L[j]]).trigger
                      for j in range(self._R)]
        self.xp = np.empty((self.n_steps + 1, self._nx))
        self.log = np.empty((self.n_steps, self._nlog))
        self._X[0] = xp0
        self._k0 = 0  # trajectory index of ring row 0
        self._j = 0  # ring row of the current state
        self._fill()

    def _fill(self) -> None:
        m = min(self._R, self.n_steps - self._k0)
        if m > 0:
            self._D[:m] = self._des[self._k0:self._k0 + m]

    def _flush(self, m: int) -> None:
        k0 = self._k0
        # row 0 too: an event may have edited the state at the ring's start
        self.xp[k0:k0 + m + 1] = self._X[:m + 1]
        self.log[k0:k0 + m] = self._L[:m]

    @property
    def k(self) -> int:
        """Index of the next step (number of steps taken)."""
        return self._k0 + self._j

    @property
    def state(self) -> np.ndarray:
        """The live plant state the next step reads (a view: edit in place)."""
        return self._X[self._j]

    def _wrap(self) -> None:
        """The ring is full: record it, carry the last state to row 0, refill."""
        R = self._R
        self._flush(R)
        self._X[0] = self._X[R]
        self._k0 += R
        self._j = 0
        self._fill()

    def step(self) -> None:
        """Advance one controller + RK4 step."""
        self.run(1)

    def run(self, n: int) -> None:
        """Advance ``n`` steps with no events in between, one bound call each."""
        trig, R = self._trig, self._R
        j = self._j
        for _ in range(n):
            trig[j]()
            j += 1
            if j == R:
                self._j = j
                self._wrap()
                j = 0
        self._j = j

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xp (3n, k + 1), log (n_log, k))`` for the ``k`` steps taken so far.

        The state recorded at a step where :attr:`state` was edited is the edited one.
        """
        self._flush(self._j)  # with no step since the last wrap this records an edited row 0
        k = self.k
        return np.asfortranarray(self.xp[:k + 1].T), np.asfortranarray(self.log[:k].T)

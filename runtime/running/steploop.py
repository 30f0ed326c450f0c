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

The inputs are checked once, at construction (shapes, real finite values, the parameter
codes as ``ControllerParams`` checks them); each :meth:`StepLoop.run` refuses to step past
``n_steps`` and, with ``check`` (the default), stops with a
:class:`~zmpguard.runtime.errors.SimulationError` at the first step whose state is not
finite (its ``xp``/``log``/``step`` hold the run so far) instead of running on with NaN.
``check=False`` is the fast path (one bound-call trigger a step, nothing else).

With ``saturate`` (a :class:`~zmpguard.runtime.running.motors.SaturatingPlant`) the motors saturate at
their effort limits as in :func:`~zmpguard.runtime.running.simulate.compiled_stretches`: a step whose
end state has a torque beyond its limit is redone by ``saturate.step``, and so are the steps after it until ``QUIET_STEPS`` in a row held no
motor (the same steps as the C driver's, bit for bit).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.running.motors import over_limit

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from zmpguard.runtime.loading.library import Build
    from zmpguard.runtime.running.motors import SaturatingPlant

__all__ = ["StepLoop"]


class StepLoop:
    """Step the compiled closed loop from Python.

    Args:
        build: a loaded build (``zmpguard.runtime.library.Build``).
        xp0: initial plant state (3n,).
        des: desired samples (4n, n_steps), column k for step k.
        p: controller parameters by ``build.param_layout``.
        ring: number of bound calls in the ring (steps between copies).
        check: stop at a non-finite state (see the module docstring).
        saturate: the motors saturate at their effort limits (see the module docstring; None: they do not).

    After ``n_steps`` calls of :meth:`step`, :meth:`result` returns
    ``(xp, log)`` shaped like ``Build.simulate``'s: (3n, n_steps + 1) and
    (n_log, n_steps).
    """

    def __init__(self, build: Build, xp0: np.ndarray, des: np.ndarray, p: np.ndarray, ring: int = 16,
                 check: bool = True, saturate: "SaturatingPlant | None" = None) -> None:
        n = build.n
        xp0 = _real(xp0, "xp0", (3 * n,))
        des = _real(des, "des", (4 * n, None))
        p = _real(p, "p", (int(build.n_param),))
        build.check_params(p)
        if isinstance(ring, bool) or not isinstance(ring, (int, np.integer)) or ring < 1:
            raise SimulationError(f"ring must be an integer >= 1, found {ring!r}")
        self.check = bool(check)
        self._sat = saturate if saturate is not None and saturate.active else None
        self._tau = slice(2 * n, 3 * n)
        self._quiet: int | None = None  # saturated mode: the saturated steps in a row that held no motor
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
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise SimulationError(f"run needs a number of steps >= 0, found {n!r}")
        if self.k + n > self.n_steps:
            raise SimulationError(f"cannot step past the {self.n_steps} steps the desired samples cover (at step "
                                  f"{self.k}, {n} more asked); give des with more columns")
        if self.check and not np.all(np.isfinite(self._X[self._j])):
            self._stop(self.k)
        trig, R = self._trig, self._R
        j = self._j
        check = self.check
        sat, X, tau = self._sat, self._X, self._tau
        for _ in range(n):
            if sat is None:
                trig[j]()
            elif self._quiet is not None:  # a motor saturated lately: step by step, as the C driver
                X[j + 1], self._L[j], held = sat.step(X[j], self._D[j])
                self._quiet = 0 if held else self._quiet + 1
                if self._quiet >= sat.QUIET_STEPS:
                    self._quiet = None
            else:
                trig[j]()
                if over_limit(X[j + 1, tau], sat.limits).any():  # redone saturated
                    X[j + 1], self._L[j], _held = sat.step(X[j], self._D[j])
                    self._quiet = 0
            j += 1
            if check and not np.isfinite(self._X[j]).all():
                self._j = j
                self._stop(self._k0 + j)
            if j == R:
                self._j = j
                self._wrap()
                j = 0
        self._j = j

    def _stop(self, k: int) -> None:
        xp, lg = self.result()
        raise SimulationError(f"the state is not finite at step {k} of {self.n_steps}; the loop stops there "
                              "(reduce dt, soften the gains or check the state an event wrote)",
                              xp=xp, log=lg, step=k)

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xp (3n, k + 1), log (n_log, k))`` for the ``k`` steps taken so far.

        The state recorded at a step where :attr:`state` was edited is the edited one.
        """
        self._flush(self._j)  # with no step since the last wrap this records an edited row 0
        k = self.k
        return np.asfortranarray(self.xp[:k + 1].T), np.asfortranarray(self.log[:k].T)


def _real(a: object, what: str, shape: tuple) -> np.ndarray:
    """``a`` as a float64 array of ``shape`` (None: any size) with finite real values,
    else a :class:`SimulationError` naming ``what``."""
    try:
        raw = np.asarray(a)
    except (TypeError, ValueError) as exc:
        raise SimulationError(f"{what}: {exc}") from None
    if raw.dtype.kind not in "fiu":
        raise SimulationError(f"{what} must hold real numbers, found {raw.dtype}")
    if raw.ndim != len(shape) or any(w is not None and g != w for g, w in zip(raw.shape, shape)):
        want = "x".join("N" if w is None else str(w) for w in shape)
        raise SimulationError(f"{what} must have shape ({want}), found {raw.shape}")
    arr = raw.astype(float)
    if not np.all(np.isfinite(arr)):
        raise SimulationError(f"{what} holds {int(np.sum(~np.isfinite(arr)))} non-finite value(s)")
    return arr

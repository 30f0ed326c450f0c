"""When the failure criterion predicts a failure: its compiled flag held for a dwell time.

The generated controller raises the log flag ``fail`` in every step whose measured state meets
the criterion (:mod:`zmpguard.runtime.studies.failure`: the capture point beyond the support by
``fail_margin``, the ZMP off the real support, an unloaded sole, a body point about to touch the
ground). The flag is a function of one sample of the state, so an impulse that the contact takes
within one control step can raise it for that step alone: on MuJoCo the 1 ms torso push of
talos3d puts the controller's ZMP 0.12 mm past the real corner for one step, back 10 mm inside at
the next, in pushes the robot recovers from.

On a real contact a failure is therefore **predicted at the step where the flag has been up at
every step over the last** :data:`FAIL_DWELL` **seconds** (``k = 1 + ceil(dwell / dt)``
consecutive steps; a dwell of 0 is the flag itself): the MuJoCo runs with the sole free
(``predicted_failure_at`` of ``zmpguard validate``, the studies with ``engine="mujoco"``) and the
:class:`~zmpguard.runtime.running.controller.Controller` plug-in, which runs on measured states.
A recorded run that stops while the flag is up (MuJoCo's state diverged, the robot fell) counts as
held at its last step: nothing says the flag would have dropped.

On the **own plant** (the welded foot, an exact impulse) the prediction is the flag itself
(:data:`OWN_PLANT_DWELL` = 0): there the verdict is the same rule as the flag's ZMP term (the ZMP
off the real support at any step is a tip, one step included), and no contact takes the impulse,
so a one-step excursion is a failure of that verdict, not a transient to ignore (a 52 N s
humanoid8 shoulder push: the ZMP off the foot at the push step only, "the foot would tip"). The time scale of a failure is ``1 / omega0`` (about 0.3 s on talos3d and
humanoid8, the rate at which a capture point beyond the edge runs away), so a 5 ms dwell costs at
most 5 ms of warning, while a one-step transient never predicts a failure. Every place that turns
the flag into a prediction goes through :func:`sustained_onset` (the summaries'
``predicted_failure_at``, the MuJoCo runs', the studies' margin sweeps) or counts the same steps
(:class:`~zmpguard.runtime.running.controller.Controller`'s ``on_failure``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FAIL_DWELL", "OWN_PLANT_DWELL", "DWELL_GRID", "dwell_steps", "sustained", "sustained_onset"]

#: how long (s) the compiled failure flag must hold on a real contact before a failure is predicted
FAIL_DWELL: float = 0.005
#: the same on the own plant, whose verdict counts a one-step ZMP excursion as a tip (module doc)
OWN_PLANT_DWELL: float = 0.0
#: dwell times (s) at which the 3-D studies record the prediction, so that the dwell can be
#: checked on a training seed like the margin
DWELL_GRID: tuple[float, ...] = (0.0, 0.001, 0.002, 0.005, 0.01, 0.02)


def dwell_steps(dt: float, dwell: float = FAIL_DWELL) -> int:
    """The consecutive control steps (>= 1) the flag must be up: ``1 + ceil(dwell / dt)`` (the
    first and the last of them at least ``dwell`` apart)."""
    if not dt > 0 or not dwell >= 0:
        raise ValueError(f"need dt > 0 and dwell >= 0 (s), found dt = {dt!r}, dwell = {dwell!r}")
    return 1 + math.ceil(float(dwell) / float(dt) - 1e-9)


def sustained(mask: np.ndarray, k: int, open_end: bool = False) -> np.ndarray:
    """Per step, whether ``mask`` was True at this step and the ``k - 1`` before it. With
    ``open_end``, a run of True that reaches the last step also counts there (a record that
    ends while the flag is up: the run was stopped, nothing says the flag would have dropped)."""
    m = np.asarray(mask, bool).ravel()
    if k <= 1 or not m.size:
        return m.copy()
    # run lengths of True ending at each step, by the cumulative count since the last False
    idx = np.arange(m.size)
    last_false = np.maximum.accumulate(np.where(m, -1, idx))
    out = (idx - last_false) >= k
    if open_end and m[-1]:
        out[-1] = True
    return out


def sustained_onset(t: np.ndarray, mask: np.ndarray, dt: float | None = None, dwell: float = FAIL_DWELL,
                    after: float | None = None, open_end: bool = True) -> float | None:
    """The first time (s) at which ``mask`` (per step, at the times ``t``) has held over the last
    ``dwell`` s (:func:`dwell_steps` steps of ``dt``, default the spacing of ``t``; counted at or
    after ``after`` when given), or None. ``open_end`` (default): a flag still up at the record's
    last step counts there (a run stopped by a fall or a diverged state, the flag up since)."""
    m = np.asarray(mask, bool).ravel()
    tt = np.asarray(t, float).ravel()[:m.size]
    m = m[:tt.size]
    if dt is None:
        dt = float(tt[1] - tt[0]) if tt.size > 1 else 1.0
    if after is not None:
        m = m & (tt >= after - 1e-12)
    idx = np.flatnonzero(sustained(m, dwell_steps(dt, dwell), open_end))
    return float(tt[idx[0]]) if idx.size else None

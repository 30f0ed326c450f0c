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

__all__ = ["FAIL_DWELL", "OWN_PLANT_DWELL", "DWELL_GRID", "CP_DWELL", "OWN_PLANT_CP_DWELL", "CP_DWELL_GRID",
           "POSTURE_RATE_GRID", "dwell_steps", "sustained", "sustained_onset", "spatial_criterion_terms",
           "posture_out_of_reach", "spatial_onset"]

#: how long (s) the compiled failure flag must hold on a real contact before a failure is predicted
FAIL_DWELL: float = 0.005
#: the same on the own plant, whose verdict counts a one-step ZMP excursion as a tip (module doc)
OWN_PLANT_DWELL: float = 0.0
#: dwell times (s) at which the 3-D studies record the prediction, so that the dwell can be
#: checked on a training seed like the margin
DWELL_GRID: tuple[float, ...] = (0.0, 0.001, 0.002, 0.005, 0.01, 0.02)
#: 3-D, on a real contact: how long (s) the capture-point term alone must hold before it predicts
#: a failure (the ZMP, unloaded and clearance terms keep the flag's own dwell); chosen on the
#: MuJoCo training seed 1 of talos3d's Monte Carlo only, at the own plant's margin (docs/spatial.md)
CP_DWELL: float = 0.02
#: the same on the own plant (its exact impulse leaves no contact transient in the capture point);
#: chosen on the own plant's training seed 1 with the margin
OWN_PLANT_CP_DWELL: float = 0.0
#: the capture-point dwells (s) at which the 3-D studies record the prediction
CP_DWELL_GRID: tuple[float, ...] = (0.0, 0.01, 0.02, 0.04, 0.08, 0.16)
#: the posture rates (1/s) at which the 3-D studies record the posture term's onset
POSTURE_RATE_GRID: tuple[float, ...] = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)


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


def spatial_criterion_terms(xi_f: np.ndarray, zmp: np.ndarray, fz: np.ndarray, clearance: np.ndarray,
                            polygon: np.ndarray, margin: "float | np.ndarray", fail_zmp: float) -> tuple[np.ndarray, np.ndarray]:
    """The 3-D criterion's two parts per control step, from the terms the controller logs (the
    compiled flag ``fail`` is ``excess > fail_margin | other`` step for step):

    * ``excess`` (m): how far the watched capture point ``xi_f`` (N, 2) lies beyond the admissible
      polygon (``polygon`` (V, 2) shrunk by ``margin``, one value or one per edge; <= 0 inside;
      +inf where not finite);
    * ``other`` (bool): the ZMP (N, 2) more than ``fail_zmp`` past the admissible polygon, the
      model's sole unloaded (``fz <= 0``, N) or a body point about to touch the ground
      (``clearance < 0``, m; empty when not logged).
    """
    from zmpguard.runtime.spatial import polygon_edges

    E, d = polygon_edges(np.asarray(polygon, float), margin)
    xi_f, zmp = np.asarray(xi_f, float).reshape(-1, 2), np.asarray(zmp, float).reshape(-1, 2)
    ex = (xi_f @ E.T - d).max(axis=1) if len(xi_f) else np.zeros(0)
    ex = np.where(np.isfinite(ex), ex, np.inf)
    out_p = (zmp[:len(ex)] @ E.T - d).max(axis=1) if len(ex) else np.zeros(0)
    other = (np.asarray(fz, float)[:len(ex)] <= 0) | (out_p > fail_zmp)
    clr = np.asarray(clearance, float)
    if clr.size:
        other |= clr[:len(ex)] < 0
    return ex, other


def posture_out_of_reach(t: np.ndarray, error: np.ndarray, end: float, tol: float, rate: float) -> np.ndarray:
    """Per step, whether the posture error ``error`` (rad, ``max |q - q_d|`` at the times ``t``)
    could not fall below ``tol`` (rad) by ``end`` (s, the verdict's horizon) even decaying as
    ``exp(-rate (end - t))``: ``log(error / tol) > rate (end - t)``. At ``end`` it is the
    verdict's own posture rule (``error > tol``); earlier it asks for more.

    The 3-D summaries and studies pass the scenario's ``gains.omega`` (1/s): the nominal returns
    the posture through a triple pole at ``-omega``, whose free response from rest,
    ``(1 + x + x^2 / 2) e^-x`` with ``x = omega s``, never falls faster than ``e^-x``. So an error
    at rest that this test puts out of reach cannot be back within ``tol`` by ``end`` under the
    nominal; no rate is fitted. (An error already on its way back can be faster; the capture law,
    holding the nominal, is slower.) The rate used to be 4 1/s, fitted on the own plant's training
    seed. The recovered training runs closest to that rule are late pushes, 0.2-0.4 rad off at
    2.0-2.4 s and back within 0.01 rad by 3 s; they show that the fitted rate sat at the edge of what
    the nominal does (docs/spatial.md)."""
    tt = np.asarray(t, float).ravel()
    e = np.asarray(error, float).ravel()[:tt.size]
    with np.errstate(divide="ignore"):
        return np.log(np.maximum(e, 1e-300) / tol) > rate * np.maximum(end - tt[:e.size], 0.0)


def spatial_onset(t: np.ndarray, excess: np.ndarray, other: np.ndarray, fail_margin: float, dt: float | None,
                  dwell: float, cp_dwell: float = CP_DWELL, posture: np.ndarray | None = None) -> float | None:
    """When the 3-D criterion predicts a failure (s, or None): the first step at which the
    capture-point term (``excess > fail_margin``) has held for ``max(dwell, cp_dwell)`` s, the
    other terms (``other``) for ``dwell`` s (the flag's rule: :data:`OWN_PLANT_DWELL` on the own
    plant, :data:`FAIL_DWELL` on a real contact), or the posture term (``posture``, per step, the
    :func:`posture_out_of_reach` mask; None: not watched) holds. A run that ends with a term up
    counts it held there (the open end of :func:`sustained`).

    Why the capture-point term has its own dwell: that term is a sufficient condition for a fall
    only for a point mass. Under ``law: capture`` the robot spends its limbs' momentum reserve and
    brings back pushes whose capture point went past the margin for a few tens of ms (the training
    seed's false alarms, docs/spatial.md), and on a real contact the state right after a push
    carries the contact's own transient (MuJoCo's soft contact takes the impulse over its 5 ms time
    constant); a capture point that stays out diverges at ``omega0`` (about 3 1/s), so a 20 ms
    dwell costs 20 ms of a warning whose scale is 0.3 s."""
    tt = np.asarray(t, float).ravel()
    ex = np.asarray(excess, float).ravel()
    if not ex.size:
        return None
    tt = tt[:ex.size]
    if dt is None:
        dt = float(tt[1] - tt[0]) if tt.size > 1 else 1.0
    m = sustained(ex > fail_margin, dwell_steps(dt, max(dwell, cp_dwell)), True)
    m |= sustained(np.asarray(other, bool).ravel()[:ex.size], dwell_steps(dt, dwell), True)
    if posture is not None:
        m |= np.asarray(posture, bool).ravel()[:ex.size]
    idx = np.flatnonzero(m)
    return float(tt[idx[0]]) if idx.size else None

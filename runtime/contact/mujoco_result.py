"""A MuJoCo run (``zmpguard validate``) in the shape of a simulation result, so that
``animate`` and ``report`` draw it like any other run.

A :class:`MujocoResult` is a :class:`~zmpguard.runtime.simulate.SimulationResult`
with the facts only real contact has:

* ``foot`` (``n + 1`` rows): the stance foot's pose ``(x, z, pitch)`` (m, m, rad,
  world) at the sample times ``t``. A point ``(x_f, z_f)`` of the foot frame lies at
  ``(x + x_f cos(pitch) + z_f sin(pitch), z - x_f sin(pitch) + z_f cos(pitch))``
  (:func:`foot_to_world`); the sole is the foot frame's x axis from heel to toe;
* ``cop`` (``n`` rows): the sole's measured centre of pressure (m, foot frame x; NaN
  while the sole carries no load), and ``zmp`` the controller's ZMP (same frame);
* ``heel_z``, ``toe_z``, ``ends``, ``other_contact``: the heights of the sole's ends,
  which ends carry load, whether another link touched the floor;
* ``validation``: the settings the run was judged with (support, tip pitch, ...).

``points`` and ``com`` are spread onto the rows of ``t`` (MuJoCo stores them every
10 ms at ``point_t``; the other rows are NaN, as in a simulation result). The
``summary`` is the validate summary of the run, whose ``tipped_at``, ``failure`` and
``recovered`` were judged against the real contact: nothing here decides them again.
Fields MuJoCo does not record (``v, u, u_nom, qdd, zmp_rate, fx``) are NaN.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.inputs import NpzField
from zmpguard.runtime.running.simulate import SimulationResult, read_run_file

__all__ = ["MujocoResult", "from_run", "from_validation", "load_mujoco_result", "foot_to_world", "ENGINE"]

#: the ``engine`` a MuJoCo result says it comes from
ENGINE = "mujoco"


def foot_to_world(foot: np.ndarray, x_f: np.ndarray, z_f: "np.ndarray | float" = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World ``(x, z)`` (m) of foot-frame points ``(x_f, z_f)`` for foot poses ``foot``
    (``(..., 3)``: x, z, pitch); the rotation is the one of
    :meth:`~zmpguard.runtime.validate.MujocoEngine.cop` (pitch about world y)."""
    foot = np.asarray(foot, float)
    c, s = np.cos(foot[..., 2]), np.sin(foot[..., 2])
    return foot[..., 0] + c * x_f + s * z_f, foot[..., 1] - s * x_f + c * z_f


@dataclass
class MujocoResult(SimulationResult):
    """A MuJoCo run as a simulation result (see the module docstring for the extra fields)."""

    engine: str = ENGINE
    foot: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cop: np.ndarray = field(default_factory=lambda: np.zeros(0))
    heel_z: np.ndarray = field(default_factory=lambda: np.zeros(0))
    toe_z: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ends: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), bool))
    other_contact: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    point_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    validation: dict[str, Any] = field(default_factory=dict)

    def to_run(self) -> Any:
        """The :class:`~zmpguard.runtime.validate.MujocoRun` this result holds (for the
        validate figures)."""
        from zmpguard.runtime.contact.validate import MujocoRun

        rows = np.rint(self.point_t / self.scenario.dt).astype(int)
        return MujocoRun(scenario=self.scenario, t=self.t, q=self.q, qd=self.qd, foot=self.foot, heel_z=self.heel_z,
                         toe_z=self.toe_z, zmp=self.zmp, mode=self.mode, cop=self.cop, cop_fz=self.fz,
                         tau=self.tau[:len(self.zmp)], other_contact=self.other_contact, ends=self.ends,
                         points=self.points[rows], point_t=self.point_t, summary=self.summary,
                         fallen_at=self.summary.get("fallen_at"), diverged_at=self.summary.get("diverged_at"),
                         controller_gave_up_at=self.summary.get("controller_gave_up_at"),
                         controller_gave_up=self.summary.get("controller_gave_up"),
                         com=None if self.com is None else self.com[rows])


def _spread(rows: np.ndarray, values: np.ndarray | None, n: int) -> np.ndarray | None:
    """``values`` (len(rows), ...) onto ``n`` rows, NaN elsewhere."""
    if values is None:
        return None
    out = np.full((n,) + values.shape[1:], np.nan)
    out[rows] = values
    return out


def _make(scenario: Any, arrays: Mapping[str, np.ndarray], summary: dict, validation: dict, meta: Mapping[str, Any]
          ) -> MujocoResult:
    t = np.asarray(arrays["t"], float)
    n_t, n_s = len(t), len(arrays["zmp"])
    nj = np.asarray(arrays["q"]).shape[1]
    dt = float(scenario.dt)
    point_t = np.asarray(arrays["point_t"], float)
    rows = np.rint(point_t / dt).astype(int)
    if rows.size and (rows.max() >= n_t or np.abs(rows * dt - point_t).max() > 1e-6 * dt):
        raise SimulationError("the MuJoCo run's point samples are not at its control samples; rerun zmpguard validate")
    nan_s = np.full((n_s, nj), np.nan)
    tau = np.full((n_t, nj), np.nan)
    tau[:n_s] = arrays["tau"]
    com = arrays.get("com")
    return MujocoResult(
        scenario=scenario, joint_names=list(meta["joint_names"]), t=t, q=np.asarray(arrays["q"]),
        qd=np.asarray(arrays["qd"]), tau=tau, v=nan_s, u=nan_s.copy(), u_nom=nan_s.copy(), qdd=nan_s.copy(),
        zmp=np.asarray(arrays["zmp"], float), zmp_rate=np.full(n_s, np.nan), mode=np.asarray(arrays["mode"]).astype(int),
        singular=np.zeros(n_s, bool), fz=np.asarray(arrays["cop_fz"], float), fx=np.full(n_s, np.nan),
        points=_spread(rows, np.asarray(arrays["points"], float), n_t), point_names=list(meta["point_names"]),
        summary=dict(summary), segments=[list(map(int, sg)) for sg in meta.get("segments", [])],
        com=_spread(rows, None if com is None else np.asarray(com, float), n_t),
        description=dict(meta.get("description") or {}), provenance=dict(meta.get("provenance") or {}),
        foot=np.asarray(arrays["foot"], float), cop=np.asarray(arrays["cop"], float),
        heel_z=np.asarray(arrays["heel_z"], float), toe_z=np.asarray(arrays["toe_z"], float),
        ends=np.asarray(arrays["ends"]).astype(bool), other_contact=np.asarray(arrays["other_contact"]).astype(bool),
        point_t=point_t, validation=dict(validation))


_RUN_KEYS = ("t", "q", "qd", "foot", "heel_z", "toe_z", "zmp", "mode", "cop", "cop_fz", "tau", "other_contact", "ends",
             "points", "point_t", "com")


def from_run(run: Any, meta: Mapping[str, Any], validation: Mapping[str, Any] | None = None) -> MujocoResult:
    """A :class:`~zmpguard.runtime.validate.MujocoRun` as a :class:`MujocoResult`;
    ``meta`` is the validation's ``meta`` (names, segments, description, provenance)
    and ``validation`` its summary (the per-run parts are dropped)."""
    arrays = {k: getattr(run, k) for k in _RUN_KEYS if getattr(run, k, None) is not None}
    shared = {k: v for k, v in (validation or {}).items() if k not in ("invariance", "nominal")}
    return _make(run.scenario, arrays, run.summary, shared, meta)


def from_validation(res: Any) -> dict[str, MujocoResult]:
    """Every run of a :class:`~zmpguard.runtime.validate.ValidationResult`, by name
    (``invariance`` first)."""
    return {name: from_run(run, res.meta, res.summary) for name, run in res.runs.items()}


def load_mujoco_result(path: "str | Path") -> MujocoResult:
    """Read a run written by :meth:`~zmpguard.runtime.validate.ValidationResult.save`."""
    from zmpguard.runtime.errors import ScenarioError
    from zmpguard.runtime.setup.scenario import load_scenario

    F = NpzField
    spec = {"t": F("f", ("T",), True), "q": F("f", ("T", "n"), True), "qd": F("f", ("T", "n"), True),
            "foot": F("f", ("T", None), True), "heel_z": F("f", ("T",), True), "toe_z": F("f", ("T",), True),
            "zmp": F("f", ("N",), True), "mode": F("i", ("N",), True), "cop": F("f", ("N",), True),
            "cop_fz": F("f", ("N",), True), "tau": F("f", ("N", "n"), True), "other_contact": F("b", (None,), True),
            "ends": F("b", (None, 2), True), "points": F("f", ("S", 2, "P"), True), "point_t": F("f", ("S",), True),
            "com": F("f", ("S", 2)), "engine": F("U", ()), "scenario_json": F("json", (), True),
            "summary_json": F("json", (), True), "validation_json": F("json"), "joint_names": F("U", ("n",), True),
            "point_names": F("U", ("P",), True), "segments": F("i", (None, 2), True),
            "description_json": F("json", (), True), "provenance_json": F("json", (), True)}
    d = read_run_file(path, spec, "validate")
    meta = {"joint_names": [str(x) for x in d["joint_names"]], "point_names": [str(x) for x in d["point_names"]],
            "segments": d["segments"].astype(int).tolist(), "description": d["description_json"],
            "provenance": d["provenance_json"]}
    try:
        sc = load_scenario(d["scenario_json"], meta["joint_names"], meta["point_names"])
    except ScenarioError as exc:
        raise SimulationError(f"{path}: scenario_json: {exc}; give a .npz written by zmpguard validate --out") from None
    return _make(sc, d, d["summary_json"], d.get("validation_json", {}), meta)

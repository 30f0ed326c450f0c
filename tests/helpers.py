"""Set-ups several test modules share (imported by plain name: conftest puts tests/ on sys.path).

* :func:`robots_dir`, :data:`TALOS`, :data:`ROMEO`: the URDFs of example-robot-data
  (the test is skipped where the package is missing).
* :class:`MaxErrors`: the largest error per case and quantity, printed at the end of a module.
* :class:`SoleHeldReference`: Pinocchio on the original 3-D URDF with a free-flyer root, the
  stance sole held still, the independent reference of the planar importer and of the
  spatial model.
* :func:`random_states`: the random ``(q, q', q'')`` those comparisons use.
* :func:`paths`: every ``(container, key)`` of a nested dict/list (fuzzing mutates there).
* :func:`plugin_torques`: the Python plug-in controller's torques along a simulated run.
* :func:`flat`: a CasADi or numpy value as a flat float array.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

__all__ = ["TALOS", "ROMEO", "robots_dir", "MaxErrors", "SoleHeldReference", "random_states", "paths",
           "plugin_torques", "flat"]

def flat(x: Any) -> np.ndarray:
    """``x`` (a CasADi DM, a numpy array or a number) as a flat float64 array. Not ``np.ravel``:
    numpy functions on CasADi values warn since CasADi 3.8 (its issue #2959)."""
    return np.asarray(x, dtype=float).ravel()


#: Talos (PAL Robotics) with reduced meshes, in example-robot-data's robots folder
TALOS = "talos_data/robots/talos_reduced.urdf"
#: Romeo (Aldebaran), in example-robot-data's robots folder
ROMEO = "romeo_description/urdf/romeo_small.urdf"


def robots_dir() -> Path:
    """example-robot-data's ``robots`` folder; skips the test where it is not installed."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed")
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not path.is_dir():
        pytest.skip("example-robot-data has no robots folder")
    return path


class MaxErrors(dict):
    """case -> quantity -> the largest absolute error recorded."""

    def record(self, case: str, what: str, err: float) -> None:
        """Keep ``err`` if it is the largest of ``(case, what)`` so far."""
        self.setdefault(case, {})[what] = max(self.get(case, {}).get(what, 0.0), err)

    def check(self, case: str, ours: dict[str, Any], ref: dict[str, Any], tol: float) -> None:
        """Record and assert ``|ours[k] - ref[k]| <= tol (1 + max |ref[k]|)`` for every key of ``ours``."""
        for k, v in ours.items():
            err = float(np.abs(np.asarray(v) - ref[k]).max())
            self.record(case, k, err)
            assert err <= tol * (1.0 + float(np.abs(ref[k]).max())), (case, k, err)

    def report(self, title: str, width: int) -> str:
        """The table, one line per case (``title`` first), for ``pytest -s``."""
        lines = ["", title]
        for case, d in self.items():
            lines.append(f"  {case:{width}s} " + "  ".join(f"{k} {v:.1e}" for k, v in d.items()))
        return "\n".join(lines)


class SoleHeldReference:
    """Pinocchio on the 3-D URDF with a free-flyer root, the stance sole held still.

    For a state ``(q, q', q'')`` of the kept joints (the others at their lock values), the
    base pose, velocity and acceleration are solved so that the stance sole sits at the
    world pose (identity, shifted down by ``ground_z``) with zero velocity and zero
    spatial acceleration. With ``J_s`` the sole's LOCAL Jacobian (base columns ``J_b``,
    invertible) and ``N = [-J_b^-1 J_k; E_k]`` the map from kept rates to the full
    velocity: the kept joints' mass matrix is ``N^T M N`` (the same kinetic energy), rnea
    gives ``tau = M a + n``, the ground wrench ``f`` on the sole solves ``J_b^T f =
    tau_base`` and the kept joints' torques are ``tau_k - J_k^T f``.
    """

    def __init__(self, text: str, stance: str, ground_z: float, kept: list[str], locked: dict[str, float]):
        pin = pytest.importorskip("pinocchio")
        self.pin = pin
        self.m = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
        self.d = self.m.createData()
        self.fid = self.m.getFrameId(stance)
        self.T_ws = pin.SE3(np.eye(3), np.array([0.0, 0.0, -ground_z]))
        self.q0 = pin.neutral(self.m)
        for name, v in locked.items():
            if self.m.existJointName(name):
                j = self.m.joints[self.m.getJointId(name)]
                if j.nq == 1:
                    self.q0[j.idx_q] = v
        self.iq = np.array([self.m.joints[self.m.getJointId(n)].idx_q for n in kept])
        self.iv = np.array([self.m.joints[self.m.getJointId(n)].idx_v for n in kept])

    def evaluate(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> dict[str, np.ndarray]:
        """``M`` (n x n), ``tau`` (n,) of the kept joints and ``wrench`` (6,): the ground
        wrench on the sole ``(f_x, f_y, f_z, n_x, n_y, n_z)``, the moment about the world
        origin (on the ground), N and N m."""
        pin, m, d = self.pin, self.m, self.d
        n = len(q)
        qp = self.q0.copy()
        qp[self.iq] = q
        qp[:7] = np.array([0, 0, 0, 0, 0, 0, 1.0])
        pin.framesForwardKinematics(m, d, qp)
        qp[:7] = pin.SE3ToXYZQUAT(self.T_ws * d.oMf[self.fid].inverse())
        pin.computeJointJacobians(m, d, qp)
        pin.framesForwardKinematics(m, d, qp)
        J = pin.getFrameJacobian(m, d, self.fid, pin.LOCAL)
        Jb, Jk = J[:, :6], J[:, self.iv]
        N = np.zeros((m.nv, n))
        N[:6] = -np.linalg.solve(Jb, Jk)
        N[self.iv, np.arange(n)] = 1.0
        v = N @ qd
        a = np.zeros(m.nv)
        a[self.iv] = qdd
        pin.forwardKinematics(m, d, qp, v, a)
        pin.updateFramePlacements(m, d)
        a[:6] = -np.linalg.solve(Jb, pin.getFrameAcceleration(m, d, self.fid, pin.LOCAL).vector)
        # check: the sole is still and unaccelerated
        pin.forwardKinematics(m, d, qp, v, a)
        assert np.abs(pin.getFrameVelocity(m, d, self.fid, pin.LOCAL).vector).max() < 1e-10
        assert np.abs(pin.getFrameAcceleration(m, d, self.fid, pin.LOCAL).vector).max() < 1e-9
        tau = pin.rnea(m, d, qp, v, a)
        f = np.linalg.solve(Jb.T, tau[:6])  # ground wrench on the sole, sole frame, about its origin
        # the sole frame has the world's orientation; only its origin sits at z = -ground_z
        w0 = self.T_ws.act(pin.Force(f[:3], f[3:]))
        M = pin.crba(m, d, qp)
        M = np.triu(M) + np.triu(M, 1).T
        # the centroidal momentum (Pinocchio's own algorithm): about the CoM, world axes
        hg = pin.computeCentroidalMomentum(m, d, qp, v)
        com = np.asarray(d.com[0]) - self.T_ws.translation  # in the sole frame (the world's axes)
        return {"M": N.T @ M @ N, "tau": tau[self.iv] - Jk.T @ f,
                "wrench": np.concatenate([w0.linear, w0.angular]), "com": com,
                "momentum": np.asarray(hg.linear).copy(), "angular_momentum": np.asarray(hg.angular).copy()}


def random_states(n_dof: int, n_states: int, seed: int) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``n_states`` states ``(q, q', q'')`` drawn uniformly from [-0.5, 0.5] rad,
    [-1.5, 1.5] rad/s and [-4, 4] rad/s^2 by ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    for _ in range(n_states):
        q = rng.uniform(-0.5, 0.5, n_dof)
        qd = rng.uniform(-1.5, 1.5, n_dof)
        qdd = rng.uniform(-4.0, 4.0, n_dof)
        yield q, qd, qdd


def paths(node: Any, prefix: tuple = ()) -> list[tuple[Any, Any]]:
    """Every ``(container, key)`` pair in a nested dict/list structure, depth first."""
    out: list[tuple[Any, Any]] = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((node, k))
            out.extend(paths(v, prefix + (k,)))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append((node, i))
            out.extend(paths(v, prefix + (i,)))
    return out


def plugin_torques(build: Any, sc: Any, res: Any) -> tuple[np.ndarray, Any]:
    """The Python plug-in controller (:class:`zmpguard.runtime.controller.Controller`) stepped
    along the run ``res`` of ``sc``: its outputs (N m for rigid builds, N m/s motor inputs
    otherwise) at the run's samples, ``(n_steps, n)``, and the controller (its history)."""
    from zmpguard.runtime.controller import Controller

    ctl = Controller(build, sc)
    ctl.reset(sc.start)
    return np.array([ctl.step(k * sc.dt, res.q[k], res.qd[k]) for k in range(sc.n_steps)]), ctl

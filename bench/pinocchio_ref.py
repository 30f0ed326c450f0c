"""The closed-loop step written in Python over Pinocchio (optional: ``pip install pin``).

The robot is loaded from ``RobotDescription.to_urdf()`` twice:

* the fixed-base model (the stance foot is the world) for the plant:
  ``pinocchio.aba`` in the same RK4 as the compiled build, v held over the step;
* the same tree on a planar "floating" base, a composite joint
  ``PX, PZ, RY`` at the world origin held at rest (``q_b = v_b = a_b = 0``). Its
  base generalised forces are exactly the ground wrench that holds the foot
  still, ``(f_x, f_z, n_y)`` about the world origin, so one
  ``computeRNEADerivatives`` gives the wrench, the joint torques, and their
  derivatives with respect to ``q, q', q''`` (analytic derivatives, no finite
  differences). From them: ``r = -n_y / f_z``, ``a = dr/dq''``,
  ``b = -(dr/dq q' + dr/dq' q'')`` and
  ``v(u) = dtau/dq q' + dtau/dq' q'' + M u + K tau``.

The control law itself (nominal jerk, switching, corrective laws) is
:func:`zmpguard.bench.numpy_ref.control_law`, the NumPy transcription of
``codegen/control.py``. Pinocchio orders joints depth-first; this module maps to
the description's joint order at its interface, so ``step(xp, des, p)`` has the
same meaning as the compiled ``closed_loop``.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from zmpguard.bench.numpy_ref import ReferenceClosedLoop, control_law, qp_log_tail

__all__ = ["PinocchioClosedLoop", "available"]


def available() -> str | None:
    """None when pinocchio imports, else the reason it does not."""
    try:
        import pinocchio  # noqa: F401
    except Exception as exc:  # pragma: no cover - depends on the environment
        return f"{type(exc).__name__}: {exc}"
    return None


class PinocchioClosedLoop(ReferenceClosedLoop):
    """``step(xp, des, p) -> (xp_next, log)`` over Pinocchio.

    Args:
        urdf: the URDF text (``RobotDescription.to_urdf()``).
        description: the description dict (joint names, K, named points, gravity).
        param_layout: the build's parameter layout.
    """

    def __init__(self, urdf: str, description: Mapping[str, Any], param_layout: Sequence[tuple[str, int]]) -> None:
        import pinocchio as pin

        self.pin = pin
        links = list(description["links"])
        g = float(description.get("gravity", 9.81))
        self.joint_names = [lk["joint"]["name"] for lk in links[1:]]
        self.n = n = len(self.joint_names)
        self.K = np.array([float(lk["joint"].get("K", 100.0)) for lk in links[1:]])
        self.layout = list(param_layout)

        self.model = pin.buildModelFromXML(urdf)
        base = pin.JointModelComposite()
        for jm in (pin.JointModelPX(), pin.JointModelPZ(), pin.JointModelRY()):
            base.addJoint(jm)
        self.fmodel = pin.buildModelFromXML(urdf, base)
        for m in (self.model, self.fmodel):
            m.gravity.linear = np.array([0.0, 0.0, -g])
        if self.model.nv != n or self.fmodel.nv != n + 3:
            raise ValueError(f"pinocchio model has nv = {self.model.nv}, expected {n}")
        # description joint k -> index into pinocchio's q / v
        self.idx = np.array([self.model.joints[self.model.getJointId(j)].idx_v for j in self.joint_names])
        self.fidx = np.array([self.fmodel.joints[self.fmodel.getJointId(j)].idx_v for j in self.joint_names])
        self.data = self.model.createData()
        self.fdata = self.fmodel.createData()
        self._qf = np.zeros(n + 3)
        self._vf = np.zeros(n + 3)
        self._af = np.zeros(n + 3)
        # named points as operational frames on their links (for the impulse)
        self.frames: list[int | None] = []
        for lk in links:
            for _nm, pt in (lk.get("points") or {}).items():
                if lk.get("parent") is None:
                    self.frames.append(None)  # on the stance foot: never moves
                    continue
                fid = self.model.getFrameId(lk["name"])
                fr = self.model.frames[fid]
                place = fr.placement * pin.SE3(np.eye(3), np.array([float(pt[0]), 0.0, float(pt[1])]))
                self.frames.append(self.model.addFrame(
                    pin.Frame(f"pt_{_nm}", fr.parentJoint, fid, place, pin.FrameType.OP_FRAME)))
        self.data = self.model.createData()

    # ------------------------------------------------------------ helpers
    def _to_pin(self, x: np.ndarray) -> np.ndarray:
        out = np.empty(self.n)
        out[self.idx] = x
        return out

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``q''`` by ``pinocchio.aba`` (description joint order in and out)."""
        ddq = self.pin.aba(self.model, self.data, self._to_pin(q), self._to_pin(qd), self._to_pin(tau))
        return ddq[self.idx]

    # ---------------------------------------------------------- controller
    def controller(self, xp: np.ndarray, des: np.ndarray, P: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """One controller step: ``(v, log)`` with the build's log layout."""
        pin = self.pin
        n = self.n
        q, qd, tau_in = xp[:n], xp[n:2 * n], xp[2 * n:]
        qdd = self.forward_dynamics(q, qd, tau_in)
        fi = self.fidx
        qf, vf, af = self._qf, self._vf, self._af
        qf[fi] = q
        vf[fi] = qd
        af[fi] = qdd
        dq, dv, _da = pin.computeRNEADerivatives(self.fmodel, self.fdata, qf, vf, af)
        tau_f = self.fdata.tau  # computeRNEADerivatives also runs the RNEA itself
        Mu = np.triu(self.fdata.M)
        M_full = Mu + Mu.T - np.diag(np.diag(Mu))
        fx, fz, ny = tau_f[0], tau_f[1], tau_f[2]
        r = -ny / fz
        # dr/dx = -(dny fz - ny dfz) / fz^2 for x in (q, q', q'')
        s = -1.0 / (fz * fz)
        dr_dq = s * (dq[2, fi] * fz - ny * dq[1, fi])
        dr_dv = s * (dv[2, fi] * fz - ny * dv[1, fi])
        a = s * (M_full[2, fi] * fz - ny * M_full[1, fi])
        b = -(dr_dq @ qd + dr_dv @ qdd)
        u, u_nom, mode, singular, rdot = control_law(r, a, b, q, qd, qdd, des, P)
        J = np.ix_(fi, fi)
        tau = tau_f[fi]
        v = dq[J] @ qd + dv[J] @ qdd + M_full[J] @ u + self.K * tau
        log = np.concatenate([[r, rdot, mode, singular, fz], qdd, u, u_nom, v, [fx], qp_log_tail(mode)])
        return v, log

    def impulse(self, q: np.ndarray, qd: np.ndarray, F: np.ndarray) -> np.ndarray:
        """``q'+ = q' + M^-1 sum_p J_p^T F_p``; ``F`` (2, P) in N s at the named points."""
        pin = self.pin
        qp = self._to_pin(q)
        pin.computeJointJacobians(self.model, self.data, qp)
        pin.updateFramePlacements(self.model, self.data)
        gen = np.zeros(self.n)
        for k, fid in enumerate(self.frames):
            if fid is None or not (F[0, k] or F[1, k]):
                continue
            Jf = pin.getFrameJacobian(self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            gen += F[0, k] * Jf[0] + F[1, k] * Jf[2]
        M = pin.crba(self.model, self.data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        dqd = np.linalg.solve(M, gen)
        return qd + dqd[self.idx]

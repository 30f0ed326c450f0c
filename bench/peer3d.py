"""The 3-D C++/Pinocchio peer: a spatial build's controller and closed-loop step
in C++ over Pinocchio.

``cpp/pinocchio_peer3d.cpp`` (package data) implements the spatial controller of
:mod:`zmpguard.codegen.control_spatial` (the nominal jerk; one QP row per
support-polygon edge, contact, the friction pyramid, the yaw moment about the
ZMP, the joint box and the motor rows; the same scaled least-distance QP,
solved by the same dual active-set method with the same slots, tolerances and
relaxation phases; the same log) and the RK4 plant (four ``aba`` calls), and
times them against a build's generated ``controller``, ``plant_step`` and
``closed_loop`` in the same C++ process.

The plant is Pinocchio's model of the description's tree **welded at the stance
sole** (a fixed-base model rooted at the sole), not a free flyer with the sole
constrained: the welded sole is exactly the plant zmpguard integrates (the
own plant's verdicts are judged on the ZMP against the polygon, MuJoCo
validates the free sole), so the two steps can agree to rounding; a
constrained free flyer would add a contact solve per right-hand side and agree
only to its constraint regularisation. The ground wrench comes from the same
tree on six base joints (PX, PY, PZ, RX, RY, RZ) held at rest at the sole
origin: their generalised forces are the wrench that holds the sole still,
and one ``computeRNEADerivatives`` gives it with its derivatives.

Compiled once per toolchain (about a minute: the algorithms are instantiated
over a two-joint-type collection) and cached under the build root by the same
key as the planar peer (:func:`zmpguard.bench.peer.peer_key` over this source and
the harness header both peers include, ``cpp/peer_harness.hpp``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from zmpguard.bench.peer import VARIANTS, Toolchain, compile_peer
from zmpguard.bench.peer_process import PeerProcess

__all__ = ["MODEL_FORMAT3", "SOURCE3", "VARIANTS", "peer3d_source", "compile_peer3d", "model_data3d", "peer3d_params",
           "qp_constants", "PinocchioCppPeer3d"]

#: first line of the model file read by the 3-D peer
MODEL_FORMAT3 = "zmpguard-pinpeer3d-model 1"
#: the C++ source (package data)
SOURCE3 = "pinocchio_peer3d.cpp"


def peer3d_source() -> str:
    """The C++ source of the 3-D peer."""
    return (Path(__file__).resolve().parent / "cpp" / SOURCE3).read_text()


def compile_peer3d(build_root: "str | os.PathLike[str] | None" = None, tc: Toolchain | None = None,
                   force: bool = False) -> tuple[Path, dict[str, Any]]:
    """The cached 3-D peer executable and its record (see :func:`zmpguard.bench.peer.compile_peer`)."""
    return compile_peer(build_root, tc, force, source=peer3d_source(), stem="pinocchio-peer3d", cpp_name=SOURCE3)


def _spatial(description: Any) -> Any:
    from zmpguard.codegen.description import load_description
    from zmpguard.runtime.errors import DescriptionError
    from zmpguard.runtime.kinds import SPATIAL, kind_of

    desc = description if hasattr(description, "joint_names") else load_description(description)
    if kind_of(desc) != SPATIAL:
        raise DescriptionError("the 3-D peer needs a spatial description (model: spatial)", "model")
    return desc


def model_data3d(description: Any) -> str:
    """The spatial robot as the peer's model file: ``MODEL_FORMAT3``, the link
    count and gravity (m/s^2), then one line per link in description order
    (parents first): ``parent ax ay az ox oy oz roll pitch yaw mass cx cy cz ixx
    ixy ixz iyy iyz izz K`` -- parent index (-1 for the sole), joint axis (child
    frame), origin (m, parent frame) and rpy (rad, URDF), mass (kg), CoM (m, link
    frame), inertia about the CoM (kg m^2, link axes), motor constant (1/s)."""
    desc = _spatial(description)
    names = [lk.name for lk in desc.links]
    lines = [MODEL_FORMAT3, f"{len(desc.links)} {float(desc.gravity)!r}"]
    for lk in desc.links:
        if lk.joint is None:
            head = ["-1"] + ["0.0"] * 9
            K = 0.0
        else:
            j = lk.joint
            head = [str(names.index(lk.parent))] + [repr(float(v)) for v in (*j.axis, *j.origin, *j.rpy)]
            K = float(j.K)
        vals = [float(lk.mass), *map(float, lk.com), *map(float, lk.inertia), K]
        lines.append(" ".join(head + [repr(v) for v in vals]))
    return "\n".join(lines) + "\n"


def qp_constants() -> list[float]:
    """``BIG, TOL_V, TOL_D, TOL_A, TOL_R`` of the generated QP and the softness of
    priority levels 1-3 (one source of truth: :mod:`zmpguard.codegen.qp` and
    :mod:`zmpguard.codegen.control`)."""
    from zmpguard.codegen import qp
    from zmpguard.codegen.control import LEVEL_SOFTNESS

    return [qp.BIG, qp.TOL_V, qp.TOL_D, qp.TOL_A, qp.TOL_R, LEVEL_SOFTNESS[1], LEVEL_SOFTNESS[2], LEVEL_SOFTNESS[3]]


def peer3d_params(p: np.ndarray, layout: Sequence[tuple[str, int]], n: int, V: int) -> np.ndarray:
    """The peer's parameter block from a spatial build's packed ``p``, by name:
    KP, KD, KA, w; law, switching, dt, gamma, sing_tol; the enables of contact,
    friction, position, velocity, torque, input; f_min, mu, lam_q, lam_v; q_lo,
    q_hi, qd_max, tau_max, v_max; edge_n (2V), edge_d (V), mu_yaw; the QP
    constants (:func:`qp_constants`). ``9n + 3V + 24`` values."""
    from zmpguard.runtime.params import CONDITIONS, split

    vals = split(np.asarray(p, dtype=float), [(str(a), int(b)) for a, b in layout])
    en = np.asarray(vals["enable"], dtype=float)
    out = [np.broadcast_to(vals[k], (n,)) for k in ("KP", "KD", "KA", "w")]
    out += [np.atleast_1d(vals[k])[:1] for k in ("law", "switching", "dt", "gamma", "sing_tol")]
    out.append(np.array([en[CONDITIONS.index(c)] for c in ("contact", "friction", "position", "velocity", "torque",
                                                           "input")]))
    out += [np.atleast_1d(vals[k])[:1] for k in ("f_min", "mu", "lam_q", "lam_v")]
    out += [np.broadcast_to(vals[k], (n,)) for k in ("q_lo", "q_hi", "qd_max", "tau_max", "v_max")]
    out += [np.asarray(vals["edge_n"]).ravel(), np.asarray(vals["edge_d"]).ravel(), np.atleast_1d(vals["mu_yaw"])[:1]]
    out.append(np.asarray(qp_constants()))
    blk = np.concatenate([np.asarray(x, dtype=float).ravel() for x in out])
    assert blk.size == 9 * n + 3 * V + 24
    return blk


class PinocchioCppPeer3d(PeerProcess):
    """The compiled 3-D peer for one spatial robot.

    Args:
        exe: the peer executable (:func:`compile_peer3d`).
        description: the spatial robot (SpatialDescription or its dict).
        param_layout: the build's parameter layout (to unpack ``p`` by name).
        workdir: folder for the model and the exchange files.
        variant: ``project`` (the peer over ``computeRNEADerivatives``) or ``expert`` (aba's data,
            crba, one time-derivative sweep, the lean QP, q'' reused by the plant) for ``run``,
            ``steps`` and ``callgrind``; ``time`` times both.
    """

    label = "3-D peer"
    files = "3d"

    def __init__(self, exe: Path, description: Any, param_layout: Sequence[tuple[str, int]], workdir: Path,
                 variant: str = "project") -> None:
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, found {variant!r}")
        self.variant_args = [] if variant == "project" else [variant]
        from zmpguard.codegen.qp import qp_dims
        from zmpguard.runtime.spatial import spatial_log_layout

        desc = _spatial(description)
        self.exe = Path(exe)
        self.workdir = Path(workdir)
        self.layout = [(str(a), int(b)) for a, b in param_layout]
        self.n = desc.n_dof
        self.V = len(desc.support)
        self.model = self.workdir / "model3d.txt"
        self.model.write_text(model_data3d(desc))
        self.m = self.V + 7 + 2 * self.n
        d = qp_dims(self.n, self.m)
        self.K, self.max_iter = d.K, d.max_iter
        # the entries the peer computes: the spatial log up to qp_steps (the capture point and the
        # failure criterion that follow it, issue 27, are not in the peer)
        lay = spatial_log_layout(self.n, self.V)
        self.n_log = sum(k for _, k in lay[:[nm for nm, _ in lay].index("qp_steps") + 1])

    def _input(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray,
               probes: Sequence[tuple[np.ndarray, np.ndarray]], tag: str) -> Path:
        n = self.n
        des = np.asarray(des, dtype=float).reshape(4 * n, -1)
        N = des.shape[1]
        p = np.asarray(p, dtype=float).ravel()
        head = np.array([n, N, p.size, self.V, len(probes), self.K, self.max_iter], dtype=float)
        pr = [np.concatenate([np.asarray(x, float).ravel(), np.asarray(d, float).ravel()]) for x, d in probes]
        blocks = [head, np.asarray(x0, float).ravel(), des.ravel(order="F"),
                  peer3d_params(p, self.layout, n, self.V), p, *pr]
        path = self.workdir / f"in3d.{tag}.bin"
        np.concatenate(blocks).astype("<f8").tofile(path)
        return path

    def run(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The closed loop over ``des.shape[1]`` steps from ``x0`` (no pushes):
        ``(xp (3n, N+1), log (n_log, N))`` in the spatial log layout."""
        N = np.asarray(des).reshape(4 * self.n, -1).shape[1]
        return self._run(self._input(x0, des, p, [], "run"), N)

    def steps(self, probes: Sequence[tuple[np.ndarray, np.ndarray]], p: np.ndarray) -> dict[str, np.ndarray]:
        """One controller step and one plant step (with the controller's v) at each
        probe ``(xp, des)``: ``{"v", "u" (K, n), "log" (K, n_log), "xp_next" (K, 3n)}``."""
        n = self.n
        x0 = np.asarray(probes[0][0], dtype=float)
        inp = self._input(x0, np.zeros((4 * n, 1)), p, probes, "steps")
        out = self._out("steps")
        self._call(["steps", str(self.model), str(inp), str(out), *self.variant_args], 600)
        a = np.fromfile(out, dtype="<f8").reshape(len(probes), -1)
        nl = self.n_log
        return {"v": a[:, :n], "u": a[:, n:2 * n], "log": a[:, 2 * n:2 * n + nl], "xp_next": a[:, 2 * n + nl:]}

    def time(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray, repeats: int,
             probes: Sequence[tuple[np.ndarray, np.ndarray]], library: Path | None = None,
             cpu: int | None = None) -> dict[str, Any]:
        """Timings (us, one entry per repeat) of the peer's closed loop over
        ``des.shape[1]`` steps from ``x0`` and of its controller and plant step at
        each probe; with ``library`` (a spatial build's shared library) the
        generated ``closed_loop`` loop and ``controller`` / ``plant_step`` calls
        interleaved with the peer's, repeat by repeat."""
        return self._time(self._input(x0, des, p, probes, "time"), repeats, library, cpu, 3600)

    def callgrind(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray, n1: int = 20,
                  n2: int = 120) -> float | None:
        """Instructions per peer closed-loop step under callgrind, from ``x0`` with the
        desired sample ``des`` (4n) held (two run lengths, differenced so set-up
        cancels), or None without valgrind."""
        d = np.asarray(des, dtype=float).reshape(4 * self.n, 1)
        return self._callgrind(lambda ns: self._input(x0, np.tile(d, (1, ns)), p, [], f"cg{ns}"), n1, n2)

    def allocations(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray, n1: int = 20,
                    n2: int = 120) -> float | None:
        """Heap allocations per peer closed-loop step from ``x0`` with ``des`` (4n) held (two
        run lengths, differenced), or None where the counter cannot be preloaded."""
        d = np.asarray(des, dtype=float).reshape(4 * self.n, 1)
        return self._allocations(lambda ns: self._input(x0, np.tile(d, (1, ns)), p, [], f"al{ns}"), n1, n2)

    def callgrind_controller(self, xp: np.ndarray, des: np.ndarray, p: np.ndarray, n1: int = 5,
                             n2: int = 25) -> float | None:
        """Instructions per call of the peer's controller at one state ``(xp, des)`` under
        callgrind (``steps`` over ``n1`` and ``n2`` copies of the probe, only the instructions
        inside the controller method collected, differenced so that set-up cancels), or None
        without valgrind (or where the compiler inlined the method: nothing collected)."""
        from zmpguard.bench.common import callgrind_count

        counts = []
        for ns in (n1, n2):
            inp = self._input(np.asarray(xp, float), np.zeros((4 * self.n, 1)), p, [(xp, des)] * ns, f"cgc{ns}")
            out = self._out(f"cgc{ns}")
            counts.append(callgrind_count([str(self.exe), "steps", str(self.model), str(inp), str(out),
                                           *self.variant_args], "*Peer::controller(*", self.workdir,
                                          f"peerc{self.files}{ns}"))
        if None in counts or not counts[1]:
            return None
        return (counts[1] - counts[0]) / (n2 - n1)  # type: ignore[operator]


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
* :data:`SINGLE_JOINT`: the paper's single-joint robot's constants, typed independently of its YAML.
* :data:`MINI3D`: a small 3-D robot on one sole; :func:`spatial_params` its controller settings.
* :func:`make_short_runs`: humanoid8 standing, pushed, with and without invariance control.
* :func:`paper` (a fixture: ``from helpers import paper``): ``one_leg_push_paper`` on humanoid8, the
  paper's Sec. V-B scenario under its weighted law (17), for the tests that pin that law's figures
  (the bundled ``one_leg_push``, the ``push`` fixture, runs the capture law).
* :func:`run_with_disturbance`: the plug-in controller on the model's own plant with a known joint torque.
* :func:`chromium` (:data:`CHROMIUM`, :data:`needs_chromium`): a page in headless Chromium.
* :func:`run_standalone`: a build's standalone C controller on a run's measured states.
* :func:`make_build`, :func:`qdd_by_brentq`: the phase and zero-dynamics tests' build and reference.

Test modules import from here (and ``random_trees``), never from one another.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import re
import shutil
import subprocess
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

from zmpguard.bench.spatial import SOURCE_URDF

__all__ = ["TALOS", "G1", "ROMEO", "robots_dir", "MaxErrors", "SoleHeldReference", "random_states", "paths",
           "plugin_torques", "flat", "SingleJointConstants", "SINGLE_JOINT", "MINI3D", "MINI3D_FOOT", "spatial_params", "run_with_disturbance",
           "make_short_runs", "paper", "CHROMIUM", "needs_chromium", "chromium", "console_lines", "root_attrs", "c_compiler",
           "STANDALONE_DRIVER", "run_standalone", "OBJECT_DIR", "standalone_objects", "make_build", "zmp_numeric", "qdd_by_brentq"]

def flat(x: Any) -> np.ndarray:
    """``x`` (a CasADi DM, a numpy array or a number) as a flat float64 array. Not ``np.ravel``:
    numpy functions on CasADi values warn since CasADi 3.8 (its issue #2959)."""
    return np.asarray(x, dtype=float).ravel()


#: Talos (PAL Robotics) with reduced meshes and Unitree G1 (29 DoF), in example-robot-data's robots
#: folder: the URDFs the bundled talos3d and g1 were imported from (one source: the bench's)
TALOS, G1 = SOURCE_URDF["talos3d"], SOURCE_URDF["g1"]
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
        com = np.asarray(d.com[0]).copy()  # world = the description's frame: origin on the sole plane
        return {"M": N.T @ M @ N, "tau": tau[self.iv] - Jk.T @ f,
                "wrench": np.concatenate([w0.linear, w0.angular]), "com": com,
                "momentum": np.asarray(hg.linear).copy(), "angular_momentum": np.asarray(hg.angular).copy()}


class WithDescription:
    """A build seen with another robot description: limits the compiled code does not read (the
    controller's parameters, the plants' motors and the verdicts read them), so a session build serves
    without a compile of its own."""

    def __init__(self, build: Any, description: dict) -> None:
        self._build, self.description = build, description

    def __getattr__(self, name: str) -> Any:
        return getattr(self._build, name)


def with_joint_fields(build: Any, joints: "dict[str, dict[str, Any]] | None" = None, **every: Any) -> WithDescription:
    """``build`` seen with its joints' fields replaced: ``joints`` per joint name (e.g.
    ``{"shoulder": {"effort_limit": 5.0}}``), ``every`` on every joint (e.g. ``input_limit=...``)."""
    desc = dict(build.description)
    desc["links"] = [({**lk, "joint": {**lk["joint"], **every, **(joints or {}).get(lk["joint"]["name"], {})}}
                      if lk.get("joint") else lk) for lk in desc["links"]]
    return WithDescription(build, desc)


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

    # the own plant is the model itself: the plug-in without the estimator (which would read the RK4
    # plant's integration error as a disturbance) reproduces the compiled loop
    ctl = Controller(build, sc.with_estimation(None))
    ctl.reset(sc.start)
    return np.array([ctl.step(k * sc.dt, res.q[k], res.qd[k]) for k in range(sc.n_steps)]), ctl


@dataclass(frozen=True)
class SingleJointConstants:
    """The paper's single-joint robot (Sec. V-A, Fig. 4), typed once here so the
    closed forms the tests check are independent of ``single_joint.yaml``.

    m1: foot mass, kg; m2: point mass at the link tip, kg; l: link length, m;
    g: gravity, m/s^2; support: (heel, toe) of the 0.2 m foot, m.
    """

    m1: float = 0.3
    m2: float = 0.6
    l: float = 0.4  # noqa: E741 - the paper's symbol
    g: float = 9.81
    support: tuple[float, float] = (-0.1, 0.1)


SINGLE_JOINT = SingleJointConstants()




#: the mini3d sole, m (sole frame, counter-clockwise)
MINI3D_FOOT = [[-0.1, -0.065], [0.11, -0.065], [0.11, 0.065], [-0.1, 0.065]]
#: a 43 kg single-support robot: ankle roll and pitch, hip roll and pitch, a torso
MINI3D = {
    "name": "mini3d", "model": "spatial", "support": MINI3D_FOOT,
    "links": [
        {"name": "sole", "mass": 1.0, "com": [0.0, 0.0, 0.03], "inertia": [0.002, 0, 0, 0.004, 0, 0.005]},
        {"name": "ankle", "parent": "sole", "mass": 0.5, "com": [0, 0, 0], "inertia": [5e-4, 0, 0, 5e-4, 0, 5e-4],
         "joint": {"name": "ankle_roll", "origin": [0, 0, 0.08], "axis": [1, 0, 0], "limits": [-0.5, 0.5]}},
        {"name": "leg", "parent": "ankle", "mass": 10.0, "com": [0.0, 0.0, 0.4], "inertia": [0.6, 0, 0, 0.6, 0, 0.02],
         "joint": {"name": "ankle_pitch", "origin": [0, 0, 0], "axis": [0, 1, 0], "limits": [-1, 1]}},
        {"name": "pelvis", "parent": "leg", "mass": 1.0, "com": [0, 0, 0], "inertia": [1e-3, 0, 0, 1e-3, 0, 1e-3],
         "joint": {"name": "hip_roll", "origin": [0, 0, 0.8], "axis": [1, 0, 0], "limits": [-1, 1]}},
        {"name": "torso", "parent": "pelvis", "mass": 30.0, "com": [0.0, 0.0, 0.3], "inertia": [1.0, 0, 0, 0.9, 0, 0.3],
         "points": {"chest": [0.0, 0.0, 0.4]},
         "joint": {"name": "hip_pitch", "origin": [0, 0, 0], "axis": [0, 1, 0], "limits": [-1.5, 1.5]}},
    ],
}


def spatial_params(n: int, law: str = "nearest", **kw: Any) -> Any:
    """Controller settings for an n-joint 3-D robot: a triple pole at -7 rad/s, dt 1 ms, ``law``."""
    from zmpguard.runtime.params import ControllerParams, triple_pole_gains

    KP, KD, KA = triple_pole_gains(7.0, n)
    kw = {"y_l": -1.0, "y_u": 1.0, **kw}
    return ControllerParams(n=n, KP=KP, KD=KD, KA=KA, dt=1e-3, law=law, **kw)




@pytest.fixture(scope="module")
def paper(h8):
    """The bundled ``one_leg_push_paper`` on humanoid8: ``one_leg_push`` under the paper's weighted law (17)."""
    from zmpguard.runtime.scenario import load_scenario

    return load_scenario("one_leg_push_paper", h8.joint_names, h8.point_names, tuple(h8.support))


def make_short_runs(humanoid):
    """On the humanoid8 build: 1.8 s of the demo robot standing in its initial posture, pushed by 15 N s at the
    shoulder at 0.3 s: with invariance control the ZMP is held at the heel and the robot
    recovers, without it the foot tips."""
    import dataclasses

    from zmpguard.runtime.scenario import Push, load_scenario
    from zmpguard.runtime.simulate import simulate
    from zmpguard.runtime.trajectory import PostureTrajectory

    sc = load_scenario("one_leg_push", humanoid.joint_names, humanoid.point_names, tuple(humanoid.support))
    sc = dataclasses.replace(sc, duration=1.8, trajectory=PostureTrajectory(sc.start),
                             pushes=(Push(0.3, "shoulder", (-15.0, 0.0)),))
    return simulate(humanoid, sc), simulate(humanoid, sc.with_law("off"))




CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-logging=stderr", "--v=0", "--virtual-time-budget=15000", "--hide-scrollbars"]
_skip_without_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get "
                                            "install chromium): the report is not checked in a browser")


def needs_chromium(func):
    """A browser test: marked ``browser`` (the fast tier leaves it out), skipped without Chromium."""
    return pytest.mark.browser(_skip_without_chromium(func))


def chromium(tmp_path: Path, page: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp_path / f"profile-{uuid.uuid4().hex}"  # a fresh profile each time
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args, page.resolve().as_uri()],
                          capture_output=True, text=True, timeout=180)


def console_lines(stderr: str) -> list[str]:
    """Messages the page wrote to the console (errors, CSP violations), as chromium logs them."""
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


def root_attrs(dom: str) -> dict[str, str]:
    tag = re.search(r"<html\b[^>]*>", dom).group(0)
    return dict(re.findall(r'([\w-]+)="([^"]*)"', tag))




def c_compiler() -> str | None:
    return shutil.which("cc") or shutil.which("gcc")


#: the folder, inside the run's build folder, of the standalone objects (:func:`standalone_objects`)
OBJECT_DIR = ".zmpguard-test-objects"


def standalone_objects(sta: Path, opt: str = "-O0") -> list[str]:
    """The standalone C controller of a build (``controller.c`` and the generated
    ``zmpg_controller_gen.c`` in the folder ``sta``) compiled once with ``cc -std=c99 <opt>``,
    keyed by the sources' sha256 and the flags: tests link their own drivers against these
    objects instead of compiling the generated unit again. They live in :data:`OBJECT_DIR` of
    the run's build folder, so a warm build folder keeps them and the run's background builds
    (``tests/prebuild.py``) can make them early; one compile per object (the build step's
    :func:`~zmpguard.codegen.build.key_lock`), published by rename.

    ``-O0`` by default: what the tests check (the outputs, the allocations) does not depend on the
    optimisation level, since without ``-ffast-math`` and FMA contraction (``-std=c99`` turns it off,
    and x86-64's baseline has no FMA) the compiler may not reorder floating-point arithmetic; and
    the 1.5 MB generated unit of humanoid8 compiles in 6 s of CPU at ``-O0`` against 30 s at ``-O2``."""
    from tiers import run_build_root
    from zmpguard.codegen.build import key_lock

    cc = c_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    folder = run_build_root() / OBJECT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name in ("controller.c", "zmpg_controller_gen.c"):
        src = Path(sta) / name
        key = hashlib.sha256(src.read_bytes() + (Path(sta) / "controller.h").read_bytes()
                             + opt.encode()).hexdigest()[:20]
        obj = folder / f"{src.stem}-{key}.o"
        if not obj.exists():
            with key_lock(folder, obj.name):  # another process may be compiling it: wait, then reuse
                if not obj.exists():
                    tmp = obj.with_suffix(f".{os.getpid()}.tmp.o")
                    subprocess.run([cc, "-std=c99", opt, f"-I{sta}", "-c", str(src), "-o", str(tmp)], check=True,
                                   capture_output=True, timeout=900)
                    os.replace(tmp, obj)
        out.append(str(obj))
    return out


STANDALONE_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "controller.h"
int main(int argc, char** argv) {
  FILE* f = fopen(argv[1], "rb");
  FILE* g = fopen(argv[2], "wb");
  double p[ZMPG_CTRL_NP], q0[ZMPG_CTRL_N], row[2 * ZMPG_CTRL_N + ZMPG_CTRL_NDES], tau[ZMPG_CTRL_N];
  long steps, k;
  zmpg_ctrl c;
  if (!f || !g || argc < 3) return 3;
  if (fread(&steps, sizeof steps, 1, f) != 1 || fread(p, sizeof(double), ZMPG_CTRL_NP, f) != ZMPG_CTRL_NP
      || fread(q0, sizeof(double), ZMPG_CTRL_N, f) != ZMPG_CTRL_N) return 4;
  if (zmpg_ctrl_init(&c, p) || zmpg_ctrl_reset(&c, q0, NULL, NULL)) return 5;
  for (k = 0; k < steps; ++k) {
    if (fread(row, sizeof(double), 2 * ZMPG_CTRL_N + ZMPG_CTRL_NDES, f) != 2 * ZMPG_CTRL_N + ZMPG_CTRL_NDES) return 6;
    if (zmpg_ctrl_step(&c, row, row + ZMPG_CTRL_N, row + 2 * ZMPG_CTRL_N, tau)) return 7;
    fwrite(tau, sizeof(double), ZMPG_CTRL_N, g);
    fwrite(&c.log[ZMPG_LOG_R], sizeof(double), 1, g);
  }
  fclose(f);
  fclose(g);
  return 0;
}
"""


def run_standalone(b, sc, res, tmp_path: Path) -> np.ndarray:
    """Compile the build's standalone C controller with ``STANDALONE_DRIVER`` and run it on the measured
    (q, q') of ``res``; returns one row per step: the torque command and the logged ZMP r."""
    sta = Path(b.path) / "standalone"
    (tmp_path / "drv.c").write_text(STANDALONE_DRIVER)
    exe = tmp_path / "drv"
    subprocess.run([c_compiler(), "-std=c99", "-O2", f"-I{sta}", "-o", str(exe), str(tmp_path / "drv.c"),
                    *standalone_objects(sta), "-lm"], check=True, capture_output=True, timeout=300)
    N = sc.n_steps
    des = sc.trajectory.sample(np.arange(N) * sc.dt)
    with open(tmp_path / "in.bin", "wb") as f:
        np.array([N], dtype=np.int64).tofile(f)
        sc.params(b).astype(float).tofile(f)
        sc.start.astype(float).tofile(f)
        np.hstack([res.q[:N], res.qd[:N], des.T]).astype(float).tofile(f)
    subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], check=True)
    return np.fromfile(tmp_path / "out.bin").reshape(N, b.n + 1)


@functools.lru_cache(maxsize=None)
def make_build(robot: str) -> Any:
    """The compiled build of a bundled robot, loaded once per session."""
    from zmpguard.runtime.library import load_build

    return load_build(robot)


@functools.lru_cache(maxsize=None)
def _symbolic_model(robot: str) -> Any:
    from zmpguard.codegen.model import build_model

    return build_model(robot)


def zmp_numeric(q: float, qd: float, qdd: float) -> float:
    """The single-joint robot's ZMP (m) from the symbolic model, evaluated numerically."""
    return float(_symbolic_model("single_joint").zmp([q], [qd], [qdd]))


def qdd_by_brentq(q: float, qd: float, rstar: float) -> float:
    """Solve r(q, q', q'') = r* for q'' with the numerically evaluated model ZMP."""
    from scipy.optimize import brentq

    # r(q'') is a ratio of affine functions with a pole where f_z = 0; bracket on the
    # physical side (f_z > 0, foot pressed onto the ground), where it is monotone.
    wrench = _symbolic_model("single_joint").ground_wrench
    fz0 = float(wrench([q], [qd], [0.0])[2])
    slope = float(wrench([q], [qd], [1.0])[2]) - fz0
    g = lambda a: zmp_numeric(q, qd, a) - rstar  # noqa: E731
    if abs(slope) <= 1e-12:
        return brentq(g, -1e4, 1e4, xtol=1e-13, rtol=1e-14)
    pole = -fz0 / slope
    eps = 1e-9 * (1 + abs(pole))
    up, down = (pole + eps, pole + 1e5), (pole - 1e5, pole - eps)
    # The far side (f_z < 0, the foot would lift) is only reached by fallen states.
    for lo, hi in ((up, down) if slope > 0 else (down, up)):
        if g(lo) * g(hi) < 0:
            return brentq(g, lo, hi, xtol=1e-13, rtol=1e-14)
    raise AssertionError(f"no q'' with r = {rstar} at q = {q}, q' = {qd}")


def run_with_disturbance(build, sc, d0, steps, delay=0, kick_at=None, kick=None):
    """The plug-in :class:`~zmpguard.runtime.controller.Controller` on the model's own RK4 plant with the
    constant unmodelled joint torque ``d0`` (``M q'' + n = tau + d0``: the plant steps ``(q, q', tau + d0)``
    with ``v + K d0``), the measurements ``delay`` steps old; after step ``kick_at`` the joint rates jump by
    ``kick`` (rad/s, a push). Returns the true joint angles (steps + 1, n), the commands and the controller."""
    import numpy as np

    from zmpguard.runtime.controller import Controller

    n = build.n
    ctl = Controller(build, sc, record=True)
    ctl.reset(sc.start)
    plant = build.function("plant_step")
    K = np.array([float(lk["joint"]["K"]) for lk in build.description["links"][1:]])
    xp = np.concatenate([sc.start, np.zeros(n), ctl.tau + d0])
    Q, V, meas = [xp[:n].copy()], [], [(xp[:n].copy(), xp[n:2 * n].copy())] * (delay + 1)
    for k in range(steps):
        meas = meas[1:] + [(xp[:n].copy(), xp[n:2 * n].copy())]
        q, qd = meas[0]
        v = ctl.step_v(k * sc.dt, q, qd)
        V.append(v)
        xp = flat(plant(xp, v + K * d0, sc.dt))
        if kick_at == k:
            xp[n:2 * n] += kick
        Q.append(xp[:n].copy())
    return np.array(Q), np.array(V), ctl

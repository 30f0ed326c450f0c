"""A commented scenario template for any robot, with a balanced start posture.

``zmpguard scenario init ROBOT -o S.yaml [--com-x X]`` writes the text of
:func:`scenario_template`: every scenario key with its unit and meaning, a push
at the robot's highest named point, and a posture whose centre of mass sits
over ``x = com_x`` (world, m; default mid-foot) solved by
:func:`solve_com_posture`.

The solve is exact and needs no iteration. Turning the *balance joint* j (by
default the joint at the stance foot that carries the most mass) by an angle a
turns its whole subtree rigidly about the joint position o_j. With the subtree's
mass m_s and its CoM at ``o_j + d`` (world, at the base posture), the robot's CoM x
becomes ``(C + m_s (o_jx + d_x cos a + d_z sin a)) / m_total``, where C collects the
links that do not move. ``d_x cos a + d_z sin a = rho cos(a - beta)`` with
``rho = |d|`` and ``beta = atan2(d_z, d_x)``, so ``a = beta +- acos(target /
rho)``; of the two, the one within the joint limits and nearest the base posture
is taken, and a posture that puts a body point below the ground is refused.

Every joint of the posture stays :data:`LIMIT_MARGIN` inside its limits (or a
quarter of its range, when that is smaller; :func:`inner_limits`): the other
joints start at the point of that inner range nearest 0 (a knee whose range
starts at 0 is bent by the margin, off its stop), and the balance joint's
angle must lie in it too. A joint on its stop could not move away from it in
the first step of a push, and a controller that keeps the joints inside their
limits would have nothing left to act with.
The kinematics are the NumPy ones of :mod:`zmpguard.codegen.validity` (no
CasADi); tests check the CoM against the symbolic model.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from zmpguard.codegen.validity import center_of_mass, to_world, world_frames
from zmpguard.runtime.errors import ScenarioError

if TYPE_CHECKING:  # pragma: no cover
    from zmpguard.codegen.description import RobotDescription

__all__ = ["solve_com_posture", "find_com_posture", "point_positions", "scenario_template", "write_template",
           "LIMIT_MARGIN", "inner_limits"]

#: a body point may sit this far below z = 0 (m) and still count as above the ground
_GROUND_TOL = 1e-9
#: every joint of a template's posture stays this far (rad) inside its limits
LIMIT_MARGIN = 0.05


def inner_limits(lower: "Sequence[float] | np.ndarray", upper: "Sequence[float] | np.ndarray",
                 margin: float = LIMIT_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """The limits moved inwards by ``margin`` (rad), or by a quarter of the range when
    that is smaller (a narrow joint keeps half its range): ``(lower', upper')``."""
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    m = np.minimum(margin, 0.25 * (hi - lo))
    return lo + m, hi - m


def _base_posture(desc: "RobotDescription", margin: float) -> np.ndarray:
    """Each joint at the point of its inner range (:func:`inner_limits`) nearest 0."""
    lo, hi = inner_limits(*np.array(desc.limits, dtype=float).reshape(-1, 2).T, margin)
    return np.clip(np.zeros(desc.n_dof), lo, hi)


def point_positions(desc: "RobotDescription", q: "np.ndarray | Sequence[float]") -> dict[str, np.ndarray]:
    """World (x, z), m, of every named point at posture q."""
    theta, org = world_frames(desc, np.asarray(q, dtype=float).reshape(1, -1))
    out = {}
    for k, lk in enumerate(desc.links):
        for name, p in lk.points.items():
            out[name] = org[0, k] + to_world(theta[0, k], p)
    return out


def _balance_joint(desc: "RobotDescription", joint: str | None) -> int:
    if desc.n_dof == 0:
        raise ScenarioError(f"robot {desc.name!r} has no joints (only its stance foot): nothing to balance or "
                            "simulate; give it at least one joint", "robot")
    if joint is not None:
        if joint not in desc.joint_names:
            raise ScenarioError(f"unknown joint {joint!r}; joints: {', '.join(desc.joint_names)}", "joint")
        return desc.joint_names.index(joint)
    # The heaviest subtree hanging off the stance foot.
    subtree_mass = {}
    for i, lk in enumerate(desc.joint_links):
        if lk.parent == desc.root.name:
            names, k = [lk.name], 0
            while k < len(names):
                names.extend(c.name for c in desc.links if c.parent == names[k])
                k += 1
            subtree_mass[i] = sum(c.mass for c in desc.links if c.name in names)
    return max(subtree_mass, key=lambda i: subtree_mass[i])


def solve_com_posture(
    desc: "RobotDescription",
    com_x: float | None = None,
    base: "Mapping[str, float] | None" = None,
    joint: str | None = None,
    margin: float = LIMIT_MARGIN,
) -> np.ndarray:
    """A posture (rad, order of q) whose whole-robot CoM is at world x = ``com_x`` (m).

    ``base`` (joint name -> rad; the others at the point of their inner range
    nearest 0, :func:`inner_limits`) fixes every joint but the balance joint
    ``joint`` (default: the joint at the stance foot carrying the most mass),
    which is solved in closed form (see the module docstring) within its limits
    less ``margin``. ``com_x`` defaults to the middle of the support and must
    lie within it.
    """
    heel, toe = desc.support
    target = 0.5 * (heel + toe) if com_x is None else float(com_x)
    if not math.isfinite(target) or not heel <= target <= toe:
        raise ScenarioError(f"{target:g} m is outside the foot [{heel:g}, {toe:g}] m; the CoM must stand over "
                            "the support", "com_x")
    q = _base_posture(desc, margin)
    for name, v in (base or {}).items():
        if name not in desc.joint_names:
            raise ScenarioError(f"unknown joint {name!r}; joints: {', '.join(desc.joint_names)}", "base")
        q[desc.joint_names.index(name)] = float(v)
    j = _balance_joint(desc, joint)
    lk = desc.joint_links[j]
    s = lk.joint.axis  # type: ignore[union-attr]
    q[j] = 0.0
    # Subtree of the balance joint and the rest, at the base posture with q_j = 0.
    names, k = [lk.name], 0
    while k < len(names):
        names.extend(c.name for c in desc.links if c.parent == names[k])
        k += 1
    theta, org = world_frames(desc, q.reshape(1, -1))
    coms = np.array([org[0, i] + to_world(theta[0, i], c.com) for i, c in enumerate(desc.links)])
    masses = np.array([c.mass for c in desc.links])
    inside = np.array([c.name in names for c in desc.links])
    m_total, m_s = masses.sum(), masses[inside].sum()
    o = org[0, j + 1]
    d = (masses[inside] @ coms[inside]) / m_s - o
    rest_x = float(masses[~inside] @ coms[~inside, 0])
    # Turning the subtree by the world angle a (= s q_j) about o maps d to E(a) d, whose x is
    # d_x cos a + d_z sin a = rho cos(a - beta).
    want = (target * m_total - rest_x) / m_s - o[0]
    rho, beta = math.hypot(d[0], d[1]), math.atan2(d[1], d[0])
    lo_in, hi_in = inner_limits([lk.joint.lower], [lk.joint.upper], margin)  # type: ignore[union-attr]
    lo, hi = float(lo_in[0]), float(hi_in[0])
    name = desc.joint_names[j]
    if rho == 0.0 or abs(want) > rho:
        raise ScenarioError(f"no angle of joint {name!r} puts the CoM over x = {target:g} m (the part it turns "
                            f"reaches x in [{o[0] - rho:.4g}, {o[0] + rho:.4g}] m about the joint); choose another "
                            "--com-x or balance joint", "com_x")
    candidates = []
    for sign in (1.0, -1.0):
        a = beta + sign * math.acos(want / rho)
        qj = s * a
        # the same physical angle, wrapped to the interval nearest 0
        qj = (qj + math.pi) % (2 * math.pi) - math.pi
        if lo <= qj <= hi:
            candidates.append(qj)
    if not candidates:
        raise ScenarioError(f"joint {name!r} would have to leave its limits less {margin:g} rad, [{lo:.4g}, "
                            f"{hi:.4g}] rad, to put the CoM over x = {target:g} m; choose another --com-x", "com_x")
    below = None
    for qj in sorted(candidates, key=abs):
        q[j] = qj
        pts = point_positions(desc, q)
        low = [p for p, xz in pts.items() if p not in desc.root.points and xz[1] < -_GROUND_TOL]
        if not low:
            return q
        below = low
    raise ScenarioError(f"the balanced posture puts point(s) {', '.join(below or [])} below the ground; give a "
                        "base posture or another balance joint", "com_x")


def _points_and_jacobians(desc: "RobotDescription", q: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Body points (not on the stance foot): names, world z (m) and dz/dq.

    Column j of a point's Jacobian is ``s_j (p_z - o_jz, -(p_x - o_jx))`` for the
    joints j on its path (a rotation about +y through o_j)."""
    theta, org = world_frames(desc, q.reshape(1, -1))
    index = {lk.name: k for k, lk in enumerate(desc.links)}
    names, z, J = [], [], []
    for k, lk in enumerate(desc.links):
        if lk.parent is None:
            continue
        path, cur = [], lk
        while cur.parent is not None:
            path.append(index[cur.name])
            cur = desc.links[index[cur.parent]]
        for pname, p in lk.points.items():
            xz = org[0, k] + to_world(theta[0, k], p)
            row = np.zeros(desc.n_dof)
            for m in path:
                s = desc.links[m].joint.axis  # type: ignore[union-attr]
                row[m - 1] = -s * (xz[0] - org[0, m, 0])
            names.append(pname)
            z.append(xz[1])
            J.append(row)
    return names, np.array(z), np.array(J).reshape(len(names), desc.n_dof)


def _com_x_and_gradient(desc: "RobotDescription", q: np.ndarray) -> tuple[float, np.ndarray]:
    """Whole-robot CoM x (m) and its gradient: ``sum_k m_k dc_kx/dq / m_total`` with
    ``dc_kx/dq_j = s_j (c_kz - o_jz)``."""
    theta, org = world_frames(desc, q.reshape(1, -1))
    index = {lk.name: k for k, lk in enumerate(desc.links)}
    m_total = desc.total_mass
    x, g = 0.0, np.zeros(desc.n_dof)
    for k, lk in enumerate(desc.links):
        c = org[0, k] + to_world(theta[0, k], lk.com)
        x += lk.mass * c[0]
        cur = lk
        while cur.parent is not None:
            m = index[cur.name]
            g[m - 1] += lk.mass * desc.links[m].joint.axis * (c[1] - org[0, m, 1])  # type: ignore[union-attr]
            cur = desc.links[index[cur.parent]]
    return x / m_total, g / m_total


#: clearance (m) the posture search keeps between body points and the ground
CLEARANCE = 0.02


def find_com_posture(desc: "RobotDescription", com_x: float | None = None, joint: str | None = None,
                     margin: float = LIMIT_MARGIN) -> np.ndarray:
    """A posture with the CoM over world x = ``com_x`` (m), every body point above the
    ground and every joint ``margin`` rad inside its limits (:func:`inner_limits`).

    First the closed form of :func:`solve_com_posture` from the base posture (each
    joint nearest 0 within its inner range). When that puts a body point below the
    ground (a leg hanging beside the stance leg touches it once the body leans) or
    needs the balance joint outside its inner range, the posture nearest the base
    one (least squares in q) with the CoM at ``com_x``, every body point at least
    ``CLEARANCE`` above the ground and every joint within its inner range, by SLSQP
    with the exact gradients above.
    """
    try:
        return solve_com_posture(desc, com_x, joint=joint, margin=margin)
    except ScenarioError as exc:
        if exc.field != "com_x" or ("below the ground" not in str(exc) and "leave its limits" not in str(exc)):
            raise
        first = exc
    from scipy.optimize import minimize

    heel, toe = desc.support
    target = 0.5 * (heel + toe) if com_x is None else float(com_x)
    j = _balance_joint(desc, joint)
    base = _base_posture(desc, margin)
    q0 = base.copy()
    lo_v, hi_v = inner_limits(*np.array(desc.limits, dtype=float).reshape(-1, 2).T, margin)
    # start from the closed form ignoring the ground: the same solve, points unchecked
    for qj in np.linspace(lo_v[j], hi_v[j], 201):
        q0[j] = qj
        if abs(_com_x_and_gradient(desc, q0)[0] - target) < 1e-3:
            break
    cons = [
        {"type": "eq", "fun": lambda q: np.array([_com_x_and_gradient(desc, q)[0] - target]),
         "jac": lambda q: _com_x_and_gradient(desc, q)[1].reshape(1, -1)},
        {"type": "ineq", "fun": lambda q: _points_and_jacobians(desc, q)[1] - CLEARANCE,
         "jac": lambda q: _points_and_jacobians(desc, q)[2]},
    ]
    res = minimize(lambda q: float((q - base) @ (q - base)), q0, jac=lambda q: 2 * (q - base), method="SLSQP",
                   constraints=cons, bounds=list(zip(lo_v, hi_v)), options={"maxiter": 200, "ftol": 1e-12})
    q = np.asarray(res.x, dtype=float)
    names, z, _ = _points_and_jacobians(desc, q)
    ok = (abs(_com_x_and_gradient(desc, q)[0] - target) < 1e-6 and np.all(z >= -_GROUND_TOL)
          and bool(np.all((lo_v - 1e-9 <= q) & (q <= hi_v + 1e-9))))
    if not ok:
        raise first
    return np.clip(q, lo_v, hi_v)


def _f(x: float) -> str:
    """A float as short YAML text that reads back as the same number."""
    text = repr(float(x))
    return text if ("." in text or "e" in text or "n" in text) else text + ".0"


def _posture_text(desc: "RobotDescription", q: np.ndarray) -> str:
    return "{" + ", ".join(f"{n}: {_f(round(float(v), 6))}" for n, v in zip(desc.joint_names, q)) + "}"


def scenario_template(desc: "RobotDescription", com_x: float | None = None, joint: str | None = None,
                      name: str | None = None) -> str:
    """The text of a commented scenario for ``desc`` whose start posture has its
    CoM over world x = ``com_x`` (m; default mid-foot). It loads with
    :func:`zmpguard.runtime.scenario.load_scenario` as it is."""
    q = np.round(find_com_posture(desc, com_x, joint=joint), 6)
    com = center_of_mass(desc, q)
    heel, toe = desc.support
    pts = point_positions(desc, q)
    body = {p: xz for p, xz in pts.items() if p not in desc.root.points}
    top = max(body, key=lambda p: body[p][1]) if body else None
    impulse = round(0.05 * desc.total_mass, 3)  # 5 cm/s of the whole body: a gentle example push
    balance = desc.joint_names[_balance_joint(desc, joint)]
    sc_name = name or f"{desc.name}_scenario"
    lines = [
        f"# Scenario for {desc.name} ({desc.n_dof} joint{'s' if desc.n_dof != 1 else ''}, "
        f"{desc.total_mass:.4g} kg), written by",
        "# `zmpguard scenario init`. Units are SI: s, rad, m, N s. Every key is optional",
        "# unless marked; see the README section \"Scenario files\" for the full format.",
        "#",
        f"# The start posture has the robot's CoM over x = {com[0]:.4f} m (the support is",
        f"# [{heel:g}, {toe:g}] m), balanced with joint {balance}; every joint is at least",
        f"# {LIMIT_MARGIN:g} rad inside its limits (or a quarter of its range), off its stops.",
        f"name: {sc_name}",
        f"robot: {desc.name}",
        "description: A template; edit the postures, the trajectory and the pushes.",
        "duration: 4.0            # s, length of the run",
        "dt: 0.001                # s, controller and RK4 step (duration / dt <= 1,000,000 steps)",
        "postures:                # rad by joint name; joints left out are 0; within the joint limits",
        f"  initial: {_posture_text(desc, q)}",
        "start: initial           # the posture at t = 0, at rest (a name from postures, or a mapping)",
        "trajectory: []           # blends in order, each ending at rest, within the duration, e.g.",
        "#  - {posture: initial, start: 0.5, duration: 1.5}",
        "gains: {omega: 7.0}      # rad/s: jerk-form gains with a triple pole at -omega (or KP, KD, KA)",
        "controller:",
        "  law: weighted          # off | min-norm | nearest | weighted (eqs. (14), (15), (17))",
        "  weights: {}            # joint name -> weight of the weighted law (others 1)",
        "  switching: predictive  # predictive | paper (eq. (12) on the sampled ZMP)",
        "  gamma: 0.0             # 1/s, recovery gain of the paper switching",
        "  sing_tol: 1.0e-12      # a^T W^2 a below this: singular, nominal control",
        f"bounds: [{_f(heel)}, {_f(toe)}]   # m, ZMP bounds y_l, y_u within the support (default: the support)",
    ]
    if top is not None:
        lines += [
            "pushes:                  # impulses (N s, world x and z) at named points; t in [0, duration)",
            f"  - {{t: 2.0, point: {top}, impulse: [{_f(-impulse)}, 0.0]}}",
        ]
    else:
        lines += ["pushes: []               # impulses (N s, world x and z) at named points: {t, point, impulse}"]
    return "\n".join(lines) + "\n"


def write_template(robot: str, out: str, com_x: float | None = None, joint: str | None = None,
                   force: bool = False, support: "tuple[float, float] | None" = None,
                   com_y: float | None = None) -> dict:
    """Write :func:`scenario_template` for ``robot`` (name or description file) to
    ``out`` (atomically; an existing file only with ``force``); returns what was written.

    A spatial robot gets the 3-D template of
    :func:`zmpguard.codegen.spatial_posture.spatial_scenario_template`, its CoM over
    ``(com_x, com_y)`` (m, sole frame; default the support polygon's centroid); ``joint`` is
    planar only (the one balance joint)."""
    from pathlib import Path

    from zmpguard.codegen.description import load_description
    from zmpguard.runtime.files import atomic_write, check_new_target
    from zmpguard.runtime.inputs import safe_stem
    from zmpguard.runtime.kinds import SPATIAL, kind_of

    check_new_target(out, force, "-o")  # refused before any work
    desc = load_description(robot, support=support)
    path = Path(out)
    # the scenario's name becomes a file stem: a plain one, whatever the file is called
    name = safe_stem(path.stem, "scenario")
    if kind_of(desc) == SPATIAL:
        from zmpguard.codegen.spatial_posture import spatial_scenario_template

        if joint is not None:
            raise ScenarioError("--joint is planar (the one balance joint); a 3-D posture moves every joint "
                                "within its limits: give --com-x and --com-y", "joint")
        target = None
        if com_x is not None or com_y is not None:
            V = np.asarray(desc.support, dtype=float)
            c = V.mean(axis=0)
            target = (c[0] if com_x is None else com_x, c[1] if com_y is None else com_y)
        text, info = spatial_scenario_template(desc, target, name=name)
        check_new_target(path, force, "-o")  # a regular file or a new name; an existing one only with --force
        atomic_write(path, lambda f: f.write(text))
        return {"path": str(path), **info, "support_polygon": [list(v) for v in desc.support]}
    if com_y is not None:
        raise ScenarioError("--com-y is for 3-D robots; a planar robot's CoM is placed along x (--com-x)", "com_y")
    text = scenario_template(desc, com_x=com_x, joint=joint, name=name)
    check_new_target(path, force, "-o")  # a regular file or a new name; an existing one only with --force
    atomic_write(path, lambda f: f.write(text))
    q = find_com_posture(desc, com_x, joint=joint)
    return {"path": str(path), "robot": desc.name, "com_x": float(center_of_mass(desc, np.round(q, 6))[0]),
            "support": [desc.support[0], desc.support[1]], "posture": dict(zip(desc.joint_names, map(float, q)))}

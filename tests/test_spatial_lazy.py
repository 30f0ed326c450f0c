"""The 3-D controller's nominal pass decides whether the rows and the QP run (issue 31).

The step first evaluates each condition's value and its one-step prediction under
``u_nom``; only if one could bind does it form the rows and solve the QP, and the joint and
motor limits' tests and rows sit behind a branch on their enables. These tests check that
the shortcuts never change the output: the lazy controller against the same controller with
the rows always formed, bitwise, on states whose bounds sit near the state (so that rows
switch on and off), in both switching modes and every law; and the closed loop, whose first
RK4 stage is the controller's own q'', against the controller then the plant step."""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.codegen import build_model
from zmpguard.codegen.control_spatial import spatial_control_functions, spatial_controller_function
from zmpguard.codegen.spatial_description import parse_spatial
from zmpguard.runtime.params import CONDITIONS, LAWS, ControllerParams, offsets, split, triple_pole_gains
from zmpguard.runtime.spatial import pack_spatial_params, spatial_log_layout, spatial_param_layout

from helpers import MINI3D

RNG = np.random.default_rng(31)


@pytest.fixture(scope="module")
def trio():
    model = build_model(parse_spatial(MINI3D))
    lazy = spatial_controller_function(model, lazy=True)
    full = spatial_controller_function(model, lazy=False)
    inner = {f.name(): f for f in lazy.find_functions()}
    lim = inner["spatial_limits_could"]
    o_law = offsets(spatial_param_layout(model.n, len(MINI3D["support"])))["law"][0]

    def maybe(xp, des, p) -> bool:
        """the nominal pass's verdict: could any row bind (the limits' tests only with a limit on)"""
        capture = p[int(o_law)] == LAWS["capture"]
        out = inner["spatial_controller_nominal_capture" if capture else "spatial_controller_nominal"](xp, des, p)
        return float(out[1]) > 0.5 or (float(out[2]) > 0.5 and float(lim(xp, p, out[0])) > 0.5)

    return model, lazy, full, maybe


def _out(f, *args):
    return [np.array(x, dtype=float).ravel() for x in f(*args)]


def _params(model, q, qd, tau, v, near: bool, law: str, switching: str, limits: bool) -> np.ndarray:
    n = model.n
    KP, KD, KA = triple_pole_gains(7.0, n)

    def off(lo, hi, size=n):
        return RNG.uniform(lo, hi, size) if near else RNG.uniform(5 * hi, 20 * hi, size)

    cp = ControllerParams(n=n, KP=KP, KD=KD, KA=KA, y_l=-1.0, y_u=1.0, dt=1e-3, law=law, switching=switching,
                          gamma=5.0, w=RNG.uniform(0.5, 2.0, n),
                          enabled=CONDITIONS if limits else ("contact", "friction"),
                          f_min=float(RNG.uniform(5.0, 50.0)), mu=float(RNG.uniform(0.3, 1.0)),
                          q_lo=q - off(-0.02, 0.2), q_hi=q + 0.03 + off(0.0, 0.2), qd_max=np.maximum(np.abs(qd) + off(-0.1, 1.0), 0.05),
                          tau_max=np.maximum(np.abs(tau) + off(-5.0, 20.0), 1.0),
                          v_max=np.maximum(np.abs(v) + off(-20.0, 100.0), 1.0))
    return pack_spatial_params(cp, MINI3D["support"], float(RNG.uniform(0.0, 0.02)), 0.05)


@pytest.mark.heavy
def test_lazy_step_is_the_full_step_bitwise(trio):
    """Random states (some with the ZMP near or past an edge or a corner, some at rest) and
    parameters with every limit on near the state, or off: the lazy step and the full step
    agree bitwise; states that skip the rows, that form them without a QP, and that solve
    the QP all occur."""
    model, lazy, full, could = trio
    n = model.n
    lay = spatial_log_layout(n, len(MINI3D["support"]))
    seen = {"skipped": 0, "rows": 0, "qp": 0}
    for k in range(160):
        q = RNG.uniform(-0.1, 0.1, n)
        qd = RNG.normal(scale=0.6 if k % 3 else 0.01, size=n)
        tau = np.asarray(model.inverse_dynamics(q, np.zeros(n), np.zeros(n))).ravel() + (
            RNG.uniform(-25, 25, n) if k % 3 else RNG.uniform(-0.1, 0.1, n))
        xp = np.r_[q, qd, tau]
        des = np.r_[q + RNG.normal(scale=0.02, size=n), RNG.normal(scale=0.05, size=3 * n)] if k % 4 else \
            np.r_[q, np.zeros(3 * n)]
        qdd = np.asarray(model.forward_dynamics(q, qd, tau)).ravel()
        v = np.asarray(model.v_of_u(q, qd, qdd, np.zeros(n))).ravel()
        p = _params(model, q, qd, tau, v, near=k % 2 == 0,
                    law=["nearest", "weighted", "capture", "min-norm", "off"][k % 5 if k % 7 else 4],
                    switching="paper" if k % 5 == 0 else "predictive", limits=k % 4 != 1)
        a, b = _out(lazy, xp, des, p), _out(full, xp, des, p)
        assert all(np.array_equal(x, y) for x, y in zip(a, b)), k
        maybe = could(xp, des, p)
        steps = split(a[2], lay)["qp_steps"][0]
        seen["qp" if steps > 0 else ("rows" if maybe else "skipped")] += 1
        if not maybe:
            # what the nominal pass returns is the step's output: u = u_nom
            assert np.array_equal(a[1], split(a[2], lay)["u_nom"])
    assert seen["skipped"] >= 10 and seen["qp"] >= 10 and seen["rows"] >= 1, seen


@pytest.mark.heavy
def test_closed_loop_starts_the_plant_from_the_controllers_qdd(trio):
    """The closed loop reuses the controller's q'' (L^T D L) as its first RK4 stage, then the
    plant's right-hand side (articulated-body q''): its next state is that RK4 step at the
    controller's v, bitwise, and the plant step's from the state alone to rounding (its first
    stage takes the articulated-body q'' as well)."""
    model = trio[0]
    n = model.n
    F = spatial_control_functions(model)
    K = np.asarray(model.description.motor_K, dtype=float)
    o_qdd = offsets(spatial_log_layout(n, len(MINI3D["support"])))["qdd"][0]
    for k in range(12):
        q = RNG.uniform(-0.1, 0.1, n)
        qd = RNG.normal(scale=0.5, size=n)
        tau = np.asarray(model.inverse_dynamics(q, np.zeros(n), np.zeros(n))).ravel() + RNG.uniform(-20, 20, n)
        xp = np.r_[q, qd, tau]
        des = np.r_[q, np.zeros(3 * n)]
        qdd = np.asarray(model.forward_dynamics(q, qd, tau)).ravel()
        v = np.asarray(model.v_of_u(q, qd, qdd, np.zeros(n))).ravel()
        p = _params(model, q, qd, tau, v, near=True, law="nearest", switching="predictive", limits=bool(k % 2))
        v_c, _u, log = _out(F["controller"], xp, des, p)
        xn, log2 = _out(F["closed_loop"], xp, des, p)
        assert np.array_equal(log, log2)
        assert np.array_equal(log[o_qdd:o_qdd + n], qdd)  # the controller's q'' is the model's
        h = 1e-3

        def rhs(x):
            return np.asarray(F["plant_rhs"](x, v_c), dtype=float).ravel()

        k1 = np.r_[qd, qdd, v_c - K * tau]
        k2 = rhs(xp + h / 2 * k1)
        k3 = rhs(xp + h / 2 * k2)
        k4 = rhs(xp + h * k3)
        assert np.array_equal(xn, xp + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        assert np.allclose(xn, np.asarray(F["plant_step"](xp, v_c, h), dtype=float).ravel(), rtol=1e-13, atol=1e-13)
        assert np.allclose(rhs(xp), k1, rtol=1e-11, atol=1e-11)  # the two forward dynamics agree
    # and the plant step itself still runs its four stages from the state alone
    assert sum(1 for f in F["plant_step"].find_functions() if f.name() == "plant_rhs") == 1


def test_the_qp_without_limits_is_the_qp_with_limits_that_never_bind(trio):
    """With no limit enabled the step solves the QP over the rows of priority 1 alone; with
    every limit enabled but far from the state (never violated, so never picked) it solves
    the full QP: the same iterates, so the same output bitwise, while the QP runs."""
    model, lazy, _full, _could = trio
    n = model.n
    lay = spatial_log_layout(n, len(MINI3D["support"]))
    KP, KD, KA = triple_pole_gains(7.0, n)
    ran = 0
    for k in range(40):
        q = RNG.uniform(-0.1, 0.1, n)
        qd = RNG.normal(scale=0.8, size=n)
        tau = np.asarray(model.inverse_dynamics(q, np.zeros(n), np.zeros(n))).ravel() + RNG.uniform(-30, 30, n)
        xp, des = np.r_[q, qd, tau], np.r_[q, np.zeros(3 * n)]
        out = []
        for enabled in (("contact", "friction"), CONDITIONS):
            cp = ControllerParams(n=n, KP=KP, KD=KD, KA=KA, y_l=-1.0, y_u=1.0, dt=1e-3,
                                  law="weighted" if k % 2 else "nearest", w=np.linspace(0.5, 2.0, n),
                                  switching="paper" if k % 3 == 0 else "predictive", gamma=5.0, enabled=enabled,
                                  f_min=20.0, mu=0.6, q_lo=q - 50.0, q_hi=q + 50.0, qd_max=np.abs(qd) + 1e3,
                                  tau_max=np.abs(tau) + 1e6, v_max=np.full(n, 1e9))
            out.append(_out(lazy, xp, des, pack_spatial_params(cp, MINI3D["support"], 0.01, 0.05)))
        assert all(np.array_equal(x, y) for x, y in zip(*out)), k
        ran += split(out[0][2], lay)["qp_steps"][0] > 0
    assert ran >= 10, ran


def test_the_nominal_pass_of_the_other_laws_is_the_capture_pass_without_its_rows(trio):
    """The step runs one of two nominal passes by the law: ``law: capture``'s (the held nominal,
    the capture rows' rates and tests) or the others' without them. Under any other law the two
    give the same step output and carried values bitwise, but the capture rows' rates, which
    the other pass carries as zeros (those rows are off)."""
    model, lazy, _full, _could = trio
    n = model.n
    inner = {f.name(): f for f in lazy.find_functions()}
    cap, other = inner["spatial_controller_nominal_capture"], inner["spatial_controller_nominal"]
    skip = inner["spatial_controller_skip"]  # the step's output (v, u, log) from a carry
    differ = np.zeros(cap.size1_out(0), dtype=bool)
    for k in range(60):
        q = RNG.uniform(-0.1, 0.1, n)
        qd = RNG.normal(scale=0.6, size=n)
        tau = np.asarray(model.inverse_dynamics(q, np.zeros(n), np.zeros(n))).ravel() + RNG.uniform(-25, 25, n)
        xp = np.r_[q, qd, tau]
        des = np.r_[q + RNG.normal(scale=0.02, size=n), RNG.normal(scale=0.05, size=3 * n)]
        qdd = np.asarray(model.forward_dynamics(q, qd, tau)).ravel()
        v = np.asarray(model.v_of_u(q, qd, qdd, np.zeros(n))).ravel()
        p = _params(model, q, qd, tau, v, near=True, law=["nearest", "weighted", "min-norm", "off"][k % 4],
                    switching="predictive", limits=k % 2 == 0)
        a, b = _out(cap, xp, des, p), _out(other, xp, des, p)
        for i in (1, 2):  # could bind, limits on
            assert np.array_equal(a[i], b[i]), (k, i)
        for x, y in zip(_out(skip, xp, des, p, a[0]), _out(skip, xp, des, p, b[0])):  # v, u, log
            assert np.array_equal(x, y), k
        differ |= a[0] != b[0]
        assert np.all(b[0][a[0] != b[0]] == 0)
    # what differs is the capture rows' rates alone (GY, kY: 2 n + 2 entries at most)
    assert 0 < differ.sum() <= 2 * n + 2

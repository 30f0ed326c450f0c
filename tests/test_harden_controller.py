"""Issue 29, the plug-in controller, the Python step loop and the raw build calls: bad
measurements, times and parameter vectors are one SimulationError/ParameterError that
names the input, the record is bounded, and the fast path still works (single_joint)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zmpguard.runtime.errors import ParameterError, SimulationError


@pytest.fixture(scope="module")
def sj():
    from zmpguard.runtime.library import load_build

    return load_build("single_joint")


@pytest.fixture(scope="module")
def sc(sj):
    from zmpguard.runtime.scenario import load_scenario_for

    return load_scenario_for(sj, "single_joint_push")


@pytest.fixture()
def ctl(sj, sc):
    from zmpguard.runtime.controller import Controller

    c = Controller(sj, sc)
    c.reset(sc.start)
    return c


BAD_MEASUREMENTS = [
    ("NaN", [math.nan]), ("inf", [math.inf]), ("None", None), ("1e300", [1e300]), ("complex", [1 + 2j]),
    ("two values", [0.0, 0.0]), ("matrix", [[0.0]]), ("text", "0.1"), ("empty", []), ("bool", [True]),
    ("object", [object()]),
]


@pytest.mark.parametrize("which", ["q", "qd"])
@pytest.mark.parametrize("case, value", BAD_MEASUREMENTS, ids=[c for c, _ in BAD_MEASUREMENTS])
def test_step_refuses_bad_measurements(ctl, which, case, value):
    q, qd = [0.0], [0.0]
    args = {"q": value, "qd": qd} if which == "q" else {"q": q, "qd": value}
    tau_before = ctl.tau
    with pytest.raises(SimulationError) as ei:
        ctl.step(0.0, args["q"], args["qd"])
    msg = str(ei.value)
    assert msg.startswith(which) and "\n" not in msg
    np.testing.assert_array_equal(ctl.tau, tau_before)  # nothing changed
    assert ctl.k == 0


@pytest.mark.parametrize("t", [math.nan, math.inf, None, "0", 1 + 0j, True])
def test_step_refuses_bad_times(ctl, t):
    with pytest.raises(SimulationError, match="^t must be"):
        ctl.step(t, [0.0], [0.0])


@pytest.mark.parametrize("t1", [0.0, -0.001])
def test_time_must_move_forward(ctl, t1):
    ctl.step(0.0, [0.0], [0.0])
    with pytest.raises(SimulationError, match="does not come after"):
        ctl.step(t1, [0.0], [0.0])
    ctl.reset([0.0])  # a reset starts the clock again
    ctl.step(0.0, [0.0], [0.0])


def test_des_checked(ctl):
    with pytest.raises(SimulationError, match="^des"):
        ctl.step(0.0, [0.0], [0.0], des=[0.0, 0.0, math.nan, 0.0])
    with pytest.raises(SimulationError, match="^des"):
        ctl.step(0.0, [0.0], [0.0], des=[0.0])


@pytest.mark.parametrize("s0, s1", [(0.0005, 0.0001), (math.nan, 0.001), (0.0, 1.0), (-1.0, 0.0), (0.0, None)])
def test_torque_window_checked(ctl, sc, s0, s1):
    ctl.step(0.0, [0.0], [0.0])
    with pytest.raises(SimulationError, match="^torque"):
        ctl.torque(s0, s1)


def test_reset_names_the_bad_entry(ctl):
    with pytest.raises(SimulationError) as ei:
        ctl.reset([math.nan])
    assert "q0[0]" in str(ei.value) and "got 1" not in str(ei.value)


def test_fast_path_matches_checked(sj, sc):
    """check=False gives bitwise the same torques (only the checks are skipped)."""
    from zmpguard.runtime.controller import Controller

    a, b = Controller(sj, sc), Controller(sj, sc, check=False)
    for c in (a, b):
        c.reset(sc.start)
    rng = np.random.default_rng(1)
    for k in range(50):
        q, qd = rng.normal(0, 0.05, 1), rng.normal(0, 0.2, 1)
        np.testing.assert_array_equal(a.step(k * sc.dt, q, qd), b.step(k * sc.dt, q, qd))


def test_record_is_a_bounded_ring(sj, sc):
    from zmpguard.runtime.controller import RECORD_STEPS, Controller

    c = Controller(sj, sc, record=100)
    c.reset(sc.start)
    for k in range(250):
        c.step(k * sc.dt, [0.0], [0.0])
    h = c.history()
    assert len(h["t"]) == 100 and h["t"][0] == pytest.approx(150 * sc.dt) and h["r"].shape == (100,)
    default = Controller(sj, sc)
    assert default.record_steps == max(sc.n_steps + 1, RECORD_STEPS)
    assert Controller(sj, sc, record=False).history() == {"t": pytest.approx(np.zeros(0))}
    with pytest.raises(SimulationError, match="record"):
        Controller(sj, sc, record=-1)


# ------------------------------------------------------------------ StepLoop
def _loop_inputs(sj, sc, N=20):
    from zmpguard.runtime.simulate import initial_state

    des = sc.trajectory.sample(np.arange(N) * sc.dt)
    return initial_state(sj, sc.start), des, sc.params(sj)


@pytest.mark.parametrize("what", ["xp0 NaN", "des NaN", "p NaN", "xp0 short", "des 1-D", "p complex"])
def test_steploop_checks_its_inputs(sj, sc, what):
    from zmpguard.runtime.steploop import StepLoop

    xp0, des, p = _loop_inputs(sj, sc)
    if what == "xp0 NaN":
        xp0 = xp0.copy(); xp0[0] = np.nan  # noqa: E702
    elif what == "des NaN":
        des = des.copy(); des[0, 3] = np.inf  # noqa: E702
    elif what == "p NaN":
        p = p.copy(); p[0] = np.nan  # noqa: E702
    elif what == "xp0 short":
        xp0 = xp0[:-1]
    elif what == "des 1-D":
        des = des[:, 0]
    else:
        p = p.astype(complex)
    with pytest.raises(SimulationError, match=what.split()[0]):
        StepLoop(sj, xp0, des, p)


def test_steploop_stops_at_a_nan_state(sj, sc):
    from zmpguard.runtime.steploop import StepLoop

    loop = StepLoop(sj, *_loop_inputs(sj, sc))
    loop.run(3)
    loop.state[1] = np.nan  # an event writes garbage
    with pytest.raises(SimulationError, match="step 3") as ei:
        loop.run(1)
    assert ei.value.step == 3 and ei.value.xp.shape[1] == 4


def test_steploop_refuses_to_step_past_its_samples(sj, sc):
    from zmpguard.runtime.steploop import StepLoop

    loop = StepLoop(sj, *_loop_inputs(sj, sc, 10))
    loop.run(10)
    with pytest.raises(SimulationError, match="past the 10 steps"):
        loop.step()
    with pytest.raises(SimulationError, match="steps >= 0"):
        loop.run(-1)


# --------------------------------------------------------- raw parameter vectors
def _offset(sj, name):
    k = 0
    for nm, size in sj.param_layout:
        if nm == name:
            return k
        k += size
    raise KeyError(name)


@pytest.mark.parametrize("name, value, field", [
    ("law", 7, "law"), ("law", 99, "law"), ("switching", -3, "switching"), ("dt", 0.0, "dt"), ("dt", -1e-3, "dt"),
    ("y_l", 0.5, "y_l"), ("gamma", -1.0, "gamma"),
])
@pytest.mark.parametrize("call", ["simulate", "steploop"])
def test_raw_calls_check_the_parameter_codes(sj, sc, name, value, field, call):
    from zmpguard.runtime.steploop import StepLoop

    xp0, des, p = _loop_inputs(sj, sc)
    p = p.copy()
    p[_offset(sj, name)] = value
    with pytest.raises(ParameterError) as ei:
        if call == "simulate":
            sj.simulate(xp0, des, p, des.shape[1])
        else:
            StepLoop(sj, xp0, des, p)
    assert ei.value.field == field


def test_raw_call_fast_path_unchanged(sj, sc):
    xp0, des, p = _loop_inputs(sj, sc)
    a = sj.simulate(xp0, des, p, des.shape[1])
    b = sj.simulate(xp0, des, p, des.shape[1], validate=False)
    np.testing.assert_array_equal(a[0], b[0])

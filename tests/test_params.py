"""The controller-parameter module: one layout, codes, gains, a validated ControllerParams."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from zmpguard.runtime.errors import LibraryError, ParameterError
from zmpguard.runtime.params import (CONDITIONS, LAWS, NO_LIMIT, SWITCHING, ControllerParams, check_manifest_codes,
                                     layout_size, manifest_codes, param_layout, split, triple_pole_gains)


def _p(**kw):
    base = dict(y_l=0.0, y_u=0.3, dt=1e-3, law="weighted")
    base.update(kw)
    return ControllerParams.with_omega(3, 7.0, **base)


def test_triple_pole_gains_place_a_triple_pole():
    KP, KD, KA = triple_pole_gains(7.0, 2)
    # roots of s^3 + KA s^2 + KD s + KP
    roots = np.roots([1.0, KA[0], KD[0], KP[0]])
    np.testing.assert_allclose(roots, -7.0, atol=1e-4)
    np.testing.assert_array_equal(KP, [343.0, 343.0])


@pytest.mark.parametrize("kw, field", [
    (dict(law=99), "law"), (dict(law=float("nan")), "law"), (dict(law="fastest"), "law"),
    (dict(switching=-3), "switching"), (dict(y_l=0.4), "y_l"), (dict(dt=0.0), "dt"),
    (dict(dt=float("nan")), "dt"), (dict(w=[1.0, -1.0, 1.0]), "w"), (dict(mu=0.0), "mu"),
    (dict(enabled=("position",)), "q_lo"), (dict(enabled=("teleport",)), "enabled"),
    (dict(q_lo=[0, 0, 1.0], q_hi=[1, 1, 0.5]), "q_lo")
])
def test_bad_values_are_refused_naming_the_field(kw, field):
    with pytest.raises(ParameterError) as exc:
        _p(**kw)
    assert exc.value.field == field
    assert str(exc.value).startswith(field + ":") and "\n" not in str(exc.value)


def test_gain_vector_of_the_wrong_size_is_refused():
    with pytest.raises(ParameterError, match="^KP:"):
        ControllerParams(n=3, KP=[1.0, 2.0], KD=1.0, KA=1.0, y_l=0.0, y_u=0.3, dt=1e-3)


def test_pack_follows_the_layout_and_round_trips():
    p = _p(enabled=("position", "torque"), q_lo=-1.0, q_hi=[1.0, 2.0, 3.0], tau_max=50.0, law="nearest",
           switching="paper", gamma=2.0)
    vec = p.pack()
    assert vec.size == layout_size(param_layout(3))
    P = split(vec, param_layout(3))
    assert P["law"][0] == LAWS["nearest"] and P["switching"][0] == SWITCHING["paper"]
    np.testing.assert_array_equal(P["enable"], [1.0 if c in ("position", "torque") else 0.0 for c in CONDITIONS])
    np.testing.assert_array_equal(P["q_hi"], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(P["qd_max"], NO_LIMIT)
    back = ControllerParams.from_vector(vec, 3)
    np.testing.assert_array_equal(back.pack(), vec)
    assert back.law == "nearest" and back.enabled == ("position", "torque")
    # a layout naming an unknown entry, or a wrong size, is refused
    with pytest.raises(ParameterError, match="regenerate"):
        p.pack([("KP", 3), ("warp", 1)])
    with pytest.raises(ParameterError, match="regenerate"):
        p.pack([("KP", 4)])


def test_split_works_on_rows_of_a_matrix():
    lay = [("a", 1), ("b", 2)]
    m = np.arange(12.0).reshape(3, 4)
    S = split(m, lay)
    np.testing.assert_array_equal(S["b"], m[1:3])


def test_manifest_codes_are_checked():
    m = {"codes": json.loads(json.dumps(manifest_codes()))}
    check_manifest_codes(m)
    bad = {"codes": {**manifest_codes(), "law": {"off": 0, "weighted": 1}}}
    with pytest.raises(LibraryError, match="regenerate"):
        check_manifest_codes(bad)
    with pytest.raises(LibraryError):
        check_manifest_codes({})


def test_importable_without_casadi():
    code = ("import sys; import zmpguard.runtime.params as p; p.ControllerParams.with_omega(2, 7.0, y_l=0, y_u=1, "
            "dt=1e-3).pack(); assert 'casadi' not in sys.modules, 'casadi imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_control_takes_its_layout_from_here():
    from zmpguard.codegen.control import LAWS as L2, param_layout as pl2
    assert L2 is LAWS and pl2(4) == param_layout(4)  # control takes its layout from here

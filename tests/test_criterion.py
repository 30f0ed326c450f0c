"""The failure criterion's dwell (zmpguard.runtime.running.criterion): a prediction needs the
compiled flag up at every step over FAIL_DWELL, so a one-step transient predicts nothing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zmpguard.runtime.running.criterion import (DWELL_GRID, FAIL_DWELL, OWN_PLANT_DWELL, dwell_steps, sustained,
                                                sustained_onset)


def _brute(mask: list[bool], k: int) -> list[bool]:
    return [i >= k - 1 and all(mask[i - k + 1:i + 1]) for i in range(len(mask))]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.booleans(), max_size=60), st.integers(1, 8))
def test_sustained_is_the_run_length_rule(mask, k):
    assert sustained(np.array(mask, bool), k).tolist() == _brute(mask, k)
    end = sustained(np.array(mask, bool), k, open_end=True).tolist()
    assert end[:-1] == _brute(mask, k)[:-1] and (not mask or end[-1] == mask[-1])


def test_dwell_steps_and_onset():
    assert dwell_steps(0.001) == 6 and dwell_steps(0.001, 0.0) == 1 and dwell_steps(0.002, 0.005) == 4
    assert FAIL_DWELL == 0.005 and OWN_PLANT_DWELL == 0.0 and {FAIL_DWELL, OWN_PLANT_DWELL} <= set(DWELL_GRID)
    t = np.arange(40) * 0.001
    m = np.zeros(40, bool)
    m[10] = True  # one step: the MuJoCo push transient
    assert sustained_onset(t, m, 0.001) is None and sustained_onset(t, m, 0.001, 0.0) == pytest.approx(0.010)
    m[20:26] = True  # held over 5 ms: predicted at its sixth step
    assert sustained_onset(t, m, 0.001) == pytest.approx(0.025)
    assert sustained_onset(t, m) == pytest.approx(0.025)  # dt from the spacing of t
    m[20] = False  # 5 steps only (4 ms): not yet
    assert sustained_onset(t, m, 0.001) is None
    m[26:40] = True
    assert sustained_onset(t, m, 0.001, after=0.027) == pytest.approx(0.032)
    assert sustained_onset(t[:0], m[:0], 0.001) is None
    # a record that stops while the flag is up (the run diverged or fell): held at its last step
    assert sustained_onset(t[:12], m[:12], 0.001) is None
    m[:] = False
    m[37:] = True
    assert sustained_onset(t, m, 0.001) == pytest.approx(0.039)
    assert sustained_onset(t, m, 0.001, open_end=False) is None
    with pytest.raises(ValueError, match="dwell"):
        dwell_steps(0.001, -1.0)


def test_failure_cli_engine_is_for_3d_robots():
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    r = CliRunner().invoke(main, ["failure", "humanoid8", "--samples", "1", "--engine", "mujoco"])
    assert r.exit_code == 2 and "--engine is for 3-D robots" in r.output and "Traceback" not in r.output

"""The speed figures (docs/performance.md) have one source: benchmarks/speed.json, the file the bench wrote
(zmpguard.bench.speed_table renders the block; these tests read files only, no timing)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from zmpguard.bench.common import stats
from zmpguard.bench.run import busy_machine
from zmpguard.bench.speed_table import BEGIN, END, readme_block, replace_block, speed_markdown

ROOT = Path(__file__).resolve().parents[1]


def test_readme_speed_block_is_the_rendering_of_the_results_file():
    R = json.loads((ROOT / "benchmarks" / "speed.json").read_text())
    assert readme_block((ROOT / "docs" / "performance.md").read_text()) == speed_markdown(R)
    # the file holds what the block quotes: both peers of both closed loops (the tail is the tail block's)
    sp, pl = R["spatial_pinocchio_cpp"], R["pinocchio_cpp"]
    for rec in (sp["expert_closed_loop_ratio"], sp["closed_loop_ratio"], pl["expert_ratio_pairs"], pl["ratio_pairs"]):
        assert {"median", "p10", "p25", "p75", "p90"} <= set(rec) and rec["p10"] <= rec["median"] <= rec["p90"]
    assert sp["callgrind_instr_per_step"]["generated"] > 0 and "tail" not in R


def test_stats_quantiles_and_the_block_rendering():
    s = stats(np.arange(1.0, 12.0))  # 1 .. 11
    assert (s["median"], s["p10"], s["p25"], s["p75"], s["p90"], s["min"], s["max"], s["n"]) == (
        6.0, 2.0, 3.5, 8.5, 10.0, 1.0, 11.0, 11)
    ratio = stats([1.4, 1.5, 1.6])
    R = {"robot": "humanoid8", "machine": {"cpus": 2, "loadavg_start": [5.0, 4, 3], "loadavg_end": [7.0, 5, 4]},
         "spatial_pinocchio_cpp": {"generated_closed_loop_step_us": stats([30.0, 31.0]), "closed_loop_ratio": ratio,
                                   "expert_closed_loop_ratio": ratio,
                                   "callgrind_instr_per_step": {"generated": 100.0, "ratio_expert": 2.5}}}
    R["machine"]["busy"] = busy_machine(R)
    assert R["machine"]["busy"] == 7.0 and busy_machine({"machine": {"cpus": 2, "loadavg_start": [0.9]}}) is None
    md = speed_markdown(R)
    assert md.startswith(BEGIN) and md.endswith(END)
    assert "| 1.50x [1.42 .. 1.58] |" in md and "| 2.50x |" in md and "load average 5.0-7.0" in md and "busy" in md
    text = f"intro\n{BEGIN}\nold\n{END}\noutro"
    assert replace_block(text, md) == f"intro\n{md}\noutro"
    with pytest.raises(ValueError, match="no generated block"):
        replace_block("no markers", md)

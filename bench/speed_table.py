"""The speed figures as docs/performance.md quotes them, rendered from one results file.

``benchmarks/run_bench.py --out benchmarks/speed.json --readme docs/performance.md`` (see
:data:`COMMAND`) runs the peer and 3-D peer sections and writes their result; the
docs/performance.md's block between :data:`BEGIN` and :data:`END` is :func:`speed_markdown` of that file,
so that every figure there has one source (``tests/test_speed_figures.py`` checks it). The controller
step's tail has its own block and file (``benchmarks/tail.json``, :func:`zmpguard.bench.tail.tail_markdown`).

Wall-clock figures are medians with their spread over interleaved repeats in one process
(``median [p10 .. p90]``, never the best run); ratios are the peer's time over ours, repeat by
repeat. Callgrind counts (machine instructions, deterministic) sit beside them: on a loaded
machine they are the figures to compare.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Mapping

__all__ = ["speed_markdown", "replace_block", "readme_block", "update_readme", "number", "BEGIN", "END", "COMMAND"]

BEGIN = "<!-- speed figures: generated from benchmarks/speed.json by zmpguard.bench.speed_table; do not edit -->"
END = "<!-- end of speed figures -->"

#: the command that writes benchmarks/speed.json and the block in docs/performance.md
COMMAND = ("python benchmarks/run_bench.py --section peer,spatial_peer --set callgrind=true "
           "--set peer_with_chain=false --out benchmarks/speed.json --readme docs/performance.md")


def _q(d: Mapping[str, Any] | None, spec: str, unit: str = "") -> str:
    """``median [p10 .. p90]`` of a stats record, or a dash."""
    if not d or "median" not in d:
        return "-"
    lo, hi = ("p10", "p90") if "p10" in d else ("min", "max")
    return f"{d['median']:{spec}}{unit} [{d[lo]:{spec}} .. {d[hi]:{spec}}]"


def number(x: Any, spec: str = ",.0f", unit: str = "") -> str:
    """``x`` formatted by ``spec`` with ``unit`` appended, or a dash when it is missing (a generated table's cell)."""
    return "-" if x is None else f"{x:{spec}}{unit}"


def _row(what: str, ours: Mapping[str, Any] | None, spec: str, ratio: Any, expert: Any,
         cg: Mapping[str, Any]) -> str:
    """One row: our time, both peers' wall-clock ratios and instruction ratios, the counts."""
    counts = (f"{number(cg.get('generated'))} / {number(cg.get('pinocchio_cpp'))} / {number(cg.get('pinocchio_cpp_expert'))}"
              if cg else "-")
    return (f"| {what} | {_q(ours, spec, ' us')} | {_q(ratio, '.2f', 'x')} | {number(cg.get('ratio'), '.2f', 'x')} "
            f"| {_q(expert, '.2f', 'x')} | {number(cg.get('ratio_expert'), '.2f', 'x')} | {counts} |")


def _closed_loop_rows(R: Mapping[str, Any]) -> list[str]:
    rows = []
    pl = R.get("pinocchio_cpp") or {}
    if "generated_closed_loop_step_us" in pl:
        rows.append(_row(f"planar closed loop, {R.get('robot')}", pl["generated_closed_loop_step_us"], ".2f",
                         pl.get("ratio_pairs"), pl.get("expert_ratio_pairs"), pl.get("callgrind_instr_per_step") or {}))
    sp = R.get("spatial_pinocchio_cpp") or {}
    robot = sp.get("robot") or (R.get("config") or {}).get("spatial_peer_robot") or "3-D"
    if "generated_closed_loop_step_us" in sp:
        rows.append(_row(f"3-D closed loop, {robot} (after the push)", sp["generated_closed_loop_step_us"], ".1f",
                         sp.get("closed_loop_ratio"), sp.get("expert_closed_loop_ratio"),
                         sp.get("callgrind_instr_per_step") or {}))
        for label, what in (("rest", "at rest"), ("qp", "while the QP runs")):
            c = sp.get(f"controller_{label}")
            if not c:
                continue
            rows.append(_row(f"3-D controller, {robot}, {what} (QP steps: {c.get('qp_steps', 0):g})", c["generated_us"],
                             ".1f", c["ratio"], c["expert_ratio"],
                             sp.get(f"callgrind_instr_per_controller_call_{label}") or {}))
        for label, what in (("rest", "at rest"), ("qp", "after a QP step")):
            c = sp.get(f"plant_step_{label}")
            if c:
                rows.append(_row(f"3-D plant step (RK4), {robot}, {what}", c["generated_us"], ".1f", c["ratio"],
                                 c["expert_ratio"], {}))
    return rows


def speed_markdown(R: Mapping[str, Any]) -> str:
    """The README's speed block (between :data:`BEGIN` and :data:`END`, markers included)
    from a ``run_bench`` result ``R``: the closed loops and the 3-D controller against both
    C++/Pinocchio peers (wall-clock ratios with spread, callgrind counts) and the peers' heap
    allocations (the tail per state is the tail block's, :func:`zmpguard.bench.tail.tail_markdown`)."""
    m = R.get("machine") or {}
    loads = [x[0] for x in [m.get("loadavg_start"), m.get("loadavg_end")] if x]
    loads += [v[k][0] for v in (R.get("section_load") or {}).values() for k in ("before", "after") if v.get(k)]
    load = f"{min(loads):.1f}-{max(loads):.1f}" if loads else "unknown"
    busy = m.get("busy")
    pin = (R.get("pinocchio_cpp") or {}).get("pinocchio") or (R.get("spatial_pinocchio_cpp") or {}).get("pinocchio", "")
    lines = [BEGIN, "",
             f"`{COMMAND}` wrote these figures (`benchmarks/speed.json`, {R.get('measured_at') or 'see the file'}): "
             f"{m.get('cpus')} CPUs, {m.get('compiler')}, {' '.join(m.get('flags') or [])}"
             f"{' (native)' if R.get('native') else ''}, Pinocchio {pin}; 1-minute load average {load} during the "
             "run" + (" (busy: other jobs shared the cores, so wall-clock times are inflated and spread; the "
                      "callgrind counts are deterministic and the figures to compare)." if busy else "."),
             "Wall clock: median [p10 .. p90] over repeats interleaved in one pinned process; a ratio is the peer's "
             "time over ours, repeat by repeat (above 1: ours is faster). Instructions: callgrind, per step or call.",
             "",
             "| | ours | ratio to the project's peer | in instructions | ratio to the expert peer | in instructions "
             "| instructions: ours / project / expert |",
             "|---|---|---|---|---|---|---|", *_closed_loop_rows(R)]
    allocs = []
    for label, key in (("planar", "pinocchio_cpp"), ("3-D", "spatial_pinocchio_cpp")):
        a = (R.get(key) or {}).get("allocations_per_step")
        if a:
            allocs.append(f"{label}: project peer {number(a.get('project'), '.1f')}, expert peer {number(a.get('expert'), '.1f')}")
    if allocs:
        lines += ["", "Heap allocations per closed-loop step (an LD_PRELOAD counter of the peer process's allocator "
                      f"calls, two run lengths differenced): {'; '.join(allocs)}. The generated step makes none "
                      "(`tests/test_allocations.py` counts them in the standalone C step)."]
    lines += ["", END]
    return "\n".join(lines)


def replace_block(text: str, block: str, begin: str = BEGIN, end: str = END) -> str:
    """``text`` with its generated block (``begin`` .. ``end``, by default the speed block's markers)
    replaced by ``block``; raises ValueError when the markers are missing."""
    readme_block(text, begin, end)
    pat = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    return pat.sub(lambda _m: block, text, count=1)


def readme_block(text: str, begin: str = BEGIN, end: str = END) -> str:
    """The generated block of ``text`` (``begin`` .. ``end``, markers included; by default the speed
    block); ValueError when missing."""
    m = re.search(re.escape(begin) + r".*?" + re.escape(end), text, re.S)
    if not m:
        raise ValueError(f"no generated block ({begin!r} .. {end!r}) in the text")
    return m.group(0)


def update_readme(path: "str | Path", R: Mapping[str, Any]) -> None:
    """Rewrite the speed block of the file ``path`` (atomically) from ``R``."""
    from zmpguard.runtime.files import atomic_write_text

    p = Path(path)
    atomic_write_text(p, replace_block(p.read_text(), speed_markdown(R)))

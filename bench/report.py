"""Text and JSON output of :func:`zmpguard.bench.run.run_bench` results.

The table prints the sections a run measured and skips the others.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["format_table", "dump_json"]


def _f(x: Any, spec: str = ".3g") -> str:
    return "-" if x is None else format(x, spec)


def _st(d: Mapping[str, Any] | None, scale: float = 1.0, spec: str = ".3g") -> str:
    """``median [p10 .. p90]`` (``[min .. max]`` for records written before the quantiles)."""
    if not d or "median" not in d:
        return "-"
    lo, hi = ("p10", "p90") if "p10" in d else ("min", "max")
    return f"{d['median'] * scale:{spec}} [{d[lo] * scale:{spec}} .. {d[hi] * scale:{spec}}]"


def _step(R: Mapping[str, Any], lines: list[str]) -> None:
    if "closed_loop_step_c" not in R:
        return
    sc = R.get("scenario", {})
    lines += ["Per step",
              f"  closed-loop step, C loop          {_st(R['closed_loop_step_c'])} us  "
              f"({_f(R['closed_loop_rtf'], '.0f')}x real time at dt = {sc.get('dt', 0) * 1e3:g} ms)",
              f"  closed-loop step, Python bound    {_st(R['closed_loop_step_python'])} us",
              f"  controller step, Python bound     {_st(R['controller_step_python'])} us", ""]


def _scenario(R: Mapping[str, Any], lines: list[str]) -> None:
    if "whole_sim" not in R and "numpy" not in R:
        return
    sc = R.get("scenario", {})
    dur = float(sc.get("duration_s") or 0.0)
    lines.append(f"{sc.get('name', 'scenario')}: {dur:g} s at {1.0 / sc['dt']:g} Hz"
                 "        time [s]              real-time   vs compiled")
    rows = []
    if "whole_sim" in R:
        rows = [("compiled (C calls + impulses)", R["whole_sim"], 1.0),
                ("runtime.simulate()", R["simulate_api"], None),
                ("Python loop, bound call per step", R["python_loop"], R["python_loop_ratio"]),
                ("Python loop, pre-bound buffers", R["python_loop_prebound"], R["python_loop_prebound_ratio"])]
    for label, d, ratio in rows:
        rtf = dur / d["median"]  # the scenario's own duration, not an assumed one
        lines.append(f"  {label:<40} {_st(d, 1, '.4f'):<24} {rtf:8.0f}x   {_f(ratio, '.2f')}x")
    for key, label in (("interpreter", "CasADi interpreter (scaled)"), ("numpy", "NumPy (scaled)"),
                       ("pinocchio", "Pinocchio in Python (scaled)")):
        d = R.get(key)
        if d is None:
            continue
        if "skipped" in d:
            lines.append(f"  {label:<40} skipped: {d['skipped']}")
            continue
        lines.append(f"  {label:<40} {d['scenario_s']:<24.3f} {d['rtf']:8.2f}x   {d['speedup']:.0f}x slower"
                     f"{'' if d['ok'] else '  (CHECK FAILED)'}")
    lines.append("")


def _peer_block(label: str, d: Mapping[str, Any], lines: list[str]) -> None:
    if "closed_loop_step_us" not in d:
        return
    lines.append(f"  {label}: closed-loop step  generated {_st(d['generated_closed_loop_step_us'])} us   "
                 f"Pinocchio C++ {_st(d['closed_loop_step_us'])} us   ratio {_st(d['ratio_pairs'], 1, '.2f')}x")
    if "expert_closed_loop_step_us" in d:
        lines.append(f"  {' ' * len(label)}  expert peer {_st(d['expert_closed_loop_step_us'])} us   "
                     f"ratio {_st(d.get('expert_ratio_pairs'), 1, '.2f')}x")
    for row in d.get("side_by_side", []):
        lines.append(f"    {row['what']:<42} {row['generated_us']:8.3f} us  {row['pinocchio_us']:8.3f} us "
                     f"({row['pinocchio']})  {row['ratio']:6.2f}x")
    cg = d.get("callgrind_instr_per_step")
    if cg:
        lines.append(f"    callgrind instructions per step: generated {_f(cg.get('generated'), '.0f')}, "
                     f"Pinocchio C++ {_f(cg.get('pinocchio_cpp'), '.0f')} ({_f(cg.get('ratio'), '.2f')}x), expert "
                     f"{_f(cg.get('pinocchio_cpp_expert'), '.0f')} ({_f(cg.get('ratio_expert'), '.2f')}x)")


def _peer(R: Mapping[str, Any], lines: list[str]) -> None:
    d = R.get("pinocchio_cpp")
    if d is None:
        return
    if "skipped" in d:
        lines += [f"C++ over Pinocchio: {d['skipped']}", ""]
        return
    lines.append(f"C++ over Pinocchio {d.get('pinocchio', '')} (compile {d['compile_s']:.0f} s"
                 f"{', cached' if d.get('cached') else ''})          generated   Pinocchio C++   ratio")
    _peer_block(R["robot"], d, lines)
    for k, v in R.items():
        if k.startswith("pinocchio_cpp_chain") and isinstance(v, Mapping):
            _peer_block(f"{k[len('pinocchio_cpp_'):]}", v, lines)
    lines.append("")


def _spatial_peer(R: Mapping[str, Any], lines: list[str]) -> None:
    d = R.get("spatial_pinocchio_cpp")
    if d is None:
        return
    if "skipped" in d:
        lines += [f"3-D step in C++ over Pinocchio: {d['skipped']}", ""]
        return
    lines.append(f"3-D step in C++ over Pinocchio {d.get('pinocchio', '')} (compile {d['compile_s']:.0f} s"
                 f"{', cached' if d.get('cached') else ''})   generated us       Pinocchio C++ us    ratio (peer/ours)")
    for name, c in d.get("checks", {}).items():
        lines.append(f"  check {name}: {c['states']} states ({c['qp_states']} with the QP), worst rel. error "
                     f"{c['worst']:.1e}, discrete {'=' if c['discrete_equal'] else '!='}; {c['closed_loop_steps']}-step "
                     f"loop state error {c['closed_loop_max_state_err']:.1e}  {'ok' if c['ok'] else 'FAILED'}")
    rows = [("closed-loop step (after the push)", d.get("generated_closed_loop_step_us"), d.get("closed_loop_step_us"),
             d.get("closed_loop_ratio"), d.get("expert_closed_loop_step_us"), d.get("expert_closed_loop_ratio"))]
    for label in ("rest", "qp"):
        for kind in ("controller", "plant_step"):
            e = d.get(f"{kind}_{label}")
            if e:
                what = f"{kind.replace('_', ' ')} ({'at rest' if label == 'rest' else 'QP runs'})"
                rows.append((what, e["generated_us"], e["pinocchio_us"], e["ratio"], e.get("expert_us"),
                             e.get("expert_ratio")))
    for what, g, p, r, e, er in rows:
        if g is not None:
            lines.append(f"  {what:<34} {_st(g):<18} {_st(p):<19} {_st(r, 1, '.2f')}x   expert {_st(e)} us "
                         f"{_st(er, 1, '.2f')}x")
    cg = d.get("callgrind_instr_per_step")
    if cg:
        lines.append(f"  callgrind instructions per closed-loop step: generated {_f(cg.get('generated'), '.0f')}, "
                     f"Pinocchio C++ {_f(cg.get('pinocchio_cpp'), '.0f')} ({_f(cg.get('ratio'), '.2f')}x), expert "
                     f"{_f(cg.get('pinocchio_cpp_expert'), '.0f')} ({_f(cg.get('ratio_expert'), '.2f')}x)")
    for label in ("rest", "qp"):
        c = d.get(f"callgrind_instr_per_controller_call_{label}")
        if c:
            lines.append(f"  callgrind instructions per controller call ({label}): generated "
                         f"{_f(c.get('generated'), '.0f')}, Pinocchio C++ {_f(c.get('pinocchio_cpp'), '.0f')} "
                         f"({_f(c.get('ratio'), '.2f')}x), expert {_f(c.get('pinocchio_cpp_expert'), '.0f')} "
                         f"({_f(c.get('ratio_expert'), '.2f')}x)")
    lines.append("")


def _tail(R: Mapping[str, Any], lines: list[str]) -> None:
    if not R.get("tail"):
        return
    lines.append("Controller step tail      state                      QP steps  calls      median   p99.9    max us"
                 "   p99.9/med  unpreempted: share p99.9/med  instr/call")
    from zmpguard.bench.tail import tail_records

    for robot, label, v in tail_records(R):
        lines.append(f"  {robot:<23} {label:<26} {v.get('qp_steps', 0):8g}  {v['calls']:<9d} {v['median_us']:8.2f} "
                     f"{v['p999_us']:8.2f} {v['max_us']:9.0f}   {_f(v.get('p999_over_median'), '.2f'):>8}x  "
                     f"{_f(v.get('unpreempted_share'), '.3f'):>18} {_f(v.get('p999_over_median_unpreempted'), '.2f'):>8}x"
                     f"  {_f(v.get('callgrind_instr_per_call'), '.0f')}")
    lines.append("")


def _checks(R: Mapping[str, Any], lines: list[str]) -> None:
    if not R.get("checks"):
        return
    lines.append("Agreement with the compiled trajectory")
    for c in R["checks"]:
        lines.append(f"  {c['impl']:<70} state {c['max_state_err']:.1e}  zmp {c['max_zmp_err']:.1e}  "
                     f"modes {'=' if c['modes_equal'] else '!='}  {'ok' if c['ok'] else 'FAILED'}")
    lines.append("")


def _spread(R: Mapping[str, Any], lines: list[str]) -> None:
    if "closed_loop_step_us_spread" not in R:
        return
    a, b = R["closed_loop_step_us_spread"], R["python_loop_ratio_spread"]
    lines += [f"Spread over {a['n']} runs (min / median / max of run medians)",
              f"  closed-loop step   {a['min']:.3f} / {a['median']:.3f} / {a['max']:.3f} us   "
              f"{a['runs_meeting']}/{a['n']} runs <= 1.5 us",
              f"  Python loop ratio  {b['min']:.3f} / {b['median']:.3f} / {b['max']:.3f} x    "
              f"{b['runs_meeting']}/{b['n']} runs <= 1.3x", ""]


def _builds(R: Mapping[str, Any], lines: list[str]) -> None:
    if "cold_build" not in R:
        return
    lines.append("Builds                 cold generate + compile [s]        generate   compile    warm load [ms]")
    for name, d in R["cold_build"].items():
        w = R["warm_load"].get(name, {}).get("by_name")
        lines.append(f"  {name:<20} {_st(d['wall'], 1, '.2f'):<34} {d['generate']['median']:<10.2f} "
                     f"{d['compile']['median']:<10.2f} {_st(w, 1e3, '.1f')}")
    np_ = R.get("warm_load_new_process")
    if np_:
        lines.append(f"  new process: {np_['process_wall']['median']:.3f} s wall (import "
                     f"{np_['import_runtime']['median']:.3f} s, first load_build {np_['load_build']['median']:.3f} s)")
    lines.append("")


def _portrait(R: Mapping[str, Any], lines: list[str]) -> None:
    if R.get("phase_portrait"):
        lines += [f"Phase portrait (1000 x 2000 RK4 steps)  {_st(R['phase_portrait'], 1, '.4f')} s", ""]


def _chains(R: Mapping[str, Any], lines: list[str]) -> None:
    if not R.get("chains"):
        return
    lines.append("Planar chains  links  instructions  callgrind instr/step  generate [s]  compile [s]  step [us]")
    for c in R["chains"]:
        lines.append(f"  {'':<12} {c['links']:>5}  {_f(c['instructions'], 'd'):>12}  "
                     f"{_f(c.get('callgrind_instr_per_step'), '.0f'):>20}  {c['generate_s']:>12.2f}  "
                     f"{c['compile_s']:>11.2f}  {_st(c['step_us'])}")
    lines.append("")


def _scaling(R: Mapping[str, Any], lines: list[str]) -> None:
    sc = R.get("scaling")
    if not sc:
        return
    lines.append("Scaling vs Pinocchio C++  kind   n   instructions  compile [s]  generated [us]  Pinocchio [us]  "
                 "ratio  callgrind gen / pin")
    for r in sc["rows"]:
        cg = r.get("callgrind_instr_per_step") or {}
        lines.append(f"  {'':<22} {r['kind']:<5} {r['n']:>3}  {_f(r.get('instructions'), 'd'):>12}  "
                     f"{_f(r.get('compile_s'), '.2f'):>11}  {_f(r.get('generated_step_us'), '.3f'):>14}  "
                     f"{_f(r.get('pinocchio_step_us'), '.3f'):>14}  {_f(r.get('ratio'), '.2f'):>5}  "
                     f"{_f(cg.get('generated'), '.0f')} / {_f(cg.get('pinocchio_cpp'), '.0f')}")
    for kind, fit in sc.get("fits", {}).items():
        lines.append(f"  fitted exponents ({kind}, n >= {fit['n_min']}): generated step n^{_f(fit['generated_step'], '.2f')}, "
                     f"Pinocchio step n^{_f(fit['pinocchio_step'], '.2f')}, generated compile n^"
                     f"{_f(fit['generated_compile'], '.2f')}, instructions n^{_f(fit['instructions'], '.2f')}"
                     f"; callgrind: generated n^{_f(fit.get('generated_callgrind'), '.2f')}, Pinocchio n^"
                     f"{_f(fit.get('pinocchio_callgrind'), '.2f')}; crossover n = {_f(fit.get('crossover_n'))}"
                     f" (extrapolated {_f(fit.get('crossover_n_extrapolated'), '.0f')})")
    st = sc.get("study")
    if st:
        lines.append(f"  bounding the expression growth ({st['kind']} of {st['n']} joints):")
        for v in st["variants"]:
            lines.append(f"    {v['variant']:<44} instructions {_f(v.get('instructions'), 'd'):>7}  "
                         f"C {_f(v.get('c_bytes'), 'd'):>9} B  compile {_f(v.get('compile_s'), '.1f'):>6} s  "
                         f"step {_f(v.get('step_us'), '.2f')} us (min {_f(v.get('step_us_min'), '.2f')})  "
                         f"callgrind {_f(v.get('callgrind_instr_per_step'), '.0f')} instr/step")
    lines.append("")


def format_table(R: Mapping[str, Any]) -> str:
    """A plain-text report of a ``run_bench`` result (measured sections only)."""
    m = R.get("machine", {})
    lines = [f"zmpguard bench: {R['robot']}{' (quick)' if R.get('quick') else ''}; sections "
             f"{', '.join(R.get('sections', []))}; median [p10 .. p90]; {m.get('cpus')} CPUs, {m.get('compiler')}; "
             f"load average {_f((m.get('loadavg_start') or [None])[0], '.1f')} at the start", ""]
    for part in (_step, _scenario, _peer, _spatial_peer, _tail, _spread, _checks, _builds, _portrait, _chains, _scaling):
        part(R, lines)
    if R.get("targets"):
        lines.append("Targets                                measured        target         met")
        for t in R["targets"]:
            met = "n/a" if t["met"] is None else ("yes" if t["met"] else "NO")
            lines.append(f"  {t['target']:<36} {_f(t['measured'], '.4g'):<15} {t['bound']:<14} {met}")
        lines.append("")
    for note in R.get("notes", []):
        lines.append(f"note: {note}")
    lines.append(f"total {R['total_s']:.1f} s")
    return "\n".join(lines)


def dump_json(R: Mapping[str, Any]) -> str:
    """``R`` as one JSON object."""
    return json.dumps(R, default=_json_default)


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")

"""One self-contained HTML report of one or more runs (side by side).

The file holds everything inline: the figures and the animation as base64
``data:`` URIs, the CSS in one ``<style>`` block and one small script (it marks
on ``<html>`` how many images loaded and counts Content-Security-Policy
violations, so a browser test, or a reader, can see that the page is whole).
Its Content-Security-Policy forbids every network access: images only from
``data:``, the style and the script only by their SHA-256. No fonts are loaded.

Sections: the verdict of each run and why, the scenario (with its YAML, as a
download), the robot (name, mass, joints, real support), the summary table, the
ZMP, joint and active-constraint figures, the snapshots, the animation, and how
to reproduce it (the zmpguard version, the commands, the build key).

A MuJoCo run (``zmpguard validate --out``, free foot on real contact) gets the
validate verdict with the contact facts (foot pitch, heel and toe lift, the largest
``|CoP - ZMP|``), its summary rows, and the validate figures (CoP against ZMP, the
foot's pitch and lift, MuJoCo snapshots) in place of the welded-foot ones.

3-D runs (a ZMP in a support polygon) get their own page
(:mod:`zmpguard.runtime.report_spatial`): the top view, the distance to the
nearest edge, 3-D snapshots, verdicts judged against the real polygon.

A run that records its constraint conditions (``active``, ``infeasible``) shows
them over time (:func:`zmpguard.runtime.constraint_plots.plot_active`), and the
page says at how many steps they conflicted.

Every string that comes from a user (robot and scenario names, descriptions,
joint and point names, the command line) is HTML-escaped.
"""

from __future__ import annotations

import base64
import datetime as _dt
import hashlib
import html
import io
import json
import logging
import os
import platform
import shlex
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml
from matplotlib.figure import Figure

from zmpguard.runtime.errors import AnimationError
from zmpguard.runtime.files import atomic_write_text
from zmpguard.runtime.inputs import neutralise_bidi
from zmpguard.runtime.running.simulate import SimulationResult
from zmpguard.runtime.views.runinfo import active_constraints, is_mujoco, not_physical_from, notes, robot_info, verdict

__all__ = ["Report", "write_report", "render_report", "plot_active", "SUMMARY_ROWS", "MUJOCO_ROWS", "STYLE", "SCRIPT",
           "conflicts", "page", "escape", "fmt_value", "png_data_uri"]

log = logging.getLogger(__name__)

#: summary rows shown first: (key, label, unit); every other summary field follows in a details table
SUMMARY_ROWS = (
    ("recovered", "recovered", ""),
    ("law", "corrective law", ""),
    ("switching", "switching", ""),
    ("zmp_min", "ZMP min", "m"),
    ("zmp_max", "ZMP max", "m"),
    ("max_violation_mm", "max violation of the ZMP bounds", "mm"),
    ("zmp_inside", "ZMP inside the bounds", ""),
    ("foot_tips_at", "foot tips at", "s"),
    ("corrective_fraction", "time in corrective mode", "fraction"),
    ("mode_switches", "mode switches", ""),
    ("min_vertical_force", "min vertical ground force", "N"),
    ("max_friction_ratio", "friction the foot needs", "|f_x|/f_z"),
    ("final_error", "final posture error", "rad"),
    ("min_body_z", "lowest body point", "m"),
    ("singular_steps", "singular steps", ""),
    ("diverged", "diverged", ""),
    ("wall_s", "simulation wall time", "s"),
)

#: the rows of a MuJoCo run (``zmpguard validate``) shown first, after those of SUMMARY_ROWS it has
MUJOCO_ROWS = (
    ("tipped", "foot tipped (real contact)", ""),
    ("tipped_at", "foot tipped at", "s"),
    ("max_pitch_deg", "largest foot pitch", "deg"),
    ("max_heel_lift_mm", "largest heel lift", "mm"),
    ("max_toe_lift_mm", "largest toe lift", "mm"),
    ("cop_vs_zmp_mm", "largest |CoP - ZMP| in full contact", "mm"),
    ("cop_min", "CoP min", "m"),
    ("cop_max", "CoP max", "m"),
    ("partial_contact_fraction", "time in partial contact", "fraction"),
    ("slip_mm", "heel slip", "mm"),
    ("fallen_at", "run stopped (fallen) at", "s"),
    ("max_joint_diff_rad", "largest joint difference from the welded model", "rad"),
    ("max_zmp_diff_mm", "largest ZMP difference from the welded model", "mm"),
)

STYLE = """
:root { color-scheme: light; }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; margin: 0 auto;
       max-width: 1100px; padding: 1.2em 1.5em 3em; color: #1b1b1b; line-height: 1.4; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; }
h2 { font-size: 1.15em; border-bottom: 1px solid #ccc; padding-bottom: 0.2em; margin-top: 1.8em; }
p.sub { color: #555; margin-top: 0; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #d4d4d4; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.verdicts { display: flex; flex-wrap: wrap; gap: 1em; }
.verdict { border: 1px solid #ccc; border-radius: 6px; padding: 0.6em 1em; flex: 1 1 300px; }
.verdict.ok { border-color: #2a8f3c; background: #f1faf2; }
.verdict.bad { border-color: #c62828; background: #fdf1f1; }
.verdict h3 { margin: 0 0 0.3em; font-size: 1em; }
.badge { font-weight: bold; }
.ok .badge { color: #1d6b2b; }
.bad .badge { color: #b71c1c; }
figure { margin: 1em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #e2e2e2; }
figcaption { color: #555; font-size: 0.9em; }
pre { background: #f6f6f6; padding: 0.6em; overflow-x: auto; font-size: 0.85em; }
code { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; }
.conflict { color: #b71c1c; }
.warn { background: #fff4d6; border: 1px solid #e0b000; padding: 0.5em 1em; }
footer { margin-top: 2.5em; color: #666; font-size: 0.85em; }
""".strip()

#: the page's only script: marks on <html> how many images loaded ("data-images-loaded"
#: = "n/m", "data-images" = "ok" or "broken") and counts CSP violations ("data-csp-violations")
SCRIPT = """
(function () {
  var root = document.documentElement;
  root.setAttribute("data-csp-violations", "0");
  document.addEventListener("securitypolicyviolation", function () {
    root.setAttribute("data-csp-violations", String(+root.getAttribute("data-csp-violations") + 1));
  });
  window.addEventListener("load", function () {
    var images = document.images, ok = 0;
    for (var i = 0; i < images.length; i++) {
      if (images[i].complete && images[i].naturalWidth > 0) { ok++; }
    }
    root.setAttribute("data-images-loaded", ok + "/" + images.length);
    root.setAttribute("data-images", ok === images.length ? "ok" : "broken");
    if (ok !== images.length) { document.getElementById("broken").hidden = false; }
  });
})();
""".strip()


def _sha(text: str) -> str:
    return "sha256-" + base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode("ascii")


def _csp() -> str:
    return (f"default-src 'none'; img-src data:; style-src '{_sha(STYLE)}'; script-src '{_sha(SCRIPT)}'; "
            "font-src 'none'; connect-src 'none'; form-action 'none'; base-uri 'none'")


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote: ``path``, its size (bytes), the size of the
    embedded animation (bytes, 0 if none), and the wall and CPU time (s)."""

    path: Path
    bytes: int
    animation_bytes: int
    seconds: float
    cpu_seconds: float = 0.0


def escape(x: Any) -> str:
    """HTML-escape anything shown on the page, bidirectional controls shown as their codes
    (so a name cannot display in another order than it reads)."""
    return html.escape(neutralise_bidi(str(x)), quote=True)


def page(title: str, subtitle: str, sections: Sequence[tuple[str, str, str]]) -> str:
    """The one-file HTML document around a report's sections: the head with its content
    security policy, style and script, the title and ``subtitle`` (both escaped here), each
    ``(id, heading, html)`` section in order and the footer. Planar and 3-D reports share it."""
    parts = "".join(f'<section id="{sid}"><h2>{head}</h2>{content}</section>\n' for sid, head, content in sections)
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{_csp()}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="zmpguard report">
<title>{escape(title)} · zmpguard report</title>
<style>{STYLE}</style>
<script>{SCRIPT}</script>
</head>
<body>
<p id="broken" class="warn" hidden>Some images of this report did not load.</p>
<h1>{escape(title)}</h1>
<p class="sub">{escape(subtitle)}</p>
{parts}<footer>Written by zmpguard. This file is self-contained: it needs no network access to be viewed.</footer>
</body>
</html>
"""


def png_data_uri(fig: Figure, dpi: int = 110) -> str:
    """``fig`` as an inline PNG (a ``data:`` URI) at ``dpi``."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def fmt_value(v: Any) -> str:
    """A summary value as a table cell: "—" for None or non-finite, yes/no, 4 significant digits."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "—" if not np.isfinite(v) else f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt_value(x) for x in v)
    if isinstance(v, dict):
        return json.dumps(v)
    return str(v)


def _title(res: SimulationResult) -> str:
    law = res.scenario.controller.law
    text = f"with invariance control ({law})" if law != "off" else "without invariance control"
    return text + (", MuJoCo" if is_mujoco(res) else "")


def _records_conditions(res: SimulationResult) -> bool:
    """Whether ``res`` recorded, per step, which condition kinds were active."""
    act = np.asarray(getattr(res, "active", np.zeros((0, 0))))
    return act.ndim == 2 and act.shape[0] == len(res.zmp) and len(res.zmp) > 0


def conflicts(res: SimulationResult) -> tuple[int, float | None]:
    """Steps at which the run's conditions conflicted (the controller relaxed a lower
    priority, ``infeasible > 0``), and the time (s) of the first; ``(0, None)`` if none
    or not recorded."""
    inf = np.asarray(getattr(res, "infeasible", np.zeros(0))).ravel()
    if inf.size != len(res.zmp):
        return 0, None
    idx = np.flatnonzero(inf > 0)
    return int(idx.size), (float(res.t[idx[0]]) if idx.size else None)


def plot_active(res: SimulationResult, ax: Any = None) -> Figure:
    """Which constraints the controller held active over time (s), one row each:
    the ZMP bounds from the controller mode, and any further constraints the
    result records."""
    rows = active_constraints(res)
    if ax is None:
        fig = Figure(figsize=(8, 0.5 + 0.45 * len(rows)), layout="constrained")
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    t = res.t[:len(res.zmp)]
    dt = res.scenario.dt
    for i, (label, flags) in enumerate(rows):
        # runs of consecutive active steps as bars [t_start, t_end)
        d = np.diff(np.r_[0, flags.astype(np.int8), 0])
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        ax.broken_barh([(t[a], (b - a) * dt) for a, b in zip(starts, ends)], (i - 0.35, 0.7), color="#d62728")
    for p in res.scenario.pushes:
        ax.axvline(p.t, color="tab:red", lw=0.8, ls=":", alpha=0.7)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=8)
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_xlim(0, res.t[-1])
    ax.set_xlabel("t [s]")
    ax.set_title("Active constraints (bars: held by the corrective controller)", fontsize=10)
    return fig


def _pair(runs: Sequence[SimulationResult]) -> tuple[SimulationResult, SimulationResult | None]:
    """The run the figures are about (the first with invariance control) and the
    one drawn grey beside it (the first without, else the second)."""
    main = next((r for r in runs if r.invariance), runs[0])
    rest = [r for r in runs if r is not main]
    ref = next((r for r in rest if not r.invariance), rest[0] if rest else None)
    return main, ref


def _validation(runs: Sequence[SimulationResult]) -> Any:
    """The MuJoCo runs of ``runs`` as a :class:`~zmpguard.runtime.validate.ValidationResult`
    (what the validate figures draw)."""
    from zmpguard.runtime.contact.validate import ValidationResult

    mj = [r for r in runs if is_mujoco(r)]
    named = {}
    for r in mj:
        named.setdefault("invariance" if r.invariance else "nominal", r)
    first = mj[0]
    summary = {"scenario": first.scenario.name, "support": list(first.validation.get("support") or first.description.get(
        "support") or [np.nan, np.nan]), "bounds": list(first.validation.get("bounds") or first.scenario.bounds)}
    return ValidationResult(runs={k: r.to_run() for k, r in named.items()}, own={}, summary=summary)


def _active_spec(main: SimulationResult) -> tuple[str, str, Callable[[], Figure]]:
    if _records_conditions(main):
        from zmpguard.runtime.views.constraint_plots import plot_active as plot_conditions

        return ("active", f"Conditions the controller held active over time, {_title(main)} (one band per kind; "
                          "red band: steps where they conflicted and a lower priority was relaxed).",
                lambda: plot_conditions(main))
    return ("active", f"Active constraints over time, {_title(main)}.", lambda: plot_active(main))


def _figures(runs: Sequence[SimulationResult]) -> list[tuple[str, str, str]]:
    """(id, caption, data URI) of the report's figures."""
    import matplotlib.pyplot as plt

    from zmpguard.runtime.views.plots import plot_joints, plot_snapshots, plot_zmp

    main, ref = _pair(runs)
    out = []
    if all(is_mujoco(r) for r in runs):
        from zmpguard.runtime.views.validate_plots import plot_cop_vs_zmp, plot_foot, plot_validation_snapshots

        vres = _validation(runs)
        specs = [
            ("cop", "The sole's measured centre of pressure (MuJoCo, orange) and the controller's ZMP (black "
                    "dashed) on the foot; push windows red; grey after the foot tipped.", lambda: plot_cop_vs_zmp(vres)),
            ("foot", "The stance foot on real contact: pitch and heel/toe lift above the floor.",
             lambda: plot_foot(vres)),
            ("joints", "Joint angles (black), desired (blue dashed)" + ("; grey: " + _title(ref) if ref else "") + ".",
             lambda: plot_joints(main, ref)),
            _active_spec(main),
        ]
        if main.segments:
            specs.append(("snapshots", "Snapshots from MuJoCo (the foot as it really lies): without invariance "
                                       "control grey, with it black.",
                          lambda: plot_validation_snapshots(vres, main.segments)))
        for key, caption, make in specs:
            fig = make()
            out.append((key, caption, png_data_uri(fig)))
            plt.close(fig)
        return out
    specs = [
        ("zmp", "ZMP against time with the support (shaded); pushes dotted. Black dashed: "
                f"{_title(main)}" + (f"; grey: {_title(ref)}." if ref else "."), lambda: plot_zmp(main, ref)),
        ("joints", "Joint angles (black), desired (blue dashed)" + ("; grey: " + _title(ref) if ref else "") + ".",
         lambda: plot_joints(main, ref)),
        _active_spec(main),
    ]
    if main.segments:
        specs.append(("snapshots", "Snapshots: without invariance control grey, with it black; arrows at the "
                                   "pushes.", lambda: plot_snapshots(main, main.segments, ref)))
    for key, caption, make in specs:
        fig = make()
        out.append((key, caption, png_data_uri(fig)))
        plt.close(fig)  # figures from pyplot.subplots stay registered until closed
    return out


def _verdict_block(res: SimulationResult) -> str:
    word, reasons = verdict(res)
    cls = "ok" if word == "recovered" else "bad"
    items = "".join(f"<li>{escape(r)}</li>" for r in reasons)
    warn = "".join(f"<li>note: {escape(n)}</li>" for n in notes(res))
    return (f'<div class="verdict {cls}"><h3>{escape(_title(res))}: <span class="badge">{escape(word)}</span></h3>'
            f"<ul>{items}{warn}</ul></div>")


def _rows(runs: Sequence[SimulationResult]) -> tuple[tuple[str, str, str], ...]:
    return SUMMARY_ROWS + (MUJOCO_ROWS if any(is_mujoco(r) for r in runs) else ())


def _summary_table(runs: Sequence[SimulationResult]) -> str:
    heads = "".join(f"<th>{escape(_title(r))}</th>" for r in runs)
    rows = [f"<tr><th>verdict</th>{''.join(f'<td>{escape(verdict(r)[0])}</td>' for r in runs)}</tr>"]
    for key, label, unit in _rows(runs):
        if not any(key in r.summary for r in runs):
            continue
        cells = "".join(f'<td class="num">{escape(fmt_value(r.summary.get(key)))}</td>' for r in runs)
        rows.append(f"<tr><th>{escape(label)}{f' [{escape(unit)}]' if unit else ''}</th>{cells}</tr>")
    shown = {k for k, _, _ in _rows(runs)}
    more = sorted({k for r in runs for k in r.summary} - shown)
    extra = "".join(f"<tr><th><code>{escape(k)}</code></th>"
                    + "".join(f'<td class="num">{escape(fmt_value(r.summary.get(k)))}</td>' for r in runs) + "</tr>"
                    for k in more)
    return (f'<table id="summary"><tr><th></th>{heads}</tr>{"".join(rows)}</table>'
            f"<details><summary>every summary field</summary><table><tr><th></th>{heads}</tr>{extra}</table>"
            "</details>")


def _scenario_key(r: SimulationResult) -> str:
    d = r.scenario.to_dict()
    d["controller"] = {k: v for k, v in d["controller"].items() if k not in ("law", "switching")}
    return json.dumps(d, sort_keys=True)


def _scenario_files(runs: Sequence[SimulationResult]) -> list[str]:
    """The YAML file name each run's scenario is offered as: one file when the runs
    differ only in law and switching (the command line sets those), else one each."""
    if len({_scenario_key(r) for r in runs}) == 1:
        return [f"{runs[0].scenario.name}.yaml"] * len(runs)
    return [f"{r.scenario.name}_{k + 1}.yaml" for k, r in enumerate(runs)]


def _scenario_section(res: SimulationResult, filename: str | None = None) -> str:
    sc = res.scenario
    d = sc.to_dict()
    text = yaml.safe_dump(d, sort_keys=False)
    filename = filename or f"{sc.name}.yaml"
    uri = "data:application/x-yaml;base64," + base64.b64encode(text.encode("utf-8")).decode("ascii")
    pushes = "".join(f"<tr><td class=\"num\">{p.t:g}</td><td>{escape(p.point)}</td>"
                     f"<td class=\"num\">{p.impulse[0]:g}, {p.impulse[1]:g}</td>"
                     f"<td class=\"num\">{np.hypot(*p.impulse):g}</td></tr>" for p in sc.pushes)
    weights = ", ".join(f"{escape(k)} = {v:g}" for k, v in sc.controller.weights.items()) or "all 1"
    return f"""
<table>
<tr><th>name</th><td>{escape(sc.name)}</td></tr>
<tr><th>description</th><td>{escape(sc.description) or '—'}</td></tr>
<tr><th>duration, step</th><td>{sc.duration:g} s at dt = {sc.dt * 1e3:g} ms ({sc.n_steps} steps)</td></tr>
<tr><th>ZMP bounds [y_l, y_u]</th><td>[{sc.bounds[0]:g}, {sc.bounds[1]:g}] m</td></tr>
<tr><th>controller</th><td>law {escape(sc.controller.law)} (this run), switching {escape(sc.controller.switching)},
  gamma {sc.controller.gamma:g} 1/s; weights: {weights}</td></tr>
<tr><th>posture segments</th><td>{len(sc.trajectory.segments)}</td></tr>
</table>
<h3>Pushes</h3>
<table><tr><th>t [s]</th><th>point</th><th>impulse (x, z) [N s]</th><th>|impulse| [N s]</th></tr>{pushes}</table>
<details><summary>the scenario as YAML (<a download="{escape(filename)}" href="{uri}">download {escape(filename)}</a>)</summary>
<pre><code>{escape(text)}</code></pre></details>"""


def _robot_section(res: SimulationResult) -> str:
    info = robot_info(res)
    sup = f"heel {info.support[0]:g} m, toe {info.support[1]:g} m" if info.support else "unknown (older result)"
    mass = f"{info.mass:.3f} kg" if info.mass is not None else "unknown (older result)"
    joints = "".join(
        f"<tr><td>{escape(n)}</td><td class=\"num\">{fmt_value(lo)}</td><td class=\"num\">{fmt_value(hi)}</td>"
        f"<td class=\"num\">{fmt_value(K)}</td></tr>" for n, lo, hi, K in info.joints)
    dl = ""
    if res.description:
        text = yaml.safe_dump(res.description, sort_keys=False)
        uri = "data:application/x-yaml;base64," + base64.b64encode(text.encode("utf-8")).decode("ascii")
        dl = (f'<p>The robot description this run was built from: '
              f'<a download="{escape(info.name)}.yaml" href="{uri}">download (YAML)</a>.</p>')
    return f"""
<table>
<tr><th>name</th><td>{escape(info.name)}</td></tr>
<tr><th>description</th><td>{escape(info.text) or '—'}</td></tr>
<tr><th>mass</th><td>{mass}</td></tr>
<tr><th>joints</th><td>{len(info.joints)}{f' ({info.links} links)' if info.links else ''}</td></tr>
<tr><th>support (stance foot, world x)</th><td>{escape(sup)}</td></tr>
<tr><th>build key</th><td><code>{escape(res.provenance.get('build_key') or '—')}</code></td></tr>
</table>
<table><tr><th>joint</th><th>lower limit [rad]</th><th>upper limit [rad]</th><th>K [1/s]</th></tr>{joints}</table>{dl}"""


def _reproduce_section(runs: Sequence[SimulationResult], command: str | None, animation_note: str) -> str:
    from zmpguard.runtime.running.simulate import provenance  # the version lookup, in one place

    version = provenance(None)["zmpguard"]
    rows = []
    for r in runs:
        made = r.provenance.get("command")
        rows.append(f"<tr><td>{escape(_title(r))}</td><td>{escape(r.provenance.get('zmpguard', 'unknown'))}</td>"
                    f"<td><code>{escape(made) if made else '— (made from Python)'}</code></td></tr>")
    info = robot_info(runs[0])
    q = shlex.quote  # every name below came from a file: one shell word each, whatever it holds
    robot = f"{info.name}.yaml" if runs[0].description else info.name
    recipe = [f"# save the robot description ({robot}) and the scenario(s) from the sections above"
              if runs[0].description else "# save the scenario(s) from the section above"]
    names = _scenario_files(runs)
    validated: set[str] = set()
    for r, name in zip(runs, names):
        if is_mujoco(r):
            # validate runs both laws of its scenario at once
            if name not in validated:
                recipe.append(f"zmpguard validate {q(robot)} --scenario {q(name)} --out out --animate")
                validated.add(name)
            continue
        flag = " --no-invariance" if not r.invariance else f" --law {q(r.scenario.controller.law)}"
        recipe.append(f"zmpguard simulate {q(robot)} --scenario {q(name)}{flag} --switching "
                      f"{q(r.scenario.controller.switching)} --out out")
    stems = " ".join(q(f"out/{r.scenario.name}_{'mujoco_' if is_mujoco(r) else ''}"
                       f"{'invariance' if r.invariance else 'nominal'}.npz") for r in runs)
    recipe.append(f"zmpguard report {stems} -o report.html")
    # a comment line must stay one line: a name with a newline would start a command
    recipe = [" ".join(line.splitlines()) for line in recipe]
    return f"""
<table><tr><th>run</th><th>zmpguard</th><th>command that produced it</th></tr>{''.join(rows)}</table>
<p>This report: <code>{escape(command or '— (made from Python)')}</code>, zmpguard {escape(version)},
Python {escape(platform.python_version())} on {escape(platform.system())} {escape(platform.machine())},
{escape(_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'))}. {escape(animation_note)}</p>
<p>To reproduce the runs:</p>
<pre><code>{escape(chr(10).join(recipe))}</code></pre>"""


def _constraints_note(runs: Sequence[SimulationResult]) -> str:
    """What the page says under the figures about the constraints: how many steps
    conflicted per run, or that the results record none beyond the ZMP bounds."""
    recorded = [r for r in runs if _records_conditions(r)]
    extra = any(isinstance(getattr(r, "active", None), dict) and r.active for r in runs)
    if not recorded:
        if extra:
            return ""
        return ("<p>These results record no constraints beyond the ZMP bounds (joint, velocity or input limits "
                "appear here when the scenario sets them and the build records them).</p>")
    items = []
    for r in recorded:
        n, t0 = conflicts(r)
        if n:
            items.append(f'<li class="conflict">{escape(_title(r))}: the conditions conflicted at {n} of {len(r.zmp)} '
                         f"steps (first at t = {t0:.3f} s); the controller relaxed the lower priorities there.</li>")
        else:
            items.append(f"<li>{escape(_title(r))}: no conflicts, every condition could be met at every step.</li>")
    return f'<div id="conflicts"><p>Conflicting constraints:</p><ul>{"".join(items)}</ul></div>'


def _verdict_note(runs: Sequence[SimulationResult]) -> str:
    mj = [r for r in runs if is_mujoco(r)]
    text = ""
    if len(mj) < len(runs):
        text += ("<p>Verdicts are judged against the robot's real support (the stance foot, heel to toe), not the "
                 "controller's bounds: once the ZMP leaves the foot, the real foot would tip and the welded-foot model "
                 "no longer holds.</p>")
    if mj:
        v = mj[0].validation
        tip = v.get("tip_pitch_deg")
        text += ("<p>MuJoCo runs are judged by <code>zmpguard validate</code> on the free foot with real contact: the "
                 "foot counts as tipped once it pitches" + (f" beyond {escape(f'{tip:g}')} deg" if tip else "")
                 + "; the CoP is measured from the sole's contact forces and compared with the controller's ZMP "
                 "while heel and toe both carry load.</p>")
    return text


def render_report(
    runs: Sequence[SimulationResult],
    command: str | None = None,
    animation: bytes | None = None,
    fps: float = 15.0,
    speed: float = 0.5,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[str, int]:
    """The report's HTML text and the size (bytes) of its animation.

    ``animation`` is a GIF to embed (e.g. one already written by ``--animate``);
    without it one is rendered at ``fps`` frames per second and ``speed``
    simulated seconds per video second (``progress(done, total)`` counts its
    frames). ``command`` is the command line that produced the report.
    """
    if not runs:
        raise AnimationError("no results to report", fix="give at least one .npz written by zmpguard simulate --out")
    from zmpguard.runtime.kinds import SPATIAL, kind_of

    steps = [r for r in runs if hasattr(r, "cop_sw")]  # zmpguard.runtime.running.backup.BackupResult
    if steps:
        if len(runs) > 1:
            raise AnimationError("a report of a run with the backup step shows that run alone",
                                 fix="write one report per backup run")
        from zmpguard.runtime.views.report_backup import render_backup_report

        return render_backup_report(runs[0], command=command, fps=fps, speed=speed, progress=progress)
    kinds = {kind_of(r) for r in runs}
    if SPATIAL in kinds:
        if len(kinds) > 1:
            raise AnimationError("a report shows either 3-D runs (a ZMP in a support polygon) or planar ones",
                                 fix="write one report per kind")
        from zmpguard.runtime.views.report_spatial import render_spatial_report

        return render_spatial_report(runs, command=command, animation=animation, fps=fps, speed=speed,
                                     progress=progress)
    note = ""
    if animation is None:
        if all(r.segments for r in runs):
            from zmpguard.runtime.views.animate import animate

            buf = io.BytesIO()
            anim = animate(runs, buf, fps=fps, speed=speed, format="gif", progress=progress)
            animation = buf.getvalue()
            note = f"Animation: {anim.frames} frames at {fps:g} fps, {speed:g}x speed."
        else:
            note = "No animation: the results carry no stick-figure segments."
    figs = _figures(runs)
    sc = runs[0].scenario
    robot = robot_info(runs[0])
    verdicts = "".join(_verdict_block(r) for r in runs)
    tips = [(r, not_physical_from(r)) for r in runs]
    grey = "; ".join(f"{_title(r)} is drawn grey from {np_.t:.2f} s ({np_.short})" for r, np_ in tips if np_)
    fig_html = "".join(f'<figure id="fig-{k}"><img alt="{escape(k)} figure" src="{uri}"><figcaption>{escape(cap)}'
                       f"</figcaption></figure>" for k, cap, uri in figs)
    if animation:
        anim_uri = "data:image/gif;base64," + base64.b64encode(animation).decode("ascii")
        anim_html = (f'<figure id="animation"><img alt="animation of the runs" src="{anim_uri}">'
                     f"<figcaption>The runs side by side: ZMP triangle on the ground (red while the controller "
                     f"holds it at a bound), CoM and its ground projection (orange), pushes as red arrows. "
                     + ("MuJoCo runs: the sole drawn where it lies, the measured CoP as a purple diamond under it. "
                        if any(is_mujoco(r) for r in runs) else "") +
                     f"{escape(grey[:1].upper() + grey[1:] + '.' if grey else '')}</figcaption></figure>")
    else:
        anim_html = f"<p>{escape(note)}</p>"
    cons_note = _constraints_note(runs)
    verdict_note = _verdict_note(runs)
    title = f"{sc.name} on {robot.name}"
    files = _scenario_files(runs)
    if len(set(files)) == 1:
        scenarios = _scenario_section(runs[0], files[0])
    else:
        scenarios = "".join(f"<h3>{escape(_title(r))}</h3>{_scenario_section(r, f)}" for r, f in zip(runs, files))
    body = page(title, sc.description, [
        ("verdicts", "Verdict", f'<div class="verdicts">{verdicts}</div>\n{verdict_note}\n'),
        ("animation-section", "Animation", anim_html),
        ("summary-section", "Summary", _summary_table(runs)),
        ("figures", "Figures", fig_html + cons_note),
        ("scenario", "Scenario", scenarios),
        ("robot", "Robot", _robot_section(runs[0])),
        ("reproduce", "Reproduce", _reproduce_section(runs, command, note)),
    ])
    return body, len(animation or b"")


def write_report(
    runs: Sequence[SimulationResult],
    path: "str | os.PathLike[str]",
    command: str | None = None,
    animation: bytes | None = None,
    fps: float = 15.0,
    speed: float = 0.5,
    progress: Callable[[int, int], None] | None = None,
) -> Report:
    """Write :func:`render_report` of ``runs`` to ``path`` (atomically); returns what was written."""
    t0, c0 = time.perf_counter(), time.process_time()
    path = Path(path)
    text, anim_bytes = render_report(runs, command=command, animation=animation, fps=fps, speed=speed,
                                     progress=progress)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)
    return Report(path=path, bytes=len(text.encode("utf-8")), animation_bytes=anim_bytes,
                  seconds=time.perf_counter() - t0, cpu_seconds=time.process_time() - c0)

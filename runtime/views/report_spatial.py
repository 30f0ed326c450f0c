"""The one-file HTML report of 3-D runs (a ZMP in a support polygon), side by side.

The same page as :mod:`zmpguard.runtime.report` (inline figures and animation,
the same style, script and Content-Security-Policy), with the 3-D content. Runs on
zmpguard's own plant (:class:`~zmpguard.runtime.running.simulate_spatial.SpatialResult`) and
on MuJoCo with the sole free (:class:`~zmpguard.runtime.contact.validate_spatial.SpatialMujocoRun`,
``zmpguard validate ROBOT3D --report``) may share a report; a MuJoCo run's verdict is its
validation's (the sole rolled when a corner rose more than ``LIFT_TOL`` above the floor,
tipped past ``TIP_DEG``; recovered when it did not tip and ended flat at its posture),
measured on real contact and never decided again here:

* the verdict of each run, **judged again here against the real support polygon**
  from the run's own arrays (:func:`zmpguard.runtime.simulate_spatial.summarize_spatial`:
  tipped when the ZMP is more than ``ZMP_TOL`` outside an edge or the sole
  unloads, recovered when not tipped and the posture error is small), never the
  controller's margin; the edge crossed first and when;
* the summary table (clearance to the nearest edge, f_z, friction and yaw the
  sole needs, relaxed steps, time each condition kind was active);
* figures: the top view with the polygon and the ZMP paths, the ZMP's distance
  to the nearest edge over time, and 3-D snapshots from two views per run;
* the animation (:mod:`zmpguard.runtime.views.animate_spatial`): one row per run, the robot from the
  right and from the front, the sole from above;
* the scenario (as YAML, a download) when the run was made from one, the support
  polygon, and how to reproduce the runs.

Every user string is HTML-escaped.
"""

from __future__ import annotations

import base64
import datetime as _dt
import io
import platform
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml

from zmpguard.runtime.errors import AnimationError
from zmpguard.runtime.running.simulate_spatial import SpatialResult, edge_names, summarize_spatial
from zmpguard.runtime.views.animate_spatial import has_body
from zmpguard.runtime.views.report import escape, fmt_value, page, png_data_uri

__all__ = ["render_spatial_report", "spatial_verdict", "SPATIAL_ROWS", "SPATIAL_MUJOCO_ROWS"]

#: summary rows of a 3-D run: (key, label, unit, scale)
SPATIAL_ROWS = (
    ("recovered", "recovered", "", 1.0),
    ("law", "corrective law", "", 1.0),
    ("tipped", "sole tips (ZMP outside the real polygon)", "", 1.0),
    ("tip_at", "tips at", "s", 1.0),
    ("tip_edge", "edge crossed first", "", 1.0),
    ("zmp_max_outside_support", "ZMP max outside the polygon (<= 0: inside)", "mm", 1e3),
    ("zmp_min_clearance", "smallest ZMP clearance to an edge", "mm", 1e3),
    ("margin", "controller margin", "mm", 1e3),
    ("min_fz", "min vertical force f_z", "N", 1.0),
    ("max_friction_ratio", "friction the sole needs |f_t| / f_z", "", 1.0),
    ("max_yaw_per_fz", "yaw moment per newton |n_z'| / f_z", "m", 1.0),
    ("relaxed_steps", "steps with a relaxed condition", "", 1.0),
    ("final_posture_error", "final posture error", "rad", 1.0),
    ("diverged", "diverged", "", 1.0),
    ("n_steps", "steps", "", 1.0),
)
#: summary rows of a 3-D MuJoCo run (the sole free on real contact): (key, label, unit, scale)
SPATIAL_MUJOCO_ROWS = (
    ("recovered", "recovered (MuJoCo, sole free)", "", 1.0),
    ("law", "corrective law", "", 1.0),
    ("rolled", "sole rolls (a corner leaves the floor)", "", 1.0),
    ("rolled_at", "rolls at", "s", 1.0),
    ("max_lift_mm", "largest corner height above the floor", "mm", 1.0),
    ("final_lift_mm", "corner height at the end", "mm", 1.0),
    ("max_sink_mm", "deepest corner into the soft floor", "mm", 1.0),
    ("tipped", "sole tips (tilt past the limit)", "", 1.0),
    ("max_tilt_deg", "largest sole tilt", "deg", 1.0),
    ("cop_vs_zmp_before_push_mm", "|CoP - ZMP| before the push", "mm", 1.0),
    ("final_posture_error", "final posture error", "rad", 1.0),
    ("diverged_at", "MuJoCo unstable at", "s", 1.0),
    ("steps", "steps", "", 1.0),
)


def _mujoco(r: Any) -> bool:
    return getattr(r, "engine", "") == "mujoco"


def _title(r: Any) -> str:
    what = f"with invariance control ({r.law})" if r.law != "off" else "without invariance control"
    return f"MuJoCo, {what}" if _mujoco(r) else what


def _mujoco_verdict(r: Any) -> tuple[str, list[str], dict[str, Any]]:
    """A MuJoCo run's verdict, as its validation measured it on real contact."""
    s = dict(r.summary or {})
    reasons = []
    if s.get("diverged_at") is not None:
        reasons.append(f"MuJoCo became unstable at t = {s['diverged_at']:.3f} s; the run stops there")
    if s.get("rolled"):
        word = "tipped" if s.get("tipped") else ("recovered after rolling" if s.get("recovered") else "rolled")
        reasons.append(f"a sole corner rose {s['max_lift_mm']:.2f} mm above the floor (the sole rolled about an "
                       f"edge) from t = {s['rolled_at']:.3f} s")
        if s.get("tipped"):
            reasons.append(f"the sole tilted {s['max_tilt_deg']:.1f} deg (past the fall limit) at t = {s['tip_at']:.3f} s")
        elif s.get("final_lift_mm") is not None:
            reasons.append(f"at the end the highest corner is {s['final_lift_mm']:.2f} mm above the floor")
    else:
        word = "recovered" if s.get("recovered") else "not recovered"
        reasons.append(f"the sole stayed flat on the floor (corners within {s.get('max_lift_mm', 0.0):.2f} mm)")
    if s.get("final_posture_error") is not None:
        reasons.append(f"the final posture error is {s['final_posture_error']:.2g} rad")
    if s.get("cop_vs_zmp_before_push_mm") is not None:
        reasons.append(f"before the push the measured CoP was within {s['cop_vs_zmp_before_push_mm']:.2g} mm of the "
                       "controller's ZMP")
    return word, reasons, s


def spatial_verdict(r: SpatialResult) -> tuple[str, list[str], dict[str, Any]]:
    """``(word, reasons, summary)``: the run judged against its real support polygon
    from its arrays (the summary saved with it is not trusted for the verdict); a MuJoCo run
    by its validation."""
    if _mujoco(r):
        return _mujoco_verdict(r)
    s = summarize_spatial(r, diverged=bool((r.summary or {}).get("diverged", False)))
    s = {**(r.summary or {}), **s}
    out = s["zmp_max_outside_support"]
    reasons = []
    if s["tipped"]:
        word = "tipped"
        if s.get("tip_at") is not None:
            reasons.append(f"the ZMP left the support polygon over the {s['tip_edge']} edge at t = "
                           f"{s['tip_at']:.3f} s" if s["tip_edge"] != "unloaded" else
                           f"the sole unloaded (f_z <= 0) at t = {s['tip_at']:.3f} s")
        if out is not None:
            reasons.append(f"the ZMP went up to {out * 1e3:.1f} mm outside the polygon (the sole rotates about "
                           "that edge)")
        if s.get("diverged"):
            reasons.append("the state became non-finite")
    else:
        word = "recovered" if s["recovered"] else "not recovered"
        if out is not None:
            reasons.append(f"the ZMP stayed inside the support polygon, at least {-out * 1e3:.1f} mm from every edge")
        if s["recovered"]:
            reasons.append(f"the posture came back to within {s['final_posture_error']:.2g} rad")
        else:
            reasons.append(f"the final posture error is {s['final_posture_error']:.2g} rad")
    if s.get("min_fz") is not None:
        reasons.append(f"the sole carried at least {s['min_fz']:.0f} N; it needs friction {s['max_friction_ratio']:.3f}")
    if s.get("relaxed_steps"):
        reasons.append(f"the controller relaxed a condition at {s['relaxed_steps']} steps")
    return word, reasons, s


def _figures(runs: Sequence[Any]) -> list[tuple[str, str, str]]:
    from zmpguard.runtime.views.spatial_plots import plot_snapshots_3d, plot_zmp_time, plot_zmp_top

    labels = [_title(r) for r in runs]
    specs: list[tuple[str, str, Callable[[], Any]]] = [
        ("top", "Top view of the sole (mm): the support polygon (solid), the polygon shrunk by the controller's "
                "margin (dashed) and the ZMP path of each run; dots at the pushes.",
         lambda: plot_zmp_top(list(runs), labels)),
        ("edge", "The ZMP's distance outside the support polygon over time, max over the edges of e_i^T p - d_i "
                 "(mm; <= 0 inside, the margin dashed).", lambda: plot_zmp_time(list(runs), labels)),
    ]
    mj = [r for r in runs if _mujoco(r)]
    if mj:
        from zmpguard.runtime.views.validate_plots import plot_sole_lift

        specs.append(("lift", "MuJoCo, the sole free: the highest sole corner above the floor (mm; the sole rolls "
                              "past the dashed limit) and the sole's tilt (deg).",
                      lambda: plot_sole_lift(mj, [_title(r) for r in mj])))
    for k, r in enumerate(runs):
        if r.segments and np.isfinite(r.points[:, 0, 0]).any():
            T = float(r.t[-1])
            times = [t for t in (0.0, 0.3, 0.6, 1.5) if t <= T] or [0.0]
            specs.append((f"snapshots{k}", f"3-D snapshots, {labels[k]}: the robot at t = "
                                           + ", ".join(f"{t:g}" for t in times) + " s from two views; the polygon "
                                           "on the ground, the ZMP red.",
                          lambda r=r, times=times: plot_snapshots_3d(r, times, views=((12, -60), (0, 0)))))
    return [(key, caption, png_data_uri(make())) for key, caption, make in specs]


def _summary_table(rows: Sequence[dict[str, Any]], runs: Sequence[Any]) -> str:
    head = "".join(f"<th>{escape(_title(r))}</th>" for r in runs)
    body = []
    table = (() if all(_mujoco(r) for r in runs) else SPATIAL_ROWS) + (
        SPATIAL_MUJOCO_ROWS[2:] if any(_mujoco(r) for r in runs) and not all(_mujoco(r) for r in runs)
        else SPATIAL_MUJOCO_ROWS if any(_mujoco(r) for r in runs) else ())
    for key, label, unit, scale in table:
        cells = []
        for s in rows:
            v = s.get(key)
            if isinstance(v, float) and scale != 1.0:
                v = v * scale
            cells.append(f'<td class="num">{escape(fmt_value(v))}</td>')
        body.append(f"<tr><th>{escape(label)}{f' [{unit}]' if unit else ''}</th>{''.join(cells)}</tr>")
    kinds = sorted({k for s in rows for k in (s.get("active_fraction") or {})})
    for k in kinds:
        cells = "".join(f'<td class="num">{fmt_value((s.get("active_fraction") or {}).get(k))}</td>' for s in rows)
        body.append(f"<tr><th>time the {escape(k)} condition was active [fraction]</th>{cells}</tr>")
    return f"<table><tr><th></th>{head}</tr>{''.join(body)}</table>"


def _scenario_name(r: Any) -> str:
    return str((r.summary or {}).get("scenario") or getattr(r, "scenario_name", "") or "")


def _scenario_section(r: Any) -> str:
    spec = (r.summary or {}).get("scenario_spec")
    pushes = "".join(f"<tr><td class=\"num\">{p.t:g}</td><td>{escape(p.point)}</td>"
                     f"<td class=\"num\">{', '.join(f'{v:g}' for v in p.impulse)}</td>"
                     f"<td class=\"num\">{float(np.linalg.norm(p.impulse)):g}</td></tr>" for p in r.pushes)
    dt = float(r.t[1] - r.t[0]) if len(r.t) > 1 else float("nan")
    txt = ""
    if spec:
        text = yaml.safe_dump(spec, sort_keys=False)
        name = f"{spec.get('name', 'scenario')}.yaml"
        uri = "data:application/x-yaml;base64," + base64.b64encode(text.encode("utf-8")).decode("ascii")
        txt = (f'<details><summary>the scenario as YAML (<a download="{escape(name)}" href="{uri}">download '
               f"{escape(name)}</a>)</summary><pre><code>{escape(text)}</code></pre></details>")
    return f"""
<table>
<tr><th>scenario</th><td>{escape(_scenario_name(r) or '—')}</td></tr>
<tr><th>duration, step</th><td>{float(r.t[-1]):g} s at dt = {dt * 1e3:g} ms ({len(r.zmp)} steps)</td></tr>
<tr><th>law</th><td>{escape(r.law)}</td></tr>
</table>
<h3>Pushes</h3>
<table><tr><th>t [s]</th><th>point</th><th>impulse (x, y, z) [N s]</th><th>|impulse| [N s]</th></tr>{pushes}</table>
{txt}"""


def _robot_section(r: SpatialResult) -> str:
    V = np.asarray(r.support_polygon, float)
    names = edge_names(V)
    verts = "".join(f"<tr><td class=\"num\">{i}</td><td class=\"num\">{x * 1e3:.1f}</td><td class=\"num\">"
                    f"{y * 1e3:.1f}</td><td>{escape(names[i])} (to vertex {(i + 1) % len(V)})</td></tr>"
                    for i, (x, y) in enumerate(V))
    return f"""
<table>
<tr><th>name</th><td>{escape(r.robot)}</td></tr>
<tr><th>joints</th><td>{len(r.joint_names)}: {escape(', '.join(r.joint_names))}</td></tr>
</table>
<h3>Support polygon (sole frame, counter-clockwise; the real support the verdicts use)</h3>
<table><tr><th>vertex</th><th>x [mm]</th><th>y [mm]</th><th>edge from it</th></tr>{verts}</table>"""


def _reproduce(runs: Sequence[SpatialResult], command: str | None, note: str) -> str:
    from zmpguard.runtime.running.simulate import provenance

    version = provenance(None)["zmpguard"]
    recipe = []
    for r in runs:
        sc = _scenario_name(r) or "SCENARIO"
        recipe.append(f"zmpguard validate {r.robot} --scenario {sc} --out out --report" if _mujoco(r) else
                      f"zmpguard simulate {r.robot} --scenario {sc} --law {r.law} --out out")
    recipe.append("zmpguard report " + " ".join(f"out/{r.stem}.npz" for r in runs) + " -o report.html")
    return f"""
<p>This report: <code>{escape(command or '— (made from Python)')}</code>, zmpguard {escape(version)},
Python {escape(platform.python_version())} on {escape(platform.system())} {escape(platform.machine())},
{escape(_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'))}. {escape(note)}</p>
<p>To reproduce the runs:</p>
<pre><code>{escape(chr(10).join(recipe))}</code></pre>"""


def render_spatial_report(runs: Sequence[SpatialResult], command: str | None = None, animation: bytes | None = None,
                          fps: float = 15.0, speed: float = 0.5,
                          progress: Callable[[int, int], None] | None = None) -> tuple[str, int]:
    """The 3-D report's HTML text and the size (bytes) of its animation (see the module doc)."""
    bad = [type(r).__name__ for r in runs if not (isinstance(r, SpatialResult) or _mujoco(r))]
    if bad:
        raise AnimationError(f"the 3-D report needs full 3-D runs, got {', '.join(sorted(set(bad)))}",
                             fix="give the .npz files written by zmpguard simulate ROBOT3D --out or validate --out")
    judged = [spatial_verdict(r) for r in runs]
    note = ""
    if animation is None:
        from zmpguard.runtime.views.animate import animate

        buf = io.BytesIO()
        anim = animate(list(runs), buf, fps=fps, speed=speed, format="gif", progress=progress)
        animation = buf.getvalue()
        note = f"Animation: {anim.frames} frames at {fps:g} fps, {speed:g}x speed."
    figs = _figures(runs)
    verdicts = "".join(
        f'<div class="verdict {"ok" if w == "recovered" else "bad"}"><h3>{escape(_title(r))}: <span class="badge">'
        f'{escape(w)}</span></h3><ul>{"".join(f"<li>{escape(x)}</li>" for x in why)}</ul></div>'
        for r, (w, why, _s) in zip(runs, judged))
    fig_html = "".join(f'<figure id="fig-{k}"><img alt="{escape(k)} figure" src="{uri}"><figcaption>{escape(cap)}'
                       f"</figcaption></figure>" for k, cap, uri in figs)
    anim_uri = "data:image/gif;base64," + base64.b64encode(animation).decode("ascii")
    body = all(has_body(r) for r in runs)
    anim_html = (f'<figure id="animation"><img alt="animation of the runs" src="{anim_uri}"><figcaption>'
                 + ("One row per run: the robot seen from the right and from the front (its links where the build's "
                    "kinematics put them), with the support polygon's extent, the ZMP, the capture point"
                    + (" and the measured CoP" if any(_mujoco(r) for r in runs) else "")
                    + " on the ground, and the sole from above with the ZMP's path; " if body else
                    "The runs side by side from above: the support polygon, the ZMP's path and the ZMP; ")
                 + "the ZMP red while the controller holds it on an edge, a run grey from when its real foot would "
                   "tip.</figcaption></figure>")
    sc_name = _scenario_name(runs[0]) or "3-D run"
    title = f"{sc_name} on {runs[0].robot}"
    scen = "".join(f"<h3>{escape(_title(r))}</h3>{_scenario_section(r)}" for r in runs)
    body = page(title, "3-D: the ZMP in the support polygon of the stance sole. Verdicts are judged against "
                "the real polygon" + (" and, on MuJoCo, the sole's real contact." if any(_mujoco(r) for r in runs)
                                      else "."), [
        ("verdicts", "Verdict", f'<div class="verdicts">{verdicts}</div>'),
        ("animation-section", "Animation", anim_html),
        ("summary-section", "Summary", _summary_table([s for _w, _y, s in judged], runs)),
        ("figures", "Figures", fig_html),
        ("scenario", "Scenario", scen),
        ("robot", "Robot", _robot_section(runs[0])),
        ("reproduce", "Reproduce", _reproduce(runs, command, note)),
    ])
    return body, len(animation)

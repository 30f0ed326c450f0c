"""The one-file HTML report of a run with the stepping backup
(:class:`~zmpguard.runtime.running.backup.BackupResult`, ``zmpguard simulate --out`` of a scenario
with a ``backup:`` block): its verdict, the animation (:mod:`zmpguard.runtime.views.animate`: the
stepping sole appears at touchdown), the summary's backup rows, the two figures of
:mod:`zmpguard.runtime.views.backup_plots` (the support growing at touchdown, the step's
snapshots), the scenario and how it was made. The page is :func:`zmpguard.runtime.views.report.page`'s.
"""

from __future__ import annotations

import base64
import io
import json
from typing import Any, Callable

__all__ = ["render_backup_report", "BACKUP_REPORT_ROWS"]

#: the summary rows of the report: (key, label, unit)
BACKUP_REPORT_ROWS: tuple[tuple[str, str, str], ...] = (
    ("recovered", "recovered", ""), ("failure", "failure", ""), ("failed_at", "failed at", "s"),
    ("one_foot_recovered", "one foot alone recovered", ""), ("backup_at", "backup (trigger) at", "s"),
    ("touchdown_at", "touchdown at", "s"), ("step_length", "step length (landing heel - stance heel)", "m"),
    ("both_feet_flat", "both feet flat", ""), ("touchdown_pull_impulse_Ns", "touchdown pull impulse", "N s"),
    ("touchdown_cop_excursion_mm", "touchdown CoP excursion", "mm"), ("zmp_min", "total CoP min", "m"),
    ("zmp_max", "total CoP max", "m"), ("min_vertical_force_stance", "least stance load", "N"),
    ("min_vertical_force_step", "least stepping-sole load", "N"), ("final_error", "final posture error", "rad"),
    ("final_speed", "final joint speed", "rad/s"), ("max_torque_limit_violation", "torque beyond the limits", "N m"))


def render_backup_report(res: Any, command: str | None = None, fps: float = 15.0, speed: float = 0.5,
                         progress: Callable[[int, int], None] | None = None) -> tuple[str, int]:
    """The report's HTML text and the size (bytes) of its embedded animation (GIF at ``fps`` frames
    per second, ``speed`` simulated seconds per video second; none without stick-figure segments)."""
    from zmpguard.runtime.views.animate import animate
    from zmpguard.runtime.views.backup_plots import plot_step_snapshots, plot_support
    from zmpguard.runtime.views.report import escape, fmt_value, page, png_data_uri

    s = res.summary
    anim = b""
    if res.segments:
        buf = io.BytesIO()
        a = animate([res], buf, fps=fps, speed=speed, format="gif", progress=progress)
        anim = buf.getvalue()
        note = f"{a.frames} frames at {fps:g} fps, {speed:g}x speed."
    word = "recovered" if s.get("recovered") else "not recovered"
    verdict = (f'<div class="verdicts"><div class="verdict {"ok" if s.get("recovered") else "bad"}"><h3>with the '
               f'backup step: <span class="badge">{word}</span></h3><ul>'
               + (f"<li>{escape(s.get('failure'))}</li>" if s.get("failure") else
                  "<li>standing still at the end in the standing posture, both feet flat</li>")
               + "</ul></div></div>")
    if anim:
        uri = "data:image/gif;base64," + base64.b64encode(anim).decode("ascii")
        anim_html = (f'<figure id="animation"><img alt="animation of the run" src="{uri}"><figcaption>The run: '
                     f"the total centre of pressure as the triangle, the stepping sole on the ground from "
                     f"touchdown, the phase in the status line, greyed from the verdict's first failure. "
                     f"{escape(note)}</figcaption></figure>")
    else:
        anim_html = "<p>No animation: the result carries no stick-figure segments.</p>"
    rows = "".join(f"<tr><td>{escape(lab)}</td><td>{escape(fmt_value(s.get(k)))}</td><td>{escape(u)}</td></tr>"
                   for k, lab, u in BACKUP_REPORT_ROWS)
    table = f"<table><tr><th>quantity</th><th>value</th><th>unit</th></tr>{rows}</table>"
    figs = [("support", "The centres of pressure over the support: the stance foot alone, from touchdown the hull "
                        "of both soles.", plot_support(res))]
    if res.segments:
        figs.append(("snapshots", "The step: stick figures from the push to the end.",
                     plot_step_snapshots(res, res.segments)))
    fig_html = "".join(f'<figure id="fig-{k}"><img alt="{escape(k)} figure" src="{png_data_uri(f)}"><figcaption>'
                       f"{escape(cap)}</figcaption></figure>" for k, cap, f in figs)
    scen = f"<pre>{escape(json.dumps(res.scenario.to_dict(), indent=1))}</pre>"
    made = s.get("command")
    repro = (f"<p>Made by <code>{escape(made)}</code>.</p>" if made else "<p>Made from Python.</p>") + \
        (f"<p>This report: <code>{escape(command)}</code>.</p>" if command else "")
    sc = res.scenario
    body = page(f"{sc.name} on {sc.robot}: the backup step", sc.description, [
        ("verdicts", "Verdict", verdict), ("animation-section", "Animation", anim_html),
        ("summary-section", "Summary", table), ("figures", "Figures", fig_html),
        ("scenario", "Scenario", scen), ("reproduce", "Reproduce", repro)])
    return body, len(anim)

"""The bundled 3-D demonstration: a humanoid on one foot, pushed from the front
and from the side, with and without invariance control.

The scenarios are YAML files (``runtime/scenarios_spatial/*.yaml``, loaded and
validated by :mod:`zmpguard.runtime.scenario_spatial`); every function here
takes a bundled name, a file path or a loaded
:class:`~zmpguard.runtime.scenario_spatial.SpatialScenario`. The ``talos3d``
posture stands on the left sole with the right leg lifted (hip -0.6, knee 1.2,
ankle -0.6 rad), the arms slightly spread, and the stance hip and ankle roll and
pitch solved (Newton on the CoM, CasADi AD, offline) so that the CoM is above
(5, 0) mm of the sole, the polygon's centre: the static ZMP sits mid-foot.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.running.simulate_spatial import SpatialResult
from zmpguard.runtime.setup.scenario_spatial import SpatialScenario, bundled_spatial_scenarios, load_spatial_scenario

__all__ = ["SPATIAL_SCENARIOS", "spatial_scenario", "run_spatial_scenario", "spatial_demo", "spatial_comparison",
           "validate_spatial_scenario",
           "check_spatial_scenario", "spatial_posture", "as_spatial_scenario"]

log = logging.getLogger(__name__)



class _Bundled(Mapping[str, dict]):
    """name -> the bundled scenario as a dict (robot, posture, duration, margin, pushes
    as (t, point, impulse), about), read from the YAML files on first use."""

    def __getitem__(self, name: str) -> dict:
        return _legacy(load_spatial_scenario(name))

    def __iter__(self):  # type: ignore[override]
        return iter(bundled_spatial_scenarios(training=True))

    def __len__(self) -> int:
        return len(bundled_spatial_scenarios(training=True))


#: the bundled 3-D scenarios by name (views of the YAML files)
SPATIAL_SCENARIOS: Mapping[str, dict] = _Bundled()


def _legacy(sc: SpatialScenario) -> dict[str, Any]:
    return {"robot": sc.robot, "posture": dict(sc.posture), "duration": sc.duration, "margin": sc.margin,
            "pushes": [(p.t, p.point, tuple(p.impulse)) for p in sc.pushes], "about": sc.description,
            "scenario": sc}


def as_spatial_scenario(source: Any, robot: Any = None) -> SpatialScenario:
    """``source`` (a bundled name, a YAML path, a mapping or a SpatialScenario) as a
    validated scenario, checked against ``robot`` (a description or a build) if given."""
    if isinstance(source, SpatialScenario):
        return load_spatial_scenario(source.to_dict(), robot) if robot is not None else source
    return load_spatial_scenario(source, robot)


def spatial_scenario(name: Any) -> dict[str, Any]:
    """The 3-D scenario ``name`` (bundled name or file) as a dict: robot, posture
    (joint -> rad), duration (s), margin (m), pushes ``(t, point, impulse)``, about,
    and the loaded ``scenario``."""
    return _legacy(as_spatial_scenario(name))


def check_spatial_scenario(name: Any, joint_names: Any, robot: Any = None) -> dict[str, Any]:
    """The scenario ``name``, checked against a robot (its joints, limits and points
    when ``robot`` is given, else the joint names only)."""
    sc = as_spatial_scenario(name, robot)
    unknown = sorted(set(sc.posture) - set(joint_names))
    if unknown:
        shown = ", ".join(unknown[:4]) + (f" and {len(unknown) - 4} more" if len(unknown) > 4 else "")
        raise ScenarioError(f"scenario {sc.name!r} is for {sc.robot}: its posture names joints {shown} "
                            "that this robot does not have")
    return _legacy(sc)


def spatial_posture(build: Any, posture: Mapping[str, float]) -> np.ndarray:
    """The posture (joint -> rad, the others 0) as q in the build's joint order."""
    unknown = sorted(set(posture) - set(build.joint_names))
    if unknown:
        raise ScenarioError(f"posture names joints {', '.join(unknown)} that {build.robot} does not have")
    return np.array([float(posture.get(j, 0.0)) for j in build.joint_names])


def run_spatial_scenario(build: Any, name: Any, law: str | None = None, **kw: Any) -> SpatialResult:
    """Run the 3-D scenario ``name`` (bundled name, file or SpatialScenario) on ``build``
    with ``law`` (default: the scenario's; ``off``: nominal control only); ``kw`` replaces
    the scenario's settings (its fields: ``margin``, ``enabled``, ``f_min``, ``mu``,
    ``mu_yaw``, ``switching``, ``omega``, ``dt``, ...), ``params`` the controller settings
    packed from them, ``saturate`` (default True) whether the motors saturate at their effort
    limits. The same run as ``simulate(build, scenario)``."""
    import dataclasses

    from zmpguard.runtime.running.simulate import closed_loop
    from zmpguard.runtime.running.simulate_spatial import spatial_result
    from zmpguard.runtime.spatial import pack_spatial_params

    sc = as_spatial_scenario(name, build)
    if law is not None:
        sc = sc.with_law(law)
    params = kw.pop("params", None)
    saturate = bool(kw.pop("saturate", True))
    if kw:
        sc = dataclasses.replace(sc, **kw)
    poly = build.manifest["support_polygon"]
    p = None if params is None else pack_spatial_params(params, poly, sc.edge_margin(poly), sc.mu_yaw, build.param_layout)
    return spatial_result(build, sc, closed_loop(build, sc, p=p, saturate=saturate))


def spatial_demo(build: Any, out_dir: str | Path | None = None) -> dict[str, dict[str, SpatialResult]]:
    """The bundled scenarios of the build's robot with invariance control (``nearest``) and
    without (``off``); with ``out_dir`` also the figures (top view, ZMP over time, 3-D
    snapshots) and each run's arrays and summary. Returns scenario -> law -> result."""
    runs: dict[str, dict[str, SpatialResult]] = {}
    for name in bundled_spatial_scenarios(build.robot):
        runs[name] = {law: run_spatial_scenario(build, name, law) for law in ("nearest", "off")}
        if out_dir is not None:
            _write_comparison(runs[name], Path(out_dir), name)
    return runs


def _write_comparison(by_law: Mapping[str, SpatialResult], out: Path, name: str) -> dict[str, Path]:
    """The figures and data of one scenario's runs (law -> run, the corrective law first):
    ``<name>_zmp_top.png``, ``<name>_zmp_time.png`` (both runs), and per run its ``.npz``,
    ``.json`` and ``<name>_<law>_snapshots.png``; every file atomic. Returns key -> path."""
    from zmpguard.runtime.files import write_pngs
    from zmpguard.runtime.views.spatial_plots import SNAPSHOT_TIMES, plot_snapshots_3d, plot_zmp_time, plot_zmp_top

    out.mkdir(parents=True, exist_ok=True)
    rs = list(by_law.values())
    labels = [f"invariance control ({law})" if law != "off" else "nominal only (off)" for law in by_law]
    files = {f"figure.{k}": v for k, v in write_pngs({"zmp_top": plot_zmp_top(rs, labels),
                                                      "zmp_time": plot_zmp_time(rs, labels)}, out, name, 110,
                                                     tight=True).items()}
    for law, r in by_law.items():
        files.update({f"{law}.{k}": v for k, v in r.save(out, f"{name}_{law}").items()})
        snap = plot_snapshots_3d(r, list(SNAPSHOT_TIMES), views=((12, -60), (0, 0)))
        files[f"figure.{law}.snapshots"] = write_pngs({"snapshots": snap}, out, f"{name}_{law}", 100, tight=True)[
            "snapshots"]
    return files


def spatial_comparison(build: Any, scenario: Any, out_dir: str | Path | None = None, *, report: bool = True,
                       animate: bool = False, command: str | None = None,
                       progress: Any = None) -> tuple[dict[str, SpatialResult], dict[str, Path]]:
    """``zmpguard demo`` on a 3-D robot: the scenario under its corrective law and with
    invariance control off; with ``out_dir`` the figures and data of
    :func:`spatial_demo`, ``comparison.json`` (law -> summary), and optionally the animation
    ``<scenario>.gif`` and the report ``<scenario>_report.html``. Returns the runs (law -> run)
    and the files written."""
    import json

    from zmpguard.runtime.running.simulate import simulate

    sc = as_spatial_scenario(scenario, build)
    law = sc.corrective_law
    runs = {law: simulate(build, sc.with_law(law), progress=progress),
            "off": simulate(build, sc.with_law("off"), progress=progress)}
    files: dict[str, Path] = {}
    if out_dir is None:
        return runs, files
    from zmpguard.runtime.files import atomic_write_text

    out = Path(out_dir)
    files.update(_write_comparison(runs, out, sc.name))
    comp = out / "comparison.json"
    atomic_write_text(comp, json.dumps({k: r.summary for k, r in runs.items()}, indent=1) + "\n")
    files["comparison"] = comp
    gif = None
    if animate:
        from zmpguard.runtime.views.animate import animate as render

        files["animation"] = out / f"{sc.name}.gif"
        render(list(runs.values()), files["animation"])
        gif = files["animation"].read_bytes()
    if report:
        from zmpguard.runtime.views.report import write_report

        files["report"] = out / f"{sc.name}_report.html"
        write_report(list(runs.values()), files["report"], command=command, animation=gif)
    return runs, files


def validate_spatial_scenario(build: Any, name: Any, law: str | None = None, **kw: Any) -> Any:
    """The 3-D scenario ``name`` on MuJoCo with the sole free under one law (default: the
    scenario's), :func:`zmpguard.runtime.contact.validate_spatial.validate_spatial_run`; ``kw``
    replaces the scenario's settings, ``params`` the controller settings packed from them,
    ``contact`` the MuJoCo settings, ``stop_after_tip`` (s) ends the run that long after the sole
    tipped, ``saturate`` (default True) whether the motors saturate at their effort limits
    (:func:`~zmpguard.runtime.contact.validate_spatial.validate_spatial_run`)."""
    import dataclasses

    from zmpguard.runtime.contact.mjcf import ContactSettings
    from zmpguard.runtime.contact.validate_spatial import validate_spatial_run
    from zmpguard.runtime.spatial import pack_spatial_params

    sc = as_spatial_scenario(name, build)
    if law is not None:
        sc = sc.with_law(law)
    params = kw.pop("params", None)
    contact = kw.pop("contact", None) or ContactSettings()
    stop_after_tip = kw.pop("stop_after_tip", None)
    saturate = bool(kw.pop("saturate", True))
    if kw:
        sc = dataclasses.replace(sc, **kw)
    poly = build.manifest["support_polygon"]
    p = None if params is None else pack_spatial_params(params, poly, sc.edge_margin(poly), sc.mu_yaw, build.param_layout)
    return validate_spatial_run(build, sc, contact, p=p, stop_after_tip=stop_after_tip, saturate=saturate)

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
from typing import Any, Mapping, Sequence

import numpy as np

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.running.simulate_spatial import SpatialResult, simulate_spatial
from zmpguard.runtime.setup.scenario_spatial import SpatialScenario, bundled_spatial_scenarios, load_spatial_scenario

__all__ = ["DEMO_SCENARIOS", "SPATIAL_SCENARIOS", "spatial_scenario", "run_spatial_scenario", "spatial_demo", "validate_spatial_scenario",
           "check_spatial_scenario", "spatial_posture", "as_spatial_scenario"]

log = logging.getLogger(__name__)

#: the reported 3-D scenarios (the ``*_train`` ones are for choosing the capture law's weights only)
DEMO_SCENARIOS: tuple[str, ...] = ("one_foot_frontal", "one_foot_lateral")


class _Bundled(Mapping[str, dict]):
    """name -> the bundled scenario as a dict (robot, posture, duration, margin, pushes
    as (t, point, impulse), about), read from the YAML files on first use."""

    def __getitem__(self, name: str) -> dict:
        return _legacy(load_spatial_scenario(name))

    def __iter__(self):  # type: ignore[override]
        return iter(bundled_spatial_scenarios())

    def __len__(self) -> int:
        return len(bundled_spatial_scenarios())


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
    with ``law`` (default: the scenario's; ``off``: nominal control only); ``kw``
    overrides the scenario's settings of :func:`simulate_spatial`."""
    sc = as_spatial_scenario(name, build)
    if law is not None:
        sc = sc.with_law(law)
    args = {**sc.run_kwargs(build.joint_names, build.description), **kw}
    if set(kw) - {"params", "stop_at_failure"}:
        args.pop("params")  # an explicit setting rebuilds the controller settings from the keywords
    res = simulate_spatial(build, sc.q_ref(build.joint_names), sc.duration, list(sc.pushes), **args)
    res.summary["scenario"] = sc.name
    res.summary["scenario_spec"] = sc.to_dict()
    return res


def spatial_demo(build: Any, out_dir: str | Path | None = None, laws: Sequence[str] = ("capture", "nearest", "off"),
                 scenarios: Sequence[Any] = DEMO_SCENARIOS, report: bool = False,
                 command: str | None = None) -> dict[str, dict[str, SpatialResult]]:
    """Each scenario (default: the two bundled pushes, frontal and lateral) under each law (default:
    the capture law, nearest and nominal control only); with ``out_dir`` also the figures (top view,
    ZMP over time, 3-D snapshots), each run's arrays and summary, and with ``report`` the one-file
    HTML report of each scenario's runs (``<scenario>_report.html``). Returns scenario -> law -> result."""
    runs: dict[str, dict[str, SpatialResult]] = {}
    for src in scenarios:
        sc = as_spatial_scenario(src, build)
        runs[sc.name] = {law: run_spatial_scenario(build, sc, law) for law in laws}
    if out_dir is not None:
        import matplotlib.pyplot as plt

        from zmpguard.runtime.files import atomic_write_text
        from zmpguard.runtime.views.spatial_plots import plot_snapshots_3d, plot_zmp_time, plot_zmp_top

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for name, by_law in runs.items():
            labels = [_LABELS.get(law, law) for law in by_law]
            rs = list(by_law.values())
            for kind, fn in (("top", plot_zmp_top), ("time", plot_zmp_time)):
                fig = fn(rs, labels)
                fig.savefig(out / f"{name}_zmp_{kind}.png", dpi=110, bbox_inches="tight")
                plt.close(fig)
            for law, r in by_law.items():
                r.save(out, f"{name}_{law}")
                fig = plot_snapshots_3d(r, [0.0, 0.3, 0.6, 1.5], views=((12, -60), (0, 0)))
                fig.savefig(out / f"{name}_{law}_snapshots.png", dpi=100, bbox_inches="tight")
                plt.close(fig)
            if report:
                from zmpguard.runtime.views.report_spatial import render_spatial_report

                html, _ = render_spatial_report(rs, command=command)
                atomic_write_text(out / f"{name}_report.html", html)
    return runs


#: how the demo's figures name each law
_LABELS = {"capture": "capture law", "nearest": "invariance control (nearest)", "weighted": "invariance control (weighted)",
           "min-norm": "invariance control (min-norm)", "off": "nominal only (off)"}


def validate_spatial_scenario(build: Any, name: Any, law: str | None = None, **kw: Any) -> Any:
    """The 3-D scenario ``name`` on MuJoCo with the sole free
    (:func:`zmpguard.runtime.validate_spatial.validate_spatial`)."""
    from zmpguard.runtime.contact.validate_spatial import validate_spatial

    sc = as_spatial_scenario(name, build)
    if law is not None:
        sc = sc.with_law(law)
    args = {**sc.run_kwargs(build.joint_names, build.description), **kw}
    if set(kw) - {"params", "contact"}:
        args.pop("params")
    return validate_spatial(build, sc.q_ref(build.joint_names), sc.duration, list(sc.pushes), **args)


_posture = spatial_posture  # the older private name (bench/spatial.py)

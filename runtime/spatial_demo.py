"""The bundled 3-D demonstration: a humanoid on one foot, pushed from the front
and from the side, with and without invariance control.

``SPATIAL_SCENARIOS`` holds, per scenario name, the robot, its reference
posture (joint -> rad; the other joints 0), the pushes and the run's settings.
The ``talos3d`` posture stands on the left sole with the right leg lifted
(hip -0.6, knee 1.2, ankle -0.6 rad), the arms slightly spread, and the stance
hip and ankle roll and pitch solved (Newton on the CoM, CasADi AD, offline) so
that the CoM is above (5, 0) mm of the sole, the polygon's centre: the
static ZMP sits mid-foot.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.simulate_spatial import SpatialPush, SpatialResult, simulate_spatial

__all__ = ["SPATIAL_SCENARIOS", "spatial_scenario", "run_spatial_scenario", "spatial_demo", "validate_spatial_scenario",
           "check_spatial_scenario", "spatial_posture"]

log = logging.getLogger(__name__)

_TALOS_ONE_FOOT = {
    "leg_left_6_joint": 0.133474, "leg_left_5_joint": -0.235459, "leg_left_4_joint": 0.5,
    "leg_left_3_joint": -0.264541, "leg_left_2_joint": -0.133474,
    "arm_left_2_joint": 0.25, "arm_left_4_joint": -0.5, "arm_right_2_joint": -0.25, "arm_right_4_joint": -0.5,
    "leg_right_3_joint": -0.6, "leg_right_4_joint": 1.2, "leg_right_5_joint": -0.6,
}

#: name -> robot, posture, pushes (t s, point, impulse N s world x, y, z), duration s, margin m
SPATIAL_SCENARIOS: dict[str, dict[str, Any]] = {
    "one_foot_frontal": {"robot": "talos3d", "posture": _TALOS_ONE_FOOT, "duration": 3.0, "margin": 0.005,
                         "pushes": [(0.2, "torso_2_link", (20.0, 0.0, 0.0))],
                         "about": "a 20 N s push forward at the torso (1.13 m): the ZMP runs to the toe edge"},
    "one_foot_lateral": {"robot": "talos3d", "posture": _TALOS_ONE_FOOT, "duration": 3.0, "margin": 0.005,
                         "pushes": [(0.2, "torso_2_link", (0.0, 13.0, 0.0))],
                         "about": "a 13 N s push to the left at the torso: the ZMP runs to the outer (left) edge"},
}


def spatial_scenario(name: str) -> dict[str, Any]:
    """The scenario ``name`` of :data:`SPATIAL_SCENARIOS`."""
    if name not in SPATIAL_SCENARIOS:
        raise ScenarioError(f"no 3-D scenario {name!r}; bundled: {', '.join(SPATIAL_SCENARIOS)}")
    return SPATIAL_SCENARIOS[name]


def check_spatial_scenario(name: str, joint_names: Any) -> dict[str, Any]:
    """The scenario ``name``, checked against a robot's joints (its posture names only them)."""
    sc = spatial_scenario(name)
    unknown = sorted(set(sc["posture"]) - set(joint_names))
    if unknown:
        shown = ", ".join(unknown[:4]) + (f" and {len(unknown) - 4} more" if len(unknown) > 4 else "")
        raise ScenarioError(f"scenario {name!r} is for {sc['robot']}: its posture names joints {shown} "
                            "that this robot does not have")
    return sc


def spatial_posture(build: Any, posture: Mapping[str, float]) -> np.ndarray:
    """The posture (joint -> rad, the others 0) as q in the build's joint order."""
    unknown = sorted(set(posture) - set(build.joint_names))
    if unknown:
        raise ScenarioError(f"posture names joints {', '.join(unknown)} that {build.robot} does not have")
    return np.array([float(posture.get(j, 0.0)) for j in build.joint_names])


def run_spatial_scenario(build: Any, name: str, law: str = "nearest", **kw: Any) -> SpatialResult:
    """Run the bundled 3-D scenario ``name`` on ``build`` with ``law`` (``off``:
    nominal control only); ``kw`` goes to :func:`simulate_spatial`."""
    sc = spatial_scenario(name)
    pushes = [SpatialPush(t, pt, tuple(imp)) for t, pt, imp in sc["pushes"]]
    return simulate_spatial(build, spatial_posture(build, sc["posture"]), sc["duration"], pushes, law=law,
                            margin=kw.pop("margin", sc["margin"]), **kw)


def spatial_demo(build: Any, out_dir: str | Path | None = None) -> dict[str, dict[str, SpatialResult]]:
    """Both scenarios with invariance control (``nearest``) and without (``off``);
    with ``out_dir`` also the figures (top view, ZMP over time, 3-D snapshots)
    and each run's arrays and summary. Returns scenario -> law -> result."""
    runs: dict[str, dict[str, SpatialResult]] = {}
    for name in SPATIAL_SCENARIOS:
        runs[name] = {law: run_spatial_scenario(build, name, law) for law in ("nearest", "off")}
    if out_dir is not None:
        import matplotlib.pyplot as plt

        from zmpguard.runtime.spatial_plots import plot_snapshots_3d, plot_zmp_time, plot_zmp_top

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for name, by_law in runs.items():
            labels = ["invariance control (nearest)", "nominal only (off)"]
            rs = [by_law["nearest"], by_law["off"]]
            for kind, fn in (("top", plot_zmp_top), ("time", plot_zmp_time)):
                fig = fn(rs, labels)
                fig.savefig(out / f"{name}_zmp_{kind}.png", dpi=110, bbox_inches="tight")
                plt.close(fig)
            for law, r in by_law.items():
                r.save(out, f"{name}_{law}")
                fig = plot_snapshots_3d(r, [0.0, 0.3, 0.6, 1.5], views=((12, -60), (0, 0)))
                fig.savefig(out / f"{name}_{law}_snapshots.png", dpi=100, bbox_inches="tight")
                plt.close(fig)
    return runs


def validate_spatial_scenario(build: Any, name: str, law: str = "nearest", **kw: Any) -> Any:
    """The bundled 3-D scenario ``name`` on MuJoCo with the sole free
    (:func:`zmpguard.runtime.validate_spatial.validate_spatial`)."""
    from zmpguard.runtime.validate_spatial import validate_spatial

    sc = spatial_scenario(name)
    pushes = [SpatialPush(t, pt, tuple(imp)) for t, pt, imp in sc["pushes"]]
    return validate_spatial(build, spatial_posture(build, sc["posture"]), sc["duration"], pushes, law=law,
                            margin=kw.pop("margin", sc["margin"]), **kw)


_posture = spatial_posture  # the older private name (bench/spatial.py)

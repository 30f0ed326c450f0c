"""The registry of functions a build exports: name -> ``casadi.Function``.

One place decides what enters the compiled library, so that generation, the
manifest and the runtime agree. ``ROLLOUTS`` names the step functions of the form
``step(x, p) -> x_next`` for which the build also emits a batched C loop.
"""

from __future__ import annotations

import casadi as ca

from zmpguard.codegen.control import control_functions, log_layout, param_layout
from zmpguard.codegen.estimation import estimation_functions
from zmpguard.codegen.model import PlanarModel
from zmpguard.codegen.zero_dynamics import ROLLOUTS as _ZD_ROLLOUTS
from zmpguard.codegen.zero_dynamics import corrective_mode_functions, zero_dynamics_functions

__all__ = ["build_functions", "export_functions", "rollout_names", "layouts", "SPATIAL_INTERPRETED"]

_MODEL_FUNCTIONS = (
    "mass_matrix", "bias", "inverse_dynamics", "forward_dynamics", "ground_wrench",
    "zmp", "zmp_gradients", "v_of_u", "com", "energy", "points",
)


#: the functions a 3-D build keeps for the CasADi interpreter instead of compiling them: no step
#: evaluates them (the controller and the estimator inline what they need), and compiled they were a
#: tenth of the 29-joint G1's compile time (84 of 910 CPU seconds, measured)
SPATIAL_INTERPRETED = ("zmp_gradients", "v_of_u", "energy", "bias", "momentum_terms", "capture_point")


def build_functions(model: PlanarModel, actuators: str = "motor",
                    backup: str | None = None) -> tuple[dict[str, ca.Function], dict[str, ca.Function]]:
    """``(exported, interpreted)``: every function of a build, by name, each built once.

    ``exported`` enters the compiled library (model, controller, plant, zero dynamics);
    ``actuators="rigid"``: the controller and plant of :mod:`zmpguard.codegen.control_rigid`;
    ``backup`` (a swing foot link or ``"auto"``): also the stepping backup's functions
    (:func:`zmpguard.codegen.step_control.step_functions`). ``interpreted`` holds the analysis-only
    functions a build keeps serialized for the CasADi interpreter (too large to be worth compiling,
    evaluated a handful of times): the corrective-mode linearisation of the motor-model controller (a
    rigid build has none); a 3-D build's are :data:`SPATIAL_INTERPRETED`."""
    out: dict[str, ca.Function] = {name: getattr(model, name) for name in _MODEL_FUNCTIONS}
    if getattr(model, "spatial", False) and actuators != "motor":
        from zmpguard.runtime.errors import BuildError

        raise BuildError("rigid actuators are implemented for planar robots only; build the 3-D robot with "
                         "actuators='motor'")
    if getattr(model, "spatial", False):  # 3-D: codegen/control_spatial.py (no zero dynamics yet)
        from zmpguard.codegen.control_spatial import spatial_control_functions

        out.update(spatial_control_functions(model))  # type: ignore[arg-type]
        out.update(estimation_functions(model))  # type: ignore[arg-type]
        return ({k: f for k, f in out.items() if k not in SPATIAL_INTERPRETED},
                {k: out[k] for k in SPATIAL_INTERPRETED})
    if actuators == "rigid":
        from zmpguard.codegen.control_rigid import rigid_control_functions

        out.update(rigid_control_functions(model))
    else:
        out.update(control_functions(model))
        out.update(estimation_functions(model))
    out.update(zero_dynamics_functions(model))
    if backup is not None:
        out.update(_backup_functions(model, backup))
    return out, (dict(corrective_mode_functions(model)) if actuators == "motor" else {})


def export_functions(model: PlanarModel, actuators: str = "motor", backup: str | None = None) -> dict[str, ca.Function]:
    """The functions of a build that enter its compiled library, by name (:func:`build_functions`)."""
    return build_functions(model, actuators, backup)[0]


def _backup_functions(model: PlanarModel, backup: str) -> dict[str, ca.Function]:
    from zmpguard.codegen.double_support import resolve_swing_foot
    from zmpguard.codegen.step_control import step_functions

    foot = resolve_swing_foot(model.description, None if backup == "auto" else backup)
    return step_functions(model, foot)


def rollout_names() -> list[str]:
    """Names of ``(x, p) -> x_next`` step functions that get a batched C rollout loop."""
    return list(_ZD_ROLLOUTS)


def layouts(model: PlanarModel, backup: str | None = None) -> dict[str, list[tuple[str, int]]]:
    """Vector layouts recorded in the manifest (the runtime packs by these names); with a backup
    also ``step_param``, ``step_des`` and ``step_log`` (:mod:`zmpguard.codegen.step_control`)."""
    if getattr(model, "spatial", False):
        from zmpguard.codegen.control_spatial import spatial_layouts

        return spatial_layouts(model)  # type: ignore[arg-type]
    out = {"param": param_layout(model.n), "log": log_layout(model.n)}
    if backup is not None:
        from zmpguard.codegen.step_control import step_des_layout, step_log_layout, step_param_layout

        out.update(step_param=step_param_layout(model.n), step_des=step_des_layout(model.n),
                   step_log=step_log_layout(model.n))
    return out

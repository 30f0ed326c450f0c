"""The ``backup:`` block of a scenario: the stepping backup's settings (:mod:`zmpguard.runtime.running.backup`).

One table, :data:`BACKUP_KEYS`, gives each key's default, its allowed range or choices and its meaning;
:class:`BackupSettings` (the validated block), :func:`parse_backup` (the checks, one line naming the key)
and :func:`backup_schema` (the block of ``schemas/scenario.schema.json``) are derived from it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

from zmpguard.runtime.errors import ScenarioError

__all__ = ["BACKUP_KEYS", "BACKUP_DEFAULTS", "BackupSettings", "parse_backup", "backup_schema"]


#: the ``backup:`` block, one row per key: (default, allowed range or choices, unit and meaning). The one
#: source of the settings' defaults, their checks, the JSON schema's block and the README's table.
BACKUP_KEYS: dict[str, tuple[Any, Any, str]] = {
    "strategy": ("step", ("step",), "the backup: put the other foot down"),
    "foot": ("auto", None, "the stepping foot's link (auto: the one leaf link named *foot other than the stance foot)"),
    "trigger": ("capture", ("failure", "capture"),
                "failure: the failure criterion's prediction; capture: also the capture point off the stance "
                "foot (on MuJoCo that of the state the ground brings the body to)"),
    # a push on the stepping leg itself flings it: a swing started from there first has to reverse a leg moving at
    # up to its speed limit, and the reaction through the hip tipped the stance foot within 10-25 ms where the
    # one-foot controller alone recovers (session 7: 6 of the 7 Monte-Carlo pushes the step lost; issue 28's note)
    "flung_speed": (5.0, (0.0, 1e3), "rad/s, the trigger waits while a joint of the stepping leg moves faster than "
                                     "this (the one-foot controller keeps control meanwhile); 0: no wait"),
    "capture": ("on", ("on", "off"), "on: both controllers keep the capture point (in the swing over the stance foot "
                                     "widened by swing_reach toward the landing, over both soles after touchdown) as "
                                     "law: capture does, the posture held meanwhile"),
    "swing_reach": (0.35, (0.0, 1.0), "how far the capture point may run toward the planned landing in the swing: "
                                      "0 kept over the stance foot, 1 over the hull of the stance foot and the "
                                      "landing sole"),
    "swing_body": (0.05, (1e-3, 1.0), "the weight of the joints other than the stepping leg's in moving the sole "
                                      "(the stepping leg's: 1)"),
    "swing_time": (0.35, (0.05, 2.0), "s, from the trigger to the planned touchdown"),
    "max_step": (0.75, (0.05, 3.0), "m, the largest |step_length| (heel to heel)"),
    "gap": (0.02, (0.0, 1.0), "m, the least clearance between the soles along x"),
    "lift": (0.05, (0.0, 0.5), "m, the sole's extra height midway through the swing"),
    "touchdown_speed": (0.1, (0.0, 2.0), "m/s, the sole's planned downward speed at touchdown"),
    "capture_offset": (0.2, (0.0, 1.0), "m, the capture point at touchdown this far inside the stepping sole "
                                        "from its far end"),
    "plan_iterations": (3, (0, 10), "model rollouts of the swing that refine the landing"),
    "knee": (0.4, (0.0, 1.5), "rad, the stance knee's flexion in the standing posture"),
    "step_knee": (0.05, (0.0, 1.5), "rad, the stepping knee's flexion in the standing posture"),
    # 0.7 (0.5 until session 4): the CoM settles nearer the sole that caught it; leaning 75 N s is then recovered
    # on the own plant (0.5: the rear knee at its 100 N m limit and the stance CoP off at 3.52 s), every other
    # point of the grid the same and the first 150 Monte-Carlo pushes the same (issue 28's note)
    "com_share": (0.7, (0.0, 1.0), "the standing posture's CoM this fraction of the way from the stance to the "
                                   "stepping sole's centre"),
    "knee_weight": (0.2, (1e-3, 1e3), "the stance knee's weight in the backup's QPs, times the law's"),
    "leg_weight": (0.05, (1e-3, 1e3), "the stepping leg's weight in the swing's QP"),
    "foot_omega": (25.0, (0.1, 1e3), "rad/s, the triple pole of the sole's tracking in the swing"),
    "omega": (7.0, (0.1, 1e3), "rad/s, the triple pole of the posture's tracking in double support"),
    "swing_omega": (7.0, (0.1, 1e3), "rad/s, the same during the swing"),
    "margin": (0.005, (0.0, 0.1), "m, each foot's centre of pressure kept this far inside it"),
    "min_normal_force": (30.0, (0.0, 1e5), "N, the least vertical load of each foot in double support"),
    "friction": (0.6, (1e-3, 10.0), "the friction coefficient the controllers keep"),
    "load_rate": (20.0, (0.0, 1e3), "1/s, the rate of the load distribution's nominal"),
    "return_after": (0.0, (0.0, 60.0), "s after touchdown at which the robot shifts its weight onto the stance foot, "
                                       "lifts the stepping foot once it carries less than liftoff_load and goes back "
                                       "to the scenario's one-foot controller (0: it stays in double support)"),
    "shift_time": (1.0, (0.1, 10.0), "s, the return's weight shift onto the stance foot (the posture on a quintic)"),
    "return_time": (0.6, (0.1, 5.0), "s, the lifted sole's travel from lift-off to its pose in the scenario's final "
                                     "posture"),
    "liftoff_load": (5.0, (0.0, 1e3), "N, the stepping sole's load below which the return lifts it"),
    # the controller's closed chain predicts the sole's forces lam = Lambda (... - 2 alpha J q' - alpha^2 (phi -
    # phi0)) (Lambda = (J M^-1 J^T)^-1): on real (compliant) contact the measured sole moves, and the spurious
    # force it predicts feeds back through the torques. With both contacts of time constant tc in series the
    # loop gain is about 4 alpha tc: MuJoCo's tc = 5 ms tips the stance foot at 40 (0.8) and at 200, and
    # recovers at 0, 5 and 10 (0.2), marginal at 20 (issue 28's note)
    "baumgarte": (10.0, (0.0, 1e3), "1/s, the closed chain's constraint stabilisation (plant and controller); "
                                    "keep 4 baumgarte t_c well below 1 for a contact of time constant t_c"),
}
#: the defaults of :data:`BACKUP_KEYS`
BACKUP_DEFAULTS: dict[str, Any] = {k: v[0] for k, v in BACKUP_KEYS.items()}


def _settings_class() -> type:
    fields = [(k, type(v), dataclasses.field(default=v)) for k, v in BACKUP_DEFAULTS.items()]

    def to_dict(self: Any) -> dict[str, Any]:
        """The block as the scenario file writes it (every key)."""
        return dataclasses.asdict(self)

    return dataclasses.make_dataclass("BackupSettings", fields, frozen=True, namespace={
        "to_dict": to_dict, "__doc__": "A scenario's validated ``backup:`` block (keys, defaults and meaning: "
                                       ":data:`BACKUP_KEYS`)."})


BackupSettings = _settings_class()
BackupSettings.__module__ = __name__  # pickles (process workers) by this module's name


def backup_schema() -> dict[str, Any]:
    """The JSON schema of the ``backup:`` block (``runtime/schemas/scenario.schema.json`` holds it)."""
    props: dict[str, Any] = {}
    for k, (d, allowed, doc) in BACKUP_KEYS.items():
        if isinstance(allowed, tuple) and allowed and isinstance(allowed[0], str):
            props[k] = {"enum": list(allowed), "default": d, "description": doc}
        elif allowed is None:
            props[k] = {"type": "string", "minLength": 1, "default": d, "description": doc}
        else:
            props[k] = {"type": "integer" if isinstance(d, int) else "number", "minimum": allowed[0],
                        "maximum": allowed[1], "default": d, "description": doc}
    return {"type": ["object", "null"], "additionalProperties": False, "properties": props,
            "description": "The stepping backup (zmpguard.runtime.backup): when the failure criterion fires, step; "
                           "every key has a default."}


def parse_backup(raw: Any, where: str = "backup") -> Any:
    """Validate a scenario's ``backup:`` block (None: no backup). Refuses unknown keys, other
    strategies and numbers out of range in one line naming the key."""
    if raw is None:
        return None
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"expected a mapping such as {{strategy: step}}, found {type(raw).__name__}", where)
    bad = sorted(str(k) for k in raw if k not in BACKUP_DEFAULTS)
    if bad:
        raise ScenarioError(f"unknown key(s) {', '.join(bad)}; allowed: {', '.join(BACKUP_DEFAULTS)}", where)
    kw: dict[str, Any] = {}
    for k, v in raw.items():
        d, allowed, _doc = BACKUP_KEYS[k]
        if isinstance(allowed, tuple) and isinstance(allowed[0], str):
            if v not in allowed:
                raise ScenarioError(f"unknown {k} {str(v)[:40]!r}; choose {' or '.join(allowed)}", f"{where}.{k}")
            kw[k] = v
        elif allowed is None:
            if not isinstance(v, str) or not v:
                raise ScenarioError(f"expected a link name or auto, found {str(v)[:40]!r}", f"{where}.{k}")
            kw[k] = v
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise ScenarioError(f"expected a number, found {str(v)[:40]!r}", f"{where}.{k}")
            if isinstance(d, int) and float(v) != int(v):
                raise ScenarioError(f"expected a whole number, found {v!r}", f"{where}.{k}")
            lo, hi = allowed
            if not lo <= float(v) <= hi:
                raise ScenarioError(f"must be within [{lo:g}, {hi:g}], found {float(v):g}", f"{where}.{k}")
            kw[k] = int(v) if isinstance(d, int) else float(v)
    return BackupSettings(**kw)

"""``run_bench``: run the selected sections and collect one JSON-ready result."""

from __future__ import annotations

import math
import os
import time
from typing import Any, Callable, Iterable, Mapping

from zmpguard.bench import sections as _sections  # noqa: F401  (registers every section)
from zmpguard.bench.context import Context, machine
from zmpguard.runtime.kinds import PLANAR
from zmpguard.bench.registry import SECTIONS, defaults, planar_only, resolve, targets

__all__ = ["run_bench", "refuse_planar_sections", "busy_machine", "check_targets", "config_for", "parse_setting", "UnknownConfigKeyError"]


class UnknownConfigKeyError(KeyError):
    """A configuration override names no section's key."""

    def __init__(self, key: str, known: Iterable[str]) -> None:
        self.key = key
        self.known = sorted(known)
        super().__init__(f"unknown bench setting {key!r}; known: {', '.join(self.known)}")

    def __str__(self) -> str:
        return self.args[0]


def config_for(quick: bool, config: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Every section's configuration (``--quick`` values when ``quick``) with
    ``config`` overrides; unknown keys raise :class:`UnknownConfigKeyError`."""
    cfg = defaults(quick)
    full = defaults(False)
    for k, v in (config or {}).items():
        if k not in cfg:
            raise UnknownConfigKeyError(k, cfg)
        cfg[k] = check_setting(k, v, full.get(k, cfg[k]))
    return cfg


#: an override's count may be at most this many times the full run's default (its time
#: grows with it): step_calls=1e12 would run for days
MAX_SETTING_SCALE = 1000


def check_setting(key: str, value: Any, default: Any) -> Any:
    """``value`` of the bench setting ``key`` checked against its ``default``: the same kind
    (a whole number for a count, a finite number for a tolerance, true/false, a list of
    such), counts >= 1 and at most :data:`MAX_SETTING_SCALE` times the default (the time the
    section takes grows with them). Raises ValueError naming the key."""
    from zmpguard.runtime.inputs import excerpt

    def finite(v: Any) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return False
        try:
            return math.isfinite(float(v))
        except OverflowError:  # an integer beyond any float
            return False

    def one(v: Any, d: Any) -> Any:
        if isinstance(d, bool):
            if not isinstance(v, bool):
                raise ValueError(f"--set {key}: expected true or false, found {excerpt(v)}")
            return v
        if isinstance(d, int):
            if not finite(v) or v != int(v):
                raise ValueError(f"--set {key}: expected a whole number, found {excerpt(v)}")
            v = int(v)
            cap = max(int(d), 1) * MAX_SETTING_SCALE
            if not 1 <= v <= cap:
                raise ValueError(f"--set {key}: {v} is outside [1, {cap:,}] (at most {MAX_SETTING_SCALE}x the "
                                 f"default {d}: the section's time grows with it)")
            return v
        if isinstance(d, float):
            if not finite(v) or v < 0:
                raise ValueError(f"--set {key}: expected a finite number >= 0, found {excerpt(v)}")
            if v > d * MAX_SETTING_SCALE:
                raise ValueError(f"--set {key}: {v:g} is above {d * MAX_SETTING_SCALE:g} ({MAX_SETTING_SCALE}x the "
                                 f"default {d:g})")
            return float(v)
        if isinstance(d, str) or d is None:  # a name, or a list of names (cold_robots=[a, b])
            names = v if isinstance(v, tuple) else (v,)
            if len(names) > 64 or not all(x is None or isinstance(x, str) for x in names):
                raise ValueError(f"--set {key}: expected a name or a list of names, found {excerpt(v)}")
            return v
        return v

    if isinstance(default, tuple):
        items = value if isinstance(value, tuple) else (value,)
        if not items or len(items) > 64:
            raise ValueError(f"--set {key}: expected a list of 1 to 64 values, found {len(items)}")
        return tuple(one(v, default[0]) if default else v for v in items)
    return one(value, default)


def check_targets(R: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Each registered target whose key this run measured: measured value, bound, met."""
    out = []
    for label, (key, op, bound, unit) in targets().items():
        if key not in R:
            continue
        val = R.get(key)
        met = None if val is None else (val <= bound if op == "<=" else val >= bound)
        out.append({"target": label, "key": key, "measured": val, "bound": f"{op} {bound:g} {unit}", "met": met})
    return out


def run_bench(
    robot: str = "humanoid8",
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
    build_root: "str | os.PathLike[str] | None" = None,
    config: Mapping[str, Any] | None = None,
    sections: Iterable[str] | None = None,
    native: bool = False,
) -> dict[str, Any]:
    """Run the benchmark sections; returns one JSON-ready dict.

    Args:
        robot: robot of the step, scenario and peer benchmarks (scenario
            ``one_leg_push_paper`` for humanoid8, else the robot's bundled scenario).
        quick: the short configuration of every section (``--quick``).
        progress: receives one short message per stage.
        build_root: root of the warm builds and of the cached C++ peer.
        config: overrides of section settings (see ``zmpguard.bench.registry.defaults``).
        sections: names to run (None: every default section); their requirements
            are added.
        native: compile both sides for this CPU (builds ``-O3 -march=native``, the C++ peers
            likewise); portable flags otherwise.
    """
    todo = resolve(None if sections is None else list(sections))
    cfg = config_for(quick, config)
    ctx = Context(robot=robot, quick=bool(quick), cfg=cfg, build_root=build_root, say=progress or (lambda m: None),
                  native=bool(native))
    R = ctx.R
    t_start = time.perf_counter()
    R.update({"robot": robot, "quick": bool(quick), "native": bool(native), "sections": [s.name for s in todo],
              "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()}})
    R["measured_at"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    R["machine"] = machine()
    R["machine"]["loadavg_start"] = _loadavg()
    refuse_planar_sections(ctx, todo)
    if ctx.kind == PLANAR and any(s.robot in ("planar", "any") for s in todo):
        ctx.build()  # loaded first, so that its load time is not inside a section's
        ctx.scenario()
    R.setdefault("checks", [])
    timings, loads = {}, {}
    for s in todo:
        t0, l0 = time.perf_counter(), _loadavg()
        s.fn(ctx)
        timings[s.name] = time.perf_counter() - t0
        loads[s.name] = {"before": l0, "after": _loadavg()}
    R["section_s"] = timings
    R["section_load"] = loads
    R["machine"]["loadavg_end"] = _loadavg()
    busy = busy_machine(R)
    R["machine"]["busy"] = busy
    if busy:
        ctx.notes.append(
            f"the machine was busy (1-minute load average up to {busy:.1f} on {R['machine']['cpus']} CPUs): wall-clock "
            "times are inflated and spread by preemption; ratios interleaved in one process are less affected, and "
            "the callgrind instruction counts (deterministic) are the figures to compare")
    R["all_checks_ok"] = bool(all(c["ok"] for c in R["checks"]))
    R["targets"] = check_targets(R)
    R["notes"] = ctx.notes
    R["total_s"] = time.perf_counter() - t_start
    return R


def refuse_planar_sections(ctx: Context, todo: Iterable[Any]) -> None:
    """Refuse in one line (:class:`~zmpguard.runtime.errors.KindError`), before anything is
    built, a run whose ``--robot`` is a 3-D robot and whose sections ``todo`` include some that
    read a planar one; the message names them and the sections a 3-D robot can run."""
    from zmpguard.runtime.errors import KindError

    planar = planar_only(todo)
    if ctx.kind == PLANAR or not planar:
        return
    spatial = [s.name for s in SECTIONS.values() if s.robot in ("spatial", "any")]
    raise KindError(f"{ctx.robot} is a spatial (3-D) robot, and the bench sections {', '.join(planar)} are for "
                    f"planar robots only; for a 3-D robot pass --section {','.join(spatial)} (or a planar --robot)",
                    kind=ctx.kind, feature="bench")


def _loadavg() -> list[float] | None:
    """The 1, 5 and 15-minute load averages, or None where the platform has none."""
    try:
        return [float(x) for x in os.getloadavg()]
    except OSError:
        return None


def busy_machine(R: Mapping[str, Any]) -> float | None:
    """The highest 1-minute load average seen by the run ``R`` when it exceeded half the CPU
    count (other jobs then share the cores the timings ran on), else None."""
    m = R.get("machine") or {}
    seen = [m.get("loadavg_start"), m.get("loadavg_end")]
    seen += [v.get(k) for v in (R.get("section_load") or {}).values() for k in ("before", "after")]
    worst = max((x[0] for x in seen if x), default=None)
    cpus = m.get("cpus") or 1
    return worst if worst is not None and worst > 0.5 * cpus else None


def parse_setting(text: str) -> tuple[str, Any]:
    """``"key=value"`` with a YAML scalar or list value (``repeats=3``,
    ``chains=[1, 2]``, ``callgrind=false``); raises ValueError naming the problem."""
    import yaml

    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValueError(f"expected KEY=VALUE, found {text!r} (e.g. repeats=3 or chains=[1,2])")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        raise ValueError(f"{key}: {raw!r} is not a YAML value (e.g. 3, 1e-6, [1, 2], false)") from None
    if isinstance(value, str):  # YAML 1.1 reads 1e-9 (no dot) as a string
        try:
            value = float(value)
        except ValueError:
            pass
    if isinstance(value, list):
        value = tuple(value)
    return key, value

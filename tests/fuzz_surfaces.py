"""A seeded fuzzer over the surfaces of issue 29: saved runs (``.npz``), the plug-in
controller and the Python step loop, raw parameter vectors, study and video options,
push distributions and scenario names.

Each case is drawn from a ``random.Random`` and run through the public entry point
that existed before the hardening (so the same fuzzer measures the code before and
after). A case passes when the entry point

* refuses it with a :class:`~zmpguard.runtime.errors.ZmpguardError` of one line, or
* accepts it and the result is sound by an independent oracle (accepted inputs were
  finite and in range; a loaded run has a finite increasing time axis; a torque is
  finite; an accepted name stays a plain file stem),

within :data:`LIMIT_S` seconds and without any other exception. Used by
``tests/test_fuzz.py``, and standalone::

    python tests/fuzz_surfaces.py --cases 200 --seed 1

prints, per surface: cases, refused, accepted, failures (with the first few causes).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import random
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fuzz_inputs import Hang, time_limit  # noqa: E402

__all__ = ["SURFACES", "LIMIT_S", "Failure", "run_case", "main"]

LIMIT_S = 5.0

_JUNK = [math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e-300, 1e300, 1e308, -1e308, 1e9, 1e5, 1e12, 3.0, 0.5,
         7, 99, -3, True, None, "abc", "1e3", 1 + 2j, [], [1.0, 2.0], [[0.0]], 10 ** 400]


class Failure(Exception):
    """A case that broke the contract (a traceback, a hang, a multi-line message, an unsound result)."""


def _real(x: Any, bound: float = math.inf) -> bool:
    """The oracle's own test: a real finite number (not a bool) of magnitude <= ``bound``."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(float(x)) and abs(float(x)) <= bound
    except OverflowError:
        return False


def _pick(rng: random.Random) -> Any:
    return rng.choice(_JUNK)


def _one_line(exc: BaseException) -> None:
    from zmpguard.runtime.errors import ZmpguardError

    if not isinstance(exc, ZmpguardError):
        raise Failure(f"{type(exc).__name__}: {str(exc)[:120]}") from exc
    msg = str(exc)
    if "\n" in msg or not msg.strip():
        raise Failure(f"message not one line: {msg[:120]!r}")


# ------------------------------------------------------------------ context
class _Ctx:
    """The single_joint build, a scenario and a saved run, made once."""

    def __init__(self) -> None:
        import yaml

        from zmpguard.runtime.bundled import bundled_text
        from zmpguard.runtime.library import load_build
        from zmpguard.runtime.scenario import load_scenario_for
        from zmpguard.runtime.simulate import simulate

        self.build = load_build("single_joint")
        data = yaml.safe_load(bundled_text("zmpguard.runtime", "scenarios", "single_joint_push"))
        self.scenario_data = {**data, "duration": 0.3, "pushes": []}
        self.scenario = load_scenario_for(self.build, self.scenario_data)
        self.dir = Path(tempfile.mkdtemp(prefix="zmpg-fuzz-"))
        res = simulate(self.build, self.scenario)
        npz = res.save(self.dir, "base")["npz"]
        with np.load(npz) as z:
            self.arrays = {k: z[k] for k in z.files}
        self.count = 0

    def path(self, suffix: str) -> Path:
        self.count += 1
        return self.dir / f"case{self.count}{suffix}"


_CTX: _Ctx | None = None


def _ctx() -> _Ctx:
    global _CTX
    if _CTX is None:
        _CTX = _Ctx()
    return _CTX


# ------------------------------------------------------------------ surfaces
def _npz_case(rng: random.Random) -> str:
    from zmpguard.runtime.runinfo import load_any

    c = _ctx()
    a = dict(c.arrays)
    p = c.path(".npz")
    for _ in range(rng.randint(1, 3)):
        key = rng.choice(sorted(a))
        op = rng.randrange(9)
        if op == 0:
            a.pop(key)
        elif op == 1:
            a[key] = np.array(rng.choice(["{", "[]", "null", "{\"a\": " * 60, "x$\\frac{$", "\x00"]))
        elif op == 2 and a[key].dtype.kind == "f" and a[key].size:
            v = a[key].copy()
            v.flat[rng.randrange(v.size)] = rng.choice([np.nan, np.inf, -1e300])
            a[key] = v
        elif op == 3:
            a[key] = a[key].reshape(-1)[: rng.choice([0, 1, 5])]
        elif op == 4:
            a[key] = np.zeros((2,) * rng.randint(0, 4))
        elif op == 5:
            try:
                with np.errstate(all="ignore"):
                    a[key] = a[key].astype(rng.choice(["U3", "i1", "c16", "?"]))
            except (ValueError, TypeError, OverflowError):
                a[key] = np.array(["x"])
        elif op == 6:
            a[key] = np.array([{"x": 1}], dtype=object)
        elif op == 7:
            a["t"] = np.linspace(0, rng.choice([1e9, -1.0, 1e-9, 0.0]), max(len(c.arrays["t"]), 2))
        else:
            a[f"junk{rng.randrange(99)}"] = np.zeros(rng.choice([1, 1000]))
    buf = io.BytesIO()
    np.savez(buf, **a, allow_pickle=True) if any(v.dtype.hasobject for v in a.values()) else np.savez(buf, **a)
    data = buf.getvalue()
    if rng.random() < 0.25:
        b = bytearray(data)
        for _ in range(rng.randint(1, 20)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        data = bytes(b[: rng.randrange(len(b) + 1)] if rng.random() < 0.5 else b)
    p.write_bytes(data)
    try:
        res = load_any(p)
    except Exception as exc:  # noqa: BLE001 - judged here
        _one_line(exc)
        return "refused"
    t = np.asarray(res.t, float)
    if t.size < 2 or not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0) or t[-1] > 1e4:
        raise Failure(f"accepted a run with a bad time axis ({t.size} samples, last {t[-1] if t.size else None})")
    if len(res.zmp) != len(t) - 1:
        raise Failure("accepted a run whose per-step arrays do not match its time axis")
    return "accepted"


def _finite_vector(v: Any, n: int, bound: float) -> bool:
    try:
        a = np.asarray(v)
    except Exception:  # noqa: BLE001
        return False
    if a.dtype.kind not in "fiu" or a.ndim > 1 or a.size != n:
        return False
    a = a.astype(float)
    return bool(np.all(np.isfinite(a)) and np.all(np.abs(a) <= bound))


def _controller_case(rng: random.Random) -> str:
    from zmpguard.runtime.controller import Controller

    c = _ctx()
    ctl = Controller(c.build, c.scenario, record=rng.choice([True, False, 5]))
    ctl.reset(c.scenario.start)
    outcome = "accepted"
    t_prev = -math.inf
    for k in range(rng.randint(1, 6)):
        t: Any = k * c.scenario.dt if rng.random() < 0.6 else _pick(rng)
        q: Any = [rng.gauss(0, 0.1)] if rng.random() < 0.6 else _pick(rng)
        qd: Any = [rng.gauss(0, 0.3)] if rng.random() < 0.6 else _pick(rng)
        good_t = _real(t, 1e12) and t > t_prev
        good = good_t and _finite_vector(q, 1, 1e3) and _finite_vector(qd, 1, 1e5)
        try:
            tau = ctl.step(t, q, qd)
        except Exception as exc:  # noqa: BLE001
            _one_line(exc)
            outcome = "refused"
            continue
        if not good:
            raise Failure(f"step accepted t={t!r}, q={q!r}, qd={qd!r}")
        if np.shape(tau) != (1,) or not np.all(np.isfinite(tau)):
            raise Failure(f"step returned {tau!r}")
        t_prev = float(t)
    s0, s1 = _pick(rng), _pick(rng)
    try:
        out = ctl.torque(s0, s1)
        ok = all(_real(s) and 0 <= s <= c.scenario.dt * (1 + 1e-9) for s in (s0, s1)) and s0 <= s1
        if not ok:
            raise Failure(f"torque accepted s0={s0!r}, s1={s1!r} (returned {out!r})")
    except Failure:
        raise
    except Exception as exc:  # noqa: BLE001
        _one_line(exc)
    return outcome


def _params_case(rng: random.Random) -> str:
    from zmpguard.runtime.params import LAWS, SWITCHING
    from zmpguard.runtime.simulate import initial_state
    from zmpguard.runtime.steploop import StepLoop

    c = _ctx()
    b = c.build
    p = c.scenario.params(b).copy()
    lay = {}
    k = 0
    for nm, size in b.param_layout:
        lay[nm] = k
        k += size
    name = rng.choice(["law", "switching", "dt", "y_l", "y_u", "gamma"])
    value = rng.choice([7.0, 99.0, -3.0, 0.0, -1e-3, 0.5, -0.5, 1.0, 2.0, math.nan])
    p[lay[name]] = value
    y_l, y_u = p[lay["y_l"]], p[lay["y_u"]]
    valid = (p[lay["law"]] in set(map(float, LAWS.values())) and p[lay["switching"]] in set(map(float, SWITCHING.values()))
             and p[lay["dt"]] > 0 and y_l < y_u and p[lay["gamma"]] >= 0 and np.all(np.isfinite(p)))
    des = c.scenario.trajectory.sample(np.arange(20) * c.scenario.dt)
    x0 = initial_state(b, c.scenario.start)
    try:
        if rng.random() < 0.5:
            b.simulate(x0, des, p, 20, check=False)
        else:
            StepLoop(b, x0, des, p).run(20)
    except Exception as exc:  # noqa: BLE001
        _one_line(exc)
        return "refused"
    if not valid:
        raise Failure(f"ran with {name} = {value!r}")
    return "accepted"


def _options_case(rng: random.Random) -> str:
    """The option checks behind limit/margins (bisection), animate, phase and bench."""
    from zmpguard.runtime.animate import frame_times
    from zmpguard.runtime.batch import push_limit

    c = _ctx()
    which = rng.choice(["bracket", "frames", "phase", "bench"])
    try:
        if which == "bracket":
            hi, tol = rng.choice([_pick(rng), 1.0, 100.0]), rng.choice([_pick(rng), 0.5, 1e-300, 0.0, -1.0])
            lim = push_limit(c.build, c.scenario.with_pushes(list(c.scenario.pushes) or [
                __import__("zmpguard.runtime.scenario", fromlist=["Push"]).Push(t=0.1, point="tip",
                                                                                  impulse=(1.0, 0.0))]),
                             0, "off", hi, tol)
            if not (_real(tol) and _real(hi) and tol > 0 and hi > tol and hi <= 1e4 and math.log2(hi / tol) <= 60):
                raise Failure(f"bisection accepted hi={hi!r}, tol={tol!r}")
            del lim
        elif which == "frames":
            fps, speed = rng.choice([_pick(rng), 30.0, 1e5]), rng.choice([_pick(rng), 0.5, 1e-300])
            times = frame_times(rng.choice([1.0, 6.0, 1e9]), fps, speed)
            if len(times) > 10_000:
                raise Failure(f"frame_times accepted {len(times)} frames (fps={fps!r}, speed={speed!r})")
        elif which == "phase":
            from zmpguard.runtime.phase import analyse

            horizon = rng.choice([_pick(rng), 1e5, 1e308, 0.01])
            rstar = rng.choice([_pick(rng), 0.0])
            if not (_real(horizon) and 0 < horizon <= 100 and _real(rstar, 100)):
                analyse(c.build, rstar, grid=5, horizon=horizon)  # must refuse before running
                raise Failure(f"phase accepted horizon={horizon!r}, rstar={rstar!r}")
            return "accepted"
        else:
            from zmpguard.bench import config_for

            key = rng.choice(["step_calls", "repeats", "chains", "tol"])
            value = _pick(rng)
            cfg = config_for(False, {key: value})
            v = cfg[key]
            vals = v if isinstance(v, tuple) else (v,)
            if not all(_real(x, 1e8) and x >= 0 for x in vals):
                raise Failure(f"bench accepted {key}={value!r} -> {v!r}")
    except Failure:
        raise
    except ValueError as exc:  # the bench's parse/config errors (the CLI maps them to one line)
        from zmpguard.runtime.errors import ZmpguardError

        if isinstance(exc, ZmpguardError):
            _one_line(exc)
            return "refused"
        if which != "bench" or "\n" in str(exc):
            raise Failure(f"ValueError: {exc}") from exc
        return "refused"
    except Exception as exc:  # noqa: BLE001
        _one_line(exc)
        return "refused"
    return "accepted"


def _distribution_case(rng: random.Random) -> str:
    from zmpguard.runtime.montecarlo import load_distribution

    c = _ctx()
    p = c.path(".yaml")
    pieces = ["impulse: {uniform: [0, 5e1]}\n", "impulse: {uniform: [0, 2]}\n", "time: {uniform: [0.1, 0.2]}\n",
              "direction_deg: {normal: [0, 1e308]}\n", "points: [tip]\n", "points: {tip: -1}\n", "a: &a [1, 1]\n",
              "b: &b [*a, *a, *a, *a, *a, *a, *a, *a]\nc: &c [*b, *b, *b, *b, *b, *b, *b, *b]\n", "\x00\n",
              "impulse: {uniform: [.nan, 1]}\n", "[" * 40 + "\n", "impulse: !!python/object:os.system x\n"]
    text = "".join(rng.choice(pieces) for _ in range(rng.randint(1, 4)))
    p.write_bytes(text.encode("utf-8", "surrogatepass"))
    try:
        d = load_distribution(str(p), c.build, c.scenario)
    except Exception as exc:  # noqa: BLE001
        _one_line(exc)
        return "refused"
    kind, args = d.impulse
    if not all(isinstance(x, float) and math.isfinite(x) for x in args):
        raise Failure(f"accepted impulse {d.impulse!r}")
    if text.count("impulse:") > 1:
        raise Failure("accepted a duplicate key")
    return "accepted"


def _name_case(rng: random.Random) -> str:
    from zmpguard.runtime.scenario import load_scenario_for

    c = _ctx()
    alphabet = ["a", "Z", "0", "_", "-", ".", "/", "..", "$", "\\", " ", "\x00", "\u202e", "\n", "é", "~", "`", ";"]
    name = "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 12)))
    try:
        sc = load_scenario_for(c.build, {**c.scenario_data, "name": name})
    except Exception as exc:  # noqa: BLE001
        _one_line(exc)
        return "refused"
    out = Path("/out")
    target = (out / f"{sc.name}_invariance.npz").resolve()
    if target.parent != out or any(ch in sc.name for ch in "$\x00\u202e\n/\\ `;") or sc.name in ("", ".", ".."):
        raise Failure(f"accepted the name {name!r}")
    return "accepted"


SURFACES: dict[str, Callable[[random.Random], str]] = {
    "npz": _npz_case, "controller": _controller_case, "params": _params_case, "options": _options_case,
    "distribution": _distribution_case, "names": _name_case,
}


def run_case(surface: str, rng: random.Random) -> str:
    """One case of ``surface``: ``"refused"`` or ``"accepted"``; raises :class:`Failure`."""
    try:
        with time_limit(LIMIT_S):
            return SURFACES[surface](rng)
    except Hang:
        raise Failure(f"over {LIMIT_S} s") from None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=100, help="cases per surface")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--surface", action="append", help="only these surfaces")
    args = ap.parse_args(argv)
    import logging

    logging.disable(logging.WARNING)
    total_fail = 0
    for surface in args.surface or list(SURFACES):
        rng = random.Random(f"{args.seed}-{surface}")
        counts: Counter[str] = Counter()
        causes: Counter[str] = Counter()
        for _ in range(args.cases):
            try:
                counts[run_case(surface, rng)] += 1
            except Failure as exc:
                counts["failed"] += 1
                causes[str(exc)[:90]] += 1
            except Exception as exc:  # noqa: BLE001 - the fuzzer's own setup against old code
                counts["failed"] += 1
                causes[f"{type(exc).__name__}: {str(exc)[:80]}"] += 1
        total_fail += counts["failed"]
        print(json.dumps({"surface": surface, "cases": args.cases, **counts}))
        for cause, k in causes.most_common(4):
            print(f"    {k:4d} x {cause}")
    return 1 if total_fail else 0


if __name__ == "__main__":
    raise SystemExit(main())

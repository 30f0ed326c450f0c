"""The controller parameter vector: its layout, its codes, its gains, in one place.

Pure Python/NumPy (no CasADi), so the runtime packs and checks parameters
without the symbolic stack, and ``zmpguard.codegen.control`` takes its layout
from here: one source of truth for the generated C and the runtime.

Layout of ``p`` (:func:`param_layout`, sizes for ``n`` joints, SI units):

=============  ====  ==========================================================
``KP KD KA``   n     jerk-form gains (1/s^3, 1/s^2, 1/s), see :func:`triple_pole_gains`
``w``          n     diagonal of W in law (17) (> 0)
``y_l y_u``    1     admissible ZMP interval (m, world x), already shrunk by any margin
``law``        1     :data:`LAWS` code (0 disables invariance control)
``switching``  1     :data:`SWITCHING` code
``dt``         1     sampling period (s)
``gamma``      1     recovery gain of the paper switching (1/s)
``sing_tol``   1     singularity tolerance on ``g^T W^2 g``
``enable``     7     0/1 per optional condition, in :data:`CONDITIONS` order
``f_min``      1     least vertical ground force (N)
``mu``         1     friction coefficient
``lam_q``      1     rate of the joint-position invariance function (1/s)
``lam_v``      1     rate of the joint-velocity invariance function (1/s)
``q_lo q_hi``  n     joint position limits (rad)
``qd_max``     n     joint speed limits (rad/s)
``tau_max``    n     motor torque limits (N m)
``v_max``      n     motor input limits (N m/s, the unit of ``v`` in ``tau' + K tau = v``)
``cp_lam``     1     rate of the capture-point invariance function (1/s, ``law: capture``)
``cp_rate``    1     recovery rate of a capture point outside its interval (1/s)
``cp_inset``   1     the capture point is kept this far inside ``[y_l, y_u]`` (m; < 0: beyond)
``cp_alpha``   1     weight of the centroidal angular momentum in the kept capture point (0: the CoM's)
``cp_hold``    1     capture law: the nominal's posture feedback fades out over this much of the capture
                     condition's invariance function (m; 0: the nominal is never held)
``fail_margin`` 1    failure criterion: capture point this far beyond ``[y_l, y_u]`` (m; default
                     20 mm, under ``law: capture`` 50 mm on that law's kept capture point)
``fail_horizon`` 1   failure criterion: horizon of the predicted ground clearance (s)
``fail_zmp``   1     failure criterion: the ZMP this far beyond ``[y_l, y_u]`` (m; scenarios: margin + 0.1 mm)
``d_hat``      n     estimated unmodelled joint torques (N m): the controller's model is
                     ``M q'' + n = tau + d_hat`` (0: the model as described; written every step by the
                     runtime when the scenario's ``estimation:`` block is on, see
                     :mod:`zmpguard.codegen.estimation`)
``w_off``      3     added to the model's ground wrench ``(n_y, f_x, f_z)`` (N m, N, N) wherever the
                     controller uses it (ZMP, contact, friction); 0 without estimation (a spatial
                     build's has 6 entries, its wrench ``(f_x, f_y, f_z, n_x, n_y, n_z)``)
=============  ====  ==========================================================

The ZMP condition is on whenever ``law > 0``; the others only when enabled.
Disabled limits are packed as :data:`NO_LIMIT` (finite, so no inf/NaN ever
reaches the generated code).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

import numpy as np

from zmpguard.runtime.errors import LibraryError, ParameterError

__all__ = [
    "LAWS",
    "SWITCHING",
    "CONDITIONS",
    "KINDS",
    "PRIORITY",
    "NO_LIMIT",
    "CAPTURE_DEFAULTS",
    "param_layout",
    "layout_size",
    "optional_defaults",
    "split",
    "check_vector",
    "offsets",
    "triple_pole_gains",
    "double_pole_gains",
    "ACTUATORS",
    "ControllerParams",
    "manifest_codes",
    "check_manifest_codes",
    "estimator_param_layout",
    "estimator_state_layout",
    "motor_param_layout",
    "motor_state_layout",
    "ESTIMATOR_MAX_DELAY",
]

#: the longest known delay (control steps) the estimator predicts over: the runtime's and the standalone
#: C controller's history holds this many steps
ESTIMATOR_MAX_DELAY = 100

#: corrective-law codes of the parameter ``law`` (0 disables invariance control)
LAWS: dict[str, int] = {"off": 0, "min-norm": 1, "nearest": 2, "weighted": 3, "capture": 4}
#: switching codes of the parameter ``switching``
SWITCHING: dict[str, int] = {"paper": 0, "predictive": 1}
#: the optional conditions, in the order of the ``enable`` entry
CONDITIONS: tuple[str, ...] = ("contact", "friction", "position", "velocity", "torque", "input", "zmp_moment")
#: every condition kind the controller reports as active (log entry ``act``), ZMP first
KINDS: tuple[str, ...] = ("zmp",) + CONDITIONS
#: priority level of each kind (1 is kept longest; see zmpguard.codegen.control)
PRIORITY: dict[str, int] = {"zmp": 1, "contact": 1, "friction": 1, "position": 2, "velocity": 2,
                            "torque": 3, "input": 3, "zmp_moment": 1}
#: the value packed for a limit that is not given (large, finite)
NO_LIMIT = 1.0e9
#: defaults of the capture-point condition (``law: capture``) and the failure criterion
#: (see zmpguard.codegen.capture and zmpguard.runtime.failure)
CAPTURE_DEFAULTS: dict[str, float] = {"cp_lam": 20.0, "cp_rate": 45.0, "cp_inset": 0.02, "cp_alpha": 0.5, "cp_hold": 0.03, "fail_margin": 0.02,
                                      "fail_margin_capture": 0.05,
                                      "fail_horizon": 0.01, "fail_zmp": 1e-4}


def param_layout(n: int) -> list[tuple[str, int]]:
    """Names and sizes of the controller parameter vector ``p`` in order (see the module doc)."""
    return [
        ("KP", n), ("KD", n), ("KA", n), ("w", n),
        ("y_l", 1), ("y_u", 1), ("law", 1), ("switching", 1),
        ("dt", 1), ("gamma", 1), ("sing_tol", 1),
        ("enable", len(CONDITIONS)), ("f_min", 1), ("mu", 1), ("lam_q", 1), ("lam_v", 1),
        ("q_lo", n), ("q_hi", n), ("qd_max", n), ("tau_max", n), ("v_max", n),
        ("cp_lam", 1), ("cp_rate", 1), ("cp_inset", 1), ("cp_alpha", 1), ("cp_hold", 1), ("fail_margin", 1), ("fail_horizon", 1), ("fail_zmp", 1),
        ("d_hat", n), ("w_off", 3),
    ]


def estimator_param_layout(n: int) -> list[tuple[str, int]]:
    """The disturbance estimator's parameters ``ep`` (:mod:`zmpguard.codegen.estimation`), in order:
    ``alpha`` the observer's gain per step ``1 - exp(-K_O dt)``; ``v_impulse`` (m/s) a step whose
    unexplained momentum change is worth a larger whole-body speed is an impulse (not integrated); ``alpha_w`` the measured wrench's gain per step ``1 - exp(-K_W dt)``;
    ``root`` 1 when the ground moment at the root joints is the applied torque (``source: links``),
    0 when the estimate acts in the joints (``source: joints``); ``dt`` (s); ``has_prev`` 0 on the
    first sample after a reset, else 1; ``has_wrench`` 1 when ``wrench`` holds a measurement; ``clear`` 1 when
    the last step's ZMP was clear of the controller's bounds (after an impulse the estimate is held until it
    is); ``valid`` 1 when the last step's model ZMP was on the foot and the foot loaded (the welded-foot model
    holds: the observer learns only then); ``w_jump`` a measured wrench whose error jumps by more than this
    share of the robot's weight (forces; the moment over the support's length) is not fused."""
    return [("alpha", 1), ("v_impulse", 1), ("hold_steps", 1), ("alpha_w", 1), ("root", 1), ("dt", 1), ("has_prev", 1),
            ("has_wrench", 1), ("clear", 1), ("valid", 1), ("w_jump", 1)]


def estimator_state_layout(n: int, n_wrench: int = 3) -> list[tuple[str, int]]:
    """The disturbance estimator's state: ``mom`` (n, N m s) the generalised momentum and ``beta``
    (n, N m) of the last sample, ``d`` (n, N m) the estimated unmodelled joint torques and ``e_w``
    (``n_wrench``) the estimated error of the model's ground wrench: planar ``(n_y, f_x, f_z)`` (N m, N,
    N), spatial (``n_wrench`` 6) ``(f_x, f_y, f_z, n_x, n_y, n_z)`` (N, N m)."""
    return [("mom", n), ("beta", n), ("d", n), ("e_w", int(n_wrench)), ("hold", 1), ("frozen", 1)]


def motor_param_layout(n: int) -> list[tuple[str, int]]:
    """The motor identification's parameters ``mp`` (:func:`zmpguard.codegen.estimation.motor_identification_function`),
    in order: ``lam`` the forgetting factor per step ``exp(-K_M dt)``; ``prior`` (N^2 m^2 s^2) the weight
    ``(dt tau_floor)^2`` of the description's constant added each step (a joint whose torque stays well below
    ``tau_floor`` keeps it, and the gain stays bounded when the torque vanishes); ``k_lo``, ``k_hi`` the
    identified constant's range relative to the description's K; ``dt`` (s)."""
    return [("lam", 1), ("prior", 1), ("k_lo", 1), ("k_hi", 1), ("dt", 1)]


def motor_state_layout(n: int) -> list[tuple[str, int]]:
    """The motor identification's state: ``K_hat`` (n, 1/s) the identified motor constants and ``info`` (n,
    N^2 m^2 s^2) the exponentially weighted information ``sum lam^(k-i) J_i^2`` of each joint's estimate."""
    return [("K_hat", n), ("info", n)]


def optional_defaults(n: int) -> dict[str, np.ndarray]:
    """Values of the entries that switch the optional conditions: all off, no limits.
    A caller packing only the ZMP controller's entries gets these for the rest."""
    return {"enable": np.zeros(len(CONDITIONS)), "f_min": np.zeros(1), "mu": np.ones(1),
            "lam_q": np.full(1, 20.0), "lam_v": np.full(1, 20.0), "q_lo": np.full(n, -NO_LIMIT),
            "q_hi": np.full(n, NO_LIMIT), "qd_max": np.full(n, NO_LIMIT), "tau_max": np.full(n, NO_LIMIT),
            "v_max": np.full(n, NO_LIMIT), "cp_lam": np.full(1, CAPTURE_DEFAULTS["cp_lam"]),
            "cp_rate": np.full(1, CAPTURE_DEFAULTS["cp_rate"]), "cp_inset": np.full(1, CAPTURE_DEFAULTS["cp_inset"]),
            "fail_margin": np.full(1, CAPTURE_DEFAULTS["fail_margin"]),
            "fail_horizon": np.full(1, CAPTURE_DEFAULTS["fail_horizon"]),
            "fail_zmp": np.full(1, CAPTURE_DEFAULTS["fail_zmp"]), "cp_alpha": np.full(1, CAPTURE_DEFAULTS["cp_alpha"]),
            "cp_hold": np.full(1, CAPTURE_DEFAULTS["cp_hold"]), "d_hat": np.zeros(n), "w_off": np.zeros(3)}


def layout_size(layout: Sequence[tuple[str, int]]) -> int:
    """Total length of a vector with this layout."""
    return int(sum(int(k) for _, k in layout))


def split(vec: Any, layout: Sequence[tuple[str, int]]) -> dict[str, Any]:
    """Split ``vec`` along its first axis by ``layout``: name -> slice.

    Works for NumPy vectors, the rows of a NumPy matrix (a log of many steps)
    and CasADi column expressions alike (only slicing is used)."""
    out, k = {}, 0
    for name, size in layout:
        out[name] = vec[k:k + size]
        k += size
    return out


def offsets(layout: Sequence[tuple[str, int]]) -> dict[str, tuple[int, int]]:
    """name -> (offset, size) in a vector of this layout."""
    out, k = {}, 0
    for name, size in layout:
        out[name] = (k, int(size))
        k += int(size)
    return out


def triple_pole_gains(omega: float, n: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jerk-form gains ``(KP, KD, KA)`` (n each) placing the error dynamics
    ``e''' + KA e'' + KD e' + KP e = 0`` at a triple pole ``s = -omega`` (1/s):
    ``(s + omega)^3 = s^3 + 3 omega s^2 + 3 omega^2 s + omega^3``."""
    om = float(omega)
    if not math.isfinite(om) or om <= 0:
        raise ParameterError(f"must be a finite number > 0, found {omega!r}", "omega")
    return np.full(n, om**3), np.full(n, 3 * om**2), np.full(n, 3 * om)


#: actuator modes of a build: ``motor`` (the motor model tau' + K tau = v, the ZMP of relative degree 1)
#: and ``rigid`` (torques are the input, relative degree 0; zmpguard.codegen.control_rigid)
ACTUATORS: tuple[str, ...] = ("motor", "rigid")


def double_pole_gains(omega: float, n: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Acceleration-form gains of the rigid-mode controller, ``(KP, KD, KA)`` (n each; KA = 0,
    unused) placing ``e'' + KD e' + KP e = 0`` at a double pole ``s = -omega`` (1/s):
    ``(s + omega)^2 = s^2 + 2 omega s + omega^2``."""
    om = float(omega)
    if not math.isfinite(om) or om <= 0:
        raise ParameterError(f"must be a finite number > 0, found {omega!r}", "omega")
    return np.full(n, om**2), np.full(n, 2 * om), np.zeros(n)


def _code(value: Any, codes: Mapping[str, int], name: str) -> str:
    """The name of a law/switching given by name or by code."""
    choices = ", ".join(f"{k} ({v})" for k, v in codes.items())
    if isinstance(value, str):
        if value in codes:
            return value
        raise ParameterError(f"unknown {name} {value!r}; choose one of {choices}", name)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"expected a name or code, found {value!r}; choose one of {choices}", name)
    for k, v in codes.items():
        if float(value) == v:
            return k
    raise ParameterError(f"unknown {name} code {value!r}; choose one of {choices}", name)


def _finite(x: Any, name: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(x, (bool, np.bool_)):
        raise ParameterError(f"expected a number, found {x!r}", name)
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ParameterError(f"expected a number, found {x!r}", name) from None
    if not math.isfinite(v):
        raise ParameterError(f"must be finite, found {v}", name)
    if positive and v <= 0:
        raise ParameterError(f"must be > 0, found {v}", name)
    if nonneg and v < 0:
        raise ParameterError(f"must be >= 0, found {v}", name)
    return v


def _vector(x: Any, n: int, name: str, *, positive: bool = False, default: float | None = None) -> np.ndarray:
    if x is None:
        if default is None:
            raise ParameterError(f"needs {n} values", name)
        x = default
    try:
        a = np.asarray(x, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ParameterError(f"expected numbers, found {x!r}", name) from None
    if a.size == 1:
        a = np.full(n, a[0])
    if a.size != n:
        raise ParameterError(f"needs {n} values (one per joint), found {a.size}", name)
    if not np.all(np.isfinite(a)):
        raise ParameterError("must be finite", name)
    if positive and np.any(a <= 0):
        raise ParameterError(f"must be > 0, found {a.min()}", name)
    return a


@dataclass(frozen=True)
class ControllerParams:
    """Validated controller settings that pack themselves into ``p``.

    Attributes (SI units; per-joint arrays in the robot's joint order):
        KP, KD, KA: jerk-form gains (1/s^3, 1/s^2, 1/s); :meth:`with_omega` sets a triple pole.
        w: diagonal of W (law (17)), > 0.
        y_l, y_u: admissible ZMP interval (m), ``y_l < y_u``.
        law: ``off``, ``min-norm``, ``nearest``, ``weighted`` or ``capture`` (weighted plus the
            capture-point condition; a code is accepted too).
        switching: ``paper`` or ``predictive`` (or its code).
        dt: sampling period (s), > 0.
        gamma: recovery gain of the paper switching (1/s), >= 0.
        sing_tol: singularity tolerance, > 0.
        enabled: the optional conditions that are on (names from :data:`CONDITIONS`).
        f_min: least vertical ground force (N), >= 0.
        mu: friction coefficient, > 0.
        lam_q, lam_v: rates of the joint position / velocity invariance functions (1/s), > 0.
        q_lo, q_hi: joint limits (rad); qd_max (rad/s), tau_max (N m), v_max (N m/s): > 0.
            ``None``: no limit (packed as :data:`NO_LIMIT`); enabling a condition without
            its limits is refused.
        cp_lam, cp_rate (1/s), cp_inset (m): the capture-point condition of ``law: capture``.
        fail_margin (m), fail_horizon (s), fail_zmp (m): the failure criterion (every law);
            ``fail_margin`` None: the law's default (``CAPTURE_DEFAULTS["fail_margin_capture"]``
            under ``law: capture``, else ``CAPTURE_DEFAULTS["fail_margin"]``).
        cp_alpha, cp_hold (m): the share of the centroidal momentum in the kept capture point and
            the fade of the nominal's posture feedback (``zmpguard.codegen.capture.held_nominal``).

    Every value is checked when the object is made; a bad one raises
    :class:`~zmpguard.runtime.errors.ParameterError` naming the field.
    """

    n: int
    KP: Any
    KD: Any
    KA: Any
    y_l: float
    y_u: float
    dt: float
    w: Any = None
    law: Any = "weighted"
    switching: Any = "predictive"
    gamma: float = 0.0
    sing_tol: float = 1e-12
    enabled: tuple[str, ...] = ()
    f_min: float = 0.0
    mu: float = 1.0
    lam_q: float = 20.0
    lam_v: float = 20.0
    q_lo: Any = None
    q_hi: Any = None
    qd_max: Any = None
    tau_max: Any = None
    v_max: Any = None
    cp_lam: float = CAPTURE_DEFAULTS["cp_lam"]
    cp_rate: float = CAPTURE_DEFAULTS["cp_rate"]
    cp_inset: float = CAPTURE_DEFAULTS["cp_inset"]
    cp_alpha: float = CAPTURE_DEFAULTS["cp_alpha"]
    cp_hold: float = CAPTURE_DEFAULTS["cp_hold"]
    fail_margin: float | None = None
    fail_horizon: float = CAPTURE_DEFAULTS["fail_horizon"]
    fail_zmp: float = CAPTURE_DEFAULTS["fail_zmp"]

    def __post_init__(self) -> None:
        n = self.n
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ParameterError(f"must be a positive integer, found {n!r}", "n")
        s = object.__setattr__
        for k in ("KP", "KD", "KA"):
            s(self, k, _vector(getattr(self, k), n, k))
        s(self, "w", _vector(self.w, n, "w", positive=True, default=1.0))
        s(self, "law", _code(self.law, LAWS, "law"))
        s(self, "switching", _code(self.switching, SWITCHING, "switching"))
        s(self, "y_l", _finite(self.y_l, "y_l"))
        s(self, "y_u", _finite(self.y_u, "y_u"))
        if not self.y_l < self.y_u:
            raise ParameterError(f"y_l {self.y_l} m must be below y_u {self.y_u} m (an empty ZMP interval); "
                                 "widen the bounds or reduce the margin", "y_l")
        s(self, "dt", _finite(self.dt, "dt", positive=True))
        s(self, "gamma", _finite(self.gamma, "gamma", nonneg=True))
        s(self, "sing_tol", _finite(self.sing_tol, "sing_tol", positive=True))
        s(self, "f_min", _finite(self.f_min, "f_min", nonneg=True))
        s(self, "mu", _finite(self.mu, "mu", positive=True))
        s(self, "lam_q", _finite(self.lam_q, "lam_q", positive=True))
        s(self, "lam_v", _finite(self.lam_v, "lam_v", positive=True))
        s(self, "cp_lam", _finite(self.cp_lam, "cp_lam", positive=True))
        s(self, "cp_rate", _finite(self.cp_rate, "cp_rate", nonneg=True))
        s(self, "cp_inset", _finite(self.cp_inset, "cp_inset"))
        s(self, "cp_alpha", _finite(self.cp_alpha, "cp_alpha"))
        s(self, "cp_hold", _finite(self.cp_hold, "cp_hold", nonneg=True))
        if self.fail_margin is None:  # the criterion's margin is the law's (see CAPTURE_DEFAULTS)
            s(self, "fail_margin", CAPTURE_DEFAULTS["fail_margin_capture" if self.law == "capture" else "fail_margin"])
        s(self, "fail_margin", _finite(self.fail_margin, "fail_margin"))
        s(self, "fail_horizon", _finite(self.fail_horizon, "fail_horizon", nonneg=True))
        s(self, "fail_zmp", _finite(self.fail_zmp, "fail_zmp", nonneg=True))
        en = tuple(self.enabled)
        bad = [e for e in en if e not in CONDITIONS]
        if bad:
            raise ParameterError(f"unknown condition(s) {', '.join(map(repr, bad))}; choose from "
                                 f"{', '.join(CONDITIONS)}", "enabled")
        s(self, "enabled", tuple(c for c in CONDITIONS if c in en))
        need = {"position": ("q_lo", "q_hi"), "velocity": ("qd_max",), "torque": ("tau_max",),
                "input": ("v_max",)}
        for cond, names in need.items():
            for k in names:
                if cond in self.enabled and getattr(self, k) is None:
                    raise ParameterError(f"the {cond} condition is enabled but has no limits; give {k}", k)
        for k, default, pos in (("q_lo", -NO_LIMIT, False), ("q_hi", NO_LIMIT, False), ("qd_max", NO_LIMIT, True),
                                ("tau_max", NO_LIMIT, True), ("v_max", NO_LIMIT, True)):
            s(self, k, _vector(getattr(self, k), n, k, positive=pos, default=default))
        if np.any(self.q_lo >= self.q_hi):
            j = int(np.argmax(self.q_lo >= self.q_hi))
            raise ParameterError(f"joint {j}: lower limit {self.q_lo[j]} rad >= upper {self.q_hi[j]} rad", "q_lo")

    # ------------------------------------------------------------ make
    @classmethod
    def with_omega(cls, n: int, omega: float, **kw: Any) -> "ControllerParams":
        """Parameters with the gains of a triple pole at ``-omega`` (1/s)."""
        KP, KD, KA = triple_pole_gains(omega, n)
        return cls(n=n, KP=KP, KD=KD, KA=KA, **kw)

    def replace(self, **kw: Any) -> "ControllerParams":
        """A validated copy with some fields changed."""
        return replace(self, **kw)

    # ------------------------------------------------------------ pack
    def values(self) -> dict[str, np.ndarray]:
        """name -> value (float arrays) for every entry of :func:`param_layout`."""
        return {
            "KP": self.KP, "KD": self.KD, "KA": self.KA, "w": self.w,
            "y_l": np.array([self.y_l]), "y_u": np.array([self.y_u]),
            "law": np.array([float(LAWS[self.law])]), "switching": np.array([float(SWITCHING[self.switching])]),
            "dt": np.array([self.dt]), "gamma": np.array([self.gamma]), "sing_tol": np.array([self.sing_tol]),
            "enable": np.array([1.0 if c in self.enabled else 0.0 for c in CONDITIONS]),
            "f_min": np.array([self.f_min]), "mu": np.array([self.mu]),
            "lam_q": np.array([self.lam_q]), "lam_v": np.array([self.lam_v]),
            "q_lo": self.q_lo, "q_hi": self.q_hi, "qd_max": self.qd_max, "tau_max": self.tau_max,
            "v_max": self.v_max, "cp_lam": np.array([self.cp_lam]), "cp_rate": np.array([self.cp_rate]),
            "cp_inset": np.array([self.cp_inset]), "cp_alpha": np.array([self.cp_alpha]),
            "cp_hold": np.array([self.cp_hold]), "fail_margin": np.array([self.fail_margin]),
            "fail_horizon": np.array([self.fail_horizon]), "fail_zmp": np.array([self.fail_zmp]),
            "d_hat": np.zeros(self.n), "w_off": np.zeros(3),
        }

    def pack(self, layout: Sequence[tuple[str, int]] | None = None) -> np.ndarray:
        """The parameter vector by ``layout`` (a build's ``param_layout``; default
        this version's :func:`param_layout`). A layout naming an entry this
        version does not know, or with another size, is refused (regenerate the build)."""
        lay = param_layout(self.n) if layout is None else [(str(a), int(b)) for a, b in layout]
        vals = self.values()
        parts = []
        for name, size in lay:
            if name not in vals:
                raise ParameterError(f"the build expects parameter {name!r}, which this version of zmpguard "
                                     "does not know; regenerate the build (zmpguard generate --force)", name)
            v = vals[name]
            if v.size != size:
                raise ParameterError(f"has {v.size} values, the build expects {size}; regenerate the build "
                                     "for this robot", name)
            parts.append(v)
        return np.concatenate(parts).astype(np.float64)

    @classmethod
    def from_vector(cls, vec: Any, n: int, layout: Sequence[tuple[str, int]] | None = None) -> "ControllerParams":
        """Unpack (and validate) a parameter vector."""
        lay = param_layout(n) if layout is None else list(layout)
        v = np.asarray(vec, dtype=float).ravel()
        if v.size != layout_size(lay):
            raise ParameterError(f"needs {layout_size(lay)} values, found {v.size}", "p")
        P = split(v, lay)
        kw: dict[str, Any] = {k: P[k] for k in ("KP", "KD", "KA", "w") if k in P}
        for k in ("y_l", "y_u", "dt", "gamma", "sing_tol", "f_min", "mu", "lam_q", "lam_v", "cp_lam", "cp_rate",
                  "cp_inset", "cp_alpha", "cp_hold", "fail_margin", "fail_horizon", "fail_zmp"):
            if k in P:
                kw[k] = float(P[k][0])
        if "law" in P:
            kw["law"] = float(P["law"][0])
        if "switching" in P:
            kw["switching"] = float(P["switching"][0])
        if "enable" in P:
            kw["enabled"] = tuple(c for c, e in zip(CONDITIONS, P["enable"]) if e != 0)
        for k in ("q_lo", "q_hi", "qd_max", "tau_max", "v_max"):
            if k in P:
                kw[k] = P[k]
        return cls(n=n, **kw)


def check_vector(vec: Any, layout: Sequence[tuple[str, int]], where: str = "p") -> None:
    """Refuse a packed parameter vector (``layout``, a build's ``param_layout``) that
    :class:`ControllerParams` would refuse: an unknown law or switching code, an empty ZMP
    interval (``y_l >= y_u``), ``dt <= 0``, negative gains of the recovery and the limits,
    weights ``w <= 0``, enable flags other than 0/1. Only the entries the layout has are
    checked (a 3-D build's vector too). :class:`ParameterError` names the entry."""
    v = np.asarray(vec, dtype=float).ravel()
    P = split(v, layout)

    def one(k: str) -> float:
        return float(P[k][0])

    for k, codes in (("law", LAWS), ("switching", SWITCHING)):
        if k in P and one(k) not in set(map(float, codes.values())):
            raise ParameterError(f"unknown {k} code {one(k):g} in {where}; choose one of "
                                 f"{', '.join(f'{n} ({c})' for n, c in codes.items())}", k)
    if "y_l" in P and "y_u" in P and not one("y_l") < one("y_u"):
        raise ParameterError(f"y_l {one('y_l'):g} m must be below y_u {one('y_u'):g} m (an empty ZMP interval)", "y_l")
    for k in ("dt", "sing_tol", "mu", "lam_q", "lam_v", "cp_lam"):
        if k in P and not one(k) > 0:
            raise ParameterError(f"must be > 0, found {one(k):g}", k)
    for k in ("gamma", "f_min", "cp_rate", "cp_hold", "fail_horizon", "fail_zmp"):
        if k in P and not one(k) >= 0:
            raise ParameterError(f"must be >= 0, found {one(k):g}", k)
    if "w" in P and not np.all(P["w"] > 0):
        raise ParameterError("weights must be > 0", "w")
    if "enable" in P and not np.all(np.isin(P["enable"], (0.0, 1.0))):
        raise ParameterError("enable flags must be 0 or 1", "enable")
    for k in ("qd_max", "tau_max", "v_max"):
        if k in P and not np.all(P[k] > 0):
            raise ParameterError("limits must be > 0", k)
    if "q_lo" in P and "q_hi" in P and np.any(P["q_lo"] >= P["q_hi"]):
        raise ParameterError("a lower joint limit is not below its upper one", "q_lo")


def manifest_codes() -> dict[str, Any]:
    """The codes a build's parameter vector uses (written into the manifest)."""
    return {"law": dict(LAWS), "switching": dict(SWITCHING), "conditions": list(CONDITIONS),
            "kinds": list(KINDS)}


def check_manifest_codes(manifest: Mapping[str, Any], where: str = "build") -> None:
    """Refuse a build whose manifest records other codes than this runtime packs."""
    codes = manifest.get("codes")
    if codes != manifest_codes():
        raise LibraryError(f"{where}: the manifest records controller codes {codes!r}, this version of zmpguard "
                           f"packs {manifest_codes()!r}; regenerate the build (zmpguard generate --force)")


"""Load a compiled zmpguard build and call it (ctypes + ``casadi.external``).

A build directory (see :mod:`zmpguard.codegen.build`) holds ``manifest.json``,
the shared library and serialized ``.casadi`` functions. :func:`load_build`
validates the manifest (format version, CasADi version, library sha256 checked
*before* ``dlopen``, so a corrupt file raises instead of crashing), and returns a
:class:`Build`. With a robot name or description path it finds (or, lazily
importing :mod:`zmpguard.codegen`, generates) the build of its key. Without a C
compiler it falls back to the CasADi interpreter on the ``.casadi`` files.

The build-folder contract (format, names, manifest schema, sha256) lives in
:mod:`zmpguard.runtime.manifest`; the key in :mod:`zmpguard.codegen.key`. Loading
by name imports only those two and the description parser, never the symbolic
stack (:mod:`zmpguard.codegen.model`, ``control``, ``build``...), unless a build
has to be generated. This module never imports :mod:`zmpguard.codegen` at module level.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import logging
import math
import os
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import casadi as ca
import numpy as np

from zmpguard.runtime.errors import CompilerNotFoundError, LibraryError, SimulationError
from zmpguard.runtime.inputs import excerpt, read_bytes
from zmpguard.runtime.manifest import (
    MANIFEST_FORMAT,
    TEMP_PREFIX,
    build_dir_name,
    default_build_root,
    fix_hint,
    is_scratch_name,
    read_manifest,
    sha256_file,
    validate_build_dir,
)
from zmpguard.runtime.params import check_manifest_codes, check_vector, optional_defaults, split

if TYPE_CHECKING:  # pragma: no cover
    from zmpguard.codegen.key import BuildOptions

__all__ = [
    "MANIFEST_FORMAT",
    "TEMP_PREFIX",
    "INTERPRETER_SLOWDOWN",
    "MAX_RESULT_BYTES",
    "Build",
    "BuildFunction",
    "CompiledFunction",
    "BoundCall",
    "load_build",
    "default_build_root",
    "validate_build_dir",
    "read_manifest",
    "sha256_file",
    "unpickle_build",
]

log = logging.getLogger(__name__)

#: measured closed-loop step cost of the interpreter relative to the compiled
#: library (humanoid8, this code base), used in the fallback warning
INTERPRETER_SLOWDOWN = ("roughly 10-15x slower than the compiled library (humanoid8: about 22-29 us "
                        "instead of 2 us per closed-loop step)")

#: the largest serialized function read (bytes): humanoid8's largest ``.casadi`` is a few MB;
#: the bound keeps a planted file from filling memory before its hash is refused
MAX_SERIALIZED_BYTES = 512 * 1024 * 1024

_STATUS = {
    0: "ok", 1: "the state became non-finite", 2: "a CasADi function returned an error",
    3: "out of memory", 4: "invalid argument", 5: "could not start a thread",
}


def _max_result_bytes() -> int:
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return 16 << 30


#: the largest result :meth:`Build.simulate` / :meth:`Build.rollout` allocate
#: (the machine's physical memory): a larger ``n_steps`` is refused with a clear
#: error instead of a ``MemoryError`` (or swapping) half-way
MAX_RESULT_BYTES = _max_result_bytes()


# ------------------------------------------------------------------ helpers
def _f64(a: Any, what: str, finite: bool = False) -> np.ndarray:
    """``a`` as a float64 array. Complex input is refused (NumPy would silently
    drop the imaginary part); ``finite`` also refuses NaN and infinities."""
    if np.iscomplexobj(a):
        raise SimulationError(f"{what}: complex values are not accepted (found dtype "
                              f"{np.asarray(a).dtype}); pass the real part explicitly if that is meant")
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SimulationError(f"{what}: expected a float array, found {type(a).__name__} ({exc})") from None
    if finite and not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr.ravel(order="F")))
        raise SimulationError(f"{what}: {bad.size} non-finite value(s) (first at flat index {int(bad[0])}: "
                              f"{arr.ravel(order='F')[bad[0]]}); every entry must be a finite number")
    return arr


def _steps(n_steps: Any, what: str = "n_steps") -> int:
    """``n_steps`` as a non-negative int; a float must be integral."""
    if isinstance(n_steps, (bool, np.bool_)) or not isinstance(n_steps, (int, np.integer, float, np.floating)):
        raise SimulationError(f"{what} must be an integer, found {type(n_steps).__name__}")
    if isinstance(n_steps, (float, np.floating)) and not (math.isfinite(n_steps) and float(n_steps).is_integer()):
        raise SimulationError(f"{what} must be a whole number of steps, found {n_steps!r}")
    k = int(n_steps)
    if k < 0:
        raise SimulationError(f"{what} must be >= 0, found {k}")
    return k


def _check_size(n_floats: int, what: str) -> None:
    need = 8 * n_floats
    if need > MAX_RESULT_BYTES:
        raise SimulationError(
            f"{what} would need {need / 1e9:.3g} GB for its result, more than this machine's "
            f"{MAX_RESULT_BYTES / 1e9:.3g} GB; run fewer steps per call (chain calls from the last "
            "state, or use StepLoop) or a longer dt")


def _flat_view(a: np.ndarray) -> np.ndarray:
    """A 1-D view (never a copy) of a Fortran-contiguous array."""
    v = a.reshape(-1, order="F")
    if a.size and not np.shares_memory(v, a):
        raise ValueError("array must be Fortran-contiguous to be bound without a copy")
    return v


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


# -------------------------------------------------------------- functions
class BoundCall:
    """A zero-copy evaluation of one function on preallocated float64 arrays
    (``casadi.Function.buffer``). Calling it evaluates in place into
    :attr:`outputs`; ``trigger`` is the raw callable (lowest overhead).

    Attributes:
        inputs, outputs: the bound arrays (nonzeros, column-major). Update the
            inputs in place (``x[:] = ...``), never rebind them.
        trigger: ``trigger()`` evaluates; then :meth:`status` is CasADi's return code.
    """

    __slots__ = ("inputs", "outputs", "trigger", "_buf", "_f")

    def __init__(self, f: ca.Function, inputs: Sequence[np.ndarray], outputs: Sequence[np.ndarray]) -> None:
        self._f = f
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self._buf, self.trigger = f.buffer()
        # casadi's trigger does not own its buffer: tie the two (and the bound
        # arrays) together so a caller keeping only ``trigger`` stays safe.
        self.trigger._zmpg_keep = (self._buf, self.inputs, self.outputs)  # type: ignore[attr-defined]
        for i, a in enumerate(self.inputs):
            self._buf.set_arg(i, memoryview(_flat_view(a)))
        for j, a in enumerate(self.outputs):
            self._buf.set_res(j, memoryview(_flat_view(a)))

    def __call__(self) -> None:
        """Evaluate into the bound output arrays."""
        self.trigger()

    def status(self) -> int:
        """Return code of the last evaluation (0 = success)."""
        return int(self._buf.ret())


class BuildFunction:
    """One function of a build: ``casadi.external`` on the compiled library
    (:attr:`backend` ``"compiled"``), or the deserialized function evaluated by
    the CasADi interpreter (``"interpreter"``: an interpreter-only build, or an
    analysis-only function the build keeps serialized).

    ``f(*arrays)`` returns NumPy arrays: column vectors as 1-D arrays, matrices
    dense 2-D; one output alone, several as a tuple. :meth:`bind` gives the
    zero-copy fast path.
    """

    def __init__(self, name: str, function: ca.Function, backend: str) -> None:
        self.name = name
        self.casadi = function
        self.backend = backend
        self.name_in = [function.name_in(i) for i in range(function.n_in())]
        self.name_out = [function.name_out(i) for i in range(function.n_out())]
        self._dense = all(function.sparsity_in(i).is_dense() for i in range(function.n_in())) and all(
            function.sparsity_out(j).is_dense() for j in range(function.n_out()))
        self._own: BoundCall | None = None
        self._lock = threading.Lock()

    @property
    def n_in(self) -> int:
        """Number of inputs."""
        return len(self.name_in)

    @property
    def n_out(self) -> int:
        """Number of outputs."""
        return len(self.name_out)

    def shape_in(self, i: int) -> tuple[int, int]:
        """(rows, cols) of input i."""
        return tuple(self.casadi.size_in(i))  # type: ignore[return-value]

    def shape_out(self, i: int) -> tuple[int, int]:
        """(rows, cols) of output i."""
        return tuple(self.casadi.size_out(i))  # type: ignore[return-value]

    def nnz_in(self, i: int) -> int:
        """Number of stored entries of input i (the bound array size)."""
        return int(self.casadi.nnz_in(i))

    def nnz_out(self, i: int) -> int:
        """Number of stored entries of output i (the bound array size)."""
        return int(self.casadi.nnz_out(i))

    def __call__(self, *args: Any) -> "np.ndarray | tuple[np.ndarray, ...]":
        if len(args) != self.n_in:
            raise TypeError(f"{self.name} takes {self.n_in} inputs ({', '.join(self.name_in)}), got {len(args)}")
        ins = []
        for i, a in enumerate(args):
            arr = _f64(a, f"{self.name} input {self.name_in[i]}")  # refuses complex input
            r, c = self.shape_in(i)
            if arr.size != r * c:
                raise ValueError(f"{self.name} input {self.name_in[i]} needs {r}x{c} entries, got shape {arr.shape}")
            ins.append(arr)
        if self._dense:
            # fast path: copy into the internal bound buffers, evaluate, copy out
            with self._lock:
                if self._own is None:
                    self._own = self.bind(*[np.zeros(self.nnz_in(i)) for i in range(self.n_in)])
                own = self._own
                for dst, src in zip(own.inputs, ins):
                    dst[:] = src.ravel(order="F") if src.ndim > 1 else src
                own.trigger()
                if own.status() != 0:
                    raise LibraryError(f"{self.name} returned error code {own.status()}")
                res = [o.copy(order="F") for o in own.outputs]
        else:
            outs = self.casadi.call([ca.DM(a.reshape(self.shape_in(i), order="F")) for i, a in enumerate(ins)])
            res = []
            for o in outs:
                full = np.array(o.full(), dtype=np.float64)
                res.append(full[:, 0] if full.shape[1] == 1 else full)
        return res[0] if len(res) == 1 else tuple(res)

    def bind(self, *inputs: np.ndarray, outputs: Sequence[np.ndarray] | None = None) -> BoundCall:
        """Bind preallocated float64 arrays for repeated evaluation without copies.

        Each input/output array must be float64, contiguous (Fortran order for
        matrices) and hold exactly the nonzeros of its argument (``nnz_in(i)``,
        ``nnz_out(j)``; for dense arguments the column-major full matrix).
        ``outputs=None`` allocates them (1-D for vectors and sparse outputs, 2-D
        Fortran-order for dense matrices). Keep the returned object: it holds the
        arrays alive. Overhead per call is a few hundred nanoseconds.
        """
        if len(inputs) != self.n_in:
            raise TypeError(f"{self.name}.bind takes {self.n_in} inputs ({', '.join(self.name_in)}), got {len(inputs)}")
        for i, a in enumerate(inputs):
            self._check_buffer(a, self.nnz_in(i), f"input {self.name_in[i]}", writable=False)
        if outputs is None:
            outs = []
            for j in range(self.n_out):
                r, c = self.shape_out(j)
                sp = self.casadi.sparsity_out(j)
                if sp.is_dense() and c > 1:
                    outs.append(np.zeros((r, c), order="F"))
                else:
                    outs.append(np.zeros(self.nnz_out(j)))
            outputs = outs
        if len(outputs) != self.n_out:
            raise TypeError(f"{self.name}.bind needs {self.n_out} outputs ({', '.join(self.name_out)})")
        for j, a in enumerate(outputs):
            self._check_buffer(a, self.nnz_out(j), f"output {self.name_out[j]}", writable=True)
        return BoundCall(self.casadi, inputs, outputs)

    def _check_buffer(self, a: Any, nnz: int, what: str, writable: bool) -> None:
        if not isinstance(a, np.ndarray) or a.dtype != np.float64:
            raise TypeError(f"{self.name} {what}: bind needs a float64 numpy array, found "
                            f"{getattr(a, 'dtype', type(a).__name__)}")
        if not a.flags.f_contiguous:
            raise ValueError(f"{self.name} {what}: array must be contiguous in Fortran (column-major) order")
        if a.size != nnz:
            raise ValueError(f"{self.name} {what}: needs {nnz} entries, array has {a.size}")
        if writable and not a.flags.writeable:
            raise ValueError(f"{self.name} {what}: output array is read-only")

    def __repr__(self) -> str:
        return (f"BuildFunction({self.name}: ({', '.join(self.name_in)}) -> "
                f"({', '.join(self.name_out)}), backend={self.backend})")


#: the earlier name of :class:`BuildFunction` (it also wraps interpreted functions)
CompiledFunction = BuildFunction


def _joint_limits(link: Any) -> tuple[float, float]:
    lim = (link.get("joint") or {}).get("limits") if isinstance(link, dict) else None
    if isinstance(lim, (list, tuple)) and len(lim) == 2:
        return (float(lim[0]), float(lim[1]))
    return (-math.pi, math.pi)


# ------------------------------------------------------------------- build
class Build:
    """A loaded build. Use :func:`load_build` to get one.

    The manifest is schema-checked (:func:`zmpguard.runtime.manifest.check_manifest`)
    before a ``Build`` is made, so every attribute below is present and typed.

    Attributes:
        manifest: the manifest dict.
        path: the build directory.
        backend: ``"compiled"`` or ``"interpreter"``.
        robot: the robot's name.
        key: the build key (sha256 hex).
        n: the number of joints.
        joint_names: the joints, in the order of ``q``.
        point_names: the named points (columns of ``points(q)``).
        support: (heel, toe), m, foot frame x.
        description: the robot description (dict).
        limits: per joint (lower, upper), rad (the description's, else +-pi).
        foot_points: the foot's named points (e.g. ``heel``, ``toe``) -> (x, z), m, foot frame.
        param_layout: the parameter vector's layout, a list of (name, size).
        log_layout: the log vector's layout, a list of (name, size).
        segments: pairs of ``points`` columns drawn as links.
        function_names: the exported functions.
        rollout_names: the step functions with a batched rollout loop.
    """

    def __init__(self, path: Path, manifest: dict[str, Any], backend: str) -> None:
        self.path = path
        self.manifest = manifest
        self.backend = backend
        self.robot: str = manifest["robot"]
        self.key: str | None = manifest.get("key")
        self.n: int = int(manifest["n"])
        self.joint_names: list[str] = list(manifest["joint_names"])
        self.point_names: list[str] = list(manifest["point_names"])
        self.support: tuple[float, float] = (float(manifest["support"][0]), float(manifest["support"][1]))
        self.description: dict[str, Any] = manifest["description"]
        links = self.description.get("links") or []
        self.limits: tuple[tuple[float, float], ...] = tuple(
            _joint_limits(lk) for lk in links[1:1 + self.n]) if len(links) == self.n + 1 else \
            tuple((-math.pi, math.pi) for _ in range(self.n))
        root_pts = (links[0].get("points") or {}) if links and isinstance(links[0], dict) else {}
        self.foot_points: dict[str, tuple[float, float]] = {
            str(k): (float(v[0]), float(v[1])) for k, v in root_pts.items()}
        self.param_layout: list[tuple[str, int]] = [(str(a), int(b)) for a, b in manifest["layouts"]["param"]]
        self.log_layout: list[tuple[str, int]] = [(str(a), int(b)) for a, b in manifest["layouts"]["log"]]
        check_manifest_codes(manifest, str(path))
        self.segments: list[tuple[int, int]] = [(int(a), int(b)) for a, b in manifest.get("segments", [])]
        #: ``motor`` or ``rigid`` (:mod:`zmpguard.codegen.control_rigid`): the controller the build holds
        self.actuators: str = str(manifest.get("actuators", "motor"))
        self.function_names: list[str] = list(manifest["functions"])
        self.rollout_names: list[str] = list(manifest.get("rollout_names", []))
        self.n_param = sum(k for _, k in self.param_layout)
        self.n_log = sum(k for _, k in self.log_layout)
        self._functions: dict[str, BuildFunction] = {}
        self._checked_p = b""  # the last parameter vector check_params passed
        self._lib: ctypes.CDLL | None = None
        self._lib_path: Path | None = None
        if backend == "compiled":
            self._lib_path = path / manifest["library"]
            self._open_library()

    def _open_library(self) -> None:
        assert self._lib_path is not None
        try:
            lib = ctypes.CDLL(str(self._lib_path), mode=getattr(os, "RTLD_LOCAL", 0))
        except OSError as exc:
            raise LibraryError(f"{self.path}: cannot load {self._lib_path.name}: {exc}", path=self.path,
                               fix=fix_hint(self.path, self.manifest)) from None
        try:
            lib.zmpg_format_version.restype = ctypes.c_long
            dims = (ctypes.c_long * 6)()
            lib.zmpg_dims(dims)
            fmt = lib.zmpg_format_version()
        except AttributeError as exc:
            raise LibraryError(f"{self.path}: {self._lib_path.name} lacks the zmpguard driver ({exc})",
                               path=self.path, fix=fix_hint(self.path, self.manifest)) from None
        want = [self.n, 3 * self.n, 4 * self.n, self.n_param, self.n_log, len(self.rollout_names)]
        if fmt != MANIFEST_FORMAT or list(dims) != want:
            raise LibraryError(f"{self.path}: library dimensions {list(dims)} (format {fmt}) do not match "
                               f"the manifest {want}", path=self.path, fix=fix_hint(self.path, self.manifest))
        vp, cl = ctypes.c_void_p, ctypes.c_long
        lib.zmpg_simulate.argtypes = [cl, vp, vp, cl, vp, vp, vp, ctypes.POINTER(cl)]
        lib.zmpg_simulate.restype = ctypes.c_int
        for name in self.rollout_names:
            fn = getattr(lib, f"zmpg_rollout_{name}")
            fn.argtypes = [cl, cl, cl, vp, vp, vp, ctypes.c_int]
            fn.restype = ctypes.c_int
        self._lib = lib

    # ---------------------------------------------------------- functions
    def function(self, name: str) -> BuildFunction:
        """The function ``name`` of the build (see :attr:`function_names`)."""
        f = self._functions.get(name)
        if f is not None:
            return f
        interpreted = self.manifest.get("interpreted") or {}
        if name in interpreted:
            # analysis-only: serialized, evaluated by the CasADi interpreter
            cf = self._load_serialized(name)
            f = BuildFunction(name, cf, "interpreter")
            self._functions[name] = f
            return f
        if name not in self.manifest["functions"]:
            raise LibraryError(f"build {self.path} has no function {name!r}; it has: {', '.join(self.function_names)}")
        if self.backend == "compiled":
            cf = ca.external(name, str(self._lib_path))
        else:
            cf = self._load_serialized(name)
        f = BuildFunction(name, cf, self.backend)
        self._functions[name] = f
        return f

    def _load_serialized(self, name: str) -> ca.Function:
        """``casadi/<name>.casadi``, read once, checked against the manifest's sha256 and
        deserialized from the bytes that were checked (a ``.casadi`` can hold
        ``casadi.external`` and so load any library: nothing unhashed is ever loaded)."""
        path = self.path / "casadi" / f"{name}.casadi"
        fix = fix_hint(self.path, self.manifest)
        want = (self.manifest.get("casadi_sha256") or {}).get(name)
        try:
            data = read_bytes(path, MAX_SERIALIZED_BYTES, LibraryError, what="serialized CasADi function")
        except LibraryError as exc:
            raise LibraryError(f"{self.path}: {exc}", path=self.path, fix=fix) from None
        digest = hashlib.sha256(data).hexdigest()
        if digest != want:
            raise LibraryError(f"{self.path}: casadi/{name}.casadi is corrupt or was modified (sha256 "
                               f"{digest[:12]}... differs from the manifest's {str(want)[:12]}...); nothing "
                               "was loaded", path=self.path, fix=fix)
        try:
            cf = ca.StringDeserializer(data.decode("ascii")).unpack()
        except (RuntimeError, UnicodeDecodeError, ValueError) as exc:
            raise LibraryError(f"{self.path}: casadi/{name}.casadi cannot be read "
                               f"({excerpt(str(exc).splitlines()[-1] if str(exc) else exc, 120)})",
                               path=self.path, fix=fix) from None
        if not isinstance(cf, ca.Function):
            raise LibraryError(f"{self.path}: casadi/{name}.casadi holds no CasADi function", path=self.path, fix=fix)
        return cf

    def pack(self, layout: str, values: Mapping[str, Any]) -> np.ndarray:
        """Pack ``values`` (name -> scalar or array) by ``layout`` (``"param"``
        or ``"log"``) into a float64 vector; a scalar fills a vector entry."""
        lay = self.param_layout if layout == "param" else self.log_layout
        if layout == "param":  # the optional conditions default to off
            values = {**optional_defaults(self.n), **values}
        missing = [nm for nm, _ in lay if nm not in values]
        if missing:
            raise ValueError(f"missing {layout} entries: {', '.join(missing)}")
        out = []
        for nm, size in lay:
            v = np.broadcast_to(np.asarray(values[nm], dtype=np.float64).ravel(), (size,)) \
                if np.size(values[nm]) in (1, size) else None
            if v is None:
                raise ValueError(f"{layout} entry {nm} needs {size} values, got {np.size(values[nm])}")
            out.append(v)
        return np.concatenate(out)

    def unpack(self, layout: str, vec: np.ndarray) -> dict[str, np.ndarray]:
        """Split a vector (or the rows of a matrix) by ``layout`` (``"param"``/``"log"``)."""
        return split(vec, self.param_layout if layout == "param" else self.log_layout)

    # ---------------------------------------------------------- simulate
    def simulate(
        self, xp0: Any, des: Any, p: Any, n_steps: int, check: bool = True, *, validate: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Run ``n_steps`` closed-loop steps (controller + RK4 plant of length p.dt).

        Args:
            xp0: initial plant state (3n,) = (q, q', tau) in rad, rad/s, N m.
            des: desired samples (4n, >= n_steps) column k for step k, or one (4n,) sample held.
            p: parameters (n_param,) by :attr:`param_layout`.
            n_steps: number of steps.
            check: raise :class:`SimulationError` when the state becomes
                non-finite (its ``xp``/``log``/``step`` attributes hold the run so
                far); with False return the truncated arrays instead.
            validate: check that the inputs are real and finite and that the
                result fits in memory (``n_steps`` bound, :data:`MAX_RESULT_BYTES`).
                ``False`` is the fast path for inner loops that pass arrays they
                built themselves; shapes are checked either way (the C loop reads
                raw pointers).

        Returns:
            ``(xp, log)``: Fortran-order float64 arrays (3n, n_steps + 1) and (n_log, n_steps).

        Raises:
            SimulationError: bad shapes, complex or non-finite inputs, an
                ``n_steps`` whose result would not fit in memory, or (``check``)
                a run that became non-finite.
        """
        n_steps = _steps(n_steps) if validate else int(n_steps)
        if n_steps < 0:
            raise SimulationError(f"n_steps must be >= 0, found {n_steps}")
        nxp, ndes = 3 * self.n, 4 * self.n
        if validate:
            _check_size((nxp + self.n_log) * (n_steps + 1), f"simulate(n_steps={n_steps})")
        x0 = np.ascontiguousarray(_f64(xp0, "xp0", validate)).ravel()
        if x0.size != nxp:
            raise SimulationError(f"xp0 needs {nxp} entries (q, qd, tau), got {x0.size}")
        d = _f64(des, "des", validate)
        if d.ndim == 1 or (d.ndim == 2 and d.shape[1] == 1):
            d = np.ascontiguousarray(d.ravel())
            if d.size != ndes:
                raise SimulationError(f"des needs {ndes} entries (q_d, qd_d, qdd_d, qddd_d), got {d.size}")
            stride = 0
        elif d.ndim == 2 and d.shape[0] == ndes:
            if d.shape[1] < n_steps:
                raise SimulationError(f"des has {d.shape[1]} samples, {n_steps} steps need as many")
            d = np.asfortranarray(d)
            stride = ndes
        else:
            raise SimulationError(f"des must be ({ndes},) or ({ndes}, n_steps), got shape {d.shape}")
        pv = np.ascontiguousarray(_f64(p, "p", validate)).ravel()
        if pv.size != self.n_param:
            raise SimulationError(f"p needs {self.n_param} entries ({', '.join(n for n, _ in self.param_layout)}), "
                                  f"got {pv.size}")
        if validate:
            self.check_params(pv)
        xp = np.empty((nxp, n_steps + 1), order="F")
        lg = np.empty((self.n_log, n_steps), order="F")
        if self._lib is not None:
            done = ctypes.c_long(0)
            status = self._lib.zmpg_simulate(n_steps, _ptr(x0), _ptr(d), stride, _ptr(pv), _ptr(xp), _ptr(lg),
                                             ctypes.byref(done))
            n_done = int(done.value)
        else:
            status, n_done = self._simulate_py(n_steps, x0, d, stride, pv, xp, lg)
        if status == 0:
            return xp, lg
        if status != 1:
            raise SimulationError(f"zmpg_simulate failed after {n_done} steps: {_STATUS.get(status, status)}")
        if check:
            raise SimulationError(
                f"the state became non-finite at step {n_done} of {n_steps} (t = {n_done * pv[self._dt_index()]:.6g} s); "
                "reduce p.dt, soften the gains or check the initial state",
                xp=xp[:, :n_done + 1], log=lg[:, :n_done], step=n_done,
            )
        return xp[:, :n_done + 1], lg[:, :n_done]

    def check_params(self, pv: np.ndarray) -> None:
        """Refuse a parameter vector ``ControllerParams`` would refuse (unknown law or
        switching codes, ``y_l >= y_u``, ``dt <= 0``, ...: :func:`~zmpguard.runtime.params.check_vector`);
        the last vector that passed is remembered, so a loop of calls checks it once."""
        key = pv.tobytes()
        if key != self._checked_p:
            check_vector(pv, self.param_layout)
            self._checked_p = key

    def _dt_index(self) -> int:
        k = 0
        for nm, size in self.param_layout:
            if nm == "dt":
                return k
            k += size
        return 0

    def _simulate_py(self, n_steps: int, x0: np.ndarray, d: np.ndarray, stride: int, pv: np.ndarray,
                     xp: np.ndarray, lg: np.ndarray) -> tuple[int, int]:
        nxp, ndes = 3 * self.n, 4 * self.n
        xin, din = x0.copy(), np.zeros(ndes)
        xout, lout = np.zeros(nxp), np.zeros(self.n_log)
        call = self.function("closed_loop").bind(xin, din, pv, outputs=[xout, lout])
        trig = call.trigger
        dflat = d.ravel(order="F")
        xp[:, 0] = x0
        for k in range(n_steps):
            din[:] = dflat[k * stride:k * stride + ndes]
            trig()
            xp[:, k + 1] = xout
            lg[:, k] = lout
            if not np.isfinite(xout).all():
                return 1, k + 1
            xin[:] = xout
        return 0, n_steps

    # ----------------------------------------------------------- rollout
    def rollout(
        self, name: str, x0_batch: Any, p: Any, n_steps: int, stride: int = 1, n_threads: int = 2,
        *, validate: bool = True,
    ) -> np.ndarray:
        """Integrate a batch of initial states with the step function ``name``
        (``(x, p) -> x_next``, see :attr:`rollout_names`).

        Args:
            x0_batch: (nx,) or (nx, n_batch) initial states.
            p: the step function's parameters, shared by the batch.
            n_steps: steps per member; stride: keep every stride-th state.
            n_threads: POSIX threads of the C loop (compiled backend).

        Returns:
            (nx, n_saved, n_batch) Fortran-order array, ``n_saved = n_steps // stride + 1``
            (states at steps 0, stride, ...). A member that became non-finite has
            NaN from then on (a warning is logged).
        """
        if name not in self.rollout_names:
            raise LibraryError(f"build {self.path} has no rollout {name!r}; it has: "
                               f"{', '.join(self.rollout_names) or 'none'}")
        info = self.manifest["rollouts"][name]
        nx, npr = int(info["nx"]), int(info["np"])
        if validate:
            n_steps, stride = _steps(n_steps), _steps(stride, "stride")
            n_threads = _steps(n_threads, "n_threads")
        n_steps, stride = int(n_steps), int(stride)
        if n_steps < 0 or stride < 1:
            raise SimulationError(f"need n_steps >= 0 and stride >= 1, found {n_steps}, {stride}")
        x0 = _f64(x0_batch, "x0_batch", validate)
        if x0.ndim == 1:
            x0 = x0[:, None]
        if x0.ndim != 2 or x0.shape[0] != nx:
            raise SimulationError(f"x0_batch must be ({nx},) or ({nx}, n_batch), got shape {x0.shape}")
        x0 = np.asfortranarray(x0)
        pv = np.ascontiguousarray(_f64(p, "p", validate)).ravel()
        if pv.size != npr:
            raise SimulationError(f"{name} needs {npr} parameters, got {pv.size}")
        n_batch = x0.shape[1]
        n_saved = n_steps // stride + 1
        if validate:
            _check_size(nx * n_saved * n_batch, f"rollout(n_steps={n_steps}, stride={stride}, batch={n_batch})")
        out = np.empty((nx, n_saved, n_batch), order="F")
        if self._lib is not None:
            fn = getattr(self._lib, f"zmpg_rollout_{name}")
            status = fn(n_steps, n_batch, stride, _ptr(x0), _ptr(pv), _ptr(out), int(n_threads))
        else:
            status = self._rollout_py(name, x0, pv, n_steps, stride, out)
        if status == 1:
            log.warning("rollout %s: %d of %d members became non-finite (NaN from then on)", name,
                        int(np.isnan(out[0, -1, :]).sum()), n_batch)
        elif status != 0:
            raise SimulationError(f"rollout {name} failed: {_STATUS.get(status, status)}")
        return out

    def _rollout_py(self, name: str, x0: np.ndarray, pv: np.ndarray, n_steps: int, stride: int,
                    out: np.ndarray) -> int:
        nx = x0.shape[0]
        cur, nxt = np.zeros(nx), np.zeros(nx)
        call = self.function(name).bind(cur, pv, outputs=[nxt])
        status = 0
        for b in range(x0.shape[1]):
            cur[:] = x0[:, b]
            out[:, 0, b] = cur
            s = 1
            for k in range(1, n_steps + 1):
                call.trigger()
                if not np.isfinite(nxt).all():
                    out[:, s:, b] = np.nan
                    status = 1
                    break
                cur[:] = nxt
                if k % stride == 0:
                    out[:, s, b] = cur
                    s += 1
        return status

    def __repr__(self) -> str:
        return f"Build({self.robot!r}, path={str(self.path)!r}, backend={self.backend!r}, n={self.n})"

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # A Build travels to process or Dask workers as its key and folder (plus the
        # description and options to rebuild from), never as its loaded library:
        # the receiving process opens its own copy (see unpickle_build).
        return (unpickle_build, (str(self.path), self.key, self.backend, self.manifest.get("description"),
                                 self.manifest.get("options")))


# -------------------------------------------------------------------- load
def _open(path: Path, backend: str) -> Build:
    m = validate_build_dir(path, require_library=(backend == "compiled"))
    use = backend
    if backend == "auto":
        use = "compiled" if m.get("library") else "interpreter"
    if use == "interpreter":
        log.warning(
            "zmpguard build %s: using the CasADi interpreter on the serialized .casadi functions "
            "(no compiled library), %s", path, INTERPRETER_SLOWDOWN,
        )
    return Build(path, m, use)


def _rebuild_from_manifest(path: Path, backend: str) -> Build:
    from zmpguard.codegen import build as _b  # lazy: generating needs the symbolic stack
    from zmpguard.codegen.key import BuildOptions
    from zmpguard.runtime.errors import ZmpguardError

    m = read_manifest(path)
    desc = m.get("description")
    if not isinstance(desc, dict):
        raise LibraryError(f"{path}: the manifest holds no description to rebuild from",
                           path=path, fix=fix_hint(path, m))
    raw = m.get("options") or {}
    try:
        if not isinstance(raw, dict):
            raise TypeError("not a dict")
        opts = BuildOptions(**{k: (tuple(v) if k == "extra_flags" else v) for k, v in raw.items()})
    except (TypeError, ValueError, ZmpguardError) as exc:
        raise LibraryError(f"{path}: the manifest's build options are unusable ({exc})",
                           path=path, fix=fix_hint(path, m)) from None
    log.warning("rebuilding %s from its manifest's description (a few seconds)", path)
    res = _b.build(desc, path.parent, opts, interpreter_only=(backend == "interpreter"))
    return _open(res.path, backend)


def load_build(
    source: "str | os.PathLike[str] | Mapping[str, Any] | Any",
    build_root: "str | os.PathLike[str] | None" = None,
    rebuild: str = "auto",
    backend: str = "auto",
    options: "BuildOptions | None" = None,
    actuators: str | None = None,
) -> Build:
    """Load a build: ``source`` is a build directory, a bundled robot name, a
    YAML/URDF description path, a description dict or a ``RobotDescription``.

    For a build directory only the manifest is read. For a description the build
    key is computed and the build ``<root>/<robot>-<key[:12]>`` loaded when it
    validates, else generated (logged) when ``rebuild`` allows.

    Args:
        build_root: root folder (default :func:`default_build_root`).
        rebuild: ``"auto"`` (build when missing, stale or corrupt), ``"never"``
            (raise :class:`LibraryError` instead) or ``"always"`` (rebuild now).
        backend: ``"auto"`` (compiled when possible; without a C compiler the
            interpreter, with a warning), ``"compiled"`` or ``"interpreter"``.
        options: build options for a description source (default ``BuildOptions()``).
        actuators: ``motor`` or ``rigid``: the build of that actuator mode (overrides
            ``options.actuators``); a build directory must hold that mode.
    """
    if actuators is not None:
        if actuators not in ("motor", "rigid"):
            raise ValueError(f"actuators must be 'motor' or 'rigid', found {actuators!r}")
        b = load_build(source, build_root, rebuild, backend, _with_actuators(options, actuators))
        if b.actuators != actuators:
            raise LibraryError(f"{b.path} is a build for {b.actuators} actuators, not {actuators}", path=b.path,
                               fix=f"load the robot's description with actuators={actuators!r}, not this folder")
        return b
    if rebuild not in ("auto", "never", "always"):
        raise ValueError(f"rebuild must be 'auto', 'never' or 'always', found {rebuild!r}")
    if backend not in ("auto", "compiled", "interpreter"):
        raise ValueError(f"backend must be 'auto', 'compiled' or 'interpreter', found {backend!r}")
    if isinstance(source, (str, os.PathLike)) and Path(source).is_dir():
        path = Path(source)
        if rebuild == "always":
            return _rebuild_from_manifest(path, backend)
        try:
            return _open(path, backend)
        except LibraryError as exc:
            if rebuild != "auto" or is_scratch_name(path.name):
                raise
            try:
                read_manifest(path)
            except LibraryError:
                raise exc from None
            log.warning("%s", exc)
            return _rebuild_from_manifest(path, backend)

    # lazy, and symbolic-free: the key needs the description, the options and
    # the compiler identity; zmpguard.codegen.build (CasADi symbolics) is
    # imported only when a build must be generated
    from zmpguard.codegen.description import load_description
    from zmpguard.codegen.key import BuildOptions, build_key, compiler_identity

    desc = load_description(source)
    opts = options if options is not None else BuildOptions()
    root = Path(build_root) if build_root is not None else default_build_root()
    interpreter = backend == "interpreter"
    compiler = None
    if not interpreter:
        try:
            compiler = compiler_identity()
        except CompilerNotFoundError as exc:
            if backend == "compiled":
                raise
            log.warning("%s", exc)
            interpreter = True
    key = build_key(desc, opts, compiler)
    final = root / build_dir_name(desc.name, key)
    want = "interpreter" if interpreter else backend
    if rebuild != "always" and final.is_dir():
        try:
            return _open(final, want)
        except LibraryError as exc:
            if rebuild == "never":
                raise
            log.warning("%s", exc)
    elif rebuild == "never":
        raise LibraryError(f"no build of {desc.name} in {root} (looked for {final.name})", path=final,
                           fix=f"run `zmpguard generate "
                               f"{source if isinstance(source, (str, os.PathLike)) else desc.name}`")
    from zmpguard.codegen import build as _b

    # a cold compile is seconds for a one-joint robot and minutes for a humanoid (a 3-D one on a
    # loaded machine: tens of minutes): the user is told which and that it happens once per key
    log.warning("generating and compiling the %s build in %s, once for this description and these options "
                "(seconds for a small robot, minutes for a humanoid)", desc.name, final)
    t0 = time.perf_counter()
    res = _b.build(desc, root, opts, force=(rebuild == "always"), interpreter_only=interpreter)
    log.info("build %s ready in %.1f s", res.path, time.perf_counter() - t0)
    return _open(res.path, want)


def _with_actuators(options: "BuildOptions | None", actuators: str) -> "BuildOptions":
    from zmpguard.codegen.key import BuildOptions

    opts = options if options is not None else BuildOptions()
    return opts if opts.actuators == actuators else dataclasses.replace(opts, actuators=actuators)


_UNPICKLED: dict[tuple[str, str | None, str], Build] = {}
_UNPICKLE_LOCK = threading.Lock()


def unpickle_build(path: str, key: str | None, backend: str, description: Mapping[str, Any] | None,
                   options: Mapping[str, Any] | None) -> Build:
    """The receiving side of ``pickle.dumps(build)``: open the same build in this process.

    Tries, in order: this process's earlier copy; the folder ``path`` if it exists
    here and holds the same key (a worker on the same machine); the build of the
    same description and options in this process's own build root
    (:func:`default_build_root`, e.g. ``ZMPGUARD_BUILD_DIR`` on a remote worker),
    generating it there once if it is missing (concurrent workers are serialised
    by the build cache). A worker whose compiler differs gets its own key (logged).
    """
    memo = (path, key, backend)
    with _UNPICKLE_LOCK:
        b = _UNPICKLED.get(memo)
        if b is None:
            p = Path(path)
            if p.is_dir():
                try:
                    if read_manifest(p).get("key") == key:
                        b = _open(p, backend)
                except LibraryError as exc:
                    log.info("%s: cannot reuse the sender's folder here (%s); loading by description", path, exc)
            if b is None:
                if not isinstance(description, Mapping):
                    raise LibraryError(f"cannot open build {path} in this process: the folder is not here and the "
                                       "manifest holds no description to build from; copy the build folder or "
                                       "regenerate it")
                from zmpguard.codegen.build import BuildOptions  # lazy: code generation

                opts = BuildOptions(**{k: (tuple(v) if k == "extra_flags" else v) for k, v in (options or {}).items()})
                b = load_build(dict(description), options=opts, backend=backend)
                if key is not None and b.key != key:
                    log.warning("build %s here has key %s, the sender's %s (another compiler or casadi version); "
                                "results may differ in the last bits", b.path, str(b.key)[:12], key[:12])
            _UNPICKLED[memo] = b
    return b

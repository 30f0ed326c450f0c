"""The C++/Pinocchio peer: the same closed-loop step in C++ over Pinocchio.

``cpp/pinocchio_peer.cpp`` (package data) implements the controller (q'' by
``aba``; the ground wrench, r, a, b and v(u) from one ``computeRNEADerivatives``
on a planar PX-PZ-RY base at rest; the switching and corrective laws of
``codegen/control.py``) and the RK4 plant (four ``aba`` calls), and times it and
a build's generated functions in the same C++ loop. It is compiled once per
toolchain against the pip ``pin`` wheel's headers (header-only Pinocchio, so
the algorithms are inlined into the peer like the generated code is) and cached
under the build root by a key over the source, the harness header it shares
with the 3-D peer (``cpp/peer_harness.hpp``), the compiler, the flags and the
Pinocchio, Eigen and Boost versions. The robot is read at run time from the
text written by :func:`model_data`, so one binary serves every robot.

Raises :class:`~zmpguard.runtime.errors.PeerUnavailableError` (with what is
missing and how to fix it) when the headers or a C++ compiler are missing.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from zmpguard.bench.peer_process import PeerProcess
from zmpguard.runtime.errors import PeerUnavailableError

__all__ = ["Toolchain", "toolchain", "peer_source", "peer_headers", "peer_key", "compile_peer", "model_data",
           "peer_params", "PinocchioCppPeer", "PEER_DEFINES", "PEER_FLAGS", "PEER_FLAGS_NATIVE", "PEER_HEADERS",
           "MODEL_FORMAT", "VARIANTS"]

log = logging.getLogger(__name__)

#: the compile definitions Pinocchio's CMake config exports (Boost.MPL/Fusion limits)
PEER_DEFINES = ("BOOST_MPL_LIMIT_LIST_SIZE=30", "BOOST_MPL_LIMIT_VECTOR_SIZE=30",
                "BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "BOOST_FUSION_INVOKE_MAX_ARITY=12")
#: optimisation flags of the peer (release build: -O2, asserts off like the generated C)
PEER_FLAGS = ("-O2", "-DNDEBUG", "-std=c++17")
#: the ``--native`` variant of the bench: both sides compiled for this CPU
PEER_FLAGS_NATIVE = ("-O3", "-march=native", "-DNDEBUG", "-std=c++17")
#: the headers (package data beside the sources) both peers include by a quoted name
PEER_HEADERS = ("peer_harness.hpp", "peer_expert.hpp")
#: first line of the model file read by the peer
MODEL_FORMAT = "zmpguard-pinpeer-model 1"
#: the implementations in each peer executable: the project's first peer, and the one written as
#: Pinocchio's experts would (aba's data, crba, one time-derivative sweep, q'' reused by the plant)
VARIANTS = ("project", "expert")
_MIN_OFF_PLANE = 1.0e-9  # kg m^2: off-plane inertia of a point mass (only iyy acts in the plane)


def peer_source() -> str:
    """The C++ source of the peer."""
    return (Path(__file__).resolve().parent / "cpp" / "pinocchio_peer.cpp").read_text()


def peer_headers() -> dict[str, str]:
    """The text of each of :data:`PEER_HEADERS`, by file name."""
    cpp = Path(__file__).resolve().parent / "cpp"
    return {name: (cpp / name).read_text() for name in PEER_HEADERS}


@dataclass(frozen=True)
class Toolchain:
    """What the peer is compiled with: the C++ compiler (command, version), the
    include folders and the Pinocchio / Eigen / Boost header versions."""

    cxx: tuple[str, ...]
    cxx_version: str
    includes: tuple[str, ...]
    pinocchio: str
    eigen: str
    boost: str
    flags: tuple[str, ...] = PEER_FLAGS

    def argv(self, src: Path, out: Path) -> list[str]:
        """The compile command of ``src`` into the executable ``out``."""
        return [*self.cxx, *self.flags, *(f"-D{d}" for d in PEER_DEFINES),
                *(f"-I{i}" for i in self.includes), str(src), "-o", str(out), "-ldl"]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"cxx": list(self.cxx), "cxx_version": self.cxx_version, "includes": list(self.includes),
                "pinocchio": self.pinocchio, "eigen": self.eigen, "boost": self.boost,
                "flags": list(self.flags), "defines": list(PEER_DEFINES)}


def _pinocchio_prefix() -> Path | None:
    env = os.environ.get("ZMPGUARD_PINOCCHIO_PREFIX")
    if env:
        return Path(env)
    try:
        spec = importlib.util.find_spec("pinocchio")
    except (ImportError, ValueError):
        spec = None
    if spec is None or not spec.origin:
        return None
    for parent in Path(spec.origin).resolve().parents:
        if (parent / "include" / "pinocchio").is_dir():
            return parent  # the wheel's cmeel.prefix
    return None


def _header_version(path: Path, patterns: Sequence[str]) -> str | None:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return None
    parts = []
    for pat in patterns:
        m = re.search(pat, text, re.M)
        if not m:
            return None
        parts.append(m.group(1))
    return ".".join(parts)


def toolchain(cxx: str | None = None, native: bool = False) -> Toolchain:
    """Find the C++ compiler (``cxx``, else ``$CXX``, else ``c++`` / ``g++``) and
    the headers: Pinocchio and Boost from the pip ``pin`` wheel (or
    ``$ZMPGUARD_PINOCCHIO_PREFIX``), Eigen from the same prefix, else
    ``/usr/include/eigen3``; ``native``: the flags :data:`PEER_FLAGS_NATIVE`.

    Raises:
        PeerUnavailableError: something is missing (the message says what to install).
    """
    cmd = shlex.split(cxx or os.environ.get("CXX") or "") or [next(
        (c for c in ("c++", "g++", "clang++") if shutil.which(c)), "c++")]
    exe = shutil.which(cmd[0])
    if exe is None:
        raise PeerUnavailableError(f"no C++ compiler ({cmd[0]!r} not found)",
                                   "install one (apt-get install g++) or point CXX at it")
    try:
        out = subprocess.run([exe, *cmd[1:], "--version"], capture_output=True, text=True, timeout=60)
        version = (out.stdout or out.stderr).strip().splitlines()[0]
    except (OSError, subprocess.SubprocessError, IndexError) as exc:
        raise PeerUnavailableError(f"the C++ compiler {exe} does not run ({exc})", "point CXX at a working one") \
            from None
    prefix = _pinocchio_prefix()
    if prefix is None:
        raise PeerUnavailableError("no Pinocchio C++ headers (the pip 'pin' wheel ships them)",
                                   "pip install pin, or set ZMPGUARD_PINOCCHIO_PREFIX to a prefix with "
                                   "include/pinocchio")
    inc = prefix / "include"
    pin_v = _header_version(inc / "pinocchio" / "config.hpp",
                            [r"#\s*define PINOCCHIO_MAJOR_VERSION (\d+)", r"#\s*define PINOCCHIO_MINOR_VERSION (\d+)",
                             r"#\s*define PINOCCHIO_PATCH_VERSION (\d+)"])
    boost_v = _header_version(inc / "boost" / "version.hpp", [r"#define BOOST_LIB_VERSION \"([\d_]+)\""])
    if pin_v is None or boost_v is None:
        raise PeerUnavailableError(f"Pinocchio or Boost headers incomplete under {inc}", "reinstall the pin wheel")
    eigen_dirs = [d for d in (inc / "eigen3", Path("/usr/include/eigen3")) if (d / "Eigen" / "Core").is_file()]
    if not eigen_dirs:
        raise PeerUnavailableError("no Eigen headers", "pip install cmeel-eigen (or apt-get install libeigen3-dev)")
    eig = eigen_dirs[0]
    eigen_v = _header_version(eig / "Eigen" / "src" / "Core" / "util" / "Macros.h",
                              [r"#define EIGEN_WORLD_VERSION (\d+)", r"#define EIGEN_MAJOR_VERSION (\d+)",
                               r"#define EIGEN_MINOR_VERSION (\d+)"]) or "unknown"
    return Toolchain((exe, *cmd[1:]), version, (str(inc), str(eig)), pin_v, eigen_v, boost_v,
                     PEER_FLAGS_NATIVE if native else PEER_FLAGS)


def peer_key(tc: Toolchain, source: str | None = None, headers: Mapping[str, str] | None = None) -> str:
    """sha256 over everything that changes the peer binary: source, the peers'
    own headers (``headers``, default :func:`peer_headers`), compiler (path and
    version), flags, defines and the Pinocchio / Eigen / Boost versions."""
    hdrs = peer_headers() if headers is None else headers
    payload = {"source": hashlib.sha256((source or peer_source()).encode()).hexdigest(),
               "headers": {name: hashlib.sha256(text.encode()).hexdigest() for name, text in sorted(hdrs.items())},
               "cxx": [os.path.realpath(tc.cxx[0]), *tc.cxx[1:]], "cxx_version": tc.cxx_version,
               "flags": list(tc.flags), "defines": list(PEER_DEFINES), "includes": list(tc.includes),
               "pinocchio": tc.pinocchio, "eigen": tc.eigen, "boost": tc.boost}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def compile_peer(build_root: "str | os.PathLike[str] | None" = None, tc: Toolchain | None = None,
                 force: bool = False, source: str | None = None, stem: str = "pinocchio-peer",
                 cpp_name: str = "pinocchio_peer.cpp") -> tuple[Path, dict[str, Any]]:
    """The cached peer executable and its record ``{"key", "compile_s", "cached", ...}``.

    Compiles (minutes) into ``<build_root>/<stem>-<key[:12]>/`` when missing or
    ``force``; the folder is published by an atomic rename, so concurrent
    compilers never see a half-written peer. ``source`` (default: the planar
    peer's, :func:`peer_source`) is written as ``cpp_name``, with the shared
    headers (:func:`peer_headers`) beside it; the 3-D peer
    (:mod:`zmpguard.bench.peer3d`) passes its own source.
    """
    from zmpguard.runtime.loading.library import default_build_root

    tc = tc or toolchain()
    src = source if source is not None else peer_source()
    headers = peer_headers()
    key = peer_key(tc, src, headers)
    root = Path(build_root) if build_root is not None else default_build_root()
    final = root / f"{stem}-{key[:12]}"
    exe = final / "peer"
    rec_path = final / "peer.json"
    if not force and exe.is_file() and rec_path.is_file():
        rec = json.loads(rec_path.read_text())
        if rec.get("key") == key:
            return exe, {**rec, "cached": True}
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".peer-tmp-", dir=root))
    try:
        (tmp / cpp_name).write_text(src)
        for name, text in headers.items():  # found by the source's #include "..." (its own folder)
            (tmp / name).write_text(text)
        argv = tc.argv(tmp / cpp_name, tmp / "peer")
        log.info("compiling the C++/Pinocchio peer: %s", " ".join(argv))
        t0 = time.perf_counter()
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=3600)
        compile_s = time.perf_counter() - t0
        if proc.returncode != 0:
            raise PeerUnavailableError(f"the peer did not compile ({proc.stderr.strip()[-800:]})",
                                       "check the compiler and the pin / Eigen headers")
        rec = {"key": key, "compile_s": compile_s, "toolchain": tc.to_dict(), "argv": argv,
               "built_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        (tmp / "peer.json").write_text(json.dumps(rec, indent=1))
        if force and final.exists():
            shutil.rmtree(final, ignore_errors=True)
        try:
            os.replace(tmp, final)
        except OSError:  # another process published the same key first: keep theirs
            shutil.rmtree(tmp, ignore_errors=True)
            rec = json.loads(rec_path.read_text())
        return exe, {**rec, "cached": False}
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def model_data(description: Any) -> str:
    """The robot as the peer's model file: ``MODEL_FORMAT``, the link count and
    gravity (m/s^2), then one line per link in description order (parents first):
    ``parent axis ox oz pitch mass cx cz iyy ioff K`` -- parent index (-1 for the
    stance foot), joint axis sign (+1: +y), joint origin (m) and pitch (rad) in
    the parent frame, mass (kg), CoM (m) in the link frame, inertia about the CoM
    about y and off the plane (kg m^2, ``ioff`` as in the URDF export), motor
    constant K (1/s). ``description`` is a RobotDescription or its dict."""
    from zmpguard.codegen.description import load_description

    desc = load_description(description) if not hasattr(description, "links") else description
    names = [lk.name for lk in desc.links]
    lines = [MODEL_FORMAT, f"{len(desc.links)} {desc.gravity!r}"]
    for lk in desc.links:
        ioff = lk.inertia if lk.inertia > 0 else _MIN_OFF_PLANE
        if lk.joint is None:
            head = f"-1 1 0 0 0"
            K = 0.0
        else:
            j = lk.joint
            head = f"{names.index(lk.parent)} {int(j.axis)} {float(j.origin[0])!r} {float(j.origin[1])!r} " \
                   f"{float(j.pitch)!r}"
            K = float(j.K)
        lines.append(f"{head} {float(lk.mass)!r} {float(lk.com[0])!r} {float(lk.com[1])!r} "
                     f"{float(lk.inertia)!r} {float(ioff)!r} {K!r}")
    return "\n".join(lines) + "\n"


def peer_params(p: np.ndarray, layout: Sequence[tuple[str, int]], n: int) -> np.ndarray:
    """The peer's parameter block (KP, KD, KA, w, y_l, y_u, law, switching, dt,
    gamma, sing_tol) from a build's packed ``p`` by name (layout-independent)."""
    vals: dict[str, np.ndarray] = {}
    k = 0
    for name, size in layout:
        vals[name] = np.asarray(p[k:k + size], dtype=float)
        k += size
    out = []
    for name in ("KP", "KD", "KA", "w"):
        out.append(np.broadcast_to(vals[name], (n,)))
    for name in ("y_l", "y_u", "law", "switching", "dt", "gamma", "sing_tol"):
        out.append(np.atleast_1d(vals[name])[:1])
    return np.concatenate(out)


class PinocchioCppPeer(PeerProcess):
    """The compiled peer for one robot.

    Args:
        exe: the peer executable (:func:`compile_peer`).
        description: the robot (RobotDescription or dict).
        param_layout: the build's parameter layout (to unpack ``p`` by name).
        workdir: folder for the model and the exchange files.
        variant: ``project`` or ``expert`` (:data:`VARIANTS`) for ``run`` and ``callgrind``;
            ``time`` times both.
    """

    def __init__(self, exe: Path, description: Any, param_layout: Sequence[tuple[str, int]], workdir: Path,
                 variant: str = "project") -> None:
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, found {variant!r}")
        self.variant_args = [] if variant == "project" else [variant]
        self.exe = Path(exe)
        self.workdir = Path(workdir)
        self.layout = list(param_layout)
        self.model = self.workdir / "model.txt"
        self.model.write_text(model_data(description))
        self.n = len(self.model.read_text().splitlines()) - 3
        self.n_log = 4 * self.n + 6

    def _input(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray, probe: tuple[np.ndarray, np.ndarray] | None,
               tag: str) -> Path:
        n = self.n
        des = np.asarray(des, dtype=float).reshape(4 * n, -1)
        N = des.shape[1]
        probe_x, probe_d = probe if probe is not None else (x0, des[:, 0])
        blocks = [np.array([n, N, p.size], dtype=float), np.asarray(x0, float), des.ravel(order="F"),
                  peer_params(p, self.layout, n), np.asarray(p, float), np.asarray(probe_x, float),
                  np.asarray(probe_d, float)]
        path = self.workdir / f"in.{tag}.bin"
        np.concatenate(blocks).astype("<f8").tofile(path)
        return path

    def run(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The closed loop over ``des.shape[1]`` steps from ``x0`` (no pushes):
        ``(xp (3n, N+1), log (4n+6, N))``: the log is the first ``4n+6`` entries of
        codegen/control.py's log layout (``r`` to ``fx``; the QP's and the capture point's
        entries after them are the build's alone)."""
        N = np.asarray(des).reshape(4 * self.n, -1).shape[1]
        return self._run(self._input(x0, des, p, None, "run"), N)

    def time(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray, repeats: int,
             probe: tuple[np.ndarray, np.ndarray], library: Path | None = None,
             cpu: int | None = None) -> dict[str, Any]:
        """Timings (us, one list entry per repeat) of the peer's closed loop over
        ``des.shape[1]`` steps and of its primitives at the ``probe`` state; with
        ``library`` (a build's shared library) the generated ``closed_loop`` loop
        interleaved with the peer's, and the generated functions at the same state."""
        return self._time(self._input(x0, des, p, probe, "time"), repeats, library, cpu, 1800)

    def callgrind(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray, n1: int = 20,
                  n2: int = 120) -> float | None:
        """Instructions per peer closed-loop step under callgrind (two run lengths, differenced)."""
        des = np.asarray(des, dtype=float).reshape(4 * self.n, -1)
        return self._callgrind(lambda ns: self._input(x0, des[:, :ns], p, None, f"cg{ns}"), n1, n2)

    def allocations(self, x0: np.ndarray, des: np.ndarray, p: np.ndarray, n1: int = 20,
                    n2: int = 120) -> float | None:
        """Heap allocations per peer closed-loop step (two run lengths, differenced)."""
        des = np.asarray(des, dtype=float).reshape(4 * self.n, -1)
        return self._allocations(lambda ns: self._input(x0, des[:, :ns], p, None, f"al{ns}"), n1, n2)

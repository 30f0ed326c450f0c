"""The compiled C++ peer as a process: what the planar and the 3-D peer
(:class:`~zmpguard.bench.peer.PinocchioCppPeer`,
:class:`~zmpguard.bench.peer3d.PinocchioCppPeer3d`) do alike.

A peer executable is driven through files in a work folder: its model file,
a float64 input written by the peer class (``_input``) and, for ``run``, a
float64 output of the states ``xp`` (3n x N+1) and the log (n_log x N), both
column-major; ``time`` prints one JSON line. This module runs those commands,
reads the closed loop back, counts instructions per step under callgrind and heap
allocations per step (an ``LD_PRELOAD`` counter of glibc's allocator entry points).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["PeerProcess"]

#: an LD_PRELOAD library counting the process's calls of glibc's allocator entry points,
#: printed to stderr at exit
_ALLOC_COUNTER = r"""
#include <stddef.h>
#include <stdio.h>
extern void* __libc_malloc(size_t);
extern void* __libc_calloc(size_t, size_t);
extern void* __libc_realloc(void*, size_t);
extern void* __libc_memalign(size_t, size_t);
static long calls = 0;
void* malloc(size_t n) { ++calls; return __libc_malloc(n); }
void* calloc(size_t a, size_t b) { ++calls; return __libc_calloc(a, b); }
void* realloc(void* p, size_t n) { ++calls; return __libc_realloc(p, n); }
void* memalign(size_t a, size_t n) { ++calls; return __libc_memalign(a, n); }
void* aligned_alloc(size_t a, size_t n) { ++calls; return __libc_memalign(a, n); }
int posix_memalign(void** o, size_t a, size_t n) { ++calls; *o = __libc_memalign(a, n); return *o ? 0 : 12; }
__attribute__((destructor)) static void report(void) { fprintf(stderr, "ZMPG_ALLOCATIONS %ld\n", calls); }
"""


class PeerProcess:
    """The commands of a compiled peer executable (``run``, ``steps``, ``time``).

    Attributes (set by the subclass):
        exe: the peer executable.
        workdir: the folder of the model and the exchange files.
        model: the model file the peer reads.
        n: joints of the robot.
        n_log: entries of one step's log.
    """

    #: how failures name the peer ("peer", "3-D peer")
    label = "peer"
    #: tells this peer's exchange files from another peer's in a shared work folder
    files = ""

    exe: Path
    workdir: Path
    model: Path
    n: int
    n_log: int
    #: the arguments after ``run`` / ``steps`` ``MODEL INPUT OUTPUT`` that pick the implementation
    #: (``["expert"]`` for a peer's expert variant)
    variant_args: list[str] = []

    def _call(self, args: list[str], timeout: float, cpu: int | None = None) -> subprocess.CompletedProcess:
        """Run ``exe args`` (pinned to ``cpu`` with taskset where it exists); a failure is a
        RuntimeError naming the command, its exit code and the end of its stderr."""
        argv = [str(self.exe), *args]
        if cpu is not None and shutil.which("taskset"):
            argv = ["taskset", "-c", str(cpu), *argv]
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0:
            raise RuntimeError(f"{self.label} {args[0]} failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
        return proc

    def _out(self, tag: str) -> Path:
        """The output file of the command tagged ``tag``."""
        return self.workdir / f"out{self.files}.{tag}.bin"

    def _run(self, inp: Path, N: int) -> tuple[np.ndarray, np.ndarray]:
        """``run`` over the input ``inp`` of N steps: ``(xp (3n, N+1), log (n_log, N))``."""
        n = self.n
        out = self._out("run")
        self._call(["run", str(self.model), str(inp), str(out), *self.variant_args], 600)
        a = np.fromfile(out, dtype="<f8")
        X = a[:3 * n * (N + 1)].reshape(3 * n, N + 1, order="F")
        L = a[3 * n * (N + 1):].reshape(self.n_log, N, order="F")
        return X, L

    def _time(self, inp: Path, repeats: int, library: Path | None, cpu: int | None,
              timeout: float) -> dict[str, Any]:
        """``time`` over the input ``inp`` (with the build's ``library`` when given): its JSON."""
        args = ["time", str(self.model), str(inp), str(int(repeats))]
        if library is not None:
            args.append(str(library))
        proc = self._call(args, timeout, cpu)
        return json.loads(proc.stdout.strip().splitlines()[-1])

    def _callgrind(self, input_of: Callable[[int], Path], n1: int, n2: int) -> float | None:
        """Instructions per closed-loop step of ``run`` under callgrind: two run lengths
        ``n1 < n2`` (``input_of(steps)`` writes each input), differenced so that the set-up
        cancels; None without valgrind."""
        from zmpguard.bench.common import callgrind_count

        counts = []
        for ns in (n1, n2):
            inp = input_of(ns)
            out = self._out(f"cg{ns}")
            counts.append(callgrind_count([str(self.exe), "run", str(self.model), str(inp), str(out),
                                           *self.variant_args],
                                          "*cmd_run*", self.workdir, f"peer{self.files}{ns}"))
        if None in counts:
            return None
        return (counts[1] - counts[0]) / (n2 - n1)  # type: ignore[operator]

    def _allocations(self, input_of: Callable[[int], Path], n1: int, n2: int) -> float | None:
        """Heap allocations per closed-loop step of ``run``: the process's allocator calls
        (``malloc``, ``calloc``, ``realloc`` and the aligned ones) at two run lengths, differenced
        so that set-up cancels; None where the counter cannot be built or preloaded (not glibc)."""
        from zmpguard.bench.common import harness_cc

        cc = harness_cc()
        if cc is None:
            return None
        lib = self.workdir / "alloc_counter.so"
        try:
            if not lib.exists():
                src = self.workdir / "alloc_counter.c"
                src.write_text(_ALLOC_COUNTER)
                subprocess.run([*cc, "-O1", "-shared", "-fPIC", str(src), "-o", str(lib)], check=True,
                               capture_output=True, timeout=120)
            counts = []
            for ns in (n1, n2):
                inp, out = input_of(ns), self._out(f"al{ns}")
                proc = subprocess.run([str(self.exe), "run", str(self.model), str(inp), str(out), *self.variant_args],
                                      capture_output=True, text=True, timeout=600,
                                      env={**os.environ, "LD_PRELOAD": str(lib)})
                m = re.search(r"ZMPG_ALLOCATIONS (\d+)", proc.stderr)
                if proc.returncode != 0 or m is None:
                    return None
                counts.append(int(m.group(1)))
        except (subprocess.SubprocessError, OSError):
            return None
        return (counts[1] - counts[0]) / (n2 - n1)


"""The compiled C++ peer as a process: what the planar and the 3-D peer
(:class:`~zmpguard.bench.peer.PinocchioCppPeer`,
:class:`~zmpguard.bench.peer3d.PinocchioCppPeer3d`) do alike.

A peer executable is driven through files in a work folder: its model file,
a float64 input written by the peer class (``_input``) and, for ``run``, a
float64 output of the states ``xp`` (3n x N+1) and the log (n_log x N), both
column-major; ``time`` prints one JSON line. This module runs those commands,
reads the closed loop back, and counts instructions per step under callgrind.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["PeerProcess"]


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

"""The scaling figure: step time and compile time against the number of joints,
generated C against C++ over Pinocchio, chains and trees (log-log axes)."""

from __future__ import annotations

import os
from typing import Any, Mapping, Sequence

__all__ = ["plot_scaling", "save_scaling_plot"]

_STYLE = {("generated", "chain"): ("C0", "o-"), ("generated", "tree"): ("C0", "s--"),
          ("pinocchio", "chain"): ("C3", "o-"), ("pinocchio", "tree"): ("C3", "s--")}


def plot_scaling(scaling: Mapping[str, Any], ax: Sequence[Any] | None = None) -> Any:
    """Plot ``R["scaling"]`` (rows of kind, n, callgrind counts, step times, compile_s)
    on three axes (created when ``ax`` is None); returns the figure. Left:
    callgrind instructions per closed-loop step; middle: step time (us); right:
    compile time (s) -- the generated build per robot, the peer once for all
    robots (a horizontal line)."""
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    else:
        fig = ax[0].figure
    a_cg, a_step, a_comp = ax[0], ax[1], ax[2]
    rows = scaling["rows"]
    fits = scaling.get("fits", {})
    for kind in sorted({r["kind"] for r in rows}):
        rs = sorted((r for r in rows if r["kind"] == kind), key=lambda r: r["n"])
        n = [r["n"] for r in rs]
        k = fits.get(kind, {})
        for who, cg_key in (("generated", "generated"), ("pinocchio", "pinocchio_cpp")):
            pts = [(r["n"], (r.get("callgrind_instr_per_step") or {}).get(cg_key)) for r in rs]
            pts = [(a, b) for a, b in pts if b]
            if pts:
                col, sty = _STYLE[(who, kind)]
                e = k.get(f"{who}_callgrind")
                a_cg.plot(*zip(*pts), sty, color=col,
                          label=f"{'generated C' if who == 'generated' else 'Pinocchio C++'}, {kind}"
                          + (f" (n^{e:.2f})" if e is not None else ""))
        for who, key in (("generated", "generated_step_us"), ("pinocchio", "pinocchio_step_us")):
            y = [r.get(key) for r in rs]
            pts = [(a, b) for a, b in zip(n, y) if b is not None]
            if not pts:
                continue
            col, sty = _STYLE[(who, kind)]
            e = k.get(f"{who}_step")
            lab = f"{'generated C' if who == 'generated' else 'Pinocchio C++'}, {kind}" + \
                  (f" (n^{e:.2f})" if e is not None else "")
            a_step.plot(*zip(*pts), sty, color=col, label=lab)
        pts = [(r["n"], r["compile_s"]) for r in rs if r.get("compile_s")]
        if pts:
            col, sty = _STYLE[("generated", kind)]
            e = k.get("generated_compile")
            a_comp.plot(*zip(*pts), sty, color=col,
                        label=f"generated C, {kind}" + (f" (n^{e:.2f})" if e is not None else ""))
    pc = scaling.get("peer_compile_s")
    if pc:
        a_comp.axhline(pc, color="C3", ls=":", label=f"Pinocchio C++ peer, any robot ({pc:.0f} s, once)")
    for a, lab in ((a_cg, "instructions per step (callgrind)"), (a_step, "closed-loop step [us]"),
                   (a_comp, "compile [s]")):
        a.set_xscale("log", base=2)
        a.set_yscale("log")
        a.set_xlabel("joints n")
        a.set_ylabel(lab)
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    a_cg.set_title("closed-loop step: instructions (noise-free)")
    a_step.set_title("closed-loop step: time (loaded machine)")
    a_comp.set_title("compile time")
    fig.tight_layout()
    return fig


def save_scaling_plot(scaling: Mapping[str, Any], path: "str | os.PathLike[str]") -> None:
    """Draw :func:`plot_scaling` on a new figure and write it atomically to ``path``."""
    from matplotlib.figure import Figure

    from zmpguard.runtime.files import atomic_write

    fig = Figure(figsize=(15, 4.2))
    ax = fig.subplots(1, 3)
    plot_scaling(scaling, ax=ax)
    fmt = os.path.splitext(str(path))[1].lstrip(".") or "png"
    atomic_write(path, lambda f: fig.savefig(f, format=fmt, dpi=120), binary=True)

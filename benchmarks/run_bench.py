"""Run the zmpguard benchmark suite and write ``benchmarks/results.json``.

Usage: ``python benchmarks/run_bench.py [--robot humanoid8] [--quick] [--section a,b] [--set KEY=VALUE]
[--native] [--out FILE] [--plot FILE] [--readme docs/performance.md] [--tail-doc docs/performance.md]`` (the same measurements as ``zmpguard bench
--json``; the table goes to stdout). With ``--section scaling`` the scaling figure is written to
``--plot`` (default ``benchmarks/scaling.png``). With ``--readme`` the file's speed block is
rewritten from the result (``zmpguard.bench.speed_table``; the speed figures'
command is ``zmpguard.bench.speed_table.COMMAND``); with ``--tail-doc`` its tail block (``zmpguard.bench.tail``,
``TAIL_COMMAND``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from zmpguard.bench import dump_json, format_table, parse_setting, run_bench
from zmpguard.runtime.files import atomic_write_text

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="humanoid8")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--section", default=None, help="comma-separated sections (default: the default set)")
    ap.add_argument("--out", default=str(HERE / "results.json"))
    ap.add_argument("--plot", default=str(HERE / "scaling.png"))
    ap.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--native", action="store_true")
    ap.add_argument("--readme", default=None, help="rewrite this file's speed block from the result")
    ap.add_argument("--tail-doc", default=None, help="rewrite this file's tail block from the result (section tail)")
    args = ap.parse_args(argv)
    try:
        config = dict(parse_setting(s) for s in args.settings)
    except ValueError as exc:
        ap.error(str(exc))
    t0 = time.perf_counter()
    res = run_bench(args.robot, quick=args.quick, sections=None if args.section is None else args.section.split(","),
                    config=config, native=args.native,
                    progress=lambda m: print(f"[{time.perf_counter() - t0:6.1f} s] {m}", file=sys.stderr, flush=True))
    if res.get("scaling"):
        from zmpguard.bench.plots import save_scaling_plot

        save_scaling_plot(res["scaling"], args.plot)
        res["scaling"]["plot"] = str(args.plot)
    out = Path(args.out)
    atomic_write_text(out, dump_json(res) + "\n")
    print(format_table(res))
    print(f"wrote {out}")
    if args.readme:
        from zmpguard.bench.speed_table import update_readme

        update_readme(args.readme, res)
        print(f"updated the speed block of {args.readme}")
    if args.tail_doc:
        from zmpguard.bench.tail import update_tail_block

        update_tail_block(args.tail_doc, res)
        print(f"updated the tail block of {args.tail_doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

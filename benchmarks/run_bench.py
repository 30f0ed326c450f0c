"""Run the full zmpguard benchmark suite and write ``benchmarks/results.json``.

Usage: ``python benchmarks/run_bench.py [--robot humanoid8] [--quick] [--out FILE]``
(the same measurements as ``zmpguard bench --json``; the table goes to stdout).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from zmpguard.runtime.bench import dump_json, format_table, run_bench
from zmpguard.runtime.files import atomic_write_text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="humanoid8")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results.json"))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    res = run_bench(args.robot, quick=args.quick,
                    progress=lambda m: print(f"[{time.perf_counter() - t0:6.1f} s] {m}", file=sys.stderr, flush=True))
    out = Path(args.out)
    atomic_write_text(out, dump_json(res) + "\n")
    print(format_table(res))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

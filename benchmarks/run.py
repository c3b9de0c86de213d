"""Run every benchmark module (benchmarks/bench_*.py) and report ratios against same-run baselines.

Each module defines ``run(quick: bool) -> list[dict]``; every dict has at least ``name``, ``unit``,
``baseline`` (what the reference implementation achieved in this run), ``value`` (dnarod) and ``ratio``
(value / baseline for throughputs, baseline / value for times; always "bigger is better"), plus an optional
``goal`` and ``note``. Results go to ``OUT/benchmarks.json`` and a Markdown table on stdout.
No benchmark asserts a wall-clock time: they measure and report.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

from dnarod.io import write_json

HERE = Path(__file__).resolve().parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="bench-results", help="output directory")
    ap.add_argument("--quick", action="store_true", help="smaller problem sizes")
    ap.add_argument("only", nargs="*", help="run only these modules (e.g. bench_wlc)")
    args = ap.parse_args()
    rows: list[dict] = []
    for path in sorted(HERE.glob("bench_*.py")):
        if args.only and path.stem not in args.only:
            continue
        spec = importlib.util.spec_from_file_location(path.stem, path)
        assert spec and spec.loader
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        t0 = time.perf_counter()
        print(f"== {path.stem}", file=sys.stderr, flush=True)
        for row in mod.run(args.quick):
            row["module"] = path.stem
            rows.append(row)
            print(f"   {row['name']}: ratio {row['ratio']:.3g} ({row.get('note', '')})", file=sys.stderr, flush=True)
        print(f"   ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    out = Path(args.out)
    write_json(out / "benchmarks.json", rows)
    print("| benchmark | baseline | dnarod | unit | ratio | goal |\n|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['name']} | {r['baseline']:.4g} | {r['value']:.4g} | {r['unit']} | {r['ratio']:.3g}x | {r.get('goal', '')} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

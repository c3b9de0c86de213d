"""Compare two dnarod result folders number by number (JSON leaves, CSV rows, other files by bytes).

Usage: python benchmarks/compare_results.py BASE NEW   (e.g. two `dnarod reproduce --quick --out` folders)

Used to show that a refactor changes no result: wall/CPU times, versions and dates are skipped; CSV rows are
compared as sorted sets because trajectories are appended in the order they finish; PNG and Markdown are
skipped (compare REPORT.md with diff). Prints each differing leaf and each key that only NEW has; exit 1 on
any difference.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

SKIPPED_SUFFIXES = (".png", ".md")


def is_timing(key: str) -> bool:
    k = key.lower()
    return (any(t in k for t in ("elapsed", "wall", "cpu", "seconds", "version", "created", "date", "timestamp"))
            or k.endswith("_s"))


def walk(a: Any, b: Any, path: str, diffs: list, added: list) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in a:
            if is_timing(str(k)):
                continue
            if k not in b:
                diffs.append((f"{path}/{k}", "present", "MISSING"))
            else:
                walk(a[k], b[k], f"{path}/{k}", diffs, added)
        added.extend(f"{path}/{k}" for k in b if k not in a)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            diffs.append((path, f"len {len(a)}", f"len {len(b)}"))
        for i, (x, y) in enumerate(zip(a, b)):
            walk(x, y, f"{path}[{i}]", diffs, added)
    elif a != b:
        diffs.append((path, a, b))


def main(base: str, new: str) -> int:
    base_dir, new_dir = Path(base), Path(new)
    bad = 0
    for f in sorted(p for p in base_dir.rglob("*") if p.is_file()):
        rel = f.relative_to(base_dir)
        g = new_dir / rel
        if f.suffix in SKIPPED_SUFFIXES:
            continue
        if not g.exists():
            print(f"MISSING {rel}")
            bad += 1
        elif f.suffix == ".json":
            diffs: list = []
            added: list = []
            walk(json.loads(f.read_text()), json.loads(g.read_text()), "", diffs, added)
            for p, x, y in diffs:
                print(f"DIFF {rel}{p}: {x!r} -> {y!r}")
            bad += len(diffs)
            for p in added:
                print(f"ADDED {rel}{p}")
        elif f.suffix == ".csv":
            if sorted(f.read_text().splitlines()) != sorted(g.read_text().splitlines()):
                print(f"CSV ROWS DIFFER {rel}")
                bad += 1
        elif f.read_bytes() != g.read_bytes():
            print(f"BYTES DIFFER {rel}")
            bad += 1
    print(f"{bad} differences")
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    raise SystemExit(main(sys.argv[1], sys.argv[2]))

"""Study (issue 15, docs/sterics.md section 5): the lac length scans 76..90 bp of U and O, with and without CAP,
with and without steric exclusion (self-contact + the repressor's and operators' volumes), and CAP's volume
checked on every CAP row. Needs the LacA model and 1CGP in ../shared/reference/structures (not shipped).

    PYTHONPATH=python python benchmarks/sterics_lac_study.py --out results/sterics_study [--to 90]

Writes one JSON per scan (``scan_<loop>[_cap]_<plain|sterics>.json``, atomically) and prints a table; minutes of
CPU per steric scan on 2 cores. Not a ``bench_*`` module: ``make bench`` does not run it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dnarod import io
from dnarod.lac import scan_length

REF = Path(__file__).resolve().parents[2] / "shared" / "reference" / "structures"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="results/sterics_study", help="output directory")
    ap.add_argument("--to", type=int, default=90, help="last loop length (bp)")
    ap.add_argument("--laca", default=str(REF / "lacR_tetramer_model_LacA.pdb"), help="LacA model PDB")
    ap.add_argument("--cgp", default=str(REF / "1cgp.pdb"), help="1CGP PDB")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for loop in ("U", "O"):
        for cap in (False, True):
            for st in (False, True):
                t = time.perf_counter()
                r = scan_length(loop, cap=cap, start_bp=76, stop_bp=a.to, sterics=st, protein_pdb=a.laca,
                                cap_pdb=a.cgp if cap else None)
                name = f"scan_{loop}{'_cap' if cap else ''}_{'sterics' if st else 'plain'}"
                io.write_json(out / f"{name}.json", r)
                rows = " ".join(f"{x['length_bp']}:{x['energy_elastic_kT']:.2f}" for x in r["rows"])
                print(f"{name} ({time.perf_counter() - t:.0f} s): optimum {r['optimal_length_bp']} bp; "
                      f"CAP fits at {r.get('cap_possible_bp')}; stopped {r['stopped']}; {rows}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

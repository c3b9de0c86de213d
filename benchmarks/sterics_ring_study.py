"""Study: the 100-nm DNA ring (A/C = 2/3) past the Michell-Zajac threshold with self-contact (docs/sterics.md s. 7).

The writhed branch on a uniform mesh (--nodes, default 97) at contact stiffness 1e3 pN/nm^4 from the threshold to
--link-stop on the contact branch; the hard-limit sequence 1e3..1e6 pN/nm^4 at the last point on that mesh and on
--fine-nodes; rows to --out (JSON). Usage: python benchmarks/sterics_ring_study.py [--nodes 97] [--link-stop 1.3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dnarod import io
from dnarod.bvp.options import ConvergenceError
from dnarod.rod import dna_model
from dnarod.sterics.ring import ring_point_at, ring_stiffness_sequence, writhed_ring_branch

KEYS = ("link_turns", "energy_kT", "total_energy_kT", "twist_turns", "writhe_turns", "link_error_turns",
        "twist_torque_pN_nm", "d_min_nm", "penetration_nm", "shape_change_nm", "energy_change_kT", "stiffness_pN_per_nm4")


def brief(row: dict) -> dict:
    out = {k: row[k] for k in KEYS if k in row}
    out["contacts"] = [(round(c["s1_nm"], 2), round(c.get("s2_nm", float("nan")), 2), round(c["force_pN"], 4))
                       for c in row["contacts"]]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--nodes", type=int, default=97)
    ap.add_argument("--fine-nodes", type=int, default=193)
    ap.add_argument("--link-stop", type=float, default=1.3)
    ap.add_argument("--out", default="results/sterics_ring_study.json")
    a = ap.parse_args()
    model = dna_model(100.0, a_over_c=2 / 3)
    t0 = time.perf_counter()

    def progress(pt) -> None:
        print(f"Lk {pt.link_turns:.5f}  E {pt.solution.energy_kT:.4f} kT  ({time.perf_counter() - t0:.0f} s)", flush=True)

    br = writhed_ring_branch(model, a.link_stop, nodes=a.nodes, max_steps=400, max_step=0.6, callback=progress)
    rows = [brief(pt.row()) for pt in br.points]
    p = np.array([r["link_turns"] for r in rows])
    i_c = next((i for i, r in enumerate(rows) if r["contacts"]), len(rows))
    res = {"message": br.message, "michell_link_turns": br.michell_link_turns, "nodes": a.nodes,
           "fold_link_turns": float(p[:i_c].max()), "min_link_turns": float(p.min()), "branch": rows,
           "branch_s": time.perf_counter() - t0}
    io.write_json(a.out, res)
    last = br.points[-1]
    try:
        res["sequence"] = [brief(r) for r in ring_stiffness_sequence(last)]
        io.write_json(a.out, res)
        fine = ring_point_at(last, last.link_turns, nodes=a.fine_nodes)
        res["fine_point"] = brief(fine.row())
        res["sequence_fine"] = [brief(r) for r in ring_stiffness_sequence(fine)]
    except ConvergenceError as exc:          # reported, the branch is kept
        res["sequence_error"] = str(exc)
    res["elapsed_s"] = time.perf_counter() - t0
    io.write_json(a.out, res)
    for key in ("sequence", "sequence_fine"):
        for r in res.get(key, []):
            print(key, {k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()})
    print(f"fold {res['fold_link_turns']:.5f}, Lk min {res['min_link_turns']:.5f}; {res['elapsed_s']:.0f} s")


if __name__ == "__main__":
    main()

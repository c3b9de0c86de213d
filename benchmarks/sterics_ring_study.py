"""Study: the 100-nm DNA ring (A/C = 2/3) past the Michell-Zajac threshold with self-contact (docs/sterics.md s. 7).

The writhed branch on a uniform mesh (--nodes, default 97) at contact stiffness 1e3 pN/nm^4 from the threshold to
--link-stop on the contact branch; the hard-limit sequence 1e3..1e6 pN/nm^4 at the last point on that mesh and on
--fine-nodes; rows to --out (JSON). With --line-to: from the uniform branch's point nearest --line-from the contact
branch on contact-adapted meshes (--fine-nm on the contacts, 1 nm elsewhere; steps of 0.05 turns) to --line-to (the
interwound ring's contact line), its rows with the two-ply check, and the hard-limit sequence (--stiffnesses) at
the links of --hard-limit-at.
Usage: python benchmarks/sterics_ring_study.py [--nodes 97] [--link-stop 1.3]
       python benchmarks/sterics_ring_study.py --link-stop 2.3 --line-from 2.3 --line-to 4.0 --hard-limit-at 2.3,2.6,4.0
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dnarod import io
from dnarod.bvp.options import ConvergenceError
from dnarod.rod import dna_model
from dnarod.sterics.ring import ring_point_at, ring_stiffness_sequence, writhed_ring_branch
from dnarod.sterics.ring_line import contact_line_branch, two_ply_check

KEYS = ("link_turns", "energy_kT", "total_energy_kT", "twist_turns", "writhe_turns", "link_error_turns",
        "twist_torque_pN_nm", "d_min_nm", "penetration_nm", "shape_change_nm", "energy_change_kT", "stiffness_pN_per_nm4")


def brief(row: dict) -> dict:
    out = {k: row[k] for k in KEYS if k in row}
    out["contacts"] = [(round(c["s1_nm"], 2), round(c.get("s2_nm", float("nan")), 2), round(c["force_pN"], 4))
                       for c in row["contacts"]]
    out["lines"] = [(c["s1_range_nm"], c["s2_range_nm"], round(c["line_length_nm"], 2), round(c["force_sum_pN"], 4))
                    for c in row["contacts"] if "s1_range_nm" in c]
    return out


def contact_line(res: dict, br, a: argparse.Namespace, t0: float) -> None:
    """The contact branch on adapted meshes from the uniform branch's point nearest --line-from."""
    first = br.first_contact()
    if first is None:
        raise SystemExit("--line-to needs a uniform branch that reaches the contact (raise --link-stop)")
    start = min(br.points[br.points.index(first):], key=lambda pt: abs(pt.link_turns - a.line_from))

    def progress(pt) -> None:
        print(f"line: Lk {pt.link_turns:.4f}  E {pt.solution.energy_kT:.4f} kT  {pt.solution.nodes} nodes "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)

    pts, msg = contact_line_branch(start, a.line_to, step_turns=0.05, fine_nm=a.fine_nm, callback=progress)
    res["line"] = {"message": msg, "fine_nm": a.fine_nm,
                   "rows": [{**brief(pt.row()), "nodes": pt.solution.nodes, "two_ply": two_ply_check(pt)}
                            for pt in pts]}
    io.write_json(a.out, res)
    for lk in a.hard_limit_at:
        pt = min(pts, key=lambda q: abs(q.link_turns - lk))
        try:
            rows = ring_stiffness_sequence(pt, a.stiffnesses)
            res["line"][f"sequence_{pt.link_turns:.4f}"] = [brief(r) for r in rows]
        except ConvergenceError as exc:
            res["line"][f"sequence_{pt.link_turns:.4f}_error"] = str(exc)
        io.write_json(a.out, res)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--nodes", type=int, default=97)
    ap.add_argument("--fine-nodes", type=int, default=193)
    ap.add_argument("--link-stop", type=float, default=1.3)
    ap.add_argument("--out", default="results/sterics_ring_study.json")
    ap.add_argument("--line-from", type=float, default=2.3)
    ap.add_argument("--line-to", type=float, default=None)
    ap.add_argument("--fine-nm", type=float, default=0.25)
    ap.add_argument("--hard-limit-at", type=lambda v: [float(x) for x in v.split(",")], default=[])
    ap.add_argument("--stiffnesses", type=lambda v: [float(x) for x in v.split(",")], default=[1e3, 1e4, 1e5, 1e6])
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
    if a.line_to is not None:
        contact_line(res, br, a, t0)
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

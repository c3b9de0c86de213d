"""CAP's volume as a load on the lac loops (docs/sterics.md s. 4b): U + CAP and O + CAP with the CAP load,
self-contact and the repressor's volume, against sterics without the CAP load (CAP only checked).

    PYTHONPATH=python python benchmarks/sterics_cap_study.py [--lengths 76 78 80 82 84 86 88 90] [--json out.json]
    PYTHONPATH=python python benchmarks/sterics_cap_study.py --scan 90 --loops O   # continued in length with the load

``--lengths``: each length solved directly (solve_loop at that length: the branch may differ from the scan's);
``--scan N``: the 76-bp loop with the CAP load continued in length to N bp (the CAP site's pair spacing is the
rise, so the same attached body serves every length), one bp at a time as in ``scan_length``.

Needs ../shared/reference/structures (1cgp.pdb, the LacA model)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from dnarod.lac import solve_loop
from dnarod.lac.volume import cap_clearance, solve_with_cap_volume
from dnarod.sterics import contact_report

REF = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "structures"
LACA, CGP = REF / "lacR_tetramer_model_LacA.pdb", REF / "1cgp.pdb"


def row(loop: str, n: int) -> dict:
    t0 = time.perf_counter()
    chk, rep0 = solve_loop(loop, length_bp=n, cap=True, sterics=True, protein_pdb=LACA, cap_pdb=CGP)
    t1 = time.perf_counter()
    sol = solve_with_cap_volume(chk, CGP, LACA)
    t2 = time.perf_counter()
    c = contact_report(sol)
    cv = cap_clearance(sol, CGP, LACA)
    return {"loop": loop, "length_bp": n, "E_check_kT": chk.energy_kT, "cap_check": rep0["cap_volume"],
            "E_cap_load_kT": sol.energy_kT, "cap_clearance_nm": c["cap_clearance_nm"],
            "attached_clearance_nm": c["attached_clearance_nm"], "d_min_nm": c["d_min_nm"],
            "penetration_nm": c["penetration_nm"], "within_tolerance": c["within_tolerance"],
            "contacts": [{k: x[k] for k in ("source", "obstacle", "s1_nm", "s2_nm", "force_pN")
                          if k in x} for x in c["contacts"]],
            "cap_check_after": cv, "link_turns": sol.link_turns(), "time_check_s": t1 - t0, "time_cap_load_s": t2 - t1}


def scan(loop: str, stop: int) -> list[dict]:
    from dnarod.lac import pipeline
    from dnarod.lac.report import loop_report

    sol, _ = solve_loop(loop, length_bp=76, cap=True, sterics=True, protein_pdb=LACA, cap_pdb=CGP)
    sol = solve_with_cap_volume(sol, CGP, LACA)
    rows = []
    for n in range(76, stop + 1):
        t0 = time.perf_counter()
        try:
            if n > 76:
                sol = pipeline.grow_length(sol, n, True)
        except Exception as e:
            rows.append({"loop": loop, "length_bp": n, "error": f"{type(e).__name__}: {e}"[:300]})
            print(json.dumps(rows[-1]), flush=True)
            break
        c, rep = contact_report(sol), loop_report(sol, stability=False)
        rows.append({"loop": loop, "length_bp": n, "E_elastic_kT": rep["energy_elastic_kT"], "link_turns": rep["link_turns"],
                     "cap_clearance_nm": c["cap_clearance_nm"], "attached_clearance_nm": c["attached_clearance_nm"],
                     "d_min_nm": c["d_min_nm"], "within_tolerance": c["within_tolerance"],
                     "contacts": [{k: x[k] for k in ("source", "obstacle", "s1_nm", "s2_nm", "force_pN") if k in x}
                                  for x in c["contacts"]], "step_s": time.perf_counter() - t0})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--loops", nargs="+", default=["O", "U"])
    ap.add_argument("--lengths", nargs="+", type=int, default=[76])
    ap.add_argument("--json", default=None)
    ap.add_argument("--scan", type=int, default=None)
    a = ap.parse_args()
    if a.scan:
        out = {loop: scan(loop, a.scan) for loop in a.loops}
        if a.json:
            Path(a.json).write_text(json.dumps(out, indent=1))
        return
    rows = []
    for loop in a.loops:
        for n in a.lengths:
            try:
                r = row(loop, n)
            except Exception as e:                                 # a study: note the failure, go on
                r = {"loop": loop, "length_bp": n, "error": f"{type(e).__name__}: {e}"}
            rows.append(r)
            print(json.dumps({k: v for k, v in r.items() if k not in ("cap_check", "cap_check_after")}), flush=True)
            if "cap_check" in r:
                print("   check before:", {k: round(v, 3) for k, v in r["cap_check"].items() if k.startswith("cap_to")},
                      " after:", {k: round(v, 3) for k, v in r["cap_check_after"].items() if k.startswith("cap_to")},
                      flush=True)
            if a.json:
                Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()

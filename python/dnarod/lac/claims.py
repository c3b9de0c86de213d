"""Text of the lac claim table of ``dnarod reproduce``: the cells that compare the paper's steric and CAP claims
with dnarod's numbers (the 76-bp loops with and without steric exclusion, the length scans, the O + CAP row).

Pure string builders over the result dicts of :mod:`dnarod.lac.figures` and :mod:`dnarod.lac.sterics`.
"""

from __future__ import annotations

from typing import Any

from dnarod.lac.figures import first_local_minimum
from dnarod.units import DNA_BP_PER_TURN, DNA_STERIC_DIAMETER_NM


def report_sterics(r4: dict[str, Any]) -> list[str]:
    """The 76-bp loops with and without steric exclusion, and (full run) the length scans with it (issue 15)."""
    st = r4.get("sterics") or {}
    lines = ["", "With steric exclusion (docs/sterics.md: 2-nm duplex, penalty to 1e6 pN/nm^4; repressor volume "
             f"{'on' if st and next(iter(st.values()))['protein_volume'] else 'off (LacA model not found)'}; CAP's "
             "volume = 1CGP superposed on the CAP site, checked, not a load):", "", "| loop | E plain (kT) | d_min plain "
             "(nm) | E with sterics | d_min | contact force (pN) | protein clearance (nm) | CAP gap loop / repressor "
             "(nm) | Lk |", "|---|---|---|---|---|---|---|---|---|"] if st else []
    f2 = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    for k, x, cv in ((k, x, x.get("cap_volume") or {}) for k, x in st.items()):
        lines.append(f"| {k} | {x['energy_plain_kT']:.2f} | {x['min_self_distance_plain_nm']:.2f} | {x['energy_elastic_kT']:.2f} | "
                     f"{x['d_min_nm']:.3f} | {x['contact_force_pN']:.1f} | {f2(x['protein_clearance_nm'])} | "
                     f"{f2(cv.get('cap_to_loop_nm'))} / {f2(cv.get('cap_to_repressor_nm'))} | {x['link_turns']:.4f} |")
    for k, sc, rows in ((k, sc, sc["rows"]) for k, sc in (r4.get("sterics_scans") or {}).items()):
        lines.append(f"- scan {k} with sterics ({rows[0]['length_bp']}..{rows[-1]['length_bp']} bp): optimum "
                     f"{sc['optimal_length_bp']} bp ({sc['optimal_energy_kT']:.2f} kT); in contact at "
                     f"{[r['length_bp'] for r in rows if r['contacts']] or 'no length'} bp" + cap_fit_note(sc)
                     + (f"; stopped: {sc['stopped']['reason']}" if sc.get("stopped") else ""))
    return lines


def cap_fit_note(scan: dict[str, Any]) -> str:
    ok, rows, g = scan.get("cap_possible_bp"), scan["rows"], scan["rows"][0].get("cap_volume", {}).get("cap_to_repressor_nm")
    return "" if ok is None else (f"; CAP's volume (1CGP superposed on the loop's CAP site) fits at {ok or 'no length'} bp of "
            f"{rows[0]['length_bp']}..{rows[-1]['length_bp']}" + (f" (at {rows[0]['length_bp']} bp it overlaps the repressor by {-g:.2f} nm)" if g is not None and g < 0 else ""))


def other_side_note(ce: dict[str, Any]) -> str:
    """The CAP costs with the other operator assignment (CAP counted from the end clamp)."""
    u, o = ce["U"], ce["O"]
    du, do = u["energy_elastic_kT"] - u["energy_plain_kT"], o["energy_elastic_kT"] - o["energy_plain_kT"]
    ok = not (u.get("self_overlap") or o.get("self_overlap"))
    return (f"; with the other operator assignment (CAP counted from the end clamp) U {u['energy_plain_kT']:.2f} -> "
            f"{u['energy_elastic_kT']:.2f} kT ({du:+.1f}), O {o['energy_plain_kT']:.2f} -> {o['energy_elastic_kT']:.2f} kT "
            f"({do:+.1f}), d_min {u['min_self_distance_nm']:.2f} / {o['min_self_distance_nm']:.2f} nm"
            + (" (both sterically possible)" if ok else "")
            + (": U takes CAP more cheaply than O, as in the paper, but not at almost unchanged energy" if du < do else
               ": U does not take CAP more cheaply than O"))


def steric_word(rep: dict[str, Any]) -> str:
    ov = rep.get("self_overlap")
    return "unknown" if ov is None else ("NO: passes through itself" if ov else "yes")


def overlap_note(scan: dict[str, Any]) -> str:
    """'; passes through itself at ...' for a length scan with self-overlapping rows (empty if none)."""
    bad = scan.get("self_overlap_bp") or []
    if not bad:
        return ""
    fe = scan.get("optimal_feasible_length_bp")
    best = ("no sterically possible length" if fe is None else
            f"sterically possible optimum {fe} bp ({scan['optimal_feasible_energy_kT']:.2f} kT)")
    span = f"{bad[0]}" if len(bad) == 1 else f"{bad[0]}-{bad[-1]}"
    return f"; passes through itself (d_min < {DNA_STERIC_DIAMETER_NM:g} nm, sterically impossible) at {span} bp, {best}"


def o_cap_claim(sO: dict[str, Any], sOc: dict[str, Any], loc: dict[str, Any], ph: dict[str, Any]) -> str:
    """The dnarod cell of the "O accommodates CAP at 82-84 bp" row: the first minimum of the O + CAP curve, its
    rise and second descent, and (full run) the helical-phasing check in the neighbouring Lk classes."""
    rows = sOc["rows"]
    after = [r for r in rows if r["length_bp"] > loc["length_bp"]]
    top = max(after, key=lambda r: r["energy_elastic_kT"]) if after else loc
    txt = (f"O + CAP (Lk {loc['link_turns']:.2f}): first local minimum {loc['length_bp']} bp ({loc['energy_elastic_kT']:.2f} kT "
           f"vs {rows[0]['energy_elastic_kT']:.2f} at 76, excess link Tw + Wr - Tw0 of the open loop "
           f"{loc['open_link_turns'] - loc['length_bp'] / DNA_BP_PER_TURN:+.2f} turns); plain O optimum {sO['optimal_length_bp']} bp")
    paper = [r for r in rows if 82 <= r["length_bp"] <= 84]
    if paper:
        txt += (f"; at the paper's 82-84 bp: {min(r['energy_elastic_kT'] for r in paper):.2f}-"
                f"{max(r['energy_elastic_kT'] for r in paper):.2f} kT")
    if top is not loc and rows[-1]["length_bp"] > top["length_bp"]:
        last = rows[-1]
        # where the loop's writhe changes sign after the first minimum: the branch reshapes there
        flip = next((b["length_bp"] for a, b in zip(after, after[1:])
                     if a["writhe_turns"] * b["writhe_turns"] < 0), None)
        txt += (f"; rises to {top['energy_elastic_kT']:.2f} kT at {top['length_bp']} bp"
                + (f" (the writhe changes sign between {flip - 1} and {flip} bp)" if flip else "")
                + f", then falls to {last['energy_elastic_kT']:.2f} kT at {last['length_bp']} bp while d_min falls to "
                f"{last['min_self_distance_nm']:.2f} nm" + overlap_note(sOc)
                + (f"; {sOc['stopped']['reason']}" if sOc.get("stopped") else ""))
    if ph:
        mins = sorted([first_local_minimum(s["rows"]) for s in ph.values()] + [loc], key=lambda r: r["link_turns"])
        gaps = [b["length_bp"] - a["length_bp"] for a, b in zip(mins, mins[1:])]
        txt += ("; first minima of the classes Lk " + " / ".join(f"{m['link_turns']:.2f}" for m in mins) + ": "
                + " / ".join(f"{m['length_bp']} bp ({m['energy_elastic_kT']:.2f} kT)" for m in mins)
                + f", {' and '.join(str(g) for g in gaps)} bp apart (helical repeat {DNA_BP_PER_TURN:g} bp)")
    return txt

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


def _cap_pushes(contacts: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The contacts that involve CAP's volume (CAP on the loop, CAP on the repressor)."""
    return [c for c in contacts if c.get("source") in ("attached", "attached-partner")]


def _push_word(contacts: list[dict[str, Any]]) -> str:
    cp = _cap_pushes(contacts)
    return "none" if not cp else " + ".join(
        f"{'repressor' if c['source'] == 'attached-partner' else 'loop'} {c['force_pN']:.0f} pN" for c in cp)


def _span(v: list[int]) -> str:
    if not v:
        return "no length"
    runs, a = [], v[0]
    for x, y in zip(v, v[1:] + [None]):
        if y != x + 1:
            runs.append(f"{a}" if a == x else f"{a}-{x}")
            a = y
    return ", ".join(runs)


def report_cap_load(r4: dict[str, Any]) -> list[str]:
    """CAP's volume as a load (docs/sterics.md s. 4b): the 76-bp CAP loops with CAP checked beside CAP carried by
    the loop, and (full run) the scans with the load beside the scans with CAP checked."""
    cl = r4.get("cap_load") or {}
    if not cl:
        return []
    lines = ["", "CAP's volume as a load (1CGP's residue spheres carried by the loop at its CAP site, repelling the loop "
             f"and {'the repressor' if cl['protein_volume'] else 'nothing else (LacA model not found)'}; sterics as "
             "above; docs/sterics.md s. 4b):", "",
             "| loop, 76 bp | E, CAP checked (kT) | CAP gap loop / repressor, checked (nm) | E, CAP as a load | cost of "
             "CAP's volume | CAP gap loop / repressor with the load | CAP pushes on | Lk |", "|---|---|---|---|---|---|---|---|"]
    f2 = lambda v: "-" if v is None else f"{v:+.2f}"  # noqa: E731
    for k, x in cl["76"].items():
        a, b = x["cap_check"], x["cap_load_check"]
        lines.append(f"| {k} | {x['energy_check_kT']:.2f} | {f2(a['cap_to_loop_nm'])} / {f2(a['cap_to_repressor_nm'])} | "
                     f"{x['energy_load_kT']:.2f} | {x['energy_load_kT'] - x['energy_check_kT']:+.2f} | "
                     f"{f2(b['cap_to_loop_nm'])} / {f2(b['cap_to_repressor_nm'])} | {_push_word(x['contacts'])} | "
                     f"{x['link_turns']:.4f} |")
    sc = cl.get("scans") or {}
    if not sc:
        return lines + ["", "(The length scans with the CAP load: full run only.)"]
    checked = {k: {r["length_bp"]: r for r in s["rows"]} for k, s in (r4.get("sterics_scans") or {}).items()}
    lines += ["", "Length scans with the CAP load (E elastic, kT; in brackets E with CAP only checked; CAP's pushes):", "",
              "| bp | " + " | ".join(sc) + " |", "|---|" + "---|" * len(sc)]
    lengths = sorted({r["length_bp"] for s in sc.values() for r in s["rows"]})
    for n in lengths:
        cells = []
        for k, s in sc.items():
            r = next((x for x in s["rows"] if x["length_bp"] == n), None)
            c = checked.get(k, {}).get(n)
            cells.append("-" if r is None else f"{r['energy_elastic_kT']:.2f}" + ("" if c is None else
                         f" ({c['energy_elastic_kT']:.2f})") + f"; {_push_word(r['contacts'])}"
                         + ("; JUMP to another branch" if r.get("branch_jump") else ""))
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    for k, s in sc.items():
        free = [r["length_bp"] for r in s["rows"] if not _cap_pushes(r["contacts"])]
        lines.append(f"- {k} with the CAP load ({s['rows'][0]['length_bp']}..{s['rows'][-1]['length_bp']} bp): optimum "
                     f"{s['optimal_length_bp']} bp ({s['optimal_energy_kT']:.2f} kT), first local minimum "
                     f"{s['first_minimum_bp']} bp ({s['first_minimum_kT']:.2f} kT); CAP sits without pushing "
                     + (f"at {_span(free)} bp" if free else "at no length")
                     + f"; the check on the loaded loops finds CAP possible at {_span(s['cap_possible_bp'])} bp"
                     + (f"; the length step leaves the branch at {_span(s['branch_jump_bp'])} bp (an energy jump: the "
                        "loop snaps to another shape; the rows after it are on that branch)" if s.get("branch_jump_bp") else "")
                     + (f"; stopped at {s['stopped']['at_bp']} bp: {s['stopped']['reason']}" if s.get("stopped") else ""))
    return lines


def cap_load_claim(r4: dict[str, Any]) -> str | None:
    """The claims-table row "O accommodates CAP only at 82-84 bp" against the CAP-load numbers (None without them)."""
    cl = r4.get("cap_load") or {}
    if not cl:
        return None
    o = cl["76"]["O + CAP"]
    txt = (f"76 bp: O + CAP takes CAP's volume at {o['energy_load_kT'] - o['energy_check_kT']:+.2f} kT "
           f"({o['energy_check_kT']:.2f} -> {o['energy_load_kT']:.2f} kT; CAP pushes on {_push_word(o['contacts'])})")
    s = (cl.get("scans") or {}).get("O + CAP")
    if s is None:
        fits76 = bool(o["cap_load_check"]["cap_sterically_possible"] and o["within_tolerance"])
        v76 = (f"at 76 bp not sterically prohibitive: the loop makes room for CAP at "
               f"{o['energy_load_kT'] - o['energy_check_kT']:+.2f} kT" if fits76 else
               "at 76 bp CAP does not fit even as a load: sterically prohibitive, as the paper says")
        return (f"| O accommodates CAP only at 82-84 bp, with CAP's volume as a load | {txt}; the scans with the load: "
                f"full run | {v76} |")
    rows = s["rows"]
    free = [r["length_bp"] for r in rows if not _cap_pushes(r["contacts"])]
    chk = {r["length_bp"]: r for r in ((r4.get("sterics_scans") or {}).get("O + CAP") or {"rows": []})["rows"]}
    cost = {r["length_bp"]: r["energy_elastic_kT"] - chk[r["length_bp"]]["energy_elastic_kT"] for r in rows
            if r["length_bp"] in chk}
    short = [v for n, v in cost.items() if n < (free[0] if free else 10**9)]
    fits = s["cap_possible_bp"]
    txt += (f"; scan {rows[0]['length_bp']}..{rows[-1]['length_bp']} bp with the load: CAP fits at "
            + ("every length" if len(fits) == len(rows) else f"{_span(fits)} bp")
            + f", sitting without pushing only at {_span(free)} bp" + (f" (below that the loop makes room for CAP at "
            f"{min(short):.2f}-{max(short):.2f} kT over the checked loop)" if short else "")
            + f"; first local minimum {s['first_minimum_bp']} bp ({s['first_minimum_kT']:.2f} kT)"
            + (f"; stopped at {s['stopped']['at_bp']} bp" if s.get("stopped") else ""))
    hit = bool(set(free) & {82, 83, 84})
    shorter = [n for n in fits if free and n < free[0]]
    if not hit:
        verdict = "disagrees: the lengths where CAP sits without pushing (" + (_span(free) if free else "none") + \
                  " bp) miss 82-84"
    elif shorter:
        verdict = ("partly: CAP sits without pushing only at " + _span(free) + " bp, overlapping the paper's 82-84, but "
                   f"the shorter loops ({_span(shorter)} bp) are not sterically prohibitive: they make room for CAP"
                   + (f" at {min(short):.2f}-{max(short):.2f} kT" if short else "")
                   + f", and the energy's first minimum is at {s['first_minimum_bp']} bp")
    else:
        verdict = ("agrees: CAP sits without pushing only at " + _span(free) + " bp and the shorter loops cannot take "
                   "its volume")
    return f"| O accommodates CAP only at 82-84 bp, with CAP's volume as a load | {txt} | {verdict} |"

"""``dnarod rod``: Kirchhoff rod equilibria (the twisted ring, general problems from a TOML file).

The commands parse options, call the rod room (:mod:`dnarod.rod.config` runs a config) and write files; the
electrostatic load of a config is built here from the public electrostatics API and handed to the runner
as a :class:`dnarod.rod.config.LoadStage` (the rod room does not import electrostatics).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.markup import escape

from dnarod import io
from dnarod.cli._common import console, fail, note, user_errors
from dnarod.electrostatics import DebyeHuckel, ionic_strength_family
from dnarod.io import atomic_path
from dnarod.rod import ConvergenceError, dna_model, ring_energy_pN_nm, ring_problem, ring_state, solve
from dnarod.rod.config import LoadStage, build_model, run_config
from dnarod.rod.config_schema import read_config, validate_config
from dnarod.rod.continuation import MAX_RING_TWIST_STEP_TURNS, ring_twist_scan
from dnarod.rod.stability import stability

app = typer.Typer(help="Kirchhoff rod equilibria: quaternion BVP, continuation, stability, topology.",
                  no_args_is_help=True)


def _write_outputs(sol: Any, out: Path, stem: str, command: str) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    files = {"hdf5": str(sol.save_hdf5(out / f"{stem}.h5", command=command)),
             "csv": str(sol.to_csv(out / f"{stem}.csv")),
             "pdb": str(sol.to_pdb(out / f"{stem}.pdb"))}
    fig = sol.plot_3d(frames_every=max(1, sol.nodes // 40))
    png = out / f"{stem}.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    files["png"] = str(png)
    return files


MAX_RING_TWIST_TURNS = 50.0
A_OVER_C_RANGE = (1e-3, 1e3)
RING_LENGTH_RANGE_NM = (1.0, 1e6)


def check_ring_options(twist_turns: float, a_over_c: float, length_nm: float, scan_to: float | None) -> None:
    """Physical ranges of the ring's options (checked before solving; docs/errors.md)."""
    from dnarod import _validate as v

    v.in_range("twist_turns (--twist-turns)", twist_turns, -MAX_RING_TWIST_TURNS, MAX_RING_TWIST_TURNS)
    if scan_to is not None:
        v.in_range("scan_to (--scan-to)", scan_to, -MAX_RING_TWIST_TURNS, MAX_RING_TWIST_TURNS)
    v.in_range("a_over_c (--a-over-c)", a_over_c, *A_OVER_C_RANGE)
    v.in_range("length_nm (--length-nm)", length_nm, *RING_LENGTH_RANGE_NM)


@app.command("ring")
def ring_cmd(
    twist_turns: float = typer.Option(0.0, "--twist-turns", help="Imposed excess twist Tw of the ring (turns)."),
    a_over_c: float = typer.Option(2 / 3, "--a-over-c", help="Ratio of bending to twisting rigidity A/C."),
    length_nm: float = typer.Option(100.0, "--length-nm", help="Contour length of the ring (nm)."),
    scan_to: float | None = typer.Option(None, "--scan-to", help="Continue in twist up to this value (turns) and "
                                                                 "report the stability loss (Michell-Zajac)."),
    steps: int = typer.Option(8, "--steps", help="Continuation steps of the scan."),
    out: Path = typer.Option(Path("results/rod_ring"), "--out", help="Output directory (HDF5, CSV, PDB, PNG)."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON summary (default OUT/summary.json)."),
    sterics: bool = typer.Option(False, "--sterics", help="With --scan-to: follow the writhed branch from the "
                                 "Michell-Zajac point with self-contact on, to Lk = --scan-to on the contact "
                                 "branch (docs/sterics.md s. 7), and its hard-limit sequence at the last point."),
    nodes: int = typer.Option(97, "--nodes", help="Uniform mesh of the writhed branch (--sterics)."),
    line_from: float = typer.Option(2.0, "--line-from", help="With --sterics and --scan-to beyond it: the branch "
                                    "past this link (turns) on contact-adapted meshes, in steps of 0.05 turns "
                                    "(the interwound ring's contact line; docs/sterics.md s. 7)."),
) -> None:
    """The closed, twisted isotropic ring: exact energy check, stability and the Michell-Zajac instability."""
    t0 = time.perf_counter()
    with user_errors():
        if steps < 1:
            raise ValueError(f"--steps must be >= 1, got {steps}")
        check_ring_options(twist_turns, a_over_c, length_nm, scan_to)
        model = dna_model(length_nm, a_over_c=a_over_c)
        sol = solve(ring_problem(model, twist_turns), lambda s: ring_state(model, twist_turns, s))
        st = stability(sol)
        summary: dict[str, Any] = {
            "energy_kT": sol.energy_kT,
            "energy_exact_kT": ring_energy_pN_nm(model, twist_turns) / model.kT,
            "energy_bend_kT": sol.energies_pN_nm["bend"] / model.kT,
            "energy_twist_kT": sol.energies_pN_nm["twist"] / model.kT,
            "twist_turns": sol.excess_twist_turns(),
            "writhe_turns": sol.writhe_turns(),
            "link_turns": sol.excess_twist_turns() + sol.writhe_turns(),
            "stable": st["stable"],
            "lowest_eigenvalue": st["lowest_eigenvalue"],
            "a_over_c": a_over_c, "length_nm": length_nm, "temperature_K": model.temperature_K,
            "michell_twist_turns": float(np.sqrt(3.0) * a_over_c),
            "mesh_nodes": sol.nodes, "newton_iterations": sol.diagnostics["newton_iterations"],
        }
        if sterics:
            if scan_to is None:
                raise ValueError("--sterics needs --scan-to (the link, turns, to reach on the contact branch)")
            summary["writhed"] = _writhed_ring(model, scan_to, nodes, out, line_from)
        elif scan_to is not None:
            if scan_to == twist_turns:
                raise ValueError("--scan-to must differ from --twist-turns")
            # steps refined to follow the branch (the ring sees the twist modulo whole turns); each point's
            # link is checked against the imposed twist
            br, used = ring_twist_scan(model, twist_turns, scan_to, sol, steps)
            if used != steps:
                note(f"--steps {steps} gives twist steps of {abs(scan_to - twist_turns) / steps:.3g} turns, too coarse "
                     f"to follow the branch (at most {MAX_RING_TWIST_STEP_TURNS:g}): the scan used {used} steps")
            summary["scan_steps"] = used
            bif = br.events_of("bifurcation")
            summary["bifurcation_twist_turns"] = bif[0].parameter if bif else None
            summary["scan"] = br.summary()
            summary["scan_completed"] = br.completed
    files = _write_outputs(sol, out, "ring", f"dnarod rod ring --twist-turns {twist_turns} --a-over-c {a_over_c}")
    summary["files"] = files
    summary["elapsed_s"] = time.perf_counter() - t0
    io.write_json(json_path or out / "summary.json", summary)
    console.print(f"ring Tw = {twist_turns:g}: E = {summary['energy_kT']:.6g} kT "
                  f"(exact {summary['energy_exact_kT']:.6g}), stable = {summary['stable']}")
    if sterics:
        w = summary["writhed"]
        console.print(f"writhed branch: fold at Lk = {w['fold_link_turns']:.5g}, lobes touch at Lk = "
                      f"{w['first_contact_link_turns']}, last Lk = {w['rows'][-1]['link_turns']:.5g} "
                      f"(Wr = {w['rows'][-1]['writhe_turns']:.4g}); {w['message']}")
    elif scan_to is not None:
        console.print(f"bifurcation at Tw = {summary['bifurcation_twist_turns']} "
                      f"(sqrt(3) A/C = {summary['michell_twist_turns']:.6g})")


_WRITHED_KEYS = ("link_turns", "energy_kT", "total_energy_kT", "twist_turns", "writhe_turns", "link_error_turns",
                 "twist_torque_pN_nm", "d_min_nm", "penetration_nm", "contacts", "shape_change_nm",
                 "energy_change_kT", "stiffness_pN_per_nm4")


def _writhed_ring(model: Any, link_stop: float, nodes: int, out: Path, line_from: float) -> dict[str, Any]:
    """``rod ring --sterics``: the writhed branch with contact (uniform mesh, then past ``line_from`` on
    contact-adapted meshes), its hard-limit sequence at the last point, files and figure."""
    from dnarod.sterics.ring import ring_stiffness_sequence, writhed_ring_branch
    from dnarod.sterics.ring_line import contact_line_branch

    line = link_stop > line_from
    br = writhed_ring_branch(model, line_from if line else link_stop, nodes=nodes, max_steps=400, max_step=0.6)
    points, kinds, message, completed = list(br.points), ["uniform"] * len(br.points), br.message, br.completed
    if line and completed:
        more, message = contact_line_branch(br.points[-1], link_stop, step_turns=0.05)
        points += more
        kinds += ["adapted"] * len(more)
        completed = more[-1].link_turns >= link_stop - 1e-9
    rows = [{**{k: r[k] for k in _WRITHED_KEYS if k in r}, "mesh": kind, "nodes": pt.solution.nodes}
            for pt, kind, r in zip(points, kinds, (pt.row() for pt in points))]
    first = br.first_contact()
    i_c = br.points.index(first) if first else len(br.points)
    res: dict[str, Any] = {"michell_link_turns": br.michell_link_turns, "completed": completed,
                           "message": message, "nodes": nodes, "line_from_link_turns": line_from if line else None,
                           "fold_link_turns": max(r["link_turns"] for r in rows[:i_c]),
                           "first_contact_link_turns": first.link_turns if first else None,
                           "rows": rows}
    if rows[-1]["contacts"]:
        try:
            res["stiffness_sequence"] = [{k: r[k] for k in _WRITHED_KEYS if k in r}
                                         for r in ring_stiffness_sequence(points[-1])]
        except ConvergenceError as exc:     # the branch stands; the hard limit of this contact is reported open
            res["stiffness_sequence_error"] = str(exc)
            note(f"the hard-limit sequence at the last point failed: {exc}")
    res["files"] = _write_outputs(points[-1].solution, out, "ring_writhed",
                                  f"dnarod rod ring --sterics --scan-to {link_stop}")
    res["files"]["branch_png"] = _branch_figure(model, br.michell_link_turns, points, rows, out)
    return res


def _branch_figure(model: Any, pc: float, points: list, rows: list[dict[str, Any]], out: Path) -> str:
    """ring_writhed_branch.png: energy (and the circle's), Tw and Wr, the contact force and line length against
    Lk; the shapes at four links (projected on their two widest principal axes, contacts marked)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lk = np.array([r["link_turns"] for r in rows])
    kT = model.kT
    fig, ax = plt.subplots(2, 4, figsize=(16, 7.5))
    lc = np.linspace(min(lk.min(), pc) - 0.02, max(lk.max(), pc) + 0.02, 80)
    ax[0, 0].plot(lc, [ring_energy_pN_nm(model, x) / kT for x in lc], "k--", lw=1, label="circle")
    ax[0, 0].plot(lk, [r["total_energy_kT"] for r in rows], "C0.-", ms=3, label="writhed branch")
    ax[0, 0].axvline(pc, color="grey", lw=0.8)
    ax[0, 0].set(xlabel="Lk (turns)", ylabel="energy, elastic + contact (kT)", title="energy")
    ax[0, 0].legend()
    ax[0, 1].plot(lk, [r["writhe_turns"] for r in rows], "C1.-", ms=3, label="Wr")
    ax[0, 1].plot(lk, [r["twist_turns"] for r in rows], "C2.-", ms=3, label="Tw")
    ax[0, 1].set(xlabel="Lk (turns)", ylabel="turns", title="Lk = Tw + Wr")
    ax[0, 1].legend()
    ax[0, 2].plot(lk, [sum(c["force_sum_pN"] for c in r["contacts"]) for r in rows], "C3.-", ms=3)
    ax[0, 2].set(xlabel="Lk (turns)", ylabel="total contact force (pN)", title="self-contact (k = 1e3 pN/nm^4)")
    ax[0, 3].plot(lk, [sum(c["line_length_nm"] for c in r["contacts"]) for r in rows], "C4.-", ms=3)
    ax[0, 3].plot(lk, [len(r["contacts"]) for r in rows], "k:", lw=1, label="number of contacts")
    ax[0, 3].set(xlabel="Lk (turns)", ylabel="contact line length (nm)", title="contact set")
    ax[0, 3].legend()
    touching = [i for i, r in enumerate(rows) if r["contacts"]]
    picks = sorted({0, touching[0] if touching else 0, (len(rows) - 1 + (touching[0] if touching else 0)) // 2,
                    len(rows) - 1})
    for a, i in zip(ax[1], picks[-4:] if len(picks) >= 4 else picks + picks[-1:] * (4 - len(picks))):
        sol = points[i].solution
        r = sol.r_nm - sol.r_nm.mean(axis=0)
        _, _, vt = np.linalg.svd(r, full_matrices=False)
        xy = r @ vt[:2].T
        a.plot(xy[:, 0], xy[:, 1], "C0-", lw=2.5, alpha=0.8)
        for c in rows[i]["contacts"]:
            for key in ("s1_range_nm", "s2_range_nm"):
                lo, hi = c[key]
                L = sol.s_nm[-1]
                sel = np.abs((sol.s_nm - 0.5 * (lo + hi) + L / 2) % L - L / 2) <= 0.5 * (hi - lo) + 0.5
                a.plot(xy[sel, 0], xy[sel, 1], "C3.", ms=3)
        a.set_aspect("equal")
        a.set(title=f"Lk = {rows[i]['link_turns']:.3f}, Wr = {rows[i]['writhe_turns']:.3f}", xlabel="nm")
    fig.tight_layout()
    png = out / "ring_writhed_branch.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return str(png)


# --- solve ------------------------------------------------------------------------------------------
ELECTROSTATICS_KEYS = {"ionic_strength_mM", "charge_model", "charge_e_per_nm", "cutoff_debye", "exclude_nm",
                       "charge_spacing_nm", "steps", "method"}


def build_electrostatics(tab: dict[str, Any] | None, temperature_K: float) -> DebyeHuckel | None:
    """DebyeHuckel from the [electrostatics] table (None without one or without ionic_strength_mM)."""
    if not tab:
        return None
    bad = set(tab) - ELECTROSTATICS_KEYS
    if bad:
        raise ValueError(f"unknown [electrostatics] keys {sorted(bad)}; valid: {sorted(ELECTROSTATICS_KEYS)}")
    if tab.get("ionic_strength_mM") is None:
        if set(tab) - {"steps", "method", "charge_spacing_nm"}:
            raise ValueError("[electrostatics] needs ionic_strength_mM (mM, > 0)")
        return None
    I = float(tab["ionic_strength_mM"])
    if not I > 0:
        # I = 0 would be an unscreened Coulomb rod (lambda_D infinite): not a Debye-length continuation target
        raise ValueError(f"ionic_strength_mM must be > 0 mM, got {I:g}")
    kw = {k: tab[k] for k in ("charge_model", "charge_e_per_nm", "cutoff_debye", "exclude_nm") if k in tab}
    return DebyeHuckel(I, temperature_K=temperature_K, **kw)


def electrostatic_stage(cfg: dict[str, Any]) -> tuple[LoadStage | None, DebyeHuckel | None]:
    """The Debye-Hueckel load of a config as a :class:`dnarod.rod.config.LoadStage`, and the DebyeHuckel
    (both None without electrostatics): switched on by continuation in lambda_D / lambda_D(target), 0 -> 1."""
    etab = cfg.get("electrostatics") or {}
    dh = build_electrostatics(etab, build_model(cfg.get("model", {})).temperature_K)
    if dh is None:
        return None, None
    # the charge grid's spacing (nm; "nodes" for charges at the collocation nodes)
    sp = etab.get("charge_spacing_nm", "default")
    kw = {} if sp == "default" else {"charge_spacing_nm": None if sp == "nodes" else float(sp)}
    # natural continuation: the Debye fraction is a monotonic, fold-free parameter for salt
    stage = LoadStage(lambda prob: ionic_strength_family(prob, dh, **kw), method=etab.get("method", "natural"),
                      steps=etab.get("steps", 4))
    return stage, dh


@app.command("solve")
def solve_cmd(
    config: Path = typer.Argument(..., help=escape("TOML file: [model], [initial], [bc], [[continuation]], [solver], "
                                                   "[electrostatics], [sterics].")),
    out: Path = typer.Option(Path("results/rod"), "--out", help="Output directory (HDF5, CSV, PDB, PNG)."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON summary (default OUT/summary.json)."),
    ionic_strength_mM: float | None = typer.Option(
        None, "--ionic-strength-mM", help="Screened (Debye-Hueckel) self-interaction at this ionic strength (mM); "
                                          "overrides [electrostatics] ionic_strength_mM. Default: none."),
    charge_model: str | None = typer.Option(
        None, "--charge-model", help="DNA charge: manning (default, 1/xi of the bare charge), bare, stigter "
                                     "(Stigter 1977 effective charge, salt dependent) or user (charge_e_per_nm "
                                     "in [electrostatics])."),
    sterics: bool = typer.Option(False, "--sterics", help="Last stage: steric self-contact (docs/sterics.md); "
                                                           "the [sterics] table sets obstacles and stiffnesses."),
) -> None:
    """A general rod problem with a continuation schedule (see docs/rod_cli.md for the file format)."""
    t0 = time.perf_counter()
    with user_errors():
        cfg = validate_config(read_config(config), str(config))
        if ionic_strength_mM is not None or charge_model is not None:
            etab = dict(cfg.get("electrostatics") or {})
            if ionic_strength_mM is not None:
                etab["ionic_strength_mM"] = ionic_strength_mM
            if charge_model is not None:
                etab["charge_model"] = charge_model
                if etab.get("ionic_strength_mM") is None:
                    raise ValueError("--charge-model needs --ionic-strength-mM (or [electrostatics] "
                                     "ionic_strength_mM)")
            cfg = {**cfg, "electrostatics": etab}
        load, dh = electrostatic_stage(cfg)
        if cfg.get("sterics") is not None:
            from dnarod.sterics.config import sterics_from_table

            sterics_from_table(cfg["sterics"], config.parent)      # bad keys fail before the solve
        try:
            sol, report = run_config(cfg, progress=lambda k, p: console.print(f"stage {k}: {p} done"), load=load)
        except (ConvergenceError, RuntimeError) as exc:
            fail(str(exc))
        # --sterics, or a [sterics] table (enabled = false turns it off): a last stage after the schedule
        stab = cfg.get("sterics")
        sterics = sterics or (stab is not None and bool(stab.get("enabled", True)))
        if sterics:
            from dnarod.sterics import contact_report, load_energies_kT, solve_with_sterics, with_sterics
            from dnarod.sterics.config import sterics_from_table

            load, ks = sterics_from_table({**(stab or {}), "enabled": True}, config.parent,
                                          sol.problem.model.length_nm if sol.problem.closed else None)
            try:
                sol = solve_with_sterics(with_sterics(sol.problem, load), sol, ks)[-1]
            except (ConvergenceError, RuntimeError) as exc:
                fail(str(exc))
    s = sol.summary()
    summary = {k: s[k] for k in ("energy_kT", "energy_bend_kT", "energy_twist_kT", "twist_turns", "writhe_turns",
                                 "link_turns", "stable", "end_force_pN", "end_torque_pN_nm")}
    summary.update({"energy_external_kT": s.get("energy_external_kT", 0.0), "lowest_eigenvalue": s["lowest_eigenvalue"],
                    "newton_iterations": report["newton_iterations"], "mesh_nodes": sol.nodes,
                    "stages": report["stages"], "bending_split": report["bending_split"]})
    el = None if dh is None else {"ionic_strength_mM": dh.ionic_strength_mM, "debye_length_nm": dh.debye_length_nm,
                                  "charge_model": dh.charge_model, "line_charge_e_per_nm": dh.line_charge}
    summary.update({"energy_electrostatic_kT": s["energy_electrostatic_kT"], "energy_elastic_kT": s["energy_elastic_kT"],
                    "debye_length_nm": None if el is None else el["debye_length_nm"],
                    "ionic_strength_mM": None if el is None else el["ionic_strength_mM"],
                    "charge_model": None if el is None else el["charge_model"],
                    "line_charge_e_per_nm": None if el is None else el["line_charge_e_per_nm"]})
    if sterics:
        c, le = contact_report(sol), load_energies_kT(sol)
        summary.update({k: c[k] for k in ("d_min_nm", "contacts", "protein_clearance_nm", "contact_energy_kT")})
        summary["energy_electrostatic_kT"] = le["electrostatic"]
    summary["files"] = _write_outputs(sol, out, "solution", f"dnarod rod solve {config}")
    summary["elapsed_s"] = time.perf_counter() - t0
    io.write_json(json_path or out / "summary.json", summary)
    console.print(f"E = {summary['energy_kT']:.6g} kT, Lk = {summary['link_turns']:.4f}, stable = {summary['stable']}")


# Brownian dynamics of the rod (issue 12) lives in its own module
from dnarod.cli.rodbd import register_rod_bd  # noqa: E402

register_rod_bd(app)

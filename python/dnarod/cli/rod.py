"""``dnarod rod``: Kirchhoff rod equilibria (the twisted ring, general problems from a TOML file)."""

from __future__ import annotations

import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import typer

from dnarod.cli._common import console, fail, user_errors

app = typer.Typer(help="Kirchhoff rod equilibria: quaternion BVP, continuation, stability, topology.",
                  no_args_is_help=True)


def _write_outputs(sol: Any, out: Path, stem: str, command: str) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dnarod.io import atomic_path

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
) -> None:
    """The closed, twisted isotropic ring: exact energy check, stability and the Michell-Zajac instability."""
    from dnarod import io
    from dnarod.bvp import solve
    from dnarod.bvp.continuation import continuation, ring_twist
    from dnarod.bvp.stability import stability
    from dnarod.rod import dna_model, ring_energy_pN_nm, ring_problem, ring_state

    t0 = time.perf_counter()
    with user_errors():
        if steps < 1:
            raise ValueError(f"--steps must be >= 1, got {steps}")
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
        if scan_to is not None:
            if scan_to == twist_turns:
                raise ValueError("--scan-to must differ from --twist-turns")
            # an odd number of steps keeps the nodes off sqrt(3) A/C for the usual symmetric ranges
            br = continuation(ring_twist(model), twist_turns, scan_to, sol, method="natural",
                              step=abs(scan_to - twist_turns) / steps)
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
    if scan_to is not None:
        console.print(f"bifurcation at Tw = {summary['bifurcation_twist_turns']} "
                      f"(sqrt(3) A/C = {summary['michell_twist_turns']:.6g})")


# --- solve ------------------------------------------------------------------------------------------
def _frame(tab: dict[str, Any], prefix: str) -> np.ndarray:
    """A frame from ``<prefix>_q = [w, x, y, z]`` or ``<prefix>_d1`` and ``<prefix>_d3`` (lab vectors)."""
    from dnarod.geometry import quat_from_matrix

    if f"{prefix}_q" in tab:
        return np.asarray(tab[f"{prefix}_q"], dtype=float)
    if f"{prefix}_d1" in tab and f"{prefix}_d3" in tab:
        d1 = np.asarray(tab[f"{prefix}_d1"], dtype=float)
        d3 = np.asarray(tab[f"{prefix}_d3"], dtype=float)
        d3 = d3 / np.linalg.norm(d3)
        d1 = d1 - np.dot(d1, d3) * d3
        if np.linalg.norm(d1) < 1e-12:
            raise ValueError(f"{prefix}_d1 must not be parallel to {prefix}_d3")
        d1 /= np.linalg.norm(d1)
        return quat_from_matrix(np.stack([d1, np.cross(d3, d1), d3], axis=1))
    raise ValueError(f"[bc] needs {prefix}_q = [w, x, y, z] or {prefix}_d1 and {prefix}_d3")


def build_model(tab: dict[str, Any]):
    """RodModel from the [model] table of a config (see docs/rod_cli.md)."""
    from dnarod.rod import RodModel
    from dnarod.rod.model import split_bending_rigidity
    from dnarod.units import (DEFAULT_TEMPERATURE_K, DNA_PERSISTENCE_LENGTH_NM, DNA_TWIST_PERSISTENCE_LENGTH_NM,
                              kT_pN_nm)

    known = {"length_nm", "temperature_K", "persistence_length_nm", "twist_persistence_length_nm", "A_over_C",
             "anisotropy", "A1_pN_nm2", "A2_pN_nm2", "C_pN_nm2", "kappa1_0_per_nm", "kappa2_0_per_nm",
             "omega_0_per_nm", "mean"}
    bad = set(tab) - known
    if bad:
        raise ValueError(f"unknown [model] keys {sorted(bad)}; valid: {sorted(known)}")
    if "length_nm" not in tab:
        raise ValueError("[model] needs length_nm")
    T = float(tab.get("temperature_K", DEFAULT_TEMPERATURE_K))
    kT = kT_pN_nm(T)
    A = kT * float(tab.get("persistence_length_nm", DNA_PERSISTENCE_LENGTH_NM))
    C = kT * float(tab.get("twist_persistence_length_nm", DNA_TWIST_PERSISTENCE_LENGTH_NM))
    if "A_over_C" in tab:
        C = A / float(tab["A_over_C"])
    A1, A2 = split_bending_rigidity(A, float(tab.get("anisotropy", 1.0)), tab.get("mean", "harmonic"))

    def prof(key: str, default: float) -> Any:
        v = tab.get(key, default)
        if isinstance(v, dict):
            return (np.asarray(v["s_nm"], dtype=float), np.asarray(v["values"], dtype=float))
        return float(v)

    return RodModel(length_nm=float(tab["length_nm"]), A1=prof("A1_pN_nm2", A1), A2=prof("A2_pN_nm2", A2),
                    C=prof("C_pN_nm2", C), kappa1_0=prof("kappa1_0_per_nm", 0.0),
                    kappa2_0=prof("kappa2_0_per_nm", 0.0), omega_0=prof("omega_0_per_nm", 0.0), temperature_K=T)


ELECTROSTATICS_KEYS = {"ionic_strength_mM", "charge_model", "charge_e_per_nm", "cutoff_debye", "exclude_nm",
                       "charge_spacing_nm", "steps", "method"}


def build_electrostatics(tab: dict[str, Any] | None, temperature_K: float):
    """DebyeHuckel from the [electrostatics] table (None without one or without ionic_strength_mM)."""
    from dnarod.electrostatics import DebyeHuckel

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


def run_config(cfg: dict[str, Any], progress: Any = None) -> tuple[Any, dict[str, Any]]:
    """Run a rod config: initial state, then the continuation schedule. Returns (solution, report).

    With an ``[electrostatics]`` table, the Debye-Hueckel load is switched on by continuation in
    lambda_D / lambda_D(target) from 0 to 1: at the stage ``parameter = "electrostatics"`` of the schedule, or
    after the last stage when the schedule has none (on a closed ring too: its exclusion is periodic).
    """
    from dnarod.bvp import SolverOptions, solve
    from dnarod.bvp.continuation import continuation, model_parameter, move_end, twist_end
    from dnarod.bvp.stability import stability
    from dnarod.rod import BoundaryConditions, ClampedEnd, ring_problem, ring_state

    model = build_model(cfg.get("model", {}))
    opts = SolverOptions(**cfg.get("solver", {}))
    init = cfg.get("initial", {"type": "ring"})
    kind = init.get("type", "ring")
    if kind == "ring":
        tw = float(init.get("twist_turns", 0.0))
        # the exact ring needs a uniform isotropic rod without intrinsic curvature: start there and let the
        # schedule bring in the anisotropy ("anisotropy") and the curvature ("intrinsic_curvature_scale", 0 -> 1)
        s_tab = np.linspace(0.0, model.length_nm, 65)
        Bt = model.rigidities(s_tab)
        Abar = float(np.mean(0.5 * (Bt[0] + Bt[1])))
        iso = model.replace(A1=Abar, A2=Abar, C=float(np.mean(Bt[2])), kappa1_0=0.0, kappa2_0=0.0,
                            omega_0=float(np.mean(model.intrinsic_strains(s_tab)[2])))
        problem = ring_problem(iso, tw)
        sol = solve(problem, lambda s: ring_state(iso, tw, s), opts)
    else:
        # a straight rod between clamps at distance L is singular (its tension is undetermined and any
        # approach of the ends buckles it): the exact ring is the only start offered
        raise ValueError(f"[initial] type must be 'ring', got {kind!r}")
    report: dict[str, Any] = {"stages": [], "newton_iterations": sol.diagnostics.get("newton_iterations", 0),
                              "bending_split": cfg.get("model", {}).get("mean", "harmonic")}
    etab = cfg.get("electrostatics") or {}
    dh = build_electrostatics(etab, model.temperature_K)
    schedule = list(cfg.get("continuation", []))
    if dh is not None and not any(st.get("parameter") == "electrostatics" for st in schedule):
        schedule.append({"parameter": "electrostatics"})
    report["electrostatics"] = None if dh is None else {
        "ionic_strength_mM": dh.ionic_strength_mM, "debye_length_nm": dh.debye_length_nm,
        "charge_model": dh.charge_model, "line_charge_e_per_nm": dh.line_charge,
        "charge_e_per_nm": dh.charge_e_per_nm}
    for k, stage in enumerate(schedule):
        par = stage.get("parameter")
        method = stage.get("method", "arclength")
        steps = int(stage.get("steps", 10))
        prob = sol.problem
        if par == "electrostatics":
            from dnarod.rod.electrostatics import ionic_strength_family

            if dh is None:
                raise ValueError("an electrostatics stage needs [electrostatics] ionic_strength_mM "
                                 "(or --ionic-strength-mM)")
            # natural continuation: the Debye fraction is a monotonic, fold-free parameter for salt
            method = stage.get("method", etab.get("method", "natural"))
            steps = int(stage.get("steps", etab.get("steps", 4)))
            # the charge grid's spacing (nm; "nodes" for charges at the collocation nodes)
            sp = etab.get("charge_spacing_nm", "default")
            kw = {} if sp == "default" else {"charge_spacing_nm": None if sp == "nodes" else float(sp)}
            fam, a, b = ionic_strength_family(prob, dh, **kw), 0.0, 1.0
        elif par == "move_end":
            bc = cfg.get("bc")
            if bc is None:
                raise ValueError("a move_end stage needs a [bc] table with the target boundary conditions")
            start = ClampedEnd(bc.get("start_r_nm", prob.bc.start.r_nm.tolist()),
                               _frame(bc, "start") if ("start_q" in bc or "start_d1" in bc) else prob.bc.start.q)
            target = BoundaryConditions(start, ClampedEnd(bc["end_r_nm"], _frame(bc, "end")))
            fam, a, b = move_end(prob, target), 0.0, 1.0
        elif par == "twist_end":
            fam, a, b = twist_end(prob), 0.0, float(stage.get("turns", 1.0))
        else:
            fam = model_parameter(prob, par, mean=cfg.get("model", {}).get("mean", "harmonic"))
            cur = {"A_over_C": lambda: 0.5 * (float(prob.model.A1) + float(prob.model.A2)) / float(prob.model.C),
                   "anisotropy": lambda: float(prob.model.A1) / float(prob.model.A2),
                   "intrinsic_curvature_scale": lambda: 0.0}.get(par, lambda: float(getattr(prob.model, par)))
            a, b = float(stage.get("from", cur())), float(stage["to"])
            if par == "intrinsic_curvature_scale":
                # scale the configured model's intrinsic curvature by p (0: the ring's straight reference)
                fam = model_parameter(prob.with_model(kappa1_0=model.kappa1_0, kappa2_0=model.kappa2_0), par)
        if a == b:
            continue
        br = continuation(fam, a, b, sol, method=method, step=abs(b - a) / steps, stability=False, options=opts)
        if not br.completed:
            raise RuntimeError(f"continuation stage {k} ({par}) stopped: {br.message}")
        sol = br.last
        its = sum(int(pt.solution.diagnostics.get("newton_iterations") or 0) for pt in br.points[1:])
        report["newton_iterations"] += its
        report["stages"].append({"parameter": par, "from": a, "to": b, "points": len(br.points),
                                 "folds": [e.parameter for e in br.events_of("fold")],
                                 "newton_iterations": its})
        if progress:
            progress(k, par)
    stability(sol)
    return sol, report


@app.command("solve")
def solve_cmd(
    config: Path = typer.Argument(..., help="TOML file: [model], [initial], [bc], [[continuation]], [solver], "
                                            "[electrostatics]."),
    out: Path = typer.Option(Path("results/rod"), "--out", help="Output directory (HDF5, CSV, PDB, PNG)."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON summary (default OUT/summary.json)."),
    ionic_strength_mM: float | None = typer.Option(
        None, "--ionic-strength-mM", help="Screened (Debye-Hueckel) self-interaction at this ionic strength (mM); "
                                          "overrides [electrostatics] ionic_strength_mM. Default: none."),
    charge_model: str | None = typer.Option(
        None, "--charge-model", help="DNA charge: manning (default, 1/xi of the bare charge), bare, stigter "
                                     "(Stigter 1977 effective charge, salt dependent) or user (charge_e_per_nm "
                                     "in [electrostatics])."),
) -> None:
    """A general rod problem with a continuation schedule (see docs/rod_cli.md for the file format)."""
    from dnarod import io
    from dnarod.bvp import ConvergenceError

    t0 = time.perf_counter()
    try:
        cfg = tomllib.loads(config.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        fail(f"cannot read {config}: {exc}")
    with user_errors():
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
        try:
            sol, report = run_config(cfg, progress=lambda k, p: console.print(f"stage {k}: {p} done"))
        except (ConvergenceError, RuntimeError) as exc:
            fail(str(exc))
    s = sol.summary()
    summary = {k: s[k] for k in ("energy_kT", "energy_bend_kT", "energy_twist_kT", "twist_turns", "writhe_turns",
                                 "link_turns", "stable", "end_force_pN", "end_torque_pN_nm")}
    summary.update({"energy_external_kT": s.get("energy_external_kT", 0.0), "lowest_eigenvalue": s["lowest_eigenvalue"],
                    "newton_iterations": report["newton_iterations"], "mesh_nodes": sol.nodes,
                    "stages": report["stages"], "bending_split": report["bending_split"]})
    el = report.get("electrostatics")
    summary.update({"energy_electrostatic_kT": s["energy_electrostatic_kT"], "energy_elastic_kT": s["energy_elastic_kT"],
                    "debye_length_nm": None if el is None else el["debye_length_nm"],
                    "ionic_strength_mM": None if el is None else el["ionic_strength_mM"],
                    "charge_model": None if el is None else el["charge_model"],
                    "line_charge_e_per_nm": None if el is None else el["line_charge_e_per_nm"]})
    summary["files"] = _write_outputs(sol, out, "solution", f"dnarod rod solve {config}")
    summary["elapsed_s"] = time.perf_counter() - t0
    io.write_json(json_path or out / "summary.json", summary)
    console.print(f"E = {summary['energy_kT']:.6g} kT, Lk = {summary['link_turns']:.4f}, stable = {summary['stable']}")

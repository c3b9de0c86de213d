"""``dnarod lac build``: the MD hand-off of a lac loop (issue 17; docs/md.md). Needs OpenMM (``dnarod[md]``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer

from dnarod.cli._common import console, fail, user_errors


def lac_build_cmd(
    loop: str = typer.Option("U", "--loop", help="U (underwound) or O (overwound)."),
    protein: Path = typer.Option(..., "--protein", help="Structure with the repressor and both bound operators "
                                 "(the LacA model; GPL, not shipped), in the frame of the lac end frames."),
    do_relax: bool = typer.Option(False, "--relax", help="Restrained energy minimisation (OpenMM, CPU)."),
    solvent: str = typer.Option("vacuum", "--solvent", help="vacuum (reaction field beyond the cutoff; default, "
                                "fast) or obc2 (generalised Born, ~25x slower on the CPU)."),
    cutoff_nm: float = typer.Option(1.0, "--cutoff-nm", help="Nonbonded cutoff, nm."),
    restraint_k: float = typer.Option(1000.0, "--restraint-k", help="Base-pair centre restraint, kJ/mol/nm^2."),
    max_iterations: int = typer.Option(0, "--max-iterations", help="Minimiser iterations (0: to convergence)."),
    threads: int | None = typer.Option(None, "--threads", help="OpenMM CPU threads."),
    md_ps: float = typer.Option(0.0, "--md-ps", help="Short restrained Langevin MD after the minimisation, ps "
                                "(implies --relax; 2-fs steps, 298.15 K)."),
    md_seed: int = typer.Option(1, "--md-seed", help="Seed of the MD velocities and noise."),
    outlook_ps: float = typer.Option(0.0, "--outlook-ps", help="One outlook iteration: the clamped complex with the "
                                     "rod's loads run for this many ps, end frames re-fitted, rod re-solved."),
    cap: bool = typer.Option(False, "--cap", help="Loop with the CAP mimic, and CAP (from --cap-pdb) placed on its "
                             "site."),
    cap_pdb: Path | None = typer.Option(None, "--cap-pdb", help="With --cap: the 1CGP entry (protein + DNA)."),
    loads: str | None = typer.Option(None, "--loads", help="End loads on the protein: bvp (zero temperature, default)"
                                     " or thermal (Brownian-rod means: from --loads-json, else a `lac bd` run here)."),
    loads_json: Path | None = typer.Option(None, "--loads-json", help="A `dnarod lac bd --json` summary of the same "
                                           "loop (implies --loads thermal)."),
    bd_duration_us: float = typer.Option(0.1, "--bd-duration-us", help="--loads thermal without --loads-json: "
                                         "thermal time per trajectory, us."),
    segment_bp: int = typer.Option(2, "--segment-bp", help="--loads thermal: base pairs per Brownian-rod segment."),
    bd_trajectories: int = typer.Option(4, "--bd-trajectories", help="--loads thermal: independent trajectories."),
    bd_burn_in_ns: float = typer.Option(20.0, "--bd-burn-in-ns", help="--loads thermal: dropped start (ns)."),
    bd_relax_ns: float = typer.Option(100.0, "--bd-relax-ns", help="--loads thermal: noise-off relaxation (ns)."),
    bd_seed: int = typer.Option(0, "--bd-seed", help="--loads thermal: seed of the Brownian rod."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON summary file."),
    out: Path = typer.Option(Path("lac_complex"), "--out", help="Output directory."),
) -> None:
    """Join the all-atom loop to the repressor-bound operators, optionally relax it, and write the complex
    (PDB, mmCIF), its OpenMM System and run script, and the clamped system carrying the rod's end loads."""
    from dnarod.md.system import openmm_available

    if not openmm_available():
        fail("dnarod lac build needs OpenMM: pip install 'dnarod[md]'")
    from dnarod.lac import solve_loop
    from dnarod.md.build import build_complex

    if cap and cap_pdb is None:
        fail("--cap needs --cap-pdb FILE (the 1CGP entry, e.g. ../shared/reference/structures/1cgp.pdb)")
    bd = BdOptions(bd_duration_us, segment_bp, bd_trajectories, bd_burn_in_ns, bd_relax_ns, bd_seed, threads)
    with user_errors():
        source = loads_choice(loads, loads_json, loop=loop)
        if source == "thermal" and cap:
            fail("--loads thermal: the Brownian rod has no CAP mimic (uniform rods only); use --loads bvp with --cap")
        sol, _ = solve_loop(loop, cap=cap, progress=lambda m: console.print(m))
        end_loads = resolve_loads(sol, source, loads_json, bd, loop=loop)
        rep = build_complex(sol, protein, out, do_relax=do_relax, solvent=solvent, restraint_k=restraint_k,
                            cutoff_nm=cutoff_nm, max_iterations=max_iterations, threads=threads, md_ps=md_ps,
                            md_seed=md_seed, cap_pdb=cap_pdb if cap else None, outlook_ps=outlook_ps,
                            loads=end_loads, json_path=json_path)
    report_build(rep, out, json_path)


@dataclass(frozen=True)
class BdOptions:
    """The Brownian-rod run of ``--loads thermal`` without ``--loads-json``."""

    duration_us: float
    segment_bp: int
    trajectories: int
    burn_in_ns: float
    relax_ns: float
    seed: int
    threads: int | None


def loads_choice(loads: str | None, loads_json: Path | None, loop: str | None = None) -> str:
    """``bvp`` or ``thermal`` from ``--loads`` / ``--loads-json``; a JSON is read and checked here (keys, loop)
    so that a wrong file is refused before anything is solved."""
    from dnarod.md.thermal import LOADS_SOURCES, read_lac_bd_summary

    if loads is not None and loads not in LOADS_SOURCES:
        fail(f"--loads {loads!r}: must be one of {', '.join(LOADS_SOURCES)}")
    if loads_json is not None:
        if loads == "bvp":
            fail("--loads-json gives thermal loads: leave out --loads bvp (or say --loads thermal)")
        read_lac_bd_summary(loads_json, loop)
        return "thermal"
    return loads or "bvp"


def resolve_loads(sol: Any, source: str, loads_json: Path | None, bd: BdOptions, loop: str | None = None) -> Any:
    """The :class:`dnarod.md.thermal.EndLoads` of the build (None: the BVP's, the default of build_complex)."""
    from dnarod.md.thermal import thermal_loads, thermal_loads_from_json

    if source == "bvp":
        return None
    if loads_json is not None:
        ld = thermal_loads_from_json(loads_json, sol, loop=loop)
    else:
        console.print(f"thermal loads: Brownian rod, {bd.trajectories} x {bd.duration_us:g} us, {bd.segment_bp}-bp "
                      "segments")
        try:
            ld = thermal_loads(sol, segment_bp=bd.segment_bp, duration_us=bd.duration_us, burn_in_ns=bd.burn_in_ns,
                               relax_ns=bd.relax_ns, trajectories=bd.trajectories, seed=bd.seed,
                               threads=bd.threads or 0, loop=loop, progress=console.print)
        except RuntimeError as exc:  # the explicit integrator's own diagnostics (instability)
            fail(str(exc))
    for k, name in enumerate(("start", "end")):
        f, e, z = ld.force_pN[k], ld.force_stderr_pN[k], ld.bvp_force_pN[k]
        console.print(f"thermal load {name}: F = " + ", ".join(f"{a:.2f}±{b:.2f}" for a, b in zip(f, e))
                      + " pN (BVP: " + ", ".join(f"{a:.2f}" for a in z) + ")")
    return ld


def report_build(rep: dict, out: Path, json_path: Path | None) -> None:
    """Print the summary of :func:`dnarod.md.build.build_complex` (also for ``dnarod structure build``)."""
    console.print(f"{rep['atoms']} atoms; O3'-P max {rep['o3p_bond_max_A']}; clashes {rep['clashes']}; "
                  f"backbone torsion outliers {_outliers(rep['backbone_torsion_outliers'])}; files in {out}")
    console.print(f"loads on the protein: {rep.get('loads_source', 'bvp')}")
    if rep.get("relaxed"):
        console.print(f"minimised: {rep['iterations']} iterations, {rep['minimise_s']:.1f} s wall, "
                      f"{rep['minimise_cpu_s']:.1f} s CPU, {rep['threads']} threads")
    if "cap" in rep:
        c = rep["cap"]
        console.print(f"CAP placed: {c['pairs_fitted']} pairs fitted, rmsd {c['fit_rmsd_A']:.2f} A; loop atoms "
                      f"within 2.2 A of CAP {c['clashes_with_loop']}, other atoms {c['clashes_with_rest']}")
    if "md" in rep:
        m = rep["md"]
        console.print(f"MD: {m['ps']} ps ({m['steps']} steps) in {m['md_s']:.1f} s, "
                      f"mean T {m['mean_temperature_K']:.1f} K; "
                      f"after: O3'-P {m['after']['o3p_bond_min_A']:.3f}-{m['after']['o3p_bond_max_A']:.3f} A, "
                      f"clashes {m['after']['clashes']}")
    if "outlook" in rep:
        o = rep["outlook"]
        moves = "; ".join(f"{e['pair']} {e['shift_A']:.2f} A {e['rotation_deg']:.2f} deg" for e in o["ends"])
        console.print(f"outlook iteration ({o['md']['ps']} ps loaded): ends moved {moves}; loop energy "
                      f"{o['energy_kT']['before']:.2f} -> {o['energy_kT']['after']:.2f} kT; force change "
                      f"{', '.join(f'{x:.2f}' for x in o['end_forces_pN']['force_change_pN'])} pN")
    if json_path is not None:
        console.print(f"wrote {json_path}")


def _outliers(v: dict) -> str:
    if "before" in v:
        return f"{v['before']['outliers']} -> {v['after']['outliers']}"
    return str(v["outliers"])

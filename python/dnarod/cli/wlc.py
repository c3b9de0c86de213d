"""``dnarod wlc``: worm-like chain statistics."""

from __future__ import annotations

from pathlib import Path

import typer

from dnarod.cli._common import console, fail, float_list, progress_bar, user_errors

app = typer.Typer(help="Discrete worm-like chain: equilibrium statistics (and, later, dynamics).",
                  no_args_is_help=True)


@app.command("equilibrium")
def equilibrium_cmd(
    length_lp: list[str] = typer.Option(["1,2,3,4,5,6"], "--length-lp",
                                        help="Chain length(s) l / l_p; repeat or comma-separate."),
    lp_nm: float = typer.Option(50.0, "--lp-nm", help="Persistence length l_p in nm."),
    segment_nm: float = typer.Option(10.0, "--segment-nm", help="Segment length b in nm (must divide l)."),
    samples: int = typer.Option(1_000_000, "--samples", help="Chains (direct, split) or records (pivot) per length."),
    method: str = typer.Option("split", "--method", help="direct | pivot | split (split: exact rare-event P(R<a))."),
    a_reac_nm: list[str] = typer.Option(["5,10"], "--a-reac-nm", help="Reaction radius/radii a in nm."),
    excluded_volume_nm: float = typer.Option(0.0, "--excluded-volume-nm",
                                             help="Hard-core segment diameter in nm (pivot only; 0 = phantom)."),
    law: str = typer.Option("quadratic", "--law", help="Joint energy: quadratic (eq. 4.2) | kratky-porod."),
    stiffness: float | None = typer.Option(None, "--stiffness",
                                           help="Joint stiffness g in kT (default: corrected so <cos> = exp(-b/l_p))."),
    bins: int = typer.Option(100, "--bins", help="Histogram bins of R/l."),
    seed: int = typer.Option(0, "--seed", help="Random seed (same seed, same result for any --threads)."),
    threads: int = typer.Option(0, "--threads", help="Worker threads (0 = all cores)."),
    out: Path = typer.Option(Path("results/wlc"), "--out", help="Output directory (CSV, HDF5, PNG)."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON summary file (default OUT/summary.json)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """P(R/l; l), P(R < a), J factor and moments for each chain length; writes Figure 5a."""
    from dnarod import io, plot
    from dnarod.wlc import DiscreteWLC, equilibrium

    lengths = float_list("--length-lp", length_lp)
    radii = float_list("--a-reac-nm", a_reac_nm)
    if not lengths:
        fail("--length-lp needs at least one value")
    results = []
    with user_errors(), progress_bar(progress) as task:
        chains = [DiscreteWLC(L * lp_nm, segment_nm, lp_nm, law, stiffness) for L in lengths]
        for ch in chains:
            cb = task(f"l/l_p = {ch.length_lp:g} ({method})", 1)
            results.append(equilibrium(ch, method, samples, radii_nm=radii, seed=seed, threads=threads,
                                       bins=bins, excluded_volume_nm=excluded_volume_nm, progress=cb))
    files = io.save_equilibrium(results, out)
    summary = [r.summary() for r in results]
    jpath = json_path or out / "summary.json"
    io.write_json(jpath, summary)
    inset = None
    if len(results) > 1:
        inset = {a: {"length_lp": [r.chain.length_lp for r in results],
                     "value": [r.p_within[a].value for r in results],
                     "stderr": [r.p_within[a].stderr for r in results]} for a in sorted(results[0].p_within)}
    dens = [{"length_lp": r.chain.length_lp, "bin_edges": r.bin_edges, "density": r.density,
             "density_stderr": r.density_stderr} for r in results]
    png = plot.figure_5a(dens, inset, out / "figure5a.png",
                         title=f"Discrete WLC (l_p = {lp_nm:g} nm, b = {segment_nm:g} nm, {method})")
    for r in results:
        pw = ", ".join(f"P(R<{a:g})={e.value:.3g}±{e.stderr:.2g}" for a, e in r.p_within.items())
        console.print(f"l/l_p={r.chain.length_lp:g}  N={r.chain.n_segments}  <R^2>={r.r2_nm2.value:.5g}±"
                      f"{r.r2_nm2.stderr:.2g} nm^2  {pw}  ({r.elapsed_s:.2f} s)")
    console.print(f"wrote {jpath}, {files['csv']}, {files['hdf5']}, {png}")

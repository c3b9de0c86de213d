"""``dnarod wlc``: worm-like chain statistics.

The commands parse options, call :mod:`dnarod.wlc` (energies: :mod:`dnarod.wlc.energies`), print and write.
The package modules are imported inside the commands: every ``dnarod`` invocation imports this module, and
``dnarod --help`` or ``dnarod rod ...`` should not pay for SciPy, the samplers and matplotlib.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import typer

from dnarod.cli import options as opt
from dnarod.cli._common import console, fail, float_list, note, progress_bar, user_errors
from dnarod.units import DEFAULT_TEMPERATURE_K, DEFAULT_VISCOSITY_MPA_S, DNA_PERSISTENCE_LENGTH_NM

if TYPE_CHECKING:
    from dnarod.electrostatics import DebyeHuckel

app = typer.Typer(help="Discrete worm-like chain: equilibrium statistics, Brownian dynamics, loop closure.",
                  no_args_is_help=True)


_PivotIonicStrengthMM = opt.ionic_strength_option(
    "Screened segment-segment electrostatics at this ionic strength (mM; --method pivot only).")
_EquilibriumOut = opt.out_option("Output directory (CSV, HDF5, PNG).")
_EquilibriumJson = opt.json_option("summary.json")


@app.command("equilibrium")
def equilibrium_cmd(
    length_lp: list[str] = typer.Option(["1,2,3,4,5,6"], "--length-lp",
                                        help="Chain length(s) l / l_p; repeat or comma-separate."),
    lp_nm: opt.LpNm = DNA_PERSISTENCE_LENGTH_NM,
    segment_nm: opt.SegmentNm = 10.0,
    samples: int = typer.Option(1_000_000, "--samples", help="Chains (direct, split) or records (pivot) per length."),
    method: str = typer.Option("split", "--method", help="direct | pivot | split (split: exact rare-event P(R<a))."),
    a_reac_nm: list[str] = typer.Option(["5,10"], "--a-reac-nm", help="Reaction radius/radii a in nm."),
    excluded_volume_nm: float = typer.Option(0.0, "--excluded-volume-nm",
                                             help="Hard-core segment diameter in nm (pivot only; 0 = phantom)."),
    law: opt.Law = "quadratic",
    stiffness: opt.Stiffness = None,
    ionic_strength_mM: _PivotIonicStrengthMM = None,
    charge_model: opt.ChargeModel = "manning",
    charge_e_per_nm: opt.ChargeEPerNm = None,
    bins: int = typer.Option(100, "--bins", help="Histogram bins of R/l."),
    seed: int = typer.Option(0, "--seed", help="Random seed (same seed, same result for any --threads)."),
    threads: opt.Threads = 0,
    out: _EquilibriumOut = Path("results/wlc"),
    json_path: _EquilibriumJson = None,
    progress: opt.Progress = True,
) -> None:
    """P(R/l; l), P(R < a), J factor and moments for each chain length; writes Figure 5a."""
    from dnarod import io, plot
    from dnarod.wlc import DiscreteWLC, equilibrium
    from dnarod.wlc.energies import reweighted_energies

    lengths = float_list("--length-lp", length_lp)
    radii = float_list("--a-reac-nm", a_reac_nm, unit="nm")
    results = []
    with user_errors(), progress_bar(progress) as task:
        chains = [opt.check_chain(DiscreteWLC(L * lp_nm, segment_nm, lp_nm, law, stiffness)) for L in lengths]
        dh = opt.electrostatics(ionic_strength_mM, charge_model, charge_e_per_nm, DEFAULT_TEMPERATURE_K)
        for ch in chains:
            cb = task(f"l/l_p = {ch.length_lp:g} ({method})", 1)
            results.append(equilibrium(ch, method, samples, radii_nm=radii, seed=seed, threads=threads,
                                       bins=bins, excluded_volume_nm=excluded_volume_nm, electrostatics=dh,
                                       progress=cb))
    files = io.save_equilibrium(results, out)
    summary = [r.summary() for r in results]
    if dh is not None:
        with user_errors():
            for row, r in zip(summary, results):
                row.update(reweighted_energies(r.chain, dh, seed=seed, threads=threads).summary())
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


_Hydrodynamics = typer.Option("none", "--hydrodynamics", help="none (freely draining, default) | rpy "
                              "(Rotne-Prager-Yamakawa hydrodynamic interactions; Ermak-McCammon scheme).")
_HydroRadius = typer.Option(None, "--hydro-radius-nm", help="RPY bead radius in nm (default: the straight chain "
                            "has the cylinder's diffusion coefficient).")
_Noise = typer.Option("auto", "--noise", help="RPY correlated noise: auto | cholesky | lanczos.")


def _bead_rod_model(length_lp: float, lp_nm: float, segment_nm: float, law: str, stiffness: float | None,
                    temperature_K: float, viscosity: float, dt_ns: float | None, scheme: str, metric: bool,
                    dh: DebyeHuckel | None, hydrodynamics: str = "none", hydro_radius_nm: float | None = None,
                    noise: str = "auto"):
    """The bead-rod BD model of a chain of ``length_lp`` persistence lengths, from the command's options."""
    from dnarod.wlc import DiscreteWLC
    from dnarod.wlc.bd import BeadRodModel

    chain = opt.check_chain(DiscreteWLC(length_lp * lp_nm, segment_nm, lp_nm, law, stiffness))
    # --scheme's default names the freely draining scheme; with RPY the model picks Ermak-McCammon
    sch = None if hydrodynamics == "rpy" and scheme == "leimkuhler-matthews" else scheme
    return BeadRodModel(chain, temperature_K, viscosity, dt_ns=dt_ns, scheme=sch, metric=metric, electrostatics=dh,
                        hydrodynamics=hydrodynamics, hydro_radius_nm=hydro_radius_nm, noise_method=noise)


_BdJson = opt.json_option("bd_summary.json")


@app.command("bd")
def bd_cmd(
    length_lp: float = typer.Option(3.0, "--length-lp", help="Chain length l / l_p."),
    lp_nm: opt.LpNm = DNA_PERSISTENCE_LENGTH_NM,
    segment_nm: opt.SegmentNm = 10.0,
    law: opt.Law = "quadratic",
    stiffness: opt.Stiffness = None,
    dt_ns: opt.DtNs = None,
    duration_us: float = typer.Option(100.0, "--duration-us", help="Simulated time per trajectory in us."),
    trajectories: int = typer.Option(4, "--trajectories", help="Independent trajectories (run in parallel)."),
    record_ns: float | None = typer.Option(None, "--record-ns", help="Sampling interval in ns (default 10)."),
    scheme: opt.Scheme = "leimkuhler-matthews",
    metric: bool = typer.Option(True, "--metric/--no-metric", help="Fixman metric pseudo-force (flexible ensemble)."),
    temperature_K: opt.TemperatureK = DEFAULT_TEMPERATURE_K,
    viscosity: opt.ViscosityMPaS = DEFAULT_VISCOSITY_MPA_S,
    ionic_strength_mM: opt.IonicStrengthMM = None,
    charge_model: opt.ChargeModel = "manning",
    charge_e_per_nm: opt.ChargeEPerNm = None,
    hydrodynamics: str = _Hydrodynamics,
    hydro_radius_nm: float | None = _HydroRadius,
    noise: str = _Noise,
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    threads: opt.Threads = 0,
    trajectory: Path | None = typer.Option(None, "--trajectory", help="Write every trajectory as H5MD (HDF5) here "
                                           "(particle groups chain, chain_1, ...)."),
    snapshot: Path | None = typer.Option(None, "--snapshot", help="Write the last frame of trajectory 0 (.pdb or .xyz)."),
    out: opt.OutDir = Path("results/wlc_bd"),
    json_path: _BdJson = None,
    progress: opt.Progress = True,
) -> None:
    """Equilibrium Brownian dynamics of the bead-rod chain: time averages against the exact values."""
    from dnarod import io
    from dnarod.wlc.bd import IntegrationError, simulate
    from dnarod.wlc.energies import trajectory_energies

    keep = trajectory is not None or snapshot is not None
    with user_errors(), progress_bar(progress) as task:
        dh = opt.electrostatics(ionic_strength_mM, charge_model, charge_e_per_nm, temperature_K)
        model = _bead_rod_model(length_lp, lp_nm, segment_nm, law, stiffness, temperature_K, viscosity, dt_ns, scheme,
                                metric, dh, hydrodynamics, hydro_radius_nm, noise)
        # the frames give the time-averaged energies of an electrostatic run
        keep = keep or dh is not None
        try:
            res = simulate(model, duration_us, n_trajectories=trajectories, record_ns=record_ns, seed=seed,
                           threads=threads, keep_positions=keep, chunk_us=max(duration_us / 50, 1e-3),
                           progress=task(f"BD l/l_p={length_lp:g}", 1))
        except IntegrationError as exc:
            fail(str(exc))
    summary = res.summary()
    # the run is made of whole steps and whole records: say when that changed what was asked for
    if record_ns is not None and abs(res.record_ns - record_ns) > 1e-9 * record_ns:
        note(f"--record-ns {record_ns:g} is not a whole number of --dt-ns {model.dt:g} steps: records every "
             f"{res.record_ns:g} ns")
    if abs(res.duration_us - duration_us) > 1e-9 * duration_us:
        note(f"--duration-us {duration_us:g} is not a whole number of records: the run is {res.duration_us:g} us")
    if dh is not None:
        summary.update(trajectory_energies(model.chain, dh, res.positions_nm, threads).summary())
    jpath = json_path or out / "bd_summary.json"
    io.write_json(jpath, summary)
    io.write_hdf5(out / "bd_timeseries.h5", {"timeseries": {"r_nm": res.r_nm, "mean_cos": res.mean_cos,
                                                             "com_nm": res.com_nm, "record_ns": res.record_ns}},
                  attrs={"format": "dnarod-bd-timeseries-1"})
    if keep:
        assert res.positions_nm is not None
        frames = res.positions_nm[0]
        t = res.record_ns * np.arange(1, len(frames) + 1)
        if trajectory is not None:
            n = model.chain.n_segments
            io.write_h5md(trajectory, res.positions_nm, t, np.round(t / model.dt).astype(np.int64),
                          bonds=np.stack([np.arange(n), np.arange(1, n + 1)], axis=1))
        if snapshot is not None:
            if snapshot.suffix.lower() == ".xyz":
                io.write_xyz(snapshot, frames[-1], comment=f"dnarod bead-rod chain t = {t[-1]:g} ns")
            else:
                io.write_chain_pdb(snapshot, frames[-1])
    mc = model.chain.mean_cos_bend
    console.print(f"<cos theta> = {res.mean_cos_bend.value:.5f} ± {res.mean_cos_bend.stderr:.5f} (exact {mc:.5f}); "
                  f"D_com = {res.com_diffusion_nm2_per_ns.value:.5g} ± {res.com_diffusion_nm2_per_ns.stderr:.2g} "
                  f"(expected {model.com_diffusion_expected_nm2_per_ns:.5g}) nm^2/ns; max bond error "
                  f"{res.max_bond_rel_error:.1e}")
    console.print(f"wrote {jpath}")


LOOPING_METHODS = ("brute", "ffs")
_LoopingJson = opt.json_option("looping_summary.json")


@app.command("looping")
def looping_cmd(
    length_lp: list[str] = typer.Option(["1,2,3,4,5,6"], "--length-lp", help="Chain length(s) l / l_p."),
    a_reac_nm: list[str] = typer.Option(["5"], "--a-reac-nm", help="Reaction radius/radii in nm."),
    events: int = typer.Option(200, "--events", help="Trajectories (first passages) per length and radius; "
                               "with --method ffs, trials per interface."),
    method: str = typer.Option("brute", "--method", help="Estimator of the JSON and the figure: brute (first "
                               "passages) | ffs (forward flux sampling, for rare closures; mean only)."),
    replicas: int = typer.Option(4, "--replicas", help="--method ffs: independent FFS replicas; the error bar is "
                                 "their scatter (1: the binomial error of one run, too small)."),
    dt_ns: opt.DtNs = None,
    max_time_ms: float = typer.Option(1000.0, "--max-time-ms", help="Censoring time per trajectory in ms."),
    bridge: bool = typer.Option(True, "--bridge/--no-bridge", help="Count closures between steps by the "
                                "Brownian-bridge test (removes the sqrt(dt) detection bias)."),
    lp_nm: opt.LpNm = DNA_PERSISTENCE_LENGTH_NM,
    segment_nm: opt.SegmentNm = 10.0,
    law: opt.Law = "quadratic",
    scheme: opt.Scheme = "leimkuhler-matthews",
    temperature_K: opt.TemperatureK = DEFAULT_TEMPERATURE_K,
    viscosity: opt.ViscosityMPaS = DEFAULT_VISCOSITY_MPA_S,
    ionic_strength_mM: opt.IonicStrengthMM = None,
    charge_model: opt.ChargeModel = "manning",
    charge_e_per_nm: opt.ChargeEPerNm = None,
    theory: bool = typer.Option(True, "--theory/--no-theory", help="Also compute the SSS theory."),
    hydrodynamics: str = _Hydrodynamics,
    hydro_radius_nm: float | None = _HydroRadius,
    noise: str = _Noise,
    seed: int = typer.Option(0, "--seed", help="Random seed (same seed, same times on any machine)."),
    threads: opt.Threads = 0,
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler address to spread trajectories over."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run in OUT without repeating trajectories."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the results of an earlier run in OUT."),
    out: opt.OutDir = Path("results/wlc_looping"),
    json_path: _LoopingJson = None,
    progress: opt.Progress = True,
) -> None:
    """Loop-closure first-passage times tau_D against chain length (Figure 5b), with SSS theory."""
    from dnarod import io, plot
    from dnarod.wlc.bd import IntegrationError
    from dnarod.wlc.ffs import ffs_closure_time
    from dnarod.wlc.looping import first_passage, sss_theory

    if method not in LOOPING_METHODS:
        fail(f"method must be one of {', '.join(map(repr, LOOPING_METHODS))}; got {method!r}")
    lengths = float_list("--length-lp", length_lp)
    radii = float_list("--a-reac-nm", a_reac_nm, unit="nm")
    with user_errors():  # every length and radius checked before the first trajectory runs
        dh = opt.electrostatics(ionic_strength_mM, charge_model, charge_e_per_nm, temperature_K)
        models = [_bead_rod_model(L, lp_nm, segment_nm, law, None, temperature_K, viscosity, dt_ns, scheme, True, dh,
                                  hydrodynamics, hydro_radius_nm, noise) for L in lengths]
        for model in models:
            model.check_step()
            for a in radii:
                model.reaction_radius(a)
    client = None
    if scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            fail("--scheduler needs dask.distributed: pip install 'dnarod[distributed]'")
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as exc:
            fail(f"--scheduler {scheduler}: no Dask scheduler answered within 10 s ({type(exc).__name__}: "
                 f"{str(exc)[:120]})")
    rows, results = [], []
    try:
        with user_errors(), progress_bar(progress) as task:
            for L, model in zip(lengths, models):
                for a in radii:
                    f = out / f"first_passage_l{L:g}_a{a:g}.csv"
                    th = (sss_theory(model, a, seed=seed, threads=threads)
                          if theory and model.electrostatics is None else None)  # SSS uses the phantom P(R)
                    try:
                        if method == "ffs":
                            ffs = ffs_closure_time(model, a, trials=events, seed=seed, threads=threads, bridge=bridge,
                                                   replicas=replicas,
                                                   progress=task(f"FFS l/l_p={L:g} a={a:g} nm", 1))
                            ffs.extra["theory_sss_ms"] = th
                            io.write_json(out / f"ffs_l{L:g}_a{a:g}.json", ffs.details())
                            rows.append(ffs.summary())
                        else:
                            res = first_passage(model, a, events, max_time_ms=max_time_ms, seed=seed,
                                                threads=threads, output=f, resume=resume, client=client, bridge=bridge,
                                                progress=task(f"l/l_p={L:g} a={a:g} nm", events))
                            res.theory_sss_ms = th
                            results.append(res)
                            rows.append(res.summary())
                    except IntegrationError as exc:
                        fail(str(exc))
                    io.write_json(json_path or out / "looping_summary.json", rows)
    except KeyboardInterrupt:
        console.print("interrupted: finished trajectories are saved; rerun with --resume to continue")
        raise typer.Exit(130) from None
    finally:
        if client is not None:
            client.close()
    jpath = json_path or out / "looping_summary.json"
    io.write_hdf5(out / "first_passage.h5",
                  {f"l{r.model.chain.length_lp:g}_a{r.a_reac_nm:g}": {"time_ns": r.times_ns, "censored": r.censored,
                                                                     "dt_ns": r.model.dt, "seed": r.seed}
                   for r in results}, attrs={"format": "dnarod-first-passage-1"})
    png = plot.figure_5b(rows, out / "figure5b.png")
    for r in rows:
        if r["events"] == 0 and r["tau_std_ms"] is not None:
            console.print(f"l/l_p={r['length_lp']:g} a={r['a_reac_nm']:g} nm: no closure in {r['censored']} "
                          f"trajectories within --max-time-ms {max_time_ms:g}: tau_D is unknown (null in the JSON), "
                          "longer than the censoring time")
            continue
        def num(x: float | None, f: str) -> str:  # one closure has no spread: say so, not "nan"
            return "n/a" if x is None or x != x else format(x, f)

        extra = (f"sd {num(r['tau_std_ms'], '.3g')}, median {num(r['tau_median_ms'], '.3g')}, "
                 if r["tau_std_ms"] is not None else "FFS, ")
        console.print(f"l/l_p={r['length_lp']:g} a={r['a_reac_nm']:g} nm: tau_D = {num(r['tau_mean_ms'], '.4g')} ± "
                      f"{num(r['tau_stderr_ms'], '.2g')} ms ({extra}{r['events']} events, {r['censored']} censored)")
    console.print(f"wrote {jpath}, {png}")

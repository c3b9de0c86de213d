"""``dnarod wlc``: worm-like chain statistics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from dnarod.cli._common import console, fail, float_list, progress_bar, user_errors

app = typer.Typer(help="Discrete worm-like chain: equilibrium statistics, Brownian dynamics, loop closure.",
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
    ionic_strength_mM: float | None = typer.Option(None, "--ionic-strength-mM",
                                                   help="Screened electrostatics at this ionic strength (pivot only)."),
    charge_model: str = typer.Option("manning", "--charge-model", help="DNA charge: manning | bare | stigter | user (with --charge-e-per-nm)."),
    charge_e_per_nm: float | None = typer.Option(None, "--charge-e-per-nm",
                                                 help="Charge density (e/nm) for --charge-model user."),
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
        dh = _electrostatics(ionic_strength_mM, charge_model, charge_e_per_nm=charge_e_per_nm)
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
                row.update(_reweighted_energies(r.chain, dh, seed, threads))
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


def _electrostatics(ionic_strength_mM: float | None, charge_model: str, temperature_K: float = 298.15,
                    charge_e_per_nm: float | None = None):
    if ionic_strength_mM is None:
        if charge_model != "manning" or charge_e_per_nm is not None:
            raise ValueError("--charge-model/--charge-e-per-nm need --ionic-strength-mM (mM, >= 0)")
        return None
    from dnarod.electrostatics import DebyeHuckel

    return DebyeHuckel(ionic_strength_mM, temperature_K, charge_model, charge_e_per_nm)


def _energies(chain, dh, x: np.ndarray, threads: int) -> tuple[np.ndarray, np.ndarray]:
    """Bending and electrostatic energies (kT) of configurations x (n, N+1, 3)."""
    from dnarod import _core

    b = np.diff(x, axis=1)
    c = np.einsum("nik,nik->ni", b[:, 1:], b[:, :-1])
    s = np.linalg.norm(np.cross(b[:, 1:], b[:, :-1]), axis=2)
    bend = chain.joint_energy(np.arctan2(s, c)).sum(axis=1)
    args = dh.chain_kernel_args(chain.segment_nm)
    el = np.zeros(len(x)) if args is None else np.asarray(_core.chain_elec_energy(np.ascontiguousarray(x), args,
                                                                                  threads))
    return bend, el


def _electrostatic_row(dh, bend: float, bend_se: float | None, el: float, el_se: float | None, method: str) -> dict:
    return {"energy_elastic_kT": bend, "energy_elastic_stderr_kT": bend_se, "energy_electrostatic_kT": el,
            "energy_electrostatic_stderr_kT": el_se, "energy_method": method,
            "ionic_strength_mM": dh.ionic_strength_mM, "debye_length_nm": dh.debye_length_nm,
            "charge_model": dh.charge_model, "line_charge_e_per_nm": dh.line_charge}


def _reweighted_energies(chain, dh, seed: int, threads: int, n: int = 20000) -> dict:
    """Mean bending and electrostatic energies in the electrostatic ensemble (kT), for the pivot runs.

    The pivot sampler records only R and <cos theta>, so the means are estimated by reweighting n exact
    phantom chains (the direct sampler, streams independent of the MC run's) with exp(-E_elec): a second
    algorithm for the same ensemble. ``energy_effective_samples`` (Kish) says how well it is determined.
    """
    from dnarod.wlc.bd import initial_configurations

    x = initial_configurations(chain, np.arange(n, dtype=np.uint64) + np.uint64(10**9), seed=seed, threads=threads)
    bend, el = _energies(chain, dh, x, threads)
    w = np.exp(-(el - el.min()))
    w /= w.sum()

    def mean_se(v: np.ndarray) -> tuple[float, float]:
        m = float(np.sum(w * v))
        return m, float(np.sqrt(np.sum(w**2 * (v - m) ** 2)))

    (mb, sb), (me, se) = mean_se(bend), mean_se(el)
    row = _electrostatic_row(dh, mb, sb, me, se, f"reweighted phantom samples (n = {n})")
    row["energy_effective_samples"] = float(1.0 / np.sum(w**2))
    return row


def _trajectory_energies(model, res, threads: int) -> dict:
    """Time-averaged bending and electrostatic energies (kT) of the recorded BD frames; the standard error is
    that of the trajectory means (independent trajectories), None with a single trajectory."""
    pos = res.positions_nm                                    # (trajectories, records, N+1, 3)
    T, R = pos.shape[:2]
    bend, el = _energies(model.chain, model.electrostatics, pos.reshape(T * R, *pos.shape[2:]), threads)
    mb, me = bend.reshape(T, R).mean(axis=1), el.reshape(T, R).mean(axis=1)
    se = (lambda v: float(v.std(ddof=1) / np.sqrt(T)) if T > 1 else None)  # noqa: E731
    return _electrostatic_row(model.electrostatics, float(mb.mean()), se(mb), float(me.mean()), se(me),
                              f"BD time average ({T} trajectories x {R} records)")


def _model(length_lp: float, lp_nm: float, segment_nm: float, law: str, stiffness: float | None,
           temperature_K: float, viscosity: float, dt_ns: float | None, scheme: str, metric: bool,
           ionic_strength_mM: float | None = None, charge_model: str = "manning",
           charge_e_per_nm: float | None = None):
    from dnarod.wlc import DiscreteWLC
    from dnarod.wlc.bd import BeadRodModel

    chain = DiscreteWLC(length_lp * lp_nm, segment_nm, lp_nm, law, stiffness)
    return BeadRodModel(chain, temperature_K, viscosity, dt_ns=dt_ns, scheme=scheme, metric=metric,
                        electrostatics=_electrostatics(ionic_strength_mM, charge_model, temperature_K,
                                                       charge_e_per_nm))


@app.command("bd")
def bd_cmd(
    length_lp: float = typer.Option(3.0, "--length-lp", help="Chain length l / l_p."),
    lp_nm: float = typer.Option(50.0, "--lp-nm", help="Persistence length in nm."),
    segment_nm: float = typer.Option(10.0, "--segment-nm", help="Bond length b in nm."),
    law: str = typer.Option("quadratic", "--law", help="quadratic (eq. 4.2) | kratky-porod."),
    stiffness: float | None = typer.Option(None, "--stiffness", help="Joint stiffness g in kT (default: corrected)."),
    dt_ns: float | None = typer.Option(None, "--dt-ns", help="Time step in ns (default 1 ns x (b/10 nm)^2)."),
    duration_us: float = typer.Option(100.0, "--duration-us", help="Simulated time per trajectory in us."),
    trajectories: int = typer.Option(4, "--trajectories", help="Independent trajectories (run in parallel)."),
    record_ns: float | None = typer.Option(None, "--record-ns", help="Sampling interval in ns (default 10)."),
    scheme: str = typer.Option("leimkuhler-matthews", "--scheme", help="leimkuhler-matthews | midpoint (Hinch)."),
    metric: bool = typer.Option(True, "--metric/--no-metric", help="Fixman metric pseudo-force (flexible ensemble)."),
    temperature_K: float = typer.Option(298.15, "--temperature-K", help="Temperature in K."),
    viscosity: float = typer.Option(1.0, "--viscosity-mPa-s", help="Solvent viscosity in mPa s."),
    ionic_strength_mM: float | None = typer.Option(None, "--ionic-strength-mM",
                                                   help="Screened segment-segment electrostatics at this ionic strength."),
    charge_model: str = typer.Option("manning", "--charge-model", help="DNA charge: manning | bare | stigter | user (with --charge-e-per-nm)."),
    charge_e_per_nm: float | None = typer.Option(None, "--charge-e-per-nm",
                                                 help="Charge density (e/nm) for --charge-model user."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    threads: int = typer.Option(0, "--threads", help="Worker threads (0 = all cores)."),
    trajectory: Path | None = typer.Option(None, "--trajectory", help="Write trajectory 0 as H5MD (HDF5) here."),
    snapshot: Path | None = typer.Option(None, "--snapshot", help="Write the last frame of trajectory 0 (.pdb or .xyz)."),
    out: Path = typer.Option(Path("results/wlc_bd"), "--out", help="Output directory."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON summary (default OUT/bd_summary.json)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Equilibrium Brownian dynamics of the bead-rod chain: time averages against the exact values."""
    from dnarod import io
    from dnarod.wlc.bd import IntegrationError, simulate

    keep = trajectory is not None or snapshot is not None
    with user_errors(), progress_bar(progress) as task:
        model = _model(length_lp, lp_nm, segment_nm, law, stiffness, temperature_K, viscosity, dt_ns, scheme, metric,
                       ionic_strength_mM, charge_model, charge_e_per_nm)
        # the frames give the time-averaged energies of an electrostatic run
        keep = keep or model.electrostatics is not None
        try:
            res = simulate(model, duration_us, n_trajectories=trajectories, record_ns=record_ns, seed=seed,
                           threads=threads, keep_positions=keep, chunk_us=max(duration_us / 50, 1e-3),
                           progress=task(f"BD l/l_p={length_lp:g}", 1))
        except IntegrationError as exc:
            fail(str(exc))
    summary = res.summary()
    if model.electrostatics is not None:
        summary.update(_trajectory_energies(model, res, threads))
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
            io.write_h5md(trajectory, frames, t, np.round(t / model.dt).astype(np.int64),
                          bonds=np.stack([np.arange(n), np.arange(1, n + 1)], axis=1))
        if snapshot is not None:
            if snapshot.suffix.lower() == ".xyz":
                io.write_xyz(snapshot, frames[-1], comment=f"dnarod bead-rod chain t = {t[-1]:g} ns")
            else:
                io.write_chain_pdb(snapshot, frames[-1])
    mc = model.chain.mean_cos_bend
    console.print(f"<cos theta> = {res.mean_cos_bend.value:.5f} ± {res.mean_cos_bend.stderr:.5f} (exact {mc:.5f}); "
                  f"D_com = {res.com_diffusion_nm2_per_ns.value:.5g} ± {res.com_diffusion_nm2_per_ns.stderr:.2g} "
                  f"(exact {model.com_diffusion_expected_nm2_per_ns:.5g}) nm^2/ns; max bond error "
                  f"{res.max_bond_rel_error:.1e}")
    console.print(f"wrote {jpath}")


@app.command("looping")
def looping_cmd(
    length_lp: list[str] = typer.Option(["1,2,3,4,5,6"], "--length-lp", help="Chain length(s) l / l_p."),
    a_reac_nm: list[str] = typer.Option(["5"], "--a-reac-nm", help="Reaction radius/radii in nm."),
    events: int = typer.Option(200, "--events", help="Trajectories (first passages) per length and radius; "
                               "with --method ffs, trials per interface."),
    method: str = typer.Option("brute", "--method", help="brute (first passages) | ffs (forward flux sampling, "
                               "for rare closures; mean only)."),
    dt_ns: float | None = typer.Option(None, "--dt-ns", help="Time step in ns (default 1 ns x (b/10 nm)^2)."),
    max_time_ms: float = typer.Option(1000.0, "--max-time-ms", help="Censoring time per trajectory in ms."),
    bridge: bool = typer.Option(True, "--bridge/--no-bridge", help="Count closures between steps by the "
                                "Brownian-bridge test (removes the sqrt(dt) detection bias)."),
    lp_nm: float = typer.Option(50.0, "--lp-nm", help="Persistence length in nm."),
    segment_nm: float = typer.Option(10.0, "--segment-nm", help="Bond length b in nm."),
    law: str = typer.Option("quadratic", "--law", help="quadratic | kratky-porod."),
    scheme: str = typer.Option("leimkuhler-matthews", "--scheme", help="leimkuhler-matthews | midpoint."),
    temperature_K: float = typer.Option(298.15, "--temperature-K", help="Temperature in K."),
    viscosity: float = typer.Option(1.0, "--viscosity-mPa-s", help="Solvent viscosity in mPa s."),
    ionic_strength_mM: float | None = typer.Option(None, "--ionic-strength-mM",
                                                   help="Screened segment-segment electrostatics at this ionic strength."),
    charge_model: str = typer.Option("manning", "--charge-model", help="DNA charge: manning | bare | stigter | user (with --charge-e-per-nm)."),
    charge_e_per_nm: float | None = typer.Option(None, "--charge-e-per-nm",
                                                 help="Charge density (e/nm) for --charge-model user."),
    theory: bool = typer.Option(True, "--theory/--no-theory", help="Also compute the SSS theory."),
    seed: int = typer.Option(0, "--seed", help="Random seed (same seed, same times on any machine)."),
    threads: int = typer.Option(0, "--threads", help="Worker threads (0 = all cores)."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler address to spread trajectories over."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run in OUT without repeating trajectories."),
    out: Path = typer.Option(Path("results/wlc_looping"), "--out", help="Output directory."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON summary (default OUT/looping_summary.json)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Loop-closure first-passage times tau_D against chain length (Figure 5b), with SSS theory."""
    from dnarod import io, plot
    from dnarod.wlc.bd import IntegrationError
    from dnarod import _validate
    from dnarod.wlc.ffs import ffs_closure_time
    from dnarod.wlc.looping import first_passage, sss_theory

    with user_errors():
        _validate.choice("method", method, ("brute", "ffs"))
    lengths = float_list("--length-lp", length_lp)
    radii = float_list("--a-reac-nm", a_reac_nm)
    client = None
    if scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            fail("--scheduler needs dask.distributed: pip install 'dnarod[distributed]'")
        client = Client(scheduler)
    rows, results = [], []
    try:
        with user_errors(), progress_bar(progress) as task:
            for L in lengths:
                model = _model(L, lp_nm, segment_nm, law, None, temperature_K, viscosity, dt_ns, scheme, True,
                               ionic_strength_mM, charge_model, charge_e_per_nm)
                for a in radii:
                    f = out / f"first_passage_l{L:g}_a{a:g}.csv"
                    th = (sss_theory(model, a, seed=seed, threads=threads)
                          if theory and model.electrostatics is None else None)  # SSS uses the phantom P(R)
                    try:
                        if method == "ffs":
                            ffs = ffs_closure_time(model, a, trials=events, seed=seed, threads=threads, bridge=bridge,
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
        console.print("[yellow]interrupted[/]: finished trajectories are saved; rerun with --resume to continue")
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
        extra = (f"sd {r['tau_std_ms']:.3g}, median {r['tau_median_ms']:.3g}, " if r["tau_std_ms"] is not None else "FFS, ")
        console.print(f"l/l_p={r['length_lp']:g} a={r['a_reac_nm']:g} nm: tau_D = {r['tau_mean_ms']:.4g} ± "
                      f"{r['tau_stderr_ms']:.2g} ms ({extra}{r['events']} events, {r['censored']} censored)")
    console.print(f"wrote {jpath}, {png}")

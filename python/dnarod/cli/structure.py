"""``dnarod structure``: base-pair frames and step parameters of structures; all-atom DNA built on rod solutions."""

from __future__ import annotations

from pathlib import Path

import typer

from dnarod import io
from dnarod.cli._common import console, fail, user_errors
from dnarod.structure import pdbio, rebuild
from dnarod.structure.analysis import ends_report, frames_report
from dnarod.structure.frames import STEP_PARAMETER_NAMES

app = typer.Typer(help="DNA structures: base-pair frames, 3DNA step parameters, duplex ends, rebuilding on rods "
                       "(lengths in Angstrom, angles in degrees).", no_args_is_help=True)


@app.command("frames")
def frames_cmd(
    structure: Path = typer.Argument(..., help="PDB or mmCIF file."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON file: steps (A, deg), pair and mid-step frames."),
    out: Path | None = typer.Option(None, "--out", help="Directory for CSV tables (steps_<k>.csv, frames_<k>.csv)."),
    model: int = typer.Option(0, "--model", help="Model index (0 = first)."),
) -> None:
    """Base-pair frames (Olson et al. 2001) and the six step parameters of every duplex."""
    with user_errors():
        rep = frames_report(structure, model)
    for k, dup in enumerate(rep["duplexes"]):
        console.print(f"duplex {k}: {dup['n_bp']} bp, strand I {dup['sequence']}, "
                      f"bend between terminal pairs {dup['bend_angle_deg']:.1f} deg")
        if json_path is None and out is None:
            typer.echo(f"{'step':<28s}" + "".join(f"{n:>8s}" for n in STEP_PARAMETER_NAMES))
            for s in dup["steps"]:
                typer.echo(f"{s['step']:<28s}" + "".join(f"{s[n]:8.2f}" for n in STEP_PARAMETER_NAMES))
    if json_path is not None:
        io.write_json(json_path, rep)
        console.print(f"wrote {json_path}")
    if out is not None:
        for k, dup in enumerate(rep["duplexes"]):
            cols: dict[str, list] = {"step": [s["step"] for s in dup["steps"]]}
            cols.update({n: [s[n] for s in dup["steps"]] for n in STEP_PARAMETER_NAMES})
            io.write_csv(out / f"steps_{k}.csv", cols, "step parameters: shift, slide, rise in Angstrom; "
                                                       "tilt, roll, twist in degrees (3DNA convention)")
            fcols: dict[str, list] = {"bp": [p["bp"] for p in dup["pairs"]]}
            for key in ("r", "d1", "d2", "d3"):
                for c, axis in enumerate("xyz"):
                    fcols[f"{key}_{axis}"] = [p[key][c] for p in dup["pairs"]]
            io.write_csv(out / f"frames_{k}.csv", fcols, "base-pair frames (Olson et al. 2001): origin r in "
                                                         "Angstrom, axes d1 d2 d3 = x y z")
        console.print(f"wrote CSV tables to {out}")


@app.command("ends")
def ends_cmd(
    structure: Path = typer.Argument(..., help="PDB or mmCIF file."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON file with the end frames (and loop cases)."),
    model: int = typer.Option(0, "--model", help="Model index (0 = first)."),
) -> None:
    """Frames of the terminal base pairs of each duplex (d3 out of the duplex); with two duplexes, the four
    loop cases joining them (d3 out of the first, into the second), as the lac loop uses."""
    with user_errors():
        rep = ends_report(structure, model)
    for k, dup in enumerate(rep["duplexes"]):
        for key in ("first", "last"):
            e = dup["ends"][key]
            typer.echo(f"duplex {k} {key:<5s} {e['bp']:<12s} r = ({e['r'][0]:8.3f} {e['r'][1]:8.3f} {e['r'][2]:8.3f}) A"
                       f"  d3 = ({e['d3'][0]:7.4f} {e['d3'][1]:7.4f} {e['d3'][2]:7.4f})")
    for c in rep.get("cases", []):
        typer.echo(f"loop {c['start_bp']} -> {c['end_bp']}: end-to-end {c['end_to_end_distance']:.2f} A, "
                   f"angle(d3_0, d3_L) {c['angle_d3_0_d3_L_deg']:.1f} deg")
    if json_path is not None:
        io.write_json(json_path, rep)
        console.print(f"wrote {json_path}")


def _read_sequence(value: str) -> str:
    p = Path(value)
    if p.is_file():
        lines = [ln.strip() for ln in p.read_text().splitlines() if ln.strip() and not ln.startswith((">", "#"))]
        return "".join(lines)
    return value


@app.command("build")
def build_cmd(
    solution: Path = typer.Argument(..., help="Rod solution HDF5 file (group 'solution': s_nm, r_nm, d1, d2, d3)."),
    sequence: str | None = typer.Option(None, "--sequence", help="Strand-I sequence (ACGT) or a file holding it "
                                        "(FASTA ok). Needed without --protein; with it, the new pairs' sequence."),
    out: Path = typer.Option(Path("loop.pdb"), "--out", help="Output PDB file."),
    coarse: bool = typer.Option(False, "--coarse", help="One pseudo-atom per base pair instead of all atoms."),
    axes: bool = typer.Option(False, "--axes", help="With --coarse: add the frame axes as pseudo-atoms."),
    rise_tolerance: float = typer.Option(0.05, "--rise-tolerance",
                                         help="Allowed relative deviation of rod length/(N-1) from the B-DNA rise."),
    json_path: Path | None = typer.Option(None, "--json", help="JSON report (O3'-P distances, rise used)."),
    join: Path | None = typer.Option(None, "--join", help="Structure (e.g. protein with bound DNA) to write together "
                                                          "with the built DNA; the rod must be in its coordinates."),
    keep_ends: bool = typer.Option(False, "--keep-ends", help="With --join: keep the rod's first and last pair "
                                                              "(default: drop them, they are the segments' end pairs)."),
    protein: Path | None = typer.Option(None, "--protein", help="MD hand-off (needs OpenMM, dnarod[md]): join the "
                                        "loop to the two bound duplexes of this structure as continuous strands, "
                                        "write the complex, its OpenMM System and the clamped system with the rod's "
                                        "loads into --out (a directory); docs/md.md."),
    do_relax: bool = typer.Option(False, "--relax", help="With --protein: restrained minimisation (OpenMM, CPU)."),
    md_ps: float = typer.Option(0.0, "--md-ps", help="With --protein: short restrained Langevin MD, ps "
                                "(implies --relax)."),
    threads: int | None = typer.Option(None, "--threads", help="With --protein: OpenMM CPU threads."),
    loads: str | None = typer.Option(None, "--loads", help="With --protein: end loads on the protein, bvp (default) "
                                     "or thermal (Brownian-rod means: --loads-json, else a run here); docs/md.md."),
    loads_json: Path | None = typer.Option(None, "--loads-json", help="With --protein: a `lac bd` summary of this rod."),
    bd_duration_us: float = typer.Option(0.1, "--bd-duration-us", help="--loads thermal: us per trajectory."),
    segment_bp: int = typer.Option(2, "--segment-bp", help="--loads thermal: base pairs per Brownian-rod segment."),
    bd_trajectories: int = typer.Option(4, "--bd-trajectories", help="--loads thermal: trajectories."),
    bd_burn_in_ns: float = typer.Option(20.0, "--bd-burn-in-ns", help="--loads thermal: dropped start (ns)."),
    bd_relax_ns: float = typer.Option(100.0, "--bd-relax-ns", help="--loads thermal: noise-off relaxation (ns)."),
    bd_seed: int = typer.Option(0, "--bd-seed", help="--loads thermal: seed."),
) -> None:
    """Build a coarse or all-atom B-DNA model on a rod solution (base pairs every rise with the rod's twist);
    with --protein, the MD-ready complex of the loop and the structure that clamps it."""
    if protein is not None:
        from dnarod.cli.md import BdOptions

        bd = BdOptions(bd_duration_us, segment_bp, bd_trajectories, bd_burn_in_ns, bd_relax_ns, bd_seed, threads)
        _build_complex(solution, protein, sequence, out, do_relax, md_ps, threads, json_path, (loads, loads_json, bd))
        return
    if loads is not None or loads_json is not None:
        fail("--loads / --loads-json go with --protein (the MD hand-off)")
    if sequence is None:
        fail("--sequence is needed (without --protein)")
    with user_errors():
        seq = _read_sequence(sequence)
        sol = pdbio.read_rod_solution(solution)
        bp = rebuild.frames_on_rod(sol["s_nm"], sol["r_nm"], sol["d1"], sol["d2"], sol["d3"], seq,
                                   rise_tolerance=rise_tolerance, omega_per_nm=sol.get("omega_per_nm"),
                                   closed=sol["closed"])
        if coarse:
            if join is not None:
                fail("--join builds all-atom DNA; leave out --coarse")
            report = rebuild.write_coarse_pdb(out, bp, seq, axes=axes)
        elif join is not None:
            report = rebuild.join_to_structure(out, join, bp, trim_ends=not keep_ends)
        else:
            report = rebuild.write_atomic_pdb(out, bp, seq)
    console.print(f"wrote {out}: {len(seq)} bp, rise {bp.rise_nm * 10:.3f} A")
    if not coarse:
        st = report["o3p_distance"]
        console.print(f"O3'-P distances: min {st['min']:.3f}  mean {st['mean']:.3f}  max {st['max']:.3f} A "
                      f"({st['n']} links; ideal bond 1.6 A)")
    for j in report.get("junctions", []):
        console.print(f"junction {j['built']} - {j['structure']}: {j['distance_A']:.2f} A")
    if json_path is not None:
        io.write_json(json_path, report)
        console.print(f"wrote {json_path}")


def _build_complex(solution: Path, protein: Path, sequence: str | None, out: Path, do_relax: bool, md_ps: float,
                   threads: int | None, json_path: Path | None, load_opts: tuple) -> None:
    from dnarod.md.system import openmm_available

    if not openmm_available():
        fail("dnarod structure build --protein needs OpenMM: pip install 'dnarod[md]'")
    from dnarod.cli.md import loads_choice, report_build, resolve_loads
    from dnarod.md.build import build_complex
    from dnarod.rod.solution import RodSolution

    if out.suffix == ".pdb":
        fail(f"--out must be a directory with --protein, got {out}")
    with user_errors():
        source = loads_choice(load_opts[0], load_opts[1])
        if not solution.is_file():
            raise ValueError(f"rod solution file {str(solution)!r} does not exist")
        sol = RodSolution.load_hdf5(solution)
        seq = _read_sequence(sequence) if sequence else None
        end_loads = resolve_loads(sol, source, load_opts[1], load_opts[2])
        rep = build_complex(sol, protein, out, sequence=seq, do_relax=do_relax, md_ps=md_ps, threads=threads,
                            loads=end_loads, json_path=json_path)
    report_build(rep, out, json_path)

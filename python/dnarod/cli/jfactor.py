"""``dnarod jfactor``: J factors of DNA rings with position, tangent and twist (issue 13).

The command parses options, calls :func:`dnarod.jfactor.api.ring_j`, prints a table and writes JSON (and a
figure of J vs length). Package modules are imported inside the command so that ``dnarod --help`` stays cheap.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from dnarod.cli import options as opt
from dnarod.cli._common import console, user_errors

app = typer.Typer(help="J factors (effective concentrations, mol/L) of ring closure with orientation and twist.",
                  no_args_is_help=True)

_RingOut = opt.out_option("Output directory (ring_j.json, ring_j.png).")
_RingJson = opt.json_option("ring_j.json")


@app.command("ring")
def ring_cmd(
    length_bp: str = typer.Option("150:600:50", "--length-bp", help="Lengths (bp): start:stop[:step] or a comma list."),
    constraint: str = typer.Option("frame", "--constraint", help="position | tangent | frame"),
    method: list[str] = typer.Option(["harmonic"], "--method", help="harmonic | mc | anharmonic (harmonic x "
                              "the importance-sampled anharmonic factor); repeat for several."),
    anisotropy: float = typer.Option(1.0, "--anisotropy", help="A1 / A2 (harmonic mean kept at kT l_p)."),
    samples: int = typer.Option(50_000, "--samples", help="MC: half chains per batch."),
    batches: int = typer.Option(8, "--batches", help="MC: independent batches (batch-means error)."),
    seed: int = typer.Option(0, "--seed", help="MC and anharmonic: random seed."),
    is_samples: int = typer.Option(1000, "--is-samples", help="anharmonic: Gaussian draws per Lk class."),
    sequence: Path | None = typer.Option(None, "--sequence", help="File with the ring sequence (ACGT; a ring of "
                                         "n bp takes the first n bases, Olson 1998 step geometry)."),
    out: _RingOut = Path("results/jfactor"),
    json_path: _RingJson = None,
    plot: bool = typer.Option(True, "--plot/--no-plot", help="Write the figure of J vs length."),
) -> None:
    """Ring-closure J (mol/L) vs length; rows with length_bp, constraint, method, j_M, j_stderr_M,
    energy_min_kT, lk_classes."""
    from dnarod import io
    from dnarod.jfactor.api import parse_int_range, ring_j

    rows = []
    with user_errors():
        lengths = parse_int_range("--length-bp", length_bp)
        seq = None if sequence is None else "".join(sequence.read_text().split()).upper()
        for m in method:
            rows += ring_j(lengths, constraint, m, anisotropy=anisotropy, samples=samples, batches=batches,
                           seed=seed, sequence=seq, is_samples=is_samples)
    for r in rows:
        console.print(f"{r['length_bp']:5d} bp  {r['method']:8s} {r['constraint']:8s} J = {r['j_M']:.4g} "
                      f"+- {r['j_stderr_M']:.2g} M  ({r['seconds']:.2f} s)")
    out.mkdir(parents=True, exist_ok=True)
    path = io.write_json(json_path or out / "ring_j.json", rows)
    console.print(f"wrote {path}")
    if plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4))
        for m in sorted({r["method"] for r in rows}):
            sel = [r for r in rows if r["method"] == m]
            ax.errorbar([r["length_bp"] for r in sel], [r["j_M"] for r in sel],
                        yerr=[r["j_stderr_M"] for r in sel], marker=None if m == "harmonic" else "o", ms=3, label=m)
        ax.set_yscale("log")
        ax.set_xlabel("length (bp)")
        ax.set_ylabel(f"J ({constraint}) (M)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "ring_j.png", dpi=150)
        plt.close(fig)


_LacOut = opt.out_option("Output directory (lac_j.json, lac_j.png).")
_LacJson = opt.json_option("lac_j.json")


def lac_jfactor_cmd(
    spacing: str = typer.Option("60:120", "--spacing", help="Operator centre-to-centre spacings (bp): "
                                "start:stop[:step] or a comma list."),
    case: int | None = typer.Option(None, "--case", help="LacA end case 0..3 (default: all four summed)."),
    anisotropy: float = typer.Option(1.0, "--anisotropy", help="A1 / A2 (harmonic mean kept at kT l_p)."),
    cap: bool = typer.Option(False, "--cap/--no-cap", help="CAP bound in the loop (1CGP kinks, stiffened)."),
    method: str = typer.Option("harmonic", "--method", help="harmonic | anharmonic (x the importance-sampled "
                               "anharmonic factor) | mc (tilted split-chain MC)."),
    samples: int | None = typer.Option(None, "--samples", help="anharmonic: Gaussian draws per class (500); mc: "
                                       "half chains per batch (20000)."),
    batches: int = typer.Option(6, "--batches", help="mc: independent batches (batch-means error)."),
    seed: int = typer.Option(0, "--seed", help="anharmonic and mc: random seed."),
    sequence: Path | None = typer.Option(None, "--sequence", help="File with the loop sequence (ACGT) from the "
                                         "first operator's terminal base pair."),
    out: _LacOut = Path("results/lac_jfactor"),
    json_path: _LacJson = None,
    plot: bool = typer.Option(True, "--plot/--no-plot", help="Write the figure of J and -ln J vs spacing."),
) -> None:
    """J (mol/L) of the lac repressor loop vs operator spacing, summed over end cases and U/O classes (harmonic,
    anharmonic-corrected or tilted MC); rows with spacing_bp, j_M, j_stderr_M, free_energy_kT, energy_min_kT and
    per-class energies and weights."""
    from dnarod import io
    from dnarod.jfactor.api import parse_int_range
    from dnarod.jfactor.lacloop import lac_j

    with user_errors():
        spacings = parse_int_range("--spacing", spacing)
        seq = None if sequence is None else "".join(sequence.read_text().split()).upper()
        rows = lac_j(spacings, case=case, anisotropy=anisotropy, cap=cap, sequence=seq,
                     progress=lambda m: console.print(m), method=method, samples=samples, batches=batches,
                     seed=seed)
    out.mkdir(parents=True, exist_ok=True)
    path = io.write_json(json_path or out / "lac_j.json", rows)
    console.print(f"wrote {path}")
    if plot:
        console.print(f"wrote {lac_j_figure(rows, out / 'lac_j.png')}")


def lac_j_figure(rows: list[dict[str, Any]], path: Path) -> Path:
    """J (log scale) and -ln(J / 1 M) vs operator spacing; each class's own -ln(J_class / 1 M) marked U (down
    triangles) or O (up triangles), coloured by end case."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = [r["spacing_bp"] for r in rows]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.5, 6), sharex=True)
    method = rows[0].get("method", "harmonic") if rows else "harmonic"
    a1.errorbar(s, [r["j_M"] for r in rows], yerr=[r.get("j_stderr_M", 0.0) for r in rows], fmt="k.-", lw=1.5,
                ms=4, label=f"J, all classes ({method})")
    a1.set_yscale("log")
    a1.set_ylabel("J (M)")
    a2.plot(s, [r["free_energy_kT"] for r in rows], "k.-", lw=1.5, ms=4, label="-ln(J / 1 M), summed")
    a2.plot(s, [r["energy_min_kT"] for r in rows], "k--", lw=0.8, label="lowest elastic energy")
    cases = sorted({c["case"] for r in rows for c in r["classes"]}, key=str)
    for i, case in enumerate(cases):
        for lab, mk in (("U", "v"), ("O", "^")):
            pts = [(r["spacing_bp"], c["free_energy_kT"]) for r in rows for c in r["classes"]
                   if c["case"] == case and c["class"] == lab]
            if pts:
                x, y = zip(*pts)
                a2.plot(x, y, mk, ms=3.5, color=f"C{i}", ls="none", label=f"{lab}, case {case}")
    a2.set_xlabel("operator spacing, centre to centre (bp)")
    a2.set_ylabel("looping free energy (kT)")
    a1.legend(fontsize=7)
    a2.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return Path(path)

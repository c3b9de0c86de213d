"""``dnarod jfactor``: J factors of DNA rings with position, tangent and twist (issue 13).

The command parses options, calls :func:`dnarod.jfactor.api.ring_j`, prints a table and writes JSON (and a
figure of J vs length). Package modules are imported inside the command so that ``dnarod --help`` stays cheap.
"""

from __future__ import annotations

from pathlib import Path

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
    method: list[str] = typer.Option(["harmonic"], "--method", help="harmonic | mc (repeat for both)."),
    anisotropy: float = typer.Option(1.0, "--anisotropy", help="A1 / A2 (harmonic mean kept at kT l_p)."),
    samples: int = typer.Option(50_000, "--samples", help="MC: half chains per batch."),
    batches: int = typer.Option(8, "--batches", help="MC: independent batches (batch-means error)."),
    seed: int = typer.Option(0, "--seed", help="MC: random seed."),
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
        for m in method:
            rows += ring_j(lengths, constraint, m, anisotropy=anisotropy, samples=samples, batches=batches,
                           seed=seed)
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
                        yerr=[r["j_stderr_M"] for r in sel], marker="o" if m == "mc" else None, ms=3, label=m)
        ax.set_yscale("log")
        ax.set_xlabel("length (bp)")
        ax.set_ylabel(f"J ({constraint}) (M)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "ring_j.png", dpi=150)
        plt.close(fig)

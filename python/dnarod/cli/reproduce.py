"""``dnarod reproduce``: run every figure of the seed paper that dnarod can make and write a report."""

from __future__ import annotations

from pathlib import Path

import typer

from dnarod.cli._common import console, progress_bar, user_errors


def reproduce(
    quick: bool = typer.Option(False, "--quick", help="Small sample sizes (a minute or so); stated in the report."),
    out: Path = typer.Option(Path("results"), "--out", help="Output directory."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    threads: int = typer.Option(0, "--threads", help="Worker threads (0 = all cores)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Reproduce the paper's figures available so far (5a with inset, 5b) with a Markdown report."""
    # dnarod.reproduce imports matplotlib and every room of the package: only when this command runs
    from dnarod.reproduce import run_all

    with user_errors(), progress_bar(progress) as task:
        report = run_all(out, quick=quick, seed=seed, threads=threads, task=task)
    console.print(f"report: {report}")

"""Reproduction of the seed paper's figures, each checked against an independent reference.

:func:`run_all` runs every figure available so far, writes PNGs, data files, ``summary.json`` and a
Markdown report ``REPORT.md`` under the output directory. ``quick=True`` uses small sample sizes (the
report says so); the full run uses the sizes quoted in the report.
"""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dnarod import __version__, io, plot
from dnarod.wlc import DiscreteWLC, r2_exact, sample_direct, sample_pivot
from dnarod.wlc.mc import closure_scan

TaskFn = Callable[[str, int], Callable[[int, int], None]]


def _noop_task(description: str, total: int) -> Callable[[int, int], None]:
    return lambda done, tot: None


def figure_5a(out: Path, *, quick: bool, seed: int, threads: int, task: TaskFn = _noop_task) -> dict[str, Any]:
    """Figure 5a: P(R/l; l) for l/l_p = 1..6 (direct sampling as lines, pivot MC as symbols) and the inset
    P(R < a) for a = 5, 10 nm against l/l_p by the split-chain estimator."""
    lp, b = 50.0, 10.0
    lengths = [1, 2, 3, 4, 5, 6]
    n_direct = 200_000 if quick else 5_000_000
    n_pivot = 40_000 if quick else 1_000_000
    halves = 1 << 14 if quick else 1 << 17
    rows, dens, syms = [], [], []
    t0 = time.perf_counter()
    for L in lengths:
        ch = DiscreteWLC(L * lp, b, lp)
        d = sample_direct(ch, n_direct, seed=seed, threads=threads, progress=task(f"Fig 5a direct l/l_p={L}", 1))
        p = sample_pivot(ch, n_pivot, seed=seed, threads=threads, progress=task(f"Fig 5a pivot  l/l_p={L}", 1))
        exact = r2_exact(ch.n_segments, b, ch.mean_cos_bend)
        dens.append({"length_lp": L, "bin_edges": d.bin_edges, "density": d.density, "density_stderr": d.density_stderr})
        syms.append({"length_lp": L, "bin_edges": p.bin_edges, "density": p.density, "density_stderr": p.density_stderr})
        rows.append({"length_lp": L, "n_segments": ch.n_segments, "r2_exact_nm2": exact,
                     "r2_direct_nm2": d.r2_nm2.value, "r2_direct_stderr": d.r2_nm2.stderr,
                     "r2_pivot_nm2": p.r2_nm2.value, "r2_pivot_stderr": p.r2_nm2.stderr,
                     "pivot_acceptance": p.acceptance, "pivot_step_rad": p.step_size_rad,
                     "pivot_tau_int_sweeps": p.autocorrelation_time,
                     "mean_cos_direct": d.mean_cos_bend.value, "mean_cos_exact": ch.mean_cos_bend})
    grid = np.round(np.arange(5, 31) * b / lp, 6)  # every whole number of segments from l = l_p to 6 l_p
    inset = closure_scan(grid, (5.0, 10.0), lp_nm=lp, segment_nm=b, halves=halves, batches=16, seed=seed,
                         threads=threads, progress=task("Fig 5a inset (split estimator)", len(grid)))
    png = plot.figure_5a(dens, inset, out / "figure5a.png", symbols=syms,
                         title="Figure 5a: discrete WLC, l_p = 50 nm, b = 10 nm")
    io.write_csv(out / "figure5a_inset.csv",
                 {"length_lp": inset[5.0]["length_lp"], "p_within_5nm": inset[5.0]["value"],
                  "p_within_5nm_stderr": inset[5.0]["stderr"], "p_within_10nm": inset[10.0]["value"],
                  "p_within_10nm_stderr": inset[10.0]["stderr"]},
                 header_comment="P(R < a) of the discrete WLC (split-chain estimator), 1 sigma errors")
    k5 = int(np.argmax(inset[5.0]["value"]))
    k10 = int(np.argmax(inset[10.0]["value"]))
    return {
        "figure": "5a", "png": str(png), "elapsed_s": time.perf_counter() - t0, "rows": rows,
        "samples": {"direct": n_direct, "pivot": n_pivot, "split_halves_per_batch": halves, "split_batches": 16},
        "inset_peak_length_lp": {"5": float(inset[5.0]["length_lp"][k5]), "10": float(inset[10.0]["length_lp"][k10])},
        "inset_peak_ratio_10_over_5": float(inset[10.0]["value"][k10] / inset[5.0]["value"][k5]),
        "p_within_5nm_at_lp": float(inset[5.0]["value"][0]),
    }


def _report_5a(r: dict[str, Any]) -> str:
    lines = [
        "## Figure 5a: equilibrium end-to-end distribution of the worm-like chain",
        "",
        f"![Figure 5a]({Path(r['png']).name})",
        "",
        f"Samples per length: {r['samples']['direct']:,} direct chains (lines, 2-sigma bands), "
        f"{r['samples']['pivot']:,} pivot-MC records (symbols); inset by the split-chain estimator "
        f"({r['samples']['split_batches']} batches x {r['samples']['split_halves_per_batch']:,}^2 pairs).",
        "",
        "| l/l_p | N | <R^2> exact (nm^2) | direct | (z) | pivot | (z) | pivot acceptance | d (rad) | tau_int (sweeps) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in r["rows"]:
        zd = (row["r2_direct_nm2"] - row["r2_exact_nm2"]) / row["r2_direct_stderr"]
        zp = (row["r2_pivot_nm2"] - row["r2_exact_nm2"]) / row["r2_pivot_stderr"]
        lines.append(f"| {row['length_lp']:g} | {row['n_segments']} | {row['r2_exact_nm2']:.1f} | "
                     f"{row['r2_direct_nm2']:.1f} | {zd:+.2f} | {row['r2_pivot_nm2']:.1f} | {zp:+.2f} | "
                     f"{row['pivot_acceptance']:.3f} | {row['pivot_step_rad']:.3f} | {row['pivot_tau_int_sweeps']:.2f} |")
    lines += [
        "",
        "Paper's claims beside dnarod's numbers:",
        "",
        "| claim (seed paper, section 4(c)) | dnarod |",
        "|---|---|",
        f"| P(R < a) is largest near l = 3 l_p | peak at l/l_p = {r['inset_peak_length_lp']['5']:g} (a = 5 nm), "
        f"{r['inset_peak_length_lp']['10']:g} (a = 10 nm) |",
        f"| the maximum rises roughly 5x from a = 5 to 10 nm | {r['inset_peak_ratio_10_over_5']:.2f}x "
        "(a pure volume ratio would be 8x) |",
        f"| P(R < 5 nm) at l = l_p is about 1e-6 (issue) | {r['p_within_5nm_at_lp']:.3g} |",
        "| MC and BD collapse | BD arrives with the Brownian dynamics issue; direct and pivot MC agree (table above) |",
        "",
    ]
    return "\n".join(lines)


def run_all(out: str | Path, *, quick: bool = False, seed: int = 0, threads: int = 0,
            task: TaskFn = _noop_task) -> Path:
    """Run every available figure into ``out`` and write ``REPORT.md`` and ``summary.json``.

    Returns the path of the report.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {"5a": figure_5a(out, quick=quick, seed=seed, threads=threads, task=task)}
    meta = {"dnarod_version": __version__, "quick": quick, "seed": seed, "python": platform.python_version(),
            "machine": platform.machine(), "elapsed_s": time.perf_counter() - t0}
    io.write_json(out / "summary.json", {"meta": meta, "figures": results})
    text = ["# dnarod reproduction report", "",
            f"dnarod {__version__}; {'QUICK run (small samples: error bars are wide)' if quick else 'full run'}; "
            f"seed {seed}; {meta['elapsed_s']:.1f} s.", "", _report_5a(results["5a"])]
    report = out / "REPORT.md"
    with io.atomic_path(report) as tmp:
        tmp.write_text("\n".join(text) + "\n")
    return report

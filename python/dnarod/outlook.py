"""The demo sections of the paper's outlook that ``dnarod reproduce`` runs after the paper's figures: the thermal
lac loop of the Brownian Kirchhoff rod (issue 12) and the J factors of rings and of the lac loop (issue 13).

Each section calls its room's public API, draws one figure, writes its JSON and returns a dict for the report.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dnarod import io

TaskFn = Callable[[str, int], Callable[[int, int], None]]
"""``task(description, total)`` returns ``update(done, total)``: a progress callback (the CLI's Rich bar)."""


def noop_task(description: str, total: int) -> Callable[[int, int], None]:
    """A progress callback that shows nothing (the default when no bar is given)."""
    return lambda done, total: None


def thermal_lac_loop(out: Path, *, quick: bool, seed: int, threads: int, task: TaskFn | None = None) -> dict[str, Any]:
    """Issue 12: the thermal U loop (dnarod.rodbd.lacloop): hand forces with error bars, 0 K beside, a figure."""
    import matplotlib.pyplot as plt

    from dnarod.rodbd.lacloop import thermal_loop
    upd = (task or noop_task)("Thermal lac loop (rod BD)", 1)
    s, res = thermal_loop("U", anisotropy=4.0, segment_bp=4 if quick else 2, duration_ns=100.0 if quick else 200.0,
                          relax_ns=300.0, trajectories=4, seed=seed, threads=threads, mc_iterations=600 if quick else 2000,
                          configurational_loads=True)
    upd(1, 1)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.2))
    pos, c = res.positions[0], res.positions[0].mean(axis=(0, 1))
    axes = np.linalg.svd(pos.mean(axis=0) - c)[2][:2]  # the plane of the mean loop
    for k in [*range(0, len(pos), max(1, len(pos) // 12)), None]:
        p2 = ((pos.mean(axis=0) if k is None else pos[k]) - c) @ axes.T
        ax.plot(p2[:, 0], p2[:, 1], color="k" if k is None else "0.6", lw=2 if k is None else 0.8)
    ax.set(xlabel="nm (loop plane)", ylabel="nm", aspect="equal",
           title=f"U loop at {s['temperature_K']:.0f} K ({s['segment_bp']} bp/segment; black: time mean)")
    f, e, z = (np.array(s[k]).ravel() for k in ("hand_force_mean_pN", "hand_force_stderr_pN", "hand_force_zero_temperature_pN"))
    fm, em = (np.array(s[k]).ravel() for k in ("hand_force_mc_pN", "hand_force_mc_stderr_pN"))
    bx.errorbar(range(6), f, yerr=e, fmt="o", label="thermal mean ± stderr (dynamics)")
    fc, ec = (np.array(s[k]).ravel() for k in ("hand_force_configurational_pN", "hand_force_configurational_stderr_pN"))
    bx.errorbar(np.arange(6) - 0.18, fc, yerr=ec, fmt="D", ms=4, label="dynamics' states, configurational load")
    bx.errorbar(np.arange(6) + 0.18, fm, yerr=em, fmt="s", ms=4, label="exact sampler (MC, same measure)")
    bx.plot(range(6), z, "x", ms=9, label="0 K")
    bx.set(xticks=range(6), xticklabels=[f"{h} F{c}" for h in ("start", "end") for c in "xyz"], ylabel="force on the hand (pN)", title="Hand forces")
    lo, hi = bx.get_ylim()
    bx.set_ylim(lo, hi + 0.45 * (hi - lo))  # room for the legend above the points
    bx.legend(fontsize=8, loc="upper left"), fig.tight_layout()
    png = out / "rod_bd_lac_loop.png"
    with io.atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig), io.write_json(out / "rod_bd_lac_loop.json", s)
    return {**s, "files": [str(png)]}


def report_rod_bd(r: dict[str, Any]) -> str:
    rows = [f"| {h} | " + ", ".join(f"{a:.2f} ± {b:.2f}" for a, b in zip(r["hand_force_mean_pN"][i], r["hand_force_stderr_pN"][i]))
            + " | " + ", ".join(f"{a:.2f} ± {b:.2f}" for a, b in zip(r["hand_force_configurational_pN"][i],
                                                                   r["hand_force_configurational_stderr_pN"][i]))
            + " | " + ", ".join(f"{a:.2f} ± {b:.2f}" for a, b in zip(r["hand_force_mc_pN"][i], r["hand_force_mc_stderr_pN"][i]))
            + " | " + ", ".join(f"{a:.2f}" for a in r["hand_force_zero_temperature_pN"][i]) + " |" for i, h in enumerate(("start", "end"))]
    return "\n".join([
        "## Thermal lac loop (Brownian Kirchhoff rod, issue 12)", "",
        f"U loop, {r['segment_bp']} bp per segment, {r['trajectories']} x {r['duration_us'] * 1e3:.0f} ns at {r['temperature_K']:.1f} K: "
        f"<E> - E_min = {r['energy_above_minimum_kT']:.2f} ± {r['energy_above_minimum_stderr_kT']:.2f} kT against the harmonic "
        f"{r['energy_above_minimum_harmonic_kT']:.1f} kT ({r['degrees_of_freedom']} degrees of freedom); discrete minimum "
        f"{r['energy_zero_temperature_kT']:.2f} kT, BVP {r['energy_bvp_kT']:.2f} kT (the O(ds^2) discretisation error). "
        f"The exact sampler of the same measure (dnarod.rodbd.loopmc, {r['mc_chains']} chains x {r['mc_samples']} moves): "
        f"{r['energy_above_minimum_mc_kT']:.2f} ± {r['energy_above_minimum_mc_stderr_kT']:.2f} kT.", "",
        "| hand | thermal force, dynamics (pN) | dynamics' states, configurational (pN) | exact sampler (pN) | 0 K force (pN) |",
        "|---|---|---|---|---|", *rows, "", f"Figure: `{Path(r['files'][0]).name}`.", ""])


def jfactor_demo(out: Path, *, quick: bool, task: TaskFn | None = None) -> dict[str, Any]:
    """Issue 13: harmonic frame J of DNA rings (150-600 bp) with harmonic x E[W] (the exact anharmonic factor,
    importance-sampled) at 150, 200 and 300 bp, and the lac loop vs operator spacing (LacA case 2)."""
    from dnarod.jfactor import lac_j, ring_j
    upd = (task or noop_task)("J factors (ring, lac loop)", 2)
    lengths = range(150, 601, 3 if quick else 1)
    ring, ring_tan = ring_j(lengths, "frame", "harmonic"), ring_j(range(150, 601, 25), "tangent", "harmonic")
    # ~5 s with 100 draws per Lk class (3-4 % errors); the points sit above the harmonic curve by E[W] = 1.3-1.7
    anh = ring_j([150, 200, 300], "frame", "anharmonic", is_samples=100 if quick else 300, seed=1)
    upd(1, 2)
    lac = lac_j(range(80, 97, 2) if quick else range(60, 121), case=2 if quick else None)
    upd(2, 2)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    a.semilogy([r["length_bp"] for r in ring_tan], [r["j_M"] for r in ring_tan], "-", label="position + tangent")
    a.semilogy([r["length_bp"] for r in ring], [r["j_M"] for r in ring], ".-", ms=2, lw=0.6,
               label=f"frame, Lk summed (every {lengths.step} bp)")
    a.errorbar([r["length_bp"] for r in anh], [r["j_M"] for r in anh], yerr=[r["j_stderr_M"] for r in anh], fmt="o",
               ms=5, mfc="none", color="C3", capsize=3, label="frame, harmonic x E[W] (anharmonic)")
    # the harmonic J at the same lengths (200 bp is off the quick curve's 3-bp grid, where J oscillates steeply)
    a.semilogy([r["length_bp"] for r in anh], [r["harmonic_j_M"] for r in anh], "x", ms=6, color="C3",
               label="frame, harmonic at those lengths")
    a.set(xlabel="ring length (bp)", ylabel="J (M)", title="ring J (harmonic; anharmonic points)")
    a.legend(fontsize=7)
    b.plot([r["spacing_bp"] for r in lac], [r["free_energy_kT"] for r in lac], "k.-")
    for lab, mk in (("U", "v"), ("O", "^")):
        pts = [(r["spacing_bp"], c["free_energy_kT"]) for r in lac for c in r["classes"] if c["class"] == lab]
        if pts:
            b.plot(*zip(*pts), mk, ms=4, ls="none", label=lab)
    b.set(xlabel="operator spacing (bp)", ylabel="-ln(J / 1 M) (kT)", title="lac loop (harmonic)")
    b.legend()
    fig.tight_layout()
    fig.savefig(out / "jfactor.png", dpi=130)
    plt.close(fig)
    g = [r["free_energy_kT"] for r in lac]
    pts = "; ".join(f"{r['length_bp']} bp {r['j_M']:.3g} ± {r['j_stderr_M']:.2g} M (harmonic {r['harmonic_j_M']:.3g})"
                    for r in anh)
    r = {"ring": ring, "ring_tangent": ring_tan, "ring_anharmonic": anh, "lac": lac, "files": [str(out / "jfactor.png")],
         "report": f"J factors (issue 13, harmonic): ring 150 bp {ring[0]['j_M']:.3g} M, 600 bp "
                   f"{ring[-1]['j_M']:.3g} M; harmonic x E[W] (frame): {pts}; lac loop -ln(J/1M) "
                   f"{min(g):.1f}-{max(g):.1f} kT over {lac[0]['spacing_bp']}-{lac[-1]['spacing_bp']} bp (docs/jfactor.md)."}
    io.write_json(out / "jfactor.json", {k: v for k, v in r.items() if k != "files"})
    return r

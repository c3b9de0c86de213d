"""Figures. Every function takes computed results and a path, and writes a PNG atomically.

matplotlib runs with the non-interactive Agg backend, so plotting works on machines without a display.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dnarod.io import atomic_path  # noqa: E402


def _save(fig: plt.Figure, path: str | os.PathLike[str], dpi: int = 150) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight")
    plt.close(fig)
    return Path(path)


def figure_5a(densities: Sequence[Mapping], inset: Mapping[float, Mapping[str, np.ndarray]] | None,
              path: str | os.PathLike[str], *, scale_shortest: float = 0.5,
              symbols: Mapping[str, Sequence[Mapping]] | None = None, title: str | None = None) -> Path:
    """Figure 5a of the seed paper: P(R/l; l) for several lengths, with the P(R < a) inset.

    Parameters
    ----------
    densities : sequence of mappings
        One per length, with keys ``length_lp``, ``bin_edges`` (R/l), ``density`` and ``density_stderr``;
        drawn as lines with a shaded 2-sigma band (the exact / direct-sampling reference).
    inset : mapping, optional
        ``{a_reac_nm: {"length_lp": x, "value": p, "stderr": e}}`` for the inset P(R < a) against l / l_p.
    path : path
        PNG to write.
    scale_shortest : float
        Factor applied to the curve of l / l_p = 1 (the paper halves it for clarity).
    symbols : mapping, optional
        ``{label: [same layout as densities, ...]}``; each set drawn with its own symbol (e.g. pivot Monte
        Carlo, Brownian dynamics time averages).
    """
    fig, ax = plt.subplots(figsize=(7.0, 5.0))
    cmap = plt.get_cmap("viridis")
    lengths = sorted({round(float(d["length_lp"]), 6) for d in densities})
    colour = {L: cmap(i / max(1, len(lengths) - 1)) for i, L in enumerate(lengths)}

    def factor(L: float) -> float:
        return scale_shortest if abs(L - 1.0) < 1e-9 else 1.0

    for d in sorted(densities, key=lambda d: -float(d["length_lp"])):
        L = round(float(d["length_lp"]), 6)
        e = np.asarray(d["bin_edges"])
        x = 0.5 * (e[1:] + e[:-1])
        y = np.asarray(d["density"]) * factor(L)
        s = np.asarray(d["density_stderr"]) * factor(L)
        lab = f"l/l_p = {L:g}" + (f" (x{factor(L):g})" if factor(L) != 1.0 else "")
        ax.plot(x, y, color=colour[L], lw=1.6, label=lab)
        ax.fill_between(x, y - 2 * s, y + 2 * s, color=colour[L], alpha=0.25, lw=0)
    marks = ["o", "^", "s", "D"]
    for (label, sets), mk in zip((symbols or {}).items(), marks):
        for j, d in enumerate(sets):
            L = round(float(d["length_lp"]), 6)
            e = np.asarray(d["bin_edges"])
            x = 0.5 * (e[1:] + e[:-1])
            step = max(1, len(x) // 25)
            off = (marks.index(mk) * step) // 2  # interleave the symbol sets
            y = np.asarray(d["density"]) * factor(L)
            s = np.asarray(d["density_stderr"]) * factor(L)
            ax.errorbar(x[off::step], y[off::step], yerr=s[off::step], fmt=mk, ms=3.5, mfc="none",
                        color=colour.get(L, "k"), lw=0.8)
    ax.set_xlabel("R / l")
    ax.set_ylabel("P(R/l; l)")
    ax.set_xlim(0, 1)
    # scale to the reference curves (noisy symbols' error bars may be clipped), headroom for the inset
    ymax = max(float(np.max(np.asarray(d["density"]) * factor(round(float(d["length_lp"]), 6)))) for d in densities)
    ax.set_ylim(0, ymax * (1.25 if inset else 1.08))
    handles, labels = ax.get_legend_handles_labels()
    if symbols:
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], color="k", lw=1.6))
        labels.append("direct (exact) sampling")
        for label, mk in zip(symbols, marks):
            handles.append(Line2D([], [], color="k", marker=mk, mfc="none", ls="none"))
            labels.append(label)
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.set_title(title or "Discrete WLC end-to-end distance (l_p = 50 nm, b = 10 nm)")
    if inset:
        ins = ax.inset_axes([0.1, 0.6, 0.32, 0.34])
        for a, style in zip(sorted(inset), ["--", "-", ":", "-."]):
            d = inset[a]
            x = np.asarray(d["length_lp"])
            y = np.asarray(d["value"])
            err = np.asarray(d["stderr"])
            ins.plot(x, y, style, color="k", lw=1.2, label=f"a = {a:g} nm")
            ins.fill_between(x, y - 2 * err, y + 2 * err, color="0.6", alpha=0.4, lw=0)
        ins.set_yscale("log")
        ins.set_xlabel("l / l_p", fontsize=8)
        ins.set_ylabel("P(R < a)", fontsize=8)
        ins.tick_params(labelsize=7)
        ins.legend(fontsize=7, frameon=False)
    return _save(fig, path)


def figure_5b(rows: Sequence[Mapping], path: str | os.PathLike[str], *, title: str | None = None) -> Path:
    """Figure 5b: tau_D against l / l_p with dispersion bars, and the SSS theory beside it.

    Parameters
    ----------
    rows : sequence of mappings
        Each with ``length_lp``, ``a_reac_nm``, ``tau_mean_ms``, ``tau_stderr_ms``, ``tau_std_ms`` and
        optionally ``theory_sss_ms`` and ``censored``.
    """
    fig, ax = plt.subplots(figsize=(6.5, 4.6))
    radii = sorted({float(r["a_reac_nm"]) for r in rows})
    markers = ["o", "s", "^", "D"]
    for a, mk in zip(radii, markers):
        rs = sorted((r for r in rows if float(r["a_reac_nm"]) == a), key=lambda r: r["length_lp"])
        x = np.array([r["length_lp"] for r in rs], float)
        y = np.array([r["tau_mean_ms"] for r in rs], float)
        sd = np.array([r["tau_std_ms"] for r in rs], float)
        se = np.array([r["tau_stderr_ms"] for r in rs], float)
        # on the log axis the lower dispersion bar is clipped at 10 % of the mean
        line = ax.errorbar(x, y, yerr=[np.minimum(sd, 0.9 * y), sd], fmt=mk + "-", ms=5, capsize=4, lw=1.2,
                           label=f"BD, a = {a:g} nm (bars: dispersion)")
        ax.errorbar(x, y, yerr=se, fmt="none", lw=3, alpha=0.5, color=line[0].get_color())
        th = [r.get("theory_sss_ms") for r in rs]
        if all(t is not None and np.isfinite(t) for t in th):
            ax.plot(x, th, ":", color=line[0].get_color(), lw=1.5, label=f"SSS theory, a = {a:g} nm")
    ax.set_yscale("log")
    ax.set_xlabel("l / l_p")
    ax.set_ylabel("tau_D (ms)")
    ax.set_title(title or "Figure 5b: diffusional loop-closure time (l_p = 50 nm, b = 10 nm)")
    ax.legend(fontsize=8, frameon=False)
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)

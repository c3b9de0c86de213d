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
from matplotlib.lines import Line2D  # noqa: E402
import numpy as np  # noqa: E402

from dnarod.io import atomic_path  # noqa: E402
from dnarod.units import DNA_RISE_NM  # noqa: E402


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


def figure_5b(rows: Sequence[Mapping], path: str | os.PathLike[str], *, title: str | None = None,
              ffs_rows: Sequence[Mapping] | None = None, hi_rows: Sequence[Mapping] | None = None) -> Path:
    """Figure 5b: tau_D against l / l_p with dispersion bars, and the SSS theory beside it.

    Parameters
    ----------
    rows : sequence of mappings
        Each with ``length_lp``, ``a_reac_nm``, ``tau_mean_ms``, ``tau_stderr_ms``, ``tau_std_ms`` and
        optionally ``theory_sss_ms`` and ``censored``.
    ffs_rows : sequence of mappings, optional
        Forward-flux-sampling estimates (``length_lp``, ``a_reac_nm``, ``tau_mean_ms``, ``tau_stderr_ms``),
        drawn as open symbols with their standard errors.
    hi_rows : sequence of mappings, optional
        Brute-force estimates with hydrodynamic interactions (same keys), drawn as open symbols on dashed
        lines with their standard errors, and their SSS theory dash-dotted.
    """
    fig, ax = plt.subplots(figsize=(6.5, 4.6))
    radii = sorted({float(r["a_reac_nm"]) for r in rows})
    markers = ["o", "s", "^", "D"]
    for a, mk in zip(radii, markers):
        rs = sorted((r for r in rows if float(r["a_reac_nm"]) == a), key=lambda r: r["length_lp"])
        x = np.array([r["length_lp"] for r in rs], float)
        y = np.array([r["tau_mean_ms"] for r in rs], float)
        sd = np.array([np.nan if r["tau_std_ms"] is None else r["tau_std_ms"] for r in rs], float)
        se = np.array([r["tau_stderr_ms"] for r in rs], float)
        # on the log axis the lower dispersion bar is clipped at 10 % of the mean
        sd = np.where(np.isfinite(sd), sd, 0.0)  # FFS gives no dispersion: no bar
        line = ax.errorbar(x, y, yerr=[np.minimum(sd, 0.9 * y), sd], fmt=mk + "-", ms=5, capsize=4, lw=1.2,
                           label=f"BD, a = {a:g} nm (bars: dispersion)")
        ax.errorbar(x, y, yerr=se, fmt="none", lw=3, alpha=0.5, color=line[0].get_color())
        fr = sorted((r for r in (ffs_rows or ()) if float(r["a_reac_nm"]) == a), key=lambda r: r["length_lp"])
        if fr:
            ax.errorbar([r["length_lp"] + 0.06 for r in fr], [r["tau_mean_ms"] for r in fr],
                        yerr=[r["tau_stderr_ms"] for r in fr], fmt=mk, mfc="white", ms=6, capsize=3, lw=1,
                        color=line[0].get_color(), label=f"FFS, a = {a:g} nm (bars: stderr)")
        hr = sorted((r for r in (hi_rows or ()) if float(r["a_reac_nm"]) == a), key=lambda r: r["length_lp"])
        if hr:
            hx = [r["length_lp"] - 0.06 for r in hr]
            ax.errorbar(hx, [r["tau_mean_ms"] for r in hr], yerr=[r["tau_stderr_ms"] for r in hr], fmt=mk + "--",
                        mfc="white", ms=6, capsize=3, lw=1, color=line[0].get_color(),
                        label=f"BD with RPY HI, a = {a:g} nm (bars: stderr)")
            hth = [r.get("theory_sss_ms") for r in hr]
            if all(t is not None and np.isfinite(t) for t in hth):
                ax.plot(hx, hth, "-.x", color=line[0].get_color(), lw=1, ms=5, label=f"SSS theory with HI, a = {a:g} nm")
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


# --- lac repressor loop (Figures 3 and 4) ------------------------------------------------------------------
def _operator_stub(r_nm: np.ndarray, d3: np.ndarray, into: bool, n_bp: int = 14, rise_nm: float = DNA_RISE_NM) -> np.ndarray:
    """A straight B-DNA stub of ``n_bp`` base pairs continuing from an end frame (into or out of the loop)."""
    sgn = 1.0 if into else -1.0
    t = np.linspace(0.0, (n_bp - 1) * rise_nm, 20)
    return r_nm[None, :] + sgn * t[:, None] * d3[None, :]


def lac_loops_3d(loops: Mapping[str, Sequence[tuple[str, np.ndarray]]], ends: Mapping[str, np.ndarray],
                 path: str | os.PathLike[str], *, protein_nm: Mapping[str, np.ndarray] | None = None,
                 title: str | None = None) -> Path:
    """3D views of lac loops, one panel per key of ``loops`` (e.g. U, O), each with labelled centrelines (nm).

    ``ends`` holds ``r0``, ``d3_0``, ``rL``, ``d3_L`` (nm / unit vectors): the operator segments are drawn as
    14-bp straight stubs outward from the clamps, for reference only. ``protein_nm``: chain centroids drawn
    as grey points.
    """
    keys = list(loops)
    fig = plt.figure(figsize=(5.2 * len(keys), 5.0))
    for i, k in enumerate(keys):
        ax = fig.add_subplot(1, len(keys), i + 1, projection="3d")
        cols = plt.cm.viridis(np.linspace(0.15, 0.85, max(1, len(loops[k]))))
        for (lab, r), c in zip(loops[k], cols):
            ax.plot(r[:, 0], r[:, 1], r[:, 2], color=c, lw=2.0, label=lab)
        for st in (_operator_stub(ends["r0"], ends["d3_0"], into=False), _operator_stub(ends["rL"], ends["d3_L"], into=True)):
            ax.plot(st[:, 0], st[:, 1], st[:, 2], color="C3", lw=6, alpha=0.7, solid_capstyle="round")
        if protein_nm:
            p = np.asarray(list(protein_nm.values()))
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=400, color="0.6", alpha=0.5)
        allp = np.vstack([r for _, r in loops[k]])
        c0, h = allp.mean(axis=0), 0.6 * np.ptp(allp, axis=0).max()
        ax.set_xlim(c0[0] - h, c0[0] + h); ax.set_ylim(c0[1] - h, c0[1] + h); ax.set_zlim(c0[2] - h, c0[2] + h)
        ax.set_xlabel("x (nm)"); ax.set_ylabel("y (nm)"); ax.set_zlabel("z (nm)")
        ax.set_title(f"{k} loop"); ax.legend(fontsize=7, loc="upper left")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def lac_energy_bars(rows: Sequence[Mapping], path: str | os.PathLike[str], *, title: str | None = None) -> Path:
    """Energy bars (Figure 3f style): rows with ``label``, ``loop`` and ``energy_total_kT``,
    ``energy_elastic_kT``, ``energy_electrostatic_kT`` (kT)."""
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(rows)), 4.0))
    x = np.arange(len(rows))
    w = 0.27
    for j, (key, lab) in enumerate((("energy_total_kT", "T total"), ("energy_elastic_kT", "E elastic"),
                                    ("energy_electrostatic_kT", "Q electrostatic"))):
        ax.bar(x + (j - 1) * w, [r[key] for r in rows], w, label=lab)
    ax.set_xticks(x, [f"{r['loop']}: {r['label']}" for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("energy (kT)")
    ax.legend()
    if title:
        ax.set_title(title)
    return _save(fig, path)


def lac_length_scan(curves: Mapping[str, Sequence[Mapping]], path: str | os.PathLike[str], *,
                    title: str | None = None) -> Path:
    """Figure 4c: elastic energy (kT) versus loop length (bp), one curve per label; optimum marked.

    Rows with ``self_overlap`` true (the loop passes through itself: sterically impossible, the rod has no
    self-contact) are marked by a black cross and left out of the optimum star."""
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    overlap_labelled = False
    for i, (lab, rows) in enumerate(curves.items()):
        n = [r["length_bp"] for r in rows]
        e = [r["energy_elastic_kT"] for r in rows]
        ls = "--" if "CAP" in lab else "-"
        ax.plot(n, e, ls, marker="o", ms=3, color=f"C{i // 2 if len(curves) == 4 else i}", label=lab)
        col = ax.lines[-1].get_color()
        bad = [bool(r.get("self_overlap")) for r in rows]
        if any(bad):
            ax.plot([x for x, b in zip(n, bad) if b], [y for y, b in zip(e, bad) if b], "x", ms=8, mew=1.5,
                    color="k", label=None if overlap_labelled else "passes through itself (d_min < 2 nm)")
            overlap_labelled = True
        ok = [k for k, b in enumerate(bad) if not b]
        if ok:
            k = min(ok, key=lambda j: e[j])
            ax.plot(n[k], e[k], "*", ms=12, color=col)
    ax.set_xlabel("loop length (bp)")
    ax.set_ylabel("elastic energy (kT)")
    ax.legend()
    if title:
        ax.set_title(title)
    return _save(fig, path)

"""Figures 4a/4b of the seed paper: the ternary complex (loop, repressor, CAP) in 3D, as a PNG and as a PyMOL
script a user can rotate.

:func:`write_complex_views` writes, for a solved loop with CAP, the loop's all-atom PDB, CAP's atoms (1CGP
chains A, B) placed on the loop's CAP site (:func:`dnarod.lac.volume.cap_placement`), a PyMOL script that
loads them beside the user's LacA model (by its path: the GPL model is never copied) and a matplotlib PNG with
the loop as a tube and the repressor and CAP as their residue spheres (:mod:`dnarod.sterics.protein`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dnarod.io import atomic_path
from dnarod.lac.pipeline import write_all_atom_pdb
from dnarod.lac.volume import cap_placement, cap_volume, repressor_volume
from dnarod.units import DNA_STERIC_DIAMETER_NM

__all__ = ["write_cap_pdb", "write_pymol_script", "plot_complex_3d", "write_complex_views"]


def write_cap_pdb(solution: Any, cgp_pdb: Any, path: Any) -> Path:
    """CAP's atoms (1CGP chains A, B) moved onto the loop's CAP site, written as PDB (Angstrom)."""
    from dnarod.structure.pdbio import read_structure

    G, t, _ = cap_placement(solution, cgp_pdb)
    st = read_structure(cgp_pdb)
    model = st[0]
    for name in [ch.name for ch in model if ch.name not in ("A", "B")]:
        model.remove_chain(name)
    for ch in model:
        for res in ch:
            for a in res:
                x = G @ np.array([a.pos.x, a.pos.y, a.pos.z]) + t
                a.pos.x, a.pos.y, a.pos.z = (float(v) for v in x)
    st.remove_ligands_and_waters()
    p = Path(path)
    with atomic_path(p) as tmp:
        st.write_pdb(str(tmp))
    return p


def write_pymol_script(path: Any, loop_pdb: Any, cap_pdb: Any = None, repressor_pdb: Any = None,
                       title: str = "lac ternary complex") -> Path:
    """A PyMOL script (``pymol file.pml``) loading the loop, CAP and the repressor model (absolute paths; the
    model is referenced, not copied), drawn as cartoon + sticks for the loop and surfaces for the proteins."""
    lines = [f"# {title}: written by dnarod (dnarod.lac.view); open with `pymol {Path(path).name}`",
             f"load {Path(loop_pdb).resolve()}, loop"]
    if repressor_pdb is not None:
        lines += [f"load {Path(repressor_pdb).resolve()}, repressor",
                  "color grey80, repressor and polymer.protein", "color orange, repressor and polymer.nucleic"]
    if cap_pdb is not None:
        lines += [f"load {Path(cap_pdb).resolve()}, cap", "color slate, cap"]
    lines += ["hide everything", "show cartoon", "set cartoon_ring_mode, 3", "show sticks, loop",
              "color red, loop and elem C", "show surface, polymer.protein", "set transparency, 0.35",
              "orient", "set ray_opaque_background, 0"]
    p = Path(path)
    with atomic_path(p) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return p


def plot_complex_3d(solution: Any, path: Any, *, repressor_pdb: Any = None, cgp_pdb: Any = None,
                    title: str | None = None) -> Path:
    """PNG: the loop as a tube of the DNA diameter, the repressor (grey) and the operators (orange) and CAP
    (blue) as their residue spheres, in the LacA model frame (nm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(9, 4.5))
    s = np.linspace(0.0, solution.s_nm[-1], 300)
    r, _ = solution.at(s)
    clouds, names = [], [("tab:red", "loop (2-nm tube)")]
    if repressor_pdb is not None:
        prot, dna = repressor_volume(repressor_pdb)
        clouds += [(prot, "0.5", 0.25), (dna, "tab:orange", 0.5)]
        names += [("0.5", "repressor"), ("tab:orange", "operators")]
    if cgp_pdb is not None:
        clouds.append((cap_volume(solution, cgp_pdb), "tab:blue", 0.5))
        names.append(("tab:blue", "CAP"))
    for k, (elev, azim) in enumerate(((20, -60), (20, 30))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        for c, col, alpha in clouds:
            ax.scatter(*c.centres_nm.T, s=(c.radii_nm * 18) ** 2, c=col, alpha=alpha, linewidths=0, depthshade=True)
        # the tube: a line whose width is the DNA diameter at this figure's scale (about 2 nm in 30 nm)
        ax.plot(*r.T, color="tab:red", lw=7 * DNA_STERIC_DIAMETER_NM / 2, solid_capstyle="round")
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x (nm)")
        ax.set_ylabel("y (nm)")
        ax.set_zlabel("z (nm)", labelpad=8)    # clear of the tick labels
        ax.tick_params(labelsize=7)
        pts = np.vstack([r] + [c.centres_nm for c, _, _ in clouds])
        mid, half = pts.mean(axis=0), np.ptp(pts, axis=0).max() / 2
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
    if title:
        fig.suptitle(title)
    fig.legend(handles=[plt.Line2D([], [], color=c, marker="o", ls="", label=n) for c, n in names],
               loc="lower center", ncol=len(names), frameon=False, fontsize=8)
    fig.subplots_adjust(left=0.02, right=0.95, bottom=0.1, wspace=0.15)
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    return p


def write_complex_views(solution: Any, out: Any, stem: str, *, repressor_pdb: Any = None, cgp_pdb: Any = None,
                        title: str | None = None) -> list[Path]:
    """The loop's all-atom PDB, CAP's placed atoms (with ``cgp_pdb``), the PyMOL script and the PNG in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    loop = out / f"{stem}_loop_atomic.pdb"
    write_all_atom_pdb(solution, loop)
    files = [loop]
    cap = write_cap_pdb(solution, cgp_pdb, out / f"{stem}_cap.pdb") if cgp_pdb is not None else None
    if cap is not None:
        files.append(cap)
    files.append(write_pymol_script(out / f"{stem}.pml", loop, cap, repressor_pdb, title or stem))
    files.append(plot_complex_3d(solution, out / f"{stem}_3d.png", repressor_pdb=repressor_pdb, cgp_pdb=cgp_pdb,
                                 title=title))
    return files

"""A protein's volume as a fixed steric obstacle: atoms coarse-grained to one sphere per residue.

:func:`residue_spheres` reads a PDB/mmCIF file with gemmi (:func:`dnarod.structure.pdbio.read_structure`) and
replaces the heavy atoms of every residue (amino acid or nucleotide) of the chosen chains by one sphere: centred
at their centroid, of radius the largest heavy-atom distance from it plus ``atom_radius_nm`` (default 0.15 nm,
a heavy atom's contact radius beyond the DNA's 1-nm steric radius, which reaches the phosphate centres). The
union of these spheres covers every heavy atom with that margin, so a rod axis kept D/2 outside it keeps the
duplex's phosphates at least ~0.15 nm plus a contact distance from the atoms.

The result, a :class:`SphereCloud`, is an obstacle of :func:`dnarod.sterics.steric_force` like a capsule: rod
points of the contact grid may not come closer than D/2 to any sphere's surface, except the points within
``exclude_ends_nm`` of the rod's ends (the bound segments' own footprints: a loop clamped in the protein starts
inside it). The pairs are found with a k-d tree of the sphere centres, so a tetramer's ~1400 residues cost
about as much as one capsule.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from dnarod import _validate as V
from dnarod.units import ANGSTROM_NM

__all__ = ["SphereCloud", "residue_spheres", "ATOM_RADIUS_NM"]

Array = NDArray[np.float64]

ATOM_RADIUS_NM = 0.15
"""Margin (nm) added to each residue sphere beyond its outermost heavy-atom centre (module notes)."""


class SphereCloud:
    """Fixed spheres (centres nm (n, 3), radii nm (n,)) acting on the rod points between the excluded ends.

    Parameters
    ----------
    centres_nm, radii_nm : array_like
        Sphere centres and radii (nm, radii >= 0).
    label : str
        Name in the contact reports.
    exclude_ends_nm : (float, float)
        Arclengths (nm, >= 0) at the start and at the end of the rod whose points do not feel these spheres.
    """

    def __init__(self, centres_nm: ArrayLike, radii_nm: ArrayLike, label: str = "protein",
                 exclude_ends_nm: tuple[float, float] = (0.0, 0.0)) -> None:
        c = np.asarray(centres_nm, dtype=float)
        r = np.asarray(radii_nm, dtype=float).ravel()
        if c.ndim != 2 or c.shape[1] != 3 or not len(c) or not np.all(np.isfinite(c)):
            raise ValueError(f"centres_nm must be a non-empty finite (n, 3) array (nm), got shape {c.shape}")
        if r.shape != (len(c),) or not np.all(np.isfinite(r)) or np.any(r < 0):
            raise ValueError(f"radii_nm must hold {len(c)} finite radii >= 0 (nm), got shape {r.shape}, "
                             f"min {np.min(r) if r.size else 'none'}")
        e = tuple(float(V.nonnegative("exclude_ends_nm", x, "nm")) for x in exclude_ends_nm)
        if len(e) != 2:
            raise ValueError(f"exclude_ends_nm must be (start, end) in nm, got {exclude_ends_nm!r}")
        self.centres_nm, self.radii_nm, self.label, self.exclude_ends_nm = c, r, str(label), e
        self._tree = cKDTree(c)

    def __len__(self) -> int:
        return len(self.radii_nm)

    @property
    def tree(self) -> cKDTree:
        """The k-d tree of the sphere centres."""
        return self._tree

    def _window(self, sigma: Array) -> Array:
        L = float(sigma[-1])
        return np.nonzero((sigma >= self.exclude_ends_nm[0]) & (sigma <= L - self.exclude_ends_nm[1]))[0]

    def overlaps(self, x: Array, sigma: Array, half_width_nm: float) -> tuple[Array, Array, Array]:
        """Rod points i (in the window) closer than R_j + ``half_width_nm`` to a sphere centre j: (i, j, x_i - c_j)."""
        idx = self._window(sigma)
        if not len(idx):
            return np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3))
        reach = float(self.radii_nm.max()) + half_width_nm
        m = cKDTree(x[idx]).sparse_distance_matrix(self._tree, reach, output_type="coo_matrix")
        i, j = idx[m.row], m.col
        d = x[i] - self.centres_nm[j]
        keep = np.linalg.norm(d, axis=1) < self.radii_nm[j] + half_width_nm
        return i[keep], j[keep], d[keep]

    def clearance_nm(self, x: Array, sigma: Array, half_width_nm: float) -> float:
        """Smallest gap (nm) between the rod surface (radius ``half_width_nm``) and a sphere, over the window's
        points (the 32 nearest centres of each point are searched: radii vary far less than that reach)."""
        idx = self._window(sigma)
        if not len(idx):
            return float("inf")
        return float(self.surface_distance_nm(x[idx]).min() - half_width_nm)

    def surface_distance_nm(self, x: Array, k: int = 32) -> Array:
        """Distance (nm) of each point to the nearest sphere surface (negative inside), from its ``k`` nearest
        centres (radii vary far less than that reach)."""
        x = np.asarray(x, dtype=float).reshape(-1, 3)
        k = min(int(k), len(self))
        dist, j = self._tree.query(x, k=k)
        dist, j = dist.reshape(len(x), k), j.reshape(len(x), k)
        return np.min(dist - self.radii_nm[j], axis=1)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (not the coordinates)."""
        return {"label": self.label, "spheres": len(self), "radius_min_nm": float(self.radii_nm.min()),
                "radius_max_nm": float(self.radii_nm.max()), "exclude_ends_nm": list(self.exclude_ends_nm),
                "centroid_nm": self.centres_nm.mean(axis=0).tolist()}


def residue_spheres(path: Any, chains: Any = None, *, label: str | None = None, atom_radius_nm: float = ATOM_RADIUS_NM,
                    exclude_ends_nm: tuple[float, float] = (0.0, 0.0), origin_A: ArrayLike = (0.0, 0.0, 0.0),
                    rotation: ArrayLike | None = None) -> SphereCloud:
    """One sphere per residue of a PDB/mmCIF file (model 0, heavy atoms, waters left out): module notes.

    Parameters
    ----------
    path : path
        The structure file (coordinates in Angstrom).
    chains : sequence of str, optional
        Chains to keep (default: all).
    label : str, optional
        The cloud's name in contact reports (default: the file name and chains).
    atom_radius_nm : float
        Margin beyond the outermost heavy-atom centre (nm, >= 0).
    exclude_ends_nm : (float, float)
        Rod arclength at each end that does not feel the cloud (nm): the bound segments' footprints.
    origin_A, rotation : optional
        A rigid placement x -> rotation @ x + origin_A applied to the atoms (Angstrom; rotation a 3x3 matrix),
        e.g. CAP put onto a loop's base-pair frame.

    Raises
    ------
    ValueError
        A missing or unreadable file, chains not in the file, a negative margin, a bad rotation.
    """
    from dnarod.structure.pdbio import read_structure

    pad = V.nonnegative("atom_radius_nm", atom_radius_nm, "nm")
    st = read_structure(path)
    want = None if chains is None else set(chains)
    names = {ch.name for ch in st[0]}
    if want is not None and not want & names:
        raise ValueError(f"chains must be present in {str(path)!r}: none of {sorted(want)} in {sorted(names)}")
    cen, rad = [], []
    for ch in st[0]:
        if want is not None and ch.name not in want:
            continue
        for res in ch:
            if res.name in ("HOH", "WAT", "DOD"):
                continue
            xyz = np.array([(a.pos.x, a.pos.y, a.pos.z) for a in res if a.element.name not in ("H", "D")])
            if not len(xyz):
                continue
            c = xyz.mean(axis=0)
            cen.append(c)
            rad.append(float(np.linalg.norm(xyz - c, axis=1).max()) * ANGSTROM_NM + pad)
    if not cen:
        raise ValueError(f"no heavy atoms in the chains {sorted(want) if want else 'of'} {str(path)!r}")
    x = np.asarray(cen)
    if rotation is not None:
        R = np.asarray(rotation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ValueError("rotation must be a 3x3 rotation matrix")
        x = x @ R.T
    x = (x + np.asarray(origin_A, dtype=float).reshape(3)) * ANGSTROM_NM
    from pathlib import Path

    lab = label or f"{Path(str(path)).stem}:{''.join(sorted(want)) if want else 'all'}"
    return SphereCloud(x, np.asarray(rad), lab, exclude_ends_nm)

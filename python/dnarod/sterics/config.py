"""The ``[sterics]`` table of a rod config (``dnarod rod solve``): the steric load and its stiffness sequence.

Keys (all optional; an empty table means self-contact with the defaults)::

    [sterics]
    enabled = true                      # false: no sterics (the table may stay in the file)
    stiffnesses = [1e1, 1e2, ..., 1e6]  # pN/nm^4, increasing (default DEFAULT_STIFFNESS_SEQUENCE)
    diameter_nm = 2.0                   # steric diameter D (default dnarod.units.DNA_STERIC_DIAMETER_NM)
    exclude_nm = 6.0                    # arclength exclusion b (default 3 D)
    spacing_nm = 0.1                    # contact-grid spacing (<= D / 4)
    self_contact = true
    spheres = [{centre_nm = [x, y, z], radius_nm = R, label = "ball"}]
    capsules = [{p0_nm = [..], p1_nm = [..], radius_nm = R, label = "rod"}]
    protein_pdb = "model.pdb"           # residue spheres of a PDB/mmCIF (dnarod.sterics.protein), path
    protein_chains = ["A", "B"]         #   relative to the config file; default all chains
    exclude_ends_nm = [1.5, 1.5]        #   rod arclength at each end that does not feel the protein
    atom_radius_nm = 0.15

The table is read by the CLI (the rod room does not import this one); see docs/sterics.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dnarod.sterics.contact import Obstacle, StericForce, steric_force
from dnarod.sterics.problems import DEFAULT_STIFFNESS_SEQUENCE
from dnarod.sterics.protein import ATOM_RADIUS_NM, residue_spheres

__all__ = ["STERICS_KEYS", "sterics_from_table"]

STERICS_KEYS = frozenset({"enabled", "stiffnesses", "diameter_nm", "exclude_nm", "spacing_nm", "self_contact",
                          "spheres", "capsules", "protein_pdb", "protein_chains", "exclude_ends_nm",
                          "atom_radius_nm"})
"""The valid keys of a ``[sterics]`` table."""


def _entries(tab: dict[str, Any], key: str, need: set[str], allowed: set[str]) -> list[dict[str, Any]]:
    items = tab.get(key, [])
    if not isinstance(items, list) or not all(isinstance(x, dict) for x in items):
        raise ValueError(f"[sterics] {key} must be a list of tables, got {items!r}")
    for x in items:
        if need - set(x) or set(x) - allowed:
            raise ValueError(f"[sterics] {key} entries need {sorted(need)} (optional: {sorted(allowed - need)}), "
                             f"got {sorted(x)}")
    return items


def sterics_from_table(tab: dict[str, Any] | None, base_dir: Any = ".", period_nm: float | None = None
                       ) -> tuple[StericForce | None, tuple[float, ...]]:
    """The steric load and the stiffness sequence (pN/nm^4) of a ``[sterics]`` table (module notes).

    Returns ``(None, ())`` for a missing table or ``enabled = false``. ``base_dir``: the directory relative
    paths (``protein_pdb``) are taken from (the config file's); ``period_nm``: the contour length of a closed
    ring (periodic contact grid), None for an open rod.

    Raises
    ------
    ValueError
        Unknown keys, malformed obstacles, bad values (the message names the key and the valid range).
    """
    if tab is None:
        return None, ()
    if not isinstance(tab, dict):
        raise ValueError(f"[sterics] must be a table, got {tab!r}")
    bad = set(tab) - STERICS_KEYS
    if bad:
        raise ValueError(f"unknown [sterics] keys {sorted(bad)}; valid: {sorted(STERICS_KEYS)}")
    if not tab.get("enabled", True):
        return None, ()
    obs: list[Any] = []
    for x in _entries(tab, "spheres", {"centre_nm", "radius_nm"}, {"centre_nm", "radius_nm", "label"}):
        obs.append(Obstacle.sphere(x["centre_nm"], float(x["radius_nm"]), x.get("label", "sphere")))
    for x in _entries(tab, "capsules", {"p0_nm", "p1_nm", "radius_nm"}, {"p0_nm", "p1_nm", "radius_nm", "label"}):
        obs.append(Obstacle(tuple(map(float, x["p0_nm"])), tuple(map(float, x["p1_nm"])), float(x["radius_nm"]),
                            x.get("label", "capsule")))
    if "protein_pdb" in tab:
        path = Path(base_dir) / str(tab["protein_pdb"])
        ends = tab.get("exclude_ends_nm", [0.0, 0.0])
        if not isinstance(ends, list) or len(ends) != 2:
            raise ValueError(f"[sterics] exclude_ends_nm must be [start, end] in nm, got {ends!r}")
        obs.append(residue_spheres(path, tab.get("protein_chains"), exclude_ends_nm=(float(ends[0]), float(ends[1])),
                                   atom_radius_nm=float(tab.get("atom_radius_nm", ATOM_RADIUS_NM))))
    elif {"protein_chains", "exclude_ends_nm", "atom_radius_nm"} & set(tab):
        raise ValueError("[sterics] protein_chains, exclude_ends_nm and atom_radius_nm need protein_pdb")
    ks = tuple(float(k) for k in tab.get("stiffnesses", DEFAULT_STIFFNESS_SEQUENCE))
    if not ks or any(not k > 0 for k in ks) or any(b <= a for a, b in zip(ks, ks[1:])):
        raise ValueError(f"[sterics] stiffnesses must be positive and increasing (pN/nm^4), got {list(ks)!r}")
    kw = {k: float(tab[k]) for k in ("diameter_nm", "exclude_nm", "spacing_nm") if k in tab}
    load = steric_force(stiffness=ks[-1], obstacles=obs, self_contact=bool(tab.get("self_contact", True)),
                        period_nm=period_nm, **kw)
    return load, ks

"""Files a user takes to OpenMM: the complex (PDB with hydrogens, mmCIF), the System (XML) and a run script."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from dnarod.md.system import require_openmm

__all__ = ["RUN_SCRIPT", "write_openmm_files", "write_positions_pdb"]

RUN_SCRIPT = '''#!/usr/bin/env python
"""Short Langevin run of a dnarod complex (written by dnarod; needs only OpenMM).

The System in system.xml holds the force field, the base-pair restraints (force group 5) and, when the rod's
loads were exported, their constant forces on the clamped base pairs (group 6). Bonds to H are constrained.
Rod loads in this System: {loads}.
Usage: python run_md.py [--ps 10] [--platform CPU] [--temperature 298.15]
"""
import argparse

import openmm
from openmm import app, unit

p = argparse.ArgumentParser()
p.add_argument("--ps", type=float, default=10.0, help="simulated time, ps")
p.add_argument("--platform", default="CPU")
p.add_argument("--temperature", type=float, default=298.15, help="K")
p.add_argument("--minimise", action="store_true", help="minimise before the run")
a = p.parse_args()
pdb = app.PDBFile("{pdb}")
with open("{xml}") as f:
    system = openmm.XmlSerializer.deserialize(f.read())
integ = openmm.LangevinMiddleIntegrator(a.temperature * unit.kelvin, 1.0 / unit.picosecond, 0.002 * unit.picosecond)
sim = app.Simulation(pdb.topology, system, integ, openmm.Platform.getPlatformByName(a.platform))
sim.context.setPositions(pdb.positions)
if a.minimise:
    sim.minimizeEnergy()
sim.reporters.append(app.StateDataReporter("md_log.csv", 500, step=True, potentialEnergy=True, temperature=True))
sim.reporters.append(app.PDBReporter("md_traj.pdb", 2500))
steps = int(round(a.ps / 0.002))
sim.step(steps)
e = sim.context.getState(getEnergy=True).getPotentialEnergy()
print(f"ran {{steps}} steps ({{a.ps}} ps); potential energy {{e}}")
'''


def write_openmm_files(out_dir: str | os.PathLike[str], topology: Any, positions_nm: Any, system: Any,
                       stem: str = "complex", loads_note: str | None = None) -> dict[str, str]:
    """Write ``<stem>.pdb`` (all atoms, hydrogens included), ``<stem>.cif`` (gemmi), ``system.xml`` and
    ``run_md.py`` into ``out_dir``; returns their paths. ``loads_note`` says in the script which rod loads the
    System carries (default: none)."""
    openmm = require_openmm()
    from openmm import app, unit

    import gemmi

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pdb = out / f"{stem}.pdb"
    with open(pdb, "w") as f:
        app.PDBFile.writeFile(topology, [openmm.Vec3(*map(float, x)) for x in positions_nm] * unit.nanometer, f,
                              keepIds=True)
    cif = out / f"{stem}.cif"
    st = gemmi.read_structure(str(pdb))
    st.setup_entities()
    st.make_mmcif_document().write_file(str(cif))
    xml = out / "system.xml"
    xml.write_text(openmm.XmlSerializer.serialize(system))
    script = out / "run_md.py"
    script.write_text(RUN_SCRIPT.format(pdb=pdb.name, xml=xml.name, loads=loads_note or "none"))
    return {"pdb": str(pdb), "cif": str(cif), "system_xml": str(xml), "script": str(script)}


def write_positions_pdb(path: str | os.PathLike[str], topology: Any, positions_nm: Any) -> str:
    """Write ``topology`` at ``positions_nm`` (nm) as PDB (all atoms, input chain ids and numbers); returns the path."""
    openmm = require_openmm()
    from openmm import app, unit

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "w") as f:
        app.PDBFile.writeFile(topology, [openmm.Vec3(*map(float, x)) for x in positions_nm] * unit.nanometer, f,
                              keepIds=True)
    return str(p)

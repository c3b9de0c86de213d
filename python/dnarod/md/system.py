"""OpenMM systems of joined complexes: force field, rod restraints, the rod's loads, restrained minimisation.

Choices (docs/md.md)
--------------------
* Force field: Amber ff14SB protein + OL15 DNA as shipped with OpenMM (``amber14/protein.ff14SB.xml``,
  ``amber14/DNA.OL15.xml``); solvent ``"obc2"`` (default: generalised Born OBC II, Amber igb=5, the model of
  OpenMM's ``implicit/obc2.xml``, built as the native ``GBSAOBCForce``) or ``"vacuum"``. No cutoff with
  ``cutoff_nm=None``; a cutoff
  (``CutoffNonPeriodic``, reaction field) for large complexes. Bonds to hydrogen are constrained (the exported
  system runs with 2-fs steps).
* Hydrogens: :meth:`openmm.app.Modeller.addHydrogens` (pH 7).
* Restraints: one harmonic restraint per base pair on the centroid of the heavy base atoms of both bases,
  ``E = k/2 |c - c0|^2`` with ``c0`` the centroid in the model as built (for loop pairs: on the rod's frames,
  so the restraint keeps the pair centres on the rod's centreline); ``k = restraint_k`` in
  kJ mol^-1 nm^-2 (default 1000, i.e. a 1-kT displacement of 0.07 nm at 298 K).
* Loads: :func:`dnarod.md.loads.distribute_load` forces on the heavy atoms of each clamped base pair, as one
  ``CustomExternalForce`` (energy ``-(fx x + fy y + fz z)``, so the force is the constant ``f``). The
  moment is exact about the clamp point for the positions the forces were computed at.
* Force groups: 0 bonds, 1 angles, 2 torsions, 3 nonbonded, 4 implicit solvent, 5 restraints, 6 loads.
"""

from __future__ import annotations

import io
import time
from typing import Any

import numpy as np

from dnarod.io import pdb_atom_lines
from dnarod.md.join import Complex, o3p_report, pair_origins
from dnarod.md.loads import PN_TO_KJ_MOL_NM, distribute_load
from dnarod.md.quality import torsion_outliers
from dnarod.structure import frames as fr
from dnarod.units import ANGSTROM_NM, AVOGADRO_PER_MOL, BOLTZMANN_J_PER_K

__all__ = ["require_openmm", "openmm_available", "build_system", "relax", "clashes", "GROUP_NAMES",
           "DEFAULT_RESTRAINT_K", "SOLVENTS", "short_md", "state_report"]

DEFAULT_RESTRAINT_K = 1000.0
"""Base-pair centre restraint, kJ mol^-1 nm^-2."""
SOLVENTS = ("obc2", "vacuum")
GROUP_NAMES = {0: "bond", 1: "angle", 2: "torsion", 3: "nonbonded", 4: "implicit_solvent", 5: "restraint",
               6: "rod_load"}
_GROUP_OF = {"HarmonicBondForce": 0, "HarmonicAngleForce": 1, "PeriodicTorsionForce": 2, "CMAPTorsionForce": 2,
             "NonbondedForce": 3, "GBSAOBCForce": 4, "CustomGBForce": 4}
_BASE_HEAVY = set(fr.ring_atoms("A")) | {"O2", "O4", "O6", "N2", "N4", "N6", "C7"}
CLASH_A = 2.2
"""Heavy atoms closer than this (Angstrom) and not bonded or 1-3 are a clash."""


def openmm_available() -> bool:
    """Whether OpenMM can be imported."""
    try:
        import openmm  # noqa: F401
    except ImportError:
        return False
    return True


def require_openmm() -> Any:
    """Import OpenMM or raise an ImportError that names the extra to install."""
    try:
        import openmm
    except ImportError:
        raise ImportError("this needs OpenMM: pip install 'dnarod[md]' (or pip install openmm)") from None
    return openmm


def _forcefield() -> Any:
    from openmm import app

    return app.ForceField("amber14/protein.ff14SB.xml", "amber14/DNA.OL15.xml")


def _add_obc2(system: Any, topology: Any, cutoff_nm: float | None) -> None:
    """Generalised Born OBC II (Amber igb=5: mbondi2 radii, Hawkins-Cramer-Truhlar screening factors) as
    OpenMM's native ``GBSAOBCForce`` (with its ACE surface term). ``implicit/obc2.xml`` builds the same model
    as a ``CustomGBForce``, about 50 times slower on the CPU platform."""
    import openmm
    from openmm.app.internal.customgbforces import GBSAOBC2Force

    nb = next(f for f in system.getForces() if isinstance(f, openmm.NonbondedForce))
    nb.setReactionFieldDielectric(1.0)  # the GB term does the screening
    gb = openmm.GBSAOBCForce()
    gb.setSolventDielectric(78.5)
    gb.setSoluteDielectric(1.0)
    params = GBSAOBC2Force.getStandardParameters(topology)
    for i, (radius, scale) in enumerate(params):
        q = nb.getParticleParameters(i)[0]
        gb.addParticle(q, float(radius), float(scale))
    if cutoff_nm is None:
        gb.setNonbondedMethod(openmm.GBSAOBCForce.NoCutoff)
    else:
        gb.setNonbondedMethod(openmm.GBSAOBCForce.CutoffNonPeriodic)
        gb.setCutoffDistance(cutoff_nm)
    system.addForce(gb)


def build_system(cx: Complex, *, solvent: str = "obc2", restraint_k: float = DEFAULT_RESTRAINT_K,
                 loads: bool = False, cutoff_nm: float | None = None, load_weights: str = "uniform",
                 hbond_constraints: bool = True) -> dict[str, Any]:
    """Topology, positions and OpenMM System of a complex.

    Parameters
    ----------
    cx : Complex
        From :func:`dnarod.md.join.join_loop` or :func:`dnarod.md.join.clamped_complex`.
    solvent : {"obc2", "vacuum"}
    restraint_k : float
        Base-pair centre restraint, kJ mol^-1 nm^-2 (0: none).
    loads : bool
        Add the rod's end loads on the clamped pairs (for a complex *without* the loop: with the loop present,
        the loop's atoms exert those forces themselves).
    cutoff_nm : float, optional
        Nonbonded cutoff (CutoffNonPeriodic); None: no cutoff.
    load_weights : {"uniform", "mass"}
        Weights of the least-norm load distribution.

    Returns
    -------
    dict
        ``topology``, ``positions`` (OpenMM Quantity), ``system``, ``forcefield``, ``pair_atoms`` (atom index
        arrays per pair), ``loads`` (list of :class:`~dnarod.md.loads.AtomLoad`, forces in pN).
    """
    openmm = require_openmm()
    from openmm import app, unit

    from dnarod import _validate as V

    V.choice("solvent", solvent, list(SOLVENTS))
    V.nonnegative("restraint_k", restraint_k, "kJ/mol/nm^2")
    V.choice("load_weights", load_weights, ["uniform", "mass"])
    text = "\n".join(pdb_atom_lines(cx.records)) + "\nEND\n"
    pdb = app.PDBFile(io.StringIO(text))
    ff = _forcefield()
    mod = app.Modeller(pdb.topology, pdb.positions)
    mod.addHydrogens(ff, pH=7.0)
    # flexibleConstraints keeps the X-H bond terms, so that a copy without constraints (the minimiser's,
    # :func:`relax`) has the whole force field; with the constraints on they are at their minimum (zero)
    kw: dict[str, Any] = {"constraints": app.HBonds if hbond_constraints else None, "flexibleConstraints": True}
    if cutoff_nm is None:
        kw["nonbondedMethod"] = app.NoCutoff
    else:
        kw["nonbondedMethod"] = app.CutoffNonPeriodic
        kw["nonbondedCutoff"] = V.positive("cutoff_nm", cutoff_nm, "nm") * unit.nanometer
    system = ff.createSystem(mod.topology, **kw)
    if solvent == "obc2":
        _add_obc2(system, mod.topology, cutoff_nm)
    for f in system.getForces():
        f.setForceGroup(_GROUP_OF.get(type(f).__name__, 0))
    index = {}
    for res in mod.topology.residues():
        index[(res.chain.id, int(res.id))] = {a.name: a.index for a in res.atoms()}
    pos_nm = np.array(mod.positions.value_in_unit(unit.nanometer))
    pair_atoms = []
    for p in cx.pairs:  # heavy base atoms of both nucleotides
        ids = [i for key in (p["strand1"], p["strand2"]) for n, i in index[key].items() if n in _BASE_HEAVY]
        pair_atoms.append(np.array(sorted(ids)))
    if restraint_k > 0:
        rest = openmm.CustomCentroidBondForce(1, "0.5*k_bp*((x1-x0)^2+(y1-y0)^2+(z1-z0)^2)")
        rest.addGlobalParameter("k_bp", restraint_k)
        for name in ("x0", "y0", "z0"):
            rest.addPerBondParameter(name)
        for ids in pair_atoms:
            g = rest.addGroup([int(i) for i in ids])
            rest.addBond([g], list(pos_nm[ids].mean(axis=0)))
        rest.setForceGroup(5)
        system.addForce(rest)
    applied = []
    if loads:
        ext = openmm.CustomExternalForce("-(fx*x+fy*y+fz*z)")
        for name in ("fx", "fy", "fz"):
            ext.addPerParticleParameter(name)
        for c in cx.clamps:
            p = cx.pairs[c["pair"]]
            ids = [i for key in (p["strand1"], p["strand2"]) for n, i in index[key].items() if not n.startswith("H")]
            ids = np.array(sorted(ids))
            w = None
            if load_weights == "mass":
                w = [system.getParticleMass(int(i)).value_in_unit(unit.dalton) for i in ids]
            load = distribute_load(pos_nm[ids], c["force_pN"], c["torque_pN_nm"], c["point_nm"], weights=w, atoms=ids)
            for i, f in zip(load.atoms, load.forces_pN):
                ext.addParticle(int(i), [float(v) for v in f * PN_TO_KJ_MOL_NM])
            applied.append(load)
        ext.setForceGroup(6)
        system.addForce(ext)
    return {"topology": mod.topology, "positions": mod.positions, "system": system, "forcefield": ff,
            "pair_atoms": pair_atoms, "loads": applied}


def _energies(ctx: Any, groups: set[int]) -> dict[str, float]:
    from openmm import unit

    out = {}
    for g in sorted(groups):
        e = ctx.getState(getEnergy=True, groups={g}).getPotentialEnergy()
        out[GROUP_NAMES[g]] = float(e.value_in_unit(unit.kilojoule_per_mole))
    out["total"] = float(ctx.getState(getEnergy=True).getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole))
    return out


def _records(topology: Any, pos_A: np.ndarray, heavy: bool = True) -> list[tuple]:
    out = []
    for res in topology.residues():
        for a in res.atoms():
            el = a.element.symbol if a.element is not None else a.name[0]
            if heavy and el == "H":
                continue
            out.append((res.chain.id, res.name, int(res.id), a.name, pos_A[a.index], el))
    return out


def clashes(topology: Any, pos_A: np.ndarray, cutoff_A: float = CLASH_A) -> list[tuple[int, int, float]]:
    """Heavy-atom pairs closer than ``cutoff_A`` that are neither bonded nor 1-3 (share a bonded neighbour)."""
    from scipy.spatial import cKDTree

    heavy = np.array([a.index for a in topology.atoms() if a.element is not None and a.element.symbol != "H"])
    nb: dict[int, set[int]] = {}
    for b in topology.bonds():
        i, j = b[0].index, b[1].index
        nb.setdefault(i, set()).add(j)
        nb.setdefault(j, set()).add(i)
    tree = cKDTree(pos_A[heavy])
    out = []
    for a, b in tree.query_pairs(cutoff_A):
        i, j = int(heavy[a]), int(heavy[b])
        ni = nb.get(i, set())
        if j in ni or ni & nb.get(j, set()):
            continue
        out.append((i, j, float(np.linalg.norm(pos_A[i] - pos_A[j]))))
    return out


def state_report(cx: Complex, built: dict[str, Any], ctx: Any, groups: set[int]) -> dict[str, Any]:
    """Geometry and energy report of the state in ``ctx`` (keys as in :func:`relax`'s ``before``/``after``,
    plus ``positions_A``)."""
    from openmm import unit

    pos_A = np.array(ctx.getState(getPositions=True).getPositions().value_in_unit(unit.angstrom))
    recs = _records(built["topology"], pos_A)
    o3p = o3p_report(recs, cx.pairs)
    dev = np.linalg.norm(pair_origins(recs, cx.pairs) - np.array([p["target_A"] for p in cx.pairs]), axis=1)
    loop = np.array([p["part"] == "loop" for p in cx.pairs])
    cl = clashes(built["topology"], pos_A)
    parts = {}
    for p, is_loop in zip(cx.pairs, loop):
        for key in (p["strand1"], p["strand2"]):
            parts[key] = "loop" if is_loop else "bound"
    return {"o3p": o3p, "torsion_outliers": torsion_outliers(recs, parts=parts), "clashes": len(cl),
            "closest_clash_A": min((c[2] for c in cl), default=None),
            "rmsd_to_rod_A": float(np.sqrt(np.mean(dev[loop] ** 2))) if loop.any() else None,
            "rmsd_pairs_A": float(np.sqrt(np.mean(dev ** 2))), "max_pair_deviation_A": float(dev.max()),
            "energy_kJ_mol": _energies(ctx, groups), "positions_A": pos_A}


def relax(cx: Complex, *, solvent: str = "obc2", restraint_k: float = DEFAULT_RESTRAINT_K,
          tolerance_kJ_mol_nm: float = 10.0, max_iterations: int = 0, cutoff_nm: float | None = None,
          threads: int | None = None, built: dict[str, Any] | None = None, minimise: bool = True
          ) -> dict[str, Any]:
    """Restrained energy minimisation on the CPU platform, with the before/after report.

    Parameters
    ----------
    cx : Complex
    solvent, restraint_k, cutoff_nm : see :func:`build_system`.
    tolerance_kJ_mol_nm : float
        L-BFGS stops when the root-mean-square force is below this (OpenMM's criterion).
    max_iterations : int
        0: until converged.
    threads : int, optional
        CPU threads (default: OpenMM's choice).
    built : dict, optional
        A :func:`build_system` result to reuse.
    minimise : bool
        False: report the built model only (``after`` is then ``before``, no iterations).

    Returns
    -------
    dict
        ``before`` and ``after``: ``o3p`` (:func:`dnarod.md.join.o3p_report`), ``clashes``,
        ``rmsd_to_rod_A`` (fitted loop pair origins vs the rod's), ``rmsd_pairs_A`` (all pairs vs their
        targets), ``energy_kJ_mol`` per force group; ``atoms``, ``iterations``, ``minimise_s``, ``solvent``,
        ``restraint_k_kJ_mol_nm2``, and ``topology`` / ``positions_nm`` / ``system`` of the result.
    """
    openmm = require_openmm()
    from openmm import unit

    built = built or build_system(cx, solvent=solvent, restraint_k=restraint_k, cutoff_nm=cutoff_nm)
    system = built["system"]
    groups = {f.getForceGroup() for f in system.getForces()} - {0} | {0}
    groups = {g for g in groups if g in GROUP_NAMES}
    plat = openmm.Platform.getPlatformByName("CPU")
    props = {"Threads": str(int(threads))} if threads else {}
    ctx = openmm.Context(system, openmm.VerletIntegrator(0.001 * unit.picosecond), plat, props)
    ctx.setPositions(built["positions"])
    ctx.applyConstraints(1e-6)
    before = state_report(cx, built, ctx, groups)

    class Counter(openmm.MinimizationReporter):
        n = 0

        def report(self, iteration: int, x: Any, grad: Any, args: Any) -> bool:
            Counter.n += 1  # one call per L-BFGS iteration
            return False

    t0, c0 = time.perf_counter(), time.process_time()
    if minimise:
        # L-BFGS on a copy without the X-H constraints: OpenMM's minimiser replaces constraints by penalty
        # terms that it stiffens round after round, each round a fresh L-BFGS run (measured on the lac complex:
        # 3581 iterations with the constraints, 538 without, same end state); the X-H bond terms are kept
        # (flexibleConstraints), so the copy has the whole force field
        free = openmm.XmlSerializer.clone(system)
        for i in reversed(range(free.getNumConstraints())):
            free.removeConstraint(i)
        mctx = openmm.Context(free, openmm.VerletIntegrator(0.001 * unit.picosecond), plat, props)
        mctx.setPositions(ctx.getState(getPositions=True).getPositions())
        openmm.LocalEnergyMinimizer.minimize(mctx, tolerance_kJ_mol_nm * unit.kilojoule_per_mole / unit.nanometer,
                                             int(max_iterations), Counter())
        ctx.setPositions(mctx.getState(getPositions=True).getPositions())
        ctx.applyConstraints(1e-6)
        del mctx
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    after = state_report(cx, built, ctx, groups) if minimise else before
    pos_nm = after["positions_A"] * ANGSTROM_NM
    for rep in (before, after):
        rep.pop("positions_A", None)
    return {"before": before, "after": after, "atoms": system.getNumParticles(), "iterations": Counter.n,
            "minimise_s": dt, "minimise_cpu_s": cpu, "threads": int(plat.getPropertyValue(ctx, "Threads")),
            "solvent": solvent, "restraint_k_kJ_mol_nm2": float(restraint_k),
            "cutoff_nm": cutoff_nm, "topology": built["topology"], "positions_nm": pos_nm, "system": system}


def short_md(cx: Complex, relaxed: dict[str, Any], ps: float, *, temperature_K: float = 298.15,
             friction_per_ps: float = 1.0, step_fs: float = 2.0, seed: int = 1, threads: int | None = None
             ) -> dict[str, Any]:
    """Short restrained Langevin dynamics (``LangevinMiddleIntegrator``, CPU platform) from a minimised state.

    Parameters
    ----------
    cx : Complex
    relaxed : dict
        A :func:`relax` result: its ``system`` (X-H bonds constrained, restraints and loads as built) and
        ``positions_nm`` are the start; velocities are drawn at ``temperature_K`` with ``seed``.
    ps : float
        Simulated time, ps (> 0).
    temperature_K, friction_per_ps, step_fs : float
        Thermostat temperature (K), Langevin friction (1/ps), time step (fs).
    seed : int
        Seed of the velocities and of the integrator's noise. Runs are not bit-reproducible: OpenMM's CPU
        platform sums forces in thread order (the same inputs gave 588 and 627 minimiser iterations).

    Returns
    -------
    dict
        ``after``: the report of :func:`relax`'s states at the end of the run (O3'-P, torsion outliers,
        clashes, pair deviations, energies); ``ps``, ``steps``, ``md_s`` (wall), ``md_cpu_s``,
        ``temperature_K``, ``mean_temperature_K`` (kinetic, second half of the run), ``positions_nm``.
    """
    openmm = require_openmm()
    from openmm import unit

    from dnarod import _validate as V

    V.positive("ps", ps, "ps")
    V.positive("temperature_K", temperature_K, "K")
    V.positive("step_fs", step_fs, "fs")
    system = relaxed["system"]
    steps = max(1, int(round(ps * 1000.0 / step_fs)))
    integ = openmm.LangevinMiddleIntegrator(temperature_K * unit.kelvin, friction_per_ps / unit.picosecond,
                                            step_fs * unit.femtosecond)
    integ.setRandomNumberSeed(int(seed))
    plat = openmm.Platform.getPlatformByName("CPU")
    props = {"Threads": str(int(threads))} if threads else {}
    ctx = openmm.Context(system, integ, plat, props)
    ctx.setPositions(np.asarray(relaxed["positions_nm"], float) * unit.nanometer)
    ctx.applyConstraints(1e-6)
    ctx.setVelocitiesToTemperature(temperature_K * unit.kelvin, int(seed))
    dof = 3 * system.getNumParticles() - system.getNumConstraints() - 3
    t0, c0 = time.perf_counter(), time.process_time()
    temps = []
    chunk = max(1, steps // 20)
    done = 0
    while done < steps:
        n = min(chunk, steps - done)
        integ.step(n)
        done += n
        if done > steps // 2:
            ke = ctx.getState(getEnergy=True).getKineticEnergy().value_in_unit(unit.kilojoule_per_mole)
            temps.append(2 * ke / (dof * BOLTZMANN_J_PER_K * AVOGADRO_PER_MOL * 1e-3))
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    groups = {g for g in {f.getForceGroup() for f in system.getForces()} if g in GROUP_NAMES}
    built = {"topology": relaxed["topology"]}
    after = state_report(cx, built, ctx, groups)
    pos_nm = after.pop("positions_A") * ANGSTROM_NM
    return {"after": after, "ps": steps * step_fs / 1000.0, "steps": steps, "md_s": dt, "md_cpu_s": cpu,
            "temperature_K": temperature_K, "mean_temperature_K": float(np.mean(temps)) if temps else None,
            "seed": int(seed), "positions_nm": pos_nm}

"""The multiscale hand-off to molecular dynamics (issue 17; docs/md.md).

* :mod:`dnarod.md.loads` -- the rod's end force and torque as least-norm constant forces on atoms (no OpenMM)
* :mod:`dnarod.md.join` -- one all-atom model: protein, bound DNA and the loop built on the rod, joined as
  continuous strands (no OpenMM)
* :mod:`dnarod.md.system` -- OpenMM: hydrogens, force field, restraints to the rod, the loads as a
  ``CustomExternalForce``, restrained minimisation and the before/after report (needs ``dnarod[md]``)

OpenMM is optional: ``import dnarod.md`` works without it; :func:`dnarod.md.system.require_openmm` names the
missing extra.
"""

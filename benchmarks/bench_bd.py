"""Bead-rod Brownian dynamics: dnarod against OpenMM's BrownianIntegrator on the same 31-bead chain.

Both run one chain on one core (OpenMM CPU platform with Threads=1) at the same physical time step
(1 ns), with rigid bonds (OpenMM constraints) and the bending energy of eq. (4.2) as a CustomAngleForce
(OpenMM's HarmonicAngleForce at 180 degrees with constraints gives NaN). OpenMM is an optional,
benchmark-only dependency: without it the OpenMM row is skipped. The note also gives both programs'
<cos theta> from the same runs: OpenMM lacks the metric correction (exact 0.8187).
"""

from __future__ import annotations

import math
import time

import numpy as np

from dnarod.wlc import DiscreteWLC
from dnarod.wlc.bd import BeadRodModel, initial_configurations


def _openmm_rate(model: BeadRodModel, steps: int) -> tuple[float, float]:
    import openmm
    from openmm import unit

    ch = model.chain
    n = ch.n_segments + 1
    kT = 0.0083144626 * model.temperature_K  # kJ/mol
    mass = 1000.0
    d_nm2_ps = model.bead_diffusion_nm2_per_ns / 1000.0
    gamma = kT / (mass * d_nm2_ps)  # 1/ps, so that kT / (m gamma) is the bead diffusion coefficient
    system = openmm.System()
    for _ in range(n):
        system.addParticle(mass)
    for i in range(n - 1):
        system.addConstraint(i, i + 1, ch.segment_nm)
    ang = openmm.CustomAngleForce("0.5*k*(pi-theta)^2; pi=3.141592653589793")
    ang.addGlobalParameter("k", ch.g * kT)
    for i in range(1, n - 1):
        ang.addAngle(i - 1, i, i + 1, [])
    system.addForce(ang)
    integ = openmm.BrownianIntegrator(model.temperature_K * unit.kelvin, gamma / unit.picosecond,
                                      model.dt * 1000.0 * unit.picosecond)
    integ.setRandomNumberSeed(1)
    integ.setConstraintTolerance(1e-8)
    platform = openmm.Platform.getPlatformByName("CPU")
    ctx = openmm.Context(system, integ, platform, {"Threads": "1"})
    x0 = initial_configurations(ch, np.array([0]), seed=1)[0]
    ctx.setPositions(x0 * unit.nanometer)
    t = time.perf_counter()
    cos = []
    chunk = 100
    nan_restarts = 0
    good = x0
    for _ in range(steps // chunk):
        try:
            integ.step(chunk)
        except openmm.OpenMMException:
            # OpenMM's angle force divides by sin(theta) and fails on a nearly straight joint: restart the
            # chunk from the last good configuration (counted and reported)
            nan_restarts += 1
            ctx.setPositions(good * unit.nanometer)
            continue
        x = ctx.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        good = x
        u = np.diff(x, axis=0)
        u /= np.linalg.norm(u, axis=1)[:, None]
        cos.append(np.mean(np.einsum("ij,ij->i", u[:-1], u[1:])))
    rate = (steps // chunk) * chunk / (time.perf_counter() - t)
    return rate, float(np.mean(cos)), nan_restarts


def run(quick: bool) -> list[dict]:
    model = BeadRodModel(DiscreteWLC(300.0))  # 31 beads, dt = 1 ns
    steps = 100_000 if quick else 1_000_000
    idx = np.array([0], dtype=np.uint64)
    x0 = initial_configurations(model.chain, idx, seed=1)
    t = time.perf_counter()
    d = model.kernel.equilibrium(steps, 100, 1, idx, np.ascontiguousarray(x0), False, 1)
    ours = steps / (time.perf_counter() - t)
    our_cos = float(np.mean(d["mean_cos"]))
    try:
        base, omm_cos, nans = _openmm_rate(model, steps // 10 if quick else steps // 5)
    except ImportError:
        return [{"name": "BD steps/s, 31 beads, 1 core", "unit": "steps/s", "baseline": float("nan"), "value": ours,
                 "ratio": float("nan"), "goal": ">= 20x OpenMM", "note": "openmm not installed: baseline skipped"}]
    return [{"name": "BD steps/s, 31 beads, 1 core (vs OpenMM BrownianIntegrator, CPU)", "unit": "steps/s",
             "baseline": base, "value": ours, "ratio": ours / base, "goal": ">= 20x OpenMM",
             "note": f"<cos theta>: dnarod {our_cos:.4f}, OpenMM {omm_cos:.4f}, exact {math.exp(-0.2):.4f} "
                     f"(single runs; OpenMM samples the rigid-constraint ensemble); OpenMM NaN restarts: {nans}"}]

"""Electrostatics benchmarks (issue 6).

1. M = 2000-point Debye-Hueckel self-interaction (energy and forces, arclength exclusion and cutoff) with the
   Rust kernel ``DebyeHuckel.self_energy_forces`` against a vectorised NumPy all-pairs implementation of the
   same sum, in the same run (goal >= 20x).
2. Cost of an electrostatic loop solve relative to the plain solve (goal: no more than a few times): a 26 nm
   clamped loop (ring -> move_end: ``dnarod.electrostatics.examples.clamped_loop``, the loop of
   tests/test_rod_electrostatics.py), then electrostatics at 25 mM by continuation in lambda_D / lambda_D(25 mM) from 0 to 1 in 4 natural steps. Two ratios: the full pipeline
   (ring -> loop -> 25 mM) against the plain pipeline (ring -> loop), and one electrostatic Newton iteration
   against one plain Newton iteration on the same mesh.
3. The same on the 76-bp lac-like loop of tests/test_bvp_continuation.py (intrinsic twist, A1/A2 = 4, 374
   nodes) at 100 / 25 / 10 mM, with the default charge grid (one charge per bp, factored load Jacobian) and
   with the charges at the collocation nodes (the scheme before the grid), and the energy change between them.

On a loaded machine run it with ``OPENBLAS_NUM_THREADS=1``: a multithreaded OpenBLAS competing with other
processes for two cores made the dense 3M x 3M LU 10-100x slower (1.3 ms single-threaded, up to 0.27 s).
"""

from __future__ import annotations

import time

import numpy as np

from dnarod.electrostatics import DebyeHuckel, line_charges
from dnarod.electrostatics.examples import clamped_loop


def _numpy_self(dh: DebyeHuckel, x: np.ndarray, q: np.ndarray, s: np.ndarray) -> tuple[float, np.ndarray]:
    """The same sum as the Rust kernel, all pairs at once in row blocks (memory ~ block x M)."""
    kappa, rc, lb, b = dh.kappa, dh.cutoff_nm, dh.bjerrum_length_nm, dh.exclude_nm
    M = len(x)
    E = 0.0
    F = np.zeros_like(x)
    blk = 500
    for a in range(0, M, blk):
        d = x[a:a + blk, None, :] - x[None, :, :]
        r = np.sqrt(np.einsum("ijk,ijk->ij", d, d))
        ok = (np.abs(s[a:a + blk, None] - s[None, :]) >= b) & (r < rc) & (r > 0)
        r_ = np.where(ok, r, 1.0)
        e = np.where(ok, np.exp(-kappa * r_), 0.0)
        qq = lb * q[a:a + blk, None] * q[None, :]
        E += 0.5 * float(np.sum(qq * e / r_))
        phi = qq * e * (1 + kappa * r_) / r_**3
        F[a:a + blk] = np.einsum("ij,ijk->ik", phi, d)
    return E, F


def _time(fn, repeat: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def run(quick: bool) -> list[dict]:
    rows = []
    # --- 1. kernel -------------------------------------------------------------------------------------
    M = 2000
    L = M * 0.34                                   # one charge per base pair
    s = np.linspace(0.0, L, M)
    # a compact random-walk-like coil (persistence ~ 50 nm), so that many pairs fall inside the cutoff
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.normal(size=(M, 3)) * 0.08, axis=0) + np.array([0.0, 0.0, 1.0])
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    x = np.cumsum(t * 0.34, axis=0)
    for I in ((10.0,) if quick else (10.0, 100.0)):
        dh = DebyeHuckel(I)
        q = -line_charges(s, dh.line_charge)
        rep = 2 if quick else 5
        tn, (En, Fn) = _time(lambda: _numpy_self(dh, x, q, s), rep)
        dh.self_energy_forces(x, q, s)             # warm-up (thread pool)
        tr, (Er, Fr) = _time(lambda: dh.self_energy_forces(x, q, s), rep * 4)
        err = max(abs(Er / En - 1), float(np.abs(Fr - Fn).max() / np.abs(Fn).max()))
        rows.append({"name": f"DH self-interaction M=2000, {I:g} mM (energy+forces)", "unit": "s",
                     "baseline": tn, "value": tr, "ratio": tn / tr, "goal": ">= 20x",
                     "note": f"vectorised NumPy all pairs vs Rust (cell list, all cores); agreement {err:.1e}"})

    # --- 2. solve cost -----------------------------------------------------------------------------------
    from dnarod.rod import solve
    from dnarod.rod.continuation import continuation
    from dnarod.electrostatics import ionic_strength_family

    tp, loop = _time(clamped_loop, 1 if quick else 3)
    dh = DebyeHuckel(25.0)
    fam = ionic_strength_family(loop.problem, dh)

    def elec():
        br = continuation(fam, 0.0, 1.0, loop, method="natural", step=0.25, stability=False)
        assert br.completed, br.message
        return br

    te, br = _time(elec, 1 if quick else 3)
    rows.append({"name": "electrostatic loop pipeline / plain pipeline (26 nm, 25 mM)", "unit": "s",
                 "baseline": tp, "value": tp + te, "ratio": tp / (tp + te), "goal": ">= 1/3 (a few times)",
                 "note": f"plain: ring -> move_end ({tp:.2f} s); + Debye fraction 0 -> 1 in 4 steps ({te:.2f} s, "
                         f"{sum(p.solution.diagnostics['newton_iterations'] for p in br.points[1:])} Newton its)"})
    # per Newton iteration on one mesh (the plain loop's): C changed by 10 % (plain) and the 25 mM load
    # switched on at once (electrostatic), both from the plain loop
    def per_it(problem):
        t0 = time.perf_counter()
        r = solve(problem, loop, adapt=False)
        return (time.perf_counter() - t0) / max(1, r.diagnostics["newton_iterations"])

    plain = loop.problem.with_model(C=float(loop.problem.model.C) * 1.1)
    t_plain = min(per_it(plain) for _ in range(5))
    t_el = min(per_it(fam(1.0)) for _ in range(1 if quick else 3))
    rows.append({"name": f"electrostatic / plain Newton iteration (M = {loop.nodes})", "unit": "s",
                 "baseline": t_plain, "value": t_el, "ratio": t_plain / t_el, "goal": "",
                 "note": "band LU + Woodbury for the dense load block (3M band solves, a 3M x 3M LU) against the "
                         "plain solver's band LU with chord steps; see docs/electrostatics.md"})
    rows += _lac_rows(quick)
    return rows


def _lac_loop():
    from dnarod.rod.continuation import continuation, model_parameter, move_end, twist_end
    from dnarod.geometry import quat_from_axis_angle, quat_mul
    from dnarod.rod import BoundaryConditions, ClampedEnd, dna_model, ring_problem, ring_state
    from dnarod.units import DNA_RISE_NM, intrinsic_twist_rad_per_nm

    m = dna_model(76 * DNA_RISE_NM, omega_0=intrinsic_twist_rad_per_nm())
    ring = ring_problem(m, 0.0)
    q_end = quat_mul(ring.bc.start.q, quat_from_axis_angle([0.3, -0.5, 0.8], 2.6))
    target = BoundaryConditions(ring.bc.start, ClampedEnd([3.0, -2.0, 1.5], q_end))
    br = continuation(move_end(ring, target), 0.0, 1.0, lambda s: ring_state(m, 0.0, s), step=0.1, stability=False)
    br = continuation(twist_end(br.last.problem), 0.0, 1.0, br.last, step=0.1, stability=False)
    br = continuation(model_parameter(br.last.problem, "anisotropy", mean="arithmetic"), 1.0, 4.0, br.last, step=0.5, stability=False)
    assert br.completed, br.message
    return br.last


def _lac_rows(quick: bool) -> list[dict]:
    """Pipeline cost on the 374-node lac-like loop, charge grid against charges at the nodes."""
    from dnarod.rod.continuation import continuation
    from dnarod.electrostatics import DEFAULT_CHARGE_SPACING_NM, ionic_strength_family

    rows = []
    tp, loop = _time(_lac_loop, 1 if quick else 2)
    for I in ((25.0,) if quick else (100.0, 25.0, 10.0)):
        res = {}
        for label, sp in (("grid", DEFAULT_CHARGE_SPACING_NM), ("nodes", None)):
            fam = ionic_strength_family(loop.problem, DebyeHuckel(I), charge_spacing_nm=sp)

            def elec():
                br = continuation(fam, 0.0, 1.0, loop, method="natural", step=0.25, stability=False)
                assert br.completed, br.message
                return br

            te, br = _time(elec, 1)
            res[label] = (te, br.last.summary(), br.last.nodes)
        (tg, sg, ng), (tn, sn, nn) = res["grid"], res["nodes"]
        rows.append({"name": f"lac-like loop (374 nodes) electrostatic pipeline / plain, {I:g} mM", "unit": "s",
                     "baseline": tp, "value": tp + tg, "ratio": tp / (tp + tg), "goal": ">= 1/3 (a few times)",
                     "note": f"plain {tp:.2f} s; + Debye fraction 0 -> 1: charge grid {tg:.2f} s "
                             f"({(tp + tg) / tp:.1f}x), charges at the nodes {tn:.2f} s ({(tp + tn) / tp:.1f}x); "
                             f"E_elec {sg['energy_electrostatic_kT']:.4f} vs {sn['energy_electrostatic_kT']:.4f} kT, "
                             f"E_total {sg['energy_kT']:.4f} vs {sn['energy_kT']:.4f} kT, nodes {ng} vs {nn}"})
    return rows


if __name__ == "__main__":
    for r in run(quick=False):
        print(r)

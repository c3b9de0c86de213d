"""dnarod.wlc.energies against direct computations: NumPy loops over joints and charge pairs, exact averages."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from dnarod.electrostatics import DebyeHuckel
from dnarod.wlc import DiscreteWLC
from dnarod.wlc.bd import initial_configurations
from dnarod.wlc.energies import (
    REWEIGHT_STREAM_OFFSET,
    EnergyAverages,
    bending_energies,
    chain_energies,
    electrostatic_energies,
    reweighted_energies,
    trajectory_energies,
)


def random_chains(chain: DiscreteWLC, n: int, seed: int = 0) -> np.ndarray:
    """n configurations (n, N+1, 3) with isotropic random bonds of length b: no sampler of the package."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, chain.n_segments, 3))
    u *= chain.segment_nm / np.linalg.norm(u, axis=2, keepdims=True)
    start = rng.normal(scale=20.0, size=(n, 1, 3))
    return np.concatenate([start, start + np.cumsum(u, axis=1)], axis=1)


def loop_bending(chain: DiscreteWLC, x: np.ndarray) -> float:
    """Bending energy (kT) of one configuration, joint by joint, angle from arccos of unit bonds."""
    e = 0.0
    for i in range(1, len(x) - 1):
        t1, t2 = x[i] - x[i - 1], x[i + 1] - x[i]
        cos = float(np.dot(t1, t2) / (np.linalg.norm(t1) * np.linalg.norm(t2)))
        theta = math.acos(min(1.0, max(-1.0, cos)))
        e += 0.5 * chain.g * theta**2 if chain.law == "quadratic" else chain.g * (1.0 - math.cos(theta))
    return e


def loop_electrostatic(chain: DiscreteWLC, dh: DebyeHuckel, x: np.ndarray) -> float:
    """Debye-Hueckel energy (kT) of one configuration from the documented model, pair by pair of point charges.

    Each segment carries nu b as nq = clamp(ceil(2 b / lambda_D), 2, 32) equal charges at the midpoints of nq
    sub-intervals; segments i < j interact when j >= i + 2; point pairs count within the cutoff.
    """
    b, lam = chain.segment_nm, dh.debye_length_nm
    nq = 32 if math.isinf(lam) else int(min(32, max(2, math.ceil(2.0 * b / lam))))
    q = dh.line_charge * b / nq
    t = (np.arange(nq) + 0.5) / nq
    n = len(x) - 1
    e = 0.0
    for i in range(n):
        for j in range(i + 2, n):
            for tk in t:
                p = x[i] + tk * (x[i + 1] - x[i])
                for tl in t:
                    r = float(np.linalg.norm(p - (x[j] + tl * (x[j + 1] - x[j]))))
                    if r < dh.cutoff_nm:
                        e += dh.bjerrum_length_nm * q * q * math.exp(-dh.kappa * r) / r
    return e


@pytest.mark.parametrize("law,stiffness", [("quadratic", None), ("kratky-porod", 3.0)])
def test_bending_energies_match_a_loop_over_joints(law: str, stiffness: float | None):
    chain = DiscreteWLC(80.0, 10.0, law=law, stiffness=stiffness)
    x = random_chains(chain, 12, seed=1)
    e = bending_energies(chain, x)
    assert e.shape == (12,)
    assert e == pytest.approx([loop_bending(chain, xi) for xi in x], rel=1e-10)
    assert e == pytest.approx([chain.energy(xi) for xi in x], rel=1e-12)


def test_straight_chain_has_no_bending_energy():
    chain = DiscreteWLC(50.0, 10.0)
    x = np.zeros((1, chain.n_segments + 1, 3))
    x[0, :, 2] = 10.0 * np.arange(chain.n_segments + 1)
    assert bending_energies(chain, x)[0] == 0.0


@pytest.mark.parametrize("ionic_mM,charge_model", [(10.0, "manning"), (100.0, "bare"), (1.0, "stigter")])
def test_electrostatic_energies_match_a_loop_over_charge_pairs(ionic_mM: float, charge_model: str):
    chain = DiscreteWLC(60.0, 10.0)
    dh = DebyeHuckel(ionic_mM, charge_model=charge_model)
    # compact random chains: many segment pairs inside the cutoff, some beyond it at high salt
    x = random_chains(chain, 4, seed=2)
    e = electrostatic_energies(chain, dh, x, threads=1)
    ref = [loop_electrostatic(chain, dh, xi) for xi in x]
    assert max(ref) > 0  # (a chain may have every non-bonded pair beyond the cutoff at high salt)
    assert e == pytest.approx(ref, rel=1e-11)
    assert electrostatic_energies(chain, dh, x, threads=2) == pytest.approx(e, rel=0, abs=0)


def test_electrostatic_energy_of_a_straight_chain_at_no_salt():
    """A straight chain at I = 0 (bare Coulomb): the sum over segment pairs |i - j| >= 2 of the nq^2 point pairs."""
    chain = DiscreteWLC(40.0, 10.0)
    dh = DebyeHuckel(0.0)
    x = np.zeros((1, 5, 3))
    x[0, :, 0] = 10.0 * np.arange(5)
    nq, q = 32, dh.line_charge * 10.0 / 32
    s = 10.0 * (np.arange(4 * nq) + 0.5) / nq  # the point charges along the line
    seg = np.arange(4 * nq) // nq
    d = np.abs(s[:, None] - s[None, :])
    pairs = (seg[None, :] - seg[:, None]) >= 2
    expected = dh.bjerrum_length_nm * q * q * np.sum(1.0 / d[pairs])
    assert electrostatic_energies(chain, dh, x)[0] == pytest.approx(expected, rel=1e-12)


def test_no_electrostatics_gives_zero_and_chain_energies_pairs_both():
    chain = DiscreteWLC(50.0, 10.0)
    x = random_chains(chain, 3)
    assert np.array_equal(electrostatic_energies(chain, None, x), np.zeros(3))
    dh = DebyeHuckel(20.0)
    bend, el = chain_energies(chain, dh, x, threads=1)
    assert np.array_equal(bend, bending_energies(chain, x))
    assert np.array_equal(el, electrostatic_energies(chain, dh, x, threads=1))


def test_positions_of_the_wrong_shape_are_refused():
    chain = DiscreteWLC(50.0, 10.0)
    with pytest.raises(ValueError, match=r"shape \(n, 6, 3\)"):
        bending_energies(chain, np.zeros((2, 5, 3)))
    with pytest.raises(ValueError, match=r"shape \(n, 6, 3\)"):
        electrostatic_energies(chain, DebyeHuckel(10.0), np.zeros((6, 3)))
    with pytest.raises(ValueError, match="trajectories, records"):
        trajectory_energies(chain, DebyeHuckel(10.0), np.zeros((3, 6, 3)))
    with pytest.raises(TypeError, match="DebyeHuckel"):
        reweighted_energies(chain, None, seed=0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_samples"):
        reweighted_energies(chain, DebyeHuckel(10.0), seed=0, n_samples=1)


def test_reweighted_energies_equal_the_weighted_loop_averages():
    chain = DiscreteWLC(50.0, 10.0)
    dh = DebyeHuckel(5.0)
    n = 200
    avg = reweighted_energies(chain, dh, seed=7, threads=1, n_samples=n)
    x = initial_configurations(chain, np.arange(n, dtype=np.uint64) + np.uint64(REWEIGHT_STREAM_OFFSET), seed=7,
                               threads=1)
    bend = np.array([loop_bending(chain, xi) for xi in x])
    el = np.array([loop_electrostatic(chain, dh, xi) for xi in x])
    w = np.exp(-el)
    w /= w.sum()
    mb, me = np.sum(w * bend), np.sum(w * el)
    assert avg.elastic_kT == pytest.approx(mb, rel=1e-10)
    assert avg.electrostatic_kT == pytest.approx(me, rel=1e-10)
    assert avg.elastic_stderr_kT == pytest.approx(np.sqrt(np.sum(w**2 * (bend - mb) ** 2)), rel=1e-8)
    assert avg.electrostatic_stderr_kT == pytest.approx(np.sqrt(np.sum(w**2 * (el - me) ** 2)), rel=1e-8)
    assert avg.effective_samples == pytest.approx(1.0 / np.sum(w**2), rel=1e-10)
    assert 1.0 < avg.effective_samples <= n
    assert avg.method == f"reweighted phantom samples (n = {n})"
    # same seed, same numbers for any thread count
    assert reweighted_energies(chain, dh, seed=7, threads=2, n_samples=n) == avg


def test_uncharged_reweighting_is_the_exact_phantom_mean():
    """With zero line charge every weight is 1/n: the mean bending energy is (N-1) <E_joint> of the exact
    joint distribution sin(theta) exp(-E(theta)), within its standard error."""
    chain = DiscreteWLC(100.0, 10.0)
    dh = DebyeHuckel(10.0, charge_model="user", charge_e_per_nm=0.0)
    n = 4000
    avg = reweighted_energies(chain, dh, seed=3, n_samples=n)
    assert avg.electrostatic_kT == 0.0 and avg.effective_samples == pytest.approx(n, rel=1e-12)
    def moment(k: int) -> float:
        return integrate.quad(lambda t: chain.joint_energy(t) ** k * chain.bend_angle_pdf(t), 0.0, math.pi,
                              epsabs=0, epsrel=1e-12)[0]

    joints = chain.n_segments - 1  # independent joints: the means and variances add
    mean, var = joints * moment(1), joints * (moment(2) - moment(1) ** 2)
    assert avg.elastic_stderr_kT == pytest.approx(math.sqrt(var / n), rel=0.1)
    assert abs(avg.elastic_kT - mean) < 4 * avg.elastic_stderr_kT


def test_trajectory_energies_average_each_trajectory_then_the_trajectories():
    chain = DiscreteWLC(50.0, 10.0)
    dh = DebyeHuckel(25.0)
    T, R = 3, 5
    pos = random_chains(chain, T * R, seed=4).reshape(T, R, chain.n_segments + 1, 3)
    avg = trajectory_energies(chain, dh, pos, threads=1)
    bend = np.array([[loop_bending(chain, f) for f in traj] for traj in pos]).mean(axis=1)
    el = np.array([[loop_electrostatic(chain, dh, f) for f in traj] for traj in pos]).mean(axis=1)
    assert avg.elastic_kT == pytest.approx(bend.mean(), rel=1e-10)
    assert avg.electrostatic_kT == pytest.approx(el.mean(), rel=1e-10)
    assert avg.elastic_stderr_kT == pytest.approx(bend.std(ddof=1) / math.sqrt(T), rel=1e-8)
    assert avg.electrostatic_stderr_kT == pytest.approx(el.std(ddof=1) / math.sqrt(T), rel=1e-8)
    assert avg.effective_samples is None and avg.method == f"BD time average ({T} trajectories x {R} records)"
    one = trajectory_energies(chain, dh, pos[:1])
    assert one.elastic_stderr_kT is None and one.electrostatic_stderr_kT is None


def test_summary_is_the_json_record():
    dh = DebyeHuckel(10.0)
    row = EnergyAverages(1.0, 0.1, 2.0, None, "m", dh).summary()
    assert list(row) == ["energy_elastic_kT", "energy_elastic_stderr_kT", "energy_electrostatic_kT",
                         "energy_electrostatic_stderr_kT", "energy_method", "ionic_strength_mM", "debye_length_nm",
                         "charge_model", "line_charge_e_per_nm"]
    assert row["debye_length_nm"] == dh.debye_length_nm and row["line_charge_e_per_nm"] == dh.line_charge
    assert EnergyAverages(1.0, 0.1, 2.0, 0.2, "m", dh, effective_samples=9.5).summary()["energy_effective_samples"] == 9.5

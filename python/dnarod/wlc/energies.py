"""Energies of discrete worm-like chain configurations and their ensemble averages.

A configuration is given by its N+1 vertex positions in nm (N = ``chain.n_segments``); arrays of them have
shape (n, N+1, 3). Two energies, both in kT:

* the **bending** (elastic) energy, sum over the N-1 joints of the chain's joint energy of the angle between
  consecutive bonds (``DiscreteWLC.joint_energy``: eq. 4.2 or Kratky-Porod);
* the **electrostatic** energy, the screened (Debye-Hueckel) segment-segment repulsion of
  ``DebyeHuckel.chain_kernel_args``: each segment a row of point charges, bonded neighbours excluded.

Two estimators of their means in the electrostatic ensemble:

* :func:`reweighted_energies` for samplers that do not keep configurations (the pivot Monte Carlo records
  only R and <cos theta>): exact phantom chains reweighted with exp(-E_elec), a second, independent algorithm
  for the same ensemble;
* :func:`trajectory_energies` for Brownian dynamics frames: time averages, with the spread of the
  independent trajectories' means as the error.

>>> from dnarod.electrostatics import DebyeHuckel
>>> from dnarod.wlc import DiscreteWLC
>>> chain, dh = DiscreteWLC(length_nm=50.0), DebyeHuckel(25.0)
>>> avg = reweighted_energies(chain, dh, seed=1, n_samples=2000)
>>> avg.elastic_kT > 0 and avg.electrostatic_kT > 0
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dnarod import _core
from dnarod.electrostatics import DebyeHuckel
from dnarod.wlc.bd import initial_configurations
from dnarod.wlc.chain import DiscreteWLC

REWEIGHT_STREAM_OFFSET = 10**9
"""First random-stream index of the phantom chains of :func:`reweighted_energies`: far above the indices a
sampler run uses for the same seed, so the reweighted samples are independent of that run."""


def _configurations(chain: DiscreteWLC, positions_nm: np.ndarray) -> np.ndarray:
    x = np.asarray(positions_nm, dtype=float)
    if x.ndim != 3 or x.shape[1:] != (chain.n_segments + 1, 3):
        raise ValueError(f"positions_nm must have shape (n, {chain.n_segments + 1}, 3), got {x.shape}")
    return x


def bending_energies(chain: DiscreteWLC, positions_nm: np.ndarray) -> np.ndarray:
    """Bending energy of each configuration.

    Parameters
    ----------
    chain : DiscreteWLC
        The chain: its joint energy law and stiffness g (kT).
    positions_nm : ndarray, shape (n, N+1, 3)
        Vertex positions in nm of n configurations of the chain.

    Returns
    -------
    ndarray, shape (n,)
        Sum over the N-1 joints of ``chain.joint_energy(theta)`` in kT, theta (rad) the angle between
        consecutive bonds (the vectorised ``DiscreteWLC.energy``).
    """
    x = _configurations(chain, positions_nm)
    b = np.diff(x, axis=1)
    # the angle from atan2(|b1 x b2|, b1 . b2): accurate at small angles, and needs no normalised bonds
    c = np.einsum("nik,nik->ni", b[:, 1:], b[:, :-1])
    s = np.linalg.norm(np.cross(b[:, 1:], b[:, :-1]), axis=2)
    return chain.joint_energy(np.arctan2(s, c)).sum(axis=1)


def electrostatic_energies(chain: DiscreteWLC, electrostatics: DebyeHuckel | None, positions_nm: np.ndarray,
                           threads: int = 0) -> np.ndarray:
    """Screened segment-segment electrostatic energy of each configuration.

    Parameters
    ----------
    chain : DiscreteWLC
        The chain (its segment length b in nm sets the charge quadrature).
    electrostatics : DebyeHuckel or None
        Ionic strength (mM), temperature (K) and DNA charge model; None for no interaction.
    positions_nm : ndarray, shape (n, N+1, 3)
        Vertex positions in nm of n configurations.
    threads : int
        Worker threads of the Rust kernel (0 = all cores); the result does not depend on it.

    Returns
    -------
    ndarray, shape (n,)
        Energy in kT of all pairs of segments that are not bonded neighbours (zero without electrostatics or
        at infinite ionic strength).
    """
    x = _configurations(chain, positions_nm)
    args = None if electrostatics is None else electrostatics.chain_kernel_args(chain.segment_nm)
    if args is None:
        return np.zeros(len(x))
    return np.asarray(_core.chain_elec_energy(np.ascontiguousarray(x), args, threads))


def chain_energies(chain: DiscreteWLC, electrostatics: DebyeHuckel | None, positions_nm: np.ndarray,
                   threads: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Bending and electrostatic energies (kT) of configurations ``positions_nm`` (n, N+1, 3) in nm.

    Returns
    -------
    bending, electrostatic : ndarray, shape (n,)
        :func:`bending_energies` and :func:`electrostatic_energies` of each configuration, in kT.
    """
    return (bending_energies(chain, positions_nm),
            electrostatic_energies(chain, electrostatics, positions_nm, threads))


@dataclass(frozen=True)
class EnergyAverages:
    """Mean bending and electrostatic energies of an ensemble (kT), with the electrostatics they belong to.

    Attributes
    ----------
    elastic_kT, electrostatic_kT : float
        Mean bending and mean electrostatic energy in kT.
    elastic_stderr_kT, electrostatic_stderr_kT : float or None
        Their standard errors in kT; None where the estimator gives none (a single BD trajectory).
    method : str
        How the means were estimated, in words.
    electrostatics : DebyeHuckel
        The interaction: ionic strength (mM), Debye length (nm), charge model and line charge (e/nm).
    effective_samples : float or None
        Kish effective sample size of a reweighted estimate, 1 / sum(w_i^2) for normalised weights w_i
        (how well it is determined); None for the other estimators.
    """

    elastic_kT: float
    elastic_stderr_kT: float | None
    electrostatic_kT: float
    electrostatic_stderr_kT: float | None
    method: str
    electrostatics: DebyeHuckel
    effective_samples: float | None = None

    def summary(self) -> dict:
        """The record written to JSON summaries: ``energy_*`` keys (kT) and the electrostatics used."""
        dh = self.electrostatics
        row = {"energy_elastic_kT": self.elastic_kT, "energy_elastic_stderr_kT": self.elastic_stderr_kT,
               "energy_electrostatic_kT": self.electrostatic_kT,
               "energy_electrostatic_stderr_kT": self.electrostatic_stderr_kT, "energy_method": self.method,
               "ionic_strength_mM": dh.ionic_strength_mM, "debye_length_nm": dh.debye_length_nm,
               "charge_model": dh.charge_model, "line_charge_e_per_nm": dh.line_charge}
        if self.effective_samples is not None:
            row["energy_effective_samples"] = self.effective_samples
        return row


def _require(electrostatics: DebyeHuckel | None) -> DebyeHuckel:
    if not isinstance(electrostatics, DebyeHuckel):
        raise TypeError(f"electrostatics must be a DebyeHuckel, got {type(electrostatics).__name__}")
    return electrostatics


def reweighted_energies(chain: DiscreteWLC, electrostatics: DebyeHuckel, *, seed: int, threads: int = 0,
                        n_samples: int = 20000) -> EnergyAverages:
    """Mean bending and electrostatic energies in the electrostatic ensemble, by reweighting phantom chains.

    ``n_samples`` exact phantom configurations (the direct sampler, random streams ``REWEIGHT_STREAM_OFFSET
    + i`` for ``seed``, so independent of a sampler run with the same seed) are weighted with exp(-E_elec).
    For samplers that keep no configurations, such as the pivot Monte Carlo.

    Parameters
    ----------
    chain : DiscreteWLC
        The chain.
    electrostatics : DebyeHuckel
        The screened interaction defining the ensemble.
    seed : int
        Random seed; the same seed gives the same numbers for any ``threads``.
    threads : int
        Worker threads (0 = all cores).
    n_samples : int
        Number of phantom configurations, >= 2.

    Returns
    -------
    EnergyAverages
        Weighted means in kT; the standard error of a weighted mean m is sqrt(sum w_i^2 (v_i - m)^2);
        ``effective_samples`` says how many of the samples effectively count.
    """
    dh = _require(electrostatics)
    n = int(n_samples)
    if n < 2:
        raise ValueError(f"n_samples must be >= 2, got {n_samples}")
    x = initial_configurations(chain, np.arange(n, dtype=np.uint64) + np.uint64(REWEIGHT_STREAM_OFFSET), seed=seed,
                               threads=threads)
    bend, el = chain_energies(chain, dh, x, threads)
    w = np.exp(-(el - el.min()))  # shifted by the smallest energy: no overflow, the same normalised weights
    w /= w.sum()

    def mean_se(v: np.ndarray) -> tuple[float, float]:
        m = float(np.sum(w * v))
        return m, float(np.sqrt(np.sum(w**2 * (v - m) ** 2)))

    (mb, sb), (me, se) = mean_se(bend), mean_se(el)
    return EnergyAverages(mb, sb, me, se, f"reweighted phantom samples (n = {n})", dh,
                          effective_samples=float(1.0 / np.sum(w**2)))


def trajectory_energies(chain: DiscreteWLC, electrostatics: DebyeHuckel, positions_nm: np.ndarray,
                        threads: int = 0) -> EnergyAverages:
    """Time-averaged bending and electrostatic energies of recorded Brownian dynamics frames.

    Parameters
    ----------
    chain : DiscreteWLC
        The simulated chain.
    electrostatics : DebyeHuckel
        The interaction the dynamics ran with.
    positions_nm : ndarray, shape (trajectories, records, N+1, 3)
        Recorded frames in nm (``BDEquilibriumResult.positions_nm`` of a run with ``keep_positions=True``).
    threads : int
        Worker threads (0 = all cores).

    Returns
    -------
    EnergyAverages
        The mean over trajectories of each trajectory's time average, in kT; the standard error is that of the
        trajectory means (independent trajectories), None with a single trajectory.
    """
    dh = _require(electrostatics)
    pos = np.asarray(positions_nm, dtype=float)
    if pos.ndim != 4:
        raise ValueError(f"positions_nm must have shape (trajectories, records, N+1, 3), got {pos.shape}")
    T, R = pos.shape[:2]
    bend, el = chain_energies(chain, dh, pos.reshape(T * R, *pos.shape[2:]), threads)
    mb, me = bend.reshape(T, R).mean(axis=1), el.reshape(T, R).mean(axis=1)

    def se(v: np.ndarray) -> float | None:
        return float(v.std(ddof=1) / np.sqrt(T)) if T > 1 else None

    return EnergyAverages(float(mb.mean()), se(mb), float(me.mean()), se(me),
                          f"BD time average ({T} trajectories x {R} records)", dh)

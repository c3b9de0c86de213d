"""Forward flux sampling (FFS) of loop closure: a rare-event method for tau_D (Allen, Valeriani & ten Wolde 2005).

The order parameter is the end-to-end distance R; closure (state B) is R <= a. Interfaces
lambda_0 > lambda_1 > ... > lambda_n = a are placed from the exact equilibrium distribution so that the
equilibrium probability P(R <= lambda) drops by a fixed factor from one interface to the next.

1. **Flux.** Equilibrium Brownian dynamics runs (exact equilibrium starts) count the crossings of lambda_0
   from above per unit time, Phi_0, and store the configurations just after the crossings.
2. **Stages.** From configurations drawn at random at lambda_i, trials run until R <= lambda_{i+1}
   (success; the configuration is stored for the next stage) or R > lambda_0 (back in the open state A).
   P_i = successes / trials.
3. **Rate.** k = Phi_0 prod_i P_i; for rare closures the mean first-passage time from equilibrium is 1 / k.

Errors: one estimate gives the flux from the spread of the per-trajectory crossing rates and each P_i as a
binomial proportion, combined in the relative variance of the product; this ignores the correlation of trials
launched from the same stored configurations and was found too small by up to 1.5-2x. ``replicas >= 2``
repeats the whole estimate with independent streams and takes the error from the replicas' scatter. The state handed from one stage to the next is the
positions *and* the integrator's noise memory (the Leimkuhler-Matthews scheme shares a Brownian draw
between consecutive steps): restarting trials with fresh noise was measured to bias tau_D by a factor 1.7.
Validated against brute-force first passage (tests/test_wlc_ffs.py).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dnarod import _core
from dnarod import _validate as v
from dnarod.wlc.bd import BeadRodModel, start_configurations
from dnarod.wlc.mc import closure_probability

ProgressFn = Callable[[int, int], None]


@dataclass
class FFSResult:
    """Loop-closure rate from forward flux sampling."""

    model: BeadRodModel
    a_reac_nm: float
    interfaces_nm: np.ndarray
    flux_per_ns: float
    flux_rel_err: float
    probabilities: np.ndarray
    trials: np.ndarray
    successes: np.ndarray
    tau_ms: float
    tau_stderr_ms: float
    elapsed_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The ``wlc looping`` summary keys; FFS gives the mean only, so dispersion and median are null,
        ``events`` counts the trials and ``censored`` the trials that timed out."""
        return {"length_lp": self.model.chain.length_lp, "a_reac_nm": self.a_reac_nm,
                "events": int(self.trials.sum()), "censored": int(self.extra.get("timeouts", 0)),
                "tau_mean_ms": self.tau_ms, "tau_stderr_ms": self.tau_stderr_ms, "tau_std_ms": None,
                "tau_median_ms": None, "dt_ns": self.model.dt, "theory_sss_ms": self.extra.get("theory_sss_ms"),
                "elapsed_s": self.elapsed_s}

    def details(self) -> dict[str, Any]:
        return {"interfaces_nm": self.interfaces_nm.tolist(), "flux_per_ns": self.flux_per_ns,
                "flux_rel_err": self.flux_rel_err, "probabilities": self.probabilities.tolist(),
                "trials": self.trials.tolist(), "successes": self.successes.tolist(), **self.extra}


def default_interfaces(model: BeadRodModel, a_reac_nm: float, *, first_fraction: float = 0.2,
                       ratio: float = 0.3, seed: int = 0, threads: int = 0) -> np.ndarray:
    """Interfaces where the equilibrium P(R <= lambda) is first_fraction, first_fraction * ratio, ... down to a.

    P(R <= r) comes from the split-chain estimator (exact, accurate for rare closures).
    """
    a = v.positive("a_reac_nm", a_reac_nm, "nm")
    ch = model.chain
    grid = np.linspace(a, ch.length_nm, 161)[:-1]
    cdf = closure_probability(ch, list(grid), halves=1 << 13, batches=4, seed=seed, threads=threads)
    F = np.array([cdf[float(r)].value for r in grid])
    F = np.maximum.accumulate(F)
    targets = [first_fraction]
    while targets[-1] * ratio > F[0]:
        targets.append(targets[-1] * ratio)
    lams = [float(np.interp(t, F, grid)) for t in targets if t > F[0]]
    lams = sorted({round(x, 6) for x in lams if x > a * 1.0001}, reverse=True)
    return np.array(lams + [a])


def ffs_closure_time(model: BeadRodModel, a_reac_nm: float, *, interfaces_nm: Sequence[float] | None = None,
                     flux_trajectories: int = 16, flux_time_us: float = 50.0, trials: int = 400,
                     min_successes: int = 100, max_trial_time_ms: float = 100.0, bridge: bool = True,
                     replicas: int = 1, seed: int = 0, threads: int = 0,
                     progress: ProgressFn | None = None) -> FFSResult:
    """Mean loop-closure time by forward flux sampling.

    With ``replicas >= 2`` the whole calculation (flux runs, every stage) is repeated with independent
    random streams; the rate is the mean of the replicas' rates and its standard error their scatter,
    std / sqrt(replicas), which includes the correlations between trials launched from the same stored
    configurations that the binomial error of a single replica ignores (``tau_stderr_ms`` then comes from
    the replicas, the per-replica values are in ``extra["replica_tau_ms"]``).

    Parameters
    ----------
    model : BeadRodModel
    a_reac_nm : float
        Reaction radius a (nm).
    interfaces_nm : sequence of float, optional
        Decreasing interfaces from lambda_0 to a (default :func:`default_interfaces`).
    flux_trajectories : int
        Independent equilibrium runs for the flux through lambda_0.
    flux_time_us : float
        Length of each flux run (us).
    trials : int
        Trials per batch at each interface.
    min_successes : int
        Batches of trials are added at an interface until this many succeed (at most 50 batches): it bounds
        the relative error of each P_i and keeps the pool of starting points for the next stage diverse;
        with few successes the next stage's trials share a handful of starts and the estimate of tau is
        both noisier than its binomial error says and biased high (1 / k of a skewed estimate).
    max_trial_time_ms : float
        A trial that neither succeeds nor returns by then is counted as a failure (reported in ``extra``).
    bridge : bool
        Count a crossing of the last interface (the reaction radius) between two steps by the Brownian-bridge
        test, as :func:`dnarod.wlc.looping.first_passage` does, so that both estimate the continuous-time
        closure time (see docs/wlc_bd.md).
    replicas : int
        Independent repetitions of the whole estimate (error bars from their scatter when >= 2).
    seed, threads, progress
        As elsewhere; results do not depend on ``threads``.

    Returns
    -------
    FFSResult
    """
    nrep = v.integer("replicas", replicas, 1)
    kw = dict(interfaces_nm=interfaces_nm, flux_trajectories=flux_trajectories, flux_time_us=flux_time_us,
              trials=trials, min_successes=min_successes, max_trial_time_ms=max_trial_time_ms, bridge=bridge,
              threads=threads)
    if nrep == 1:
        return _ffs_once(model, a_reac_nm, seed=seed, progress=progress, **kw)
    seed = v.seed("seed", seed)
    t0 = time.perf_counter()
    reps = []
    for r in range(nrep):
        # replica r: its own streams (seed offset above any seed a user passes in practice), same interfaces
        reps.append(_ffs_once(model, a_reac_nm, seed=(seed + (r << 40)) % 2**64, progress=None, **kw))
        kw["interfaces_nm"] = reps[0].interfaces_nm
        if progress is not None:
            progress(r + 1, nrep)
    rates = np.array([1.0 / (x.tau_ms * 1e6) for x in reps])
    k, k_se = float(rates.mean()), float(rates.std(ddof=1) / math.sqrt(nrep))
    tau_ns = 1.0 / k
    first = reps[0]
    return FFSResult(model=model, a_reac_nm=first.a_reac_nm, interfaces_nm=first.interfaces_nm,
                     flux_per_ns=float(np.mean([x.flux_per_ns for x in reps])),
                     flux_rel_err=float(np.std([x.flux_per_ns for x in reps], ddof=1) / math.sqrt(nrep)
                                        / np.mean([x.flux_per_ns for x in reps])),
                     probabilities=np.mean([x.probabilities for x in reps], axis=0),
                     trials=np.sum([x.trials for x in reps], axis=0), successes=np.sum([x.successes for x in reps], axis=0),
                     tau_ms=tau_ns * 1e-6, tau_stderr_ms=tau_ns * 1e-6 * k_se / k, elapsed_s=time.perf_counter() - t0,
                     extra={"timeouts": sum(int(x.extra["timeouts"]) for x in reps), "replicas": nrep,
                            "replica_tau_ms": [x.tau_ms for x in reps],
                            "replica_binomial_stderr_ms": [x.tau_stderr_ms for x in reps],
                            "flux_crossings": sum(int(x.extra["flux_crossings"]) for x in reps)})


def _ffs_once(model: BeadRodModel, a_reac_nm: float, *, interfaces_nm: Sequence[float] | None, flux_trajectories: int,
              flux_time_us: float, trials: int, min_successes: int, max_trial_time_ms: float, bridge: bool, seed: int,
              threads: int, progress: ProgressFn | None) -> FFSResult:
    """One forward-flux estimate (binomial and flux errors); see :func:`ffs_closure_time`."""
    a = model.reaction_radius(a_reac_nm)
    ntr = v.integer("flux_trajectories", flux_trajectories, 2)
    fl_us = v.positive("flux_time_us", flux_time_us, "us")
    trials = v.integer("trials", trials, 1)
    min_succ = v.integer("min_successes", min_successes, 1)
    max_steps = model.max_steps(max_trial_time_ms, "max_trial_time_ms")
    seed = v.seed("seed", seed)
    threads = v.threads("threads", threads)
    t0 = time.perf_counter()
    lam = (np.asarray(interfaces_nm, dtype=float) if interfaces_nm is not None
           else default_interfaces(model, a, seed=seed, threads=threads))
    if lam.ndim != 1 or len(lam) < 2 or np.any(np.diff(lam) >= 0) or abs(lam[-1] - a) > 1e-9:
        raise ValueError(f"interfaces_nm must decrease strictly and end at a_reac_nm = {a:g}, got {lam.tolist()}")
    steps = max(1, round(fl_us * 1000.0 / model.dt))
    idx = np.arange(ntr, dtype=np.uint64)
    x0 = start_configurations(model, idx, seed, 0.0, threads)
    keep = max(trials, 64)
    fl = model.integrate(model.kernel.ffs_flux, float(lam[0]), steps, keep, seed, idx, np.ascontiguousarray(x0), threads)
    crossings = np.asarray(fl["crossings"], dtype=float)
    rate = crossings / (steps * model.dt)
    flux = float(rate.mean())
    if flux <= 0:
        raise ValueError(f"no crossing of lambda_0 = {lam[0]:.3g} nm in {ntr} x {fl_us:g} us: "
                         "lengthen flux_time_us or move lambda_0 up")
    flux_rel = float(rate.std(ddof=1) / math.sqrt(ntr) / flux)
    confs = np.asarray(fl["configurations"])
    noise = np.asarray(fl["noise"])
    rng = np.random.default_rng([seed, 7])
    probs, ntrials, nsucc = [], [], []
    timeouts = 0
    for i in range(len(lam) - 1):
        new_x, new_z = [], []
        n_run = n_ok = 0
        for batch in range(50):
            pick = rng.integers(0, len(confs), trials)
            ids = np.arange(n_run, n_run + trials, dtype=np.uint64)
            tri = model.integrate(model.kernel.ffs_trials, float(lam[i + 1]), float(lam[0]), max_steps, seed, i, ids,
                                  np.ascontiguousarray(confs[pick]), np.ascontiguousarray(noise[pick]), threads,
                                  bridge and i == len(lam) - 2)
            out = np.asarray(tri["outcome"])
            ok = out == _core.TRIAL_SUCCEEDED
            timeouts += int(np.count_nonzero(out == _core.TRIAL_TIMED_OUT))
            n_run += trials
            n_ok += int(ok.sum())
            new_x.append(np.asarray(tri["final"])[ok])
            new_z.append(np.asarray(tri["final_noise"])[ok])
            if n_ok >= min_succ:
                break
        probs.append(n_ok / n_run)
        ntrials.append(n_run)
        nsucc.append(n_ok)
        if progress is not None:
            progress(i + 1, len(lam) - 1)
        if n_ok == 0:
            raise ValueError(f"no trial reached interface {i + 1} ({lam[i + 1]:.3g} nm) from {lam[i]:.3g} nm: "
                             "use more trials or closer interfaces")
        confs = np.concatenate(new_x)
        noise = np.concatenate(new_z)
    P = np.array(probs)
    k = flux * float(np.prod(P))
    rel2 = flux_rel**2 + float(np.sum((1 - P) / (P * np.array(ntrials))))
    tau_ns = 1.0 / k
    return FFSResult(model=model, a_reac_nm=a, interfaces_nm=lam, flux_per_ns=flux, flux_rel_err=flux_rel,
                     probabilities=P, trials=np.array(ntrials), successes=np.array(nsucc), tau_ms=tau_ns * 1e-6,
                     tau_stderr_ms=tau_ns * 1e-6 * math.sqrt(rel2), elapsed_s=time.perf_counter() - t0,
                     extra={"timeouts": timeouts, "flux_crossings": int(crossings.sum())})

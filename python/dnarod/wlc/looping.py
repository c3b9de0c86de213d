"""Loop-formation kinetics of the worm-like chain (seed paper, section 4(c), Figure 5b).

Each trajectory starts from an independent equilibrium configuration (exact sampler) with R > a_reac and
runs the bead-rod Brownian dynamics until R <= a_reac (diffusion-controlled closure). The first-passage
time is recorded; trajectories that reach ``max_time_ms`` are kept as censored.

Estimators of tau_D (the mean first-passage time):

* no censored trajectory: the sample mean, its standard error std / sqrt(n), the standard deviation
  (the paper's "dispersion") and the median;
* with censored trajectories: the maximum-likelihood mean of an exponential tail, total observed time /
  number of closures (exact for exponentially distributed times, the case of rare closures), with standard
  error tau / sqrt(closures); the median from the Kaplan-Meier survival curve.

Runs are resumable: each finished trajectory is appended (one line, flushed and fsync'ed) to a CSV file;
``resume=True`` reads it back and runs only the missing trajectory indices. Trajectory i always uses the
random streams of index i, so the same seed gives the same times whether trajectories run in one process,
several threads, or on a Dask cluster (``client=``). The file handling and the scheduling are
:mod:`dnarod.wlc.runner`; this module holds the estimator and what one batch of trajectories computes.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dnarod import _validate as v
from dnarod.wlc.bd import BeadRodModel, start_configurations
from dnarod.wlc.hydro import relative_diffusion
from dnarod.wlc.mc import closure_probability, sample_direct
from dnarod.wlc.runner import AppendLog, run_batches
from dnarod.wlc.theory import sss_mfpt

ProgressFn = Callable[[int, int], None]
CSV_HEADER = "trajectory,time_ns,censored,max_bond_rel_error,fallback_steps\n"


@dataclass
class LoopingResult:
    """First-passage statistics of one chain length and reaction radius."""

    model: BeadRodModel
    a_reac_nm: float
    times_ns: np.ndarray
    censored: np.ndarray
    max_bond_rel_error: float
    elapsed_s: float
    seed: int
    theory_sss_ms: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def events(self) -> int:
        return int(np.count_nonzero(~self.censored))

    def tau_mean_ms(self) -> tuple[float, float]:
        """(tau_D, standard error) in ms."""
        t = self.times_ns * 1e-6
        if self.events == 0:
            return float("nan"), float("nan")
        if not np.any(self.censored):
            return float(t.mean()), float(t.std(ddof=1) / math.sqrt(len(t))) if len(t) > 1 else float("nan")
        tau = float(t.sum() / self.events)
        return tau, tau / math.sqrt(self.events)

    def tau_std_ms(self) -> float:
        t = self.times_ns[~self.censored] * 1e-6
        return float(t.std(ddof=1)) if len(t) > 1 else float("nan")

    def tau_median_ms(self) -> float:
        """Kaplan-Meier median (the plain median when nothing is censored)."""
        t = self.times_ns * 1e-6
        order = np.argsort(t, kind="stable")
        ts, cs = t[order], self.censored[order]
        at_risk = len(ts)
        surv = 1.0
        for ti, ci in zip(ts, cs):
            if not ci:
                surv *= 1.0 - 1.0 / at_risk
                if surv <= 0.5:
                    return float(ti)
            at_risk -= 1
        return float("nan")

    def summary(self) -> dict[str, Any]:
        """JSON summary of ``dnarod wlc looping`` (keys fixed by the public interface)."""
        m, se = self.tau_mean_ms()
        out = {"length_lp": self.model.chain.length_lp, "a_reac_nm": self.a_reac_nm, "events": self.events,
                "censored": int(np.count_nonzero(self.censored)), "tau_mean_ms": m, "tau_stderr_ms": se,
                "tau_std_ms": self.tau_std_ms(), "tau_median_ms": self.tau_median_ms(), "dt_ns": self.model.dt,
                "theory_sss_ms": self.theory_sss_ms, "elapsed_s": self.elapsed_s}
        if self.model.electrostatics is not None:
            out["ionic_strength_mM"] = self.model.electrostatics.ionic_strength_mM
            out["debye_length_nm"] = self.model.electrostatics.debye_length_nm
        if self.model.hydrodynamics != "none":
            out["hydrodynamics"] = self.model.hydrodynamics
            out["bead_radius_nm"] = self.model.bead_radius_nm
        return out


Row = tuple[float, bool, float, int]
"""One finished trajectory: (time_ns, censored, max_bond_rel_error, fallback_steps)."""


def _parse_row(fields: list[str]) -> tuple[int, Row] | None:
    if len(fields) != 5:
        return None
    try:
        return int(fields[0]), (float(fields[1]), fields[2].strip() == "1", float(fields[3]), int(fields[4]))
    except ValueError:
        return None


def first_passage_batch(args: tuple) -> list[tuple[int, float, bool, float, int]]:
    """First-passage times of one batch of trajectories (module-level so that Dask can ship it to workers).

    Parameters
    ----------
    args : tuple
        (model, a_reac_nm, max_steps, seed, indices, threads, bridge).

    Returns
    -------
    list of (index, time_ns, censored, max_bond_rel_error, fallback_steps)
    """
    model, a, max_steps, seed, indices, threads, bridge = args
    idx = np.asarray(indices, dtype=np.uint64)
    x0 = start_configurations(model, idx, seed, a, threads)
    d = model.integrate(model.kernel.first_passage, a, max_steps, seed, idx, np.ascontiguousarray(x0), threads, bridge)
    return [(int(i), float(s) * model.dt, bool(c), float(e), int(f))
            for i, s, c, e, f in zip(idx, d["steps"], d["censored"], d["max_bond_error"], d["fallbacks"])]


def first_passage(model: BeadRodModel, a_reac_nm: float, events: int, *, max_time_ms: float = 1000.0,
                  seed: int = 0, threads: int = 0, output: str | os.PathLike[str] | None = None,
                  resume: bool = False, client: Any = None, batch: int | None = None, bridge: bool = True,
                  progress: ProgressFn | None = None) -> LoopingResult:
    """Loop-closure first-passage times from ``events`` independent equilibrium starts.

    Parameters
    ----------
    model : BeadRodModel
    a_reac_nm : float
        Reaction radius a in nm (closure when R <= a); must be below the contour length.
    events : int
        Number of trajectories (>= 1); trajectory indices are 0 .. events - 1.
    max_time_ms : float
        Censoring time per trajectory in ms.
    seed : int
        Seed of the per-trajectory streams (initial configuration and dynamics).
    threads : int
        Threads per batch (0 = all cores).
    output : path, optional
        CSV file to which each finished trajectory is appended as it completes.
    resume : bool
        Continue a run from ``output``: finished trajectories are read back and not repeated. Its sidecar
        ``.meta.json`` must describe the same model, radius, seed and censoring time.
    client : dask.distributed.Client, optional
        Spread batches over a Dask cluster instead of the local thread pool.
    batch : int, optional
        Trajectories per kernel call (default 1 locally: one worker thread per core takes the next
        trajectory as soon as it is free, which balances the exponentially distributed run times;
        4 on a Dask cluster).
    bridge : bool
        Also count a closure when the continuous-time path between two steps is likely to have entered
        R <= a (Brownian-bridge crossing probability from the constrained end-to-end variance; see
        docs/wlc_bd.md). Without it R is tested only at the steps and tau is that of a smaller effective
        radius (about 10 % too long at a = 5 nm, dt = 1 ns).
    progress : callable, optional
        ``progress(done, events)``.

    Returns
    -------
    LoopingResult
    """
    if not isinstance(model, BeadRodModel):
        raise TypeError(f"model must be a BeadRodModel, got {type(model).__name__}")
    if client is not None and not callable(getattr(client, "submit", None)):
        raise TypeError(f"client must be a dask.distributed.Client (or None for local threads), got {client!r}")
    a = model.reaction_radius(a_reac_nm)
    events = v.integer("events", events, 1)
    tmax = v.positive("max_time_ms", max_time_ms, "ms")
    max_steps = model.max_steps(tmax)
    seed = v.seed("seed", seed)
    threads = v.threads("threads", threads)
    workers = threads or os.cpu_count() or 1
    nb = v.integer("batch", batch, 1) if batch is not None else (4 if client is not None else 1)
    bridge = bool(bridge)
    meta = {"model": model.describe(), "a_reac_nm": a, "seed": seed, "max_time_ms": tmax, "bridge": bridge,
            "format": "dnarod-first-passage-4"}
    done: dict[int, Row] = {}
    log = AppendLog(output, CSV_HEADER, meta, resume) if output is not None else None
    if log is not None:
        for line, fields in log.rows():
            parsed = _parse_row(fields)
            if parsed is None:
                raise ValueError(f"cannot resume {log.path}: line {line} is not a trajectory row "
                                 f"({','.join(fields)[:60]!r}); the file is damaged: start a new output file")
            if parsed[0] < events:
                done[parsed[0]] = parsed[1]
    todo = [i for i in range(events) if i not in done]
    t0 = time.perf_counter()
    batches = [todo[k:k + nb] for k in range(0, len(todo), nb)]
    if progress is not None:
        progress(len(done), events)

    # running totals for the fallback rate over everything finished so far (short trajectories are judged
    # together)
    totals = {"fallbacks": sum(r[3] for r in done.values()), "time_ns": sum(r[0] for r in done.values())}

    def record(rows: list[tuple[int, float, bool, float, int]]) -> None:
        for i, t, c, e, f in rows:
            done[i] = (t, c, e, f)
            totals["fallbacks"] += f
            totals["time_ns"] += t
        model.check_fallbacks(totals["fallbacks"], round(totals["time_ns"] / model.dt))
        if log is not None:
            log.append(f"{i},{t:.6f},{int(c)},{e:.3e},{f}" for i, t, c, e, f in rows)
        if progress is not None:
            progress(len(done), events)

    # one single-threaded batch per worker thread (or per Dask task)
    run_batches(first_passage_batch, [(model, a, max_steps, seed, b, 1, bridge) for b in batches], record,
                workers=workers, client=client)
    elapsed = time.perf_counter() - t0
    ids = sorted(done)
    times = np.array([done[i][0] for i in ids])
    cens = np.array([done[i][1] for i in ids], dtype=bool)
    err = float(max((done[i][2] for i in ids), default=0.0))
    steps = int(sum(done[i][0] for i in ids) / model.dt)
    return LoopingResult(model=model, a_reac_nm=a, times_ns=times, censored=cens, max_bond_rel_error=err,
                         elapsed_s=elapsed, seed=seed,
                         extra={"resumed": len(ids) - len(todo), "steps": steps,
                                "repaired_bytes": log.repaired_bytes if log is not None else 0,
                                "fallback_steps": int(sum(done[i][3] for i in ids))})


def sss_theory(model: BeadRodModel, a_reac_nm: float, *, bin_nm: float | None = None, samples: int = 4_000_000,
               seed: int = 0, threads: int = 0) -> float:
    """Szabo-Schulten-Schulten tau_D (ms) from the exact equilibrium P(R) and D_rel = 2 kT / xi.

    P(R < r) comes from the split-chain estimator up to R = a + 30 bins (where closures are rare) and from
    direct sampling beyond. The relative diffusion coefficient of the end beads is their short-time value
    2 kT / xi, so this theory is a lower bound of the kind SSS give for polymers (labelled as theory).
    With RPY hydrodynamic interactions D_rel(R) = 2 kT (M_self - M_par(R)), M_par the component along R of
    the end beads' pair mobility (:func:`dnarod.wlc.hydro.relative_diffusion`).
    """
    ch = model.chain
    a = model.reaction_radius(a_reac_nm)
    h = a / 5.0 if bin_nm is None else v.positive("bin_nm", bin_nm, "nm")
    edges = np.arange(a, ch.length_nm + 0.5 * h, h)
    if edges[-1] < ch.length_nm:
        edges = np.append(edges, ch.length_nm)
    edges[-1] = ch.length_nm * (1 + 1e-12)
    k_split = min(len(edges), 31)
    split = closure_probability(ch, list(edges[:k_split]), halves=1 << 14, batches=8, seed=seed, threads=threads)
    cdf = np.empty(len(edges))
    cdf[:k_split] = [split[float(r)].value for r in edges[:k_split]]
    if k_split < len(edges):
        nb = 4000
        d = sample_direct(ch, samples, radii_nm=[float(edges[k_split - 1])], seed=seed, threads=threads, bins=nb,
                          gyration=False, correlation_lags=0)
        fine = np.concatenate([[0.0], np.cumsum(d.density * np.diff(d.bin_edges))])
        rr = d.bin_edges * ch.length_nm
        # anchor the direct-sampling tail to the split value at the last split radius
        base = np.interp(edges[k_split - 1], rr, fine)
        cdf[k_split:] = cdf[k_split - 1] + np.interp(edges[k_split:], rr, fine) - base
        # merge intervals that drew no samples so that the density stays positive
    keep = [0]
    for i in range(1, len(edges)):
        if cdf[i] > cdf[keep[-1]] or i == len(edges) - 1:
            keep.append(i)
    edges, cdf = edges[keep], cdf[keep]
    if cdf[-1] <= cdf[-2]:
        edges, cdf = np.delete(edges, -2), np.delete(cdf, -2)
    cdf = cdf / cdf[-1]
    d_rel = 2.0 * model.bead_diffusion_nm2_per_ns
    profile = None
    if model.hydrodynamics == "rpy":
        def profile(r: np.ndarray) -> np.ndarray:
            return relative_diffusion(r, model.bead_radius_nm, model.eta, model.kT)
    return sss_mfpt(edges, cdf, a, d_rel, profile) * 1e-6


def closure_curve(lengths_lp: list[float], a_reac_nm: float, events: int, *, hydrodynamics: str = "none",
                  dt_ns: float | None = None, lp_nm: float = 50.0, segment_nm: float = 10.0,
                  max_time_ms: float = 2000.0, theory: bool = True, seed: int = 0, threads: int = 0,
                  output_dir: str | os.PathLike[str] | None = None,
                  task: Callable[[str, int], ProgressFn] | None = None) -> list[dict[str, Any]]:
    """tau_D against l/l_p at one reaction radius (Figure 5b rows): brute-force first passages (resumable
    CSV per point under ``output_dir``) and, with ``theory``, the SSS estimate for the same mobility
    (with RPY the relative diffusion D_rel(R) of the end beads). Each row is :meth:`LoopingResult.summary`
    plus ``hydrodynamics``."""
    from dnarod.wlc.chain import DiscreteWLC

    rows = []
    for L in lengths_lp:
        model = BeadRodModel(DiscreteWLC(L * lp_nm, segment_nm, lp_nm), hydrodynamics=hydrodynamics, dt_ns=dt_ns)
        out = None if output_dir is None else os.path.join(os.fspath(output_dir), f"{hydrodynamics}_l{L:g}_a{a_reac_nm:g}.csv")
        prog = None if task is None else task(f"tau_D {hydrodynamics} l/l_p={L:g} a={a_reac_nm:g} nm", events)
        res = first_passage(model, a_reac_nm, events, max_time_ms=max_time_ms, seed=seed, threads=threads, output=out,
                            resume=out is not None, progress=prog)
        if theory:
            res.theory_sss_ms = sss_theory(model, a_reac_nm, seed=seed, threads=threads)
        rows.append({**res.summary(), "hydrodynamics": hydrodynamics})
    return rows

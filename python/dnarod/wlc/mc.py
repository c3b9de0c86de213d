"""Equilibrium sampling of the discrete worm-like chain and its estimators (seed paper, section 4(b)-(c)).

Three methods, all exact in distribution:

``"direct"``
    Independent phantom chains grown joint by joint from the exact joint-angle distribution (uniform
    azimuth). The fastest exact method and the reference for the others. Errors are those of independent
    samples.
``"pivot"``
    Pivot Metropolis Monte Carlo as in the paper (Madras & Sokal 1988): rotate one end about a random
    interior vertex by an angle uniform in [-d, d]; d adapted during equilibration to 30 % acceptance, then
    frozen. Needed where direct growth is not possible (excluded volume). Errors use the integrated
    autocorrelation time of each observable.
``"split"``
    The rare-event estimator for P(R < a): the split-chain (convolution) estimator. Conditional on the
    tangent of the middle segment the two halves of the chain are independent, so every pair of an
    independently grown head and tail is a valid chain and ``n^2`` pairs are scored from ``2n`` grown
    halves (pair search on a cell grid). Unbiased; its standard error comes from independent batches.
    Density and moments in this mode come from the direct sampler with the same number of samples.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from dnarod import _core as core
from dnarod import _validate as v
from dnarod.stats import Estimate, integrated_autocorrelation_time
from dnarod.wlc.chain import DiscreteWLC
from dnarod.wlc.theory import j_factor_nM

METHODS = ("direct", "pivot", "split")
SPLIT_HALVES_CAP = 1 << 18
"""Most half chains per side in one batch of the ``"split"`` method (~25 MB of kernel memory): beyond
16 x this many samples the estimator streams over more batches, so its memory stays flat."""
DEFAULT_RADII_NM = (5.0, 10.0)
DEFAULT_BINS = 100

ProgressFn = Callable[[int, int], None]
"""Progress callback ``f(done, total)``; called between chunks of work."""


@dataclass
class EquilibriumResult:
    """Equilibrium statistics of one chain length.

    Attributes
    ----------
    chain : DiscreteWLC
    method : str
    samples : int
        Chains (direct, split) or recorded configurations (pivot).
    seed : int
    elapsed_s : float
    r2_nm2 : Estimate
        <R^2> in nm^2.
    mean_cos_bend : Estimate
        <cos theta> over joints.
    p_within : dict[float, Estimate]
        P(R < a) for each radius a in nm.
    bin_edges : ndarray
        Edges of the histogram in R / l (from 0 to 1).
    density : ndarray
        P(R/l; l), normalised so that sum(density * widths) = fraction of samples inside the range (1).
    density_stderr : ndarray
    rg2_nm2 : Estimate or None
    tangent_correlation : ndarray or None
        <t_0 . t_k> for k = 0, 1, ...
    acceptance : float or None
        Pivot only: production acceptance rate (all chains).
    step_size_rad : float or None
        Pivot only: the frozen d (mean over chains).
    autocorrelation_time : float or None
        Pivot only: tau_int of R^2, in records (sweeps of N moves).
    extra : dict
    """

    chain: DiscreteWLC
    method: str
    samples: int
    seed: int
    elapsed_s: float
    r2_nm2: Estimate
    mean_cos_bend: Estimate
    p_within: dict[float, Estimate]
    bin_edges: np.ndarray
    density: np.ndarray
    density_stderr: np.ndarray
    rg2_nm2: Estimate | None = None
    tangent_correlation: np.ndarray | None = None
    acceptance: float | None = None
    step_size_rad: float | None = None
    autocorrelation_time: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def j_factor_nM(self) -> dict[float, Estimate]:
        """J(a) = P(R < a) / (4 pi a^3 / 3) in nM, with propagated standard errors."""
        out = {}
        for a, e in self.p_within.items():
            f = j_factor_nM(1.0, a)
            out[a] = Estimate(e.value * f, e.stderr * f)
        return out

    def j_factor_per_nm3(self) -> dict[float, Estimate]:
        """J(a) = P(R < a) / (4 pi a^3 / 3) in nm^-3, with propagated standard errors."""
        out = {}
        for a, e in self.p_within.items():
            f = 1.0 / (4.0 * math.pi * a**3 / 3.0)
            out[a] = Estimate(e.value * f, e.stderr * f)
        return out

    def summary(self) -> dict[str, Any]:
        """The JSON summary of the CLI (keys fixed by the public interface)."""
        key = lambda a: f"{a:g}"  # noqa: E731
        d: dict[str, Any] = {
            "length_lp": self.chain.length_lp,
            "n_segments": self.chain.n_segments,
            "method": self.method,
            "samples": int(self.samples),
            "seed": int(self.seed),
            "elapsed_s": float(self.elapsed_s),
            "r2_mean_nm2": self.r2_nm2.value,
            "r2_stderr_nm2": self.r2_nm2.stderr,
            "mean_cos_bend": self.mean_cos_bend.value,
            "p_within": {key(a): e.as_dict() for a, e in self.p_within.items()},
            "j_factor_nM": {key(a): e.as_dict() for a, e in self.j_factor_nM().items()},
        }
        if self.method == "pivot":
            d["acceptance"] = self.acceptance
            d["autocorrelation_time"] = self.autocorrelation_time
        el = self.extra.get("electrostatics")
        if el is not None:
            d["ionic_strength_mM"] = el["ionic_strength_mM"]
            d["debye_length_nm"] = el["debye_length_nm"]
        return d


def _check_common(chain: DiscreteWLC, samples: int, radii_nm: Sequence[float] | float, seed: int,
                  threads: int, bins: int) -> tuple[int, list[float], int, int, int]:
    if not isinstance(chain, DiscreteWLC):
        raise TypeError(f"chain must be a DiscreteWLC, got {type(chain).__name__}")
    out = (v.integer("samples", samples, 1), v.positive_list("a_reac_nm", radii_nm, "nm"),
           v.seed("seed", seed), v.threads("threads", threads), v.integer("bins", bins, 1))
    n, nbins = chain.n_segments, out[4]
    v.work(f"samples={out[0]} chains of {n} segments", float(out[0]) * n, "use fewer samples")
    cores = out[3] or os.cpu_count() or 1
    # per-thread histograms and configurations, the density arrays, and the per-block sums (6 + N lags)
    v.memory(f"bins={nbins} histograms and {n}-segment chains",
             8.0 * nbins * (cores + 6) + 96.0 * cores * (n + 1) + 8.0 * (out[0] / core.BLOCK + 1) * (6 + n),
             "use fewer bins or a shorter chain")
    return out


def _density(hist: np.ndarray, n: int, edges: np.ndarray, tau: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    w = np.diff(edges)
    p = hist / n
    return p / w, np.sqrt(2.0 * tau * p * (1.0 - p) / n) / w


def sample_direct(chain: DiscreteWLC, samples: int, *, radii_nm: Sequence[float] | float = DEFAULT_RADII_NM,
                  seed: int = 0, threads: int = 0, bins: int = DEFAULT_BINS, gyration: bool = True,
                  correlation_lags: int | None = None, chunk: int = 1 << 20,
                  progress: ProgressFn | None = None) -> EquilibriumResult:
    """Exact equilibrium statistics from ``samples`` independent phantom chains.

    Parameters
    ----------
    chain : DiscreteWLC
    samples : int
        Number of independent chains (>= 1).
    radii_nm : float or sequence of float
        Radii a (nm) for P(R < a) and the J factor.
    seed : int
        Random seed; the same seed gives identical results for any ``threads``.
    threads : int
        Worker threads (0 = all cores).
    bins : int
        Histogram bins of R / l on [0, 1].
    gyration : bool
        Also estimate <Rg^2> (about 10 % slower).
    correlation_lags : int, optional
        Tangent correlation <t_0 . t_k> for k < lags (default: all N).
    chunk : int
        Chains per call of the kernel (progress and interrupt granularity; does not change results).
    progress : callable, optional
        ``progress(done, total)`` after each chunk.

    Returns
    -------
    EquilibriumResult

    Examples
    --------
    >>> from dnarod.wlc import DiscreteWLC, sample_direct
    >>> res = sample_direct(DiscreteWLC(length_nm=100.0), 100_000, seed=1)
    >>> abs(res.mean_cos_bend.value - 0.8187) < 5 * res.mean_cos_bend.stderr + 1e-4
    True
    """
    samples, radii, seed, threads, bins = _check_common(chain, samples, radii_nm, seed, threads, bins)
    n = chain.n_segments
    lags = n if correlation_lags is None else v.integer("correlation_lags", correlation_lags, 0, n)
    chunk = max(core.BLOCK, (v.integer("chunk", chunk, 1) // core.BLOCK) * core.BLOCK)
    radii_arr = np.asarray(radii, dtype=float)
    t0 = time.perf_counter()
    hist = np.zeros(bins, dtype=np.uint64)
    within = np.zeros(len(radii), dtype=np.uint64)
    sums, corr = [], []
    done, block = 0, 0
    while done < samples:
        c = min(chunk, samples - done)
        part = core.direct_sample(n, chain.segment_nm, chain.law_code, chain.g, c, seed, block,
                                  chain.length_nm, bins, radii_arr, gyration, lags, threads)
        block += core.direct_blocks(c)
        done += c
        hist += part["hist"]
        within += part["within"]
        sums.append(part["block_sums"])
        corr.append(part["block_corr"])
        if progress is not None:
            progress(done, samples)
    # one summation over all blocks in block order: chunking cannot change the result
    tot = np.concatenate(sums).sum(axis=0)
    acc = {"n": samples, "hist": hist, "within": within, "s_r2": tot[0], "s_r4": tot[1], "s_cos": tot[2],
           "s_cos2": tot[3], "s_rg2": tot[4], "s_rg4": tot[5], "s_corr": np.concatenate(corr).sum(axis=0)}
    elapsed = time.perf_counter() - t0
    N = float(acc["n"])
    mean = lambda s: s / N  # noqa: E731
    se = lambda s, s2: math.sqrt(max(s2 / N - (s / N) ** 2, 0.0) / max(N - 1.0, 1.0))  # noqa: E731
    edges = np.linspace(0.0, 1.0, bins + 1)
    dens, dens_se = _density(np.asarray(acc["hist"], dtype=float), samples, edges)
    p_within = {}
    for a, k in zip(radii, acc["within"]):
        p = float(k) / N
        p_within[a] = Estimate(p, math.sqrt(p * (1 - p) / N))
    return EquilibriumResult(
        chain=chain, method="direct", samples=samples, seed=seed, elapsed_s=elapsed,
        r2_nm2=Estimate(mean(acc["s_r2"]), se(acc["s_r2"], acc["s_r4"])),
        mean_cos_bend=(Estimate(mean(acc["s_cos"]), se(acc["s_cos"], acc["s_cos2"])) if n > 1
                       else Estimate(float("nan"), float("nan"))),
        p_within=p_within, bin_edges=edges, density=dens, density_stderr=dens_se,
        rg2_nm2=Estimate(mean(acc["s_rg2"]), se(acc["s_rg2"], acc["s_rg4"])) if gyration else None,
        tangent_correlation=np.asarray(acc["s_corr"]) / N if lags > 0 else None,
    )


def sample_pivot(chain: DiscreteWLC, samples: int, *, radii_nm: Sequence[float] | float = DEFAULT_RADII_NM,
                 seed: int = 0, threads: int = 0, bins: int = DEFAULT_BINS, n_chains: int = 8,
                 equilibration_moves: int | None = None, moves_per_record: int | None = None,
                 target_acceptance: float = 0.30, initial_step_rad: float = 0.5,
                 excluded_volume_nm: float = 0.0, electrostatics: Any = None,
                 progress: ProgressFn | None = None) -> EquilibriumResult:
    """Equilibrium statistics by pivot Metropolis Monte Carlo (the paper's algorithm).

    Parameters
    ----------
    chain : DiscreteWLC
    samples : int
        Recorded configurations in total, split evenly over ``n_chains`` independent Markov chains.
    radii_nm, seed, threads, bins
        As for :func:`sample_direct`. Results do not depend on ``threads``.
    n_chains : int
        Independent Markov chains (each with its own random stream), run in parallel.
    equilibration_moves : int, optional
        Moves per chain before recording, during which the step d is adapted (default max(20000, 400 N)).
    moves_per_record : int, optional
        Pivot moves between records (default N, one sweep).
    target_acceptance : float
        Acceptance rate that d is adapted to during equilibration (the paper: 0.30).
    initial_step_rad : float
        Starting d in rad.
    excluded_volume_nm : float
        Hard-core diameter D of the segments (0 = phantom chain). Non-adjacent segments closer than D are
        forbidden. Must be < segment length.
    electrostatics : dnarod.electrostatics.DebyeHuckel, optional
        Screened segment-segment repulsion (see ``DebyeHuckel.chain_kernel_args``); the energy change of a
        move is that of the pairs across the pivot.
    progress : callable, optional
        ``progress(done_chains, n_chains)``.

    Returns
    -------
    EquilibriumResult
        With ``acceptance``, ``step_size_rad`` and ``autocorrelation_time`` (tau_int of R^2 in records).
        Standard errors are sigma sqrt(2 tau_int / n) with each observable's own tau_int (for histogram bins
        and rarely visited radii the tau_int of R^2 is used, since their indicator series are too sparse for
        a reliable estimate).
    """
    samples, radii, seed, threads, bins = _check_common(chain, samples, radii_nm, seed, threads, bins)
    n_chains = v.integer("n_chains", n_chains, 1)
    n = chain.n_segments
    if n < 2:
        raise ValueError(f"pivot Monte Carlo needs a chain with >= 2 segments, got n_segments={n}")
    eq = max(20000, 400 * n) if equilibration_moves is None else v.integer("equilibration_moves", equilibration_moves, 0)
    mpr = n if moves_per_record is None else v.integer("moves_per_record", moves_per_record, 1)
    v.in_range("target_acceptance", target_acceptance, 0.0, 1.0, lo_open=True, hi_open=True)
    d0 = v.in_range("initial_step_rad", initial_step_rad, 0.0, math.pi, lo_open=True)
    ev = v.nonnegative("excluded_volume_nm", excluded_volume_nm, "nm")
    if ev >= chain.segment_nm:
        raise ValueError(f"excluded_volume_nm must be < segment_nm = {chain.segment_nm:g} nm, got {ev:g} nm")
    records = max(1, math.ceil(samples / n_chains))
    elec = electrostatics.chain_kernel_args(chain.segment_nm) if electrostatics is not None else None
    t0 = time.perf_counter()
    parts = []
    # chains are run in groups so that progress can be shown; chain indices (streams) are global
    group = max(1, min(n_chains, 2 * max(1, threads or 2)))
    for first in range(0, n_chains, group):
        k = min(group, n_chains - first)
        parts.append(core.pivot_run(n, chain.segment_nm, chain.law_code, chain.g, k, eq, records, mpr, d0,
                                    target_acceptance, ev, seed, first, threads, elec))
        if progress is not None:
            progress(first + k, n_chains)
    elapsed = time.perf_counter() - t0
    r = np.concatenate([p["r"] for p in parts], axis=0)
    mc = np.concatenate([p["mean_cos"] for p in parts], axis=0)
    acc = np.concatenate([p["acceptance"] for p in parts])
    dfin = np.concatenate([p["d_final"] for p in parts])
    total = r.size
    r2 = r * r
    tau_r2 = integrated_autocorrelation_time(r2)

    def est(series: np.ndarray, tau: float | None = None) -> Estimate:
        t = integrated_autocorrelation_time(series) if tau is None else tau
        return Estimate(float(series.mean()), float(math.sqrt(2 * t * series.var(ddof=1) / series.size)))

    p_within = {}
    for a in radii:
        ind = (r < a).astype(float)
        hits = int(ind.sum())
        p_within[a] = est(ind, None if hits >= 50 else max(tau_r2, 0.5))
    edges = np.linspace(0.0, 1.0, bins + 1)
    hist = np.histogram(r.ravel() / chain.length_nm, bins=edges)[0].astype(float)
    dens, dens_se = _density(hist, total, edges, tau_r2)
    return EquilibriumResult(
        chain=chain, method="pivot", samples=int(total), seed=seed, elapsed_s=elapsed,
        r2_nm2=est(r2, tau_r2), mean_cos_bend=est(mc), p_within=p_within, bin_edges=edges, density=dens,
        density_stderr=dens_se, acceptance=float(acc.mean()), step_size_rad=float(dfin.mean()),
        autocorrelation_time=float(tau_r2),
        extra={"n_chains": n_chains, "records_per_chain": records, "moves_per_record": mpr,
               "equilibration_moves": eq, "excluded_volume_nm": ev,
               "electrostatics": None if electrostatics is None else electrostatics.describe(),
               "overlaps_rejected": int(sum(p["overlaps_rejected"] for p in parts)),
               "acceptance_per_chain": acc.tolist(), "step_size_per_chain_rad": dfin.tolist(),
               "r_series_nm": r},
    )


def closure_probability(chain: DiscreteWLC, radii_nm: Sequence[float] | float = DEFAULT_RADII_NM, *,
                        halves: int = 1 << 18, batches: int = 16, seed: int = 0, threads: int = 0,
                        head: int | None = None, progress: ProgressFn | None = None) -> dict[float, Estimate]:
    """P(R < a) by the split-chain estimator: exact, unbiased and efficient for rare closures.

    Parameters
    ----------
    chain : DiscreteWLC
    radii_nm : float or sequence of float
        Radii a in nm.
    halves : int
        Half chains grown per side and batch; each batch scores ``halves**2`` pairs.
    batches : int
        Independent batches (>= 2); the standard error is that of the batch means.
    seed, threads
        As for :func:`sample_direct`; results do not depend on ``threads``.
    head : int, optional
        Segments in the head half (default ceil(N / 2)).
    progress : callable, optional
        ``progress(done_batches, batches)``.

    Returns
    -------
    dict[float, Estimate]
        P(R < a) with its standard error for each radius.

    Notes
    -----
    With t_m the tangent of segment m = ``head``, the head (segments 1..m, grown backwards from t_m) and the
    tail (segments m+1..N, grown forwards) are conditionally independent given t_m, and by isotropy t_m can
    be fixed along z. For head end H and tail end T, R = H + T; counting the tail ends within a of -H on a
    cell grid scores all pairs at a cost proportional to the number of close pairs.
    """
    if not isinstance(chain, DiscreteWLC):
        raise TypeError(f"chain must be a DiscreteWLC, got {type(chain).__name__}")
    radii = v.positive_list("a_reac_nm", radii_nm, "nm")
    halves = v.integer("halves", halves, 1)
    batches = v.integer("batches", batches, 2)
    seed = v.seed("seed", seed)
    threads = v.threads("threads", threads)
    n = chain.n_segments
    m = (n + 1) // 2 if head is None else v.integer("head", head, 1, n)
    v.work(f"{batches} batches of 2 x halves={halves} half chains of {n} segments", 2.0 * batches * halves * n,
           "use fewer samples")
    # the kernel holds the ends of both sets of halves and a cell grid over them
    v.memory(f"the split-chain estimator with halves={halves}", 64.0 * halves + 96.0 * (n + 1),
             "use fewer samples")
    radii_arr = np.asarray(radii, dtype=float)
    counts = []
    for bi in range(batches):
        c = core.split_counts(n, chain.segment_nm, chain.law_code, chain.g, m, halves, radii_arr, seed, bi, 1, threads)
        counts.append(np.asarray(c, dtype=float))
        if progress is not None:
            progress(bi + 1, batches)
    pairs = float(halves) * (float(halves) if m < n else 1.0)
    p = np.array(counts) / pairs  # (batches, radii)
    return {a: Estimate(float(p[:, i].mean()), float(p[:, i].std(ddof=1) / math.sqrt(batches)))
            for i, a in enumerate(radii)}


def equilibrium(chain: DiscreteWLC, method: str = "split", samples: int = 1_000_000, *,
                radii_nm: Sequence[float] | float = DEFAULT_RADII_NM, seed: int = 0, threads: int = 0,
                bins: int = DEFAULT_BINS, excluded_volume_nm: float = 0.0, electrostatics: Any = None,
                progress: ProgressFn | None = None, **kwargs: Any) -> EquilibriumResult:
    """Equilibrium statistics of one chain by ``method`` ("direct", "pivot" or "split").

    ``"split"`` returns the direct sampler's density and moments (``samples`` chains) with P(R < a)
    replaced by the split-chain estimate (``samples`` half chains per side, in 16 batches, or in more batches of
    at most ``SPLIT_HALVES_CAP`` half chains each so that memory does not grow with ``samples``), which stays
    accurate where direct sampling sees few or no closures. Excluded volume requires ``"pivot"``.
    """
    method = v.choice("method", method, METHODS)
    if excluded_volume_nm and method != "pivot":
        raise ValueError(f"excluded_volume_nm={excluded_volume_nm:g} needs method='pivot' (got {method!r}): "
                         "direct and split growth sample the phantom chain")
    if electrostatics is not None and method != "pivot":
        raise ValueError(f"electrostatics needs method='pivot' (got {method!r}): direct and split growth "
                         "sample the phantom chain")
    if method == "pivot":
        return sample_pivot(chain, samples, radii_nm=radii_nm, seed=seed, threads=threads, bins=bins,
                            excluded_volume_nm=excluded_volume_nm, electrostatics=electrostatics,
                            progress=progress, **kwargs)
    res = sample_direct(chain, samples, radii_nm=radii_nm, seed=seed, threads=threads, bins=bins,
                        progress=None if method == "split" else progress, **kwargs)
    if method == "split":
        t0 = time.perf_counter()
        # halves per batch are capped so that memory stays flat in ``samples`` (the kernel holds every half
        # chain end of a batch): a larger run takes more batches of at most SPLIT_HALVES_CAP halves instead
        batches = max(16, -(-samples // SPLIT_HALVES_CAP))
        halves = max(1024, samples // batches)
        res.p_within = closure_probability(chain, radii_nm, halves=halves, batches=batches, seed=seed,
                                           threads=threads, progress=progress)
        res.method = "split"
        res.elapsed_s += time.perf_counter() - t0
        res.extra["split_halves_per_batch"] = halves
        res.extra["split_batches"] = batches
    return res


def result_to_dict(res: EquilibriumResult) -> dict[str, Any]:
    """Everything in a result as plain data (for HDF5/JSON writers)."""
    d = asdict(res)
    d["chain"] = res.chain.describe()
    return d


def closure_scan(lengths_lp: Sequence[float], radii_nm: Sequence[float] | float = DEFAULT_RADII_NM, *,
                 lp_nm: float = 50.0, segment_nm: float = 10.0, law: str = "quadratic",
                 stiffness: float | None = None, halves: int = 1 << 16, batches: int = 16, seed: int = 0,
                 threads: int = 0, progress: ProgressFn | None = None) -> dict[float, dict[str, np.ndarray]]:
    """P(R < a) against chain length (the inset of Figure 5a) with the split-chain estimator.

    Returns ``{a: {"length_lp": x, "value": p, "stderr": e}}``. Lengths are rounded to whole segments.
    """
    lengths = v.positive_list("length_lp", lengths_lp)
    radii = v.positive_list("a_reac_nm", radii_nm, "nm")
    out = {a: {"length_lp": [], "value": [], "stderr": []} for a in radii}
    for i, L in enumerate(lengths):
        n = max(1, round(L * lp_nm / segment_nm))
        chain = DiscreteWLC(n * segment_nm, segment_nm, lp_nm, law, stiffness)
        est = closure_probability(chain, radii, halves=halves, batches=batches, seed=seed, threads=threads)
        for a in radii:
            out[a]["length_lp"].append(chain.length_lp)
            out[a]["value"].append(est[a].value)
            out[a]["stderr"].append(est[a].stderr)
        if progress is not None:
            progress(i + 1, len(lengths))
    return {a: {k: np.asarray(val) for k, val in d.items()} for a, d in out.items()}

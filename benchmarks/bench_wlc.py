"""Worm-like chain equilibrium: dnarod's Rust kernels against plain vectorised NumPy, same run.

* direct sampler throughput (segments/s), N = 30;
* pivot moves/s for N = 30 (NumPy: many chains advanced in lock-step, one move each per step);
* time to 1 % relative standard error on P(R < 5 nm) at l = 3 l_p: split-chain estimator against the
  time plain direct sampling would need at its measured rate.
"""

from __future__ import annotations

import math
import time

import numpy as np

from dnarod.wlc import DiscreteWLC, closure_probability, sample_direct, sample_pivot


def _numpy_direct(chain: DiscreteWLC, n: int, rng: np.random.Generator) -> np.ndarray:
    """End-to-end distances of n chains, vectorised over chains (exact Rayleigh-rejection angles)."""
    g, N = chain.g, chain.n_segments
    t = np.tile([0.0, 0.0, 1.0], (n, 1))
    u = np.tile([1.0, 0.0, 0.0], (n, 1))
    w = np.tile([0.0, 1.0, 0.0], (n, 1))
    r = t.copy()
    for _ in range(N - 1):
        th = np.empty(n)
        todo = np.arange(n)
        while todo.size:
            x = np.sqrt(-2.0 * np.log1p(-rng.random(todo.size)) / g)
            ok = (x < math.pi) & (rng.random(todo.size) * x < np.sin(x))
            th[todo[ok]] = x[ok]
            todo = todo[~ok]
        phi = 2 * math.pi * rng.random(n)
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        cp, sp = np.cos(phi)[:, None], np.sin(phi)[:, None]
        a = cp * u + sp * w
        nn = -sp * u + cp * w
        t, u, w = c * t + s * a, -s * t + c * a, nn
        r += t
    return np.linalg.norm(r, axis=1) * chain.segment_nm


def _numpy_pivot(chain: DiscreteWLC, n_chains: int, steps: int, d: float, rng: np.random.Generator) -> float:
    """Pivot moves of n_chains chains in lock-step; returns the acceptance rate."""
    N, b, g = chain.n_segments, chain.segment_nm, chain.g
    x = np.zeros((n_chains, N + 1, 3))
    x[:, :, 2] = np.arange(N + 1) * b
    idx = np.arange(N + 1)
    acc = 0
    rows = np.arange(n_chains)
    for _ in range(steps):
        k = rng.integers(1, N, n_chains)
        fwd = rng.random(n_chains) < 0.5
        ax = rng.normal(size=(n_chains, 3))
        ax /= np.linalg.norm(ax, axis=1)[:, None]
        al = d * (2 * rng.random(n_chains) - 1)
        c, s = np.cos(al), np.sin(al)
        K = np.zeros((n_chains, 3, 3))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -ax[:, 2], ax[:, 1], -ax[:, 0]
        K = K - K.transpose(0, 2, 1)
        R = np.eye(3) + s[:, None, None] * K + (1 - c)[:, None, None] * (K @ K)
        pk = x[rows, k][:, None, :]
        mask = np.where(fwd[:, None], idx[None, :] > k[:, None], idx[None, :] < k[:, None])
        y = np.einsum("cij,cvj->cvi", R, x - pk) + pk
        y = np.where(mask[:, :, None], y, x)
        def angle(z):
            u1 = z[rows, k] - z[rows, k - 1]
            u2 = z[rows, k + 1] - z[rows, k]
            return np.arctan2(np.linalg.norm(np.cross(u1, u2), axis=1), np.einsum("ij,ij->i", u1, u2))
        de = 0.5 * g * (angle(y) ** 2 - angle(x) ** 2)
        ok = rng.random(n_chains) < np.exp(-np.maximum(de, 0))
        x = np.where(ok[:, None, None], y, x)
        acc += int(ok.sum())
    return acc / (n_chains * steps)


def run(quick: bool) -> list[dict]:
    rows = []
    rng = np.random.default_rng(0)
    ch30 = DiscreteWLC(300.0)

    # direct sampling throughput
    n_np = 20_000 if quick else 100_000
    t = time.perf_counter()
    _numpy_direct(ch30, n_np, rng)
    base = n_np * 30 / (time.perf_counter() - t)
    n = 2_000_000 if quick else 10_000_000
    sample_direct(ch30, 10_000, gyration=False)  # warm-up (thread pool, tables)
    t = time.perf_counter()
    sample_direct(ch30, n, gyration=False, correlation_lags=0)
    ours = n * 30 / (time.perf_counter() - t)
    rows.append({"name": "direct sampler, N=30 (2 cores)", "unit": "segments/s", "baseline": base, "value": ours,
                 "ratio": ours / base, "goal": ">= 1e8 segments/s",
                 "note": f"{ours:.3g} segments/s; baseline vectorised NumPy"})

    # pivot moves/s
    steps = 200 if quick else 1000
    t = time.perf_counter()
    _numpy_pivot(ch30, 256, steps, math.pi, rng)
    base = 256 * steps / (time.perf_counter() - t)
    recs = 20_000 if quick else 100_000
    t = time.perf_counter()
    res = sample_pivot(ch30, recs, n_chains=2, equilibration_moves=0)
    moves = res.samples * 30
    ours = moves / (time.perf_counter() - t)
    rows.append({"name": "pivot MC moves, N=30 (2 chains, 2 cores)", "unit": "moves/s", "baseline": base,
                 "value": ours, "ratio": ours / base, "note": "baseline: 256 chains in lock-step with NumPy"})

    # time to 1 % on P(R < 5 nm) at l = 3 l_p
    ch = DiscreteWLC(150.0)
    t = time.perf_counter()
    halves = 1 << 12
    while True:
        est = closure_probability(ch, [5.0], halves=halves, batches=16, seed=1)[5.0]
        if est.stderr <= 0.01 * est.value:
            break
        halves *= 2
    ours_t = time.perf_counter() - t
    # plain sampling needs (1 - p) / (p * 0.01^2) chains at its measured rate
    n_probe = 2_000_000
    t = time.perf_counter()
    sample_direct(ch, n_probe, radii_nm=[5.0], gyration=False, correlation_lags=0)
    rate = n_probe / (time.perf_counter() - t)
    p = est.value
    plain_t = (1 - p) / (p * 1e-4) / rate
    rows.append({"name": "time to 1% rel. error on P(R<5nm), l=3l_p", "unit": "s", "baseline": plain_t,
                 "value": ours_t, "ratio": plain_t / ours_t, "goal": "< 10 s",
                 "note": f"split estimator {ours_t:.2f} s (incl. doubling search, final {halves} halves/batch); "
                         f"P = {p:.4g}; plain direct sampling would need {plain_t:.0f} s"})
    return rows

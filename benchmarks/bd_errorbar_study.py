"""Are the standard errors of BD time averages right? Scatter of independent repeats against the reported stderr.

For each chain length, `repeats` independent runs (different seeds) of `simulate` with `trajectories` x
`duration_us` each. Reported: the rms reported stderr of <cos theta> and <R^2> (batch means over trajectories,
the estimator of `simulate`), the rms stderr the earlier windowed-autocorrelation estimator gives on the same
data, and the standard deviation of the repeats' means (the truth the stderr must match). The ratio
sd(repeats) / rms(stderr) must be 1 within its own uncertainty, about 1 / sqrt(2 (repeats - 1)).

    python benchmarks/bd_errorbar_study.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from dnarod.stats import integrated_autocorrelation_time
from dnarod.wlc import DiscreteWLC
from dnarod.wlc.bd import BeadRodModel, simulate


def windowed_stderr(series: np.ndarray) -> float:
    """The estimator used before: Sokal's automatic window on the trajectory-averaged ACF."""
    tau = integrated_autocorrelation_time(series)
    return float(math.sqrt(2 * tau * series.var(ddof=1) / series.size))


def study(length_lp: float, repeats: int, trajectories: int, duration_us: float, threads: int = 0) -> dict:
    m = BeadRodModel(DiscreteWLC(length_lp * 50.0))
    rows = {"cos": [], "r2": []}
    for k in range(repeats):
        res = simulate(m, duration_us, n_trajectories=trajectories, seed=1000 + k, threads=threads)
        for key, est, ser in (("cos", res.mean_cos_bend, res.mean_cos), ("r2", res.r2_nm2, res.r_nm**2)):
            rows[key].append((est.value, est.stderr, windowed_stderr(ser)))
    out = {"length_lp": length_lp, "repeats": repeats, "trajectories": trajectories, "duration_us": duration_us}
    for key, r in rows.items():
        a = np.array(r)
        sd = float(a[:, 0].std(ddof=1))
        new, old = float(np.sqrt(np.mean(a[:, 1] ** 2))), float(np.sqrt(np.mean(a[:, 2] ** 2)))
        out[key] = {"sd_of_repeats": sd, "rms_stderr_batch": new, "rms_stderr_windowed": old,
                    "ratio_batch": sd / new, "ratio_windowed": sd / old,
                    "ratio_uncertainty": 1.0 / math.sqrt(2 * (repeats - 1))}
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--threads", type=int, default=0)
    args = ap.parse_args()
    cases = [(2.0, 16, 8, 20.0), (6.0, 16, 8, 20.0)] if args.quick else [(2.0, 40, 8, 40.0), (6.0, 30, 8, 40.0)]
    for c in cases:
        print(json.dumps(study(*c, threads=args.threads)), flush=True)

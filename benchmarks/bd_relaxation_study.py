"""End-to-end relaxation time with and without RPY hydrodynamic interactions against chain length.

Estimator (`dnarod.wlc.relaxation.end_to_end_relaxation`): the end-to-end *vector* autocorrelation
C(t) = <R(t).R(0)> / <R^2> averaged over independent equilibrium trajectories (each >= 30-50 tau_1 long),
tau_1 from a weighted fit of ln C over 0.4 > C > 0.1, tau_int = int C dt; errors by jackknife over the
trajectories.

``--set flexible``: freely jointed bead-rod chains (stiffness 0, so the Kuhn length is b = 10 nm), N bonds,
freely draining (Leimkuhler-Matthews) and RPY (Ermak-McCammon, bead radius ``--radius-nm``, default b/4 =
2.5 nm, h* = (a/b) sqrt(3/pi) = 0.24). Times are also given in units of zeta b^2 / kT with the model's own bead
friction zeta, against the discrete Rouse time of the bead-spring chain with N + 1 beads,
tau_R = zeta b^2 / (12 kT sin^2(pi / (2 (N + 1)))) (-> zeta b^2 (N + 1)^2 / (3 pi^2 kT)).
``--set dna``: the DNA chains (b = 10 nm, l_p = 50 nm, l = ``--lengths`` l_p), default bead radii.

Prints JSON lines (append them to a file with ``>>``); one line per (chain, hydrodynamics). ``--summarise
FILE`` combines the runs of a file (inverse-variance weights) and fits the exponents of tau_1 ~ N^x.

The runs behind docs/wlc_bd.md ("Relaxation"), each appended to one file per set:

    python benchmarks/bd_relaxation_study.py --set flexible --segments 8,16,32 --hydro none            # seed 5
    python benchmarks/bd_relaxation_study.py --set flexible --segments 8,16 --hydro none --trajectories 32 --seed 6
    python benchmarks/bd_relaxation_study.py --set flexible --segments 8 --hydro rpy --rpy-speedup 1.5
    python benchmarks/bd_relaxation_study.py --set flexible --segments 16 --hydro rpy --rpy-speedup 1.5 \
        --tau-multiple 40
    python benchmarks/bd_relaxation_study.py --set flexible --segments 32 --hydro rpy --rpy-speedup 1.83 \
        --trajectories 8 --tau-multiple 25 --records-per-tau 40
    python benchmarks/bd_relaxation_study.py --summarise flexible.jsonl
    python benchmarks/bd_relaxation_study.py --set dna --lengths 1,2,4 --hydro none --tau-guess-us 4.3,34,170 \
        --tau-multiple 30 --dt-ns 2
    python benchmarks/bd_relaxation_study.py --set dna --lengths 1 --hydro rpy --tau-guess-us 4.5 \
        --tau-multiple 40 --dt-ns 1
    python benchmarks/bd_relaxation_study.py --set dna --lengths 2 --hydro rpy --tau-guess-us 22 --tau-multiple 30 \
        --trajectories 8 --dt-ns 1
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from dnarod.wlc import DiscreteWLC
from dnarod.wlc import hydro as hi
from dnarod.wlc.bd import BeadRodModel, IntegrationError, simulate
from dnarod.wlc.relaxation import end_to_end_relaxation

B_NM = 10.0


def rouse_tau_ns(model: BeadRodModel) -> float:
    """Slowest Rouse time of the bead-spring chain with the model's beads, friction and <R^2> = N b_eff^2."""
    n = model.chain.n_segments
    return model.friction * B_NM**2 / (12.0 * model.kT * math.sin(math.pi / (2 * (n + 1))) ** 2)


def linear_chain_times(n: int, hstar: float) -> tuple[float, float]:
    """(tau_1, tau_int) of R for the discrete (N + 1)-bead Rouse/Zimm chain with preaveraged Oseen interaction,
    in units of zeta b^2 / kT. dx = -K x dt + noise with K = 3 H A (A the Rouse matrix,
    H_ij = delta_ij + h* sqrt(2 / |i - j|) for i != j, h* = (a / b) sqrt(3 / pi)), equilibrium covariance
    Sigma = A^+ / 3: tau_1 = 1 / lambda_1(K), tau_int = e^T K^+ Sigma e / e^T Sigma e, e = x_N - x_0.
    h* = 0 gives tau_1 = 1 / (12 sin^2(pi / (2 (N + 1)))) and tau_int -> (pi^2 / 12) tau_1."""
    m = n + 1
    a = 2.0 * np.eye(m) - np.eye(m, k=1) - np.eye(m, k=-1)
    a[0, 0] = a[-1, -1] = 1.0
    d = np.abs(np.subtract.outer(np.arange(m), np.arange(m))).astype(float)
    h = np.eye(m) + hstar * np.sqrt(2.0 / np.where(d > 0, d, 1.0)) * (d > 0)
    lam, vec = np.linalg.eig(3.0 * h @ a)
    order = np.argsort(lam.real)
    lam, vec = lam.real[order], vec.real[:, order]
    left = np.linalg.inv(vec)
    e = np.zeros(m)
    e[0], e[-1] = -1.0, 1.0
    se = np.linalg.pinv(a) @ e / 3.0
    tau_int = float(sum((e @ vec[:, p]) * (left[p] @ se) / lam[p] for p in range(1, m)) / (e @ se))
    return float(1.0 / lam[1]), tau_int


def rigid_rod_tau_ns(model: BeadRodModel) -> float:
    """1 / (2 D_r) of the model's beads held straight: the rigid-rod limit of tau_1 (C = exp(-2 D_r t)).
    Rotational friction from the forces F = M^-1 v of the rotation v_i = omega x r_i; freely draining
    zeta_r = zeta b^2 N (N + 1) (N + 2) / 12."""
    n = model.chain.n_segments
    z = (np.arange(n + 1) - n / 2.0) * B_NM
    x = np.zeros((n + 1, 3))
    x[:, 2] = z
    v = np.zeros((n + 1, 3))
    v[:, 1] = -z                            # omega = x-hat
    if model.hydrodynamics == "rpy":
        f = np.linalg.solve(hi.rpy_matrix(x, model.bead_radius_nm, model.eta), v.ravel()).reshape(n + 1, 3)
    else:
        f = model.friction * v
    zeta_r = float(-np.sum(z * f[:, 1]))
    return zeta_r / (2.0 * model.kT)


def run(model_kw: dict, chain: DiscreteWLC, tau_guess_ns: float, args: argparse.Namespace, dt_ns: float) -> dict:
    for _ in range(3):          # halve dt when the bond projection falls back too often
        m = BeadRodModel(chain, dt_ns=dt_ns, **model_kw)
        dur = args.tau_multiple * tau_guess_ns / 1000.0
        rec = max(m.dt, tau_guess_ns / args.records_per_tau)
        t0 = time.perf_counter()
        try:
            r = simulate(m, dur, n_trajectories=args.trajectories, record_ns=rec, keep_positions=True,
                         seed=args.seed, threads=args.threads)
        except IntegrationError:
            dt_ns /= 2.0
            continue
        rvec = r.positions_nm[:, :, -1] - r.positions_nm[:, :, 0]
        rel = end_to_end_relaxation(rvec, r.record_ns)
        unit = m.friction * B_NM**2 / m.kT
        out = {"n_segments": chain.n_segments, "stiffness_kT": chain.g, "hydrodynamics": m.hydrodynamics,
               "scheme": m.scheme, "dt_ns": m.dt, "bead_radius_nm": m.bead_radius_nm, "zeta_b2_over_kT_ns": unit,
               "duration_us": r.duration_us, "record_ns": r.record_ns, **rel.summary(),
               "tau1_over_zeta_b2_kT": rel.tau1_ns.value / unit, "tau1_rouse_ns": rouse_tau_ns(m),
               "tau1_rigid_rod_ns": rigid_rod_tau_ns(m),
               "r2_nm2": r.r2_nm2.value, "wall_s": time.perf_counter() - t0}
        return out
    raise IntegrationError(f"the projection kept failing down to dt_ns = {dt_ns:g}")


def summarise(path: str) -> None:
    """Combine the runs of a JSON-lines file per (hydrodynamics, N) by inverse-variance weighting and fit the
    exponent x of tau_1 / (zeta b^2 / kT) ~ N^x (and ~ (N + 1)^x) by weighted least squares."""
    rows: dict[tuple[str, int], list[dict]] = {}
    with open(path) as f:
        for line in f:
            d = json.loads(line)
            rows.setdefault((d["hydrodynamics"], d["n_segments"]), []).append(d)
    by_hyd: dict[str, list[tuple[int, float, float]]] = {}
    for (hyd, n), ds in sorted(rows.items()):
        for key in ("tau1", "tau_int"):
            w = np.array([1.0 / d[key + "_stderr_ns"] ** 2 for d in ds])
            val = float(np.sum(w * [d[key + "_ns"] for d in ds]) / w.sum())
            se = float(w.sum() ** -0.5)
            unit = ds[0]["zeta_b2_over_kT_ns"]
            hstar = ds[0]["bead_radius_nm"] / B_NM * math.sqrt(3.0 / math.pi) if hyd == "rpy" else 0.0
            model_tau = linear_chain_times(n, hstar)[0 if key == "tau1" else 1]
            out = {"hydrodynamics": hyd, "n_segments": n, "estimator": key, "runs": len(ds),
                   "trajectories": sum(d["n_trajectories"] for d in ds), "ns": val, "stderr_ns": se,
                   "over_zeta_b2_kT": val / unit, "over_rouse": val / ds[0]["tau1_rouse_ns"],
                   "over_rouse_stderr": se / ds[0]["tau1_rouse_ns"], "model_over_zeta_b2_kT": model_tau,
                   "model": "Zimm (preaveraged Oseen)" if hstar else "Rouse", "hstar": hstar,
                   "over_model": val / unit / model_tau, "over_model_stderr": se / unit / model_tau}
            print(json.dumps(out))
            by_hyd.setdefault((hyd, key), []).append((n, val / unit, se / unit, model_tau))
    for (hyd, key), pts in by_hyd.items():
        if len(pts) < 2:
            continue
        n, y, se, mod = (np.array(a, dtype=float) for a in zip(*pts))
        coef, cov = np.polyfit(np.log(n), np.log(y), 1, w=y / se, cov="unscaled")
        # the same fit of the discrete model's times over the same N: its finite-N effective exponent
        x_model = np.polyfit(np.log(n), np.log(mod), 1, w=y / se)[0]
        print(json.dumps({"hydrodynamics": hyd, "estimator": key, "fit": "tau ~ N^x", "x": coef[0],
                          "x_stderr": float(np.sqrt(cov[0, 0])), "x_model_same_N": float(x_model),
                          "N": n.tolist()}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", choices=("flexible", "dna"), default="flexible")
    ap.add_argument("--segments", default="8,16,32")
    ap.add_argument("--lengths", default="1,2,4,6")
    ap.add_argument("--hydro", default="none,rpy")
    ap.add_argument("--radius-nm", type=float, default=2.5)
    ap.add_argument("--trajectories", type=int, default=16)
    ap.add_argument("--tau-multiple", type=float, default=50.0, help="trajectory length in guessed tau_1")
    ap.add_argument("--records-per-tau", type=float, default=50.0)
    ap.add_argument("--rpy-speedup", type=float, default=1.0,
                    help="guess tau_1(RPY) = tau_Rouse(RPY bead friction) / this (sets the run length)")
    ap.add_argument("--tau-guess-us", default="", help="DNA set: guessed tau_1 per length (us), comma separated")
    ap.add_argument("--dt-ns", type=float, default=0.0, help="DNA set: time step (default 1 ns FD, 0.5 ns RPY)")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--summarise", metavar="JSONL", help="only combine and fit the lines of this file")
    args = ap.parse_args()
    if args.summarise:
        summarise(args.summarise)
        return
    hyds = args.hydro.split(",")
    if args.set == "flexible":
        for n in map(int, args.segments.split(",")):
            chain = DiscreteWLC(n * B_NM, segment_nm=B_NM, lp_nm=B_NM / 2, stiffness=0.0)
            for hyd in hyds:
                kw = {"hydrodynamics": hyd}
                if hyd == "rpy":
                    kw.update(scheme="ermak-mccammon", hydro_radius_nm=args.radius_nm)
                guess = rouse_tau_ns(BeadRodModel(chain, **kw)) / (args.rpy_speedup if hyd == "rpy" else 1.0)
                print(json.dumps(run(kw, chain, guess, args, 0.5 if hyd == "none" else 1.0)), flush=True)
    else:
        guesses = [float(g) * 1000.0 for g in args.tau_guess_us.split(",")] if args.tau_guess_us else None
        for i, L in enumerate(map(float, args.lengths.split(","))):
            chain = DiscreteWLC(L * 50.0)
            for hyd in hyds:
                kw = {"hydrodynamics": hyd}
                guess = guesses[i] if guesses else 1000.0 * L**2
                out = run(kw, chain, guess, args, args.dt_ns or (1.0 if hyd == "none" else 0.5))
                out["length_lp"] = L
                print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()

"""J factors (issue 13): harmonic time per length, the ring curve, MC time to 5 % at 300 bp, the lac loop.

* harmonic frame J of a 300-bp ring (1-bp resolution, Lk classes summed): seconds per length (goal < 0.5 s);
* the ring curve 150-600 bp at 1-bp steps: the harmonic time of every 25th length, times 25 (goal < 2 min);
* MC frame J at 300 bp: the time to 5 % relative error extrapolated from a short run (error ~ t^-1/2) of
  the split-chain estimator with the compiled sampler, against (same run, same windows) the plain
  tolerance-window sampler and the split estimator with the NumPy sampler: the speed-ups;
* the anharmonic (importance-sampled) correction of the 300-bp frame J: seconds and relative error;
* the tilted split MC on the lac clamps (case 2, 86 bp): seconds and relative error;
* the lac loop (LacA case 2): seconds per spacing with continuation.

``--study``: the corrected ring table of docs/jfactor.md (section 3), written to results/jfactor/.

Run: .venv/bin/python benchmarks/run.py bench_jfactor [--quick]
"""

from __future__ import annotations

import time

import numpy as np

from dnarod.jfactor.chain import dna_chain
from dnarod.jfactor.harmonic import harmonic_j
from dnarod.jfactor.lacloop import lac_j
from dnarod.jfactor.mc import default_windows, mc_j, rust_sampler_available


def _time_to(res, seconds: float, rel: float = 0.05) -> float:
    """Seconds to reach ``rel`` relative error at the measured rate (inf without a usable error)."""
    if res.j_per_nm3 <= 0 or res.stderr_per_nm3 <= 0:
        return float("inf")
    return seconds * (res.stderr_per_nm3 / (rel * res.j_per_nm3)) ** 2


def _mc(ch, sampler: str, method: str, n: int, batches: int) -> tuple[object, float]:
    # the default windows (at 300 bp: 3.1-8.2 nm, 0.225-0.6 rad); the session-4 bench used 3-9 nm, 0.2-0.6 rad
    # (4 windows): same run, 12 x 1e5 half chains, 6.2 % in 29 s vs 7.0 % in 33 s (docs/jfactor.md section 7)
    er, et = default_windows(ch)
    t = time.perf_counter()
    r = mc_j(ch, "frame", method=method, samples=n, batches=batches, eps_r_nm=er, eps_t_rad=et, seed=1,
             sampler=sampler, threads=2)
    return r, time.perf_counter() - t


def run(quick: bool) -> list[dict]:
    rows = []
    ch = dna_chain(300)
    harmonic_j(ch, "frame")  # warm-up
    t = time.perf_counter()
    harmonic_j(ch, "frame")
    th = time.perf_counter() - t
    rows.append({"name": "harmonic frame J, 300 bp", "unit": "s/length", "baseline": 0.5, "value": th,
                 "ratio": 0.5 / th, "goal": "< 0.5 s per length", "note": f"{th:.3g} s (baseline: the goal)"})
    step = 75 if quick else 25
    t = time.perf_counter()
    for n in range(150, 601, step):
        harmonic_j(dna_chain(n), "frame")
    curve = (time.perf_counter() - t) * step
    rows.append({"name": "harmonic ring curve 150-600 bp at 1 bp (every %d-th length x %d)" % (step, step),
                 "unit": "s", "baseline": 120.0, "value": curve, "ratio": 120.0 / curve, "goal": "< 120 s"})
    n = 20_000 if quick else 100_000
    sampler = "rust" if rust_sampler_available() else "numpy"
    split, ts = _mc(ch, sampler, "split", n, 4)
    t_split = _time_to(split, ts)
    plain, tp = _mc(ch, sampler, "plain", 4 * n, 4)
    t_plain = _time_to(plain, tp)
    rows.append({"name": f"MC frame J to 5 %, 300 bp: split ({sampler}) vs plain window ({sampler})", "unit": "s",
                 "baseline": t_plain, "value": t_split, "ratio": t_plain / t_split if np.isfinite(t_plain) else
                 float("inf"), "goal": "< 120 s", "note": f"split {t_split:.3g} s ({n} half chains x 4 batches, "
                 f"J = {split.j_per_nm3:.3g} +- {split.stderr_per_nm3:.2g} nm^-3 in {ts:.3g} s); plain "
                 f"{t_plain:.3g} s ({plain.counts.tolist() if plain.counts.size else ''})"})
    if sampler == "rust":
        ns = n // 5
        num, tn = _mc(ch, "numpy", "split", ns, 4)
        t_num = _time_to(num, tn)
        rows.append({"name": "MC frame J to 5 %, 300 bp: split, rust vs numpy sampler", "unit": "s",
                     "baseline": t_num, "value": t_split, "ratio": t_num / t_split, "goal": "",
                     "note": f"numpy {t_num:.3g} s ({ns} half chains x 4 batches in {tn:.3g} s)"})
    from dnarod.jfactor.anharmonic import anharmonic_j
    t = time.perf_counter()
    a = anharmonic_j(ch, "frame", samples=200 if quick else 1000, seed=1)
    ta = time.perf_counter() - t
    rows.append({"name": "anharmonic frame J, 300 bp (harmonic x importance-sampled factor, Lk classes)",
                 "unit": "s", "baseline": t_split, "value": ta, "ratio": t_split / ta,
                 "note": f"J = {a.j_per_nm3:.4g} +- {a.stderr_per_nm3:.2g} nm^-3 "
                         f"({100 * a.stderr_per_nm3 / a.j_per_nm3:.1f} %); baseline: the split MC's time to 5 %"})
    from dnarod.jfactor.lacloop import lac_target, lac_loop_chain
    from dnarod.jfactor.loops import loop_j
    from dnarod.jfactor.tilted import tilted_mc_j
    lch, ltg = lac_loop_chain(73), lac_target(2)
    lres, _ = loop_j(lch, ltg)
    t = time.perf_counter()
    tm = tilted_mc_j(lch, "frame", {c.label: c.theta for c in lres.classes}, target=ltg,
                     samples=5_000 if quick else 20_000, batches=6, seed=1)
    tt = time.perf_counter() - t
    rows.append({"name": "tilted split MC, lac case 2, 86 bp (E* = 18 kT)", "unit": "s", "baseline": float("nan"),
                 "value": tt, "ratio": float("nan"),
                 "note": f"J = {tm.j_per_nm3:.4g} +- {tm.stderr_per_nm3:.2g} nm^-3 "
                         f"({100 * tm.stderr_per_nm3 / tm.j_per_nm3:.0f} %), {tm.classes[0]['pairs']} closing pairs; "
                         "the plain split sees none"})
    lac_j(86, case=2)  # the homotopy at the first spacing
    t = time.perf_counter()
    lac_j(range(86, 96 if quick else 106), case=2)
    tl = (time.perf_counter() - t) / (10 if quick else 20)
    rows.append({"name": "lac loop J, case 2, per spacing (continuation)", "unit": "s/spacing", "baseline": 1.0,
                 "value": tl, "ratio": 1.0 / tl, "goal": "", "note": "baseline: 1 s"})
    return rows


def study_anharmonic(samples: int = 1000, path: str = "results/jfactor/anharmonic_study.json") -> list[dict]:
    """The harmonic J and its importance-sampled anharmonic correction on rings of 150-500 bp (the table of
    docs/jfactor.md, section 3): per length and constraint, harmonic and corrected J (M), the factors per Lk
    class, failed projections, effective sample fractions and seconds. Writes ``path`` (atomic) as it goes."""
    from dnarod import io
    from dnarod.jfactor.anharmonic import anharmonic_j
    from dnarod.units import PER_NM3_TO_MOLAR
    rows = []
    for n, cons in [(150, "position"), (200, "position"), (200, "tangent"), (300, "tangent"), (150, "frame"),
                    (200, "frame"), (300, "frame"), (400, "frame"), (500, "frame")]:
        t = time.perf_counter()
        a = anharmonic_j(dna_chain(n), cons, samples=samples, seed=11)
        rows.append({"length_bp": n, "constraint": cons, "harmonic_j_M": a.harmonic_j_per_nm3 * PER_NM3_TO_MOLAR,
                     "j_M": a.j_per_nm3 * PER_NM3_TO_MOLAR, "j_stderr_M": a.stderr_per_nm3 * PER_NM3_TO_MOLAR,
                     "classes": a.classes, "uncorrected_weight": a.uncorrected_weight,
                     "seconds": time.perf_counter() - t})
        print(rows[-1], flush=True)
        io.write_json(path, rows)
    return rows


if __name__ == "__main__":
    import sys
    if "--study" in sys.argv:
        study_anharmonic()
    else:
        for r in run(True):
            print(r)

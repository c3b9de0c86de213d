"""Monte Carlo J factors of the discrete twisted chain: tolerance windows extrapolated to zero width.

Estimator
---------
For a closure constraint c and a window W_eps around the closed frame g = e (positions |r| < eps_r; the
tangent within eps_t of e3; or the rotation angle of Q below eps_t),

    J_c(eps) = f_c P(g_n in W_eps) / vol_c(W_eps),

with vol_pos = 4/3 pi eps_r^3, vol_tan = vol_pos 2 pi (1 - cos eps_t) (solid angle), vol_frame = vol_pos
8 pi (eps_t - sin eps_t) (Haar volume of rotations by less than eps_t; the whole group is 8 pi^2), and
f_pos = 1, f_tan = 4 pi, f_frame = 8 pi^2. J_c(eps) = J_c + b eps^2 + O(eps^4) (the windows are symmetric,
so the first-order terms of the density cancel): each batch fits a + b eps^2 (or + c eps^4) over the windows
(weights proportional to the window volume, i.e. to the expected counts) and the batches' intercepts give the
mean and the batch-means standard error.

Default windows (:func:`default_windows`): the closed ring carries the bending moment
lambda = 2 pi l_p / L (kT/rad), so near closure the end-tangent density goes like exp(lambda . omega), averaged
over the ring's orbit I0(lambda |omega|): J(eps) is convex on the angular scale 1 / lambda. The largest
angular window is eps_t = min(1.85 / lambda, 0.6 rad) (0.6 rad from 300 bp up, 0.40 rad at 200 bp, 0.30 rad
at 150 bp), where the eps^4 term moves the quadratic intercept by < 1-2 % (measured, docs/jfactor.md);
the position radii are 0.03-0.08 L. ``MCResult.curvature`` is 1 - J(0) / J(eps_max) of the fit; when it
exceeds :data:`MAX_CURVATURE` by 2 of its standard errors mc_j warns that the windows are too wide for the
curvature seen.

Samplers
--------
* ``plain``: whole free chains; P = (closed chains in W) / chains.
* ``split``: the first k and the last n - k steps sampled separately from g = e; every pair (a, b) is a
  chain g_n = g_a g_b, and P = (pairs in W) / (N_a N_b). |r_a + Q_a r_b| = |r_b - y_a| with
  y_a = -Q_a^T r_a, so a k-d tree on the points y_a and r_b finds the pairs whose positions close;
  their orientations are then tested. N^2 pairs from 2N samples is the speed-up.
* frame constraint, ``twist="fourier"``: Haar measure factorises as dOmega(t) dphi (tangent, swing-twist
  angle), so J_frame = J_tan 2 pi p(phi = 0 | r = 0, t = e3); the conditional twist density at zero is
  estimated from every chain in the (position, tangent) window by its Fourier series (no twist window).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import warnings

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from dnarod import _validate as V
from dnarod.jfactor.chain import TwistedChain, sample_end_frames
from dnarod.jfactor.rotations import quat_to_matrix

try:  # the compiled sampler (src/jfactor); NumPy is the fallback and the reference
    from dnarod._core import jfactor_end_frames as _rust_end_frames
except ImportError:  # pragma: no cover - an extension built before the sampler existed
    _rust_end_frames = None

__all__ = ["CONSTRAINTS", "SAMPLERS", "FITS", "MAX_CURVATURE", "MCResult", "default_windows", "window_intercepts",
           "window_volume", "orientation_factor", "mc_j", "window_counts",
           "split_window_counts", "twist_kernel", "end_frames", "rust_sampler_available"]

CONSTRAINTS = ("position", "tangent", "frame")
SAMPLERS = ("auto", "numpy", "rust")
FITS = ("quadratic", "quartic")
# 1 - J(0) / J(eps_max) above which the quadratic fit's neglected eps^4 term is no longer small: at 200 bp
# (tangent) a window set with 0.46 gave an intercept 5.6(30) % low, sets with <= 0.40 agreed with
# harmonic x E[W] to < 1 sigma (docs/jfactor.md, section 4)
MAX_CURVATURE = 0.4
# largest angular window x the ring's bending moment 2 pi l_p / L (kT/rad): see default_windows
WINDOW_MOMENT_PRODUCT = 1.85
MAX_DEFAULT_EPS_T_RAD = 0.6


def rust_sampler_available() -> bool:
    """True when the extension has the compiled end-frame sampler."""
    return _rust_end_frames is not None


def _use_rust(sampler: str) -> bool:
    V.choice("sampler", sampler, list(SAMPLERS))
    if sampler == "rust" and _rust_end_frames is None:
        raise RuntimeError("sampler='rust' needs dnarod._core built with the J-factor sampler (src/jfactor)")
    return sampler == "rust" or (sampler == "auto" and _rust_end_frames is not None)


def end_frames(chain: TwistedChain, size: int, seed: int, stream: int, threads: int = 0
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """End frames (Q (size, 3, 3), r (size, 3) nm) of ``size`` free chains from the compiled sampler: rayon
    over blocks of 1024 chains, each with its own xoshiro stream from (seed, stream, block), so the frames are
    the same for any ``threads`` (0: all cores). Same distribution as
    :func:`dnarod.jfactor.chain.sample_end_frames`.
    """
    if _rust_end_frames is None:
        raise RuntimeError("the compiled J-factor sampler is not built (dnarod._core, src/jfactor)")
    q, r = _rust_end_frames(np.ascontiguousarray(chain.stiffness), np.ascontiguousarray(chain.theta0),
                            float(chain.ds_nm), V.integer("size", size, 1), int(seed) % 2**64, int(stream),
                            V.integer("threads", threads, 0))
    return quat_to_matrix(np.ascontiguousarray(q.T)), r


def orientation_factor(constraint: str) -> float:
    """1, 4 pi or 8 pi^2: J is the density of the closed state over that of a randomly oriented end."""
    V.choice("constraint", constraint, list(CONSTRAINTS))
    return {"position": 1.0, "tangent": 4 * np.pi, "frame": 8 * np.pi**2}[constraint]


def default_windows(chain: TwistedChain, count: int = 5) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Default paired windows (eps_r nm, eps_t rad) for ``chain``: ``count`` windows scaled by
    linspace(0.375, 1) of the largest, eps_r,max = 0.08 L and eps_t,max = min(1.85 / lambda, 0.6 rad) with
    lambda = 2 pi l_p / L the closed ring's bending moment (kT/rad; l_p = ds x the harmonic mean of the bending
    stiffnesses): J(eps) is convex on the scale 1 / lambda, so the angular windows shrink with the length
    where the closure is stiff (0.30 rad at 150 bp, 0.40 at 200 bp, 0.6 from 300 bp up for DNA).
    """
    count = V.integer("count", count, 1)
    L = chain.length_nm
    k = chain.stiffness
    lp_nm = float(np.mean(2 * k[:, 0] * k[:, 1] / (k[:, 0] + k[:, 1]))) * chain.ds_nm
    moment = 2 * np.pi * lp_nm / L
    s = np.linspace(0.375, 1.0, count) if count > 1 else np.ones(1)
    return s * 0.08 * L, s * min(WINDOW_MOMENT_PRODUCT / moment, MAX_DEFAULT_EPS_T_RAD)


def window_volume(constraint: str, eps_r_nm: NDArray[np.float64], eps_t_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """Volume of the window in d^3r (x dOmega, x Haar dR): nm^3 (x sr, x the Haar unit of total 8 pi^2)."""
    V.choice("constraint", constraint, list(CONSTRAINTS))
    er, et = np.asarray(eps_r_nm, dtype=float), np.asarray(eps_t_rad, dtype=float)
    vol = 4.0 / 3.0 * np.pi * er**3
    if constraint == "tangent":
        vol = vol * 2 * np.pi * (1 - np.cos(et))
    elif constraint == "frame":
        vol = vol * 8 * np.pi * (et - np.sin(et))
    return vol


@dataclass
class MCResult:
    """J (nm^-3) extrapolated to zero window, its batch-means standard error and the per-window values."""

    constraint: str
    method: str
    j_per_nm3: float
    stderr_per_nm3: float
    eps_r_nm: NDArray[np.float64]
    eps_t_rad: NDArray[np.float64]
    j_window: NDArray[np.float64]          # (windows,) mean over batches of J(eps)
    j_window_stderr: NDArray[np.float64]
    batch_j: NDArray[np.float64]           # (batches,) intercepts
    samples: int                           # chains (plain) or half chains of each kind (split) per batch
    batches: int
    # (windows,) window hits summed over batches; zeros for the Fourier frame estimator (weighted, not counted)
    counts: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    fit: str = "quadratic"
    batch_j_window: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))  # (batches, windows)
    curvature: float = 0.0                 # 1 - J(0) / J(eps_max) of the fit to the batch means
    curvature_stderr: float = 0.0
    fit_weights: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))  # (windows,) window volumes

    def summary(self) -> dict[str, Any]:
        return {"constraint": self.constraint, "method": self.method, "j_per_nm3": self.j_per_nm3,
                "stderr_per_nm3": self.stderr_per_nm3, "eps_r_nm": self.eps_r_nm.tolist(),
                "eps_t_rad": self.eps_t_rad.tolist(), "j_window_per_nm3": self.j_window.tolist(),
                "counts": self.counts.tolist(), "samples": self.samples, "batches": self.batches,
                "fit": self.fit, "curvature": self.curvature,
                "curvature_stderr": self.curvature_stderr}


def _orientation_ok(constraint: str, Q: NDArray[np.float64], eps_t: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(pairs, windows) mask of closure orientations Q (pairs, 3, 3) inside each angular window."""
    if constraint == "position":
        return np.ones((Q.shape[0], eps_t.size), dtype=bool)
    if constraint == "tangent":
        ang = np.arccos(np.clip(Q[:, 2, 2], -1.0, 1.0))
    else:
        ang = np.arccos(np.clip(0.5 * (np.trace(Q, axis1=1, axis2=2) - 1.0), -1.0, 1.0))
    return ang[:, None] < eps_t[None, :]


def window_counts(constraint: str, Q: NDArray[np.float64], r: NDArray[np.float64], eps_r: NDArray[np.float64],
                  eps_t: NDArray[np.float64], twist_order: int = 0) -> NDArray[np.float64]:
    """Counts (windows,) of end frames (Q (N, 3, 3), r (N, 3) nm) inside each window around e.

    twist_order M > 0 (frame only): the window is the tangent one and each frame counts D_M(phi) (see
    :func:`twist_kernel`) instead of 1.
    """
    d = np.linalg.norm(r, axis=1)
    near = d < eps_r.max()
    cons = "tangent" if twist_order else constraint
    ok = (d[near, None] < eps_r[None, :]) & _orientation_ok(cons, Q[near], eps_t)
    if twist_order:
        return (ok * twist_kernel(Q[near], twist_order)[:, None]).sum(axis=0)
    return ok.sum(axis=0)


def split_window_counts(constraint: str, Qa: NDArray[np.float64], ra: NDArray[np.float64], Qb: NDArray[np.float64],
                        rb: NDArray[np.float64], eps_r: NDArray[np.float64], eps_t: NDArray[np.float64],
                        twist_order: int = 0) -> NDArray[np.float64]:
    """Counts (windows,) of the pairs (a, b) whose joined frame g_a g_b lies inside each window around e."""
    ya = -np.einsum("nji,nj->ni", Qa, ra)  # Q_a^T r_a
    ta, tb = cKDTree(ya), cKDTree(rb)
    if constraint == "position":
        return np.asarray(ta.count_neighbors(tb, np.nextafter(eps_r, 0.0), cumulative=True), dtype=np.int64)
    pairs = ta.sparse_distance_matrix(tb, float(eps_r.max()), output_type="ndarray")
    i, j, d = pairs["i"], pairs["j"], pairs["v"]
    if constraint == "tangent" or twist_order:
        cz = np.einsum("pk,pk->p", Qa[i, 2, :], Qb[j, :, 2])  # e3 . Q_a Q_b e3
        ang = np.arccos(np.clip(cz, -1.0, 1.0))
    else:
        tr = np.einsum("pkl,plk->p", Qa[i], Qb[j])
        ang = np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
    ok = (d[:, None] < eps_r[None, :]) & (ang[:, None] < eps_t[None, :])
    if twist_order:
        sel = ok.any(axis=1)
        wgt = np.zeros(d.size)
        wgt[sel] = twist_kernel(np.einsum("pkl,plm->pkm", Qa[i[sel]], Qb[j[sel]]), twist_order)
        return (ok * wgt[:, None]).sum(axis=0)
    return ok.sum(axis=0)

def twist_kernel(Q: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    """D_M(phi) = 1 + 2 sum_{m=1}^M cos(m phi) of the twist phi = 2 atan2(q_z, q_w) of rotations Q (p, 3, 3).

    Swing-twist: Q = Q_swing Rz(phi) with Q_swing the least rotation taking e3 to Q e3, and Haar measure is
    dOmega(t) dphi; so 2 pi p(phi = 0 | r, t) is the mean of D_M(phi) over the closed pairs, exact once the
    conditional twist density has no Fourier modes above M (its modes fall like exp(-m^2 sigma_phi^2 / 2)).
    """
    w = 0.5 * np.sqrt(np.maximum(1 + Q[:, 0, 0] + Q[:, 1, 1] + Q[:, 2, 2], 0.0))
    z4 = Q[:, 1, 0] - Q[:, 0, 1]                       # 4 w q_z
    phi = 2 * np.arctan2(z4, 4 * w * w)                # atan2(q_z, q_w) with the common factor 4 w >= 0
    m = np.arange(1, order + 1)
    return 1 + 2 * np.cos(phi[:, None] * m[None, :]).sum(axis=1)


def _fit(j: NDArray[np.float64], eps: NDArray[np.float64], w: NDArray[np.float64], fit: str = "quadratic"
         ) -> NDArray[np.float64]:
    """Weighted least-squares coefficients of j = a + b eps^2 (+ c eps^4 for ``quartic``); fewer windows than
    coefficients lower the order (a single window: j itself)."""
    order = min(3 if fit == "quartic" else 2, eps.size)
    X = np.stack([eps ** (2 * p) for p in range(order)], axis=1)
    sw = np.sqrt(w / w.max())
    coef, *_ = np.linalg.lstsq(X * sw[:, None], j * sw, rcond=None)
    return coef


def _extrapolate(j: NDArray[np.float64], eps: NDArray[np.float64], w: NDArray[np.float64],
                 fit: str = "quadratic") -> float:
    """Weighted least-squares intercept a of j = a + b eps^2 (+ c eps^4)."""
    return float(_fit(j, eps, w, fit)[0])


def window_intercepts(res: MCResult, select: Sequence[int] | None = None, fit: str | None = None
                      ) -> NDArray[np.float64]:
    """Per-batch intercepts (batches,) nm^-3 of ``res`` refitted on the windows ``select`` (indices; default
    all) with ``fit`` (default the run's): e.g. the extrapolation from the inner half of the window set, paired
    batch by batch with the full set's (the same pairs), to check that J converges as the windows shrink."""
    idx = np.arange(res.eps_r_nm.size) if select is None else np.asarray(select, dtype=int)
    if idx.size == 0 or idx.min() < 0 or idx.max() >= res.eps_r_nm.size:
        raise ValueError(f"select must index the {res.eps_r_nm.size} windows, got {list(idx)}")
    V.choice("fit", fit or res.fit, list(FITS))
    er, vol = res.eps_r_nm[idx], res.fit_weights[idx]
    return np.array([_extrapolate(jw[idx], er / er.max(), vol, fit or res.fit) for jw in res.batch_j_window])


def _to_target(Q: NDArray[np.float64], r: NDArray[np.float64], target: Any
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Frames g moved by G^-1 (G = target), so that windows around e are windows around G."""
    if target is None:
        return Q, r
    Qc, rc = np.asarray(target.Q, float), np.asarray(target.r_nm, float)
    return np.einsum("ji,njk->nik", Qc, Q), (r - rc) @ Qc


def mc_j(chain: TwistedChain, constraint: str = "frame", *, method: str = "split", samples: int = 100_000,
         batches: int = 8, eps_r_nm: Sequence[float] | None = None, eps_t_rad: Sequence[float] | None = None,
         twist: str = "fourier", twist_order: int = 8, seed: int = 0, sampler: str = "auto",
         threads: int = 0, target: Any = None, fit: str = "quadratic") -> MCResult:
    """Monte Carlo ring-closure J factor (nm^-3) of ``chain`` for ``constraint``.

    Parameters
    ----------
    chain : TwistedChain
        The chain (closure: g_n = g_0 = e).
    constraint : {"position", "tangent", "frame"}
    method : {"split", "plain"}
    samples : int
        Chains (plain) or half chains of each half (split) per batch.
    batches : int
        Independent batches (>= 2) for the batch-means error.
    eps_r_nm, eps_t_rad : sequences of float
        Position radii (nm) and angular tolerances (rad) of the windows, paired (same length); default
        :func:`default_windows` (5 windows, eps_r 0.03-0.08 L, eps_t up to min(1.85 L / (2 pi l_p), 0.6 rad)).
    twist : {"fourier", "window"}
        Frame constraint only: ``fourier`` uses the tangent window and estimates the density of the end
        twist at zero from all the tangent-closed chains by its Fourier series up to ``twist_order``
        (:func:`twist_kernel`): J_frame = J_tan 2 pi p(phi = 0 | closed r, t); ``window`` uses the
        rotation-angle window.
    seed : int
        Seed; the batches use independent streams spawned from it (``numpy.random.SeedSequence``).
    sampler : {"auto", "numpy", "rust"}
        Free-chain sampler: NumPy (PCG64 per batch) or the compiled one (:func:`end_frames`; the same frames
        for any ``threads``); ``auto`` takes rust when it is built.
    threads : int
        Threads of the compiled sampler (0: all cores).
    fit : {"quadratic", "quartic"}
        Each batch's extrapolation: a + b eps^2, or a + b eps^2 + c eps^4 (less biased for wide windows,
        noisier). A RuntimeWarning is issued when 1 - J(0) / J(eps_max) exceeds :data:`MAX_CURVATURE` by two
        standard errors (windows too wide for the curvature of J(eps)).
    target : dnarod.jfactor.harmonic.Target, optional
        Closure frame G = (Q_c, r_c) (default the ring's identity): the windows are taken around G, i.e. the
        first half (or the whole chain) is moved by G^-1: G^-1 g_a = (Q_c^T Q_a, Q_c^T (r_a - r_c)).
    """
    rust = _use_rust(sampler)
    V.choice("constraint", constraint, list(CONSTRAINTS))
    V.choice("method", method, ["split", "plain"])
    V.choice("twist", twist, ["fourier", "window"])
    twist_order = V.integer("twist_order", twist_order, 1)
    samples = V.integer("samples", samples, 1)
    batches = V.integer("batches", batches, 2)
    V.choice("fit", fit, list(FITS))
    dr, dt = default_windows(chain, 5 if eps_r_nm is None else len(eps_r_nm))
    er = np.asarray(eps_r_nm if eps_r_nm is not None else dr, dtype=float)
    et = np.asarray(eps_t_rad if eps_t_rad is not None else dt, dtype=float)
    if er.shape != et.shape or er.ndim != 1 or np.any(er <= 0) or np.any(et <= 0) or np.any(et > np.pi):
        raise ValueError(f"eps_r_nm (> 0 nm) and eps_t_rad (in (0, pi]) must be paired 1-d sequences, got "
                         f"{er.tolist()} and {et.tolist()}")
    if method == "split" and chain.n_steps < 3:
        raise ValueError(f"the split method needs n_steps >= 3, got {chain.n_steps}")
    vol = window_volume(constraint, er, et)
    f = orientation_factor(constraint)
    streams = np.random.SeedSequence(V.integer("seed", seed, 0)).spawn(batches)
    jb = np.empty((batches, er.size))
    counts = np.zeros(er.size, dtype=np.int64)
    k = chain.n_steps // 2
    fourier = constraint == "frame" and twist == "fourier"
    if fourier:
        vol = window_volume("tangent", er, et)
    for b, ss in enumerate(streams):
        rng = np.random.default_rng(ss)
        key = int(ss.generate_state(1, dtype=np.uint64)[0])

        def frames(ch: TwistedChain, stream: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
            return end_frames(ch, samples, key, stream, threads) if rust else sample_end_frames(ch, samples, rng)
        if method == "plain":
            Q, r = _to_target(*frames(chain, 0), target)
            c = window_counts(constraint, Q, r, er, et, twist_order if fourier else 0)
            pairs = float(samples)
        else:
            Qa, ra = _to_target(*frames(chain.subchain(0, k), 0), target)
            Qb, rb = frames(chain.subchain(k, chain.n_steps), 1)
            c = split_window_counts(constraint, Qa, ra, Qb, rb, er, et, twist_order if fourier else 0)
            pairs = float(samples) ** 2
        counts += np.rint(c).astype(np.int64) if not fourier else 0
        jb[b] = f * c / (pairs * vol) / (2 * np.pi if fourier else 1.0)
    scale = np.max(er)
    intercepts = np.array([_extrapolate(jb[b], er / scale, vol, fit) for b in range(batches)])
    # curvature: the share of J at the widest window that the eps^2 (+ eps^4) terms make, 1 - a / J_fit(eps_max);
    # from the batch means, its error from the batches' own values (warn only when it is clearly too large)
    coef = _fit(jb.mean(axis=0), er / scale, vol, fit)
    with np.errstate(divide="ignore", invalid="ignore"):  # a batch with no pair in any window: nan, no warning
        curv_b = np.array([1 - c[0] / np.sum(c) for c in (_fit(jb[b], er / scale, vol, fit) for b in range(batches))])
    curvature = float(1 - coef[0] / np.sum(coef)) if np.sum(coef) > 0 else float("nan")
    curv_se = float(np.std(curv_b, ddof=1) / np.sqrt(batches))
    if er.size > 1 and np.isfinite(curvature) and curvature - 2 * curv_se > MAX_CURVATURE:
        warnings.warn(f"mc_j: the eps^2 term makes {curvature:.0%} (+- {curv_se:.0%}) of J at the widest window "
                      f"(eps_r_nm = {er.max():.3g}, eps_t_rad = {et.max():.3g}), more than {MAX_CURVATURE:.0%}: the "
                      "windows are too wide for the curvature of J(eps) and the intercept may be biased low; pass "
                      "smaller windows (default_windows) or fit='quartic'", RuntimeWarning, stacklevel=2)
    return MCResult(constraint, method, float(intercepts.mean()),
                    float(intercepts.std(ddof=1) / np.sqrt(batches)), er, et, jb.mean(axis=0),
                    jb.std(axis=0, ddof=1) / np.sqrt(batches), intercepts, samples, batches, counts, fit, jb,
                    curvature, curv_se, vol)

"""Brownian dynamics of the freely draining bead-rod worm-like chain (seed paper eq. 4.3; Hinch 1994).

N + 1 beads of Stokes friction xi = 6 pi eta r_fric are joined by N rigid bonds of length b:

    xi dx_k/dt = f_k^bend + f_k^metric + f_k^stoc + T_k u_k - T_{k-1} u_{k-1}

with the bending force of eq. (4.2), the Fixman metric pseudo-force (so that the chain samples the same
flexible-chain equilibrium as the Monte Carlo samplers), Brownian forces obeying the fluctuation-dissipation
relation, and constraint tensions from tridiagonal systems (O(N) per step). Two time-stepping schemes:

``"leimkuhler-matthews"`` (default)
    One force evaluation per step, Brownian increments averaged over consecutive steps, projection on the
    bond constraints along the bond directions at the start of the step. Second order for equilibrium
    averages: at b = 10 nm the bias of <cos theta> is below its 5e-4 standard error up to dt = 2 ns.
``"midpoint"``
    Hinch's predictor-corrector (the paper's). First order: <cos theta> is biased by +3.5e-3 per ns of dt
    at b = 10 nm (see ``docs/wlc_bd.md`` for the time-step study).

Bead friction (Klenin et al. 1998's choice): r_fric makes the total drag of the N + 1 beads equal to that of
a straight cylinder of the chain's length L and the DNA hydrodynamic diameter d (2.4 nm). With the
orientation-averaged translational friction of a cylinder (Tirado & Garcia de la Torre 1979),

    zeta_cyl = 3 pi eta L / (ln p + nu(p)),  p = L / d,  nu = 0.312 + 0.565 / p - 0.100 / p^2,
    (N + 1) 6 pi eta r_fric = zeta_cyl   =>   r_fric = L / (2 (N + 1) (ln p + nu)).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from dnarod import _core
from dnarod import _validate as v
from dnarod.stats import Estimate, batch_counts, batch_means_estimate, integrated_autocorrelation_time, trajectory_batch_means
from dnarod.units import (
    DEFAULT_TEMPERATURE_K,
    DEFAULT_VISCOSITY_MPA_S,
    DNA_HYDRODYNAMIC_DIAMETER_NM,
    MPA_S_TO_PN_NS_PER_NM2,
    kT_pN_nm,
)
from dnarod.wlc import hydro as hi
from dnarod.wlc.chain import DiscreteWLC

SCHEMES = ("leimkuhler-matthews", "midpoint", "ermak-mccammon")
_SCHEME_CODE = {"midpoint": 0, "leimkuhler-matthews": 1, "ermak-mccammon": 2}
MAX_FALLBACK_FRACTION = 1e-4
MIN_FALLBACKS_JUDGED = 20
MIN_RECORDS = 10
"""Fewest records per trajectory of :func:`simulate` (its error bars come from the recorded series)."""
"""The fallback rate is judged only once at least this many fallbacks have been seen (Poisson noise)."""
"""Largest tolerated fraction of steps that needed the substep fallback before dt is declared too large."""
ACCURATE_STEP_FRACTION = 0.3
"""Largest dt as a fraction of the explicit stability limit xi b^2 / (8 g kT). Measured (b = 10 nm, l_p = 50 nm,
N = 15 and 30, 4 x 20000 steps): both schemes have no fallback at dt <= 0.18 of the limit (2 ns), and more
than 1e-4 of steps fall back at 0.4 (5 ns: 6e-4 to 5e-2; <cos theta> biased by up to +0.03). The bound is
checked before a run, so that a short run cannot pass where a long one would fail."""
DEFAULT_DT_NS = 1.0
"""Default time step for b = 10 nm (scaled as b^2 for other segment lengths); see docs/wlc_bd.md."""
DEFAULT_DT_EM_NS = 0.25
"""Default time step of the (first-order) Ermak-McCammon scheme for b = 10 nm; see the time-step study."""
WCA_BH_RATIO = 1.015605420225217
"""Barker-Henderson diameter of the segment repulsion U = 4 kT [(sigma/d)^12 - (sigma/d)^6] + kT (d < 2^(1/6)
sigma) in units of sigma: integral_0^(2^(1/6)) (1 - exp(-U)) dx (scipy quad)."""
KIRKWOOD_SAMPLES = 4000
"""Exact-sampler configurations behind ``com_diffusion_kirkwood_nm2_per_ns`` with hydrodynamic interactions."""

ProgressFn = Callable[[int, int], None]


class IntegrationError(RuntimeError):
    """The integrator failed (constraints could not be satisfied or numbers became non-finite)."""


@dataclass(frozen=True)
class BeadRodModel:
    """The freely draining bead-rod chain and its integrator settings.

    Parameters
    ----------
    chain : DiscreteWLC
        Geometry and bending energy (eq. 4.2).
    temperature_K : float
        Temperature in K (default ``dnarod.units.DEFAULT_TEMPERATURE_K``); kT = k_B T.
    viscosity_mPa_s : float
        Solvent viscosity in mPa s (= pN ns / nm^2), default 1.
    hydrodynamic_diameter_nm : float
        Diameter of the cylinder whose drag the beads reproduce (default 2.4 nm).
    dt_ns : float, optional
        Time step in ns; default 1 ns x (b / 10 nm)^2 (0.25 ns x (b / 10 nm)^2 for Ermak-McCammon).
    scheme : {"leimkuhler-matthews", "midpoint", "ermak-mccammon"}, optional
        Default "leimkuhler-matthews"; with ``hydrodynamics="rpy"`` only "ermak-mccammon" (the default there)
        handles a configuration-dependent mobility.
    metric : bool
        Include the Fixman metric pseudo-force (default True). Without it the chain samples the
        rigid-constraint ensemble (<cos theta> = 0.809 instead of 0.8187 at b = 10 nm, l_p = 50 nm).
    electrostatics : dnarod.electrostatics.DebyeHuckel, optional
        Screened segment-segment repulsion (forces from ``DebyeHuckel.chain_kernel_args``).
    hydrodynamics : {"none", "rpy"}
        "none" (default): freely draining beads of friction xi. "rpy": Rotne-Prager-Yamakawa hydrodynamic
        interactions between beads of radius ``hydro_radius_nm`` (:mod:`dnarod.wlc.hydro`).
    hydro_radius_nm : float, optional
        RPY bead radius; default :func:`dnarod.wlc.hydro.matched_bead_radius` (the straight chain then has the
        cylinder's diffusion coefficient, as the freely draining chain has).
    excluded_volume_nm : float
        Excluded volume between non-adjacent segments (0 = phantom chain, default): a steep smooth repulsion
        of the closest segment-segment distance (WCA form, eps = kT) whose Barker-Henderson diameter is this
        hard-core diameter, so that it stands for the hard segments of the pivot Monte Carlo
        (``sample_pivot(..., excluded_volume_nm=...)``); must be < b.
    noise_method : {"auto", "cholesky", "lanczos"}
        Correlated noise with RPY: Cholesky factor each step, or the Lanczos square root (relative tolerance
        ``lanczos_tol``, Cholesky fallback when it does not converge in 100 iterations); "auto" picks Lanczos
        from ``hydro.LANCZOS_FROM_BEADS`` beads on.

    Notes
    -----
    The runs (:func:`simulate`, :func:`dnarod.wlc.looping.first_passage`,
    :func:`dnarod.wlc.ffs.ffs_closure_time`) share what this class provides: :attr:`kernel` (the compiled
    model, built once), :meth:`integrate` (a kernel call with its errors and its fallback rate judged),
    :meth:`reaction_radius` and :meth:`max_steps`.
    """

    chain: DiscreteWLC
    temperature_K: float = DEFAULT_TEMPERATURE_K
    viscosity_mPa_s: float = DEFAULT_VISCOSITY_MPA_S
    hydrodynamic_diameter_nm: float = DNA_HYDRODYNAMIC_DIAMETER_NM
    dt_ns: float | None = None
    scheme: str | None = None
    metric: bool = True
    electrostatics: Any = None
    hydrodynamics: str = "none"
    hydro_radius_nm: float | None = None
    noise_method: str = "auto"
    lanczos_tol: float = 1e-6
    excluded_volume_nm: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.chain, DiscreteWLC):
            raise TypeError(f"chain must be a DiscreteWLC, got {type(self.chain).__name__}")
        v.choice("hydrodynamics", self.hydrodynamics, hi.HYDRODYNAMICS)
        v.choice("noise_method", self.noise_method, hi.NOISE_METHODS)
        v.in_range("lanczos_tol", self.lanczos_tol, 0.0, 0.1, lo_open=True)
        ev = v.nonnegative("excluded_volume_nm", self.excluded_volume_nm, "nm")
        if ev >= self.chain.segment_nm:
            raise ValueError(f"excluded_volume_nm must be < segment_nm = {self.chain.segment_nm:g} nm, got {ev:g}")
        if self.scheme is None:
            object.__setattr__(self, "scheme", "ermak-mccammon" if self.hydrodynamics == "rpy" else "leimkuhler-matthews")
        if self.hydrodynamics == "rpy" and self.scheme != "ermak-mccammon":
            raise ValueError(f"scheme must be 'ermak-mccammon' with hydrodynamics='rpy' (the only scheme for a "
                             f"configuration-dependent mobility), got {self.scheme!r}")
        if self.hydro_radius_nm is not None:
            r = v.positive("hydro_radius_nm", self.hydro_radius_nm, "nm")
            if r > 0.5 * self.chain.segment_nm:
                raise ValueError(f"hydro_radius_nm must be <= b/2 = {0.5 * self.chain.segment_nm:g} nm, got {r:g}")
        v.positive("temperature_K", self.temperature_K, "K")
        v.positive("viscosity_mPa_s", self.viscosity_mPa_s, "mPa s")
        v.positive("hydrodynamic_diameter_nm", self.hydrodynamic_diameter_nm, "nm")
        v.choice("scheme", self.scheme, SCHEMES)
        if self.dt_ns is not None:
            dt = v.positive("dt_ns", self.dt_ns, "ns")
            if dt > self.stability_limit_ns:
                raise ValueError(f"dt_ns={dt:g} ns exceeds the stability limit of this chain, about "
                                 f"{self.stability_limit_ns:.3g} ns (xi b^2 / (8 g kT)); use a smaller dt_ns")
        self.friction  # noqa: B018  (validates the drag formula's range)

    @property
    def kT(self) -> float:
        """Thermal energy in pN nm."""
        return kT_pN_nm(self.temperature_K)

    @property
    def eta(self) -> float:
        """Viscosity in pN ns / nm^2."""
        return self.viscosity_mPa_s * MPA_S_TO_PN_NS_PER_NM2

    @cached_property
    def stokes_radius_nm(self) -> float:
        """The freely draining bead's Stokes radius r_fric (the cylinder drag shared by the N + 1 beads)."""
        zeta = hi.cylinder_friction(self.chain.length_nm, self.hydrodynamic_diameter_nm, self.viscosity_mPa_s)
        return zeta / (self.chain.n_segments + 1) / (6.0 * math.pi * self.eta)

    @cached_property
    def bead_radius_nm(self) -> float:
        """Hydrodynamic bead radius: r_fric freely draining, the RPY radius with hydrodynamic interactions."""
        if self.hydrodynamics != "rpy":
            return self.stokes_radius_nm
        if self.hydro_radius_nm is not None:
            return float(self.hydro_radius_nm)
        return hi.matched_bead_radius(self.chain.n_segments, self.chain.segment_nm, self.stokes_radius_nm)

    @property
    def friction(self) -> float:
        """Bead (self) friction xi = 6 pi eta a in pN ns / nm."""
        return 6.0 * math.pi * self.eta * self.bead_radius_nm

    @property
    def bead_diffusion_nm2_per_ns(self) -> float:
        return self.kT / self.friction

    @property
    def com_diffusion_expected_nm2_per_ns(self) -> float:
        """Expected (short-time) centre-of-mass diffusion coefficient: exactly kT / ((N + 1) xi) freely
        draining; with RPY the equilibrium average of the constrained chain's value
        (:attr:`com_diffusion_constrained`), slightly below the Kirkwood one (:attr:`com_diffusion_kirkwood`)."""
        if self.hydrodynamics == "rpy":
            return self.com_diffusion_constrained.value
        return self.kT / ((self.chain.n_segments + 1) * self.friction)

    @cached_property
    def com_diffusion_constrained(self) -> Estimate:
        """:func:`dnarod.wlc.hydro.constrained_kirkwood` over the exact-sampler configurations of
        :attr:`com_diffusion_kirkwood` (RPY; freely draining: exact)."""
        if self.hydrodynamics != "rpy":
            return self.com_diffusion_kirkwood
        return hi.constrained_kirkwood(self._kirkwood_configurations, self.bead_radius_nm, self.eta, self.kT)

    @cached_property
    def _kirkwood_configurations(self) -> np.ndarray:
        return initial_configurations(self.chain, np.arange(KIRKWOOD_SAMPLES, dtype=np.uint64), seed=0)

    @cached_property
    def com_diffusion_kirkwood(self) -> Estimate:
        """Kirkwood D_com (nm^2/ns) for this mobility averaged over ``KIRKWOOD_SAMPLES`` exact-sampler
        configurations (seed 0), with its standard error (zero freely draining, where it is exact)."""
        if self.hydrodynamics != "rpy":
            return Estimate(self.kT / ((self.chain.n_segments + 1) * self.friction), 0.0)
        return hi.kirkwood_average(self._kirkwood_configurations, self.bead_radius_nm, self.eta, self.kT)

    @property
    def noise_code(self) -> int:
        """0: Cholesky, 1: Lanczos (``noise_method="auto"``: Lanczos from ``LANCZOS_FROM_BEADS`` beads on)."""
        if self.noise_method == "auto":
            return int(self.chain.n_segments + 1 >= hi.LANCZOS_FROM_BEADS)
        return int(self.noise_method == "lanczos")

    @property
    def stability_limit_ns(self) -> float:
        """Explicit-step stability limit of the bending modes, xi b^2 / (8 g kT) (largest eigenvalue
        of the discrete bending Hessian is 16 g kT / b^2)."""
        g = max(self.chain.g, 1e-3)
        return self.friction * self.chain.segment_nm**2 / (8.0 * g * self.kT)

    @property
    def dt(self) -> float:
        """The time step in ns."""
        # the steep excluded-volume repulsion needs the short step too (0.5 ns failed in the projection)
        base = DEFAULT_DT_EM_NS if self.scheme == "ermak-mccammon" or self.excluded_volume_nm > 0 else DEFAULT_DT_NS
        return float(self.dt_ns) if self.dt_ns is not None else base * (self.chain.segment_nm / 10.0) ** 2

    @cached_property
    def kernel(self) -> Any:
        """The compiled model (``dnarod._core.BdModel``) with this chain and integrator, built once.

        Its methods ``equilibrium``, ``first_passage``, ``ffs_flux`` and ``ffs_trials`` run independent
        trajectories; call them through :meth:`integrate`.
        """
        c = self.chain
        elec = None if self.electrostatics is None else self.electrostatics.chain_kernel_args(c.segment_nm)
        hydro = None
        if self.scheme == "ermak-mccammon":
            hydro = (int(self.hydrodynamics == "rpy"), self.bead_radius_nm, self.eta, self.noise_code,
                     float(self.lanczos_tol), 100)
        ev = (self.excluded_volume_nm / WCA_BH_RATIO, 1.0) if self.excluded_volume_nm > 0 else None
        return _core.BdModel(c.n_segments, c.segment_nm, c.law_code, c.g, self.kT, self.friction, self.dt,
                             self.metric, _SCHEME_CODE[str(self.scheme)], elec, hydro, ev)

    def __getstate__(self) -> dict[str, Any]:
        # the compiled kernel does not pickle (Dask ships models to workers): it is rebuilt there on first use
        state = dict(self.__dict__)
        state.pop("kernel", None)
        state.pop("_kirkwood_configurations", None)
        return state

    @property
    def accurate_step_limit_ns(self) -> float:
        """Largest accepted time step (ns): ``ACCURATE_STEP_FRACTION`` of :attr:`stability_limit_ns`."""
        return ACCURATE_STEP_FRACTION * self.stability_limit_ns

    def check_step(self) -> None:
        """Raise :class:`IntegrationError` when dt is above :attr:`accurate_step_limit_ns`: judged from the
        chain and the step alone, the same for a run of any length."""
        if self.dt > self.accurate_step_limit_ns * (1 + 1e-12):
            raise IntegrationError(
                f"dt_ns={self.dt:g} ns is too large for this chain: the stability limit about "
                f"{self.stability_limit_ns:.3g} ns (xi b^2 / (8 g kT)), accurate steps at most "
                f"{self.accurate_step_limit_ns:.3g} ns ({ACCURATE_STEP_FRACTION:g} of it; beyond, the bond projection "
                f"fails in more than {MAX_FALLBACK_FRACTION:g} of steps and <cos theta> is biased): reduce dt_ns")

    def integrate(self, run: Callable[..., dict], *args: Any) -> dict:
        """Call a run of :attr:`kernel` (e.g. ``model.integrate(model.kernel.first_passage, ...)``).

        A failed step (constraints not satisfied, non-finite positions) becomes an :class:`IntegrationError`
        that names dt and the stability limit, and the fallback rate of the call is judged by
        :meth:`check_fallbacks` from the per-trajectory ``fallbacks`` and ``steps`` of the result.

        Returns
        -------
        dict
            The kernel's result.
        """
        self.check_step()
        try:
            d = run(*args)
        except RuntimeError as exc:
            raise IntegrationError(f"{exc}; dt_ns={self.dt:g} ns, stability limit about "
                                   f"{self.stability_limit_ns:.3g} ns (xi b^2 / (8 g kT)): reduce dt_ns") from None
        self.check_fallbacks(int(np.sum(d["fallbacks"])), int(np.sum(d["steps"])))
        return d

    def check_fallbacks(self, fallbacks: int, steps: int) -> None:
        """Raise :class:`IntegrationError` when more than ``MAX_FALLBACK_FRACTION`` of ``steps`` needed the
        substep fallback (a time step too large for the chain); judged only from ``MIN_FALLBACKS_JUDGED``
        fallbacks on."""
        # a handful of fallbacks in a short run is chance, not a too-large step (at the 2 ns of Figure 5b the
        # rate is ~1e-6 per step): judge the rate only on enough of them
        if steps > 0 and fallbacks >= MIN_FALLBACKS_JUDGED and fallbacks > MAX_FALLBACK_FRACTION * steps:
            raise IntegrationError(
                f"the bond projection failed in {fallbacks} of {steps} steps (more than {MAX_FALLBACK_FRACTION:g}): "
                f"dt_ns={self.dt:g} ns is too large for this chain (stability limit about {self.stability_limit_ns:.3g} ns, "
                "accurate steps are several times smaller): reduce dt_ns")

    def reaction_radius(self, a_reac_nm: float) -> float:
        """The reaction radius a (nm) of loop closure, validated: positive and below the contour length."""
        a = v.positive("a_reac_nm", a_reac_nm, "nm")
        if a >= self.chain.length_nm:
            raise ValueError(f"a_reac_nm must be < the contour length {self.chain.length_nm:g} nm, got {a:g}")
        return a

    def max_steps(self, time_ms: float, name: str = "max_time_ms") -> int:
        """The number of steps (>= 1) that covers ``time_ms`` milliseconds (validated as ``name``)."""
        t = v.positive(name, time_ms, "ms")
        return max(1, math.ceil(t * 1e6 / self.dt))

    def describe(self) -> dict[str, Any]:
        return {**self.chain.describe(), "temperature_K": self.temperature_K, "viscosity_mPa_s": self.viscosity_mPa_s,
                "hydrodynamic_diameter_nm": self.hydrodynamic_diameter_nm, "dt_ns": self.dt, "scheme": self.scheme,
                "metric": self.metric, "hydrodynamics": self.hydrodynamics, "excluded_volume_nm": self.excluded_volume_nm, "bead_radius_nm": self.bead_radius_nm,
                "friction_pN_ns_per_nm": self.friction,
                **({"noise_method": self.noise_method, "lanczos_tol": self.lanczos_tol}
                   if self.hydrodynamics == "rpy" else {}),
                "kT_pN_nm": self.kT, "stability_limit_ns": self.stability_limit_ns,
                "electrostatics": None if self.electrostatics is None else self.electrostatics.describe()}


def initial_configurations(chain: DiscreteWLC, indices: np.ndarray, seed: int, min_r_nm: float = 0.0,
                           threads: int = 0) -> np.ndarray:
    """Independent equilibrium configurations (len(indices), N+1, 3) in nm, exact sampler, |R| > min_r_nm.

    Configuration i comes from its own random stream (seed, i): the same index always gives the same chain.
    """
    idx = np.ascontiguousarray(indices, dtype=np.uint64)
    flat = _core.wlc_configurations(chain.n_segments, chain.segment_nm, chain.law_code, chain.g, seed, idx,
                                    float(min_r_nm), threads)
    return np.asarray(flat).reshape(len(idx), chain.n_segments + 1, 3)


def start_configurations(model: BeadRodModel, indices: np.ndarray, seed: int, min_r_nm: float = 0.0,
                         threads: int = 0) -> np.ndarray:
    """Equilibrium start configurations of the runs: :func:`initial_configurations`, and with excluded volume
    the exact phantom chains conditioned on no two non-adjacent segments closer than the hard-core diameter
    (the equilibrium of hard segments, which the steep repulsion stands for): start i takes the first
    overlap-free candidate among the indices i, i + 2^40, i + 2 * 2^40, ... (reproducible per index)."""
    idx = np.ascontiguousarray(indices, dtype=np.uint64)
    x = initial_configurations(model.chain, idx, seed, min_r_nm, threads)
    D = model.excluded_volume_nm
    if D <= 0:
        return x
    for k, i in enumerate(idx):
        for attempt in range(1, 100_001):
            if not _core.polyline_overlaps(np.ascontiguousarray(x[k]).ravel(), D):
                break
            cand = np.array([int(i) + (attempt << 40)], dtype=np.uint64)
            x[k] = initial_configurations(model.chain, cand, seed, min_r_nm, 1)[0]
        else:
            raise ValueError(f"no overlap-free start among 1e5 phantom chains for excluded_volume_nm={D:g}")
    return x


@dataclass
class BDEquilibriumResult:
    """Time averages of Brownian dynamics runs.

    Attributes
    ----------
    model : BeadRodModel
    duration_us : float
        Simulated time per trajectory.
    n_trajectories : int
    record_ns : float
        Time between records.
    mean_cos_bend, r2_nm2, com_diffusion_nm2_per_ns : Estimate
        Standard errors from batch means over the independent trajectories (``dnarod.stats.trajectory_batch_means``:
        one batch per trajectory from 8 trajectories on, else equal blocks of each trajectory); they see the
        slow tail of the autocorrelation that a windowed autocorrelation time cuts off.
    max_bond_rel_error : float
        Largest |bond length - b| / b seen at any record.
    bin_edges, density, density_stderr : ndarray
        Time-averaged P(R/l; l).
    r_nm, mean_cos, com_nm : ndarray
        The recorded series, shape (trajectories, records[, 3]).
    positions_nm : ndarray or None
        (trajectories, records, N+1, 3) when requested.
    elapsed_s : float
    """

    model: BeadRodModel
    duration_us: float
    n_trajectories: int
    record_ns: float
    mean_cos_bend: Estimate
    r2_nm2: Estimate
    com_diffusion_nm2_per_ns: Estimate
    max_bond_rel_error: float
    bin_edges: np.ndarray
    density: np.ndarray
    density_stderr: np.ndarray
    r_nm: np.ndarray
    mean_cos: np.ndarray
    com_nm: np.ndarray
    positions_nm: np.ndarray | None
    elapsed_s: float
    tau_int_records: float = 0.0

    def summary(self) -> dict[str, Any]:
        """The JSON summary of ``dnarod wlc bd`` (keys fixed by the public interface; electrostatic runs add
        ``ionic_strength_mM`` and ``debye_length_nm``)."""
        out = {
            "length_lp": self.model.chain.length_lp, "n_segments": self.model.chain.n_segments,
            "dt_ns": self.model.dt, "duration_us": self.duration_us,
            "mean_cos_bend": self.mean_cos_bend.value, "mean_cos_bend_stderr": self.mean_cos_bend.stderr,
            "r2_mean_nm2": self.r2_nm2.value, "r2_stderr_nm2": self.r2_nm2.stderr,
            "com_diffusion_nm2_per_ns": self.com_diffusion_nm2_per_ns.value,
            "com_diffusion_stderr_nm2_per_ns": self.com_diffusion_nm2_per_ns.stderr,
            "com_diffusion_expected_nm2_per_ns": self.model.com_diffusion_expected_nm2_per_ns,
            "com_diffusion_kirkwood_nm2_per_ns": self.model.com_diffusion_kirkwood.value,
            "hydrodynamics": self.model.hydrodynamics, "bead_radius_nm": self.model.bead_radius_nm,
            "viscosity_mPa_s": self.model.viscosity_mPa_s, "temperature_K": self.model.temperature_K,
            "scheme": self.model.scheme,
            "max_bond_rel_error": self.max_bond_rel_error, "elapsed_s": self.elapsed_s,
        }
        if self.model.electrostatics is not None:
            out["ionic_strength_mM"] = self.model.electrostatics.ionic_strength_mM
            out["debye_length_nm"] = self.model.electrostatics.debye_length_nm
        return out


def _com_diffusion(com: np.ndarray, record_steps: int, dt: float, scheme: str, window_steps: int = 100) -> Estimate:
    """D from centre-of-mass displacements over windows of records.

    With the Leimkuhler-Matthews scheme the Brownian increments of consecutive steps overlap, so a window
    of m steps has variance 2 D dt (m - 1/2) per component instead of 2 D dt m; windows of >= 100 steps
    keep the correlation of neighbouring windows (1 / (4 m)) negligible.
    """
    per = max(1, math.ceil(window_steps / record_steps))
    disp = com[:, per::per] - com[:, :-per:per] if com.shape[1] > per else np.empty((0, 0, 3))
    m = per * record_steps
    eff = m - 0.5 if scheme == "leimkuhler-matthews" else m
    sq = np.sum(disp**2, axis=-1)
    if sq.size < 2:
        return Estimate(float("nan"), float("nan"))
    # error from the scatter of the per-trajectory (batch) values, like every other BD time average: with
    # hydrodynamic interactions the COM mobility depends on the configuration and windows are not independent
    est = batch_means_estimate(sq)
    scale = 1.0 / (6.0 * dt * eff)
    return Estimate(est.value * scale, est.stderr * scale)


def _batch_histograms(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Fractions of the records of each batch (as ``trajectory_batch_means`` cuts them) in each bin."""
    nc, nt = x.shape
    per = batch_counts(nc, nt)
    L = nt // per
    blocks = x[:, :per * L].reshape(nc * per, L)
    return np.stack([np.histogram(row, bins=edges)[0] / L for row in blocks])


def simulate(model: BeadRodModel, duration_us: float, *, n_trajectories: int = 4, record_ns: float | None = None,
             equilibrated_start: bool = True, seed: int = 0, threads: int = 0, bins: int = 100,
             keep_positions: bool = False, chunk_us: float | None = None, com_window_ns: float | None = None,
             progress: ProgressFn | None = None) -> BDEquilibriumResult:
    """Equilibrium Brownian dynamics: time averages over ``n_trajectories`` independent runs.

    Parameters
    ----------
    model : BeadRodModel
    duration_us : float
        Simulated time per trajectory in microseconds.
    n_trajectories : int
        Independent trajectories (run in parallel); results do not depend on ``threads``.
    record_ns : float, optional
        Sampling interval (default max(dt, 10 ns)), rounded to whole steps.
    equilibrated_start : bool
        Start from exact equilibrium configurations (default) rather than straight chains.
    seed, threads, bins
    keep_positions : bool
        Also return all recorded bead positions (memory: trajectories x records x (N+1) x 3 floats).
    chunk_us : float, optional
        Simulated time per kernel call (progress granularity; fixed by the run, so results depend on it
        only through the random streams, never on the thread count). Default: the whole duration.
    com_window_ns : float, optional
        Time window of the centre-of-mass displacements behind D_com (default 100 steps; rounded up to whole
        records).
    progress : callable, optional

    Returns
    -------
    BDEquilibriumResult

    Raises
    ------
    IntegrationError
        When the constraints fail or numbers become non-finite; the message names dt and the stability limit.
    """
    dur = v.positive("duration_us", duration_us, "us")
    ntr = v.integer("n_trajectories", n_trajectories, 1)
    seed = v.seed("seed", seed)
    threads = v.threads("threads", threads)
    bins = v.integer("bins", bins, 1)
    model.check_step()
    dt = model.dt
    rec = max(dt, 10.0) if record_ns is None else v.positive("record_ns", record_ns, "ns")
    rec_steps = max(1, round(rec / dt))
    com_win = 100 if com_window_ns is None else max(1, round(v.positive("com_window_ns", com_window_ns, "ns") / dt))
    n_rec = round(dur * 1000.0 / dt / rec_steps)
    if n_rec < MIN_RECORDS:
        raise ValueError(f"duration_us={dur:g} us holds {n_rec} record(s) of record_ns={rec_steps * dt:g} ns (dt_ns="
                         f"{dt:g}); at least {MIN_RECORDS} are needed for averages with error bars: lengthen "
                         "duration_us or shorten record_ns")
    total_steps = n_rec * rec_steps
    per = max(1, math.ceil(com_win / rec_steps))   # records per window of the centre-of-mass diffusion
    if ntr * ((n_rec - 1) // per) < 2:
        raise ValueError(f"duration_us={dur:g} us is too short for the centre-of-mass diffusion estimate: it needs at "
                         f"least 2 windows of {per * rec_steps} steps ({per * rec_steps * dt:g} ns) over the {ntr} "
                         "trajectories: lengthen duration_us or run more trajectories")
    n = model.chain.n_segments
    v.work(f"{ntr} trajectories of {total_steps} steps of {n + 1} beads", 10.0 * ntr * total_steps * (n + 1),
           "shorten duration_us or the chain")
    per_record = 8.0 * ntr * (5 + (3 * (n + 1) if keep_positions else 0))
    v.memory(f"the records of {ntr} trajectories x {n_rec} records" + (" with positions" if keep_positions else ""),
             per_record * n_rec * 2 + 8.0 * bins + 48.0 * ntr * (n + 1),
             "record less often (record_ns), run shorter or keep no positions")
    if chunk_us is None:
        chunk_steps = total_steps
    else:
        chunk_steps = max(rec_steps, round(v.positive("chunk_us", chunk_us, "us") * 1000.0 / dt / rec_steps) * rec_steps)
    idx = np.arange(ntr, dtype=np.uint64)
    if equilibrated_start:
        x = start_configurations(model, idx, seed, 0.0, threads)
    else:
        x = np.zeros((ntr, n + 1, 3))
        x[:, :, 2] = np.arange(n + 1) * model.chain.segment_nm
    parts: list[dict] = []
    t0 = time.perf_counter()
    done, chunk = 0, 0
    while done < total_steps:
        steps = min(chunk_steps, total_steps - done)
        d = model.integrate(model.kernel.equilibrium, steps, rec_steps, seed, idx, np.ascontiguousarray(x),
                            keep_positions, threads, chunk)
        parts.append(d)
        x = np.asarray(d["last"])
        done += steps
        chunk += 1
        if progress is not None:
            progress(done, total_steps)
    elapsed = time.perf_counter() - t0
    r = np.concatenate([p["r"] for p in parts], axis=1)
    mc = np.concatenate([p["mean_cos"] for p in parts], axis=1)
    com = np.concatenate([p["com"] for p in parts], axis=1)
    pos = np.concatenate([p["positions"] for p in parts], axis=1) if keep_positions else None
    err = float(max(np.max(p["max_bond_error"]) for p in parts))
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(com))):
        raise IntegrationError(f"non-finite positions recorded; dt_ns={dt:g}, stability limit about "
                               f"{model.stability_limit_ns:.3g} ns")

    mcos = batch_means_estimate(mc) if n > 1 else Estimate(float("nan"), float("nan"))
    r2 = batch_means_estimate(r * r)
    tau_r2 = integrated_autocorrelation_time(r * r)
    edges = np.linspace(0.0, 1.0, bins + 1)
    w = np.diff(edges)
    # the histogram of each batch: P(R/l) and its error from their scatter
    dens_b = _batch_histograms(r / model.chain.length_nm, edges)
    p = np.histogram(r.ravel() / model.chain.length_nm, bins=edges)[0].astype(float) / r.size
    p_se = dens_b.std(axis=0, ddof=1) / math.sqrt(len(dens_b)) if len(dens_b) > 1 else np.full(bins, np.nan)
    return BDEquilibriumResult(
        model=model, duration_us=total_steps * dt / 1000.0, n_trajectories=ntr, record_ns=rec_steps * dt,
        mean_cos_bend=mcos, r2_nm2=r2,
        com_diffusion_nm2_per_ns=_com_diffusion(com, rec_steps, dt, str(model.scheme), com_win),
        max_bond_rel_error=err, bin_edges=edges, density=p / w,
        density_stderr=p_se / w, r_nm=r, mean_cos=mc, com_nm=com,
        positions_nm=pos, elapsed_s=elapsed, tau_int_records=tau_r2)

"""Brownian dynamics of the free Kirchhoff rod (dnarod.rodbd.dynamics, Rust kernel src/rodbd): the kernel's
gradient against the NumPy reference, determinism over threads, the stability limit, constraints,
relaxation without noise, and (slow) equipartition against the exact Haar-weighted expectation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dnarod.geometry import quat_exp, quat_mul, quat_normalize, quat_to_matrix
from dnarod.rodbd import RodModel, energy, gradient, strain_mean_square
from dnarod.rodbd.dynamics import kernel, simulate
from dnarod.rodbd.model import positions_from_frames
from dnarod.rodbd.theory import equilibrium_states, leading_mean_square, twist_variance_turns2

A = 205.8


def _coarse(mu=1.0, n=20, **kw):
    """A rod of 10-bp segments (no intrinsic twist: a whole turn per segment is beyond the measure)."""
    return RodModel(n_segments=n, ds_nm=3.4, A1_pN_nm2=2 * A / (1 + mu), A2_pN_nm2=2 * A * mu / (1 + mu),
                    kappa0_per_nm=kw.pop("kappa0_per_nm", (0.0, 0.0, 0.0)), **kw)


def test_kernel_gradient_matches_reference():
    model = RodModel(n_segments=7, ds_nm=0.8, A1_pN_nm2=120.0, A2_pN_nm2=480.0, C_pN_nm2=300.0,
                     kappa0_per_nm=(0.1, -0.2, 1.7))
    rng = np.random.default_rng(2)
    q = np.empty((7, 4))
    q[0] = quat_normalize(rng.normal(size=4))
    for j in range(1, 7):
        q[j] = quat_mul(q[j - 1], quat_exp(rng.normal(scale=0.4, size=3)))
    e, tau, f, _ = kernel(model, 1e-6).elastic(q)
    tau_ref, f_ref = gradient(model, q)
    assert e == pytest.approx(energy(model, q), rel=1e-12)
    assert np.allclose(tau, tau_ref, rtol=1e-10, atol=1e-10)
    assert np.allclose(f, f_ref, rtol=1e-10, atol=1e-10)


def test_same_result_on_one_and_two_threads_and_constraints_hold():
    model = _coarse()
    x0, q0 = equilibrium_states(model, 3, seed=1)
    dt = 0.1 * model.stability_limit_ns()
    a = simulate(model, 500 * dt, dt_ns=dt, record_every=50, trajectories=3, seed=4, start=(x0, q0), threads=1)
    b = simulate(model, 500 * dt, dt_ns=dt, record_every=50, trajectories=3, seed=4, start=(x0, q0), threads=2)
    assert np.array_equal(a.frames, b.frames) and np.array_equal(a.positions, b.positions)
    c = simulate(model, 500 * dt, dt_ns=dt, record_every=50, trajectories=3, seed=5, start=(x0, q0), threads=2)
    assert not np.array_equal(a.frames, c.frames)
    bonds = np.diff(a.positions, axis=2)
    d3 = quat_to_matrix(a.frames)[..., :, 2]
    assert np.abs(bonds - model.ds_nm * d3).max() < 1e-8
    assert np.abs(np.linalg.norm(a.frames, axis=-1) - 1).max() < 1e-12
    assert len(a.times_ns) == 10 and a.times_ns[-1] == pytest.approx(500 * dt)


def test_time_step_above_the_stability_limit_is_refused():
    model = _coarse()
    lim = model.stability_limit_ns()
    # the design numbers at 10 bp: bending ~0.2 ns, twist ~0.3 ns
    assert 0.1 < lim < 0.4
    with pytest.raises(ValueError, match=r"dt_ns = .* exceeds the explicit stability limit"):
        simulate(model, 100.0, dt_ns=1.01 * lim)
    x0, q0 = equilibrium_states(model, 1, seed=1)
    with pytest.raises(ValueError, match="bonds must equal"):
        simulate(model, 1.0, dt_ns=0.01, start=(x0[0] * 1.01, q0[0]))


def test_noise_off_relaxes_to_the_intrinsic_shape():
    model = RodModel(n_segments=10, ds_nm=1.7, kappa0_per_nm=(0.05, 0.0, 1.0))
    x0, q0 = equilibrium_states(model, 1, seed=3)
    e0 = energy(model, q0[0])
    lim = model.stability_limit_ns()
    r = simulate(model, 3000 * lim, dt_ns=0.5 * lim, record_every=100, seed=1, start=(x0, q0), noise=False)
    e = r.energy_pN_nm[0]
    assert e0 > 5 * model.kT
    assert np.all(np.diff(e) <= 1e-12 * e0)  # gradient flow: the energy never rises
    assert e[-1] < 1e-6 * e0


def _equipartition(model, dt_fraction, trajectories, duration_limits, seed):
    x0, q0 = equilibrium_states(model, trajectories, seed=seed)
    lim = model.stability_limit_ns()
    rec = max(1, int(round(1 / dt_fraction)))
    r = simulate(model, duration_limits * lim, dt_ns=dt_fraction * lim, record_every=rec, trajectories=trajectories,
                 seed=seed, start=(x0, q0))
    d2 = (r.strains() ** 2).mean(axis=2).mean(axis=1)  # per-trajectory means (independent batches)
    mean = d2.mean(0)
    se = d2.std(0, ddof=1) / math.sqrt(trajectories)
    tw = r.total_twist_turns()
    _equipartition.last = r
    return mean, se, tw


@pytest.mark.slow
@pytest.mark.parametrize("mu", [1.0, 4.0])
def test_equipartition_free_rod(mu):
    """<(kappa_a - kappa0_a)^2> per joint within 4 sigma (batch means over 16 independent trajectories from
    exact equilibrium starts) of the exact Haar-weighted value, which differs from kT/(K ds) by 0.7-2.9 %
    here; 34-nm rod of 10-bp segments at dt = 0.05 x the stability limit (docs/rod_bd.md: time-step study).
    Isotropic: <R^2> and the distribution of |R| against the exact discrete chain (twist decouples)."""
    model = _coarse(mu, n=10)
    mean, se, tw = _equipartition(model, 0.05, 16, 20_000, seed=7)
    exact = strain_mean_square(model)[0]
    assert np.all(np.abs(mean - exact) < 4 * se), (mean / exact, se / exact)
    # resolution of this test: <= 1.5 % (the soft bend of mu = 4 has the largest error; the Haar correction
    # itself is resolved by test_equipartition_short_rod_resolves_the_haar_factor)
    assert np.all(se / exact < 0.015)
    # the twist variance of the free ends, L/(4 pi^2 l_tw) to the measure's correction
    tw2 = (tw**2).mean(axis=1)  # <Tw^2> per trajectory (<Tw> = 0)
    ex, lead = twist_variance_turns2(model)
    assert abs(tw2.mean() - ex) < 4 * tw2.std(ddof=1) / math.sqrt(len(tw2))
    assert ex == pytest.approx(lead, rel=0.01)
    assert leading_mean_square(model)[2] / exact[2] > 1.005
    if mu == 1.0:
        # isotropic, untwisted: the centreline is the discrete WLC with <cos theta> = M_33 of the exact mean
        # joint rotation, <R^2> = ds^2 sum_jk c^|j-k| (twist decouples)
        from dnarod.rodbd.theory import mean_joint_rotation

        r = _equipartition.last
        c = mean_joint_rotation(model)[2, 2]
        n = model.n_segments
        r2_wlc = model.ds_nm**2 * sum(c ** abs(j - k) for j in range(n) for k in range(n))
        e2e = r.positions[:, :, -1] - r.positions[:, :, 0]
        r2 = (e2e**2).sum(-1).mean(axis=1)
        assert abs(r2.mean() - r2_wlc) < 4 * r2.std(ddof=1) / math.sqrt(len(r2)), (r2.mean() / r2_wlc)
        # and the distribution of |R|: the exact discrete chain by direct sampling of its independent joints
        # (40 000 states), cut into 8 bins of probability 1/8; the dynamics' fraction in each bin per
        # trajectory (16 independent batches) within 4 sigma of the scatter (plus the exact sample's own error)
        xe, _ = equilibrium_states(model, 40_000, seed=99)
        re = np.linalg.norm(xe[:, -1] - xe[:, 0], axis=-1)
        edges = np.quantile(re, np.linspace(0.0, 1.0, 9)[1:-1])
        frac = np.stack([np.bincount(np.searchsorted(edges, np.linalg.norm(t, axis=-1)), minlength=8) / len(t)
                         for t in e2e])
        ref = np.bincount(np.searchsorted(edges, re), minlength=8) / len(re)
        se = np.sqrt(frac.std(0, ddof=1) ** 2 / len(frac) + ref * (1 - ref) / len(re))
        assert np.all(np.abs(frac.mean(0) - ref) < 4 * se), (frac.mean(0), ref, se)
        assert se.max() < 0.012  # measured <= 0.0072: 4 sigma resolves a bin's probability to ~1/4 of itself


def _msd_coefficient(series, lag, dim_sum_axis=None):
    """Per-trajectory mean square displacement over `lag` records (non-overlapping windows)."""
    d = series[:, lag::lag] - series[:, :-lag:lag]
    if dim_sum_axis is not None:
        d2 = (d**2).sum(axis=dim_sum_axis)
    else:
        d2 = d**2
    return d2.mean(axis=1)


def _lag_pairs(a, lag):
    return a[:, lag:], a[:, :-lag]


def test_anisotropic_translation_spin_and_d1_rotation_of_a_stiff_rod():
    """A nearly straight stiff rod (17 nm, A = C = 20 x DNA) with the anisotropic drag of RodModel: the node
    centre moves along the rod axis with kT / ((N + 1) ds zeta_par) and across it with kT / ((N + 1) ds
    zeta_perp) (exact for a straight rod: equal node mobilities); the collective spin diffuses with
    kT / (lambda_3 L); and the body axis d1 decorrelates as a symmetric top, <d1(0).d1(t)> =
    exp(-(D_r + D_spin) t), with D_r from <d3(0).d3(t)> = exp(-2 D_r t). Batch means over 16 trajectories,
    4 sigma. A wrong rotational noise (e.g. missing the Leimkuhler-Matthews factor) fails the d1 check."""
    model = RodModel(n_segments=5, ds_nm=3.4, A1_pN_nm2=20 * A, A2_pN_nm2=20 * A, C_pN_nm2=20 * A,
                     kappa0_per_nm=(0.0, 0.0, 0.0))
    m = 16
    x0, q0 = equilibrium_states(model, m, seed=2)
    lim = model.stability_limit_ns()
    dt = 0.1 * lim
    rec = 40
    r = simulate(model, 150.0, dt_ns=dt, record_every=rec, trajectories=m, seed=8, start=(x0, q0))
    t_rec = rec * dt
    n1 = model.n_segments + 1
    xi_par, xi_perp = model.bead_friction_par_perp
    assert xi_perp / xi_par > 1.3  # the slender-body anisotropy of this 17-nm cylinder
    # translation along and across the axis at the start of each window
    lag = int(round(2.0 / t_rec))
    com = r.com_nm()
    axis = r.positions[:, :, -1] - r.positions[:, :, 0]
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    later, earlier = _lag_pairs(com, lag)
    d = later - earlier
    e0 = axis[:, :-lag]
    dpar2 = np.sum(d * e0, -1) ** 2
    dperp2 = np.sum(d * d, -1) - dpar2
    t = lag * t_rec
    for meas, expect in ((dpar2.mean(1) / (2 * t), model.kT / (n1 * xi_par)),
                         (dperp2.mean(1) / (4 * t), model.kT / (n1 * xi_perp))):
        se = meas.std(ddof=1) / math.sqrt(m)
        assert abs(meas.mean() - expect) < 4 * se, (meas.mean() / expect, se / expect)
        assert se / expect < 0.06
    # the two are resolved apart
    assert model.kT / (n1 * xi_par) - model.kT / (n1 * xi_perp) > 8 * se
    # spin
    lag_s = int(round(1.0 / t_rec))
    ds_ = _msd_coefficient(r.spin_angle(), lag_s) / (2 * lag_s * t_rec)
    d_spin = model.kT / (model.lambda3 * model.length_nm)
    se = ds_.std(ddof=1) / math.sqrt(m)
    assert abs(ds_.mean() - d_spin) < 4 * se, (ds_.mean() / d_spin, se / d_spin)
    # d1 about d3: symmetric-top correlation
    R = quat_to_matrix(r.frames)
    lag_r = int(round(25.0 / t_rec))
    c = {}
    for col in (0, 2):
        u = R[..., :, col]
        a, b = _lag_pairs(u, lag_r)
        c[col] = np.sum(a * b, -1).mean(axis=(1, 2))  # per trajectory
    tr = lag_r * t_rec
    d_r = -np.log(c[2].mean()) / (2 * tr)
    pred = math.exp(-(d_r + d_spin) * tr)
    se = c[0].std(ddof=1) / math.sqrt(m)
    assert abs(c[0].mean() - pred) < 4 * se, (c[0].mean(), pred, se)
    assert d_spin * tr > 0.25 and se < 0.035


@pytest.mark.slow
def test_equipartition_short_rod_resolves_the_haar_factor():
    """Three 10-bp segments: the measured strains match the exact Haar-weighted expectation within 4 sigma
    and exclude the leading kT/(K ds) (1.1 % higher for bending, 0.76 % for twist) by more than 4 sigma."""
    model = _coarse(1.0, n=3)
    mean, se, _ = _equipartition(model, 0.1, 16, 100_000, seed=9)
    exact = strain_mean_square(model)[0]
    lead = leading_mean_square(model)
    assert np.all(np.abs(mean - exact) < 4 * se), (mean / exact, se / exact)
    assert np.all(lead - mean > 4 * se), (mean / lead, se / lead)


@pytest.mark.slow
def test_tangent_correlation_of_twisted_anisotropic_rod():
    """A1/A2 = 4 with intrinsic twist 1 rad/nm (1.7 rad per 5-bp segment), N = 30: <d3_j . d3_{j+k}> within
    4 sigma (batch means over 32 trajectories from exact starts) of the exact discrete (M^k)_33; measured
    z = 0.13, 0.07, 0.03, 0.22 at k = 1, 5, 10, 20 (docs/rod_bd.md)."""
    from dnarod.rodbd.theory import tangent_correlation_exact

    model = RodModel(n_segments=30, ds_nm=1.7, A1_pN_nm2=0.4 * A, A2_pN_nm2=1.6 * A, kappa0_per_nm=(0.0, 0.0, 1.0))
    m = 32
    x0, q0 = equilibrium_states(model, m, seed=3)
    lim = model.stability_limit_ns()
    r = simulate(model, 20_000 * lim, dt_ns=0.1 * lim, record_every=100, trajectories=m, seed=4, start=(x0, q0))
    ex = tangent_correlation_exact(model, 29)
    d3 = quat_to_matrix(r.frames)[..., :, 2]
    for k in (1, 5, 10, 20):
        c = np.sum(d3[..., : 30 - k, :] * d3[..., k:, :], -1).mean(axis=(1, 2))
        se = c.std(ddof=1) / math.sqrt(m)
        assert abs(c.mean() - ex[k]) < 4 * se, (k, c.mean(), ex[k], se)
    assert se < 0.05


class _StronglyAnisotropic(RodModel):
    """xi_par = xi_perp / 4: an exaggerated drag anisotropy, so that a wrong Ito drift or Fixman metric of the
    configuration-dependent mobility would show."""

    @property
    def bead_friction_par_perp(self):
        return 0.25 * self.bead_friction, self.bead_friction


def test_equipartition_with_strongly_anisotropic_drag():
    """Four 10-bp segments with xi_par = xi_perp / 4 (node mobility depends on the node tangents): the
    stationary strains equal the exact Haar-weighted expectation within 4 sigma (batch means over 16
    trajectories, resolution 0.3-0.5 %): the projection along M C^T and the Ito drift kT div M (only at the
    free end nodes, src/rodbd/constraints.rs) keep the Boltzmann distribution. The Fixman term
    (kT/2) ln det(C M C^T) is small for this short stiff rod (switching it off moves bend1 by -0.5 %, not
    resolved); its formula is tested against finite differences in src/rodbd/tests.rs."""
    base = _coarse(1.0, n=4)
    model = _StronglyAnisotropic(n_segments=4, ds_nm=3.4, A1_pN_nm2=base.A1_pN_nm2, A2_pN_nm2=base.A2_pN_nm2,
                                 kappa0_per_nm=(0.0, 0.0, 0.0))
    mean, se, _ = _equipartition(model, 0.1, 16, 20_000, seed=11)
    exact = strain_mean_square(model)[0]
    assert np.all(np.abs(mean - exact) < 4 * se), (mean / exact, se / exact)
    assert np.all(se / exact < 0.01)


def test_one_end_clamped_rod_equipartition_and_zero_mean_clamp_load():
    """Start clamped, end free (six 10-bp segments): the half joint and the joints are independent, so the
    strains have the same exact Haar-weighted values as the free rod (4 sigma, batch means over 16
    trajectories from exact clamped equilibrium states), and the mean force and torque on the clamp vanish
    (nothing else loads the rod): the bond tension and the half-joint torque are accounted right."""
    from dnarod.rodbd import Clamp
    from dnarod.rodbd.theory import clamped_equilibrium_states

    model = RodModel(n_segments=6, ds_nm=3.4, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0),
                     clamp_start=Clamp((1.0, 0.0, 0.0), (0.5, 0.5, 0.5, 0.5)))
    m = 16
    start = clamped_equilibrium_states(model, m, seed=5)
    lim = model.stability_limit_ns()
    r = simulate(model, 10_000 * lim, dt_ns=0.1 * lim, record_every=10, trajectories=m, seed=5, start=start)
    assert np.allclose(r.positions[:, :, 0], [1.0, 0.0, 0.0])
    d2 = (r.strains() ** 2).mean(axis=2).mean(axis=1)
    exact = strain_mean_square(model)[0]
    se = d2.std(0, ddof=1) / math.sqrt(m)
    assert np.all(np.abs(d2.mean(0) - exact) < 4 * se), (d2.mean(0) / exact, se / exact)
    assert se[2] / exact[2] < 0.01
    for load in (r.hand_force_pN[:, :, 0], r.hand_torque_pN_nm[:, :, 0]):
        per = load.mean(axis=1)
        se = per.std(0, ddof=1) / math.sqrt(m)
        assert np.all(np.abs(per.mean(0)) < 4 * se), (per.mean(0), se)
    # the instantaneous loads are large (thermal): the zero mean is a real cancellation
    assert np.abs(r.hand_force_pN[:, :, 0]).mean() > 10 * np.abs(r.hand_force_pN[:, :, 0].mean(axis=(0, 1))).max()
    assert np.all(r.hand_force_pN[:, :, 1] == 0)


def test_equipartition_with_a_strongly_anisotropic_node_mobility():
    """Node frictions (xi, 0.2 xi) along and across the tangent, far from the Tirado ratio 1.3-1.5 so that
    the mobility's configuration dependence shows: bending stays exact within 4 sigma (32 trajectories from
    exact starts, stderr from the scatter of their means, < 0.6 % so that the old +2.5 % is > 4 sigma
    away). Needs both parts of the session-6 fix
    (`src/rodbd/integrator.rs` / `constraints.rs`): M^(1/2) of the step that drew each noise (the former
    M^(1/2)(x_n) times the previous step's draw gave +2.5 % at ratio 0.2, N = 4) and the projection drift
    D of `add_metric_local` with the Fixman force through the bond directions only (without it: -3.6 % / +1.8 %
    at ratio 0.2 / 5); benchmarks/rodbd_mobility_bias_study.py measured 0.9994(21) and 1.0001(30)."""

    class Aniso(RodModel):
        @property
        def bead_friction_par_perp(self):
            return self.bead_friction, 0.2 * self.bead_friction

    model = Aniso(n_segments=4, ds_nm=3.4, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0))
    m = 32
    x0, q0 = equilibrium_states(model, m, seed=21)
    dt = 0.1 * model.stability_limit_ns()
    r = simulate(model, 50_000.5 * dt, dt_ns=dt, record_every=20, trajectories=m, seed=22, start=(x0, q0))
    ex = strain_mean_square(model)[0]
    bend = ((r.strains()[..., :2] ** 2).mean(axis=(1, 2)) / ex[:2]).mean(axis=1)
    se = bend.std(ddof=1) / math.sqrt(m)
    assert abs(bend.mean() - 1) < 4 * se and se < 0.006, (bend.mean(), se)

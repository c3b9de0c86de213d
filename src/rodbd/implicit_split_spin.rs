//! The exact Jacobian of the split step's spin substep residual (`implicit_split::Spins`, modes 12 and 13;
//! issue 12, docs/design/rod_bd_midpoint_rows.md section 11b). The residual is
//! r_j = Lambda dphi_j - h S_j(mid) - fixed_j with S_j = tau_j.d3_j the elastic spin torque of the frames spun
//! by dphi / 2. S_j = -(de_j)_3, the twist component of the body derivatives that the joints beside segment j
//! put on it (`elastic`: joint j - 1's `after`, joint j's `before`, a clamp's half joint), so S is tridiagonal
//! in the spins. A spin of segment a by alpha (q_a -> q_a e(alpha), e = (cos alpha/2, 0, 0, sin alpha/2)) turns
//! a joint's relative rotation r = q_a^* q_b into e(alpha)^* r, one of segment b by beta into r e(beta), so
//! dr/dalpha = -(1/2) k r and dr/dbeta = (1/2) r k (k = (0, 0, 0, 1)): the joint's torques are differentiated
//! by 2-tangent dual numbers (`dual`) through `log_beta_of` and `joint_of`, one joint at a time. The spun
//! midpoint angle is dphi / 2, hence the factor 1/2. Replaces three coloured forward differences (4 torque
//! evaluations) by ~1 evaluation's work, and its rounding error (~1e-7 relative) by ~1e-16.

use super::dual::{dcross, dlog_beta, D, DQ, DV};
use super::{cross, fast_trig, joint, log_beta_of, qconj, qmul, rel, spin, Quat, RodParams, V3};

/// Scratch of `spin_torques` (N each).
pub(super) struct TorqueScratch {
    v: Vec<V3>,
    w: Vec<f64>,
    nv: Vec<f64>,
    at: Vec<f64>,
}

impl TorqueScratch {
    pub(super) fn new(n: usize) -> Self {
        TorqueScratch { v: vec![[0.0; 3]; n], w: vec![0.0; n], nv: vec![0.0; n], at: vec![0.0; n] }
    }
}

/// The elastic spin torques S_j = tau_j.d3_j (pN nm) of the frames `qm` into `out`: `elastic`'s joints (the same
/// passes, relative rotations, `fast_trig` half angles, `log_beta_of`), but only the twist component of each
/// joint's body derivatives, S_j = -(de_j)_3 (tau_j = -sum_b d_b (de_j)_b), no frames, lab torques or node
/// forces. Equal to `elastic`'s tau_j.d3_j to rounding. Not for rings.
pub(super) fn spin_torques(p: &RodParams, qm: &[Quat], sc: &mut TorqueScratch, out: &mut [f64]) {
    let n = p.n_segments;
    debug_assert!(!p.ring);
    let m = n - 1;
    for j in 0..m {
        let (v, w, nv) = rel(&qm[j], &qm[j + 1]);
        sc.v[j] = v;
        sc.w[j] = w;
        sc.nv[j] = nv;
    }
    fast_trig::atan2_nonneg_slices(&sc.nv[..m], &sc.w[..m], &mut sc.at[..m]);
    out.iter_mut().for_each(|v| *v = 0.0);
    for j in 0..m {
        let (th, b) = log_beta_of(&sc.v[j], sc.w[j], sc.nv[j], sc.at[j]);
        let kap = &p.kappa0[j];
        let mm: V3 = std::array::from_fn(|a| p.k[a] * (th[a] / p.ds - kap[a]));
        let tm = cross(&th, &mm);
        let ttm2 = th[0] * tm[1] - th[1] * tm[0];
        // S = -de_3: joint j's `before` on segment j, its `after` on j + 1
        out[j] += mm[2] + 0.5 * tm[2] + b * ttm2;
        out[j + 1] -= mm[2] - 0.5 * tm[2] + b * ttm2;
    }
    if let Some(qc) = &p.clamp[0] {
        out[0] -= joint(p, qc, &qm[0], 0.5 * p.ds, &p.kappa0[0]).2[2];
    }
    if let Some(qc) = &p.clamp[1] {
        out[n - 1] -= joint(p, &qm[n - 1], qc, 0.5 * p.ds, &p.kappa0[n - 2]).1[2];
    }
}

/// The twist components (before, after) of `joint_of` on a dual relative rotation r = q_a^* q_b (`dlog_beta`:
/// the branches of `rel` + `log_beta_of`).
#[inline(always)]
fn joint_twist<const N: usize>(p: &RodParams, r: &DQ<N>, h: f64, kappa0: &[f64; 3], half: Option<f64>) -> (D<N>, D<N>) {
    let (th, b) = dlog_beta(r, half);
    let inv_h = 1.0 / h;
    let m: DV<N> = std::array::from_fn(|a| (th[a] * inv_h - kappa0[a]) * p.k[a]);
    let tm = dcross(&th, &m);
    let ttm2 = th[0] * tm[1] - th[1] * tm[0];
    let (half, bt) = (tm[2] * 0.5, b * ttm2);
    (-(m[2] + half + bt), m[2] - half + bt)
}

/// The dual relative rotation of frames qa, qb with slot 0 the spin of qa, slot 1 that of qb.
#[inline(always)]
fn rel2(qa: &Quat, qb: &Quat) -> DQ<2> {
    let r = qmul(&qconj(qa), qb);
    let k = [0.0, 0.0, 0.0, 0.5];
    let (da, db) = (qmul(&k, &r), qmul(&r, &k));
    std::array::from_fn(|c| D { v: r[c], d: [-da[c], db[c]] })
}

/// The tridiagonal Jacobian (lo, di, up) of the substep residual at `dphi` (step h), exact; `qm` is scratch (N).
/// Not for rings (the spin system is then cyclic; the callers use the finite differences there).
#[allow(clippy::too_many_arguments)]
pub(super) fn spin_jacobian(p: &RodParams, q: &[Quat], h: f64, dphi: &[f64], qm: &mut [Quat], sc: &mut TorqueScratch, lo: &mut [f64],
                            di: &mut [f64], up: &mut [f64]) {
    let n = p.n_segments;
    debug_assert!(!p.ring);
    for j in 0..n {
        qm[j] = spin(&q[j], 0.5 * dphi[j]);
    }
    // the joints' half angles first, batched (`fast_trig`, as `elastic`)
    for j in 0..n - 1 {
        let (_, w, nv) = rel(&qm[j], &qm[j + 1]);
        sc.w[j] = w;
        sc.nv[j] = nv;
    }
    fast_trig::atan2_nonneg_slices(&sc.nv[..n - 1], &sc.w[..n - 1], &mut sc.at[..n - 1]);
    // dS_i / d(spin angle of l) into lo (l = i - 1), di, up (l = i + 1); S_j = -(de_j)_3
    lo.iter_mut().for_each(|v| *v = 0.0);
    di.iter_mut().for_each(|v| *v = 0.0);
    up.iter_mut().for_each(|v| *v = 0.0);
    for j in 0..n - 1 {
        let (before, after) = joint_twist(p, &rel2(&qm[j], &qm[j + 1]), p.ds, &p.kappa0[j], Some(sc.at[j]));
        di[j] -= before.d[0];
        up[j] -= before.d[1];
        lo[j + 1] -= after.d[0];
        di[j + 1] -= after.d[1];
    }
    if let Some(qc) = &p.clamp[0] {
        // the clamp's frame does not spin: only slot 1 (segment 0)
        let (_, after) = joint_twist(p, &rel2(qc, &qm[0]), 0.5 * p.ds, &p.kappa0[0], None);
        di[0] -= after.d[1];
    }
    if let Some(qc) = &p.clamp[1] {
        let (before, _) = joint_twist(p, &rel2(&qm[n - 1], qc), 0.5 * p.ds, &p.kappa0[n - 2], None);
        di[n - 1] -= before.d[0];
    }
    // r = Lambda dphi - h S(dphi / 2): d r / d dphi = Lambda - (h / 2) dS
    for j in 0..n {
        lo[j] *= -0.5 * h;
        up[j] *= -0.5 * h;
        di[j] = p.spin_friction - 0.5 * h * di[j];
    }
}

#[cfg(test)]
mod tests {
    use super::super::implicit_split::Spins;
    use super::*;
    use crate::rng::Stream;

    /// The exact spin Jacobian equals central differences of the substep residual (step 1e-5 rad) to 1e-9 of
    /// Lambda (measured 1.2e-11), every entry (zero off the three diagonals), at an iterate away from zero on the anisotropic
    /// jittered rod with intrinsic twist and bend, free and clamped ends; and the coloured forward differences
    /// (mode 11's Jacobian) to their own accuracy (measured 3e-9 of Lambda, bound 1e-6).
    #[test]
    fn exact_spin_jacobian_equals_central_differences() {
        for clamped in [false, true] {
            let n = 9;
            let (p, q, _) = super::super::implicit_split::tests::rod(n, clamped);
            let h = p.dt;
            let mut rng = Stream::new(23, 3, 0);
            let fixed: Vec<f64> = (0..n).map(|_| (2.0 * p.kt * h * p.spin_friction).sqrt() * rng.normal()).collect();
            let dphi: Vec<f64> = (0..n).map(|_| 0.3 * rng.normal()).collect();
            let (mut lo, mut di, mut up, mut qm) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![[0.0; 4]; n]);
            spin_jacobian(&p, &q, h, &dphi, &mut qm, &mut TorqueScratch::new(n), &mut lo, &mut di, &mut up);
            let mut sp = Spins::new(n);
            let worst = super::super::implicit_split::tests::tridiagonal_error(&mut sp, &p, &q, h, &fixed, &dphi, [&lo, &di, &up]);
            let off = (1..n).map(|i| lo[i].abs().max(up[i - 1].abs())).fold(0.0, f64::max);
            assert!(worst < 1e-9, "clamped {clamped}: exact vs central differences {worst:e} (relative to Lambda)");
            assert!(off > 1e-2 * p.spin_friction, "the spins couple ({off:e})");
            sp.jacobian_fd(&p, &q, h, &dphi);
            let fdw = (0..n).map(|i| (sp.lo[i] - lo[i]).abs().max((sp.di[i] - di[i]).abs()).max((sp.up[i] - up[i]).abs())).fold(0.0, f64::max);
            assert!(fdw < 1e-6 * p.spin_friction, "clamped {clamped}: exact vs forward differences {fdw:e}");
            // the twist-only torques equal `elastic`'s tau.d3 of the spun frames
            let qs: Vec<Quat> = (0..n).map(|j| spin(&q[j], 0.5 * dphi[j])).collect();
            let (mut tau, mut f, mut de, mut ct) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n + 1], vec![[0.0; 3]; n], [[0.0; 3]; 2]);
            super::super::elastic(&p, &qs, &mut tau, &mut f, &mut de, &mut ct);
            let mut s = vec![0.0; n];
            spin_torques(&p, &qs, &mut TorqueScratch::new(n), &mut s);
            let scale = s.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(scale > 1.0, "nonzero torques ({scale:e} pN nm)");
            for j in 0..n {
                let t = super::super::dot(&tau[j], &super::super::d3(&qs[j]));
                assert!((s[j] - t).abs() < 1e-12 * scale, "clamped {clamped}, segment {j}: {} vs {t}", s[j]);
            }
        }
    }

    /// The cost of the spin Jacobian (exact and by differences) and of one torque evaluation on a 76-segment
    /// rod (timing only: `cargo test --release spin_cost -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn spin_cost() {
        let n = 76;
        let (p, q, _) = super::super::implicit_split::tests::rod(n, true);
        let dphi = vec![0.0; n];
        let mut sp = Spins::new(n);
        let (mut lo, mut di, mut up, mut qm, mut sc) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![[0.0; 4]; n], TorqueScratch::new(n));
        let mut out = vec![0.0; n];
        let time = |name: &str, f: &mut dyn FnMut()| {
            let t = std::time::Instant::now();
            for _ in 0..5000 {
                f();
            }
            eprintln!("{name}: {:.2} us", t.elapsed().as_secs_f64() * 1e6 / 5000.0);
        };
        time("exact Jacobian", &mut || spin_jacobian(&p, &q, p.dt, &dphi, &mut qm, &mut sc, &mut lo, &mut di, &mut up));
        time("differences Jacobian", &mut || sp.jacobian_fd(&p, &q, p.dt, &dphi));
        time("twist torques", &mut || spin_torques(&p, &q, &mut sc, &mut out));
        time("residual (elastic)", &mut || {
            sp.residual(&p, &q, p.dt, &dphi, &dphi);
        });
    }
}

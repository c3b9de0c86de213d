//! The split implicit step (`MidRows::Split`, `_mid_rows = 11`; issue 12, docs/design/rod_bd_midpoint_rows.md
//! section 9), an experiment: a Gibbs-type composition of two parts, each reversible (to its chord's
//! quadrature error) for its own conditional measure, so that their composition keeps the joint one.
//!
//! 1. The nodes, with the frames transported onto the new bonds and the spins about d3 held (the spins' own
//!    increments frozen: the Newton system's spin rows are dphi = 0 and the node rows see no spin column), by
//!    mode 9's midpoint-row step (bending-scaled energies, the step-metric Fixman force with B fresh). With the
//!    spins as parameters this is mode 9's argument (sections 2, 3, 8) for the node coordinates alone: the
//!    Newton matrix is block triangular, so the step-metric force's K B^-1 K^T is that of the node block.
//! 2. The spins alone, nodes fixed, by k midpoint substeps of h / k: Lambda dphi = (h/k) tau(mid).d3 +
//!    (h/k) tau_other.d3 + sqrt(2 kT (h/k) Lambda) z, mid = each frame spun by dphi/2. A spin is a flat-measure
//!    coordinate with a constant friction and no constraint, so the midpoint rule's Jacobian factor
//!    B = Lambda - (h/2k) dS/dphi(mid) is the same for the forward and the reverse substep and the reversal
//!    ratio's only error is the energy factor E(y) - E(x) + dphi.S(mid) (the trapezoid error along the chord,
//!    O(dphi^3 E''')): k is chosen so that the free spin per substep, sqrt(2 kT h / (k Lambda)), is at most
//!    `SPIN_CHORD_RAD`, which makes that error small where the anisotropic bending's cos 2 phi dependence made
//!    mode 9's single 1-rad chord wrong (section 8). The spin torques are tridiagonal in the spins (joint j
//!    couples segments j and j + 1; a clamp's half joint one), solved by Newton with a coloured
//!    finite-difference Jacobian (modes 12 and 13: exact, `implicit_split_spin`, with torques from the joints' twist
//!    components only) and the Thomas algorithm: O(N) per iteration.
//!
//! The node noise is drawn first (as the default step's), then each spin substep's normals in order: the
//! seeded result depends only on the trajectory's stream. `MidRows::SplitFast` (12) solves the node part's
//! equations by `implicit_split_nodes` instead; `SplitStrang` (13) is 12 in the Strang order spins (h/2), nodes
//! (h), spins (h/2), each spin half with its own substeps and noise, the node part's forces from the spun frames. With the noise off (kT = 0) k = 1. The clamps' loads
//! are those of the node part (its midpoint); the spin substeps add none.

use super::implicit_newton::{self, Newton};
use super::integrator::{forces, StepError, Workspace};
use super::tridiag::thomas;
use super::{d3, dot, elastic, spin, Quat, RodParams, V3};
use crate::rng::Stream;

/// The largest free spin (rad, one standard deviation) per spin substep.
pub(super) const SPIN_CHORD_RAD: f64 = 0.2;
/// At most this many spin substeps per step.
const MAX_SPIN_SUB: usize = 400;
/// Substeps of the node part when its Newton fails on both halves (the step's noise held), as `implicit::step`'s
/// last resort.
const NODE_SUB: usize = 8;
/// The spin Newton: tolerance of the increment (rad), iterations, finite-difference step (rad).
const TOL: f64 = 1e-11;
const MAX_IT: usize = 40;
const FD: f64 = 1e-7;

/// The number of spin substeps of a step whose free spin is `sig_s` (rad).
pub(super) fn spin_substeps(sig_s: f64) -> usize {
    ((sig_s / SPIN_CHORD_RAD).powi(2).ceil() as usize).clamp(1, MAX_SPIN_SUB)
}

/// Scratch of the spin substeps (held in `Newton::spins`).
pub(super) struct Spins {
    tau: Vec<V3>,
    f: Vec<V3>,
    de: Vec<V3>,
    qm: Vec<Quat>,
    pub(super) dphi: Vec<f64>,
    pd: Vec<f64>,
    sb: Vec<f64>,
    sp: Vec<f64>,
    pub(super) lo: Vec<f64>,
    pub(super) di: Vec<f64>,
    pub(super) up: Vec<f64>,
    pub(super) res: Vec<f64>,
    tmp: Vec<f64>,
    del: Vec<f64>,
    /// The frames at the start of the step (the node part's fallbacks).
    q0: Vec<Quat>,
    other: Vec<f64>,
    fixed: Vec<f64>,
    /// The Jacobian exact (`implicit_split_spin`; modes 12 and 13, not rings) instead of by differences.
    pub(super) exact: bool,
    ts: super::implicit_split_spin::TorqueScratch,
    /// Spin substeps and Newton iterations over the run (diagnostics).
    pub(super) substeps: u64,
    pub(super) iterations: u64,
}

impl Spins {
    pub(super) fn new(n: usize) -> Self {
        let s = || vec![0.0; n];
        Spins { tau: vec![[0.0; 3]; n], f: vec![[0.0; 3]; n + 1], de: vec![[0.0; 3]; n], qm: vec![[1.0, 0.0, 0.0, 0.0]; n], dphi: s(), pd: s(),
                sb: s(), sp: s(), lo: s(), di: s(), up: s(), res: s(), tmp: s(), del: s(), q0: vec![[1.0, 0.0, 0.0, 0.0]; n], other: s(), fixed: s(), exact: false, ts: super::implicit_split_spin::TorqueScratch::new(n), substeps: 0, iterations: 0 }
    }

    /// The elastic spin torques tau_j.d3_j (pN nm) of the frames q spun by `frac` x `dphi` into `out`.
    fn torques(&mut self, p: &RodParams, q: &[Quat], dphi: &[f64], frac: f64, out: &mut [f64]) {
        for j in 0..p.n_segments {
            self.qm[j] = spin(&q[j], frac * dphi[j]);
        }
        if self.exact && !p.ring {
            // modes 12, 13: the twist components only (the same torques to rounding)
            super::implicit_split_spin::spin_torques(p, &self.qm, &mut self.ts, out);
            return;
        }
        let mut ct = [[0.0; 3]; 2];
        elastic(p, &self.qm, &mut self.tau, &mut self.f, &mut self.de, &mut ct);
        for j in 0..p.n_segments {
            // a spin about d3 leaves d3 unchanged
            out[j] = dot(&self.tau[j], &d3(&q[j]));
        }
    }

    /// The substep's residual r = Lambda dphi - h S(mid) - fixed at `dphi` into `res`; returns max |r| / Lambda.
    pub(super) fn residual(&mut self, p: &RodParams, q: &[Quat], h: f64, fixed: &[f64], dphi: &[f64]) -> f64 {
        let mut s = std::mem::take(&mut self.sb);
        self.torques(p, q, dphi, 0.5, &mut s);
        let mut w: f64 = 0.0;
        for j in 0..p.n_segments {
            self.res[j] = p.spin_friction * dphi[j] - h * s[j] - fixed[j];
            w = w.max(self.res[j].abs() / p.spin_friction);
        }
        self.sb = s;
        w
    }

    /// The tridiagonal Jacobian (lo, di, up) of the residual at `dphi`: exact (`exact`) or `jacobian_fd`.
    pub(super) fn jacobian(&mut self, p: &RodParams, q: &[Quat], h: f64, dphi: &[f64]) {
        if self.exact && !p.ring {
            super::implicit_split_spin::spin_jacobian(p, q, h, dphi, &mut self.qm, &mut self.ts, &mut self.lo, &mut self.di, &mut self.up);
        } else {
            self.jacobian_fd(p, q, h, dphi);
        }
    }

    /// The tridiagonal Jacobian (lo, di, up) of the residual at `dphi` by forward differences in three colours
    /// (spins three apart perturbed together: 4 torque evaluations).
    pub(super) fn jacobian_fd(&mut self, p: &RodParams, q: &[Quat], h: f64, dphi: &[f64]) {
        let n = p.n_segments;
        let mut base = std::mem::take(&mut self.sb);
        let mut pert = std::mem::take(&mut self.sp);
        self.torques(p, q, dphi, 0.5, &mut base);
        for c in 0..3 {
            self.pd.copy_from_slice(dphi);
            for j in (c..n).step_by(3) {
                self.pd[j] += FD;
            }
            let pd = std::mem::take(&mut self.pd);
            self.torques(p, q, &pd, 0.5, &mut pert);
            self.pd = pd;
            for i in 0..n {
                // the perturbed column of row i in this colour: i - 1, i or i + 1
                let col = i as isize - 1 + (c as isize - (i as isize - 1)).rem_euclid(3);
                if col < 0 || col >= n as isize {
                    continue;
                }
                let v = -h * (pert[i] - base[i]) / FD;
                match col - i as isize {
                    -1 => self.lo[i] = v,
                    0 => self.di[i] = v + p.spin_friction,
                    _ => self.up[i] = v,
                }
            }
        }
        self.sb = base;
        self.sp = pert;
    }

    /// One spin substep of length h (ns) with the held right-hand side `fixed` (pN nm ns: other torques and
    /// noise): Newton on the midpoint equation, then the frames spun by the solution. Err(residual) when the
    /// iteration does not converge.
    pub(super) fn substep(&mut self, p: &RodParams, q: &mut [Quat], h: f64, fixed: &[f64]) -> Result<(), f64> {
        let n = p.n_segments;
        self.dphi.iter_mut().for_each(|v| *v = 0.0);
        let mut dphi = std::mem::take(&mut self.dphi);
        self.jacobian(p, q, h, &dphi);
        let mut prev = f64::INFINITY;
        let mut ok = false;
        let mut r = self.residual(p, q, h, fixed, &dphi);
        for _ in 0..MAX_IT {
            self.iterations += 1;
            let mut del = std::mem::take(&mut self.del);
            for (d, r) in del.iter_mut().zip(&self.res) {
                *d = -r;
            }
            thomas(&self.lo, &self.di, &self.up, &mut del, &mut self.tmp);
            let inc = del.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if !inc.is_finite() {
                self.del = del;
                break;
            }
            for j in 0..n {
                dphi[j] += del[j];
            }
            self.del = del;
            if inc < TOL {
                // (the residual at the solution is not needed)
                ok = true;
                break;
            }
            r = self.residual(p, q, h, fixed, &dphi);
            if inc > 0.25 * prev {
                // slow: the Jacobian at this iterate
                self.jacobian(p, q, h, &dphi);
            }
            prev = inc;
        }
        if ok {
            for j in 0..n {
                q[j] = spin(&q[j], dphi[j]);
            }
            self.substeps += 1;
        }
        self.dphi = dphi;
        if ok { Ok(()) } else { Err(r) }
    }
}

/// The node part of a split step (fraction `frac`): `implicit_newton::advance` (`MidRows::Split`) or the cheap
/// solve of the same equations (`MidRows::SplitFast`, `implicit_split_nodes`).
fn node_part(p: &RodParams, ws: &mut Workspace, nw: &mut Newton, x: &mut [V3], q: &mut [Quat], frac: f64, s: u64)
             -> Result<(), StepError> {
    match nw.nodes.take() {
        Some(mut nd) => {
            let r = super::implicit_split_nodes::advance(p, ws, nw, &mut nd, x, q, frac, s);
            nw.nodes = Some(nd);
            r
        }
        None => implicit_newton::advance(p, ws, nw, x, q, frac, s),
    }
}

/// One split step (module notes): the node part by `implicit_newton::advance` with the spins frozen (`nw` set up
/// by `Newton::set_rows(MidRows::Split)`), then the k spin substeps. Returns (energy at the start, whether the
/// node part needed substeps).
pub(super) fn step(p: &RodParams, ws: &mut Workspace, nw: &mut Newton, sp: &mut Spins, x: &mut [V3], q: &mut [Quat],
                   rng: &mut Stream, s: u64) -> Result<(f64, bool), StepError> {
    let n = p.n_segments;
    sp.exact = nw.nodes.is_some();
    let e = forces(p, ws, x, q);
    if !e.is_finite() {
        return Err(StepError::NonFinite { step: s });
    }
    for k in 0..=n {
        for a in 0..3 {
            ws.z[k][a] = if p.kt > 0.0 { rng.normal() } else { 0.0 };
        }
    }
    ws.sn.iter_mut().for_each(|v| *v = 0.0);
    // the other torques about d3 (external, end torque), held over the step at their start values
    let mut ct = [[0.0; 3]; 2];
    elastic(p, q, &mut sp.tau, &mut sp.f, &mut sp.de, &mut ct);
    for j in 0..n {
        let o: V3 = std::array::from_fn(|c| ws.tau[j][c] - sp.tau[j][c]);
        sp.other[j] = dot(&o, &d3(&q[j]));
    }
    if nw.strang {
        // `MidRows::SplitStrang`: spins (h/2), nodes (h), spins (h/2); the node part from the spun frames
        spin_part(p, sp, q, rng, 0.5, s)?;
        forces(p, ws, x, q);
    }
    ws.x0.copy_from_slice(x);
    sp.q0.copy_from_slice(q);
    let hand = (ws.hand_f, ws.hand_t, ws.hand_w);
    let mut split = false;
    match node_part(p, ws, nw, x, q, 1.0, s) {
        Ok(()) => {}
        Err(StepError::Constraint { .. }) => {
            split = true;
            x.copy_from_slice(&ws.x0);
            q.copy_from_slice(&sp.q0);
            (ws.hand_f, ws.hand_t, ws.hand_w) = hand;
            // two half steps on the same Brownian path (W/2 +- the bridge, as `implicit::halves`), else substeps
            // with the step's noise held (the last resort)
            let z = ws.z.clone();
            let bz: Vec<V3> = (0..=n).map(|_| if p.kt > 0.0 { [rng.normal(), rng.normal(), rng.normal()] } else { [0.0; 3] }).collect();
            let mut r = Ok(());
            for sign in [1.0, -1.0] {
                for k in 0..=n {
                    ws.z[k] = std::array::from_fn(|a| z[k][a] + sign * bz[k][a]);
                }
                forces(p, ws, x, q);
                r = node_part(p, ws, nw, x, q, 0.5, s);
                if r.is_err() {
                    break;
                }
            }
            ws.z.copy_from_slice(&z);
            match r {
                Ok(()) => {}
                Err(StepError::Constraint { .. }) => {
                    x.copy_from_slice(&ws.x0);
                    q.copy_from_slice(&sp.q0);
                    (ws.hand_f, ws.hand_t, ws.hand_w) = hand;
                    for _ in 0..NODE_SUB {
                        forces(p, ws, x, q);
                        node_part(p, ws, nw, x, q, 1.0 / NODE_SUB as f64, s)?;
                    }
                }
                Err(err) => return Err(err),
            }
        }
        Err(err) => return Err(err),
    }
    spin_part(p, sp, q, rng, if nw.strang { 0.5 } else { 1.0 }, s)?;
    Ok((e, split))
}

/// The spin part of a fraction `frac` of the step: k midpoint substeps (k from the free spin of that fraction),
/// each with its own noise.
fn spin_part(p: &RodParams, sp: &mut Spins, q: &mut [Quat], rng: &mut Stream, frac: f64, s: u64) -> Result<(), StepError> {
    let n = p.n_segments;
    let sig_s = (2.0 * p.kt * frac * p.dt / p.spin_friction).sqrt();
    let k = if p.kt > 0.0 { spin_substeps(sig_s) } else { 1 };
    let h = frac * p.dt / k as f64;
    let sig = (2.0 * p.kt * h * p.spin_friction).sqrt();
    let mut fixed = std::mem::take(&mut sp.fixed);
    for _ in 0..k {
        for j in 0..n {
            fixed[j] = h * sp.other[j] + if p.kt > 0.0 { sig * rng.normal() } else { 0.0 };
        }
        if let Err(r) = sp.substep(p, q, h, &fixed) {
            sp.fixed = fixed;
            return Err(StepError::Constraint { step: s, residual: r });
        }
    }
    sp.fixed = fixed;
    Ok(())
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    pub(in crate::rodbd) fn rod(n: usize, clamped: bool) -> (RodParams, Vec<Quat>, Vec<V3>) {
        let mut p = RodParams { n_segments: n, ds: 0.34, k: [150.0, 400.0, 290.0], kappa0: vec![[0.1, -0.2, 1.8]; n - 1],
                                kt: 4.1, xi_par: 0.95, xi_perp: 1.32, spin_friction: 6.15, dt: 0.0, metric: true,
                                clamp: [None, None], ring: false, end_force: [0.0; 3], end_torque: [0.0; 3], elec: None,
                                hydro: None };
        p.dt = 300.0 * p.stability_limit();
        let (q, x) = crate::rodbd::tests::jittered_rod(n, p.ds, [0.15, -0.1, 0.6]);
        if clamped {
            p.clamp = [Some(q[0]), Some(q[n - 1])];
        }
        (p, q, x)
    }

    /// The largest difference (relative to Lambda) between the tridiagonal matrix [lo, di, up] and central
    /// differences (1e-5 rad) of the spin substep's residual at `dphi`, every entry (zero off the diagonals).
    #[allow(clippy::too_many_arguments)]
    pub(in crate::rodbd) fn tridiagonal_error(sp: &mut Spins, p: &RodParams, q: &[Quat], h: f64, fixed: &[f64], dphi: &[f64],
                                              [lo, di, up]: [&[f64]; 3]) -> f64 {
        let n = dphi.len();
        let e = 1e-5;
        let mut worst: f64 = 0.0;
        for col in 0..n {
            let mut d = dphi.to_vec();
            d[col] += e;
            sp.residual(p, q, h, fixed, &d);
            let rp = sp.res.clone();
            d[col] -= 2.0 * e;
            sp.residual(p, q, h, fixed, &d);
            for row in 0..n {
                let fd = (rp[row] - sp.res[row]) / (2.0 * e);
                let jv = match col as isize - row as isize {
                    -1 => lo[row],
                    0 => di[row],
                    1 => up[row],
                    _ => 0.0,
                };
                worst = worst.max((fd - jv).abs() / p.spin_friction);
            }
        }
        worst
    }

    /// The spin substep's Newton matrix is the Jacobian of its residual: every entry (off the three diagonals
    /// too) against central differences of the residual at an iterate away from zero (anisotropic bending,
    /// intrinsic twist, free and clamped ends); and the substep ends at a root of the residual with d3 unchanged.
    #[test]
    fn spin_substep_newton_matrix_is_the_jacobian_and_solves_the_midpoint_equation() {
        for clamped in [false, true] {
            let n = 9;
            let (p, q, _) = rod(n, clamped);
            let h = p.dt;
            let mut rng = Stream::new(21, 3, 0);
            let fixed: Vec<f64> = (0..n).map(|_| (2.0 * p.kt * h * p.spin_friction).sqrt() * rng.normal()).collect();
            let dphi: Vec<f64> = (0..n).map(|_| 0.3 * rng.normal()).collect();
            let mut sp = Spins::new(n);
            sp.jacobian(&p, &q, h, &dphi);
            let (lo, di, up) = (sp.lo.clone(), sp.di.clone(), sp.up.clone());
            let worst = tridiagonal_error(&mut sp, &p, &q, h, &fixed, &dphi, [&lo, &di, &up]);
            assert!(worst < 1e-5, "clamped {clamped}: worst Jacobian error {worst:e} (relative to Lambda)");
            let off = (0..n).map(|i| lo[i].abs() + up[i].abs()).fold(0.0, f64::max);
            assert!(off > 1e-2 * p.spin_friction, "the spins couple ({off:e})");
            let mut qs = q.clone();
            sp.substep(&p, &mut qs, h, &fixed).expect("the spin substep converges");
            let sol = sp.dphi.clone();
            assert!(sol.iter().fold(0.0f64, |a, v| a.max(v.abs())) > 0.02, "the spins move");
            let r = sp.residual(&p, &q, h, &fixed, &sol);
            assert!(r < 1e-11, "clamped {clamped}: residual {r:e} rad at the solution");
            for j in 0..n {
                let (a, b) = (d3(&q[j]), d3(&qs[j]));
                assert!((0..3).all(|c| (a[c] - b[c]).abs() < 1e-14), "segment {j}: d3 moved");
                let back = spin(&q[j], sol[j]);
                assert!((0..4).all(|c| (back[c] - qs[j][c]).abs() < 1e-14), "segment {j}: spun by the solution");
            }
        }
    }

    /// The split step's seeded run (clamped rod, 300 x the explicit limit; modes 11, 12 (its cheap node solve)
    /// and 13 (12 in the Strang order)) is the same bit for bit on one and two threads (trajectories run in
    /// parallel as the Python kernel runs them), and its node part keeps the bonds.
    #[test]
    fn split_step_seeded_result_is_the_same_on_one_and_two_threads() {
        for mode in [11, 12, 13] {
            split_threads(mode);
        }
    }

    fn split_threads(mode: u8) {
        use rayon::prelude::*;
        let n = 10;
        let (p, q, x) = rod(n, true);
        let runs = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a pool");
            pool.install(|| {
                (0..4u64).into_par_iter().map(|t| super::super::implicit::run(&p, x.clone(), q.clone(), 12, 4, 5, t, 0, mode)
                    .expect("the split steps converge")).collect::<Vec<_>>()
            })
        };
        let (a, b) = (runs(1), runs(2));
        for (t, (ra, rb)) in a.iter().zip(&b).enumerate() {
            assert_eq!(ra.last_x, rb.last_x, "trajectory {t}: nodes");
            assert_eq!(ra.last_q, rb.last_q, "trajectory {t}: frames");
            assert_eq!(ra.energy, rb.energy, "trajectory {t}: energies");
            for j in 0..n {
                let bd: V3 = std::array::from_fn(|c| ra.last_x[j + 1][c] - ra.last_x[j][c]);
                assert!(((dot(&bd, &bd) - p.ds * p.ds) / (p.ds * p.ds)).abs() < 1e-10, "trajectory {t}, bond {j}");
            }
        }
        assert_ne!(a[0].last_q, a[1].last_q, "the trajectories differ");
    }
}

//! (Uses `implicit_newton`'s band layout `at`, `NB`, `W` and its band solvers, visible in the room.)
//! Variants of the implicit step's constraint rows (issue 12; docs/design/rod_bd_midpoint_rows.md), an
//! experiment behind a run option (`MidRows`): the default `Start` is today's step, bit for bit.
//!
//! With the constraint force along the midpoint bonds c_j = u_j + (dx_{j+1} - dx_j)/2 the step is exactly
//! tangent at the midpoint, and its stationary measure has an energy factor exp(-[E(y) - E(x) + d.F(mid)]/kT):
//! the midpoint rule's error along the chord. The rod's joint energies depend on the bonds through the unit
//! tangents only (degree 0), and the midpoint bonds are shorter than ds, which makes that error of order
//! kT h / (xi ds^2) (too cold). `Scaled` evaluates each joint's energy at the midpoint as
//! rho_j rho_{j+1} E_j(frames), rho = |c|/ds (the same energy on the manifold, where rho = 1), and takes its
//! gradient: the spin torques of joint j scale by rho_j rho_{j+1}, the tangential node forces that come
//! through segment s by rho_j rho_{j+1} ds/|c_s| (the derivative of a unit tangent is 1/|c|, where the
//! unscaled step divides by ds); the radial part of the gradient is left out (along c_s: it changes the
//! multipliers only, not dx). A clamp's half joint scales by the rho of its segment.

use super::implicit_newton::{at, band_lu, NB, W};
use crate::chain::cross;
use crate::rodbd::{d3, dot, frame, lab_torque, log_beta, qconj, qmul, spin, transport, Quat, RodParams, V3};

/// Which constraint rows the implicit step uses (the `mid_rows` option of `implicit::run`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MidRows {
    /// The start-of-step bonds u_j with the fixed-point tier first (today's default).
    Start,
    /// The midpoint bonds (`implicit_newton::MID_ROWS`), every step by Newton; the energies unscaled.
    Mid,
    /// The midpoint bonds with the joint energies scaled by rho_j rho_{j+1} (module notes).
    Scaled,
    /// `Scaled` with the step-metric Fixman force (`step_metric_force`) instead of the bare one.
    StepMetric,
    /// `StepMetric` with the radial part of the scaled energy's gradient kept (then B holds its Hessian).
    Radial,
    /// `StepMetric` with B's node-spin coupling dropped (B = node block + spin block).
    NodeB,
    /// `StepMetric` with B (the Jacobian) renewed at every Newton iterate (up to the Jacobian limit).
    FreshB,
    /// `StepMetric` with B held consistently: the force's B is the Jacobian at an iterate within `TOL_B` of the
    /// solution (a fixed point of force and solution; `implicit_newton::advance`), held within each solve.
    Consistent,
    /// `Consistent` with only the bending part of the joint energies scaled (the twist is not bilinear in the
    /// bond directions).
    BendOnly,
    /// `FreshB` with only the bending part of the joint energies scaled.
    FreshBend,
    /// `FreshBend` with the radial part kept and the elastic forces and spin torques averaged along the chord
    /// (3-point Gauss-Legendre in the step fraction, `Chord`) instead of taken at the midpoint.
    Chord,
    /// The split step (`implicit_split`): the nodes by `FreshBend` with the spins frozen, then the spins alone by
    /// midpoint substeps.
    Split,
    /// `Split` with its node part's equations solved cheaply (`implicit_split_nodes`).
    SplitFast,
    /// `SplitFast` in the Strang order spins (h/2), nodes (h), spins (h/2).
    SplitStrang,
}

impl MidRows {
    /// From the kernel's integer code (0 to 13, in the order above); None otherwise.
    pub fn from_code(c: u8) -> Option<Self> {
        match c {
            0 => Some(MidRows::Start),
            1 => Some(MidRows::Mid),
            2 => Some(MidRows::Scaled),
            3 => Some(MidRows::StepMetric),
            4 => Some(MidRows::Radial),
            5 => Some(MidRows::NodeB),
            6 => Some(MidRows::FreshB),
            7 => Some(MidRows::Consistent),
            8 => Some(MidRows::BendOnly),
            9 => Some(MidRows::FreshBend),
            10 => Some(MidRows::Chord),
            11 => Some(MidRows::Split),
            12 => Some(MidRows::SplitFast),
            13 => Some(MidRows::SplitStrang),
            _ => None,
        }
    }
}

/// Frames at the fraction `s` of the step: frame j transported onto the bond u_j + s (dx_{j+1} - dx_j) and spun by
/// s dphi_j (s = 1/2: the midpoint frames). The bonds of one chord stay in one plane, so the transports compose
/// and the frames at s are the same from either end of the step.
pub(super) fn frames_at(p: &RodParams, q: &[Quat], u: &[V3], dx: &[V3], dphi: &[f64], s: f64, qm: &mut [Quat]) {
    for j in 0..p.n_segments {
        let mut t: V3 = std::array::from_fn(|c| u[j][c] + s * (dx[j + 1][c] - dx[j][c]));
        let l = dot(&t, &t).sqrt();
        t.iter_mut().for_each(|v| *v /= l);
        let a = s * dphi[j];
        // (a zero spin is the identity to the bit: the frozen spins of `implicit_split_nodes` skip its sin_cos)
        qm[j] = if a == 0.0 { transport(&q[j], &t) } else { spin(&transport(&q[j], &t), a) };
    }
}

/// Gauss-Legendre points and weights on [0, 1] (3 points: exact to degree 5).
const GAUSS3: [(f64, f64); 3] = [(0.5 - 0.387_298_334_620_741_7, 5.0 / 18.0), (0.5, 4.0 / 9.0), (0.5 + 0.387_298_334_620_741_7, 5.0 / 18.0)];

/// The elastic part of the step's equations: the node forces, spin torques (about d3) and clamp torques at the
/// midpoint, or with `avf` averaged along the chord (the average vector field: with the radial part kept the
/// forces are a true gradient along the chord, so E(y) - E(x) = -d . F_avg up to the quadrature's error, and
/// the energy factor of the reversal ratio vanishes for any extension; the spins' midpoint rule, far from
/// exact with anisotropic bending at large steps, is replaced too).
pub(super) struct Chord {
    /// `Some((radial, bend_only))`: the scaled extension (`mid_elastic`).
    pub(super) scaled: Option<(bool, bool)>,
    pub(super) avf: bool,
    rho: Vec<f64>,
    q: Vec<Quat>,
    t: Vec<V3>,
    f: Vec<V3>,
}

impl Chord {
    pub(super) fn new(n: usize) -> Self {
        Chord { scaled: None, avf: false, rho: vec![0.0; n], q: vec![[1.0, 0.0, 0.0, 0.0]; n], t: vec![[0.0; 3]; n], f: vec![[0.0; 3]; n + 1] }
    }

    /// Forces `f`, spin torques `sp` and clamp torques `ct` of the increments (dx, dphi); the midpoint frames
    /// into `qm`, the midpoint lab torques into `tm` (without `avf`); `de` scratch.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn eval(&mut self, p: &RodParams, q: &[Quat], u: &[V3], dx: &[V3], dphi: &[f64], qm: &mut [Quat], tm: &mut [V3],
                       f: &mut [V3], sp: &mut [f64], de: &mut [V3], ct: &mut [V3; 2]) {
        let n = p.n_segments;
        frames_at(p, q, u, dx, dphi, 0.5, qm);
        if !self.avf {
            mid_elastic(p, self.scaled, u, dx, &mut self.rho, qm, tm, f, de, ct);
            for j in 0..n {
                sp[j] = dot(&tm[j], &d3(&qm[j]));
            }
            return;
        }
        f.iter_mut().for_each(|v| *v = [0.0; 3]);
        sp.iter_mut().for_each(|v| *v = 0.0);
        *ct = [[0.0; 3]; 2];
        for (s, w) in GAUSS3 {
            frames_at(p, q, u, dx, dphi, s, &mut self.q);
            let mut c = [[0.0; 3]; 2];
            if let Some((radial, bend_only)) = self.scaled {
                for j in 0..n {
                    let b: V3 = std::array::from_fn(|a| u[j][a] + s * (dx[j + 1][a] - dx[j][a]));
                    self.rho[j] = dot(&b, &b).sqrt() / p.ds;
                }
                elastic_scaled(p, &self.q, &self.rho, &mut self.t, &mut self.f, de, &mut c, radial, bend_only);
            } else {
                crate::rodbd::elastic(p, &self.q, &mut self.t, &mut self.f, de, &mut c);
            }
            for k in 0..=n {
                for a in 0..3 {
                    f[k][a] += w * self.f[k][a];
                }
            }
            for j in 0..n {
                sp[j] += w * dot(&self.t[j], &d3(&self.q[j]));
            }
            for e in 0..2 {
                for a in 0..3 {
                    ct[e][a] += w * c[e][a];
                }
            }
        }
    }
}

/// rho_j = |c_j| / ds of the midpoint bonds c_j = u_j + (dx_{j+1} - dx_j)/2.
pub(super) fn mid_rho(p: &RodParams, u: &[V3], dx: &[V3], rho: &mut [f64]) {
    for j in 0..p.n_segments {
        let c: V3 = std::array::from_fn(|a| u[j][a] + 0.5 * (dx[j + 1][a] - dx[j][a]));
        rho[j] = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() / p.ds;
    }
}

/// `rodbd::joint` with the bending strains' energy weighted by `wb` and the twist's by `wt` (the gradient of the
/// weighted energy: the derivatives are linear in the moments m_a = dE/dtheta_a). Returns (weighted energy,
/// the unweighted energy of the weighted part, before, after).
pub(super) fn joint_w(p: &RodParams, qa: &Quat, qb: &Quat, h: f64, kappa0: &V3, wb: f64, wt: f64, bend_only: bool) -> (f64, f64, V3, V3) {
    let (th, b) = log_beta(&qmul(&qconj(qa), qb));
    let (mut m, mut e, mut es) = ([0.0; 3], 0.0, 0.0);
    for a in 0..3 {
        let d = th[a] / h - kappa0[a];
        let w = if a < 2 { wb } else { wt };
        m[a] = w * p.k[a] * d;
        let ea = 0.5 * h * p.k[a] * d * d;
        e += w * ea;
        if a < 2 || !bend_only {
            es += ea;
        }
    }
    let tm = cross(&th, &m);
    let ttm = cross(&th, &tm);
    (e, es, std::array::from_fn(|a| -(m[a] + 0.5 * tm[a] + b * ttm[a])), std::array::from_fn(|a| m[a] - 0.5 * tm[a] + b * ttm[a]))
}

/// `super::elastic` of the scaled extension: joint j's energy times rho_j rho_{j+1} (a half joint's times the
/// rho of its segment) and the tangential part of its gradient (module notes); `bend_only`: the bending part
/// of each joint's energy scaled, the twist's not. Open rods only. Returns the scaled energy.
#[allow(clippy::too_many_arguments)]
pub(super) fn elastic_scaled(p: &RodParams, q: &[Quat], rho: &[f64], tau: &mut [V3], f: &mut [V3], de: &mut [V3],
                             clamp_tau: &mut [V3; 2], radial: bool, bend_only: bool) -> f64 {
    debug_assert!(!p.ring);
    let n = p.n_segments;
    let ds = p.ds;
    de.iter_mut().for_each(|v| *v = [0.0; 3]);
    f.iter_mut().for_each(|v| *v = [0.0; 3]);
    // the radial part: -d(rho_s)/d(c_s) = -t_s/ds times the rest of the joint's energy, on the nodes of s
    let mut rad = |s: usize, c: f64| {
        if radial {
            let t = frame(&q[s])[2];
            for a in 0..3 {
                f[s + 1][a] -= c * t[a] / ds;
                f[s][a] += c * t[a] / ds;
            }
        }
    };
    let wt = |w: f64| if bend_only { 1.0 } else { w };
    let mut e = 0.0;
    for j in 0..n - 1 {
        let w = rho[j] * rho[j + 1];
        let (ew, ej, before, after) = joint_w(p, &q[j], &q[j + 1], ds, &p.kappa0[j], w, wt(w), bend_only);
        e += ew;
        rad(j, rho[j + 1] * ej);
        rad(j + 1, rho[j] * ej);
        for a in 0..3 {
            de[j + 1][a] += after[a];
            de[j][a] += before[a];
        }
    }
    *clamp_tau = [[0.0; 3]; 2];
    if let Some(qc) = &p.clamp[0] {
        let w = rho[0];
        let (ew, ej, before, after) = joint_w(p, qc, &q[0], 0.5 * ds, &p.kappa0[0], w, wt(w), bend_only);
        e += ew;
        rad(0, ej);
        for a in 0..3 {
            de[0][a] += after[a];
        }
        clamp_tau[0] = lab_torque(qc, &before);
    }
    if let Some(qc) = &p.clamp[1] {
        let w = rho[n - 1];
        let (ew, ej, before, after) = joint_w(p, &q[n - 1], qc, 0.5 * ds, &p.kappa0[n - 2], w, wt(w), bend_only);
        e += ew;
        rad(n - 1, ej);
        for a in 0..3 {
            de[n - 1][a] += before[a];
        }
        clamp_tau[1] = lab_torque(qc, &after);
    }
    for j in 0..n {
        let fr = frame(&q[j]);
        let t: V3 = std::array::from_fn(|a| -(fr[0][a] * de[j][0] + fr[1][a] * de[j][1] + fr[2][a] * de[j][2]));
        tau[j] = t;
        // d(unit tangent)/d(node) = 1/|c_j| = 1/(rho_j ds)
        let inv = 1.0 / (rho[j] * ds);
        let fb = cross(&t, &fr[2]);
        for a in 0..3 {
            f[j + 1][a] += fb[a] * inv;
            f[j][a] -= fb[a] * inv;
        }
    }
    e
}

/// The elastic forces at the midpoint frames `q`: `rodbd::elastic`, or with `scaled` the scaled extension
/// at the midpoint bonds of the increments `dx` (rho into `rho`; `Some((radial, bend_only))`: with the radial
/// part, with only the bending scaled).
#[allow(clippy::too_many_arguments)]
pub(super) fn mid_elastic(p: &RodParams, scaled: Option<(bool, bool)>, u: &[V3], dx: &[V3], rho: &mut [f64], q: &[Quat], tau: &mut [V3],
                          f: &mut [V3], de: &mut [V3], ct: &mut [V3; 2]) -> f64 {
    if let Some((radial, bend_only)) = scaled {
        mid_rho(p, u, dx, rho);
        elastic_scaled(p, q, rho, tau, f, de, ct, radial, bend_only)
    } else {
        crate::rodbd::elastic(p, q, tau, f, de, ct)
    }
}

/// The band of the inverse Z = A^-1 (entries |i - j| <= W, in `at`'s layout) from the band LU of A (`band_lu`:
/// unit L below the diagonal, U on and above it): the selected inversion (Takahashi, Fagan & Chin 1973;
/// Erisman & Tinney, Commun ACM 18:177 (1975)) from U Z = L^-1 (upper triangular part: Z_ij for i <= j) and
/// Z L = U^-1 (strictly lower part), row and column i from the entries below and right of it, which the band
/// closes: O(m W^2), about one more factorisation.
pub(super) fn band_inverse(lu: &[f64], m: usize, z: &mut [f64]) {
    for i in (0..m).rev() {
        let hi = (i + W).min(m - 1);
        let d = lu[at(i, i)];
        for j in (i + 1..=hi).rev() {
            let mut s = 0.0;
            for k in i + 1..=hi.min(j + W) {
                s += lu[at(i, k)] * z[at(k, j)];
            }
            z[at(i, j)] = -s / d;
        }
        for j in i + 1..=hi {
            let mut s = 0.0;
            for k in i + 1..=hi.min(j + W) {
                s += z[at(j, k)] * lu[at(k, i)];
            }
            z[at(j, i)] = -s;
        }
        let mut s = 0.0;
        for k in i + 1..=hi {
            s += lu[at(i, k)] * z[at(k, i)];
        }
        z[at(i, i)] = (1.0 - s) / d;
    }
}

/// The bordered matrix W = [[B, K^T], [K, 0]] of the step-metric force into `w` (band layout): B from `jel`
/// plus the multipliers' +-mu_j/2 terms, K the midpoint bonds of the increments `dx`; `node_b`: B without its
/// node-spin coupling.
#[allow(clippy::too_many_arguments)]
pub(super) fn bordered(p: &RodParams, jel: &[f64], free: &[bool], u: &[V3], dx: &[V3], mu: &[f64], w: &mut [f64], node_b: bool) {
    let n = p.n_segments;
    let m = NB * (n + 1);
    w.copy_from_slice(jel);
    if node_b {
        // drop the node-spin coupling (spin unknowns at NB k + 4)
        for i in 0..m {
            for j in i.saturating_sub(W)..=(i + W).min(m - 1) {
                if (i % NB == 4) != (j % NB == 4) && (i % NB != 3 && j % NB != 3) {
                    w[at(i, j)] = 0.0;
                }
            }
        }
    }
    for j in 0..n {
        let r = NB * (j + 1) + 3;
        if !free[j] && !free[j + 1] {
            w[at(r, r)] = -1.0;
            continue;
        }
        let cm: V3 = std::array::from_fn(|c| u[j][c] + 0.5 * (dx[j + 1][c] - dx[j][c]));
        let hm = 0.5 * mu[j];
        for (node, sg) in [(j + 1, 1.0), (j, -1.0)] {
            if !free[node] {
                continue;
            }
            for c in 0..3 {
                w[at(NB * node + c, r)] = sg * cm[c];
                w[at(r, NB * node + c)] = sg * cm[c];
                for (other, so) in [(j + 1, 1.0), (j, -1.0)] {
                    if free[other] {
                        w[at(NB * node + c, NB * other + c)] += sg * so * hm;
                    }
                }
            }
        }
    }
}

/// The step-metric Fixman force -(kT/2) grad_z ln det(K(z) B^-1 K(z)^T) at the midpoint z, B held
/// (docs/design/rod_bd_midpoint_rows.md, section 3 and recipe A.2), added to `f`. `jel`: the Newton matrix's
/// friction + elastic part (Xi + (h/2) Hess E and the spins), completed into the bordered matrix W (`bordered`);
/// then, with Z_{k,j} the (node k, multiplier j) entry of W^-1, f_{j+1} -= kT (Z_{j+1,j} - Z_{j,j}),
/// f_j += kT (Z_{j+1,j} - Z_{j,j}) (for a non-symmetric B: -kT grad_z ln det(K(z) B^-1 K^T) with the right K
/// held, the term of the reversal ratio). Z's entries lie within the band: one band LU and its selected
/// inversion (`band_inverse`), O(N). `w`, `z`: band scratch. Err on a singular pivot.
#[allow(clippy::too_many_arguments)]
pub(super) fn step_metric_force(p: &RodParams, jel: &[f64], free: &[bool], u: &[V3], dx: &[V3], mu: &[f64], w: &mut [f64],
                                z: &mut [f64], f: &mut [V3], node_b: bool) -> Result<(), usize> {
    let n = p.n_segments;
    let m = NB * (n + 1);
    bordered(p, jel, free, u, dx, mu, w, node_b);
    band_lu(w, m)?;
    band_inverse(w, m, z);
    for j in 0..n {
        if !free[j] && !free[j + 1] {
            continue;
        }
        let r = NB * (j + 1) + 3;
        // also on a fixed node (its Z rows are zero: W has the identity there): the gradient through its
        // bond's direction, which the clamp's load includes as the bare Fixman force's
        for c in 0..3 {
            let d = p.kt * (z[at(NB * (j + 1) + c, r)] - z[at(NB * j + c, r)]);
            f[j + 1][c] -= d;
            f[j][c] += d;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rodbd::{elastic, qnormalize};

    fn rod(clamped: bool) -> (RodParams, Vec<Quat>) {
        let n = 6;
        let mut p = crate::rodbd::tests::anisotropic_params(n);
        let q: Vec<Quat> = (0..n).map(|j| qnormalize(&[0.9, 0.1 + 0.2 * (j as f64).sin(), -0.3, 0.2 + 0.1 * j as f64])).collect();
        if clamped {
            p.clamp = [Some(qnormalize(&[1.0, 0.1, 0.0, 0.0])), Some(qnormalize(&[0.8, 0.0, 0.3, 0.1]))];
        }
        (p, q)
    }

    /// With B the friction alone (h = 0, mu = 0) and isotropic drag the step-metric force is the bare Fixman
    /// force of the explicit scheme, -(kT/2) grad ln det(C Xi^-1 C^T), at the same bonds.
    #[test]
    fn step_metric_force_at_zero_step_is_the_bare_fixman_force() {
        use crate::rodbd::constraints::{add_metric, Mobility};
        use crate::rodbd::integrator::Workspace;
        let (mut p, q) = rod(false);
        p.xi_par = p.xi_perp;
        let n = p.n_segments;
        let m = NB * (n + 1);
        let u: Vec<V3> = q.iter().map(|qj| { let t = crate::rodbd::d3(qj); std::array::from_fn(|a| p.ds * t[a]) }).collect();
        let mut jel = vec![0.0; m * (2 * W + 1)];
        jel[at(3, 3)] = 1.0;
        jel[at(4, 4)] = 1.0;
        for k in 0..=n {
            for c in 0..3 {
                jel[at(NB * k + c, NB * k + c)] = p.xi_perp;
            }
            if k >= 1 {
                jel[at(NB * k + 4, NB * k + 4)] = p.spin_friction;
            }
        }
        let (mut w, mut col) = (jel.clone(), jel.clone());
        let mut f1 = vec![[0.0; 3]; n + 1];
        step_metric_force(&p, &jel, &vec![true; n + 1], &u, &vec![[0.0; 3]; n + 1], &vec![0.0; n], &mut w, &mut col, &mut f1, false)
            .expect("factorisable");
        let mut mm = Mobility::new(&p);
        mm.update(&u);
        let mut ws = Workspace::new(&p);
        let mut f2 = vec![[0.0; 3]; n + 1];
        add_metric(&mm, &mut ws.sc, &u, p.kt, &mut f2);
        let scale = f2.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        for k in 0..=n {
            for a in 0..3 {
                assert!((f1[k][a] - f2[k][a]).abs() < 1e-9 * scale, "node {k}: {:?} vs {:?}", f1[k], f2[k]);
            }
        }
    }

    /// On the manifold (rho = 1) the scaled extension is the unscaled energy, forces and torques.
    #[test]
    fn scaled_extension_is_the_energy_on_the_manifold() {
        for clamped in [false, true] {
            let (p, q) = rod(clamped);
            let n = p.n_segments;
            let (mut t1, mut f1, mut d1, mut c1) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n + 1], vec![[0.0; 3]; n], [[0.0; 3]; 2]);
            let (mut t2, mut f2, mut d2, mut c2) = (t1.clone(), f1.clone(), d1.clone(), c1);
            let e1 = elastic(&p, &q, &mut t1, &mut f1, &mut d1, &mut c1);
            let e2 = elastic_scaled(&p, &q, &vec![1.0; n], &mut t2, &mut f2, &mut d2, &mut c2, false, false);
            assert!((e1 - e2).abs() < 1e-12 * e1.abs().max(1.0));
            for k in 0..=n {
                for a in 0..3 {
                    assert!((f1[k][a] - f2[k][a]).abs() < 1e-10, "node {k}");
                }
            }
            for j in 0..n {
                for a in 0..3 {
                    assert!((t1[j][a] - t2[j][a]).abs() < 1e-10, "segment {j}");
                }
            }
        }
    }

    /// Gauss-Jordan inverse with partial pivoting and ln|det| (dense reference).
    fn dense_inv(a: &[Vec<f64>]) -> (Vec<Vec<f64>>, f64) {
        let n = a.len();
        let mut m: Vec<Vec<f64>> = a.iter().enumerate().map(|(i, r)| {
            let mut r = r.clone();
            r.extend((0..n).map(|j| if i == j { 1.0 } else { 0.0 }));
            r
        }).collect();
        let mut ld = 0.0;
        for c in 0..n {
            let piv = (c..n).max_by(|&x, &y| m[x][c].abs().total_cmp(&m[y][c].abs())).unwrap();
            m.swap(c, piv);
            let d = m[c][c];
            ld += d.abs().ln();
            m[c].iter_mut().for_each(|v| *v /= d);
            for r in 0..n {
                if r != c {
                    let f = m[r][c];
                    if f != 0.0 {
                        let row = m[c].clone();
                        m[r].iter_mut().zip(&row).for_each(|(v, w)| *v -= f * w);
                    }
                }
            }
        }
        (m.into_iter().map(|r| r[n..].to_vec()).collect(), ld)
    }

    /// The selected inversion gives the band of the inverse of a non-symmetric band matrix (the Newton
    /// matrix's pattern and sign structure: positive and negative pivots) like a dense inverse.
    #[test]
    fn band_inverse_is_the_band_of_the_dense_inverse() {
        let m = 47;
        let mut rng = crate::rng::Stream::new(3, 1, 0);
        let mut band = vec![0.0; m * (2 * W + 1)];
        let mut dense = vec![vec![0.0; m]; m];
        for i in 0..m {
            for j in i.saturating_sub(W)..=(i + W).min(m - 1) {
                let v = if i == j { (if i % NB == 3 { -12.0 } else { 15.0 }) + rng.uniform() } else { rng.uniform() - 0.5 };
                band[at(i, j)] = v;
                dense[i][j] = v;
            }
        }
        let (inv, _) = dense_inv(&dense);
        band_lu(&mut band, m).expect("factorisable");
        let mut z = vec![0.0; band.len()];
        band_inverse(&band, m, &mut z);
        let scale = inv.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        for i in 0..m {
            for j in i.saturating_sub(W)..=(i + W).min(m - 1) {
                assert!((z[at(i, j)] - inv[i][j]).abs() < 1e-12 * scale, "({i}, {j}): {} vs {}", z[at(i, j)], inv[i][j]);
            }
        }
    }

    /// The step-metric force at h > 0 (the Newton matrix's friction + elastic block at an iterate away from
    /// zero, multipliers nonzero, anisotropic drag and bending; free and clamped rods) against central
    /// differences of dense determinants in the midpoint nodes z (K(z) the midpoint bonds): with B symmetrised,
    /// -(kT/2) grad ln det(K B^-1 K^T); with the Newton matrix's own non-symmetric B, -kT grad_z ln det(K(z)
    /// B^-1 K0^T) (K0 held: the reversal ratio's term). Also that B is far from the friction (h (Hess L) ~ Xi),
    /// so that the force differs from the bare Fixman force.
    #[test]
    fn step_metric_force_is_minus_half_kt_grad_log_det_at_a_large_step() {
        use crate::rodbd::implicit_newton::{prepare, Newton};
        for clamped in [false, true] {
            let (p, q, _x, mut ws) = crate::rodbd::tests::jittered_case(clamped);
            let n = p.n_segments;
            let mut nw = Newton::new(&p);
            nw.set_rows(MidRows::Consistent);
            prepare(&p, &mut ws, &mut nw, &q, 1.0, false);
            let mut rng = crate::rng::Stream::new(9, 1, 0);
            let free = ws.mob.free.clone();
            for k in 0..=n {
                if free[k] {
                    nw.dx[k] = [0.03 * rng.normal(), 0.03 * rng.normal(), 0.03 * rng.normal()];
                }
            }
            for j in 0..n {
                nw.dphi[j] = 0.1 * rng.normal();
                nw.mu[j] = 0.5 * rng.normal();
            }
            nw.jacobian(&p, &ws, &q, p.dt).expect("factorisable");
            let m = NB * (n + 1);
            let (dx0, mu) = (nw.dx.clone(), nw.mu.clone());
            let mut jsym = nw.jel.clone();
            for i in 0..m {
                for j in i.saturating_sub(W)..=(i + W).min(m - 1) {
                    jsym[at(i, j)] = 0.5 * (nw.jel[at(i, j)] + nw.jel[at(j, i)]);
                }
            }
            // the unknowns of B (all but the multipliers) and the dense B of the bordered matrix
            let sidx: Vec<usize> = (0..m).filter(|i| i % NB != 3).collect();
            let dense_b = |jel: &[f64]| -> Vec<Vec<f64>> {
                let mut w = jel.to_vec();
                bordered(&p, jel, &free, &ws.u, &dx0, &mu, &mut w, false);
                sidx.iter().map(|&i| sidx.iter().map(|&j| if i.abs_diff(j) <= W { w[at(i, j)] } else { 0.0 }).collect()).collect()
            };
            let kmat = |dx: &[V3]| -> Vec<Vec<f64>> {
                (0..n).map(|j| {
                    let mut row = vec![0.0; sidx.len()];
                    let c: V3 = std::array::from_fn(|a| ws.u[j][a] + 0.5 * (dx[j + 1][a] - dx[j][a]));
                    for (node, sg) in [(j + 1, 1.0), (j, -1.0)] {
                        if free[node] {
                            for a in 0..3 {
                                row[sidx.iter().position(|&i| i == NB * node + a).unwrap()] = sg * c[a];
                            }
                        }
                    }
                    row
                }).collect()
            };
            // ln|det(K1 B^-1 K2^T)|
            let logdet = |binv: &[Vec<f64>], k1: &[Vec<f64>], k2: &[Vec<f64>]| -> f64 {
                let bk: Vec<Vec<f64>> = (0..sidx.len()).map(|r| (0..n).map(|j| (0..sidx.len()).map(|s| binv[r][s] * k2[j][s]).sum()).collect()).collect();
                let mm: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| (0..sidx.len()).map(|r| k1[i][r] * bk[r][j]).sum()).collect()).collect();
                dense_inv(&mm).1
            };
            let k0 = kmat(&dx0);
            let mut forces = Vec::new();
            for (sym, jel) in [(true, &jsym), (false, &nw.jel)] {
                let (binv, _) = dense_inv(&dense_b(jel));
                let (mut w, mut z) = (jel.clone(), jel.clone());
                let mut f = vec![[0.0; 3]; n + 1];
                step_metric_force(&p, jel, &free, &ws.u, &dx0, &mu, &mut w, &mut z, &mut f, false).expect("factorisable");
                let scale = f.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
                let e = 1e-5 * p.ds;
                for k in 0..=n {
                    for a in 0..3 {
                        // z = x + dx/2: a shift e of z is 2 e of dx (a fixed node's too: its bond's direction)
                        let g = |s: f64| {
                            let mut d = dx0.clone();
                            d[k][a] += 2.0 * s * e;
                            let kz = kmat(&d);
                            if sym { 0.5 * logdet(&binv, &kz, &kz) } else { logdet(&binv, &kz, &k0) }
                        };
                        let fd = -p.kt * (g(1.0) - g(-1.0)) / (2.0 * e);
                        assert!((f[k][a] - fd).abs() < 1e-6 * scale, "clamped {clamped} sym {sym} node {k}.{a}: {} vs {fd}", f[k][a]);
                    }
                }
                forces.push(f);
            }
            // B is far from the friction: its non-symmetric part and the force's change are not small
            let asym = (0..m).flat_map(|i| (i.saturating_sub(W)..=(i + W).min(m - 1)).map(move |j| (i, j)))
                .fold(0.0f64, |a, (i, j)| a.max((nw.jel[at(i, j)] - nw.jel[at(j, i)]).abs()));
            assert!(asym > 0.05 * p.xi_perp, "non-symmetric part {asym}");
            let mut jxi = vec![0.0; nw.jel.len()];
            for i in 0..m {
                jxi[at(i, i)] = nw.jel[at(i, i)];
            }
            let (mut w, mut z) = (jxi.clone(), jxi.clone());
            let mut fxi = vec![[0.0; 3]; n + 1];
            step_metric_force(&p, &jxi, &free, &ws.u, &dx0, &mu, &mut w, &mut z, &mut fxi, false).expect("factorisable");
            let dif = (0..=n).flat_map(|k| (0..3).map(move |a| (k, a))).fold(0.0f64, |a, (k, c)| a.max((forces[1][k][c] - fxi[k][c]).abs()));
            let sc = fxi.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(dif > 0.05 * sc, "B's elastic part changes the force by {dif:e} of {sc:e}");
        }
    }

    /// The chord average is a true discrete gradient: with the scaled extension and its radial part,
    /// E(end) - E(start) = -(F_avg . dx + s_avg . dphi) along the step's chord (nodes, bonds' transports and
    /// spins) to the 3-point rule's O(d^6), for a step with the nodes moved ~0.1 ds and the spins turned ~0.5 rad
    /// (free and clamped, anisotropic bending, bending-only scaling or all); the midpoint rule misses it by orders.
    #[test]
    fn chord_average_is_a_discrete_gradient_of_the_scaled_extension() {
        for (clamped, bend_only) in [(false, false), (false, true), (true, true)] {
            let (mut p, q) = rod(clamped);
            let n = p.n_segments;
            if clamped {
                p.clamp = [Some(q[0]), Some(q[n - 1])];
            }
            let u: Vec<V3> = q.iter().map(|qj| { let t = d3(qj); std::array::from_fn(|a| p.ds * t[a]) }).collect();
            let mut rng = crate::rng::Stream::new(4, 1, 0);
            let mut dx = vec![[0.0; 3]; n + 1];
            for k in 0..=n {
                if !clamped || (k > 0 && k < n) {
                    dx[k] = [0.05 * rng.normal(), 0.05 * rng.normal(), 0.05 * rng.normal()];
                }
            }
            let dphi: Vec<f64> = (0..n).map(|_| 0.5 * rng.normal()).collect();
            let energy_at = |s: f64| {
                let mut qs = q.clone();
                frames_at(&p, &q, &u, &dx, &dphi, s, &mut qs);
                let rho: Vec<f64> = (0..n).map(|j| {
                    let b: V3 = std::array::from_fn(|a| u[j][a] + s * (dx[j + 1][a] - dx[j][a]));
                    dot(&b, &b).sqrt() / p.ds
                }).collect();
                let (mut t, mut f, mut de, mut c) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n + 1], vec![[0.0; 3]; n], [[0.0; 3]; 2]);
                elastic_scaled(&p, &qs, &rho, &mut t, &mut f, &mut de, &mut c, true, bend_only)
            };
            let de_exact = energy_at(1.0) - energy_at(0.0);
            let work = |avf: bool| {
                let mut ch = Chord::new(n);
                ch.scaled = Some((true, bend_only));
                ch.avf = avf;
                let (mut qm, mut tm, mut f, mut sp, mut de, mut c) = (q.clone(), vec![[0.0; 3]; n], vec![[0.0; 3]; n + 1], vec![0.0; n], vec![[0.0; 3]; n], [[0.0; 3]; 2]);
                ch.eval(&p, &q, &u, &dx, &dphi, &mut qm, &mut tm, &mut f, &mut sp, &mut de, &mut c);
                -(0..=n).map(|k| dot(&f[k], &dx[k])).sum::<f64>() - (0..n).map(|j| sp[j] * dphi[j]).sum::<f64>()
            };
            let (w_avf, w_mid) = (work(true), work(false));
            assert!(de_exact.abs() > 1.0, "the step changes the energy ({de_exact} pN nm)");
            assert!((w_avf - de_exact).abs() < 1e-4 * de_exact.abs(), "clamped {clamped} bend_only {bend_only}: {w_avf} vs {de_exact}");
            assert!((w_mid - de_exact).abs() > 30.0 * (w_avf - de_exact).abs(), "midpoint {w_mid} vs {de_exact}");
        }
    }
}

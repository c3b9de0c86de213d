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

use super::implicit_newton::{at, band_lu, band_solve, NB, W};
use crate::chain::cross;
use crate::rodbd::{frame, joint, lab_torque, Quat, RodParams, V3};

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
}

impl MidRows {
    /// From the kernel's integer code (0, 1, 2); None otherwise.
    pub fn from_code(c: u8) -> Option<Self> {
        match c {
            0 => Some(MidRows::Start),
            1 => Some(MidRows::Mid),
            2 => Some(MidRows::Scaled),
            3 => Some(MidRows::StepMetric),
            4 => Some(MidRows::Radial),
            5 => Some(MidRows::NodeB),
            6 => Some(MidRows::FreshB),
            _ => None,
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

/// `super::elastic` of the scaled extension: joint j's energy times rho_j rho_{j+1} (a half joint's times the
/// rho of its segment) and the tangential part of its gradient (module notes). Open rods only. Returns the
/// scaled energy.
pub(super) fn elastic_scaled(p: &RodParams, q: &[Quat], rho: &[f64], tau: &mut [V3], f: &mut [V3], de: &mut [V3],
                             clamp_tau: &mut [V3; 2], radial: bool) -> f64 {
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
    let mut e = 0.0;
    for j in 0..n - 1 {
        let w = rho[j] * rho[j + 1];
        let (ej, before, after) = joint(p, &q[j], &q[j + 1], ds, &p.kappa0[j]);
        e += w * ej;
        rad(j, rho[j + 1] * ej);
        rad(j + 1, rho[j] * ej);
        for a in 0..3 {
            de[j + 1][a] += w * after[a];
            de[j][a] += w * before[a];
        }
    }
    *clamp_tau = [[0.0; 3]; 2];
    if let Some(qc) = &p.clamp[0] {
        let w = rho[0];
        let (ej, before, after) = joint(p, qc, &q[0], 0.5 * ds, &p.kappa0[0]);
        e += w * ej;
        rad(0, ej);
        for a in 0..3 {
            de[0][a] += w * after[a];
        }
        let t = lab_torque(qc, &before);
        clamp_tau[0] = std::array::from_fn(|a| w * t[a]);
    }
    if let Some(qc) = &p.clamp[1] {
        let w = rho[n - 1];
        let (ej, before, after) = joint(p, &q[n - 1], qc, 0.5 * ds, &p.kappa0[n - 2]);
        e += w * ej;
        rad(n - 1, ej);
        for a in 0..3 {
            de[n - 1][a] += w * before[a];
        }
        let t = lab_torque(qc, &after);
        clamp_tau[1] = std::array::from_fn(|a| w * t[a]);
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

/// The elastic forces at the midpoint frames `q`: `super::super::elastic`, or with `scaled` the scaled extension
/// at the midpoint bonds of the increments `dx` (rho into `rho`; `Some(true)`: with the radial part).
#[allow(clippy::too_many_arguments)]
pub(super) fn mid_elastic(p: &RodParams, scaled: Option<bool>, u: &[V3], dx: &[V3], rho: &mut [f64], q: &[Quat], tau: &mut [V3],
                          f: &mut [V3], de: &mut [V3], ct: &mut [V3; 2]) -> f64 {
    if let Some(radial) = scaled {
        mid_rho(p, u, dx, rho);
        elastic_scaled(p, q, rho, tau, f, de, ct, radial)
    } else {
        crate::rodbd::elastic(p, q, tau, f, de, ct)
    }
}

/// The step-metric Fixman force -(kT/2) grad_z ln det(K(z) B^-1 K(z)^T) at the midpoint z, B held
/// (docs/design/rod_bd_midpoint_rows.md, section 3 and recipe A.2), added to `f`. `jel`: the Newton matrix's
/// friction + elastic part (Xi + (h/2) Hess E and the spins; from the last Jacobian), completed here into the
/// bordered matrix W = [[B, K^T], [K, 0]] with the midpoint bonds K in both places and B including the
/// multipliers' +-mu_j/2 terms; then, with Z_{k,j} the (node k, multiplier j) entry of W^-1,
/// f_{j+1} -= kT (Z_{j+1,j} - Z_{j,j}), f_j += kT (Z_{j+1,j} - Z_{j,j}). One band LU and one solve per bond
/// (O(N^2): an experiment; the selected inversion of the recipe is O(N)). Err on a singular pivot.
#[allow(clippy::too_many_arguments)]
pub(super) fn step_metric_force(p: &RodParams, jel: &[f64], free: &[bool], u: &[V3], dx: &[V3], mu: &[f64], w: &mut [f64],
                                col: &mut [f64], f: &mut [V3], node_b: bool) -> Result<(), usize> {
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
    band_lu(w, m)?;
    for j in 0..n {
        if !free[j] && !free[j + 1] {
            continue;
        }
        col.iter_mut().for_each(|v| *v = 0.0);
        col[NB * (j + 1) + 3] = 1.0;
        band_solve(w, m, col);
        for c in 0..3 {
            let d = p.kt * (col[NB * (j + 1) + c] - col[NB * j + c]);
            if free[j + 1] {
                f[j + 1][c] -= d;
            }
            if free[j] {
                f[j][c] += d;
            }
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
        let mut p = RodParams { n_segments: n, ds: 0.5, k: [150.0, 400.0, 250.0], kappa0: vec![[0.2, -0.1, 0.8]; n - 1],
                                kt: 4.1, xi_par: 2.0, xi_perp: 3.0, spin_friction: 18.0, dt: 2e-3, metric: false,
                                clamp: [None, None], ring: false, end_force: [0.0; 3], end_torque: [0.0; 3], elec: None,
                                hydro: None };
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
        let (mut w, mut col) = (jel.clone(), vec![0.0; m]);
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
            let e2 = elastic_scaled(&p, &q, &vec![1.0; n], &mut t2, &mut f2, &mut d2, &mut c2, false);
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
}

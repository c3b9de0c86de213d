//! Brownian dynamics of the freely draining bead-rod worm-like chain (Hinch 1994; seed paper eq. 4.3).
//!
//! N + 1 beads of friction xi joined by N rigid bonds of length b:
//!
//!     xi dx_k/dt = F_k + R_k + lambda_k u_k - lambda_{k-1} u_{k-1},     u_k = x_{k+1} - x_k,
//!
//! with F the bending force of eq. (4.2) plus the metric (Fixman) pseudo-force, R the Brownian force
//! (<R R> = 2 kT xi / dt per component and step) and lambda the constraint tensions.
//!
//! Time step (midpoint, Hinch 1994 / Grassia, Hinch & Nitsche 1995): the tensions that keep the bond
//! lengths fixed to first order at x(t) give a half step to x*; forces and bond directions are then
//! taken at x*, the same Brownian force is reused, and the tensions of the full step from x(t) are found
//! by Newton's method so that every bond has length b exactly at x(t + dt). Each linearised system is
//! tridiagonal (O(N)).
//!
//! Metric pseudo-force. Rigid constraints sample exp(-U/kT) sqrt(det G) instead of the flexible-chain
//! (Monte Carlo) distribution exp(-U/kT), with G the N x N constraint metric, G = tridiag(-c_i, 2, -c_i)
//! for equal beads (c_i the cosine of joint i). Adding U_F = (kT/2) ln det G removes the factor. U_F
//! depends on the joint cosines only: dU_F/dc_i = -kT (G^-1)_{i,i+1}, computed in O(N) from the ratios of
//! leading and trailing principal minors.

use crate::chain::{dot, Bending, Law};
use crate::chain_elec::ChainElec;
use crate::rng::Stream;

pub struct BdParams {
    pub n_segments: usize,
    pub b: f64,
    pub bending: Bending,
    pub kt: f64,
    pub xi: f64,
    pub dt: f64,
    pub metric: bool,
    pub scheme: Scheme,
    pub elec: Option<ChainElec>,
}

/// Time-stepping scheme.
/// * `Midpoint`: Hinch's predictor-corrector (the paper's), weak order 1.
/// * `LeimkuhlerMatthews`: one force evaluation per step, Brownian increments averaged over consecutive
///   steps ((R_n + R_{n+1}) / 2), projection onto the constraints along the bond directions at the start
///   of the step (Ciccotti, Lelievre & Vanden-Eijnden 2008). Weak order 1 for the dynamics but second
///   order for equilibrium averages (Leimkuhler & Matthews 2013), at half the cost of the midpoint step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scheme {
    Midpoint,
    LeimkuhlerMatthews,
}

#[derive(Debug)]
pub enum StepError {
    NonFinite { step: u64 },
    Constraint { step: u64, residual: f64 },
}

pub struct Workspace {
    u: Vec<[f64; 3]>,
    f: Vec<[f64; 3]>,
    r: Vec<[f64; 3]>,
    xs: Vec<[f64; 3]>,
    y: Vec<[f64; 3]>,
    lam: Vec<f64>,
    dudc: Vec<f64>,
    // tridiagonal buffers
    lo: Vec<f64>,
    di: Vec<f64>,
    up: Vec<f64>,
    rhs: Vec<f64>,
    tmp: Vec<f64>,
    minor_r: Vec<f64>,
    minor_s: Vec<f64>,
    inv_len: Vec<f64>,
}

impl Workspace {
    pub fn new(n: usize) -> Self {
        let z3 = vec![[0.0; 3]; n + 1];
        Workspace {
            u: vec![[0.0; 3]; n],
            f: z3.clone(),
            r: z3.clone(),
            xs: z3.clone(),
            y: z3,
            lam: vec![0.0; n],
            dudc: vec![0.0; n.saturating_sub(1)],
            lo: vec![0.0; n],
            di: vec![0.0; n],
            up: vec![0.0; n],
            rhs: vec![0.0; n],
            tmp: vec![0.0; n],
            minor_r: vec![0.0; n],
            minor_s: vec![0.0; n + 1],
            inv_len: vec![0.0; n],
        }
    }
}

#[inline]
fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Thomas algorithm for a tridiagonal system (lo[i] x[i-1] + di[i] x[i] + up[i] x[i+1] = rhs[i]).
/// The systems here are diagonally dominant (|off-diagonals| <= 1 < 2), so no pivoting is needed.
/// One division per row (the reciprocal pivot is reused): divisions dominated this solve for short chains.
fn thomas(lo: &[f64], di: &[f64], up: &[f64], rhs: &mut [f64], tmp: &mut [f64]) {
    let n = di.len();
    if n == 0 {
        return;
    }
    let mut rb = 1.0 / di[0];
    rhs[0] *= rb;
    for i in 1..n {
        tmp[i] = up[i - 1] * rb;
        rb = 1.0 / (di[i] - lo[i] * tmp[i]);
        rhs[i] = (rhs[i] - lo[i] * rhs[i - 1]) * rb;
    }
    for i in (0..n - 1).rev() {
        let t = tmp[i + 1] * rhs[i + 1];
        rhs[i] -= t;
    }
}

fn bonds(x: &[[f64; 3]], u: &mut [[f64; 3]]) {
    for i in 0..u.len() {
        u[i] = sub(&x[i + 1], &x[i]);
    }
}

/// dE/dc of one joint (kT units times kt gives pN nm) for the bending law, as a function of c = cos theta.
#[inline]
fn dbend_dc(bending: &Bending, c: f64, s: f64) -> f64 {
    match bending.law {
        Law::KratkyPorod => -bending.g,
        Law::Quadratic => {
            // E = g theta^2 / 2, dtheta/dc = -1/sin(theta); theta/sin(theta) -> 1 as theta -> 0
            let th = s.atan2(c);
            if th < 1e-6 {
                -bending.g * (1.0 + th * th / 6.0)
            } else {
                -bending.g * th / s
            }
        }
    }
}

/// Deterministic forces (bending + optional metric) at positions x, written into ws.f; uses ws.u.
fn forces(p: &BdParams, x: &[[f64; 3]], ws: &mut Workspace) {
    let n = p.n_segments;
    bonds(x, &mut ws.u);
    for f in ws.f.iter_mut() {
        *f = [0.0; 3];
    }
    if let Some(el) = &p.elec {
        // kT/nm -> pN
        let mut fe = vec![[0.0; 3]; n + 1];
        el.add_forces(x, &mut fe);
        for k in 0..=n {
            for a in 0..3 {
                ws.f[k][a] += p.kt * fe[k][a];
            }
        }
    }
    if n < 2 {
        return;
    }
    // on the constraint manifold |u| = b to ~1e-12, where one Newton step for 1/sqrt from 1/b is exact to
    // rounding and much cheaper than sqrt + division; off it (the midpoint predictor) compute it fully
    let inv_b = 1.0 / p.b;
    let b2 = p.b * p.b;
    for i in 0..n {
        let q = dot(&ws.u[i], &ws.u[i]);
        let eps = q / b2 - 1.0;
        ws.inv_len[i] = if eps.abs() < 1e-7 { inv_b * (1.0 - 0.5 * eps) } else { 1.0 / q.sqrt() };
    }
    let inv_len = &ws.inv_len;
    // joint cosines, and dU/dc (pN nm) per joint
    for i in 0..n - 1 {
        let c = dot(&ws.u[i], &ws.u[i + 1]) * inv_len[i] * inv_len[i + 1];
        let s = (1.0 - c * c).max(0.0).sqrt();
        ws.dudc[i] = p.kt * dbend_dc(&p.bending, c, s);
        ws.tmp[i] = c;
    }
    if p.metric {
        // G = tridiag(-c, 2, -c) of size n; (G^-1)_{i,i+1} = c_i / (r_i s_{i+1} - c_i^2) with
        // r_i = 2 - c_{i-1}^2 / r_{i-1} (leading minors' ratios) and s_k = 2 - c_k^2 / s_{k+1} (trailing)
        ws.minor_r[0] = 2.0;
        for i in 1..n {
            let c = ws.tmp[i - 1];
            ws.minor_r[i] = 2.0 - c * c / ws.minor_r[i - 1];
        }
        ws.minor_s[n - 1] = 2.0;
        for k in (0..n - 1).rev() {
            let c = ws.tmp[k];
            ws.minor_s[k] = 2.0 - c * c / ws.minor_s[k + 1];
        }
        for i in 0..n - 1 {
            let c = ws.tmp[i];
            let ginv = c / (ws.minor_r[i] * ws.minor_s[i + 1] - c * c);
            ws.dudc[i] += -p.kt * ginv;
        }
    }
    // chain rule: c = u_i.u_{i+1} / (|u_i| |u_{i+1}|); dc/du_i = (e_{i+1} - c e_i) / |u_i|
    for i in 0..n - 1 {
        let c = ws.tmp[i];
        let g = ws.dudc[i];
        let (a, b) = (inv_len[i], inv_len[i + 1]);
        let mut dcdu0 = [0.0; 3];
        let mut dcdu1 = [0.0; 3];
        for k in 0..3 {
            let e0 = ws.u[i][k] * a;
            let e1 = ws.u[i + 1][k] * b;
            dcdu0[k] = (e1 - c * e0) * a;
            dcdu1[k] = (e0 - c * e1) * b;
        }
        // u_i = x_{i+1} - x_i, u_{i+1} = x_{i+2} - x_{i+1}; F = -dU/dx
        for k in 0..3 {
            ws.f[i][k] += g * dcdu0[k];
            ws.f[i + 1][k] += -g * dcdu0[k] + g * dcdu1[k];
            ws.f[i + 2][k] += -g * dcdu1[k];
        }
    }
}

/// Apply tensions: out_k = F_k + lam_k u_k - lam_{k-1} u_{k-1}.
#[inline]
fn constrained(k: usize, n: usize, f: &[[f64; 3]], lam: &[f64], u: &[[f64; 3]]) -> [f64; 3] {
    let mut v = f[k];
    if k < n {
        for a in 0..3 {
            v[a] += lam[k] * u[k][a];
        }
    }
    if k > 0 {
        for a in 0..3 {
            v[a] -= lam[k - 1] * u[k - 1][a];
        }
    }
    v
}

pub struct Integrator {
    pub p: BdParams,
    ws: Workspace,
    pub max_newton: usize,
    prev: Vec<[f64; 3]>,
    have_prev: bool,
    pub fallbacks: u64,
}

impl Integrator {
    pub fn new(p: BdParams) -> Self {
        let n = p.n_segments;
        Integrator { p, ws: Workspace::new(n), max_newton: 50, prev: vec![[0.0; 3]; n + 1], have_prev: false, fallbacks: 0 }
    }

    /// The Brownian draw carried to the next step by the Leimkuhler-Matthews scheme (zeros before the
    /// first step). Together with the positions it is the full state of the discrete dynamics: a
    /// trajectory restarted from (x, noise) continues exactly as it would have.
    pub fn noise_state(&self) -> Vec<[f64; 3]> {
        if self.have_prev { self.prev.clone() } else { vec![[0.0; 3]; self.prev.len()] }
    }

    pub fn set_noise_state(&mut self, z: &[[f64; 3]]) {
        if self.p.scheme == Scheme::LeimkuhlerMatthews {
            self.prev.copy_from_slice(z);
            self.have_prev = true;
        }
    }

    pub fn step(&mut self, x: &mut [[f64; 3]], rng: &mut Stream, step_index: u64) -> Result<(), StepError> {
        match self.p.scheme {
            Scheme::Midpoint => self.step_midpoint(x, rng, step_index),
            Scheme::LeimkuhlerMatthews => self.step_lm(x, rng, step_index),
        }
    }

    fn step_lm(&mut self, x: &mut [[f64; 3]], rng: &mut Stream, step_index: u64) -> Result<(), StepError> {
        let n = self.p.n_segments;
        let h = self.p.dt / self.p.xi;
        let sig = (2.0 * self.p.kt * self.p.xi / self.p.dt).sqrt();
        if !self.have_prev {
            for k in 0..=n {
                self.prev[k] = [rng.normal(), rng.normal(), rng.normal()];
            }
            self.have_prev = true;
        }
        forces(&self.p, x, &mut self.ws);
        for k in 0..=n {
            let z = [rng.normal(), rng.normal(), rng.normal()];
            for a in 0..3 {
                self.ws.r[k][a] = 0.5 * sig * (self.prev[k][a] + z[a]);
                self.ws.y[k][a] = x[k][a] + h * (self.ws.f[k][a] + self.ws.r[k][a]);
            }
            self.prev[k] = z;
        }
        for i in 0..n {
            self.ws.lam[i] = 0.0;
        }
        self.project(x, step_index).or_else(|_| self.substeps(x, step_index))
    }

    /// Fallback for the rare step whose projection has no nearby solution (a large Brownian kick at a
    /// large dt): the same step is redone as `SUBSTEPS` explicit substeps with the step's Brownian force
    /// held constant and the deterministic forces and projection directions renewed at each substep.
    /// The step remains a consistent discretisation, the random path is unchanged, and a run never dies
    /// on an unlucky draw; the number of fallbacks is counted.
    fn substeps(&mut self, x: &mut [[f64; 3]], step_index: u64) -> Result<(), StepError> {
        const SUBSTEPS: usize = 8;
        let n = self.p.n_segments;
        let h = self.p.dt / self.p.xi / SUBSTEPS as f64;
        let x0: Vec<[f64; 3]> = x.to_vec();
        self.fallbacks += 1;
        for _ in 0..SUBSTEPS {
            forces(&self.p, x, &mut self.ws);
            for k in 0..=n {
                for a in 0..3 {
                    self.ws.y[k][a] = x[k][a] + h * (self.ws.f[k][a] + self.ws.r[k][a]);
                }
            }
            for i in 0..n {
                self.ws.lam[i] = 0.0;
            }
            if let Err(e) = self.project(x, step_index) {
                x.copy_from_slice(&x0);
                return Err(e);
            }
        }
        Ok(())
    }

    /// Move y onto the constraints along the directions ws.u by Newton on the tensions (ws.lam holds
    /// the initial guess of mu = lam dt / xi) and write the result into x.
    fn project(&mut self, x: &mut [[f64; 3]], step_index: u64) -> Result<(), StepError> {
        let n = self.p.n_segments;
        let ws = &mut self.ws;
        let b2 = self.p.b * self.p.b;
        let mut converged = false;
        let mut resid = f64::INFINITY;
        let umax2 = ws.u.iter().map(|u| dot(u, u)).fold(0.0, f64::max);
        for _ in 0..self.max_newton {
            resid = 0.0;
            for i in 0..n {
                let mut d = sub(&ws.y[i + 1], &ws.y[i]);
                for a in 0..3 {
                    d[a] -= 2.0 * ws.lam[i] * ws.u[i][a];
                    if i + 1 < n {
                        d[a] += ws.lam[i + 1] * ws.u[i + 1][a];
                    }
                    if i > 0 {
                        d[a] += ws.lam[i - 1] * ws.u[i - 1][a];
                    }
                }
                let g = dot(&d, &d) - b2;
                resid = resid.max(g.abs() / b2);
                ws.rhs[i] = -g;
                ws.di[i] = -4.0 * dot(&d, &ws.u[i]);
                ws.lo[i] = if i > 0 { 2.0 * dot(&d, &ws.u[i - 1]) } else { 0.0 };
                ws.up[i] = if i + 1 < n { 2.0 * dot(&d, &ws.u[i + 1]) } else { 0.0 };
            }
            if !resid.is_finite() {
                return Err(StepError::NonFinite { step: step_index });
            }
            // |d|^2 = b^2 to 1e-11 relative: bond lengths exact to 5e-12 (quadratic convergence gets there
            // in about three iterations from mu = 0)
            if resid < 1e-11 {
                converged = true;
                break;
            }
            thomas(&ws.lo, &ws.di, &ws.up, &mut ws.rhs, &mut ws.tmp);
            let mut dmax: f64 = 0.0;
            for i in 0..n {
                ws.lam[i] += ws.rhs[i];
                dmax = dmax.max(ws.rhs[i].abs());
            }
            // g_i(mu) = |d_i(mu)|^2 - b^2 is exactly quadratic in mu, so after a Newton correction D the new
            // residual is exactly |D_{i-1} u_{i-1} - 2 D_i u_i + D_{i+1} u_{i+1}|^2 <= 16 max|D|^2 max|u|^2:
            // once that bound is below the tolerance the step is converged without evaluating it again
            // (saves one of the ~4 residual passes of a typical step)
            if 16.0 * dmax * dmax * umax2 < 1e-11 * b2 {
                converged = true;
                break;
            }
        }
        if !converged {
            return Err(StepError::Constraint { step: step_index, residual: resid });
        }
        for k in 0..=n {
            x[k] = constrained(k, n, &ws.y, &ws.lam, &ws.u);
        }
        Ok(())
    }

    /// One midpoint step; x is updated in place.
    fn step_midpoint(&mut self, x: &mut [[f64; 3]], rng: &mut Stream, step_index: u64) -> Result<(), StepError> {
        let n = self.p.n_segments;
        let dt = self.p.dt;
        let xi = self.p.xi;
        let sig = (2.0 * self.p.kt * xi / dt).sqrt();
        for k in 0..=n {
            self.ws.r[k] = [sig * rng.normal(), sig * rng.normal(), sig * rng.normal()];
        }
        // predictor: forces at x, tensions of the velocity constraint u_i . (v_{i+1} - v_i) = 0
        forces(&self.p, x, &mut self.ws);
        for k in 0..=n {
            for a in 0..3 {
                self.ws.f[k][a] += self.ws.r[k][a];
            }
        }
        {
            let ws = &mut self.ws;
            for i in 0..n {
                ws.di[i] = -2.0 * dot(&ws.u[i], &ws.u[i]);
                ws.lo[i] = if i > 0 { dot(&ws.u[i], &ws.u[i - 1]) } else { 0.0 };
                ws.up[i] = if i + 1 < n { dot(&ws.u[i], &ws.u[i + 1]) } else { 0.0 };
                let df = sub(&ws.f[i + 1], &ws.f[i]);
                ws.rhs[i] = -dot(&ws.u[i], &df);
            }
            thomas(&ws.lo, &ws.di, &ws.up, &mut ws.rhs, &mut ws.tmp);
            ws.lam.copy_from_slice(&ws.rhs);
            let h = 0.5 * dt / xi;
            for k in 0..=n {
                let v = constrained(k, n, &ws.f, &ws.lam, &ws.u);
                for a in 0..3 {
                    ws.xs[k][a] = x[k][a] + h * v[a];
                }
            }
        }
        // corrector: forces and bond directions at the midpoint, same Brownian force
        let xs = std::mem::take(&mut self.ws.xs);
        forces(&self.p, &xs, &mut self.ws);
        self.ws.xs = xs;
        let ws = &mut self.ws;
        let h = dt / xi;
        for k in 0..=n {
            for a in 0..3 {
                ws.y[k][a] = x[k][a] + h * (ws.f[k][a] + ws.r[k][a]);
            }
        }
        // Newton on mu = lam dt / xi: |w_i + mu_{i+1} u_{i+1} - 2 mu_i u_i + mu_{i-1} u_{i-1}|^2 = b^2
        // (u = midpoint bonds, w = bonds of y); start from the midpoint tensions
        for i in 0..n {
            ws.lam[i] *= h;
        }
        self.project(x, step_index).or_else(|_| self.substeps(x, step_index))
    }
}

pub fn end_distance(x: &[[f64; 3]]) -> f64 {
    let e = sub(&x[x.len() - 1], &x[0]);
    dot(&e, &e).sqrt()
}

pub fn max_bond_error(x: &[[f64; 3]], b: f64) -> f64 {
    let mut m: f64 = 0.0;
    for i in 0..x.len() - 1 {
        let u = sub(&x[i + 1], &x[i]);
        m = m.max((dot(&u, &u).sqrt() - b).abs() / b);
    }
    m
}

pub fn mean_cos(x: &[[f64; 3]]) -> f64 {
    let n = x.len() - 1;
    if n < 2 {
        return f64::NAN;
    }
    let mut s = 0.0;
    for i in 0..n - 1 {
        let u = sub(&x[i + 1], &x[i]);
        let v = sub(&x[i + 2], &x[i + 1]);
        s += dot(&u, &v) / (dot(&u, &u) * dot(&v, &v)).sqrt();
    }
    s / (n - 1) as f64
}

pub fn com(x: &[[f64; 3]]) -> [f64; 3] {
    let mut c = [0.0; 3];
    for p in x {
        for a in 0..3 {
            c[a] += p[a];
        }
    }
    let m = x.len() as f64;
    [c[0] / m, c[1] / m, c[2] / m]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(metric: bool) -> BdParams {
        BdParams { n_segments: 6, b: 10.0, bending: Bending { law: Law::Quadratic, g: 4.82 }, kt: 4.1, xi: 20.0, dt: 1.0, metric, scheme: Scheme::Midpoint, elec: None }
    }

    fn metric_energy(x: &[[f64; 3]], kt: f64) -> f64 {
        // (kT/2) ln det G by the plain tridiagonal determinant recurrence
        let n = x.len() - 1;
        let u: Vec<[f64; 3]> = (0..n).map(|i| sub(&x[i + 1], &x[i])).collect();
        let c: Vec<f64> = (0..n - 1).map(|i| dot(&u[i], &u[i + 1]) / (dot(&u[i], &u[i]) * dot(&u[i + 1], &u[i + 1])).sqrt()).collect();
        let (mut t0, mut t1) = (1.0, 2.0);
        for i in 1..n {
            let t2 = 2.0 * t1 - c[i - 1] * c[i - 1] * t0;
            t0 = t1;
            t1 = t2;
        }
        0.5 * kt * t1.ln()
    }

    fn bend_energy(x: &[[f64; 3]], p: &BdParams) -> f64 {
        let n = x.len() - 1;
        let mut e = 0.0;
        for i in 0..n - 1 {
            let u = sub(&x[i + 1], &x[i]);
            let v = sub(&x[i + 2], &x[i + 1]);
            let c = dot(&u, &v) / (dot(&u, &u) * dot(&v, &v)).sqrt();
            let th = c.clamp(-1.0, 1.0).acos();
            e += 0.5 * p.bending.g * th * th * p.kt;
        }
        e
    }

    #[test]
    fn forces_are_minus_gradient() {
        let mut rng = Stream::new(3, 0, 0);
        for metric in [false, true] {
            let p = params(metric);
            let x: Vec<[f64; 3]> = (0..=6).map(|i| [rng.normal() * 3.0, rng.normal() * 3.0, i as f64 * 8.0]).collect();
            let mut ws = Workspace::new(6);
            forces(&p, &x, &mut ws);
            let e = |y: &Vec<[f64; 3]>| bend_energy(y, &p) + if metric { metric_energy(y, p.kt) } else { 0.0 };
            for k in 0..=6 {
                for a in 0..3 {
                    let h = 1e-6;
                    let mut xp = x.clone();
                    xp[k][a] += h;
                    let mut xm = x.clone();
                    xm[k][a] -= h;
                    let fd = -(e(&xp) - e(&xm)) / (2.0 * h);
                    assert!((fd - ws.f[k][a]).abs() < 1e-6 * (1.0 + fd.abs()), "metric={metric} k={k} a={a}: {fd} vs {}", ws.f[k][a]);
                }
            }
        }
    }

    #[test]
    fn end_to_end_variance_matches_dense_projector() {
        // v^T (I - C^T (C C^T)^-1 C) v by dense Gaussian elimination, for chains of 1..6 bonds
        let mut rng = Stream::new(5, 0, 0);
        for nb in 1..=6usize {
            let x: Vec<[f64; 3]> = (0..=nb).map(|i| [rng.normal() * 4.0, rng.normal() * 4.0, i as f64 * 7.0]).collect();
            let n = {
                let v = [rng.normal(), rng.normal(), rng.normal()];
                let l = dot(&v, &v).sqrt();
                [v[0] / l, v[1] / l, v[2] / l]
            };
            let dim = 3 * (nb + 1);
            let mut c = vec![vec![0.0; dim]; nb];
            for i in 0..nb {
                let u = sub(&x[i + 1], &x[i]);
                for a in 0..3 {
                    c[i][3 * i + a] = -u[a];
                    c[i][3 * (i + 1) + a] = u[a];
                }
            }
            let mut v = vec![0.0; dim];
            for a in 0..3 {
                v[a] -= n[a];
                v[3 * nb + a] += n[a];
            }
            let cv: Vec<f64> = c.iter().map(|r| r.iter().zip(&v).map(|(p, q)| p * q).sum()).collect();
            let mut m: Vec<Vec<f64>> = (0..nb).map(|i| (0..nb).map(|j| c[i].iter().zip(&c[j]).map(|(p, q)| p * q).sum()).collect()).collect();
            let mut y = cv.clone();
            for k in 0..nb {
                for i in k + 1..nb {
                    let f = m[i][k] / m[k][k];
                    for j in k..nb {
                        m[i][j] -= f * m[k][j];
                    }
                    y[i] -= f * y[k];
                }
            }
            for k in (0..nb).rev() {
                for j in k + 1..nb {
                    y[k] -= m[k][j] * y[j];
                }
                y[k] /= m[k][k];
            }
            let dense = 2.0 - cv.iter().zip(&y).map(|(p, q)| p * q).sum::<f64>();
            let ours = end_to_end_variance(&x, &n, 1.0, 2.0, 1.0); // scale 2 kT dt / xi = 1
            assert!((dense - ours).abs() < 1e-12, "nb={nb}: dense {dense} vs {ours}");
        }
    }

    #[test]
    fn steps_keep_bonds() {
        for scheme in [Scheme::Midpoint, Scheme::LeimkuhlerMatthews] {
            let mut p = params(true);
            p.scheme = scheme;
            let mut it = Integrator::new(p);
            let mut x: Vec<[f64; 3]> = (0..=6).map(|i| [0.0, 0.0, i as f64 * 10.0]).collect();
            let mut rng = Stream::new(1, 0, 0);
            for s in 0..2000 {
                it.step(&mut x, &mut rng, s).unwrap();
                assert!(max_bond_error(&x, 10.0) < 1e-11);
            }
        }
    }
}

const PURPOSE_BD: u64 = 20;
const PURPOSE_INIT: u64 = 21;

/// An equilibrium configuration of the phantom chain (exact growth), with |R| > min_r, from the
/// trajectory's own initial-configuration stream.
pub fn equilibrium_configuration(n: usize, b: f64, bending: Bending, seed: u64, index: u64, min_r: f64) -> Vec<[f64; 3]> {
    let sampler = crate::chain::JointSampler::new(bending);
    let mut rng = Stream::new(seed, PURPOSE_INIT, index);
    loop {
        let mut f = crate::chain::Frame::z();
        let mut x = vec![[0.0; 3]; n + 1];
        x[1] = [0.0, 0.0, b];
        for j in 1..n {
            let (c, s) = sampler.sample(&mut rng);
            let (cp, sp) = sampler.azimuth(&mut rng);
            f.bend(c, s, cp, sp);
            for a in 0..3 {
                x[j + 1][a] = x[j][a] + b * f.t[a];
            }
        }
        if end_distance(&x) > min_r {
            return x;
        }
    }
}

pub struct EquilibriumTrace {
    pub r: Vec<f64>,
    pub mean_cos: Vec<f64>,
    pub com: Vec<[f64; 3]>,
    pub positions: Vec<[f64; 3]>,
    pub max_bond_error: f64,
    pub last: Vec<[f64; 3]>,
    pub fallbacks: u64,
}

/// `chunk` numbers the pieces of a long trajectory run in several calls: piece c of trajectory t draws
/// from its own stream, so that pieces never reuse random numbers.
#[allow(clippy::too_many_arguments)]
pub fn run_equilibrium(p: BdParams, x0: Vec<[f64; 3]>, steps: u64, record_every: u64, seed: u64, traj: u64,
                       chunk: u64, keep_positions: bool) -> Result<EquilibriumTrace, StepError> {
    let b = p.b;
    let mut it = Integrator::new(p);
    let mut rng = Stream::new(seed, PURPOSE_BD + (chunk << 16), traj);
    let mut x = x0;
    let nrec = (steps / record_every) as usize;
    let mut out = EquilibriumTrace { r: Vec::with_capacity(nrec), mean_cos: Vec::with_capacity(nrec),
        com: Vec::with_capacity(nrec), positions: Vec::new(), max_bond_error: 0.0, last: Vec::new(), fallbacks: 0 };
    for s in 1..=steps {
        it.step(&mut x, &mut rng, s)?;
        if s % record_every == 0 {
            out.r.push(end_distance(&x));
            out.mean_cos.push(mean_cos(&x));
            out.com.push(com(&x));
            out.max_bond_error = out.max_bond_error.max(max_bond_error(&x, b));
            if keep_positions {
                out.positions.extend_from_slice(&x);
            }
        }
    }
    out.max_bond_error = out.max_bond_error.max(max_bond_error(&x, b));
    out.fallbacks = it.fallbacks;
    out.last = x;
    Ok(out)
}

/// Variance (nm^2) of the end-to-end vector's component along the unit vector `n` accumulated by the
/// constrained Brownian motion in a time `dt` from configuration x:
///
///     var = (2 kT dt / xi) (v^T v - (C v)^T (C C^T)^-1 (C v)),
///
/// with v = n at the last bead and -n at the first, C the bond-constraint gradient (rows -u_i at bead i,
/// +u_i at bead i+1), C C^T = b^2 G and G = tridiag(-c_i, 2, -c_i). C v has only two non-zero entries,
/// u_0.n and u_{N-1}.n, so two tridiagonal solves give the three elements of G^-1 that are needed. The
/// rigid end bonds make this smaller than the free-bead value 2 (2 kT dt / xi).
pub fn end_to_end_variance(x: &[[f64; 3]], n: &[f64; 3], kt: f64, xi: f64, dt: f64) -> f64 {
    let nb = x.len() - 1;
    let scale = 2.0 * kt * dt / xi;
    if nb < 2 {
        // a dimer's end-to-end length is fixed: only rotation remains
        let u = sub(&x[1], &x[0]);
        let w = dot(&u, n);
        return scale * (2.0 - 2.0 * w * w / dot(&u, &u));
    }
    let u: Vec<[f64; 3]> = (0..nb).map(|i| sub(&x[i + 1], &x[i])).collect();
    let len: Vec<f64> = u.iter().map(|v| dot(v, v).sqrt()).collect();
    let c: Vec<f64> = (0..nb - 1).map(|i| dot(&u[i], &u[i + 1]) / (len[i] * len[i + 1])).collect();
    let lo: Vec<f64> = (0..nb).map(|i| if i > 0 { -c[i - 1] } else { 0.0 }).collect();
    let up: Vec<f64> = (0..nb).map(|i| if i + 1 < nb { -c[i] } else { 0.0 }).collect();
    let di = vec![2.0; nb];
    let mut tmp = vec![0.0; nb];
    let mut z0 = vec![0.0; nb];
    z0[0] = 1.0;
    thomas(&lo, &di, &up, &mut z0, &mut tmp);
    let mut z1 = vec![0.0; nb];
    z1[nb - 1] = 1.0;
    thomas(&lo, &di, &up, &mut z1, &mut tmp);
    // unit bonds: (C v)_i / b with b -> |u_i|
    let w0 = dot(&u[0], n) / len[0];
    let w1 = dot(&u[nb - 1], n) / len[nb - 1];
    let quad = w0 * w0 * z0[0] + 2.0 * w0 * w1 * z0[nb - 1] + w1 * w1 * z1[nb - 1];
    scale * (2.0 - quad).max(0.0)
}

/// Probability that the continuous path of |R| dipped to a or below during a step that went from r0 to r1
/// (both > a), given the end points (Brownian-bridge crossing; half-space approximation of the sphere,
/// valid when sqrt(var) << a): exp(-2 (r0 - a)(r1 - a) / var).
#[inline]
pub fn bridge_hit_probability(r0: f64, r1: f64, a: f64, var: f64) -> f64 {
    if var <= 0.0 {
        return 0.0;
    }
    (-2.0 * (r0 - a) * (r1 - a) / var).exp()
}

const PURPOSE_BRIDGE: u64 = 22;

/// The Brownian-bridge closure test between two sampled steps, with its own random stream (so that the
/// dynamics' random numbers are unchanged).
struct BridgeTest {
    a: f64,
    kt: f64,
    xi: f64,
    dt: f64,
    // the largest variance the bridge can use (v^T P v <= v^T v = 2): a cheap bound that skips the exact
    // variance on almost every step
    var_max: f64,
    rng: Stream,
}

impl BridgeTest {
    fn new(p: &BdParams, a: f64, rng: Stream) -> Self {
        BridgeTest { a, kt: p.kt, xi: p.xi, dt: p.dt, var_max: 4.0 * p.kt * p.dt / p.xi, rng }
    }

    /// Whether the path from |R| = r_prev to |R| = r (both above a; x the configuration after the step)
    /// is declared to have crossed a in between.
    fn crossed(&mut self, x: &[[f64; 3]], r_prev: f64, r: f64) -> bool {
        let a = self.a;
        if r_prev <= a || r <= a || 2.0 * (r_prev - a) * (r - a) >= 40.0 * self.var_max {
            return false;
        }
        let e = sub(&x[x.len() - 1], &x[0]);
        let nh = [e[0] / r, e[1] / r, e[2] / r];
        let var = end_to_end_variance(x, &nh, self.kt, self.xi, self.dt);
        self.rng.uniform() < bridge_hit_probability(r_prev, r, a, var)
    }
}

/// Steps until |R| <= a_reac (first passage), or max_steps (censored).
///
/// With `bridge`, a closure is also counted when the continuous-time path between two sampled steps
/// is likely to have crossed a (`bridge_hit_probability`, tested against a uniform from the trajectory's
/// own bridge stream so that the dynamics' random numbers are unchanged). Sampling R only at the steps
/// misses excursions below a that return within a step: the first-passage time is then that of a smaller
/// effective radius, a - 0.58 sqrt(var) (Siegmund's correction), about 10 % too long at a = 5 nm,
/// dt = 1 ns. The bridge test removes that bias to first order.
/// Returns (steps, censored, bond error, fallback steps).
#[allow(clippy::too_many_arguments)]
pub fn run_first_passage(p: BdParams, x0: Vec<[f64; 3]>, a_reac: f64, max_steps: u64, seed: u64, traj: u64,
                         bridge: bool) -> Result<(u64, bool, f64, u64), StepError> {
    let b = p.b;
    let mut test = BridgeTest::new(&p, a_reac, Stream::new(seed, PURPOSE_BRIDGE, traj));
    let mut it = Integrator::new(p);
    let mut rng = Stream::new(seed, PURPOSE_BD, traj);
    let mut x = x0;
    let a2 = a_reac * a_reac;
    let mut err: f64 = 0.0;
    let mut r_prev = end_distance(&x);
    for s in 1..=max_steps {
        it.step(&mut x, &mut rng, s)?;
        let e = sub(&x[x.len() - 1], &x[0]);
        let r2 = dot(&e, &e);
        if r2 <= a2 {
            err = err.max(max_bond_error(&x, b));
            return Ok((s, false, err, it.fallbacks));
        }
        if bridge {
            let r = r2.sqrt();
            if test.crossed(&x, r_prev, r) {
                err = err.max(max_bond_error(&x, b));
                return Ok((s, false, err, it.fallbacks));
            }
            r_prev = r;
        }
        if s % 4096 == 0 {
            err = err.max(max_bond_error(&x, b));
        }
    }
    Ok((max_steps, true, err.max(max_bond_error(&x, b)), it.fallbacks))
}

const PURPOSE_FFS: u64 = 30;

pub type State = (Vec<[f64; 3]>, Vec<[f64; 3]>);

/// Forward flux sampling, stage 0: an equilibrium run of `steps` from x0, recording every crossing of
/// R = lambda0 from above (R > lambda0 before the step, R <= lambda0 after) and the state (positions and
/// the integrator's noise memory) just after it (at most `keep` of them).
/// Returns (crossings, stored states, fallbacks).
pub fn ffs_flux(p: BdParams, x0: Vec<[f64; 3]>, lambda0: f64, steps: u64, keep: usize, seed: u64, traj: u64)
                -> Result<(u64, Vec<State>, u64), StepError> {
    let mut it = Integrator::new(p);
    let mut rng = Stream::new(seed, PURPOSE_FFS, traj);
    let mut x = x0;
    let mut above = end_distance(&x) > lambda0;
    let mut crossings = 0u64;
    let mut stored = Vec::new();
    for s in 1..=steps {
        it.step(&mut x, &mut rng, s)?;
        let now_above = end_distance(&x) > lambda0;
        if above && !now_above {
            crossings += 1;
            if stored.len() < keep {
                stored.push((x.clone(), it.noise_state()));
            }
        }
        above = now_above;
    }
    Ok((crossings, stored, it.fallbacks))
}

/// Forward flux sampling, one trial: from the state (x0, noise0) run until R <= r_success (outcome 1),
/// R > r_fail (outcome 0) or max_steps (outcome 2). Returns (outcome, steps, final state, fallbacks).
/// `bridge` applies the Brownian-bridge crossing test of `run_first_passage` to r_success (used for the
/// last interface, the reaction radius, so that FFS and brute force estimate the same quantity).
/// The noise memory must travel with the positions: with the Leimkuhler-Matthews scheme consecutive
/// increments share a draw, and dropping it at an interface biases the crossing probabilities.
#[allow(clippy::too_many_arguments)]
pub fn ffs_trial(p: BdParams, x0: Vec<[f64; 3]>, noise0: Vec<[f64; 3]>, r_success: f64, r_fail: f64, max_steps: u64,
                 seed: u64, stage: u64, trial: u64, bridge: bool) -> Result<(u8, u64, State, u64), StepError> {
    let mut test = BridgeTest::new(&p, r_success, Stream::new(seed, PURPOSE_BRIDGE + (stage << 16), trial));
    let mut it = Integrator::new(p);
    it.set_noise_state(&noise0);
    let mut rng = Stream::new(seed, PURPOSE_FFS + 1 + stage, trial);
    let mut x = x0;
    let mut r_prev = end_distance(&x);
    for s in 1..=max_steps {
        it.step(&mut x, &mut rng, s)?;
        let r = end_distance(&x);
        let hit = r <= r_success || bridge && test.crossed(&x, r_prev, r);
        r_prev = r;
        if hit {
            let z = it.noise_state();
            return Ok((1, s, (x, z), it.fallbacks));
        }
        if r > r_fail {
            let z = it.noise_state();
            return Ok((0, s, (x, z), it.fallbacks));
        }
    }
    let z = it.noise_state();
    Ok((2, max_steps, (x, z), it.fallbacks))
}

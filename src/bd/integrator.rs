//! The bead-rod time step: deterministic forces (bending, metric, electrostatics), the projection onto the
//! bond constraints by Newton on the tensions, and the midpoint and Leimkuhler-Matthews steps.

use super::hi::HiStep;
use super::{BdParams, Scheme, StepError};
use crate::bonds::{metric_minors, residual_rows};
use crate::chain::{dot, Bending, Law};
use crate::rng::Stream;

/// Buffers of one integrator, allocated once per trajectory.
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
    // electrostatic forces (kT/nm) and the start of a step redone by substeps
    fe: Vec<[f64; 3]>,
    x0: Vec<[f64; 3]>,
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
            fe: vec![[0.0; 3]; n + 1],
            x0: vec![[0.0; 3]; n + 1],
        }
    }

    /// The forces of the last `forces` call.
    #[cfg(test)]
    pub fn forces(&self) -> &[[f64; 3]] {
        &self.f
    }

    /// The forces of the last `forces` call (pN).
    pub(super) fn forces_slice(&self) -> &[[f64; 3]] {
        &self.f
    }
}

#[inline]
pub(super) fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Thomas algorithm for a tridiagonal system (lo[i] x[i-1] + di[i] x[i] + up[i] x[i+1] = rhs[i]).
/// The systems here are diagonally dominant (|off-diagonals| <= 1 < 2), so no pivoting is needed.
/// One division per row (the reciprocal pivot is reused): divisions dominated this solve for short chains.
pub(super) fn thomas(lo: &[f64], di: &[f64], up: &[f64], rhs: &mut [f64], tmp: &mut [f64]) {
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
pub(super) fn forces(p: &BdParams, x: &[[f64; 3]], ws: &mut Workspace) {
    let n = p.n_segments;
    bonds(x, &mut ws.u);
    for f in ws.f.iter_mut() {
        *f = [0.0; 3];
    }
    if let Some(el) = &p.elec {
        // kT/nm -> pN
        ws.fe.iter_mut().for_each(|v| *v = [0.0; 3]);
        el.add_forces(x, &mut ws.fe);
        for k in 0..=n {
            for a in 0..3 {
                ws.f[k][a] += p.kt * ws.fe[k][a];
            }
        }
    }
    if let Some(ev) = &p.ev {
        ev.add_forces(x, p.kt, &mut ws.f);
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
        metric_minors(&ws.tmp[..n - 1], &mut ws.minor_r, &mut ws.minor_s);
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

/// The time stepper of one trajectory: parameters, workspace and the noise memory of the
/// Leimkuhler-Matthews scheme.
pub struct Integrator {
    pub p: BdParams,
    ws: Workspace,
    pub max_newton: usize,
    prev: Vec<[f64; 3]>,
    have_prev: bool,
    pub fallbacks: u64,
    hi: Option<Box<HiStep>>,
}

impl Integrator {
    pub fn new(p: BdParams) -> Self {
        let n = p.n_segments;
        let hi = (p.scheme == Scheme::ErmakMcCammon).then(|| Box::new(HiStep::new(&p)));
        Integrator { p, ws: Workspace::new(n), max_newton: 50, prev: vec![[0.0; 3]; n + 1], have_prev: false, fallbacks: 0, hi }
    }

    /// Steps whose Lanczos noise fell back to the Cholesky factor, and the Lanczos iterations used.
    pub fn noise_diagnostics(&self) -> (u64, u64) {
        self.hi.as_ref().map_or((0, 0), |h| (h.noise_fallbacks, h.lanczos_iterations))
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
            Scheme::ErmakMcCammon => {
                let hi = self.hi.as_mut().expect("the Ermak-McCammon scheme has its workspace");
                let r = hi.step(&self.p, &mut self.ws, x, rng, step_index);
                self.fallbacks = hi.fallbacks;
                r
            }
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
        self.ws.x0.copy_from_slice(x);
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
                x.copy_from_slice(&self.ws.x0);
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
            resid = residual_rows(&ws.y, &ws.u[..n], &ws.lam, b2, &mut ws.rhs, &mut ws.di, &mut ws.lo, &mut ws.up);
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

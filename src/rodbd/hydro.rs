//! Rotne-Prager-Yamakawa hydrodynamic interactions between the nodes of the Brownian rod (issue 14): the
//! translational part of the step with a dense, configuration-dependent mobility.
//!
//! The nodes are RPY beads of radius a (`crate::hydro::Mobility::Rpy`, both branches, overlap r < 2a
//! included). A clamped node is held by its clamp: the mobility is the RPY block of the free nodes only (a
//! principal submatrix, so positive definite; div M = 0 still holds for it, each pair block being
//! divergence-free). The step is the Ermak-McCammon one of `crate::bd::hi` for a bead-rod chain:
//!
//!     y  = x + h (M F + c) + frac sqrt(2 kT dt) B z,   B B^T = M   (Cholesky, or M^{1/2} z by Lanczos)
//!     x' = y + M C^T lambda,                             |x'_{j+1} - x'_j| = ds for every bond
//!
//! F the rod's node forces (elastic, with the transport coupling of the torques, and electrostatic), C the
//! bond-constraint gradient at x (rows -u_j at node j, +u_j at node j + 1; for a ring node N is node 0),
//! lambda from a chord iteration with the fixed matrix K = C M C^T. The metric drift c (derivation in
//! `crate::bd::hi`) makes the stationary density on the constraint manifold exp(-E/kT) x (uniform bond
//! directions), which with the horizontal transport and the spins about d3 is the Boltzmann distribution on
//! the frames (Haar measure), as in the freely draining rod:
//!
//!     c = kT [ -(1/2) M_S grad_C ln det K  -  P sum_j (d_j M) (C^T K^-1 C M)_{., j} ],
//!     M_S = M - M C^T K^-1 C M,   P = I - M C^T K^-1 C.
//!
//! Noise: the Brownian displacement of step n is sqrt(2 kT dt) (B_{n-1} z_n + B_n z_{n+1}) / 2, B_n = B(x_n)
//! and z_{n+1} this step's draw: every draw enters twice, each time with the factor of the step that drew it.
//! For constant B this is the Leimkuhler-Matthews average of the freely draining rod (second-order equilibrium
//! averages). The rod's own form B(x_n) (z_n + z_{n+1}) / 2 would correlate B(x_n) with z_n (x_n holds half of
//! its kick) and add the drift (kT/2) sum_l (d_l B) B_{l.}, which does not vanish for RPY nor with dt; here
//! each factor is independent of the draw it multiplies (the variable x_n + sqrt(2 kT dt) B_{n-1} z_n / 2 makes
//! an Euler-Maruyama step of the same SDE), so the scheme is consistent. Measured (free rod, N = 6, 0.2 x the
//! limit): fresh noise every step (Euler-Maruyama) puts the bending mean squares 3.5 % high, this scheme within
//! 0.3 % (docs/rod_bd.md).

use super::{RodParams, V3};
use crate::bd::Noise;
use crate::hydro::{chol_solve, chol_solve_rows, cholesky, lower_mul, matvec, Lanczos, Mobility};

/// The hydrodynamics of the rod's nodes: RPY beads of radius `a` (nm) in viscosity `eta` (pN ns / nm^2),
/// and how the correlated noise is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RodHydro {
    pub a: f64,
    pub eta: f64,
    pub noise: Noise,
    pub lanczos_tol: f64,
    pub lanczos_max: usize,
}

impl RodHydro {
    fn mobility(&self) -> Mobility {
        Mobility::Rpy { a: self.a, eta: self.eta }
    }
}

/// Bending stability limit (ns) of the explicit step with RPY mobility: 2 / max_k lambda(k) over the
/// transverse Fourier modes of the straight rod of n + 1 nodes, lambda(k) = (A / ds^3) (2 - 2 cos k)^2 M(k),
/// M(k) = mu_0 + 2 sum_j A_RPY(j ds) cos(j k) (the transverse pair coefficient; the free-draining form
/// is the existing xi ds^3 / (8 A), the k = pi mode with M = 1/xi).
pub fn bending_limit(h: &RodHydro, n: usize, ds: f64, a_max: f64) -> f64 {
    let mob = h.mobility();
    let mu0 = mob.self_mobility();
    let pair: Vec<f64> = (1..=n).map(|j| mob.pair(&[j as f64 * ds, 0.0, 0.0])[1][1]).collect();
    let nk = 8 * (n + 1);
    let mut worst: f64 = 0.0;
    for i in 1..=nk {
        let k = std::f64::consts::PI * i as f64 / nk as f64;
        let m = mu0 + 2.0 * pair.iter().enumerate().map(|(j, c)| c * ((j + 1) as f64 * k).cos()).sum::<f64>();
        let h4 = (2.0 - 2.0 * k.cos()).powi(2);
        worst = worst.max(a_max / ds.powi(3) * h4 * m.max(0.0));
    }
    2.0 / worst
}

/// Buffers of the dense translational step (nf free nodes, df = 3 nf coordinates, nc = N bonds).
pub struct HiRod {
    h: RodHydro,
    /// Compact index of each distinct node (None: clamped); `node[i]` the node of compact index i.
    idx: Vec<Option<usize>>,
    node: Vec<usize>,
    df: usize,
    nc: usize,
    ring: bool,
    xf: Vec<V3>,
    u: Vec<V3>,
    m: Vec<f64>,
    l: Vec<f64>,
    cm: Vec<f64>,
    k: Vec<f64>,
    xk: Vec<f64>,
    f: Vec<f64>,
    drift: Vec<f64>,
    /// this step's normal draws (df), the draws before the first step, B z of this step and of the last one
    pub z: Vec<f64>,
    pub z0: Vec<f64>,
    noise: Vec<f64>,
    prev: Option<Vec<f64>>,
    pending: Option<Vec<f64>>,
    y: Vec<f64>,
    tmp: Vec<f64>,
    lam: Vec<f64>,
    res: Vec<f64>,
    lanczos: Lanczos,
    /// steps whose Lanczos square root missed its tolerance and used the Cholesky factor
    pub noise_fallbacks: u64,
}

impl HiRod {
    pub fn new(p: &RodParams, h: RodHydro) -> Self {
        let n = p.n_segments;
        let nn = if p.ring { n } else { n + 1 };
        let mut idx = vec![None; nn];
        let mut node = Vec::new();
        for (k, slot) in idx.iter_mut().enumerate() {
            let clamped = (k == 0 && p.clamp[0].is_some()) || (k == n && p.clamp[1].is_some());
            if !clamped {
                *slot = Some(node.len());
                node.push(k);
            }
        }
        let df = 3 * node.len();
        let z = |m: usize| vec![0.0; m];
        HiRod { h, idx, node, df, nc: n, ring: p.ring, xf: vec![[0.0; 3]; df / 3], u: vec![[0.0; 3]; n], m: z(df * df),
                l: Vec::new(), cm: z(n * df), k: z(n * n), xk: z(n * df), f: z(df), drift: z(df), z: z(df), noise: z(df),
                y: z(df), tmp: z(df), lam: z(n), res: z(n), z0: z(df), prev: None, pending: None, lanczos: Lanczos::new(h.lanczos_tol, h.lanczos_max),
                noise_fallbacks: 0 }
    }

    /// Compact index of node k (node N of a ring is node 0).
    #[inline]
    fn at(&self, k: usize) -> Option<usize> {
        self.idx[if self.ring && k == self.nc { 0 } else { k }]
    }

    /// Mobility, C M, the Cholesky factor of K = C M C^T and K^-1 C M at nodes x (N + 1).
    fn assemble(&mut self, x: &[V3]) -> Result<(), ()> {
        let (df, nc) = (self.df, self.nc);
        for (i, &k) in self.node.iter().enumerate() {
            self.xf[i] = x[k];
        }
        self.h.mobility().dense(&self.xf, &mut self.m);
        for j in 0..nc {
            self.u[j] = [x[j + 1][0] - x[j][0], x[j + 1][1] - x[j][1], x[j + 1][2] - x[j][2]];
        }
        for j in 0..nc {
            let row = &mut self.cm[j * df..(j + 1) * df];
            row.fill(0.0);
            for (end, sign) in [(j + 1, 1.0), (j, -1.0)] {
                if let Some(c) = self.idx[if self.ring && end == nc { 0 } else { end }] {
                    for a in 0..3 {
                        let w = sign * self.u[j][a];
                        for (r, mv) in row.iter_mut().zip(&self.m[(3 * c + a) * df..(3 * c + a + 1) * df]) {
                            *r += w * mv;
                        }
                    }
                }
            }
        }
        for i in 0..nc {
            for j in 0..nc {
                let mut s = 0.0;
                for (end, sign) in [(j + 1, 1.0), (j, -1.0)] {
                    if let Some(c) = self.at(end) {
                        for a in 0..3 {
                            s += sign * self.u[j][a] * self.cm[i * df + 3 * c + a];
                        }
                    }
                }
                self.k[i * nc + j] = s;
            }
        }
        cholesky(&mut self.k, nc).map_err(|_| ())?;
        self.xk.copy_from_slice(&self.cm);
        chol_solve_rows(&self.k, nc, &mut self.xk, df);
        Ok(())
    }

    /// (C v)_j = u_j . (v_{j+1} - v_j) over the free nodes.
    fn c_apply(&self, v: &[f64], out: &mut [f64]) {
        for j in 0..self.nc {
            let mut s = 0.0;
            for (end, sign) in [(j + 1, 1.0), (j, -1.0)] {
                if let Some(c) = self.at(end) {
                    s += sign * (0..3).map(|a| self.u[j][a] * v[3 * c + a]).sum::<f64>();
                }
            }
            out[j] = s;
        }
    }

    /// out -= X^T w = M C^T K^-1 w.
    fn sub_w(&self, w: &[f64], out: &mut [f64]) {
        for j in 0..self.nc {
            for (o, r) in out.iter_mut().zip(&self.xk[j * self.df..(j + 1) * self.df]) {
                *o -= w[j] * r;
            }
        }
    }

    /// The metric drift c (module doc) added to self.drift.
    fn metric_drift(&mut self, kt: f64) {
        let (df, nc) = (self.df, self.nc);
        let mut g = vec![0.0; df];
        for j in 0..nc {
            let (e, s) = (self.at(j + 1), self.at(j));
            for b in 0..3 {
                let t = e.map_or(0.0, |c| self.xk[j * df + 3 * c + b]) - s.map_or(0.0, |c| self.xk[j * df + 3 * c + b]);
                if let Some(c) = e {
                    g[3 * c + b] += 2.0 * t;
                }
                if let Some(c) = s {
                    g[3 * c + b] -= 2.0 * t;
                }
            }
        }
        // Z = C^T X (df x df), built once: Z[(q, b), col]
        let mut zm = vec![0.0; df * df];
        for j in 0..nc {
            for (end, sign) in [(j + 1, 1.0), (j, -1.0)] {
                if let Some(c) = self.at(end) {
                    for b in 0..3 {
                        let w = sign * self.u[j][b];
                        for (zz, x) in zm[(3 * c + b) * df..(3 * c + b + 1) * df].iter_mut().zip(&self.xk[j * df..(j + 1) * df]) {
                            *zz += w * x;
                        }
                    }
                }
            }
        }
        let mob = self.h.mobility();
        let nf = df / 3;
        let mut v = vec![0.0; df];
        for pp in 0..nf {
            for q in 0..nf {
                if q == pp {
                    continue;
                }
                let r = [self.xf[pp][0] - self.xf[q][0], self.xf[pp][1] - self.xf[q][1], self.xf[pp][2] - self.xf[q][2]];
                let gr = mob.pair_grad(&r);
                for be in 0..3 {
                    let zrow = &zm[(3 * q + be) * df..(3 * q + be + 1) * df];
                    for ga in 0..3 {
                        let zz = zrow[3 * pp + ga] - zrow[3 * q + ga];
                        for al in 0..3 {
                            v[3 * pp + al] += gr[ga][al][be] * zz;
                        }
                    }
                }
            }
        }
        let mut mg = vec![0.0; df];
        matvec(&self.m, df, &g, &mut mg);
        let mut w = vec![0.0; nc];
        self.c_apply(&mg, &mut w);
        self.sub_w(&w, &mut mg); // M_S g
        self.c_apply(&v, &mut w);
        self.sub_w(&w, &mut v); // P v
        for c in 0..df {
            self.drift[c] += kt * (-0.5 * mg[c] - v[c]);
        }
    }

    /// B z into out, B B^T = M at the assembled configuration (the Cholesky factor is computed once per
    /// assembly: `fresh` says whether this is the first product since `assemble`).
    fn sqrt_apply(&mut self, z: &[f64], out: &mut [f64], fresh: bool) -> Result<(), ()> {
        let d = self.df;
        if self.h.noise == Noise::Lanczos {
            if self.lanczos.sqrt_apply(&self.m, d, z, out).is_some() {
                return Ok(());
            }
            self.noise_fallbacks += 1;
        } else if !fresh {
            lower_mul(&self.l, d, z, out);
            return Ok(());
        }
        self.l.resize(d * d, 0.0);
        self.l.copy_from_slice(&self.m);
        cholesky(&mut self.l, d).map_err(|_| ())?;
        lower_mul(&self.l, d, z, out);
        Ok(())
    }

    /// The step's Brownian direction (B_{n-1} z_n + B_n z_{n+1}) / 2 into self.noise (module doc); B_n z_{n+1}
    /// is kept (`pending`) from the first (sub)step of a step until `commit`.
    fn correlated_noise(&mut self) -> Result<(), ()> {
        let d = self.df;
        let mut bz = vec![0.0; d];
        let z = std::mem::take(&mut self.z);
        let r = self.sqrt_apply(&z, &mut bz, true);
        self.z = z;
        r?;
        if self.prev.is_none() {
            let z0 = std::mem::take(&mut self.z0);
            let mut b0 = vec![0.0; d];
            let r = self.sqrt_apply(&z0, &mut b0, false);
            self.z0 = z0;
            r?;
            self.prev = Some(b0);
        }
        let prev = self.prev.as_ref().unwrap();
        for c in 0..d {
            self.noise[c] = 0.5 * (prev[c] + bz[c]);
        }
        if self.pending.is_none() {
            self.pending = Some(bz);
        }
        Ok(())
    }

    /// End of a step: this step's B_n z_{n+1} becomes the next step's first half.
    pub fn commit(&mut self) {
        if let Some(p) = self.pending.take() {
            self.prev = Some(p);
        }
    }

    /// The translational (sub)step from x with node forces f (N + 1; for a ring f[0] holds node 0's):
    /// writes the new nodes into x and minus the multipliers (the `mu` of `constraints::project`, so that the
    /// constraint force on node k over the step is (mu_k u_k - mu_{k-1} u_{k-1}) / h) into mu.
    /// Err(Some(residual)) when the projection does not converge, Err(None) on a non-finite state.
    pub fn advance(&mut self, p: &RodParams, f: &[V3], x: &mut [V3], frac: f64, mu: &mut [f64]) -> Result<(), Option<f64>> {
        let (df, nc) = (self.df, self.nc);
        self.assemble(x).map_err(|_| None)?;
        for (i, &k) in self.node.iter().enumerate() {
            self.f[3 * i..3 * i + 3].copy_from_slice(&f[k]);
        }
        matvec(&self.m, df, &self.f, &mut self.drift);
        if p.metric && p.kt > 0.0 {
            self.metric_drift(p.kt);
        }
        if p.kt > 0.0 {
            self.correlated_noise().map_err(|_| None)?;
        } else {
            self.noise.fill(0.0);
        }
        let h = frac * p.dt;
        let sig = frac * (2.0 * p.kt * p.dt).sqrt();
        for c in 0..df {
            self.y[c] = self.xf[c / 3][c % 3] + h * self.drift[c] + sig * self.noise[c];
        }
        // chord iteration on lambda with the fixed matrix 2 K (the exact Jacobian at lambda = 0 on the manifold)
        let b2 = p.ds * p.ds;
        self.lam.fill(0.0);
        self.tmp.copy_from_slice(&self.y);
        let pos = |tmp: &[f64], c: Option<usize>, k: usize| -> V3 {
            match c {
                Some(c) => [tmp[3 * c], tmp[3 * c + 1], tmp[3 * c + 2]],
                None => x[k],
            }
        };
        for _ in 0..100 {
            let mut resid: f64 = 0.0;
            for j in 0..nc {
                let (e, s) = (pos(&self.tmp, self.at(j + 1), j + 1), pos(&self.tmp, self.at(j), j));
                let dv = [e[0] - s[0], e[1] - s[1], e[2] - s[2]];
                let g = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2] - b2;
                resid = resid.max(g.abs() / b2);
                self.res[j] = -0.5 * g;
            }
            if !resid.is_finite() {
                return Err(None);
            }
            if resid > 1.0 {
                return Err(Some(resid));
            }
            if resid < 1e-12 {
                for (i, &k) in self.node.iter().enumerate() {
                    x[k] = [self.tmp[3 * i], self.tmp[3 * i + 1], self.tmp[3 * i + 2]];
                }
                if self.ring {
                    x[nc] = x[0];
                }
                for j in 0..nc {
                    mu[j] = -self.lam[j];
                }
                return Ok(());
            }
            chol_solve(&self.k, nc, &mut self.res);
            for j in 0..nc {
                self.lam[j] += self.res[j];
            }
            self.tmp.copy_from_slice(&self.y);
            for j in 0..nc {
                let lj = self.lam[j];
                for (t, c) in self.tmp.iter_mut().zip(&self.cm[j * df..(j + 1) * df]) {
                    *t += lj * c;
                }
            }
        }
        Err(Some(f64::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rodbd::{run, RodParams};

    fn params(clamped: bool, noise: Noise) -> RodParams {
        let n = 6;
        let h = RodHydro { a: 1.2, eta: 1.0, noise, lanczos_tol: 1e-10, lanczos_max: 60 };
        let mut p = RodParams { n_segments: n, ds: 3.4, k: [205.0, 205.0, 300.0], kappa0: vec![[0.0; 3]; n - 1], kt: 4.1,
                                xi_par: 6.0, xi_perp: 8.0, spin_friction: 20.0, dt: 1.0, metric: true,
                                clamp: [None, None], ring: false, end_force: [0.0; 3], end_torque: [0.0; 3], elec: None,
                                hydro: Some(h) };
        if clamped {
            p.clamp[0] = Some([1.0, 0.0, 0.0, 0.0]);
        }
        p.dt = 0.05 * p.stability_limit();
        p
    }

    fn start(p: &RodParams) -> (Vec<V3>, Vec<[f64; 4]>) {
        let mut x = vec![[0.0; 3]];
        for j in 0..p.n_segments {
            x.push([0.0, 0.0, p.ds * (j + 1) as f64]);
        }
        (x, vec![[1.0, 0.0, 0.0, 0.0]; p.n_segments])
    }

    #[test]
    fn rpy_steps_keep_bonds_clamps_and_repeat_with_the_seed() {
        for (clamped, noise) in [(false, Noise::Cholesky), (true, Noise::Cholesky), (false, Noise::Lanczos)] {
            let p = params(clamped, noise);
            let (x, q) = start(&p);
            let a = run(&p, x.clone(), q.clone(), 400, 100, 7, 0, 0).unwrap();
            let b = run(&p, x, q, 400, 100, 7, 0, 0).unwrap();
            assert_eq!(a.last_x, b.last_x);
            for j in 0..p.n_segments {
                let u: Vec<f64> = (0..3).map(|c| a.last_x[j + 1][c] - a.last_x[j][c]).collect();
                let l = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
                assert!((l - p.ds).abs() < 1e-10 * p.ds, "{l}");
            }
            if clamped {
                assert_eq!(a.last_x[0], [0.0; 3]);
            } else {
                assert!(a.last_x[0] != [0.0; 3]);
            }
        }
    }

    /// M_S = M - (C M)^T K^-1 (C M) of the assembled configuration (df x df).
    fn m_s(h: &HiRod) -> Vec<f64> {
        let (df, nc) = (h.df, h.nc);
        let mut out = h.m.clone();
        for j in 0..nc {
            for a in 0..df {
                for b in 0..df {
                    out[a * df + b] -= h.cm[j * df + a] * h.xk[j * df + b];
                }
            }
        }
        out
    }

    #[test]
    fn metric_drift_is_kt_div_m_s_plus_the_projection_correction() {
        // hi.rs: the projected step has drift P(M F + c) - kT M C^T K^-1 t, t_i = tr(E_i M_S) (E_i = [[I, -I],
        // [-I, I]] on bond i's nodes); the target is M_S F + kT div M_S, so c = kT div M_S + kT M C^T K^-1 t.
        // div M_S by central differences of M_S(x) in the free coordinates; free, clamped and ring rods.
        for case in 0..3 {
            let mut p = params(case == 1, Noise::Cholesky);
            p.ring = case == 2;
            let n = p.n_segments;
            let mut x: Vec<V3> = (0..=n).map(|k| {
                let t = k as f64;
                [3.0 * (0.7 * t).sin() + 0.3 * t, 2.5 * (0.5 * t).cos(), 1.7 * t]
            }).collect();
            if p.ring {
                x = (0..=n).map(|k| {
                    let t = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                    [6.0 * t.cos(), 6.0 * t.sin(), 0.8 * (2.0 * t).sin()]
                }).collect();
            }
            let mut h = HiRod::new(&p, p.hydro.unwrap());
            h.assemble(&x).unwrap();
            h.drift.fill(0.0);
            h.metric_drift(p.kt);
            let c = h.drift.clone();
            let (df, nc) = (h.df, h.nc);
            let ms = m_s(&h);
            let mut t = vec![0.0; nc];
            for j in 0..nc {
                let (e, s) = (h.at(j + 1), h.at(j));
                for a in 0..3 {
                    for (u, v, w) in [(e, e, 1.0), (s, s, 1.0), (e, s, -2.0)] {
                        if let (Some(u), Some(v)) = (u, v) {
                            t[j] += w * ms[(3 * u + a) * df + 3 * v + a];
                        }
                    }
                }
            }
            let mut sol = t.clone();
            chol_solve(&h.k, nc, &mut sol);
            let mut corr = vec![0.0; df];
            for j in 0..nc {
                for a in 0..df {
                    corr[a] += h.cm[j * df + a] * sol[j]; // (C M)^T = M C^T
                }
            }
            let mut div = vec![0.0; df];
            let eps = 1e-5;
            let node = h.node.clone();
            for (i, &k) in node.iter().enumerate() {
                for b in 0..3 {
                    let mut mm = [vec![], vec![]];
                    for (side, sg) in [(0, 1.0), (1, -1.0)] {
                        let mut xp = x.clone();
                        xp[k][b] += sg * eps;
                        if p.ring && k == 0 {
                            xp[n][b] += sg * eps;
                        }
                        h.assemble(&xp).unwrap();
                        mm[side] = m_s(&h);
                    }
                    let col = 3 * i + b;
                    for a in 0..df {
                        div[a] += (mm[0][a * df + col] - mm[1][a * df + col]) / (2.0 * eps);
                    }
                }
            }
            let scale = c.iter().map(|v| v.abs()).fold(0.0, f64::max);
            assert!(scale > 0.0);
            for a in 0..df {
                let expect = p.kt * (div[a] + corr[a]);
                assert!((c[a] - expect).abs() < 1e-5 * scale, "case {case} coordinate {a}: {} vs {}", c[a], expect);
            }
        }
    }

    #[test]
    fn lanczos_noise_is_a_square_root_of_m_and_falls_back_to_cholesky() {
        // y = M^(1/2) z satisfies y . M^-1 y = |z|^2; with one iteration allowed Lanczos cannot meet its tolerance,
        // the fallback is counted and gives the Cholesky factor's L z
        let p = params(true, Noise::Lanczos);
        let (x, _) = start(&p);
        let x: Vec<V3> = x.iter().enumerate().map(|(k, v)| [v[0] + 0.8 * (k as f64).sin(), v[1], v[2]]).collect();
        for (max, fallback) in [(60, false), (1, true)] {
            let mut h = HiRod::new(&p, RodHydro { lanczos_max: max, ..p.hydro.unwrap() });
            h.assemble(&x).unwrap();
            let d = h.df;
            let z: Vec<f64> = (0..d).map(|i| ((i * 7 + 3) % 11) as f64 / 5.0 - 1.0).collect();
            let mut y = vec![0.0; d];
            h.sqrt_apply(&z, &mut y, true).unwrap();
            assert_eq!(h.noise_fallbacks > 0, fallback);
            let mut l = h.m.clone();
            cholesky(&mut l, d).unwrap();
            let mut sol = y.clone();
            chol_solve(&l, d, &mut sol);
            let q: f64 = y.iter().zip(&sol).map(|(a, b)| a * b).sum();
            let z2: f64 = z.iter().map(|v| v * v).sum();
            assert!((q / z2 - 1.0).abs() < 1e-6, "{max}: {q} vs {z2}");
            if fallback {
                let mut lz = vec![0.0; d];
                lower_mul(&l, d, &z, &mut lz);
                assert_eq!(y, lz);
            }
        }
    }

    #[test]
    fn bending_limit_has_the_free_draining_form_for_a_lone_bead_mobility() {
        // beads much smaller than their spacing: the pair mobilities are ~ 6a/(8 ds) = 0.2 % of mu0, and the
        // limit is the free-draining xi ds^3 / (8 A) with xi = 1 / mu0
        let h = RodHydro { a: 0.01, eta: 1.0, noise: Noise::Cholesky, lanczos_tol: 1e-8, lanczos_max: 10 };
        let mu0 = 1.0 / (6.0 * std::f64::consts::PI * 0.01);
        let lim = bending_limit(&h, 20, 3.4, 205.0);
        let free = 3.4f64.powi(3) / (8.0 * 205.0 * mu0);
        assert!((lim / free - 1.0).abs() < 0.01, "{lim} {free}");
    }
}

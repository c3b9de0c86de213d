//! The node part of the split step (`implicit_split`) solved cheaply: `MidRows::SplitFast` (`_mid_rows = 12`;
//! issue 12, docs/design/rod_bd_midpoint_rows.md section 10). The same equations as mode 11's node part (the
//! midpoint rows, bending-scaled energies, the step-metric Fixman force -(kT/2) grad ln det(K B^-1 K^T) with B
//! the friction + elastic Jacobian at the solution, the spins frozen) by a different iteration:
//!
//! * The spins are not unknowns (their increments are zero): the node-multiplier system alone, blocks of 4
//!   (node k, the multiplier of bond k - 1), half-width 10 instead of mode 11's 5-blocks of half-width 14 (the
//!   frozen spin block is triangular, so K B^-1 K^T is that of the node block either way). Its Jacobian is
//!   exact (mode 11 kept the spin rows' node derivatives against the residual's `Lambda dphi`, which made its
//!   iterates carry small spins and its convergence linear).
//! * Newton with the exact B (`implicit_split_hess`: the node forces' Jacobian by dual numbers, ~1/3 of the
//!   coloured finite differences' cost) and the Newton matrix renewed at every iterate until the increment is
//!   below `Tol::chord` (1e-3 ds), then held (a chord step, contracting by ~the distance to its iterate).
//!   Session 10 (section 11); before it, B came from coloured differences (`implicit_split_fd`, now the tests'
//!   reference, `Nodes::fd_b`) and both were held while the iteration contracted fast.
//! * The step-metric force (a band LU and a selected inversion, `implicit_split_band`) is held between
//!   evaluations and renewed only once an increment is below `Tol::near` (0.5 ds), then at every iterate until
//!   the solution lies within `Tol::at` (1e-3 ds) of the iterate where it was taken, each time with B renewed at
//!   that iterate (the force is that of B at the solution): its gradient is ~kT/ds^2, ~1-3 % of the elastic
//!   stiffness, so a held force moves the root by at most ~5 % of the distance to its iterate (`CONTRACTION_MAX`;
//!   ~2 renewals per step on the lac loop at 3000 x; session 11, section 12, for why at = 1e-3 ds suffices).
//!   The residual is linear in the force, so a renewal updates it without evaluating the forces. At the
//!   iterates that need B the residual's forces come from B's dual numbers (`residual(.., with_b)`).
//! * A node part that Newton does not solve from zero is retried by a continuation in its right-hand side
//!   (`continuation`), before the caller's halves.
//!
//! `Tol::reference()` (tests): the Jacobian, B and the force renewed at every iterate, tight tolerances. Measured
//! (section 10): 3e-9 nm from the reference over 200 steps of the lac loop at 300 x, 4-20 x cheaper than mode 11.

use super::implicit_split_band::{at4, band_inverse4, band_lu4, band_solve4, WW4};
use super::implicit_newton::{finish, prepare, xi_apply, Newton, FD_REL, MAX_HALVINGS};
use super::integrator::{StepError, Workspace};
use super::{dot, Quat, RodParams, V3};

/// Iterations of a (sub)step (the line search's halvings are `implicit_newton`'s).
const MAX_IT: usize = 60;
/// A node part that Newton does not solve from zero is retried by a continuation in its right-hand side
/// (`continuation`) in this many stages.
const CONTINUATION: bool = true;
const CONTINUATION_STAGES: usize = 4;

/// Tolerances of the node solve (nodes in ds): the last increment, the distance of the solution from the
/// iterate of the step-metric force, the relative bond residual; `near`: the metric force is first taken once
/// an increment is below it (further away the iterate moves on: each renewal moves the root by ~1-2 % of the
/// distance to the iterate of the previous one); `chord`: below it B and the Newton matrix are held (a chord
/// step); `reference`: B, the matrix and the force renewed at every iterate.
#[derive(Clone, Copy, Debug)]
pub(super) struct Tol {
    pub(super) inc: f64,
    pub(super) at: f64,
    pub(super) bond: f64,
    pub(super) near: f64,
    pub(super) chord: f64,
    pub(super) reference: bool,
}

/// The largest fraction of the distance between the iterates of two successive step-metric forces by which the
/// second moves the root (the held force's contraction; measured 0.016-0.045 on the lac loop at 1000-10 000 x the
/// explicit limit, section 11): a solution whose force was taken within `Tol::at` of it lies within
/// `CONTRACTION_MAX * at` ds of the exact one (tested).
#[cfg(test)]
pub(super) const CONTRACTION_MAX: f64 = 0.05;

impl Tol {
    /// The run's tolerances: mode 11's increment and bond tolerances; `at` = 1e-3 ds leaves the solution within
    /// ~0.045 x 1e-3 ds (1.5e-5 nm at 1 bp) of the exact one, the step-metric force's displacement (~1e-2 ds) to
    /// ~0.5 %, and the whole force moves <E> of the 1-bp lac loop at 3000 x by less than its error bar (0.4 kT):
    /// its effect is far below the statistics (docs/design/rod_bd_midpoint_rows.md, section 12); `near` = 0.5 ds
    /// takes the first force one Newton iterate earlier than 0.1 ds, on iterates that renew B anyway (session
    /// 11: 2.1 forces and 4.8 B a step at 3000 x, against 4.1 and 7.2 with at = 1e-6, near = 0.1).
    pub(super) fn run() -> Self {
        Tol { inc: 1e-6, at: 1e-3, bond: 1e-12, near: 0.5, chord: 1e-3, reference: false }
    }

    /// Session 10's run tolerances (at = 1e-6 ds, near = 0.1 ds): the tests' cheap solve of the reference's
    /// solution to 1e-9 nm.
    #[cfg(test)]
    pub(super) fn tight() -> Self {
        Tol { at: 1e-6, near: 1e-1, ..Tol::run() }
    }

    /// A tight reference solve (tests; its floor, from the rounding of B, is ~3e-11 ds).
    #[cfg(test)]
    pub(super) fn reference() -> Self {
        Tol { inc: 1e-9, at: 1e-9, bond: 1e-13, near: f64::INFINITY, chord: 0.0, reference: true }
    }
}

/// Scratch and counters of the node solve (held in `Newton::nodes`).
pub(super) struct Nodes {
    m: usize,
    /// B: friction + elastic Jacobian of the node block (4-layout), at the iterate of its last renewal.
    jel: Vec<f64>,
    lu: Vec<f64>,
    w: Vec<f64>,
    z: Vec<f64>,
    res: Vec<f64>,
    del: Vec<f64>,
    /// The step-metric force, taken at the iterate `xf`.
    fmet: Vec<V3>,
    fold: Vec<V3>,
    xf: Vec<V3>,
    tdx: Vec<V3>,
    tmu: Vec<f64>,
    zeros: Vec<f64>,
    /// Finite-difference scratch of `take_b` (the incremental evaluations, `implicit_split_fd`).
    fd: super::implicit_split_fd::Fd,
    fb: Vec<V3>,
    fp: Vec<V3>,
    pdx: Vec<V3>,
    moved: Vec<usize>,
    /// The exact B's scratch (`implicit_split_hess`); `fd_b`: B by finite differences instead (tests).
    hess: super::implicit_split_hess::Hess,
    pub(super) fd_b: bool,
    pub(super) tol: Tol,
    /// Totals (diagnostics): iterations, Newton matrices (force Jacobians), metric forces, solves.
    pub(super) iterations: u64,
    pub(super) jacobians: u64,
    pub(super) metrics: u64,
    pub(super) solves: u64,
    /// Node parts solved by the continuation.
    pub(super) continuations: u64,
}

impl Nodes {
    pub(super) fn new(n: usize) -> Self {
        let m = 4 * (n + 1);
        let b = || vec![0.0; m * WW4];
        Nodes { m, jel: b(), lu: b(), w: b(), z: vec![0.0; 2 * m * WW4], res: vec![0.0; m], del: vec![0.0; m], fmet: vec![[0.0; 3]; n + 1], fold: vec![[0.0; 3]; n + 1],
                xf: vec![[0.0; 3]; n + 1], tdx: vec![[0.0; 3]; n + 1], tmu: vec![0.0; n],
                zeros: vec![0.0; n], fd: super::implicit_split_fd::Fd::new(n), fb: vec![[0.0; 3]; n + 1], fp: vec![[0.0; 3]; n + 1],
                pdx: vec![[0.0; 3]; n + 1], moved: Vec::new(),
                hess: super::implicit_split_hess::Hess::new(n), fd_b: false, tol: Tol::run(), iterations: 0, jacobians: 0, metrics: 0, solves: 0, continuations: 0 }
    }

    /// B at the current iterate nw.dx: the friction and the elastic forces' Jacobian, exact (`implicit_split_hess`,
    /// dual numbers) or, with `fd_b` (tests' reference), `Newton::assemble`'s coloured forward differences.
    fn take_b(&mut self, p: &RodParams, ws: &Workspace, nw: &mut Newton, q: &[Quat], h: f64) {
        self.take_b_at(p, ws, nw, q, h, false);
    }

    /// `take_b` at nw.dx or (`trial`, the exact B only) at the trial iterate tdx, whose node forces are then
    /// `hess.g`'s (`residual`).
    fn take_b_at(&mut self, p: &RodParams, ws: &Workspace, nw: &mut Newton, q: &[Quat], h: f64, trial: bool) {
        let n = p.n_segments;
        let free = &ws.mob.free;
        if self.fd_b {
            assert!(!trial, "the finite-difference B is taken at nw.dx");
            self.jel.iter_mut().for_each(|v| *v = 0.0);
            self.fd_elastic(p, ws, nw, q, h);
        } else {
            // every node block within two nodes overwritten (zero where a node is not free); the multiplier rows
            // and columns are never written (zero) but for (3, 3), set below
            self.hess.eval(p, q, &ws.u, if trial { &self.tdx } else { &nw.dx });
            for k in 0..=n {
                let row = self.hess.row(k, n);
                for r in 0..3 {
                    // node k's row r: node l's column c at slot 4 (l - k + 2) + c + 2 - r of the band row
                    let i = 4 * k + r;
                    let band: &mut [f64; WW4] = (&mut self.jel[i * WW4..(i + 1) * WW4]).try_into().expect("a band row");
                    for (b, blk) in row.iter().enumerate() {
                        let Some(l) = (k + b).checked_sub(2).filter(|&l| l <= n) else { continue };
                        let on = if free[k] && free[l] { -h } else { 0.0 };
                        for c in 0..3 {
                            band[4 * b + c + 2 - r] = on * blk[r][c];
                        }
                    }
                }
            }
        }
        self.jel[at4(3, 3)] = 1.0;
        for k in 0..=n {
            if !free[k] {
                (0..3).for_each(|c| self.jel[at4(4 * k + c, 4 * k + c)] = 1.0);
                continue;
            }
            let t = ws.mob.t[k];
            for r in 0..3 {
                for c in 0..3 {
                    self.jel[at4(4 * k + r, 4 * k + c)] += (p.xi_par - p.xi_perp) * t[r] * t[c] + if r == c { p.xi_perp } else { 0.0 };
                }
            }
        }
        self.jacobians += 1;
    }

    /// B's elastic part by `Newton::assemble`'s coloured forward differences (the node columns only: nodes five
    /// apart perturbed together, 15 force evaluations and the base, each perturbed one recomputing only what
    /// the perturbation changes, `implicit_split_fd`).
    fn fd_elastic(&mut self, p: &RodParams, ws: &Workspace, nw: &Newton, q: &[Quat], h: f64) {
        let n = p.n_segments;
        let free = &ws.mob.free;
        self.fd.base(p, q, &ws.u, &nw.dx, &mut self.fb);
        let ex = FD_REL * p.ds;
        for ph in 0..5 {
            for ty in 0..3 {
                self.pdx.copy_from_slice(&nw.dx);
                self.moved.clear();
                for b in (ph..=n).step_by(5) {
                    if free[b] {
                        self.pdx[b][ty] += ex;
                        self.moved.push(b);
                    }
                }
                if self.moved.is_empty() {
                    continue;
                }
                self.fd.perturbed(p, q, &ws.u, &self.pdx, &self.moved, &mut self.fp);
                for br in (0..=n).filter(|&k| free[k]) {
                    // the perturbed node within two of br
                    let off = (ph + 5 - br % 5) % 5;
                    let b = if off > 2 { br as isize + off as isize - 5 } else { (br + off) as isize };
                    if b < 0 || b > n as isize || !free[b as usize] {
                        continue;
                    }
                    let col = 4 * b as usize + ty;
                    for c in 0..3 {
                        self.jel[at4(4 * br + c, col)] = -h * (self.fp[br][c] - self.fb[br][c]) / ex;
                    }
                }
            }
        }
    }

    /// The Newton matrix (B plus the constraint terms at the iterate nw.dx, nw.mu) factored into `lu`.
    fn factor(&mut self, p: &RodParams, ws: &Workspace, nw: &Newton) -> Result<(), usize> {
        self.lu.copy_from_slice(&self.jel);
        bordered(p, &ws.mob.free, &ws.u, &nw.dx, &nw.mu, &mut self.lu, true);
        band_lu4(&mut self.lu, self.m)
    }

    /// The step-metric force at the iterate (nw.dx, nw.mu) with the held B into `fmet` (`step_metric_force4`).
    fn take_metric(&mut self, p: &RodParams, ws: &Workspace, nw: &Newton) -> Result<(), usize> {
        self.fmet.iter_mut().for_each(|v| *v = [0.0; 3]);
        step_metric_force4(p, &self.jel, &ws.mob.free, &ws.u, &nw.dx, &nw.mu, &mut self.w, &mut self.z, &mut self.fmet)?;
        self.xf.copy_from_slice(&nw.dx);
        self.metrics += 1;
        Ok(())
    }

    /// The step-metric force renewed at the iterate nw.dx (= tdx, where `res` and nw.fm were taken): the
    /// residual's node rows and nw.fm moved by the force's change (the residual is linear in it), no forces
    /// evaluated. Returns the residual's new scaled 2-norm (the bond rows unchanged).
    fn renew_metric(&mut self, p: &RodParams, ws: &Workspace, nw: &mut Newton, h: f64) -> Result<f64, usize> {
        let n = p.n_segments;
        self.fold.copy_from_slice(&self.fmet);
        self.take_metric(p, ws, nw)?;
        for k in (0..=n).filter(|&k| ws.mob.free[k]) {
            for c in 0..3 {
                let d = self.fmet[k][c] - self.fold[k][c];
                nw.fm[k][c] += d;
                self.res[4 * k + c] -= h * d;
            }
        }
        Ok(self.norm(p))
    }

    /// The residual's scaled 2-norm: node rows over xi_perp ds (a fixed node's rows are zero), bond rows over
    /// ds^2.
    fn norm(&self, p: &RodParams) -> f64 {
        let (sx, b2) = (1.0 / (p.xi_perp * p.ds), p.ds * p.ds);
        let mut norm = 0.0;
        for k in 0..=p.n_segments {
            for c in 0..3 {
                norm += (self.res[4 * k + c] * sx) * (self.res[4 * k + c] * sx);
            }
            if k > 0 {
                norm += (self.res[4 * k + 3] / b2) * (self.res[4 * k + 3] / b2);
            }
        }
        norm.sqrt()
    }

    /// The residual at (tdx, tmu) with the held metric force into `res` (4-layout); its midpoint forces into
    /// nw.fm (metric force included), nw.ct. Returns (scaled 2-norm, worst relative bond residual). `with_b`: B
    /// taken at tdx too, the node forces from its values (`Hess::g`, the same function as `Chord::eval`'s, tested;
    /// nw.ct and the midpoint frames not set: an iterate that needs B is never the solution).
    fn residual(&mut self, p: &RodParams, ws: &Workspace, nw: &mut Newton, q: &[Quat], h: f64, with_b: bool) -> (f64, f64) {
        let n = p.n_segments;
        if with_b {
            self.take_b_at(p, ws, nw, q, h, true);
            super::implicit_split_fd::forces(n, &self.hess.g, &mut nw.fm);
        } else {
            nw.chord.eval(p, q, &ws.u, &self.tdx, &self.zeros, &mut nw.qm, &mut nw.tm, &mut nw.fm, &mut nw.sm, &mut nw.de, &mut nw.ct);
        }
        for k in 0..=n {
            for c in 0..3 {
                nw.fm[k][c] += self.fmet[k][c];
            }
        }
        let free = &ws.mob.free;
        let b2 = p.ds * p.ds;
        let mut bond = 0.0f64;
        self.res[3] = 0.0;
        for k in 0..=n {
            if free[k] {
                let xv = xi_apply(p, &ws.mob.t[k], &self.tdx[k]);
                let cm = |j: usize, c: usize| ws.u[j][c] + 0.5 * (self.tdx[j + 1][c] - self.tdx[j][c]);
                for c in 0..3 {
                    let mut r = xv[c] - h * nw.fm[k][c] - nw.fixed[k][c];
                    if k > 0 {
                        r += self.tmu[k - 1] * cm(k - 1, c);
                    }
                    if k < n {
                        r -= self.tmu[k] * cm(k, c);
                    }
                    self.res[4 * k + c] = r;
                }
            } else {
                (0..3).for_each(|c| self.res[4 * k + c] = 0.0);
            }
            if k == 0 {
                continue;
            }
            let j = k - 1;
            let r = if !free[j] && !free[j + 1] {
                -self.tmu[j]
            } else {
                let b: V3 = std::array::from_fn(|c| ws.u[j][c] + self.tdx[j + 1][c] - self.tdx[j][c]);
                let g = 0.5 * (dot(&b, &b) - b2);
                bond = bond.max(2.0 * g.abs() / b2);
                g
            };
            self.res[4 * k + 3] = r;
        }
        (self.norm(p), bond)
    }
}

/// Largest node distance (ds) between two sets of increments.
fn dist(a: &[V3], b: &[V3], ds: f64) -> f64 {
    a.iter().zip(b).flat_map(|(u, v)| (0..3).map(move |c| (u[c] - v[c]).abs())).fold(0.0, f64::max) / ds
}

/// The constraint terms at the increments `dx`, multipliers `mu` added to `w` (4-layout, B already there): the
/// midpoint bonds c_j in the force columns and their +-mu_j/2 derivative; in the bond rows the end bonds
/// u_j + dx_{j+1} - dx_j (`newton`: the Newton matrix) or the midpoint bonds (the step metric's bordered matrix).
fn bordered(p: &RodParams, free: &[bool], u: &[V3], dx: &[V3], mu: &[f64], w: &mut [f64], newton: bool) {
    let n = p.n_segments;
    w[at4(3, 3)] = 1.0;
    for j in 0..n {
        let r = 4 * (j + 1) + 3;
        if !free[j] && !free[j + 1] {
            w[at4(r, r)] = -1.0;
            continue;
        }
        let cm: V3 = std::array::from_fn(|c| u[j][c] + 0.5 * (dx[j + 1][c] - dx[j][c]));
        let b: V3 = if newton { std::array::from_fn(|c| u[j][c] + dx[j + 1][c] - dx[j][c]) } else { cm };
        let hm = 0.5 * mu[j];
        for (node, sg) in [(j + 1, 1.0), (j, -1.0)] {
            if !free[node] {
                continue;
            }
            for c in 0..3 {
                w[at4(4 * node + c, r)] = sg * cm[c];
                w[at4(r, 4 * node + c)] = sg * b[c];
                for (other, so) in [(j + 1, 1.0), (j, -1.0)] {
                    if free[other] {
                        w[at4(4 * node + c, 4 * other + c)] += sg * so * hm;
                    }
                }
            }
        }
    }
}

/// `implicit_mid::step_metric_force` on the node block: with B = `jel` (4-layout) completed into the bordered
/// matrix [[B + mu terms, K^T], [K, 0]] (K the midpoint bonds), Z its inverse's band, the force
/// f_{j+1} -= kT (Z_{j+1,j} - Z_{j,j}), f_j += the same, added to `f`. `w`: band scratch; `z`: two bands (Z
/// and Z^T, `band_inverse4`). Err on a singular pivot.
#[allow(clippy::too_many_arguments)]
pub(super) fn step_metric_force4(p: &RodParams, jel: &[f64], free: &[bool], u: &[V3], dx: &[V3], mu: &[f64], w: &mut [f64],
                                 z: &mut [f64], f: &mut [V3]) -> Result<(), usize> {
    let n = p.n_segments;
    let m = 4 * (n + 1);
    w.copy_from_slice(jel);
    bordered(p, free, u, dx, mu, w, false);
    band_lu4(w, m)?;
    let (z, zt) = z.split_at_mut(m * WW4);
    band_inverse4(w, m, z, zt);
    for j in 0..n {
        if !free[j] && !free[j + 1] {
            continue;
        }
        let r = 4 * (j + 1) + 3;
        for c in 0..3 {
            let d = p.kt * (z[at4(4 * (j + 1) + c, r)] - z[at4(4 * j + c, r)]);
            f[j + 1][c] -= d;
            f[j][c] += d;
        }
    }
    Ok(())
}

/// A fraction `frac` of the split step's node part (`implicit_newton::advance`'s equations with the spins
/// frozen, `MidRows::Split`), solved as in the module notes; Err(Constraint) when it does not converge.
pub(super) fn advance(p: &RodParams, ws: &mut Workspace, nw: &mut Newton, nd: &mut Nodes, x: &mut [V3], q: &mut [Quat], frac: f64,
                      s: u64) -> Result<(), StepError> {
    let h = frac * p.dt;
    let metric = p.metric && p.kt > 0.0 && !ws.taut;
    prepare(p, ws, nw, q, frac, metric);
    zero(nw);
    match solve(p, ws, nw, nd, q, h, metric, s) {
        Err(StepError::Constraint { .. }) if CONTINUATION && !nd.tol.reference => {
            continuation(p, ws, nw, nd, q, h, metric, s)?;
            nd.continuations += 1;
        }
        r => r?,
    }
    finish(p, ws, nw, x, q, frac, s)
}

fn zero(nw: &mut Newton) {
    nw.dx.iter_mut().for_each(|v| *v = [0.0; 3]);
    nw.dphi.iter_mut().for_each(|v| *v = 0.0);
    nw.mu.iter_mut().for_each(|v| *v = 0.0);
}

/// A continuation in the held right-hand side (other forces, noise) from zero: the roots at `lam` = 1/4, 1/2, 3/4 of
/// it, each from the last, then the step's root (the same equations; only Newton's start differs). Halves the node
/// parts that need the step's halves at 3000 x the explicit limit (section 10).
#[allow(clippy::too_many_arguments)]
fn continuation(p: &RodParams, ws: &mut Workspace, nw: &mut Newton, nd: &mut Nodes, q: &[Quat], h: f64, metric: bool, s: u64)
                -> Result<(), StepError> {
    let full = nw.fixed.clone();
    zero(nw);
    for k in 1..=CONTINUATION_STAGES {
        let lam = k as f64 / CONTINUATION_STAGES as f64;
        for (f, g) in nw.fixed.iter_mut().zip(&full) {
            *f = std::array::from_fn(|c| lam * g[c]);
        }
        let r = solve(p, ws, nw, nd, q, h, metric, s);
        if r.is_err() {
            nw.fixed.copy_from_slice(&full);
            return r;
        }
    }
    Ok(())
}

/// Newton on the node part's equations (module notes) from the iterate (nw.dx, nw.mu), the spins zero.
#[allow(clippy::too_many_arguments)]
fn solve(p: &RodParams, ws: &mut Workspace, nw: &mut Newton, nd: &mut Nodes, q: &[Quat], h: f64, metric: bool, s: u64)
         -> Result<(), StepError> {
    let n = p.n_segments;
    let tol = nd.tol;
    nd.fmet.iter_mut().for_each(|v| *v = [0.0; 3]);
    let nonfinite = |_| StepError::NonFinite { step: s };
    // B taken with the residual where the iterate needs it (one evaluation of the forces instead of two); the
    // reference and the finite-difference B as before
    let merge = !tol.reference && !nd.fd_b;
    nd.tdx.copy_from_slice(&nw.dx);
    nd.tmu.copy_from_slice(&nw.mu);
    if !merge {
        nd.take_b(p, ws, nw, q, h);
    }
    // no force yet: the first renewal comes near the solution (or at once in the reference)
    let mut have_f = false;
    if metric && tol.reference {
        nd.take_metric(p, ws, nw).map_err(nonfinite)?;
        have_f = true;
    }
    let (mut norm, mut bond) = nd.residual(p, ws, nw, q, h, merge);
    nd.factor(p, ws, nw).map_err(nonfinite)?;
    nd.solves += 1;
    for _ in 0..MAX_IT {
        nd.iterations += 1;
        for i in 0..nd.m {
            nd.del[i] = -nd.res[i];
        }
        band_solve4(&nd.lu, nd.m, &mut nd.del);
        let inc = (0..=n).flat_map(|k| (0..3).map(move |c| 4 * k + c)).fold(0.0f64, |a, i| a.max(nd.del[i].abs())) / p.ds;
        if !inc.is_finite() {
            return Err(StepError::NonFinite { step: s });
        }
        let mut lam = 1.0;
        let (mut ok, mut newton, mut stale_f) = (false, false, false);
        for _ in 0..=MAX_HALVINGS {
            for k in 0..=n {
                for c in 0..3 {
                    nd.tdx[k][c] = nw.dx[k][c] + lam * nd.del[4 * k + c];
                }
                if k >= 1 {
                    nd.tmu[k - 1] = nw.mu[k - 1] + lam * nd.del[4 * k + 3];
                }
            }
            // what this trial, if accepted, renews (decided before its residual, so that B comes with it).
            // Newton: the exact B and the matrix at every iterate until the increment is below tol.chord, then the
            // matrix held (a chord step: its contraction ~ the distance to its iterate, far below the force's
            // ~2 %) and B renewed only with the force (which needs B at its own iterate); the metric force at the
            // solution: renewed once near it, until the solution lies within tol.at of the iterate where it was
            // taken
            let si = lam * inc;
            newton = si > tol.chord || tol.reference;
            stale_f = metric && (si < tol.near || tol.reference) && (!have_f || dist(&nd.tdx, &nd.xf, p.ds) > tol.at);
            let (nt, bt) = nd.residual(p, ws, nw, q, h, merge && (newton || stale_f));
            if nt.is_finite() && (nt < (1.0 - 1e-4 * lam) * norm || inc * lam < tol.inc) {
                (norm, bond) = (nt, bt);
                ok = true;
                break;
            }
            lam *= 0.5;
        }
        if !ok {
            return Err(StepError::Constraint { step: s, residual: norm });
        }
        nw.dx.copy_from_slice(&nd.tdx);
        nw.mu.copy_from_slice(&nd.tmu);
        if lam * inc < tol.inc && bond < tol.bond && !stale_f {
            return Ok(());
        }
        if (newton || stale_f) && !merge {
            nd.take_b(p, ws, nw, q, h);
        }
        if newton {
            nd.factor(p, ws, nw).map_err(nonfinite)?;
        }
        if stale_f {
            norm = nd.renew_metric(p, ws, nw, h).map_err(nonfinite)?;
            have_f = true;
        }
    }
    Err(StepError::Constraint { step: s, residual: norm.max(bond) })
}

#[cfg(test)]
#[path = "implicit_split_nodes_tests.rs"]
mod tests;

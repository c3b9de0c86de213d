//! The large-time-step integrator of the Brownian rod: the constrained implicit midpoint (theta = 1/2) in the
//! elastic and Fixman forces, solved by a fixed-point iteration preconditioned with a banded quadratic
//! surrogate of the stiff modes; noise, electrostatics, end loads and the Ito drift explicit.
//!
//! The step (h = dt, Xi the node friction tensors at the start, C the bond rows u_j (e_{j+1} - e_j) at the
//! start, g_j = |b_j|^2 - ds^2, "mid" the state half-way: nodes x + dx/2, frames transported onto the
//! midpoint bonds and spun by dphi/2):
//!     Xi dx = h F(mid) + h F_expl + sqrt(2 kT h) Xi^(1/2) z - C^T mu,   g(x + dx) = 0,
//!     Lambda dphi = h tau(mid).d3(mid) + sqrt(2 kT h Lambda) z',
//! F the elastic + Fixman node forces, tau the elastic spin torque. For a quadratic energy theta = 1/2 keeps
//! the exact stationary variance kT/k for every dt, so the stiff bending and twist modes keep equipartition
//! far above their explicit limit; the constraint force acts through the bare friction as in the explicit
//! scheme (whose Fixman metric then applies). Held at the start of the step, the Fixman force biased bending by
//! +35 % at 30 x the limit (its stiffness k enters the stiff modes' variance as 1/(1 - h k / (2 xi))): hence it
//! is iterated with the elastic force.
//!
//! Solver: the surrogate E_S = sum_k (x_{k+1} - 2 x_k + x_{k-1})^T S_k (...) / (2 ds^3), S_k = A2 e1 e1 +
//! A1 e2 e2 + (A1 + A2)/2 t t in the joint's mid frame (for A1 = A2, A (1 - cos theta)/ds exactly), a clamp's
//! half joint 2 S / ds^3 on its neighbour node, and the twist C/ds per joint (2 C/ds to a clamp) give the
//! matrices Xi + h/2 K and Lambda + h/2 K_s, factored once per step. Each iteration puts (h/2) K times the last
//! increment on the right-hand side with the midpoint forces, so a converged iterate solves the midpoint
//! equations above exactly (the surrogate only sets the rate, ~its relative error in the stiff modes);
//! Anderson mixing accelerates it. Node unknowns and bond multipliers are interleaved (node k at 4k..4k+2,
//! bond j at 4j + 7, after both its nodes): the KKT matrix [[Xi + h/2 K, C^T], [C, 0]] is symmetric with
//! bandwidth 10, and in that order its leading minors are nonsingular (positive definite node blocks, the
//! bond rows of the eliminated nodes independent), so a banded LDL^T without pivoting factors it in O(N).
//! The bond lengths are met exactly (|g|/ds^2 < 1e-12) by the |delta b|^2 term of the constraint, iterated
//! with the rest and finished by Newton on the bonds with the node right-hand side held (`implicit_band`).
//! A step whose iteration diverges or does not converge is solved again by Newton (`implicit_newton`: the
//! same midpoint equations with their exact banded Jacobian and a line search; not after a stall, where it
//! was measured never to succeed: `rescue`), and where that fails too as two half steps on the same Brownian
//! path, and only then as substeps (the explicit step's fallback, counted; substeps of the midpoint damp the
//! stiff modes and bias them low at large dt, which the Newton rescue removes). Fresh noise each step (no
//! Leimkuhler-Matthews averaging: the Gaussian argument needs independent increments).

use super::constraints::{add_metric, Mobility};
use super::anderson::Anderson;
use super::implicit_band::{ldl, ldl_solve, tridiag, BondNewton, BW};
use super::implicit_mid::MidRows;
use super::implicit_newton::{self, Newton};
use super::integrator::{carry_frames, forces, run_with, Run, StepError, Workspace, SUBSTEPS};
use super::{d3, dot, frame, qnormalize, spin, transport, Quat, RodParams, V3};
use crate::rng::Stream;

/// Scratch of the implicit step: the banded matrix (row i holds A[i][i - d] at i * (BW + 1) + d), the
/// right-hand sides, the iterates, the surrogate's joint stiffnesses and the midpoint state.
pub(super) struct Implicit {
    band: Vec<f64>,
    /// The band before its factorisation (for the Newton bond finish).
    band0: Vec<f64>,
    bn: BondNewton,
    /// The Newton bond correction.
    corr: Vec<f64>,
    rhs: Vec<f64>,
    sol: Vec<f64>,
    /// Node part of the right-hand side that stays fixed over the iterations (h F_other + noise).
    fixed: Vec<V3>,
    /// Elastic node forces and torques at the start of the step and at the current midpoint.
    f0: Vec<V3>,
    t0: Vec<V3>,
    fm: Vec<V3>,
    tm: Vec<V3>,
    de: Vec<V3>,
    qm: Vec<Quat>,
    dx: Vec<V3>,
    dphi: Vec<f64>,
    /// Surrogate bending stiffness per joint (1..N-1) and of the two half joints.
    sj: Vec<[[f64; 3]; 3]>,
    sc: [[[f64; 3]; 3]; 2],
    sd: Vec<f64>,
    so: Vec<f64>,
    sr: Vec<f64>,
    sfix: Vec<f64>,
    st: Vec<f64>,
    /// Midpoint bonds and their mobility (the Fixman force at the midpoint).
    um: Vec<V3>,
    mm: Mobility,
    aa: Anderson,
    /// The bond lengths finished by Newton (`BOND_NEWTON`; off only in a test).
    bond_newton: bool,
    /// The last iteration stalled (see `STALL_AFTER`); `last_resort`: the substeps run, no stall test there.
    stalled: bool,
    last_resort: bool,
    /// Iterations whose bond lengths Newton finished (diagnostics, tests).
    pub bond_newton_uses: u64,
    /// Iterations of the last (sub)step and its first change (ds; diagnostics, tests).
    pub iterations: usize,
    pub first_change: f64,
}

impl Implicit {
    pub(super) fn new(p: &RodParams) -> Self {
        let n = p.n_segments;
        let m = 4 * (n + 1);
        let v3 = |k: usize| vec![[0.0; 3]; k];
        Implicit { band: vec![0.0; m * (BW + 1)], band0: vec![0.0; m * (BW + 1)], bn: BondNewton::new(m), corr: vec![0.0; m],
                   rhs: vec![0.0; m], sol: vec![0.0; m], fixed: v3(n + 1), f0: v3(n + 1), t0: v3(n), fm: v3(n + 1),
                   tm: v3(n), de: v3(n), qm: vec![[1.0, 0.0, 0.0, 0.0]; n], dx: v3(n + 1),
                   dphi: vec![0.0; n], sj: vec![[[0.0; 3]; 3]; n], sc: [[[0.0; 3]; 3]; 2], sd: vec![0.0; n],
                   so: vec![0.0; n], sr: vec![0.0; n], sfix: vec![0.0; n], st: vec![0.0; n], um: v3(n), mm: Mobility::new(p),
                   aa: Anderson::new(4 * n + 3), bond_newton: BOND_NEWTON, stalled: false,
                   last_resort: false, bond_newton_uses: 0, iterations: 0, first_change: 0.0 }
    }

    #[inline]
    fn add(&mut self, i: usize, j: usize, v: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        debug_assert!(i - j <= BW);
        self.band[i * (BW + 1) + (i - j)] += v;
    }
}

/// Mid frame of two frames (the half-way rotation: the normalised sum of sign-aligned quaternions).
fn mid(qa: &Quat, qb: &Quat) -> [V3; 3] {
    let s = if dot4(qa, qb) < 0.0 { -1.0 } else { 1.0 };
    frame(&qnormalize(&std::array::from_fn(|c| qa[c] + s * qb[c])))
}

#[inline]
fn dot4(a: &Quat, b: &Quat) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

/// Bending surrogate stiffness S (pN nm^2) of a joint with mid frame fr.
fn stiffness(p: &RodParams, fr: &[V3; 3]) -> [[f64; 3]; 3] {
    let (a1, a2) = (p.k[0], p.k[1]);
    let at = 0.5 * (a1 + a2);
    std::array::from_fn(|r| std::array::from_fn(|c| a2 * fr[0][r] * fr[0][c] + a1 * fr[1][r] * fr[1][c] + at * fr[2][r] * fr[2][c]))
}

/// Adds w_a w_b c S to the node blocks (a, b) of the nodes `nodes` (free ones only).
fn add_joint(im: &mut Implicit, free: &[bool], nodes: &[usize], w: &[f64], c: f64, s: &[[f64; 3]; 3]) {
    for (ia, &ka) in nodes.iter().enumerate() {
        for (ib, &kb) in nodes.iter().enumerate() {
            if kb > ka || !free[ka] || !free[kb] {
                continue;
            }
            let f = c * w[ia] * w[ib];
            for r in 0..3 {
                for cc in 0..3 {
                    if ka == kb && cc > r {
                        continue;
                    }
                    im.add(4 * ka + r, 4 * kb + cc, f * s[r][cc]);
                }
            }
        }
    }
}

/// Maximum fixed-point iterations of one (sub)step and their tolerances: the change of the node (spin)
/// increments relative to ds (1 rad), then the relative bond-length residual (the explicit projection's).
const MAX_ITER: usize = 60;
const TOL_DX: f64 = 1e-6;
const TOL_BOND: f64 = 1e-12;
/// Stall test of the iteration: from iteration `STALL_AFTER` on, a change above `STALL_RATIO` x the change
/// `STALL_SPAN` iterations before ends it (instead of `MAX_ITER` iterations; `rescue` takes it from there).
const STALL_AFTER: usize = 16;
const STALL_SPAN: usize = 8;
const STALL_RATIO: f64 = 0.5;

/// An iteration whose change exceeds this (ds) is taken as diverging (Newton from zero: `rescue`). Far above
/// the explicit limit a converging step's first increment alone exceeds ds (measured on the lac loop at 1 bp:
/// ~1.0-1.5 ds at 1000-3000 x), so a bound of 1 ds sent 40 % / 90 % of the steps at 1000 x / 3000 x to
/// Newton (~13 chord iterations, 2-3 x the cost) that the iteration solves in ~11.
const DIVERGED_DS: f64 = 4.0;

/// A stalled iteration goes to the halves without Newton (`rescue`).
const SKIP_NEWTON_AFTER_STALL: bool = true;

/// The bond lengths finished by Newton (`implicit_band`) instead of sweeps with the start rows.
const BOND_NEWTON: bool = true;
/// The largest node correction (ds) a Newton bond step may make (else the sweeps finish the step).
const BOND_NEWTON_MAX: f64 = 1e-3;

/// Right-hand side of bond row j (start row u, node increments da, db, b2 = ds^2) in the fixed point of the
/// constraint |u + d|^2 = ds^2 (d = db - da): u.d_new = (ds^2 - |u|^2 - |d|^2)/2.
#[inline]
fn bond_rhs(u: &V3, da: &V3, db: &V3, b2: f64) -> f64 {
    let d: V3 = std::array::from_fn(|c| db[c] - da[c]);
    0.5 * (b2 - dot(u, u) - dot(&d, &d))
}

#[inline]
fn matvec(s: &[[f64; 3]; 3], v: &V3) -> V3 {
    std::array::from_fn(|r| s[r][0] * v[0] + s[r][1] * v[1] + s[r][2] * v[2])
}

/// Adds (h/2) K dx (the surrogate's Hessian times the node increments; `c3` = h / (2 ds^3)) to the node
/// right-hand sides.
fn add_kdx(im: &mut Implicit, free: &[bool], n: usize, c3: f64, clamp: [bool; 2]) {
    for k in 1..n {
        let v: V3 = std::array::from_fn(|c| im.dx[k - 1][c] - 2.0 * im.dx[k][c] + im.dx[k + 1][c]);
        let w = matvec(&im.sj[k], &v);
        for (node, wt) in [(k - 1, 1.0), (k, -2.0), (k + 1, 1.0)] {
            if free[node] {
                for c in 0..3 {
                    im.rhs[4 * node + c] += c3 * wt * w[c];
                }
            }
        }
    }
    for (end, node) in [(0usize, 1usize), (1, n - 1)] {
        if clamp[end] && free[node] {
            let w = matvec(&im.sc[end], &im.dx[node]);
            for c in 0..3 {
                im.rhs[4 * node + c] += 2.0 * c3 * w[c];
            }
        }
    }
}

/// A fraction `frac` of a step with the forces in ws (at the start) and the noise ws.z (standard normal,
/// nodes) and ws.sn (spin displacements of the full step): the constrained implicit midpoint
///     Xi dx = h F_el(mid) + h F_other + noise - C^T mu,  g(x + dx) = 0,
///     Lambda dphi = h tau_el(mid).d3(mid) + h tau_other.d3 + Lambda noise,
/// solved by fixed-point iteration preconditioned with the factored surrogate (Xi + h/2 K, Lambda + h/2 K_s):
/// each iteration adds (h/2) K times the previous increment to the right-hand side, so a converged iterate
/// solves the midpoint equations with the bare friction (the surrogate only sets the convergence rate, about
/// its relative error in the stiff modes). mid: nodes x + dx/2, frames transported onto the midpoint bonds and
/// spun by dphi/2. Electrostatics, Fixman metric, end loads and the Ito drift stay at the start (explicit).
pub(super) fn advance(p: &RodParams, ws: &mut Workspace, im: &mut Implicit, x: &mut [V3], q: &mut [Quat], frac: f64, s: u64)
           -> Result<(), StepError> {
    let n = p.n_segments;
    let m = 4 * (n + 1);
    let h = frac * p.dt;
    let sig = frac * (2.0 * p.kt * p.dt).sqrt();
    let (xpar, xperp) = (p.xi_par, p.xi_perp);
    let (spar, sperp) = (xpar.sqrt(), xperp.sqrt());
    let clamp = [p.clamp[0].is_some(), p.clamp[1].is_some()];
    im.band.iter_mut().for_each(|v| *v = 0.0);
    let free = ws.mob.free.clone();
    // elastic parts at the start (the rest of ws.f / ws.tau is held over the step)
    let mut ct = [[0.0; 3]; 2];
    super::elastic(p, q, &mut im.t0, &mut im.f0, &mut im.de, &mut ct);
    let metric = p.metric && p.kt > 0.0 && !ws.taut;
    if metric {
        // the Fixman force is iterated with the elastic one (held explicit, its stiffness biases the stiff
        // modes' variance by 1/(1 - h k/(2 xi)), measured: +35 % at 30 x the explicit limit, 1 bp)
        add_metric(&ws.mob, &mut ws.sc, &ws.u, p.kt, &mut im.f0);
    }
    // node blocks: Xi_k (identity at fixed nodes, whose dx is 0), the dummy row 3
    for k in 0..=n {
        if !free[k] {
            for r in 0..3 {
                im.add(4 * k + r, 4 * k + r, 1.0);
            }
            im.fixed[k] = [0.0; 3];
            continue;
        }
        let t = ws.mob.t[k];
        let dv = ws.mob.ito_drift(k, &ws.u);
        let tz = dot(&t, &ws.z[k]);
        let td = dot(&t, &dv);
        for r in 0..3 {
            let fz = sperp * ws.z[k][r] + (spar - sperp) * tz * t[r];
            // the Ito drift kT div M of the explicit step as a force Xi kT div M
            let fi = p.kt * (xperp * dv[r] + (xpar - xperp) * td * t[r]);
            im.fixed[k][r] = h * (ws.f[k][r] - im.f0[k][r] + fi) + sig * fz;
            for c in 0..=r {
                im.add(4 * k + r, 4 * k + c, (xpar - xperp) * t[r] * t[c] + if r == c { xperp } else { 0.0 });
            }
        }
    }
    im.add(3, 3, 1.0);
    // bending surrogate
    let c3 = 0.5 * h / p.ds.powi(3);
    for k in 1..n {
        im.sj[k] = stiffness(p, &mid(&q[k - 1], &q[k]));
        let sk = im.sj[k];
        add_joint(im, &free, &[k - 1, k, k + 1], &[1.0, -2.0, 1.0], c3, &sk);
    }
    if let Some(qc) = &p.clamp[0] {
        im.sc[0] = stiffness(p, &mid(qc, &q[0]));
        let sk = im.sc[0];
        add_joint(im, &free, &[1], &[1.0], 2.0 * c3, &sk);
    }
    if let Some(qc) = &p.clamp[1] {
        im.sc[1] = stiffness(p, &mid(&q[n - 1], qc));
        let sk = im.sc[1];
        add_joint(im, &free, &[n - 1], &[1.0], 2.0 * c3, &sk);
    }
    // bond rows (the multiplier of bond j after node j + 1); a bond with both nodes fixed gets mu = 0
    for j in 0..n {
        let r = 4 * j + 7;
        if !free[j] && !free[j + 1] {
            im.add(r, r, -1.0);
            continue;
        }
        for c in 0..3 {
            if free[j + 1] {
                im.add(r, 4 * (j + 1) + c, ws.u[j][c]);
            }
            if free[j] {
                im.add(r, 4 * j + c, -ws.u[j][c]);
            }
        }
    }
    im.band0.copy_from_slice(&im.band);
    ldl(&mut im.band, m).map_err(|_| StepError::NonFinite { step: s })?;
    // spin surrogate (Lambda + h/2 K_s): twist C/ds per joint, 2 C/ds to a clamp
    let lam = p.spin_friction;
    let cs = 0.5 * h * p.k[2] / p.ds;
    for j in 0..n {
        im.sd[j] = lam + if j + 1 < n { cs } else { 0.0 } + if j > 0 { cs } else { 0.0 };
        im.so[j] = if j + 1 < n { -cs } else { 0.0 };
    }
    if clamp[0] {
        im.sd[0] += 2.0 * cs;
    }
    if clamp[1] {
        im.sd[n - 1] += 2.0 * cs;
    }
    // the spin right-hand side held over the iterations: the other torques at the start and the noise
    for j in 0..n {
        let other: V3 = std::array::from_fn(|c| ws.tau[j][c] - im.t0[j][c]);
        im.sfix[j] = h * dot(&other, &d3(&q[j])) + lam * frac * ws.sn[j];
    }
    let b2 = p.ds * p.ds;
    im.dx.iter_mut().for_each(|v| *v = [0.0; 3]);
    im.dphi.iter_mut().for_each(|v| *v = 0.0);
    im.fm.copy_from_slice(&im.f0);
    im.tm.copy_from_slice(&im.t0);
    im.qm.copy_from_slice(q);
    im.aa.reset();
    let (mut resid, mut change) = (f64::INFINITY, f64::INFINITY);
    let mut hist = [0.0; MAX_ITER];
    im.stalled = false;
    let mut converged = false;
    for it in 0..MAX_ITER {
        for k in 0..=n {
            for c in 0..3 {
                im.rhs[4 * k + c] = if free[k] { im.fixed[k][c] + h * im.fm[k][c] } else { 0.0 };
            }
        }
        im.rhs[3] = 0.0;
        add_kdx(im, &free, n, c3, clamp);
        for j in 0..n {
            im.rhs[4 * j + 7] = bond_rhs(&ws.u[j], &im.dx[j], &im.dx[j + 1], b2);
        }
        im.sol.copy_from_slice(&im.rhs);
        ldl_solve(&im.band, m, &mut im.sol);
        // spins: rhs h tau.d3 (elastic at mid, the rest at the start) + noise + (h/2) K_s dphi
        for j in 0..n {
            let ks = |i: usize| im.dphi[i];
            let mut kd = 0.0;
            if j + 1 < n {
                kd += cs * (ks(j) - ks(j + 1));
            }
            if j > 0 {
                kd += cs * (ks(j) - ks(j - 1));
            }
            if (j == 0 && clamp[0]) || (j == n - 1 && clamp[1]) {
                kd += 2.0 * cs * ks(j);
            }
            im.sr[j] = h * dot(&im.tm[j], &d3(&im.qm[j])) + im.sfix[j] + kd;
        }
        tridiag(&im.sd, &im.so, &mut im.sr, &mut im.st);
        // the map's value G (nodes in units of ds, spins in rad) and Anderson mixing of the last iterates
        let off = 3 * (n + 1);
        for k in 0..=n {
            for c in 0..3 {
                im.aa.g[3 * k + c] = im.sol[4 * k + c] / p.ds;
                im.aa.f[3 * k + c] = (im.sol[4 * k + c] - im.dx[k][c]) / p.ds;
            }
        }
        for j in 0..n {
            im.aa.g[off + j] = im.sr[j];
            im.aa.f[off + j] = im.sr[j] - im.dphi[j];
        }
        change = im.aa.f.iter().fold(0.0, |a: f64, v| a.max(v.abs()));
        im.aa.mix();
        for k in 0..=n {
            im.dx[k] = std::array::from_fn(|c| im.aa.out[3 * k + c] * p.ds);
        }
        im.dphi.copy_from_slice(&im.aa.out[off..]);
        resid = 0.0;
        for j in 0..n {
            let b: V3 = std::array::from_fn(|c| ws.u[j][c] + im.dx[j + 1][c] - im.dx[j][c]);
            resid = resid.max((dot(&b, &b) - b2).abs() / b2);
        }
        im.iterations = it + 1;
        if it == 0 {
            im.first_change = change;
        }
        hist[it] = change;
        if !im.last_resort && it >= STALL_AFTER && change > STALL_RATIO * hist[it - STALL_SPAN] && change.is_finite() && change <= DIVERGED_DS {
            // stalled (typically at one node whose bond turns far in the step, the rest converging slowly
            // because that node's residual dominates the Anderson fit): see `rescue`
            im.stalled = true;
            return Err(StepError::Constraint { step: s, residual: resid.max(change) });
        }
        if !(resid.is_finite() && change.is_finite()) || change > DIVERGED_DS {
            // diverging (a kick too large for the surrogate's preconditioning): Newton from zero
            return Err(StepError::Constraint { step: s, residual: f64::INFINITY });
        }
        if change < TOL_DX {
            // the midpoint forces have converged; finish the bond lengths with the node right-hand side held:
            // one sweep with the start rows (it meets the node rows exactly), then Newton on the bonds
            // (`implicit_band`: the sweeps alone contract only ~ |delta b| / ds each), the sweeps kept if its
            // matrix is singular
            let (mut newton, mut tried) = (false, false);
            for _ in 0..50 {
                if resid < TOL_BOND {
                    converged = true;
                    break;
                }
                if newton {
                    // the correction [delta; delta mu] with the node residual 0 (held) and the bond residual -e
                    im.corr.iter_mut().for_each(|v| *v = 0.0);
                    for j in 0..n {
                        let b: V3 = std::array::from_fn(|c| ws.u[j][c] + im.dx[j + 1][c] - im.dx[j][c]);
                        if free[j] || free[j + 1] {
                            im.corr[4 * j + 7] = -0.5 * (dot(&b, &b) - b2);
                        }
                    }
                    im.bn.solve(&mut im.corr);
                    // a correction is ~ the bond residual (<= 1e-5 ds from a converged iteration): a larger one
                    // comes from a near-singular matrix (a bond turning by ~90 degrees) and may reach another root
                    // of the bond equations (a flipped bond); then the sweeps finish
                    if (0..=n).any(|k| (0..3).any(|c| !(im.corr[4 * k + c].abs() <= BOND_NEWTON_MAX * p.ds))) {
                        newton = false;
                        tried = true;
                        continue;
                    }
                    for i in 0..m {
                        im.sol[i] += im.corr[i];
                    }
                } else {
                    for j in 0..n {
                        im.rhs[4 * j + 7] = bond_rhs(&ws.u[j], &im.dx[j], &im.dx[j + 1], b2);
                    }
                    im.sol.copy_from_slice(&im.rhs);
                    ldl_solve(&im.band, m, &mut im.sol);
                }
                resid = 0.0;
                for k in 0..=n {
                    im.dx[k] = std::array::from_fn(|c| im.sol[4 * k + c]);
                }
                for j in 0..n {
                    let b: V3 = std::array::from_fn(|c| ws.u[j][c] + im.dx[j + 1][c] - im.dx[j][c]);
                    resid = resid.max((dot(&b, &b) - b2).abs() / b2);
                }
                if !newton && !tried && im.bond_newton && resid >= TOL_BOND {
                    newton = im.bn.factor(&im.band0, &ws.u, &im.dx, &free).is_ok();
                    im.bond_newton_uses += newton as u64;
                    tried = true;
                }
            }
            break;
        }
        // the midpoint state of the new iterate and its elastic forces
        for j in 0..n {
            let mut t: V3 = std::array::from_fn(|c| ws.u[j][c] + 0.5 * (im.dx[j + 1][c] - im.dx[j][c]));
            let l = dot(&t, &t).sqrt();
            t.iter_mut().for_each(|v| *v /= l);
            im.qm[j] = spin(&transport(&q[j], &t), 0.5 * im.dphi[j]);
        }
        let qm = std::mem::take(&mut im.qm);
        super::elastic(p, &qm, &mut im.tm, &mut im.fm, &mut im.de, &mut ct);
        im.qm = qm;
        if metric {
            for j in 0..n {
                let d = d3(&im.qm[j]);
                im.um[j] = std::array::from_fn(|c| p.ds * d[c]);
            }
            im.mm.update(&im.um);
            add_metric(&im.mm, &mut ws.sc, &im.um, p.kt, &mut im.fm);
        }
    }
    if !converged {
        return Err(StepError::Constraint { step: s, residual: resid.max(change) });
    }
    // loads on the clamps as in the explicit step: the force on the fixed node (elastic at the midpoint) plus
    // the bond tension
    let mu = |j: usize| im.sol[4 * j + 7];
    for (end, node, bond, sign) in [(0usize, 0usize, 0usize, 1.0), (1, n, n - 1, -1.0)] {
        if clamp[end] {
            for a in 0..3 {
                let fel = ws.f[node][a] - im.f0[node][a] + im.fm[node][a];
                ws.hand_f[end][a] += frac * (fel + sign * mu(bond) * ws.u[bond][a] / h);
                ws.hand_t[end][a] += frac * ct[end][a];
            }
        }
    }
    ws.hand_w += frac;
    for k in 0..=n {
        if free[k] {
            for c in 0..3 {
                x[k][c] += im.dx[k][c];
            }
        }
    }
    carry_frames(p, x, q, &im.dphi, s)
}

/// One implicit step (see the module notes): the fixed-point iteration, Newton where it does not converge,
/// and the fallback of `integrator::step` (substeps with the step's noise held) where neither does.
fn step(p: &RodParams, ws: &mut Workspace, im: &mut Implicit, nw: &mut Newton, x: &mut [V3], q: &mut [Quat], rng: &mut Stream,
        s: u64) -> Result<(f64, bool), StepError> {
    if let Some(mut sp) = nw.spins.take() { // `MidRows::Split`: its own step (`implicit_split`)
        let r = super::implicit_split::step(p, ws, nw, &mut sp, x, q, rng, s);
        nw.spins = Some(sp);
        return r;
    }
    let n = p.n_segments;
    let e = forces(p, ws, x, q);
    if !e.is_finite() {
        return Err(StepError::NonFinite { step: s });
    }
    let sig_s = (2.0 * p.kt * p.dt / p.spin_friction).sqrt();
    for k in 0..=n {
        for a in 0..3 {
            ws.z[k][a] = if p.kt > 0.0 { rng.normal() } else { 0.0 };
        }
    }
    for j in 0..n {
        ws.sn[j] = if p.kt > 0.0 { sig_s * rng.normal() } else { 0.0 };
    }
    ws.x0.copy_from_slice(x);
    let q0 = q.to_vec();
    let hand = (ws.hand_f, ws.hand_t, ws.hand_w);
    let mut r = if nw.newton_only() { implicit_newton::advance(p, ws, nw, x, q, 1.0, s) } else { advance(p, ws, im, x, q, 1.0, s) };
    if let (Err(StepError::Constraint { .. }), false) = (&r, nw.newton_only()) {
        // the same midpoint equations by Newton (from the start state; the loads of the failed try dropped)
        x.copy_from_slice(&ws.x0);
        q.copy_from_slice(&q0);
        (ws.hand_f, ws.hand_t, ws.hand_w) = hand;
        r = rescue(p, ws, im, nw, x, q, 1.0, s);
    }
    if r.is_ok() {
        return Ok((e, false));
    }
    if let Err(StepError::Constraint { .. }) = r {
        // two half steps on the same Brownian path: the halves' increments W/2 +- (bridge), the bridge drawn
        // now (a consistent refinement that keeps the noise of each half; holding the step's noise over
        // substeps instead damps the stiff modes)
        x.copy_from_slice(&ws.x0);
        q.copy_from_slice(&q0);
        (ws.hand_f, ws.hand_t, ws.hand_w) = hand;
        r = halves(p, ws, im, nw, x, q, rng, s);
    }
    match r {
        Ok(()) => Ok((e, true)),
        Err(StepError::Constraint { .. }) => {
            x.copy_from_slice(&ws.x0);
            q.copy_from_slice(&q0);
            (ws.hand_f, ws.hand_t, ws.hand_w) = hand;
            im.last_resort = true;   // a slowly converging substep has no later fallback: let it iterate on
            let sub = (0..SUBSTEPS).try_for_each(|_| {
                forces(p, ws, x, q);
                if nw.newton_only() {
                    implicit_newton::advance(p, ws, nw, x, q, 1.0 / SUBSTEPS as f64, s)
                } else {
                    advance(p, ws, im, x, q, 1.0 / SUBSTEPS as f64, s)
                }
            });
            im.last_resort = false;
            sub.map(|()| (e, true))
        }
        Err(err) => Err(err),
    }
}

/// The (sub)step of fraction `frac` by the fixed-point iteration, else by Newton (from the same start); also
/// the trial step of the adaptive noise-off relaxation (`implicit_adapt`).
#[allow(clippy::too_many_arguments)]
pub(super) fn solve(p: &RodParams, ws: &mut Workspace, im: &mut Implicit, nw: &mut Newton, x: &mut [V3], q: &mut [Quat], frac: f64, s: u64)
         -> Result<(), StepError> {
    if nw.newton_only() {
        return implicit_newton::advance(p, ws, nw, x, q, frac, s);
    }
    let (x0, q0, hand) = (x.to_vec(), q.to_vec(), (ws.hand_f, ws.hand_t, ws.hand_w));
    match advance(p, ws, im, x, q, frac, s) {
        Err(StepError::Constraint { .. }) => {
            x.copy_from_slice(&x0);
            q.copy_from_slice(&q0);
            (ws.hand_f, ws.hand_t, ws.hand_w) = hand;
            rescue(p, ws, im, nw, x, q, frac, s)
        }
        r => r,
    }
}

/// Newton on the (sub)step after a failed fixed-point iteration (x, q and the loads are those of the start),
/// unless the iteration stalled: measured on the lac loop at 1 bp (N = 76, 30 and 300 x, 2 x 2000 steps) and
/// free rods (N = 300, 30 and 300 x, 2 x 100 steps), Newton from zero solved none of the 45 steps whose
/// iteration stalled (nor did it from the stalled iterate: 0 of 36), its line search ending at a small
/// residual with a multiplier increment many times its size (the near-singular midpoint equations of a bond
/// turning far, docs/rod_bd.md): such a step goes straight to its halves, which the failed Newton runs
/// only delayed (same random path: the seeded results do not change). A diverged iteration (a large kick)
/// still gets Newton, which solves most of those.
#[allow(clippy::too_many_arguments)]
fn rescue(p: &RodParams, ws: &mut Workspace, im: &mut Implicit, nw: &mut Newton, x: &mut [V3], q: &mut [Quat], frac: f64, s: u64)
          -> Result<(), StepError> {
    if im.stalled && SKIP_NEWTON_AFTER_STALL {
        return Err(StepError::Constraint { step: s, residual: f64::INFINITY });
    }
    implicit_newton::advance(p, ws, nw, x, q, frac, s)
}

/// The step as two half steps on the same Brownian path (the noise ws.z, ws.sn of the full step is W; the
/// halves get W/2 +- B with the bridge B ~ N(0, h/4) drawn here); from the start state, forces renewed.
#[allow(clippy::too_many_arguments)]
fn halves(p: &RodParams, ws: &mut Workspace, im: &mut Implicit, nw: &mut Newton, x: &mut [V3], q: &mut [Quat],
          rng: &mut Stream, s: u64) -> Result<(), StepError> {
    let n = p.n_segments;
    let (z, sn) = (ws.z.clone(), ws.sn.clone());
    let sig_s = (2.0 * p.kt * p.dt / p.spin_friction).sqrt();
    let bz: Vec<V3> = (0..=n).map(|_| if p.kt > 0.0 { [rng.normal(), rng.normal(), rng.normal()] } else { [0.0; 3] }).collect();
    let bs: Vec<f64> = (0..n).map(|_| if p.kt > 0.0 { sig_s * rng.normal() } else { 0.0 }).collect();
    let mut r = Ok(());
    for sign in [1.0, -1.0] {
        // advance(frac = 1/2) applies half of the full step's noise scale: z + sign bz gives W/2 +- B
        for k in 0..=n {
            ws.z[k] = std::array::from_fn(|a| z[k][a] + sign * bz[k][a]);
        }
        for j in 0..n {
            ws.sn[j] = sn[j] + sign * bs[j];
        }
        forces(p, ws, x, q);
        r = solve(p, ws, im, nw, x, q, 0.5, s);
        if r.is_err() {
            break;
        }
    }
    ws.z.copy_from_slice(&z);
    ws.sn.copy_from_slice(&sn);
    r
}

/// `integrator::run` with the implicit step (open rods: free or clamped ends; no ring). `mid_rows`: the constraint rows
/// (`implicit_mid::MidRows::from_code`: 0 the default start rows, 1 midpoint rows, 2 midpoint rows with the scaled joint
/// energies, 3 as 2 with the step-metric Fixman force, 4 as 3 with the radial part of the scaled gradient, 5 and 6 as 3
/// with B decoupled from the spins or renewed each iteration, 7 as 3 with B at the solution, 8 and 9 as 7 and 6 with only
/// the bending scaled, 10 as 9 averaged along the chord, 11 split (`implicit_split`), 12 11 with its node part solved
/// cheaply (`implicit_split_nodes`), 13 12 in the Strang order; 1-13 by Newton; an experiment, issue 12).
#[allow(clippy::too_many_arguments)]
pub fn run(p: &RodParams, x: Vec<V3>, q: Vec<Quat>, steps: u64, record_every: u64, seed: u64, traj: u64, chunk: u64,
           mid_rows: u8) -> Result<Run, StepError> {
    assert!(!p.ring, "the implicit integrator has no ring");
    let rows = MidRows::from_code(mid_rows).expect("mid_rows is 0 to 13");
    let (mut im, mut nw) = (Implicit::new(p), Newton::new(p));
    nw.set_rows(rows);
    run_with(p, x, q, steps, record_every, seed, traj, chunk, |p, ws, x, q, rng, s| step(p, ws, &mut im, &mut nw, x, q, rng, s))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Newton finish of the bond lengths solves the same equations as the sweeps with the start rows
    /// (node right-hand side held, |b| = ds): a thermal step far above the explicit limit (free and clamped
    /// rods, anisotropic drag and bending, metric on) ends at the same nodes and frames to 1e-10 ds.
    #[test]
    fn newton_bond_finish_reaches_the_step_of_the_sweeps() {
        for clamped in [false, true] {
            let n = 12;
            let mut p = RodParams { n_segments: n, ds: 0.34, k: [150.0, 260.0, 290.0], kappa0: vec![[0.1, -0.2, 1.8]; n - 1],
                                    kt: 4.1, xi_par: 0.6, xi_perp: 0.9, spin_friction: 1.2, dt: 1e-3, metric: true,
                                    clamp: [None, None], ring: false, end_force: [0.0; 3], end_torque: [0.0; 3], elec: None,
                                    hydro: None };
            let (q, x) = crate::rodbd::tests::jittered_rod(n, p.ds, [0.15, -0.1, 0.6]);
            if clamped {
                p.clamp = [Some(q[0]), Some(q[n - 1])];
            }
            let mut rng = Stream::new(11, 2, 0);
            let mut noise = (vec![[0.0; 3]; n + 1], vec![0.0; n]);
            for k in 0..=n {
                noise.0[k] = [rng.normal(), rng.normal(), rng.normal()];
            }
            for j in 0..n {
                noise.1[j] = 0.05 * rng.normal();
            }
            let mut out = Vec::new();
            for bond_newton in [false, true] {
                let (mut xs, mut qs) = (x.clone(), q.clone());
                let mut ws = Workspace::new(&p);
                forces(&p, &mut ws, &xs, &qs);
                ws.z.copy_from_slice(&noise.0);
                ws.sn.copy_from_slice(&noise.1);
                let mut im = Implicit::new(&p);
                im.bond_newton = bond_newton;
                advance(&p, &mut ws, &mut im, &mut xs, &mut qs, 1.0, 1).expect("the step converges");
                assert_eq!(im.bond_newton_uses > 0, bond_newton, "the Newton bond finish is used when on");
                let moved = (0..=n).map(|k| (0..3).map(|c| (xs[k][c] - x[k][c]).abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
                assert!(moved > 1e-3 * p.ds, "the step moves the nodes ({moved:e} nm)");
                for j in 0..n {
                    let b: V3 = std::array::from_fn(|c| xs[j + 1][c] - xs[j][c]);
                    assert!(((dot(&b, &b) - p.ds * p.ds) / (p.ds * p.ds)).abs() < 1e-12, "bond {j}");
                }
                out.push((xs, qs));
            }
            let worst = |a: &[f64], b: &[f64]| a.iter().zip(b).fold(0.0, |w: f64, (u, v)| w.max((u - v).abs()));
            let dx = (0..=n).map(|k| worst(&out[0].0[k], &out[1].0[k])).fold(0.0, f64::max);
            let dq = (0..n).map(|j| worst(&out[0].1[j], &out[1].1[j])).fold(0.0, f64::max);
            assert!(dx < 1e-10 * p.ds && dq < 1e-9, "clamped {clamped}: nodes differ by {dx:e} nm, frames by {dq:e}");
        }
    }
}

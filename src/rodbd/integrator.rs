//! The explicit time step of the Brownian rod (free ends) and the run loop.
//!
//! Nodes: the constrained bead-rod step of `crate::bd` in its Leimkuhler-Matthews form (Brownian forces
//! averaged over consecutive steps, one force evaluation per step, projection onto |b_j| = ds along the bond
//! directions at the start of the step by Newton on the tensions), with the elastic node forces of the rod
//! and the Fixman metric pseudo-force (kT/2) ln det G that makes the bond directions uniform a priori.
//! Frames: carried by the minimal rotation of d3 onto the new bond (horizontal transport), then spun about
//! d3 by dt / Lambda (tau . d3) + sqrt(2 kT dt / Lambda) (z_n + z_{n+1}) / 2 (Lambda = lambda_3 ds). With
//! the a-priori measure uniform on bond directions x uniform on spins, which is Haar measure on the frames,
//! the stationary distribution is exp(-E/kT) on SO(3)^N to the scheme's O(dt^2) bias (tested).

use super::{cross, d3, dot, elastic, spin, transport, Quat, RodParams, V3};
use crate::bonds::{metric_minors, residual_rows};
use crate::rng::Stream;

/// Why a run stopped (the step counts from 1).
#[derive(Debug)]
pub enum StepError {
    NonFinite { step: u64 },
    /// The Newton projection onto the bond lengths did not converge (relative residual of |b|^2).
    Constraint { step: u64, residual: f64 },
    /// A frame's d3 left its bond after the transport (|d3 x t| or |d3.t - 1|).
    Frame { step: u64, segment: usize, residual: f64 },
}

const PURPOSE_RODBD: u64 = 0x524F_4442;

struct Workspace {
    u: Vec<V3>,
    f: Vec<V3>,
    tau: Vec<V3>,
    de: Vec<V3>,
    y: Vec<V3>,
    lam: Vec<f64>,
    lo: Vec<f64>,
    di: Vec<f64>,
    up: Vec<f64>,
    rhs: Vec<f64>,
    tmp: Vec<f64>,
    cosv: Vec<f64>,
    minor_r: Vec<f64>,
    minor_s: Vec<f64>,
    prev_x: Vec<V3>,
    prev_s: Vec<f64>,
    dphi: Vec<f64>,
    r: Vec<V3>,
    sn: Vec<f64>,
    x0: Vec<V3>,
}

impl Workspace {
    fn new(n: usize) -> Self {
        let v3 = |m: usize| vec![[0.0; 3]; m];
        let s = |m: usize| vec![0.0; m];
        Workspace {
            u: v3(n), f: v3(n + 1), tau: v3(n), de: v3(n), y: v3(n + 1), lam: s(n), lo: s(n), di: s(n), up: s(n),
            rhs: s(n), tmp: s(n), cosv: s(n), minor_r: s(n), minor_s: s(n + 1), prev_x: v3(n + 1), prev_s: s(n), dphi: s(n),
            r: v3(n + 1), sn: s(n), x0: v3(n + 1),
        }
    }
}

fn thomas(lo: &[f64], di: &[f64], up: &[f64], rhs: &mut [f64], tmp: &mut [f64]) {
    let n = di.len();
    let mut piv = 1.0 / di[0];
    tmp[0] = up[0] * piv;
    rhs[0] *= piv;
    for i in 1..n {
        piv = 1.0 / (di[i] - lo[i] * tmp[i - 1]);
        tmp[i] = up[i] * piv;
        rhs[i] = (rhs[i] - lo[i] * rhs[i - 1]) * piv;
    }
    for i in (0..n - 1).rev() {
        rhs[i] -= tmp[i] * rhs[i + 1];
    }
}

/// Adds the Fixman force -d/dx (kT/2) ln det G, G = tridiag(-c_i, 2, -c_i) the bond-constraint metric of equal
/// beads (c_i the cosine of joint i), to ws.f; ws.u must hold the bonds (|u| = ds). Same formulas as `crate::bd`.
fn add_metric(p: &RodParams, ws: &mut Workspace) {
    let n = p.n_segments;
    let inv = 1.0 / p.ds;
    for i in 0..n - 1 {
        ws.cosv[i] = dot(&ws.u[i], &ws.u[i + 1]) * inv * inv;
    }
    metric_minors(&ws.cosv[..n - 1], &mut ws.minor_r, &mut ws.minor_s);
    for i in 0..n - 1 {
        let c = ws.cosv[i];
        let g = -p.kt * c / (ws.minor_r[i] * ws.minor_s[i + 1] - c * c); // dU_F/dc_i
        for a in 0..3 {
            let e0 = ws.u[i][a] * inv;
            let e1 = ws.u[i + 1][a] * inv;
            let dc0 = (e1 - c * e0) * inv;
            let dc1 = (e0 - c * e1) * inv;
            ws.f[i][a] += g * dc0;
            ws.f[i + 1][a] += -g * dc0 + g * dc1;
            ws.f[i + 2][a] += -g * dc1;
        }
    }
}

/// Moves ws.y onto |b_j| = ds along the bonds ws.u (Newton on mu = lam dt / xi) and writes the result to x.
fn project(p: &RodParams, ws: &mut Workspace, x: &mut [V3], step: u64) -> Result<(), StepError> {
    let n = p.n_segments;
    let b2 = p.ds * p.ds;
    ws.lam.iter_mut().for_each(|l| *l = 0.0);
    let mut resid = f64::INFINITY;
    for _ in 0..50 {
        resid = residual_rows(&ws.y, &ws.u[..n], &ws.lam, b2, &mut ws.rhs, &mut ws.di, &mut ws.lo, &mut ws.up);
        if !resid.is_finite() {
            return Err(StepError::NonFinite { step });
        }
        if resid < 1e-12 {
            for k in 0..=n {
                let mut v = ws.y[k];
                for a in 0..3 {
                    if k < n {
                        v[a] += ws.lam[k] * ws.u[k][a];
                    }
                    if k > 0 {
                        v[a] -= ws.lam[k - 1] * ws.u[k - 1][a];
                    }
                }
                x[k] = v;
            }
            return Ok(());
        }
        thomas(&ws.lo, &ws.di, &ws.up, &mut ws.rhs, &mut ws.tmp);
        for i in 0..n {
            ws.lam[i] += ws.rhs[i];
        }
    }
    Err(StepError::Constraint { step, residual: resid })
}

/// Forces (elastic + metric) and torques at (x, q) into ws; returns the elastic energy.
fn forces(p: &RodParams, ws: &mut Workspace, x: &[V3], q: &[Quat]) -> f64 {
    let n = p.n_segments;
    let e = elastic(p, q, &mut ws.tau, &mut ws.f, &mut ws.de);
    for j in 0..n {
        for a in 0..3 {
            ws.u[j][a] = x[j + 1][a] - x[j][a];
        }
    }
    if p.metric && p.kt > 0.0 && n >= 2 {
        add_metric(p, ws);
    }
    e
}

/// A fraction `frac` of a step with the forces in ws and the step's Brownian force ws.r / spin noise ws.sn:
/// nodes projected onto the bonds, frames transported and spun.
fn advance(p: &RodParams, ws: &mut Workspace, x: &mut [V3], q: &mut [Quat], frac: f64, s: u64) -> Result<(), StepError> {
    let n = p.n_segments;
    let h = frac * p.dt / p.xi;
    for k in 0..=n {
        for a in 0..3 {
            ws.y[k][a] = x[k][a] + h * (ws.f[k][a] + ws.r[k][a]);
        }
    }
    let hs = frac * p.dt / p.spin_friction;
    for j in 0..n {
        ws.dphi[j] = hs * dot(&ws.tau[j], &d3(&q[j])) + frac * ws.sn[j];
    }
    project(p, ws, x, s)?;
    let mut worst: f64 = 0.0;
    let mut bad = 0;
    for j in 0..n {
        let mut t = [0.0; 3];
        for a in 0..3 {
            t[a] = (x[j + 1][a] - x[j][a]) / p.ds;
        }
        q[j] = spin(&transport(&q[j], &t), ws.dphi[j]);
        let dd = d3(&q[j]);
        let c = cross(&dd, &t);
        let r = dot(&c, &c).sqrt().max((dot(&dd, &t) - 1.0).abs());
        if !(r <= worst) {
            worst = r;
            bad = j;
        }
    }
    if !worst.is_finite() {
        return Err(StepError::NonFinite { step: s });
    }
    if worst > 1e-9 {
        return Err(StepError::Frame { step: s, segment: bad, residual: worst });
    }
    Ok(())
}

/// Substeps of the fallback (see `step`).
const SUBSTEPS: usize = 8;

/// One step from (x, q); returns the elastic energy at the start of the step and whether the fallback ran.
///
/// Fallback, as in `crate::bd`: a step whose projection has no nearby solution (a rare large Brownian kick)
/// is redone from its start as `SUBSTEPS` substeps with the step's Brownian force and spin noise held
/// constant and forces, torques and projection directions renewed at each substep; the random path is
/// unchanged and the step stays a consistent discretisation. The runs count these steps.
fn step(p: &RodParams, ws: &mut Workspace, x: &mut [V3], q: &mut [Quat], rng: &mut Stream, s: u64) -> Result<(f64, bool), StepError> {
    let n = p.n_segments;
    let e = forces(p, ws, x, q);
    if !e.is_finite() {
        return Err(StepError::NonFinite { step: s });
    }
    // Leimkuhler-Matthews: the Brownian force and spin noise of this step are the means of two draws
    let sig = (2.0 * p.kt * p.xi / p.dt).sqrt();
    let sig_s = (2.0 * p.kt * p.dt / p.spin_friction).sqrt();
    for k in 0..=n {
        for a in 0..3 {
            let z = if p.kt > 0.0 { rng.normal() } else { 0.0 };
            ws.r[k][a] = 0.5 * sig * (ws.prev_x[k][a] + z);
            ws.prev_x[k][a] = z;
        }
    }
    for j in 0..n {
        let z = if p.kt > 0.0 { rng.normal() } else { 0.0 };
        ws.sn[j] = 0.5 * sig_s * (ws.prev_s[j] + z);
        ws.prev_s[j] = z;
    }
    ws.x0.copy_from_slice(x);
    match advance(p, ws, x, q, 1.0, s) {
        Ok(()) => Ok((e, false)),
        Err(StepError::Constraint { .. }) => {
            // the projection leaves x and q untouched when it fails
            x.copy_from_slice(&ws.x0);
            for _ in 0..SUBSTEPS {
                forces(p, ws, x, q);
                advance(p, ws, x, q, 1.0 / SUBSTEPS as f64, s)?;
            }
            Ok((e, true))
        }
        Err(err) => Err(err),
    }
}

/// What one trajectory returns: records every `record_every` steps (positions, frames, energy at the
/// record), and the final state with the Leimkuhler-Matthews noise memory (for a continuation).
pub struct Run {
    pub positions: Vec<V3>,
    pub frames: Vec<Quat>,
    pub energy: Vec<f64>,
    pub last_x: Vec<V3>,
    pub last_q: Vec<Quat>,
    /// Steps redone by substeps (see `step`).
    pub fallbacks: u64,
}

/// `steps` steps of trajectory `traj` (its own stream of `seed`; `chunk` numbers the pieces of a
/// trajectory run in several calls) from (x, q), recording every `record_every` steps.
#[allow(clippy::too_many_arguments)]
pub fn run(p: &RodParams, mut x: Vec<V3>, mut q: Vec<Quat>, steps: u64, record_every: u64, seed: u64, traj: u64, chunk: u64)
           -> Result<Run, StepError> {
    let n = p.n_segments;
    let mut rng = Stream::new(seed, PURPOSE_RODBD + (chunk << 32), traj);
    let mut ws = Workspace::new(n);
    if p.kt > 0.0 {
        for k in 0..=n {
            ws.prev_x[k] = [rng.normal(), rng.normal(), rng.normal()];
        }
        for j in 0..n {
            ws.prev_s[j] = rng.normal();
        }
    }
    let nrec = (steps / record_every) as usize;
    let mut out = Run {
        positions: Vec::with_capacity(nrec * (n + 1)),
        frames: Vec::with_capacity(nrec * n),
        energy: Vec::with_capacity(nrec),
        last_x: Vec::new(),
        last_q: Vec::new(),
        fallbacks: 0,
    };
    for s in 1..=steps {
        if step(p, &mut ws, &mut x, &mut q, &mut rng, s)?.1 {
            out.fallbacks += 1;
        }
        if s % record_every == 0 {
            out.positions.extend_from_slice(&x);
            out.frames.extend_from_slice(&q);
            out.energy.push(elastic(p, &q, &mut ws.tau, &mut ws.f, &mut ws.de));
        }
    }
    out.last_x = x;
    out.last_q = q;
    Ok(out)
}

//! The explicit time step of the Brownian rod and the run loop.
//!
//! Nodes: the constrained bead-rod step in its Leimkuhler-Matthews form (Brownian displacements averaged
//! over consecutive steps, one force evaluation per step, projection onto |b_j| = ds along M C^T at the start
//! of the step by Newton on the tensions; `constraints`), with the anisotropic node mobility M, its Ito
//! drift kT div M, the elastic node forces of the rod and the Fixman pseudo-force (kT/2) ln det(C M C^T)
//! that makes the bond directions uniform a priori. Clamped nodes have M = 0.
//! Frames: carried by the minimal rotation of d3 onto the new bond (horizontal transport), then spun about
//! d3 by dt / Lambda (tau . d3) + sqrt(2 kT dt / Lambda) (z_n + z_{n+1}) / 2 (Lambda = lambda_3 ds). With
//! the a-priori measure uniform on bond directions x uniform on spins, which is Haar measure on the frames,
//! the stationary distribution is exp(-E/kT) on SO(3)^N to the scheme's O(dt^2) bias (tested). The
//! Debye-Hueckel node forces (`elec`), when on, are added to the elastic ones; E then includes their energy.
//! With RPY hydrodynamics (`RodParams::hydro`) the nodes move by the dense Ermak-McCammon step of `hydro`
//! (its own noise pairing and metric drift) instead of the local mobility; the frames and spins are as above.

use super::constraints::{add_metric, add_metric_local, project, Mobility, Scratch};
use super::hydro::HiRod;
use super::fast_trig::half_sin_cos_slices;
use super::{cross, d3, dot, elastic, elastic_d3, spin, spin_sc, transport, transport_from, Quat, RodParams, V3};
use crate::rng::Stream;

/// Why a run stopped (the step counts from 1).
#[derive(Debug)]
pub enum StepError {
    NonFinite { step: u64 },
    /// The Newton projection onto the bond lengths did not converge (relative residual of |b|^2).
    Constraint { step: u64, residual: f64 },
    /// A frame's d3 left its bond after the transport (|d3 - t|, t the unit bond; |d3 x t| and |d3.t - 1| in one).
    Frame { step: u64, segment: usize, residual: f64 },
}

pub(super) const PURPOSE_RODBD: u64 = 0x524F_4442;

pub(super) struct Workspace {
    pub(super) u: Vec<V3>,
    pub(super) f: Vec<V3>,
    pub(super) tau: Vec<V3>,
    pub(super) de: Vec<V3>,
    pub(super) y: Vec<V3>,
    pub(super) mob: Mobility,
    pub(super) sc: Scratch,
    pub(super) clamp_tau: [V3; 2],
    pub(super) prev_x: Vec<V3>,
    pub(super) prev_s: Vec<f64>,
    pub(super) dphi: Vec<f64>,
    pub(super) z: Vec<V3>,
    pub(super) sn: Vec<f64>,
    pub(super) x0: Vec<V3>,
    /// Force the rod exerts on each clamp (elastic + constraint) and the clamp torques, summed over the
    /// (sub)steps since the last record with their weights.
    pub(super) hand_f: [V3; 2],
    pub(super) hand_t: [V3; 2],
    pub(super) hand_w: f64,
    /// Scratch of the electrostatic forces (kT/nm, N + 1); `advance` also takes 2 N of its entries for the spins.
    pub(super) etmp: Vec<V3>,
    /// Both ends clamped at the distance N ds (see `taut`): the nodes are frozen and the metric is off.
    pub(super) taut: bool,
    /// RPY hydrodynamics of the nodes (`hydro`): the dense translational step replaces the local one.
    pub(super) hi: Option<HiRod>,
    /// The projection drift D of the local anisotropic mobility (`constraints::add_metric_local`; N + 1,
    /// zero unless the explicit step's metric is on).
    pub(super) pdrift: Vec<V3>,
    /// Length of the last (sub)step whose projection converged (0: none; `advance`'s tension predictor).
    pub(super) h_prev: f64,
    /// d3 of each frame at the last `forces_with` (N; `advance` reuses them while the frames are unchanged).
    pub(super) d3: Vec<V3>,
}

impl Workspace {
    pub(super) fn new(p: &RodParams) -> Self {
        let n = p.n_segments;
        let v3 = |m: usize| vec![[0.0; 3]; m];
        let s = |m: usize| vec![0.0; m];
        Workspace {
            u: v3(n), f: v3(n + 1), tau: v3(n), de: v3(n), y: v3(n + 1), mob: Mobility::new(p), sc: Scratch::new(n),
            clamp_tau: [[0.0; 3]; 2], prev_x: v3(n + 1), prev_s: s(n), dphi: s(n), z: v3(n + 1), sn: s(n), x0: v3(n + 1),
            hand_f: [[0.0; 3]; 2], hand_t: [[0.0; 3]; 2], hand_w: 0.0, etmp: v3(n + 1), taut: false,
            hi: p.hydro.map(|h| HiRod::new(p, h)), pdrift: v3(n + 1), h_prev: 0.0, d3: v3(n),
        }
    }
}

/// Forces (elastic + metric) and torques at (x, q) into ws, node tangents and frame directions ws.d3 updated;
/// returns the elastic energy.
/// The metric is `add_metric`'s pseudo-force (what the implicit step uses; the explicit step calls
/// `forces_with(.., true)`).
pub(super) fn forces(p: &RodParams, ws: &mut Workspace, x: &[V3], q: &[Quat]) -> f64 {
    forces_with(p, ws, x, q, false)
}

/// `forces`; with `local_drift` the metric is `add_metric_local` (the Fixman force through the bond
/// directions and the projection drift D into ws.pdrift, which `advance` applies): the explicit step.
fn forces_with(p: &RodParams, ws: &mut Workspace, x: &[V3], q: &[Quat], local_drift: bool) -> f64 {
    let n = p.n_segments;
    let e = elastic_d3(p, q, &mut ws.tau, &mut ws.f, &mut ws.de, &mut ws.clamp_tau, Some(&mut ws.d3));
    for j in 0..n {
        for a in 0..3 {
            ws.u[j][a] = x[j + 1][a] - x[j][a];
        }
    }
    ws.mob.update(&ws.u);
    if p.end_force != [0.0; 3] || p.end_torque != [0.0; 3] {
        // the torque turns frame N - 1; moving the nodes of its bond turns it too (the transport coupling of
        // `elastic`), hence the node-force pair
        let d = d3(&q[n - 1]);
        let fb = cross(&p.end_torque, &d);
        for a in 0..3 {
            ws.tau[n - 1][a] += p.end_torque[a];
            ws.f[n][a] += p.end_force[a] + fb[a] / p.ds;
            ws.f[n - 1][a] -= fb[a] / p.ds;
        }
    }
    if let Some(el) = &p.elec {
        el.add_forces(x, &mut ws.f, &mut ws.etmp);
    }
    if p.ring {
        // node N is node 0
        for a in 0..3 {
            ws.f[0][a] += ws.f[n][a];
        }
        ws.f[n] = ws.f[0];
    }
    if p.metric && p.kt > 0.0 && !ws.taut && ws.hi.is_none() {
        // with RPY the metric is a drift of the dense step (`hydro`)
        if local_drift {
            add_metric_local(&ws.mob, &mut ws.sc, &ws.u, p.kt, &mut ws.f, &mut ws.pdrift);
        } else {
            add_metric(&ws.mob, &mut ws.sc, &ws.u, p.kt, &mut ws.f);
        }
    }
    e
}

/// Start each projection from the previous one's multipliers (`constraints::Scratch::warm`).
const WARM_START: bool = true;

/// A fraction `frac` of a step with the forces in ws and the step's noise ws.z (nodes) / ws.sn (spins):
/// nodes moved by M (F dt + kT div M dt) + sqrt(2 kT dt) M^(1/2) z, projected onto the bonds, frames
/// transported and spun; the clamp loads of the (sub)step are added to the hand sums.
fn advance(p: &RodParams, ws: &mut Workspace, x: &mut [V3], q: &mut [Quat], frac: f64, s: u64) -> Result<(), StepError> {
    let n = p.n_segments;
    let h = frac * p.dt;
    let sig = frac * (2.0 * p.kt * p.dt).sqrt(); // a fraction frac of the full step's noise displacement
    // with RPY the nodes move in `hydro` (below); here the local mobility
    let local = if ws.hi.is_some() { 0 } else { n + 1 };
    if p.kt == 0.0 {
        // noise off: the drift, noise and projection-drift terms are exact zeros (kT = sig = 0, z = 0), whose sum
        // below leaves x + h M F to the bit
        for k in 0..local {
            let m = ws.mob.apply(k, &ws.f[k]);
            ws.y[k] = std::array::from_fn(|a| x[k][a] + h * m[a]);
        }
    }
    for k in 0..(if p.kt == 0.0 { 0 } else { local }) {
        let m = ws.mob.apply(k, &ws.f[k]);
        // M^(1/2) applied when drawn (`step`)
        let w = ws.z[k];
        let dv = ws.mob.ito_drift(k, &ws.u);
        let pd = &ws.pdrift[k];
        for a in 0..3 {
            ws.y[k][a] = x[k][a] + h * (m[a] + p.kt * (dv[a] - pd[a])) + sig * w[a];
        }
    }
    if p.ring {
        ws.y[n] = ws.y[0];
    }
    let hs = h / p.spin_friction;
    for j in 0..n {
        // ws.d3 of the frames q, which `forces_with` saw (the step's start or the substep's)
        ws.dphi[j] = hs * dot(&ws.tau[j], &ws.d3[j]) + frac * ws.sn[j];
    }
    if let Some(hi) = ws.hi.as_mut() {
        hi.advance(p, &ws.f, x, frac, &mut ws.sc.mu).map_err(|r| match r {
            Some(residual) => StepError::Constraint { step: s, residual },
            None => StepError::NonFinite { step: s },
        })?;
    } else {
        ws.sc.warm = if WARM_START && ws.h_prev > 0.0 { h / ws.h_prev } else { 0.0 };
        ws.h_prev = 0.0;
        project(&ws.mob, &mut ws.sc, &ws.u, &ws.y, p.ds, x).map_err(|r| {
            if r.is_finite() { StepError::Constraint { step: s, residual: r } } else { StepError::NonFinite { step: s } }
        })?;
        ws.h_prev = h;
    }
    // loads on the clamps: the rod's elastic force on the fixed node plus the bond tension (mu u / dt)
    let mu = &ws.sc.mu;
    if p.clamp[0].is_some() {
        for a in 0..3 {
            ws.hand_f[0][a] += frac * (ws.f[0][a] + mu[0] * ws.u[0][a] / h);
            ws.hand_t[0][a] += frac * ws.clamp_tau[0][a];
        }
    }
    if p.clamp[1].is_some() {
        for a in 0..3 {
            ws.hand_f[1][a] += frac * (ws.f[n][a] - mu[n - 1] * ws.u[n - 1][a] / h);
            ws.hand_t[1][a] += frac * ws.clamp_tau[1][a];
        }
    }
    ws.hand_w += frac;
    carry_frames_from(p, x, q, &ws.dphi, s, Some((&ws.d3, ws.etmp.as_flattened_mut())))
}

/// Carries each frame onto its new bond by the minimal rotation, spins it by dphi, and checks that d3 lies
/// along the bond (both integrators end their step here): a non-finite or broken frame stops the run.
pub(super) fn carry_frames(p: &RodParams, x: &[V3], q: &mut [Quat], dphi: &[f64], s: u64) -> Result<(), StepError> {
    carry_frames_from(p, x, q, dphi, s, None)
}

/// `carry_frames` with the frames' d3 (`d3` of q on entry) and scratch (2 N) given or not.
#[inline(always)]
fn carry_frames_from(p: &RodParams, x: &[V3], q: &mut [Quat], dphi: &[f64], s: u64, d3s: Option<(&[V3], &mut [f64])>)
                     -> Result<(), StepError> {
    // the squared residual |d3 - t|^2 = |d3 x t|^2 + (d3.t - 1)^2 (unit d3) against 1e-18 (|d3 - b/ds| < 1e-9),
    // with the bond direction t of the transport, collected as a flag (no loop-carried max); only a failed check
    // looks for the worst segment (second pass over the new frames)
    let inv_ds = 1.0 / p.ds;
    let residual2 = |j: usize, q: &[Quat], t: &V3| {
        let dd = d3(&q[j]);
        let r: V3 = std::array::from_fn(|a| dd[a] - t[a]);
        dot(&r, &r)
    };
    let bond = |j: usize| -> V3 { std::array::from_fn(|a| (x[j + 1][a] - x[j][a]) * inv_ds) };
    // two passes, the transports (no library calls) and then the spins with the check: the same operations as
    // spin(transport(..)) in one; the explicit step (d3s given, with scratch for two columns) takes sin and cos of
    // the half angles from `fast_trig` in a loop of their own, the implicit steps the library's in `spin`
    let n = p.n_segments;
    let mut fail = false;
    match d3s {
        Some((d, scratch)) => {
            for j in 0..n {
                q[j] = transport_from(&q[j], &d[j], &bond(j));
            }
            let (sn, rest) = scratch.split_at_mut(n);
            let cs = &mut rest[..n];
            half_sin_cos_slices(dphi, sn, cs);
            for j in 0..n {
                q[j] = spin_sc(&q[j], sn[j], cs[j]);
                fail |= !(residual2(j, q, &bond(j)) <= 1e-18);
            }
        }
        None => {
            for j in 0..n {
                q[j] = transport(&q[j], &bond(j));
            }
            for j in 0..n {
                q[j] = spin(&q[j], dphi[j]);
                fail |= !(residual2(j, q, &bond(j)) <= 1e-18);
            }
        }
    }
    if !fail {
        return Ok(());
    }
    let mut worst: f64 = 0.0;
    let mut bad = 0;
    for j in 0..p.n_segments {
        let r2 = residual2(j, q, &bond(j));
        if r2 > worst || r2.is_nan() {
            worst = r2;
            bad = j;
            if worst.is_nan() {
                break;
            }
        }
    }
    if !worst.is_finite() {
        return Err(StepError::NonFinite { step: s });
    }
    Err(StepError::Frame { step: s, segment: bad, residual: worst.sqrt() })
}

/// Substeps of the fallback (see `step`).
pub(super) const SUBSTEPS: usize = 8;

/// One step from (x, q); returns the elastic energy at the start of the step and whether the fallback ran.
///
/// Fallback, as in `crate::bd`: a step whose projection has no nearby solution (a rare large Brownian kick)
/// is redone from its start as `SUBSTEPS` substeps with the step's Brownian force and spin noise held
/// constant and forces, torques and projection directions renewed at each substep; the random path is
/// unchanged and the step stays a consistent discretisation. The runs count these steps.
fn step(p: &RodParams, ws: &mut Workspace, x: &mut [V3], q: &mut [Quat], rng: &mut Stream, s: u64) -> Result<(f64, bool), StepError> {
    let n = p.n_segments;
    let e = forces_with(p, ws, x, q, true);
    if !e.is_finite() {
        return Err(StepError::NonFinite { step: s });
    }
    // Leimkuhler-Matthews: the Brownian displacement and spin noise of this step are the means of two draws
    let sig_s = (2.0 * p.kt * p.dt / p.spin_friction).sqrt();
    if let Some(hi) = ws.hi.as_mut() {
        // this step's node draws; `hydro` pairs them with the factor B of this step (module doc)
        if p.kt > 0.0 {
            hi.z.iter_mut().for_each(|z| *z = rng.normal());
        }
    }
    // noise off: no draws, and ws.z, ws.sn stay zero (as the loops below would leave them)
    let local = if ws.hi.is_some() || p.kt == 0.0 { 0 } else { n + 1 };
    for k in 0..local {
        // each draw enters this step and the next, both times with M^(1/2) of this step (the node tangents
        // of x_n, set by `forces_with`), as the RPY path pairs them (`hydro`): a factor of x_n times the
        // previous step's draw, which moved x_n, would add the drift (kT/2) sum_l (d_l B) B_l
        let z = [rng.normal(), rng.normal(), rng.normal()];
        let v = ws.mob.apply_sqrt(k, &z);
        for a in 0..3 {
            ws.z[k][a] = 0.5 * (ws.prev_x[k][a] + v[a]);
            ws.prev_x[k][a] = v[a];
        }
    }
    for j in 0..(if p.kt > 0.0 { n } else { 0 }) {
        let z = rng.normal();
        ws.sn[j] = 0.5 * sig_s * (ws.prev_s[j] + z);
        ws.prev_s[j] = z;
    }
    ws.x0.copy_from_slice(x);
    let r = match advance(p, ws, x, q, 1.0, s) {
        Ok(()) => Ok((e, false)),
        Err(StepError::Constraint { .. }) => {
            // the projection leaves x and q untouched when it fails
            x.copy_from_slice(&ws.x0);
            for _ in 0..SUBSTEPS {
                forces_with(p, ws, x, q, true);
                advance(p, ws, x, q, 1.0 / SUBSTEPS as f64, s)?;
            }
            Ok((e, true))
        }
        Err(err) => Err(err),
    };
    if let Some(hi) = ws.hi.as_mut() {
        hi.commit();
    }
    r
}

/// Relative slack below which a rod clamped at both ends counts as taut (fully stretched).
const TAUT_TOL: f64 = 1e-12;

/// Whether the clamped ends of x lie at the contour length N ds (to `TAUT_TOL`). Then every bond is parallel
/// to the end-to-end vector and the nodes have no freedom left: the constraint manifold is the single straight
/// configuration (in positions). There the Gram matrix C M C^T is singular (uniform tension moves no node:
/// its rows sum to zero), so the projection's Newton matrix and ln det of the Fixman metric are singular
/// (the run used to stop with a non-finite state at step 1). The exact dynamics of that state keeps the nodes
/// where they are and lets the frames spin about their common d3: `run` freezes every node (M = 0) and drops
/// the metric, whose configuration-dependence is void when nothing moves. The bond tension is then
/// undetermined (any uniform tension balances), and the clamp forces report the elastic part only.
fn taut(p: &RodParams, x: &[V3]) -> bool {
    let n = p.n_segments;
    if p.ring || p.clamp[0].is_none() || p.clamp[1].is_none() {
        return false;
    }
    let r = [x[n][0] - x[0][0], x[n][1] - x[0][1], x[n][2] - x[0][2]];
    dot(&r, &r).sqrt() >= n as f64 * p.ds * (1.0 - TAUT_TOL)
}

/// What one trajectory returns: records every `record_every` steps (positions, frames, energy at the
/// record), and the final state with the Leimkuhler-Matthews noise memory (for a continuation).
pub struct Run {
    pub positions: Vec<V3>,
    pub frames: Vec<Quat>,
    pub energy: Vec<f64>,
    /// Electrostatic energy (pN nm) at each record (empty without electrostatics).
    pub elec_energy: Vec<f64>,
    pub last_x: Vec<V3>,
    pub last_q: Vec<Quat>,
    /// Steps redone by substeps (see `step`).
    pub fallbacks: u64,
    /// RPY square-root applications (each (sub)step draw, retries and the first draw included) whose Lanczos
    /// iteration missed its tolerance and used the Cholesky factor.
    pub noise_fallbacks: u64,
    /// Per record: the mean over the steps since the previous record of the force (pN) and torque (pN nm)
    /// the rod exerts on each clamp [start, end] (zero for a free end).
    pub hand_force: Vec<[V3; 2]>,
    pub hand_torque: Vec<[V3; 2]>,
}

impl Run {
    /// Append a record: the state, its elastic (and electrostatic) energy, and the time means of the clamp loads
    /// accumulated since the previous record (weights `ws.hand_w`: steps or step fractions), which it resets.
    pub(super) fn record(&mut self, p: &RodParams, ws: &mut Workspace, x: &[V3], q: &[Quat]) {
        self.positions.extend_from_slice(x);
        self.frames.extend_from_slice(q);
        self.energy.push(elastic(p, q, &mut ws.tau, &mut ws.f, &mut ws.de, &mut ws.clamp_tau));
        if let Some(el) = &p.elec {
            // ws.y is free between steps
            self.elec_energy.push(el.add_forces(x, &mut ws.y, &mut ws.etmp));
        }
        let w = if ws.hand_w > 0.0 { 1.0 / ws.hand_w } else { 0.0 };
        self.hand_force.push(ws.hand_f.map(|v| v.map(|c| c * w)));
        self.hand_torque.push(ws.hand_t.map(|v| v.map(|c| c * w)));
        ws.hand_f = [[0.0; 3]; 2];
        ws.hand_t = [[0.0; 3]; 2];
        ws.hand_w = 0.0;
    }
}

/// `steps` steps of trajectory `traj` (its own stream of `seed`; `chunk` numbers the pieces of a
/// trajectory run in several calls) from (x, q), recording every `record_every` steps.
#[allow(clippy::too_many_arguments)]
pub fn run(p: &RodParams, x: Vec<V3>, q: Vec<Quat>, steps: u64, record_every: u64, seed: u64, traj: u64, chunk: u64)
           -> Result<Run, StepError> {
    run_with(p, x, q, steps, record_every, seed, traj, chunk, step)
}

/// The run loop of `run` with another step function (the implicit integrator, `super::implicit`).
#[allow(clippy::too_many_arguments)]
pub(super) fn run_with<S>(p: &RodParams, mut x: Vec<V3>, mut q: Vec<Quat>, steps: u64, record_every: u64, seed: u64, traj: u64,
                          chunk: u64, mut step: S) -> Result<Run, StepError>
where
    S: FnMut(&RodParams, &mut Workspace, &mut [V3], &mut [Quat], &mut Stream, u64) -> Result<(f64, bool), StepError>,
{
    let n = p.n_segments;
    let mut rng = Stream::new(seed, PURPOSE_RODBD + (chunk << 32), traj);
    let mut ws = Workspace::new(p);
    if taut(p, &x) {
        ws.taut = true;
        ws.hi = None;
        ws.mob.free.iter_mut().for_each(|f| *f = false);
    }
    if p.kt > 0.0 {
        if let Some(hi) = ws.hi.as_mut() {
            hi.z0.iter_mut().for_each(|z| *z = rng.normal());
        }
        if ws.hi.is_none() {
            // the first draw with M^(1/2) of the start (see `step`)
            for j in 0..n {
                ws.u[j] = std::array::from_fn(|a| x[j + 1][a] - x[j][a]);
            }
            ws.mob.update(&ws.u);
        }
        for k in 0..(if ws.hi.is_some() { 0 } else { n + 1 }) {
            let z = [rng.normal(), rng.normal(), rng.normal()];
            ws.prev_x[k] = ws.mob.apply_sqrt(k, &z);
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
        elec_energy: Vec::with_capacity(if p.elec.is_some() { nrec } else { 0 }),
        last_x: Vec::new(),
        last_q: Vec::new(),
        fallbacks: 0,
        noise_fallbacks: 0,
        hand_force: Vec::with_capacity(nrec),
        hand_torque: Vec::with_capacity(nrec),
    };
    for s in 1..=steps {
        if step(p, &mut ws, &mut x, &mut q, &mut rng, s)?.1 {
            out.fallbacks += 1;
        }
        if s % record_every == 0 {
            out.record(p, &mut ws, &x, &q);
        }
    }
    out.last_x = x;
    out.last_q = q;
    out.noise_fallbacks = ws.hi.as_ref().map_or(0, |h| h.noise_fallbacks());
    Ok(out)
}

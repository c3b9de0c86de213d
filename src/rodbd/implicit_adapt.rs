//! Error-controlled noise-off relaxation (kT = 0) with the implicit midpoint step of `implicit` (issue 12).
//!
//! The midpoint rule does not damp the stiff modes: its factor per step (1 + z/2)/(1 - z/2), z = -h k / xi,
//! tends to -1, so a step far above the explicit limit reflects a stiff mode instead of relaxing it, and a
//! fixed large step keeps the fast modes' energy through the transient (docs/rod_bd.md, `implicit_path`).
//! Here the step size follows a local error estimate by step doubling (Hairer, Norsett & Wanner, Solving ODEs
//! I, II.4): each trial step h is taken once whole and once as two halves from the same start; for a step of
//! order p the halves' local error is about |y_h - y_{h/2,h/2}| / (2^p - 1). The constrained step converges at
//! first order (the bond rows and the constraint force at the start of the step: measured node errors against
//! the explicit path 6e-4 / 3e-4 / 1e-4 nm at 1 / 0.5 / 0.25 x the limit, a free 16 x 3.4 nm rod, 172 ns), so
//! p = 1 (`ORDER`), although the midpoint part is of order 2. A reflected stiff mode of amplitude a gives
//! y_h ~ -a and y_{h/2,h/2} ~ +a (factors -1 and (-1)^2), so the estimate is ~ 2a and the step is rejected
//! until the mode has relaxed (a below the tolerance): h stays small in the transient and grows with the
//! slowest modes still moving (about in proportion to t for a rod's spectrum). The halves are kept (the more
//! accurate result; no local extrapolation 2 y_{h/2,h/2} - y_h, whose factor 3 for a stiff mode is unstable).
//! Controller: err = max over nodes and segments of the estimate over atol + rtol |change of the step| (nodes
//! in nm; frames as 2 ds |q_h - q_{h/2,h/2}| in nm, ~ the rotation angle times ds); accept if err <= 1;
//! h_new = h min(FAC_MAX, max(FAC_MIN, SAFETY err^(-1/(p + 1)))), not above h after a rejection.
//! A trial whose solve fails (the iteration and Newton do not converge, a non-finite state or a frame off its
//! bond) counts as a rejection with h / 4. Records land on the requested times: a step is shortened to end
//! on the next one (the controller's own proposal is kept for the step after).

use super::implicit::{solve, Implicit};
use super::implicit_newton::Newton;
use super::integrator::{forces, Run, StepError, Workspace};
use super::{Quat, RodParams, V3};

/// Order p of the step in the estimate (|whole - halves| / (2^p - 1)) and the controller (err^(-1/(p + 1))).
const ORDER: i32 = 1;
/// Step-size controller bounds and safety factor (Hairer & Wanner's usual choices).
const FAC_MIN: f64 = 0.2;
const FAC_MAX: f64 = 4.0;
const SAFETY: f64 = 0.9;
const RICH: f64 = ((1 << ORDER) - 1) as f64;
/// Step-size cut after a failed solve.
const FAIL_CUT: f64 = 0.25;

/// Tolerances and step bounds of the adaptive relaxation (ns, nm).
#[derive(Clone, Debug)]
pub struct AdaptParams {
    /// Absolute local error per step, nm (nodes; frames as rotation angle x ds).
    pub atol_nm: f64,
    /// Local error relative to the node's (frame's) change over the step.
    pub rtol: f64,
    /// First trial step, ns.
    pub h0: f64,
    /// Largest step, ns (f64::INFINITY: none).
    pub h_max: f64,
    /// Smallest step, ns: a rejection below it stops the run (the failed solve's own error, else
    /// `StepError::Constraint` with the last error estimate as its residual).
    pub h_min: f64,
    /// Largest number of trial steps (accepted + rejected).
    pub max_trials: u64,
}

/// An adaptive run: the records (at the requested times) and the controller's counts.
pub struct AdaptRun {
    pub run: Run,
    pub accepted: u64,
    pub rejected: u64,
    /// Rejections because a solve failed (included in `rejected`).
    pub failed: u64,
    /// Smallest and largest accepted step, ns (a step cut short to end on a record time counts as taken).
    pub h_min: f64,
    pub h_max: f64,
}

/// A trial of length h from (x, q) (forces renewed; x, q are the start on entry and the result on success).
fn trial(p: &RodParams, ws: &mut Workspace, im: &mut Implicit, nw: &mut Newton, x: &mut [V3], q: &mut [Quat], h: f64, s: u64)
         -> Result<(), StepError> {
    let e = forces(p, ws, x, q);
    if !e.is_finite() {
        return Err(StepError::NonFinite { step: s });
    }
    solve(p, ws, im, nw, x, q, h / p.dt, s)?;
    if !(x.iter().all(|v| v.iter().all(|c| c.is_finite())) && q.iter().all(|v| v.iter().all(|c| c.is_finite()))) {
        return Err(StepError::NonFinite { step: s });
    }
    Ok(())
}

/// The scaled error of the full step (xf, qf) against the halves (xh, qh) from the start (x0, q0).
#[allow(clippy::too_many_arguments)]
fn scaled_error(p: &RodParams, ap: &AdaptParams, free: &[bool], x0: &[V3], q0: &[Quat], xf: &[V3], qf: &[Quat],
                xh: &[V3], qh: &[Quat]) -> f64 {
    let norm = |a: &[f64], b: &[f64], sign: f64| a.iter().zip(b).map(|(u, v)| (u - sign * v).powi(2)).sum::<f64>().sqrt();
    let mut err: f64 = 0.0;
    for k in 0..x0.len() {
        if free[k] {
            err = err.max(norm(&xf[k], &xh[k], 1.0) / RICH / (ap.atol_nm + ap.rtol * norm(&xh[k], &x0[k], 1.0)));
        }
    }
    let sgn = |a: &Quat, b: &Quat| if a.iter().zip(b).map(|(u, v)| u * v).sum::<f64>() < 0.0 { -1.0 } else { 1.0 };
    for j in 0..q0.len() {
        let e = 2.0 * p.ds * norm(&qf[j], &qh[j], sgn(&qf[j], &qh[j])) / RICH;
        err = err.max(e / (ap.atol_nm + ap.rtol * 2.0 * p.ds * norm(&qh[j], &q0[j], sgn(&qh[j], &q0[j]))));
    }
    if err.is_nan() { f64::INFINITY } else { err }
}

/// Both ends clamped at the distance N ds to `TAUT_TOL`: `integrator::taut` (private there), the same test.
fn taut(p: &RodParams, x: &[V3]) -> bool {
    const TAUT_TOL: f64 = 1e-12;
    let n = p.n_segments;
    let r: V3 = std::array::from_fn(|c| x[n][c] - x[0][c]);
    p.clamp[0].is_some() && p.clamp[1].is_some() && r.iter().map(|v| v * v).sum::<f64>().sqrt() >= n as f64 * p.ds * (1.0 - TAUT_TOL)
}

/// The noise-off relaxation of (x, q) (p.kt = 0; open rods, local drag) with the step-doubling controller,
/// recording at `times` (ns from the start, increasing). p.dt only scales the fraction passed to the
/// implicit step (any positive value).
pub fn relax(p: &RodParams, mut x: Vec<V3>, mut q: Vec<Quat>, times: &[f64], ap: &AdaptParams) -> Result<AdaptRun, StepError> {
    assert!(p.kt == 0.0 && !p.ring && p.hydro.is_none(), "the adaptive relaxation is noise-off, open and free-draining");
    let n = p.n_segments;
    let (mut ws, mut im, mut nw) = (Workspace::new(p), Implicit::new(p), Newton::new(p));
    if taut(p, &x) {
        // as `integrator::run_with`: every node frozen (the constraint manifold is one point), the frames spin
        ws.taut = true;
        ws.mob.free.iter_mut().for_each(|f| *f = false);
    }
    let free = ws.mob.free.clone();
    let mut out = Run { positions: Vec::with_capacity(times.len() * (n + 1)), frames: Vec::with_capacity(times.len() * n),
                        energy: Vec::with_capacity(times.len()), elec_energy: Vec::new(), last_x: Vec::new(), last_q: Vec::new(),
                        fallbacks: 0, noise_fallbacks: 0, hand_force: Vec::new(), hand_torque: Vec::new() };
    let (mut acc, mut rej, mut failed, mut hmin, mut hmax) = (0u64, 0u64, 0u64, f64::INFINITY, 0.0f64);
    let (mut t, mut h, mut fac_cap) = (0.0f64, ap.h0.min(ap.h_max), FAC_MAX);
    let (mut xf, mut qf) = (x.clone(), q.clone());
    let (mut xh, mut qh) = (x.clone(), q.clone());
    for &tr in times {
        while t < tr {
            if acc + rej >= ap.max_trials {
                return Err(StepError::Constraint { step: acc + rej, residual: f64::NAN });
            }
            let s = acc + rej + 1;
            // land on the record (a remainder below 1e-9 of the step joins it)
            let clipped = t + h * (1.0 + 1e-9) >= tr;
            let hs = if clipped { tr - t } else { h };
            let hand = (ws.hand_f, ws.hand_t, ws.hand_w);
            xf.copy_from_slice(&x);
            qf.copy_from_slice(&q);
            let full = trial(p, &mut ws, &mut im, &mut nw, &mut xf, &mut qf, hs, s);
            (ws.hand_f, ws.hand_t, ws.hand_w) = hand;
            xh.copy_from_slice(&x);
            qh.copy_from_slice(&q);
            let halves = full.and_then(|()| {
                trial(p, &mut ws, &mut im, &mut nw, &mut xh, &mut qh, 0.5 * hs, s)?;
                trial(p, &mut ws, &mut im, &mut nw, &mut xh, &mut qh, 0.5 * hs, s)
            });
            let err = match halves {
                Ok(()) => scaled_error(p, ap, &free, &x, &q, &xf, &qf, &xh, &qh),
                Err(_) => {
                    failed += 1;
                    f64::INFINITY
                }
            };
            if err <= 1.0 {
                acc += 1;
                t = if clipped { tr } else { t + hs };
                x.copy_from_slice(&xh);
                q.copy_from_slice(&qh);
                hmin = hmin.min(hs);
                hmax = hmax.max(hs);
                let fac = (SAFETY * err.powf(-1.0 / (ORDER + 1) as f64)).clamp(FAC_MIN, fac_cap);
                h = if clipped { (hs * fac).max(h) } else { hs * fac }.min(ap.h_max);
                fac_cap = FAC_MAX;
            } else {
                rej += 1;
                (ws.hand_f, ws.hand_t, ws.hand_w) = hand;
                let fac = if err.is_finite() { (SAFETY * err.powf(-1.0 / (ORDER + 1) as f64)).clamp(FAC_MIN, 1.0) }
                          else { FAIL_CUT };
                h = hs * fac;
                fac_cap = 1.0;
                if h < ap.h_min {
                    return Err(match halves {
                        Err(e) => e,
                        Ok(()) => StepError::Constraint { step: s, residual: err },
                    });
                }
            }
        }
        // the clamp loads' time mean over the record interval: each half step weighted by its length
        out.record(p, &mut ws, &x, &q);
    }
    out.last_x = x;
    out.last_q = q;
    Ok(AdaptRun { run: out, accepted: acc, rejected: rej, failed, h_min: hmin, h_max: hmax })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against a second path: the fixed implicit step at 0.05 x the explicit limit (`implicit::run`, 2000 steps)
    /// of a jittered free rod (anisotropic bending and drag, twist; E 120 -> 0.45 pN nm), noise off. The adaptive
    /// run (atol 1e-3 nm) lands on the records (t = 10 lim, 100 lim) and agrees there to 1e-3 nm (measured
    /// 4e-5) in 32 steps; a first trial of 10 x the limit is rejected (the reflected stiff modes) and ends at
    /// the same state.
    #[test]
    fn adaptive_relaxation_matches_small_fixed_implicit_steps() {
        let n = 10;
        let mut p = RodParams { n_segments: n, ds: 3.4, k: [150.0, 260.0, 290.0], kappa0: vec![[0.0; 3]; n - 1], kt: 0.0,
                                xi_par: 2.0, xi_perp: 3.0, spin_friction: 4.0, dt: 1.0, metric: true, clamp: [None, None],
                                ring: false, end_force: [0.0; 3], end_torque: [0.0; 3], elec: None, hydro: None };
        let lim = p.stability_limit();
        let (q, x) = crate::rodbd::tests::jittered_rod(n, p.ds, [0.15, -0.1, 0.6]);
        p.dt = 0.05 * lim;
        let fixed = super::super::implicit::run(&p, x.clone(), q.clone(), 2000, 20, 1, 0, 0, 0).expect("fixed run");
        let times = [10.0 * lim, 100.0 * lim];
        for h0 in [0.1 * lim, 10.0 * lim] {
            let ap = AdaptParams { atol_nm: 1e-3, rtol: 0.0, h0, h_max: f64::INFINITY, h_min: 1e-9 * lim, max_trials: 10_000 };
            let a = relax(&p, x.clone(), q.clone(), &times, &ap).expect("adaptive run");
            assert_eq!(a.run.energy.len(), 2);
            assert!(a.accepted < 200 && (h0 < lim || a.rejected > 0), "h0 {h0}: {} accepted, {} rejected", a.accepted, a.rejected);
            for (r, rec) in [(0usize, 9usize), (1, 99)] {
                let (pa, pf) = (&a.run.positions[r * (n + 1)..], &fixed.positions[rec * (n + 1)..]);
                let worst = (0..=n).map(|k| (0..3).map(|c| (pa[k][c] - pf[k][c]).abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
                assert!(worst < 1e-3, "h0 {h0}, record {r}: nodes differ by {worst:e} nm");
            }
            assert!(a.run.energy[1] < 0.1 * a.run.energy[0], "the rod relaxes: {:?}", a.run.energy);
        }
    }
}

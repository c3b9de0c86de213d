//! The four Brownian dynamics runs of one trajectory, each a step loop with its own observer: equilibrium
//! records, first passage to a reaction radius, and the two stages of forward flux sampling.
//!
//! Every run draws from streams keyed by (seed, purpose, trajectory index) only, so a trajectory gives the
//! same result in any batch and at any thread count.

use std::ops::ControlFlow;

use super::integrator::{sub, Integrator};
use super::observe::{com, drive, end_distance, max_bond_error, mean_cos, BridgeTest, Observer};
use super::{BdParams, StepError};
use crate::chain::{dot, Bending};
use crate::rng::Stream;

const PURPOSE_BD: u64 = 20;
const PURPOSE_INIT: u64 = 21;
const PURPOSE_BRIDGE: u64 = 22;
const PURPOSE_FFS: u64 = 30;

/// An equilibrium configuration of the phantom chain (exact growth), with |R| > min_r, from the
/// trajectory's own initial-configuration stream.
pub fn equilibrium_configuration(n: usize, b: f64, bending: Bending, seed: u64, index: u64, min_r: f64) -> Vec<[f64; 3]> {
    let sampler = crate::chain::JointSampler::new(bending);
    let mut rng = Stream::new(seed, PURPOSE_INIT, index);
    loop {
        let mut f = crate::chain::Frame::z();
        let mut x = vec![[0.0; 3]; n + 1];
        x[1] = [0.0, 0.0, b];
        sampler.grow(&mut rng, &mut f, n.saturating_sub(1), |j, _, t| {
            for a in 0..3 {
                x[j + 2][a] = x[j + 1][a] + b * t[a];
            }
        });
        if end_distance(&x) > min_r {
            return x;
        }
    }
}

/// The full state of the discrete dynamics: positions and the integrator's noise memory (a trajectory
/// restarted from it continues exactly as it would have).
pub struct State {
    pub positions: Vec<[f64; 3]>,
    pub noise: Vec<[f64; 3]>,
}

impl State {
    fn of(x: &[[f64; 3]], it: &Integrator) -> State {
        State { positions: x.to_vec(), noise: it.noise_state() }
    }
}

/// What an equilibrium run recorded (every `record_every` steps).
pub struct EquilibriumTrace {
    pub r: Vec<f64>,
    pub mean_cos: Vec<f64>,
    pub com: Vec<[f64; 3]>,
    /// all recorded positions, record-major, when asked for
    pub positions: Vec<[f64; 3]>,
    pub max_bond_error: f64,
    pub last: Vec<[f64; 3]>,
    pub fallbacks: u64,
    /// Lanczos noise: steps that fell back to Cholesky, and the iterations used (Ermak-McCammon only)
    pub noise_fallbacks: u64,
    pub lanczos_iterations: u64,
}

struct Recorder {
    every: u64,
    b: f64,
    keep_positions: bool,
    trace: EquilibriumTrace,
}

impl Observer for Recorder {
    fn observe(&mut self, s: u64, x: &[[f64; 3]], _: &Integrator) -> ControlFlow<()> {
        if s % self.every == 0 {
            let t = &mut self.trace;
            t.r.push(end_distance(x));
            t.mean_cos.push(mean_cos(x));
            t.com.push(com(x));
            t.max_bond_error = t.max_bond_error.max(max_bond_error(x, self.b));
            if self.keep_positions {
                t.positions.extend_from_slice(x);
            }
        }
        ControlFlow::Continue(())
    }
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
    let trace = EquilibriumTrace { r: Vec::with_capacity(nrec), mean_cos: Vec::with_capacity(nrec),
        com: Vec::with_capacity(nrec), positions: Vec::new(), max_bond_error: 0.0, last: Vec::new(), fallbacks: 0,
        noise_fallbacks: 0, lanczos_iterations: 0 };
    let mut rec = Recorder { every: record_every, b, keep_positions, trace };
    drive(&mut it, &mut x, &mut rng, steps, &mut rec)?;
    let mut out = rec.trace;
    out.max_bond_error = out.max_bond_error.max(max_bond_error(&x, b));
    out.fallbacks = it.fallbacks;
    (out.noise_fallbacks, out.lanczos_iterations) = it.noise_diagnostics();
    out.last = x;
    Ok(out)
}

/// The first-passage time of one trajectory.
pub struct FirstPassage {
    /// steps until |R| <= a (or the bridge test fired), or max_steps when censored
    pub steps: u64,
    pub censored: bool,
    pub max_bond_error: f64,
    pub fallbacks: u64,
}

struct Closure {
    a2: f64,
    b: f64,
    bridge: Option<BridgeTest>,
    r_prev: f64,
    err: f64,
}

impl Observer for Closure {
    fn observe(&mut self, s: u64, x: &[[f64; 3]], _: &Integrator) -> ControlFlow<()> {
        let e = sub(&x[x.len() - 1], &x[0]);
        let r2 = dot(&e, &e);
        if r2 <= self.a2 {
            self.err = self.err.max(max_bond_error(x, self.b));
            return ControlFlow::Break(());
        }
        if let Some(test) = &mut self.bridge {
            let r = r2.sqrt();
            if test.crossed(x, self.r_prev, r) {
                self.err = self.err.max(max_bond_error(x, self.b));
                return ControlFlow::Break(());
            }
            self.r_prev = r;
        }
        if s % 4096 == 0 {
            self.err = self.err.max(max_bond_error(x, self.b));
        }
        ControlFlow::Continue(())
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
#[allow(clippy::too_many_arguments)]
pub fn run_first_passage(p: BdParams, x0: Vec<[f64; 3]>, a_reac: f64, max_steps: u64, seed: u64, traj: u64,
                         bridge: bool) -> Result<FirstPassage, StepError> {
    let b = p.b;
    let test = BridgeTest::new(&p, a_reac, Stream::new(seed, PURPOSE_BRIDGE, traj));
    let mut it = Integrator::new(p);
    let mut rng = Stream::new(seed, PURPOSE_BD, traj);
    let mut x = x0;
    let mut obs = Closure { a2: a_reac * a_reac, b, bridge: bridge.then_some(test), r_prev: end_distance(&x), err: 0.0 };
    let out = match drive(&mut it, &mut x, &mut rng, max_steps, &mut obs)? {
        Some(s) => FirstPassage { steps: s, censored: false, max_bond_error: obs.err, fallbacks: it.fallbacks },
        None => FirstPassage { steps: max_steps, censored: true, max_bond_error: obs.err.max(max_bond_error(&x, b)),
                               fallbacks: it.fallbacks },
    };
    Ok(out)
}

/// Forward flux sampling, stage 0, of one trajectory.
pub struct FluxRun {
    /// crossings of lambda_0 from above
    pub crossings: u64,
    /// the states just after the first `keep` crossings
    pub states: Vec<State>,
    pub fallbacks: u64,
}

struct FluxCounter {
    lambda0: f64,
    keep: usize,
    above: bool,
    crossings: u64,
    states: Vec<State>,
}

impl Observer for FluxCounter {
    fn observe(&mut self, _: u64, x: &[[f64; 3]], it: &Integrator) -> ControlFlow<()> {
        let now_above = end_distance(x) > self.lambda0;
        if self.above && !now_above {
            self.crossings += 1;
            if self.states.len() < self.keep {
                self.states.push(State::of(x, it));
            }
        }
        self.above = now_above;
        ControlFlow::Continue(())
    }
}

/// Forward flux sampling, stage 0: an equilibrium run of `steps` from x0, recording every crossing of
/// R = lambda0 from above (R > lambda0 before the step, R <= lambda0 after) and the state (positions and
/// the integrator's noise memory) just after it (at most `keep` of them).
pub fn ffs_flux(p: BdParams, x0: Vec<[f64; 3]>, lambda0: f64, steps: u64, keep: usize, seed: u64, traj: u64)
                -> Result<FluxRun, StepError> {
    let mut it = Integrator::new(p);
    let mut rng = Stream::new(seed, PURPOSE_FFS, traj);
    let mut x = x0;
    let mut obs = FluxCounter { lambda0, keep, above: end_distance(&x) > lambda0, crossings: 0, states: Vec::new() };
    drive(&mut it, &mut x, &mut rng, steps, &mut obs)?;
    Ok(FluxRun { crossings: obs.crossings, states: obs.states, fallbacks: it.fallbacks })
}

/// How a forward-flux trial ended; `code` is the number the Python layer sees.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrialOutcome {
    /// R > r_fail: back in the open state
    Failed,
    /// R <= r_success: the next interface was reached
    Succeeded,
    /// neither within max_steps
    TimedOut,
}

impl TrialOutcome {
    pub const fn code(self) -> u8 {
        match self {
            TrialOutcome::Failed => 0,
            TrialOutcome::Succeeded => 1,
            TrialOutcome::TimedOut => 2,
        }
    }
}

/// One forward-flux trial: how it ended, after how many steps, and the state there.
pub struct Trial {
    pub outcome: TrialOutcome,
    pub steps: u64,
    pub end: State,
    pub fallbacks: u64,
}

struct TrialJudge {
    r_success: f64,
    r_fail: f64,
    bridge: Option<BridgeTest>,
    r_prev: f64,
    outcome: TrialOutcome,
}

impl Observer for TrialJudge {
    fn observe(&mut self, _: u64, x: &[[f64; 3]], _: &Integrator) -> ControlFlow<()> {
        let r = end_distance(x);
        let hit = r <= self.r_success || self.bridge.as_mut().is_some_and(|t| t.crossed(x, self.r_prev, r));
        self.r_prev = r;
        if hit {
            self.outcome = TrialOutcome::Succeeded;
            return ControlFlow::Break(());
        }
        if r > self.r_fail {
            self.outcome = TrialOutcome::Failed;
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    }
}

/// Forward flux sampling, one trial: from the state x0 run until R <= r_success, R > r_fail or max_steps.
/// `bridge` applies the Brownian-bridge crossing test of `run_first_passage` to r_success (used for the
/// last interface, the reaction radius, so that FFS and brute force estimate the same quantity).
/// The noise memory must travel with the positions: with the Leimkuhler-Matthews scheme consecutive
/// increments share a draw, and dropping it at an interface biases the crossing probabilities.
#[allow(clippy::too_many_arguments)]
pub fn ffs_trial(p: BdParams, x0: State, r_success: f64, r_fail: f64, max_steps: u64, seed: u64, stage: u64, trial: u64,
                 bridge: bool) -> Result<Trial, StepError> {
    let test = BridgeTest::new(&p, r_success, Stream::new(seed, PURPOSE_BRIDGE + (stage << 16), trial));
    let mut it = Integrator::new(p);
    it.set_noise_state(&x0.noise);
    let mut rng = Stream::new(seed, PURPOSE_FFS + 1 + stage, trial);
    let mut x = x0.positions;
    let mut obs = TrialJudge { r_success, r_fail, bridge: bridge.then_some(test), r_prev: end_distance(&x),
                               outcome: TrialOutcome::TimedOut };
    let steps = drive(&mut it, &mut x, &mut rng, max_steps, &mut obs)?.unwrap_or(max_steps);
    let end = State::of(&x, &it);
    Ok(Trial { outcome: obs.outcome, steps, end, fallbacks: it.fallbacks })
}

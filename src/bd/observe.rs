//! What a run measures: end-to-end distance, bond errors, joint cosines, centre of mass, the constrained
//! end-to-end variance of one step and the Brownian-bridge closure test; and the observer that drives the
//! step loops of the runs.

use std::ops::ControlFlow;

use super::integrator::{sub, thomas, Integrator};
use super::{BdParams, Scheme, StepError};
use crate::chain::dot;
use crate::rng::Stream;

/// Something that looks at the chain after every step and may end the run there.
pub trait Observer {
    /// Called after step `s` (from 1) with the new positions; `Break` ends the run at this step.
    fn observe(&mut self, s: u64, x: &[[f64; 3]], it: &Integrator) -> ControlFlow<()>;
}

/// Up to `steps` steps of the integrator from x, each followed by the observer; the step at which the
/// observer ended the run, or None when all `steps` ran.
pub fn drive(it: &mut Integrator, x: &mut [[f64; 3]], rng: &mut Stream, steps: u64, obs: &mut impl Observer)
             -> Result<Option<u64>, StepError> {
    for s in 1..=steps {
        it.step(x, rng, s)?;
        if obs.observe(s, x, it).is_break() {
            return Ok(Some(s));
        }
    }
    Ok(None)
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

/// Buffers of `EndToEndVariance::of` (bonds, their lengths, joint cosines and the tridiagonal solves).
#[derive(Default)]
pub struct EndToEndVariance {
    u: Vec<[f64; 3]>,
    len: Vec<f64>,
    c: Vec<f64>,
    lo: Vec<f64>,
    up: Vec<f64>,
    di: Vec<f64>,
    tmp: Vec<f64>,
    z0: Vec<f64>,
    z1: Vec<f64>,
}

impl EndToEndVariance {
    /// Variance (nm^2) of the end-to-end vector's component along the unit vector `n` accumulated by the
    /// constrained Brownian motion in a time `dt` from configuration x:
    ///
    ///     var = (2 kT dt / xi) (v^T v - (C v)^T (C C^T)^-1 (C v)),
    ///
    /// with v = n at the last bead and -n at the first, C the bond-constraint gradient (rows -u_i at bead i,
    /// +u_i at bead i+1), C C^T = b^2 G and G = tridiag(-c_i, 2, -c_i). C v has only two non-zero entries,
    /// u_0.n and u_{N-1}.n, so two tridiagonal solves give the three elements of G^-1 that are needed. The
    /// rigid end bonds make this smaller than the free-bead value 2 (2 kT dt / xi).
    pub fn of(&mut self, x: &[[f64; 3]], n: &[f64; 3], kt: f64, xi: f64, dt: f64) -> f64 {
        let nb = x.len() - 1;
        let scale = 2.0 * kt * dt / xi;
        if nb < 2 {
            // a dimer's end-to-end length is fixed: only rotation remains
            let u = sub(&x[1], &x[0]);
            let w = dot(&u, n);
            return scale * (2.0 - 2.0 * w * w / dot(&u, &u));
        }
        let w = self;
        w.u.clear();
        w.u.extend((0..nb).map(|i| sub(&x[i + 1], &x[i])));
        w.len.clear();
        w.len.extend(w.u.iter().map(|v| dot(v, v).sqrt()));
        let (u, len) = (&w.u, &w.len);
        w.c.clear();
        w.c.extend((0..nb - 1).map(|i| dot(&u[i], &u[i + 1]) / (len[i] * len[i + 1])));
        let c = &w.c;
        w.lo.clear();
        w.lo.extend((0..nb).map(|i| if i > 0 { -c[i - 1] } else { 0.0 }));
        w.up.clear();
        w.up.extend((0..nb).map(|i| if i + 1 < nb { -c[i] } else { 0.0 }));
        for v in [&mut w.di, &mut w.tmp, &mut w.z0, &mut w.z1] {
            v.clear();
            v.resize(nb, 0.0);
        }
        w.di.fill(2.0);
        w.z0[0] = 1.0;
        thomas(&w.lo, &w.di, &w.up, &mut w.z0, &mut w.tmp);
        w.z1[nb - 1] = 1.0;
        thomas(&w.lo, &w.di, &w.up, &mut w.z1, &mut w.tmp);
        // unit bonds: (C v)_i / b with b -> |u_i|
        let w0 = dot(&u[0], n) / len[0];
        let w1 = dot(&u[nb - 1], n) / len[nb - 1];
        let quad = w0 * w0 * w.z0[0] + 2.0 * w0 * w1 * w.z0[nb - 1] + w1 * w1 * w.z1[nb - 1];
        scale * (2.0 - quad).max(0.0)
    }
}

/// `EndToEndVariance::of` with fresh buffers.
#[cfg(test)]
pub fn end_to_end_variance(x: &[[f64; 3]], n: &[f64; 3], kt: f64, xi: f64, dt: f64) -> f64 {
    EndToEndVariance::default().of(x, n, kt, xi, dt)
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

/// The Brownian-bridge closure test between two sampled steps, with its own random stream (so that the
/// dynamics' random numbers are unchanged).
pub struct BridgeTest {
    a: f64,
    kt: f64,
    xi: f64,
    dt: f64,
    // the largest variance the bridge can use (v^T P v <= v^T v = 2): a cheap bound that skips the exact
    // variance on almost every step
    var_max: f64,
    rng: Stream,
    var: EndToEndVariance,
    // with a configuration-dependent mobility the variance is the dense one of `hi`
    dense: Option<BdParams>,
}

impl BridgeTest {
    pub fn new(p: &BdParams, a: f64, rng: Stream) -> Self {
        let hydro = p.scheme == Scheme::ErmakMcCammon;
        // v^T M_S v <= v^T M v <= 2 (M_self + |M_pair|) <= 4 M_self for RPY
        let var_max = if hydro { 8.0 * p.kt * p.dt * p.hydro.mobility.self_mobility() } else { 4.0 * p.kt * p.dt / p.xi };
        BridgeTest { a, kt: p.kt, xi: p.xi, dt: p.dt, var_max, rng, var: EndToEndVariance::default(),
                     dense: hydro.then_some(*p) }
    }

    /// Whether the path from |R| = r_prev to |R| = r (both above a; x the configuration after the step)
    /// is declared to have crossed a in between.
    pub fn crossed(&mut self, x: &[[f64; 3]], r_prev: f64, r: f64) -> bool {
        let a = self.a;
        if r_prev <= a || r <= a || 2.0 * (r_prev - a) * (r - a) >= 40.0 * self.var_max {
            return false;
        }
        let e = sub(&x[x.len() - 1], &x[0]);
        let nh = [e[0] / r, e[1] / r, e[2] / r];
        let var = match &self.dense {
            Some(p) => super::hi::end_to_end_variance(p, x, &nh),
            None => self.var.of(x, &nh, self.kt, self.xi, self.dt),
        };
        self.rng.uniform() < bridge_hit_probability(r_prev, r, a, var)
    }
}

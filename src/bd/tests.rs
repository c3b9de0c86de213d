//! Tests of the bead-rod integrator and its observables.

use super::integrator::{forces, sub, Integrator, Workspace};
use super::observe::{end_to_end_variance, max_bond_error};
use super::{BdParams, Scheme};
use crate::chain::{dot, Bending, Law};
use crate::rng::Stream;

fn params(metric: bool) -> BdParams {
    BdParams { n_segments: 6, b: 10.0, bending: Bending { law: Law::Quadratic, g: 4.82 }, kt: 4.1, xi: 20.0, dt: 1.0, metric, scheme: Scheme::Midpoint, elec: None,
              hydro: super::Hydro::free_draining(20.0), ev: None }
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
        let e = |y: &[[f64; 3]]| bend_energy(y, &p) + if metric { metric_energy(y, p.kt) } else { 0.0 };
        crate::fd::assert_minus_gradient(&x, ws.forces(), e, 0..=6, 1e-6, 1e-6);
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

#[test]
fn trials_end_as_their_observer_says() {
    use super::{ffs_trial, run_first_passage, State, TrialOutcome};
    let x: Vec<[f64; 3]> = (0..=6).map(|i| [0.0, 0.0, i as f64 * 10.0]).collect();
    let start = || State { positions: x.clone(), noise: vec![[0.0; 3]; 7] };
    let r0 = 60.0;
    // a success radius above R succeeds at the first step, a failure radius below R fails there, and with
    // neither in reach the trial times out after max_steps
    let t = ffs_trial(params(true), start(), r0 + 10.0, r0 + 20.0, 50, 1, 0, 0, false).unwrap();
    assert_eq!((t.outcome, t.steps), (TrialOutcome::Succeeded, 1));
    let t = ffs_trial(params(true), start(), 1.0, 1.0, 50, 1, 0, 0, false).unwrap();
    assert_eq!((t.outcome, t.steps), (TrialOutcome::Failed, 1));
    let t = ffs_trial(params(true), start(), 1.0, 1e3, 5, 1, 0, 0, false).unwrap();
    assert_eq!((t.outcome, t.steps, t.end.positions.len()), (TrialOutcome::TimedOut, 5, 7));
    assert_eq!([TrialOutcome::Failed.code(), TrialOutcome::Succeeded.code(), TrialOutcome::TimedOut.code()], [0, 1, 2]);
    let f = run_first_passage(params(true), x.clone(), r0 + 1.0, 10, 1, 0, true).unwrap();
    assert!(!f.censored && f.steps == 1);
    let f = run_first_passage(params(true), x.clone(), 1.0, 10, 1, 0, true).unwrap();
    assert!(f.censored && f.steps == 10 && f.max_bond_error < 1e-11);
}

//! Tests of the implicit step's tiers (`implicit`, `implicit_newton`) far above the explicit limit.

use super::implicit::{advance, Implicit};
use super::implicit_newton::{self, Newton};
use super::integrator::{forces, Workspace};
use super::{dot, RodParams, V3};
use crate::rng::Stream;

/// Far above the explicit limit (3000 x; the lac loop's 1-bp rod, bent, clamped, metric on) a converging
/// step's first increment can exceed ds: the fixed-point iteration must still take it (its divergence bound
/// `DIVERGED_DS`, once 1 ds, sent such steps to Newton) and end where Newton ends (the same midpoint
/// equations by a second algorithm): nodes within 1e-5 ds, frames within 1e-5, every bond |b| = ds.
#[test]
fn fixed_point_takes_steps_whose_first_increment_exceeds_ds_and_ends_where_newton_does() {
    let n = 40;
    // the lac loop's rod at 1 bp (298 K, anisotropic drag)
    let mut p = RodParams { n_segments: n, ds: 0.34, k: [205.8, 205.8, 308.7], kappa0: vec![[0.0, 0.0, 1.76]; n - 1],
                            kt: 4.116, xi_par: 0.946, xi_perp: 1.321, spin_friction: 6.15, dt: 0.0, metric: true,
                            clamp: [None, None], ring: false, end_force: [0.0; 3], end_torque: [0.0; 3], elec: None,
                            hydro: None };
    p.dt = 3000.0 * p.stability_limit();
    // bent (a straight rod between fixed ends is taut: no lateral step satisfies the bonds)
    let (q, x) = crate::rodbd::tests::jittered_rod(n, p.ds, [0.15, -0.1, 0.6]);
    p.clamp = [Some(q[0]), Some(q[n - 1])];
    let mut rng = Stream::new(3, 4, 0);
    let sig_s = (2.0 * p.kt * p.dt / p.spin_friction).sqrt();
    let mut large = 0;
    for trial in 0..8 {
        let mut ws = Workspace::new(&p);
        let mut out = Vec::new();
        let noise: (Vec<V3>, Vec<f64>) = ((0..=n).map(|_| [rng.normal(), rng.normal(), rng.normal()]).collect(),
                                          (0..n).map(|_| sig_s * rng.normal()).collect());
        for newton in [false, true] {
            let (mut xs, mut qs) = (x.clone(), q.clone());
            forces(&p, &mut ws, &xs, &qs);
            ws.z.copy_from_slice(&noise.0);
            ws.sn.copy_from_slice(&noise.1);
            if newton {
                let mut nw = Newton::new(&p);
                implicit_newton::advance(&p, &mut ws, &mut nw, &mut xs, &mut qs, 1.0, 1).expect("Newton converges");
            } else {
                let mut im = Implicit::new(&p);
                let r = advance(&p, &mut ws, &mut im, &mut xs, &mut qs, 1.0, 1);
                assert!(r.is_ok(), "trial {trial}: {r:?} after {} iterations, first change {} ds", im.iterations, im.first_change);
                large += (im.first_change > 1.0) as usize;
            }
            for j in 0..n {
                let b: V3 = std::array::from_fn(|c| xs[j + 1][c] - xs[j][c]);
                assert!(((dot(&b, &b) - p.ds * p.ds) / (p.ds * p.ds)).abs() < 1e-11, "trial {trial}, bond {j}");
            }
            out.push((xs, qs));
        }
        let worst = |a: &[f64], b: &[f64]| a.iter().zip(b).fold(0.0, |w: f64, (u, v)| w.max((u - v).abs()));
        let dx = (0..=n).map(|k| worst(&out[0].0[k], &out[1].0[k])).fold(0.0, f64::max);
        let dq = (0..n).map(|j| worst(&out[0].1[j], &out[1].1[j])).fold(0.0, f64::max);
        assert!(dx < 1e-5 * p.ds && dq < 1e-5, "trial {trial}: nodes differ by {dx:e} nm, frames by {dq:e}");
    }
    assert!(large >= 2, "only {large} of 8 steps had a first increment above ds");
}

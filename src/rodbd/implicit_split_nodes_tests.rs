//! Tests of `implicit_split_nodes` (the split step's node solve).

use super::*;
use crate::rodbd::implicit_mid::{step_metric_force, MidRows};
use crate::rodbd::implicit_newton::{NB, W};
use crate::rng::Stream;

/// The jittered anisotropic test rod (`tests::jittered_case`) with the metric on, the noise of one step drawn.
fn case(clamped: bool) -> (RodParams, Vec<Quat>, Vec<V3>, Workspace) {
    let (mut p, q, x, mut ws) = crate::rodbd::tests::jittered_case(clamped);
    p.metric = true;
    crate::rodbd::integrator::forces(&p, &mut ws, &x, &q);
    let mut rng = Stream::new(17, 4, 0);
    for k in 0..=p.n_segments {
        ws.z[k] = [rng.normal(), rng.normal(), rng.normal()];
    }
    (p, q, x, ws)
}

/// `case` with a prepared Newton of `rows` and an iterate away from zero: node increments ~0.03 nm (zero on
/// fixed nodes) and multipliers ~0.5 (the same draws in every test).
fn prepared_iterate(clamped: bool, rows: MidRows) -> (RodParams, Vec<Quat>, Workspace, Newton, Vec<V3>, Vec<f64>) {
    let (p, q, _x, mut ws) = case(clamped);
    let n = p.n_segments;
    let mut nw = Newton::new(&p);
    nw.set_rows(rows);
    prepare(&p, &mut ws, &mut nw, &q, 1.0, true);
    let mut rng = Stream::new(9, 1, 0);
    let mut dx = vec![[0.0; 3]; n + 1];
    for k in (0..=n).filter(|&k| ws.mob.free[k]) {
        dx[k] = [0.03 * rng.normal(), 0.03 * rng.normal(), 0.03 * rng.normal()];
    }
    let mu = (0..n).map(|_| 0.5 * rng.normal()).collect();
    (p, q, ws, nw, dx, mu)
}

/// The node block's B (`take_b`, 4-blocks) and the step-metric force on it (`step_metric_force4`, with its
/// row-wise selected inversion) equal mode 11's (`Newton::assemble` with the spins frozen and
/// `implicit_mid::step_metric_force` on the 5-block bordered matrix, whose frozen spin block is triangular)
/// at an iterate away from zero, free and clamped rods.
#[test]
fn node_block_metric_force_equals_the_five_block_one() {
    for clamped in [false, true] {
        let (p, q, ws, mut nw, dx, mu) = prepared_iterate(clamped, MidRows::Split);
        let n = p.n_segments;
        (nw.dx, nw.mu) = (dx, mu);
        let mut nd = Nodes::new(n);
        nd.fd_b = true;
        nd.take_b(&p, &ws, &mut nw, &q, p.dt);
        nw.assemble(&p, &ws, &q, p.dt);
        let free = ws.mob.free.clone();
        let (mut w5, mut z5) = (nw.jel.clone(), nw.jel.clone());
        let mut f5 = vec![[0.0; 3]; n + 1];
        step_metric_force(&p, &nw.jel, &free, &ws.u, &nw.dx, &nw.mu, &mut w5, &mut z5, &mut f5, false).expect("factorisable");
        let mut f4 = vec![[0.0; 3]; n + 1];
        step_metric_force4(&p, &nd.jel, &free, &ws.u, &nw.dx, &nw.mu, &mut nd.w, &mut nd.z, &mut f4).expect("factorisable");
        let scale = f5.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(scale > 1e-3, "a nonzero force ({scale:e} pN)");
        for k in 0..=n {
            for c in 0..3 {
                assert!((f4[k][c] - f5[k][c]).abs() < 1e-10 * scale, "clamped {clamped}, node {k}: {:?} vs {:?}", f4[k], f5[k]);
            }
        }
        // and B itself: the node block of mode 11's
        let m5 = NB * (n + 1);
        for i in (0..m5).filter(|i| i % NB < 3) {
            for j in (i.saturating_sub(W)..=(i + W).min(m5 - 1)).filter(|j| j % NB < 3 && (i / NB).abs_diff(j / NB) <= 2) {
                let (i4, j4) = (4 * (i / NB) + i % NB, 4 * (j / NB) + j % NB);
                assert_eq!(nd.jel[at4(i4, j4)], nw.jel[crate::rodbd::implicit_newton::at(i, j)], "B ({i}, {j})");
            }
        }
    }
}

/// One node part, thermal, far above the explicit limit: the cheap solve with tight tolerances (`Tol::tight`)
/// ends where the reference solve (every matrix, B and force renewed at every iterate, tolerances 1e-9 ds) does,
/// to 1e-9 nm and rad, free and clamped anisotropic rods; with the run's (`Tol::run`) within the held force's
/// bound `CONTRACTION_MAX * at` ds; mode 11's iteration of the same equations lands within its own error (its
/// spin rows and B held from its fifth iterate: < 1e-5 nm here), and the step moves the nodes by > 1e-2 nm.
#[test]
fn cheap_node_solve_equals_the_reference_solve() {
    for clamped in [false, true] {
        let (p, q, x, _) = case(clamped);
        let n = p.n_segments;
        let mut out = Vec::new();
        let cases = [(MidRows::SplitFast, Some(Tol::tight())), (MidRows::SplitFast, Some(Tol::reference())), (MidRows::Split, None),
                     (MidRows::SplitFast, Some(Tol::run()))];
        for (rows, tol) in cases {
            let (_, _, _, mut w) = case(clamped);
            let (mut xs, mut qs) = (x.clone(), q.clone());
            let mut nw = Newton::new(&p);
            nw.set_rows(rows);
            let r = match tol {
                Some(t) => {
                    let mut nd = Nodes::new(n);
                    nd.tol = t;
                    let r = advance(&p, &mut w, &mut nw, &mut nd, &mut xs, &mut qs, 1.0, 1);
                    assert!(nd.metrics > 0 && nd.jacobians > 1, "the force and B renewed");
                    r
                }
                None => crate::rodbd::implicit_newton::advance(&p, &mut w, &mut nw, &mut xs, &mut qs, 1.0, 1),
            };
            r.expect("the node part converges");
            for j in 0..n {
                let b: V3 = std::array::from_fn(|c| xs[j + 1][c] - xs[j][c]);
                assert!(((dot(&b, &b) - p.ds * p.ds) / (p.ds * p.ds)).abs() < 1e-11, "bond {j}");
            }
            out.push((xs, qs, w.hand_f));
        }
        let dxs = |a: usize, b: usize| (0..=n).flat_map(|k| (0..3).map(move |c| (k, c))).fold(0.0f64, |w, (k, c)| w.max((out[a].0[k][c] - out[b].0[k][c]).abs()));
        let dqs = |a: usize, b: usize| (0..n).flat_map(|j| (0..4).map(move |c| (j, c))).fold(0.0f64, |w, (j, c)| w.max((out[a].1[j][c] - out[b].1[j][c]).abs()));
        let moved = (0..=n).flat_map(|k| (0..3).map(move |c| (k, c))).fold(0.0f64, |w, (k, c)| w.max((out[1].0[k][c] - x[k][c]).abs()));
        assert!(moved > 1e-2, "the step moves the nodes ({moved:e} nm)");
        assert!(dxs(0, 1) < 1e-9 && dqs(0, 1) < 1e-9, "clamped {clamped}: cheap vs reference {:e} nm, {:e}", dxs(0, 1), dqs(0, 1));
        assert!(dxs(2, 1) < 1e-5 && dqs(2, 1) < 1e-5, "clamped {clamped}: mode 11 vs reference {:e} nm, {:e}", dxs(2, 1), dqs(2, 1));
        // the frames turn with their bonds: a node error e moves them by ~e / ds rad
        let bound = CONTRACTION_MAX * Tol::run().at * p.ds + 1e-9;
        assert!(dxs(3, 1) < bound && dqs(3, 1) < bound / p.ds, "clamped {clamped}: run vs reference {:e} nm, {:e} (bound {bound:e} nm)", dxs(3, 1), dqs(3, 1));
        eprintln!("clamped {clamped}: run vs reference {:e} nm, {:e}; tight {:e} nm", dxs(3, 1), dqs(3, 1), dxs(0, 1));
        if clamped {
            let dh = (0..2).flat_map(|e| (0..3).map(move |c| (e, c))).fold(0.0f64, |w, (e, c)| w.max((out[0].2[e][c] - out[1].2[e][c]).abs()));
            let scale = out[1].2.iter().flatten().fold(0.0f64, |w, v| w.max(v.abs()));
            assert!(dh < 1e-7 * scale, "clamp loads differ by {dh:e} of {scale:e} pN");
        }
    }
}

/// The continuation (`continuation`, the node parts that fail from zero) ends at the root that Newton finds
/// from zero where both converge, to 1e-8 nm and rad (`Tol::tight`: measured 4e-9 clamped), free and
/// clamped rods.
#[test]
fn continuation_reaches_the_direct_root() {
    for clamped in [false, true] {
        let (p, q, x, _) = case(clamped);
        let n = p.n_segments;
        let mut out = Vec::new();
        for cont in [false, true] {
            let (_, _, _, mut w) = case(clamped);
            let (mut xs, mut qs) = (x.clone(), q.clone());
            let mut nw = Newton::new(&p);
            nw.set_rows(MidRows::SplitFast);
            let mut nd = Nodes::new(n);
            nd.tol = Tol::tight();
            if cont {
                prepare(&p, &mut w, &mut nw, &q, 1.0, true);
                continuation(&p, &mut w, &mut nw, &mut nd, &q, p.dt, true, 1).expect("the continuation converges");
                finish(&p, &mut w, &nw, &mut xs, &mut qs, 1.0, 1).expect("finite frames");
                assert_eq!(nd.solves, CONTINUATION_STAGES as u64, "one solve per stage");
            } else {
                advance(&p, &mut w, &mut nw, &mut nd, &mut xs, &mut qs, 1.0, 1).expect("the node part converges");
                assert_eq!((nd.solves, nd.continuations), (1, 0), "solved from zero");
            }
            out.push((xs, qs));
        }
        let dx = (0..=n).flat_map(|k| (0..3).map(move |c| (k, c))).fold(0.0f64, |w, (k, c)| w.max((out[0].0[k][c] - out[1].0[k][c]).abs()));
        let dq = (0..n).flat_map(|j| (0..4).map(move |c| (j, c))).fold(0.0f64, |w, (j, c)| w.max((out[0].1[j][c] - out[1].1[j][c]).abs()));
        assert!(dx < 1e-8 && dq < 1e-8, "clamped {clamped}: {dx:e} nm, {dq:e}");
    }
}

/// The exact B (`implicit_split_hess`) equals the coloured forward differences (`fd_b`) to their accuracy
/// (step 1e-7 ds; measured 2e-8 of the largest entry, bound 1e-6), free and clamped rods, at an iterate
/// away from zero.
#[test]
fn exact_b_equals_the_finite_difference_b() {
    for clamped in [false, true] {
        let (p, q, ws, mut nw, dx, _) = prepared_iterate(clamped, MidRows::SplitFast);
        let n = p.n_segments;
        nw.dx = dx;
        let mut nd = Nodes::new(n);
        nd.take_b(&p, &ws, &mut nw, &q, p.dt);
        let exact = nd.jel.clone();
        nd.fd_b = true;
        nd.take_b(&p, &ws, &mut nw, &q, p.dt);
        let scale = exact.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let worst = exact.iter().zip(&nd.jel).fold(0.0f64, |a, (u, v)| a.max((u - v).abs()));
        assert!(worst < 1e-6 * scale && worst > 0.0, "clamped {clamped}: {worst:e} of {scale:e}");
    }
}

/// The residual taken with B (`residual(.., true)`: the node forces from `Hess::g`) equals the one from
/// `Chord::eval`'s forces to rounding (1e-12 of the largest force term), and its B equals `take_b`'s at the same
/// iterate, free and clamped rods at an iterate away from zero.
#[test]
fn residual_with_b_equals_the_chord_residual() {
    for clamped in [false, true] {
        let (p, q, ws, mut nw, dx, mu) = prepared_iterate(clamped, MidRows::SplitFast);
        let n = p.n_segments;
        let mut nd = Nodes::new(n);
        (nd.tdx, nd.tmu) = (dx, mu);
        let (n0, b0) = nd.residual(&p, &ws, &mut nw, &q, p.dt, false);
        let (r0, f0) = (nd.res.clone(), nw.fm.clone());
        let (n1, b1) = nd.residual(&p, &ws, &mut nw, &q, p.dt, true);
        let scale = f0.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(scale > 1.0, "nonzero forces ({scale:e} pN)");
        for k in 0..=n {
            for c in 0..3 {
                assert!((nw.fm[k][c] - f0[k][c]).abs() < 1e-12 * scale, "clamped {clamped}, node {k}: {:?} vs {:?}", nw.fm[k], f0[k]);
            }
        }
        let rs = r0.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(r0.iter().zip(&nd.res).all(|(a, b)| (a - b).abs() < 1e-12 * rs.max(p.dt * scale)), "clamped {clamped}: residuals");
        assert!((n0 - n1).abs() < 1e-10 * n0 && b0 == b1, "clamped {clamped}: norms {n0:e} vs {n1:e}, bonds {b0:e} vs {b1:e}");
        let trial_b = nd.jel.clone();
        nw.dx.copy_from_slice(&nd.tdx);
        nd.take_b(&p, &ws, &mut nw, &q, p.dt);
        assert_eq!(trial_b, nd.jel, "clamped {clamped}: B at the trial iterate");
    }
}

/// The cost of B, exact and by finite differences, on a 76-segment jittered rod (timing only: `cargo test
/// --release b_cost -- --ignored --nocapture`).
#[test]
#[ignore]
fn b_cost() {
    let n = 76;
    let mut p = crate::rodbd::tests::anisotropic_params(n);
    p.ds = 0.34;
    let (q, x) = crate::rodbd::tests::jittered_rod(n, p.ds, [0.05, -0.04, 0.06]);
    let mut ws = Workspace::new(&p);
    crate::rodbd::integrator::forces(&p, &mut ws, &x, &q);
    let mut nw = Newton::new(&p);
    nw.set_rows(MidRows::SplitFast);
    prepare(&p, &mut ws, &mut nw, &q, 1.0, false);
    let mut nd = Nodes::new(n);
    // min over 20 trials of 200 repetitions (the machine is shared)
    let best = |f: &mut dyn FnMut()| {
        (0..20).map(|_| {
            let t = std::time::Instant::now();
            for _ in 0..200 {
                f();
            }
            t.elapsed().as_secs_f64() * 1e6 / 200.0
        }).fold(f64::INFINITY, f64::min)
    };
    for fd in [false, true] {
        nd.fd_b = fd;
        let us = best(&mut || nd.take_b(&p, &ws, &mut nw, &q, p.dt));
        eprintln!("B (fd {fd}): {us:.1} us");
    }
    let us = best(&mut || nd.hess.eval(&p, &q, &ws.u, &nw.dx));
    eprintln!("Hess::eval alone: {us:.1} us");
    // B's assembly: take_b against eval alone, interleaved (min over 40 rounds each)
    nd.fd_b = false;
    let (mut tb, mut te) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..40 {
        let t = std::time::Instant::now();
        for _ in 0..100 {
            nd.take_b(&p, &ws, &mut nw, &q, p.dt);
        }
        tb = tb.min(t.elapsed().as_secs_f64() * 1e4);
        let t = std::time::Instant::now();
        for _ in 0..100 {
            nd.hess.eval(&p, &q, &ws.u, &nw.dx);
        }
        te = te.min(t.elapsed().as_secs_f64() * 1e4);
    }
    eprintln!("B's assembly (interleaved): {:.1} us (take_b {tb:.1}, eval {te:.1})", tb - te);
    let time = |name: &str, f: &mut dyn FnMut()| eprintln!("{name}: {:.1} us", best(f));
    time("factor", &mut || nd.factor(&p, &ws, &nw).expect("factorisable"));
    time("metric", &mut || nd.take_metric(&p, &ws, &nw).expect("factorisable"));
    time("residual", &mut || {
        nd.residual(&p, &ws, &mut nw, &q, p.dt, false);
    });
    time("band_solve", &mut || band_solve4(&nd.lu, nd.m, &mut nd.del));
    let (m, mut w) = (nd.m, nd.jel.clone());
    bordered(&p, &ws.mob.free, &ws.u, &nw.dx, &nw.mu, &mut w, false);
    let mut lu = w.clone();
    time("band_lu4", &mut || {
        lu.copy_from_slice(&w);
        band_lu4(&mut lu, m).expect("factorisable");
    });
    let (mut z, mut zt) = (w.clone(), w.clone());
    time("band_inverse4", &mut || band_inverse4(&lu, m, &mut z, &mut zt));
}

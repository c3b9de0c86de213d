//! Unit tests of the rod kernel: quaternion algebra, the analytic torques against finite differences, and a
//! short run that keeps the constraints and repeats with the same seed.

use super::*;

fn params() -> RodParams {
    RodParams { n_segments: 5, ds: 1.0, k: [150.0, 400.0, 250.0], kappa0: vec![[0.2, -0.1, 0.8]; 4], kt: 4.1, xi: 3.0,
                spin_friction: 18.0, dt: 1e-4, metric: true }
}

fn qexp(v: &V3) -> Quat {
    let t = dot(v, v).sqrt();
    let s = if t > 1e-12 { (0.5 * t).sin() / t } else { 0.5 };
    [(0.5 * t).cos(), s * v[0], s * v[1], s * v[2]]
}

fn rod(p: &RodParams) -> (Vec<V3>, Vec<Quat>) {
    let mut q = vec![qnormalize(&[0.9, 0.1, -0.3, 0.2])];
    for j in 1..p.n_segments {
        let jit = [0.3 * (j as f64).sin(), -0.2 * (j as f64 * 1.7).cos(), 0.4];
        q.push(qmul(&q[j - 1], &qexp(&jit)));
    }
    let mut x = vec![[0.0; 3]];
    for j in 0..p.n_segments {
        let t = d3(&q[j]);
        x.push([x[j][0] + p.ds * t[0], x[j][1] + p.ds * t[1], x[j][2] + p.ds * t[2]]);
    }
    (x, q)
}

#[test]
fn log_inverts_exp() {
    let v = [0.3, -1.1, 2.0];
    let w = qlog(&qexp(&v));
    for a in 0..3 {
        assert!((w[a] - v[a]).abs() < 1e-12);
    }
}

#[test]
fn torques_match_finite_differences() {
    let p = params();
    let (_, q) = rod(&p);
    let n = p.n_segments;
    let (mut tau, mut f, mut de) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n + 1], vec![[0.0; 3]; n]);
    elastic(&p, &q, &mut tau, &mut f, &mut de);
    let h = 1e-6;
    for j in 0..n {
        for a in 0..3 {
            let mut e = [0.0; 3];
            e[a] = h;
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[j] = qmul(&qexp(&e), &q[j]);
            e[a] = -h;
            qm[j] = qmul(&qexp(&e), &q[j]);
            let (mut t2, mut f2, mut d2) = (tau.clone(), f.clone(), de.clone());
            let ep = elastic(&p, &qp, &mut t2, &mut f2, &mut d2);
            let em = elastic(&p, &qm, &mut t2, &mut f2, &mut d2);
            let fd = -(ep - em) / (2.0 * h);
            assert!((fd - tau[j][a]).abs() < 1e-6 * (1.0 + fd.abs()), "segment {j} axis {a}: {fd} vs {}", tau[j][a]);
        }
    }
}

#[test]
fn run_keeps_constraints_and_repeats() {
    let p = params();
    let (x, q) = rod(&p);
    let a = run(&p, x.clone(), q.clone(), 200, 50, 9, 3, 0).unwrap();
    let b = run(&p, x, q, 200, 50, 9, 3, 0).unwrap();
    assert_eq!(a.energy, b.energy);
    for j in 0..p.n_segments {
        let t = d3(&a.last_q[j]);
        for c in 0..3 {
            assert!(((a.last_x[j + 1][c] - a.last_x[j][c]) / p.ds - t[c]).abs() < 1e-9);
        }
    }
}

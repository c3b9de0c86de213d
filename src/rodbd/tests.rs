//! Unit tests of the rod kernel: quaternion algebra, the analytic torques against finite differences, and a
//! short run that keeps the constraints and repeats with the same seed.

use super::*;

fn params() -> RodParams {
    RodParams { n_segments: 5, ds: 1.0, k: [150.0, 400.0, 250.0], kappa0: vec![[0.2, -0.1, 0.8]; 4], kt: 4.1, xi_par: 2.0,
                xi_perp: 3.0, spin_friction: 18.0, dt: 1e-4, metric: true, clamp: [None, None], ring: false,
                end_force: [0.0; 3], end_torque: [0.0; 3], elec: None, hydro: None }
}

/// The implicit steps' test rod of n segments: anisotropic bending (A1 != A2 != C), intrinsic bend and twist,
/// anisotropic drag, a large step (2e-3 ns), metric off, free ends (the tests set the clamps).
pub(super) fn anisotropic_params(n: usize) -> RodParams {
    RodParams { n_segments: n, ds: 0.5, k: [150.0, 400.0, 250.0], kappa0: vec![[0.2, -0.1, 0.8]; n - 1], kt: 4.1,
                xi_par: 2.0, xi_perp: 3.0, spin_friction: 18.0, dt: 2e-3, metric: false, clamp: [None, None],
                ring: false, end_force: [0.0; 3], end_torque: [0.0; 3], elec: None, hydro: None }
}

/// The implicit steps' Jacobian/metric test set-up: `anisotropic_params(7)` on the jittered rod (amplitudes 0.3,
/// -0.2, 0.4), both end frames clamped if `clamped`, and a workspace with the forces at that state:
/// (params, frames, nodes, workspace).
pub(super) fn jittered_case(clamped: bool) -> (RodParams, Vec<Quat>, Vec<V3>, integrator::Workspace) {
    let n = 7;
    let mut p = anisotropic_params(n);
    let (q, x) = jittered_rod(n, p.ds, [0.3, -0.2, 0.4]);
    if clamped {
        p.clamp = [Some(q[0]), Some(q[n - 1])];
    }
    let mut ws = integrator::Workspace::new(&p);
    integrator::forces(&p, &mut ws, &x, &q);
    (p, q, x, ws)
}

/// A rod of n segments from the origin with frames turned joint by joint by (amp0 sin j, amp1 cos 1.7 j,
/// amp2) (bent and twisted, away from any symmetry): (frames, nodes). Shared by the implicit steps' tests.
pub(super) fn jittered_rod(n: usize, ds: f64, amp: [f64; 3]) -> (Vec<Quat>, Vec<V3>) {
    let mut q = vec![qnormalize(&[0.9, 0.1, -0.3, 0.2])];
    for j in 1..n {
        let jit = [amp[0] * (j as f64).sin(), amp[1] * (j as f64 * 1.7).cos(), amp[2]];
        q.push(qmul(&q[j - 1], &qexp(&jit)));
    }
    let mut x = vec![[0.0; 3]];
    for j in 0..n {
        let t = d3(&q[j]);
        x.push(std::array::from_fn(|c| x[j][c] + ds * t[c]));
    }
    (q, x)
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
    let mut ct = [[0.0; 3]; 2];
    elastic(&p, &q, &mut tau, &mut f, &mut de, &mut ct);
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
            let ep = elastic(&p, &qp, &mut t2, &mut f2, &mut d2, &mut ct);
            let em = elastic(&p, &qm, &mut t2, &mut f2, &mut d2, &mut ct);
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

#[test]
fn clamp_torques_match_finite_differences() {
    let mut p = params();
    let (_, q) = rod(&p);
    let n = p.n_segments;
    p.clamp = [Some(qnormalize(&[0.7, 0.2, 0.1, -0.3])), Some(qnormalize(&[0.1, 0.8, -0.2, 0.4]))];
    let (mut tau, mut f, mut de) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n + 1], vec![[0.0; 3]; n]);
    let mut ct = [[0.0; 3]; 2];
    elastic(&p, &q, &mut tau, &mut f, &mut de, &mut ct);
    let h = 1e-6;
    for c in 0..2 {
        for a in 0..3 {
            let mut e = [0.0; 3];
            let mut pp = p.clone();
            e[a] = h;
            pp.clamp[c] = Some(qmul(&qexp(&e), &p.clamp[c].unwrap()));
            let mut pm = p.clone();
            e[a] = -h;
            pm.clamp[c] = Some(qmul(&qexp(&e), &p.clamp[c].unwrap()));
            let (mut t2, mut f2, mut d2, mut c2) = (tau.clone(), f.clone(), de.clone(), ct);
            let ep = elastic(&pp, &q, &mut t2, &mut f2, &mut d2, &mut c2);
            let em = elastic(&pm, &q, &mut t2, &mut f2, &mut d2, &mut c2);
            let fd = -(ep - em) / (2.0 * h);
            assert!((fd - ct[c][a]).abs() < 1e-6 * (1.0 + fd.abs()), "clamp {c} axis {a}: {fd} vs {}", ct[c][a]);
        }
    }
    // segment torques with the half joints included
    for j in [0, n - 1] {
        for a in 0..3 {
            let mut e = [0.0; 3];
            e[a] = h;
            let mut qp = q.clone();
            qp[j] = qmul(&qexp(&e), &q[j]);
            e[a] = -h;
            let mut qm = q.clone();
            qm[j] = qmul(&qexp(&e), &q[j]);
            let (mut t2, mut f2, mut d2, mut c2) = (tau.clone(), f.clone(), de.clone(), ct);
            let fd = -(elastic(&p, &qp, &mut t2, &mut f2, &mut d2, &mut c2) - elastic(&p, &qm, &mut t2, &mut f2, &mut d2, &mut c2)) / (2.0 * h);
            assert!((fd - tau[j][a]).abs() < 1e-6 * (1.0 + fd.abs()));
        }
    }
}

#[test]
fn fixman_force_is_minus_half_kt_grad_log_det() {
    use super::constraints::{add_metric, log_det_metric, Mobility, Scratch};
    for (clamped, ring, iso) in [(false, false, false), (true, false, false), (false, true, false), (false, true, true)] {
        let mut p = params();
        if clamped {
            p.clamp = [Some([1.0, 0.0, 0.0, 0.0]), None];
        }
        if iso {
            p.xi_par = p.xi_perp;
        }
        let (mut x, _) = rod(&p);
        let n = p.n_segments;
        if ring {
            // a closed non-planar hexagon-like loop: node N = node 0 (bond lengths do not matter for ln det G)
            p.ring = true;
            for k in 0..=n {
                let a = 2.0 * std::f64::consts::PI * (k % n) as f64 / n as f64;
                x[k] = [1.3 * a.cos(), a.sin(), 0.4 * (2.0 * a).sin() + 0.1 * (3.0 * a).cos()];
            }
        }
        let bonds = |x: &[V3]| -> Vec<V3> { (0..n).map(|j| std::array::from_fn(|a| x[j + 1][a] - x[j][a])).collect() };
        let mut mob = Mobility::new(&p);
        let mut sc = Scratch::new(n);
        let u = bonds(&x);
        mob.update(&u);
        let mut f = vec![[0.0; 3]; n + 1];
        add_metric(&mob, &mut sc, &u, p.kt, &mut f);
        // ln det against a dense C M C^T (Gaussian elimination)
        let mut g = vec![vec![0.0; n]; n];
        for j in 0..n {
            for i in 0..n {
                // (C M C^T)_ij = sum_k (dg_i/dx_k) M_k (dg_j/dx_k) / 4 with dg_j/dx = 2 u_j at node j+1, -2 u_j at node j
                let nodes = |b: usize| [(b, -1.0), (if ring && b + 1 == n { 0 } else { b + 1 }, 1.0)];
                for (ki, si) in nodes(i) {
                    for (kj, sj) in nodes(j) {
                        if ki == kj {
                            g[i][j] += si * sj * dot(&u[i], &mob.apply(ki, &u[j]));
                        }
                    }
                }
            }
        }
        let mut ld = 0.0;
        for c in 0..n {
            ld += g[c][c].ln();
            for r in c + 1..n {
                let m = g[r][c] / g[c][c];
                for k in c..n {
                    g[r][k] -= m * g[c][k];
                }
            }
        }
        let l0 = log_det_metric(&mob, &mut sc, &u);
        assert!((l0 - ld).abs() < 1e-10 * (1.0 + ld.abs()), "ring {ring}: ln det {l0} vs dense {ld}");
        let h = 1e-6;
        if ring {
            assert_eq!(f[0], f[n]);
        }
        for k in 0..(if ring { n } else { n + 1 }) {
            for a in 0..3 {
                let mut xp = x.clone();
                xp[k][a] += h;
                let mut xm = x.clone();
                xm[k][a] -= h;
                if ring && k == 0 {
                    xp[n] = xp[0];
                    xm[n] = xm[0];
                }
                let (up, um) = (bonds(&xp), bonds(&xm));
                mob.update(&up);
                let lp = log_det_metric(&mob, &mut sc, &up);
                mob.update(&um);
                let lm = log_det_metric(&mob, &mut sc, &um);
                let fd = -0.5 * p.kt * (lp - lm) / (2.0 * h);
                assert!((fd - f[k][a]).abs() < 1e-6 * (1.0 + fd.abs()), "clamped {clamped} ring {ring} node {k} axis {a}: {fd} vs {}", f[k][a]);
                assert!(f[k][a].abs() > 1e-9 || fd.abs() < 1e-9);
            }
        }
    }
}

#[test]
fn projection_keeps_bonds_with_anisotropic_mobility_and_clamps() {
    use super::constraints::{project, Mobility, Scratch};
    let mut p = params();
    p.clamp = [Some([1.0, 0.0, 0.0, 0.0]), Some([1.0, 0.0, 0.0, 0.0])];
    let (x, _) = rod(&p);
    let n = p.n_segments;
    let u: Vec<V3> = (0..n).map(|j| std::array::from_fn(|a| x[j + 1][a] - x[j][a])).collect();
    let mut mob = Mobility::new(&p);
    mob.update(&u);
    let mut sc = Scratch::new(n);
    let y: Vec<V3> = (0..=n).map(|k| {
        if k == 0 || k == n { x[k] } else { std::array::from_fn(|a| x[k][a] + 0.05 * ((k * 3 + a) as f64).sin()) }
    }).collect();
    let mut out = vec![[0.0; 3]; n + 1];
    project(&mob, &mut sc, &u, &y, p.ds, &mut out).unwrap();
    for j in 0..n {
        let d: V3 = std::array::from_fn(|a| out[j + 1][a] - out[j][a]);
        assert!((dot(&d, &d).sqrt() - p.ds).abs() < 1e-10);
    }
    assert_eq!(out[0], x[0]);
    assert_eq!(out[n], x[n]);
}

#[test]
fn ring_projection_closes_and_keeps_bonds() {
    use super::constraints::{project, Mobility, Scratch};
    let mut p = params();
    p.n_segments = 7;
    p.ring = true;
    let n = p.n_segments;
    let rad = p.ds / (2.0 * (std::f64::consts::PI / n as f64).sin());
    let x: Vec<V3> = (0..=n).map(|k| {
        let a = 2.0 * std::f64::consts::PI * (k % n) as f64 / n as f64;
        [rad * a.cos(), rad * a.sin(), 0.0]
    }).collect();
    let u: Vec<V3> = (0..n).map(|j| std::array::from_fn(|a| x[j + 1][a] - x[j][a])).collect();
    let mut mob = Mobility::new(&p);
    mob.update(&u);
    let mut sc = Scratch::new(n);
    let mut y: Vec<V3> = (0..=n).map(|k| std::array::from_fn(|a| x[k][a] + 0.03 * ((k % n * 3 + a) as f64).cos())).collect();
    y[n] = y[0];
    let mut out = vec![[0.0; 3]; n + 1];
    project(&mob, &mut sc, &u, &y, p.ds, &mut out).unwrap();
    assert_eq!(out[0], out[n]);
    for j in 0..n {
        let d: V3 = std::array::from_fn(|a| out[j + 1][a] - out[j][a]);
        assert!((dot(&d, &d).sqrt() - p.ds).abs() < 1e-10);
    }
}

#[test]
fn local_projection_drift_matches_a_dense_evaluation() {
    // D = sum_j (d_j M)(C^T K^-1 C M)_{., j}, K = C M C^T, from dense matrices with d_j M by central differences
    // of the node mobilities, against the banded O(N) sum of `add_metric_local` (open, clamped, ring)
    use super::constraints::{add_metric_local, Mobility, Scratch};
    for case in 0..4 {
        let mut p = params();
        p.n_segments = 7;
        p.kappa0 = vec![[0.2, -0.1, 0.8]; 6];
        if case == 1 {
            p.clamp = [Some([1.0, 0.0, 0.0, 0.0]), None];
        }
        let (mut x, _) = rod(&p);
        let n = p.n_segments;
        if case >= 2 {
            // a non-planar closed loop (node N = node 0); case 3: N = 4, where the cyclic pairs overlap
            p.ring = true;
            if case == 3 {
                p.n_segments = 4;
                x.truncate(5);
            }
        }
        let n = if case == 3 { 4 } else { n };
        if p.ring {
            for k in 0..=n {
                let a = 2.0 * std::f64::consts::PI * (k % n) as f64 / n as f64;
                x[k] = [1.3 * a.cos(), a.sin() + 0.2 * (2.0 * a).cos(), 0.4 * (2.0 * a).sin() + 0.1 * (3.0 * a).cos()];
            }
        }
        let nn = if p.ring { n } else { n + 1 };
        let d = 3 * nn;
        let bonds = |x: &[V3]| -> Vec<V3> { (0..n).map(|j| std::array::from_fn(|a| x[j + 1][a] - x[j][a])).collect() };
        let mut mob = Mobility::new(&p);
        let dense_m = |mob: &Mobility| -> Vec<f64> {
            let mut m = vec![0.0; d * d];
            for k in 0..nn {
                for b in 0..3 {
                    let mut e = [0.0; 3];
                    e[b] = 1.0;
                    let c = mob.apply(k, &e);
                    for a in 0..3 {
                        m[(3 * k + a) * d + 3 * k + b] = c[a];
                    }
                }
            }
            m
        };
        let u = bonds(&x);
        mob.update(&u);
        let m0 = dense_m(&mob);
        // C (n x d): -u_j at node j, +u_j at node j + 1 (mod N on a ring)
        let mut c = vec![0.0; n * d];
        for j in 0..n {
            let (k0, k1) = (j, (j + 1) % nn);
            for a in 0..3 {
                c[j * d + 3 * k0 + a] -= u[j][a];
                c[j * d + 3 * k1 + a] += u[j][a];
            }
        }
        let mul = |a: &[f64], b: &[f64], r: usize, k: usize, cc: usize| -> Vec<f64> {
            let mut o = vec![0.0; r * cc];
            for i in 0..r {
                for l in 0..k {
                    let v = a[i * k + l];
                    if v != 0.0 {
                        for j in 0..cc {
                            o[i * cc + j] += v * b[l * cc + j];
                        }
                    }
                }
            }
            o
        };
        let cm = mul(&c, &m0, n, d, d); // C M (n x d)
        let ct: Vec<f64> = (0..d * n).map(|i| c[(i % n) * d + i / n]).collect(); // C^T (d x n)
        let kk = mul(&cm, &ct, n, d, n);
        // K^-1 C M by Gauss-Jordan on [K | C M]
        let mut aug = kk.clone();
        let mut rhs = cm.clone();
        for col in 0..n {
            let piv = aug[col * n + col];
            for r in 0..n {
                if r != col {
                    let f = aug[r * n + col] / piv;
                    for k in 0..n {
                        aug[r * n + k] -= f * aug[col * n + k];
                    }
                    for k in 0..d {
                        rhs[r * d + k] -= f * rhs[col * d + k];
                    }
                }
            }
        }
        for r in 0..n {
            let piv = aug[r * n + r];
            for k in 0..d {
                rhs[r * d + k] /= piv;
            }
        }
        let w = mul(&ct, &rhs, d, n, d); // C^T K^-1 C M (d x d)
        let mut dd = vec![0.0; d];
        let h = 1e-6;
        for col in 0..d {
            let (k, b) = (col / 3, col % 3);
            let mut ms = [vec![], vec![]];
            for (side, sg) in [(0, 1.0), (1, -1.0)] {
                let mut xp = x.clone();
                xp[k][b] += sg * h;
                if p.ring && k == 0 {
                    xp[n][b] += sg * h;
                }
                mob.update(&bonds(&xp));
                ms[side] = dense_m(&mob);
            }
            for a in 0..d {
                for cc in 0..d {
                    dd[a] += (ms[0][a * d + cc] - ms[1][a * d + cc]) / (2.0 * h) * w[cc * d + col];
                }
            }
        }
        mob.update(&u);
        let mut sc = Scratch::new(n);
        let (mut f, mut drift) = (vec![[0.0; 3]; n + 1], vec![[0.0; 3]; n + 1]);
        add_metric_local(&mob, &mut sc, &u, p.kt, &mut f, &mut drift);
        let scale = dd.iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(scale > 1e-3, "case {case}: D vanishes ({scale})");
        for k in 0..nn {
            for a in 0..3 {
                let (got, want) = (drift[k][a], dd[3 * k + a]);
                assert!((got - want).abs() < 1e-6 * scale, "case {case} node {k} axis {a}: {got} vs dense {want}");
            }
        }
        if p.ring {
            assert_eq!(drift[0], drift[n]);
        }
    }
}

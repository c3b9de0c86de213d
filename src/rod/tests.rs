//! Tests of the rod kernels: the Jacobian against central differences, the quaternion norm, the block LU.

use super::lu::{Singular, NB};
use super::*;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
    }
}

fn random_state(rng: &mut Lcg, qnorm: f64) -> State {
    let mut y = [0.0; NS];
    for v in y.iter_mut() {
        *v = rng.next();
    }
    let n = (y[3] * y[3] + y[4] * y[4] + y[5] * y[5] + y[6] * y[6]).sqrt();
    for c in 3..7 {
        y[c] *= qnorm / n;
    }
    y
}

fn material(rng: &mut Lcg) -> Material {
    Material { b: [1.5 + 0.5 * rng.next(), 1.5 + 0.5 * rng.next(), 1.2 + 0.3 * rng.next()], u0: [rng.next(), rng.next(), rng.next()] }
}

#[test]
fn jacobian_matches_central_differences() {
    let mut rng = Lcg(7);
    for trial in 0..20 {
        // |q| != 1 too: the stabilising term and the normalisation of R both enter
        let y = random_state(&mut rng, if trial % 2 == 0 { 1.0 } else { 1.3 });
        let mat = material(&mut rng);
        let jac = jacobian_point(&y, &mat);
        let eps = 1e-6;
        for c in 0..NS {
            let (mut yp, mut ym) = (y, y);
            yp[c] += eps;
            ym[c] -= eps;
            let (fp, fm) = (rhs_point(&yp, &mat), rhs_point(&ym, &mat));
            for r in 0..NS {
                let fd = (fp[r] - fm[r]) / (2.0 * eps);
                assert!((jac[r][c] - fd).abs() < 1e-7 * (1.0 + fd.abs()), "J[{r}][{c}] = {} vs fd {fd}", jac[r][c]);
            }
        }
    }
}

#[test]
fn quaternion_norm_is_invariant_on_the_unit_sphere() {
    let mut rng = Lcg(3);
    let y = random_state(&mut rng, 1.0);
    let f = rhs_point(&y, &material(&mut rng));
    let dot: f64 = (3..7).map(|c| y[c] * f[c]).sum();
    assert!(dot.abs() < 1e-14);
}

fn dense(ba: &[[f64; NS]; NB], a: &[Mat], b: &[Mat], bb: &[[f64; NS]; NS - NB]) -> Vec<Vec<f64>> {
    let m = a.len() + 1;
    let n = NS * m;
    let mut d = vec![vec![0.0; n]; n];
    for r in 0..NB {
        d[r][..NS].copy_from_slice(&ba[r]);
    }
    for i in 0..a.len() {
        for r in 0..NS {
            d[NB + NS * i + r][NS * i..NS * (i + 1)].copy_from_slice(&a[i][r]);
            d[NB + NS * i + r][NS * (i + 1)..NS * (i + 2)].copy_from_slice(&b[i][r]);
        }
    }
    for r in 0..NS - NB {
        d[n - (NS - NB) + r][n - NS..].copy_from_slice(&bb[r]);
    }
    d
}

#[test]
fn block_lu_solves_the_assembled_system() {
    let mut rng = Lcg(11);
    let m = 6;
    let mut a = Vec::new();
    let mut b = Vec::new();
    for _ in 0..m - 1 {
        let mut ai = [[0.0; NS]; NS];
        let mut bi = [[0.0; NS]; NS];
        for r in 0..NS {
            for c in 0..NS {
                // rows with small diagonals force pivoting across the carried rows
                ai[r][c] = rng.next();
                bi[r][c] = 0.1 * rng.next();
            }
        }
        a.push(ai);
        b.push(bi);
    }
    let mut ba = [[0.0; NS]; NB];
    for row in ba.iter_mut() {
        for v in row.iter_mut() {
            *v = rng.next();
        }
    }
    let mut bb = [[0.0; NS]; NS - NB];
    for row in bb.iter_mut() {
        for v in row.iter_mut() {
            *v = rng.next();
        }
    }
    let lu = AbdLu::factor(&ba, &a, &b, &bb).unwrap();
    let d = dense(&ba, &a, &b, &bb);
    let n = NS * m;
    let k = 3;
    let x: Vec<f64> = (0..n * k).map(|_| rng.next()).collect();
    let mut rhs = vec![0.0; n * k];
    for r in 0..n {
        for c in 0..n {
            for j in 0..k {
                rhs[r * k + j] += d[r][c] * x[c * k + j];
            }
        }
    }
    let mut first: Vec<f64> = (0..n).map(|r| rhs[r * k]).collect();
    lu.solve_in_place(&mut rhs, k);
    let err = rhs.iter().zip(&x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(err < 1e-10, "max error {err}");
    lu.solve_in_place(&mut first, 1);
    let err1 = (0..n).map(|r| (first[r] - x[r * k]).abs()).fold(0.0, f64::max);
    assert!(err1 < 1e-10, "max error (one right-hand side) {err1}");
}

#[test]
fn singular_matrix_is_reported() {
    let a = vec![[[0.0; NS]; NS]];
    let b = vec![[[0.0; NS]; NS]];
    let ba = [[0.0; NS]; NB];
    let bb = [[0.0; NS]; NS - NB];
    assert_eq!(AbdLu::factor(&ba, &a, &b, &bb).err(), Some(Singular { column: 0 }));
}

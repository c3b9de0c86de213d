//! Hydrodynamic interactions between beads: the Rotne-Prager-Yamakawa (RPY) mobility tensor with the
//! overlap correction, its derivative, and the dense linear algebra of Brownian dynamics with a
//! configuration-dependent mobility (Cholesky factor and solves; a Lanczos (Krylov) square root with error
//! control for the correlated noise of large chains).
//!
//! RPY for equal beads of radius a in a solvent of viscosity eta (Rotne & Prager 1969, Yamakawa 1970), pair
//! block for the separation r = x_i - x_j:
//!
//!     r >= 2a:  M_ij = 1/(8 pi eta r) [(1 + 2a^2/(3r^2)) I + (1 - 2a^2/r^2) rr/r^2]
//!     r <  2a:  M_ij = 1/(6 pi eta a) [(1 - 9r/(32a)) I + (3r/(32a)) rr/r^2]
//!     M_ii = I / (6 pi eta a)
//!
//! The tensor is positive definite for every configuration and divergence-free (div M = 0), so the
//! Ermak-McCammon step needs no kT div M drift. Both branches are written as M = A(r) I + B(r) r r^T.

use crate::dense;

/// The mobility of the beads (nm / (pN ns)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mobility {
    /// Independent beads of friction xi (the freely draining chain): M = I / xi.
    FreeDraining { xi: f64 },
    /// Rotne-Prager-Yamakawa beads of radius a (nm) in viscosity eta (pN ns / nm^2).
    Rpy { a: f64, eta: f64 },
}

/// A(r), B(r) and their derivatives A'(r), B'(r) of the pair block A I + B r r^T.
#[inline]
fn pair_coefficients(a: f64, eta: f64, r: f64) -> (f64, f64, f64, f64) {
    if r >= 2.0 * a {
        let c = 1.0 / (8.0 * std::f64::consts::PI * eta);
        let (r2, a2) = (r * r, a * a);
        let (r3, r4) = (r2 * r, r2 * r2);
        (c * (1.0 / r + 2.0 * a2 / (3.0 * r3)), c * (1.0 / r3 - 2.0 * a2 / (r3 * r2)),
         c * (-1.0 / r2 - 2.0 * a2 / r4), c * (-3.0 / r4 + 10.0 * a2 / (r4 * r2)))
    } else {
        let s = 1.0 / (6.0 * std::f64::consts::PI * eta * a);
        (s * (1.0 - 9.0 * r / (32.0 * a)), s * 3.0 / (32.0 * a * r), -9.0 * s / (32.0 * a), -3.0 * s / (32.0 * a * r * r))
    }
}

impl Mobility {
    /// Self mobility 1 / (6 pi eta a) or 1 / xi.
    pub fn self_mobility(&self) -> f64 {
        match *self {
            Mobility::FreeDraining { xi } => 1.0 / xi,
            Mobility::Rpy { a, eta } => 1.0 / (6.0 * std::f64::consts::PI * eta * a),
        }
    }

    pub fn is_free_draining(&self) -> bool {
        matches!(self, Mobility::FreeDraining { .. })
    }

    /// Pair block M_ij for r = x_i - x_j (i != j); the reference form of the tests (`dense` computes the
    /// same blocks row by row).
    #[allow(dead_code)]
    pub fn pair(&self, r: &[f64; 3]) -> [[f64; 3]; 3] {
        match *self {
            Mobility::FreeDraining { .. } => [[0.0; 3]; 3],
            Mobility::Rpy { a, eta } => {
                let d = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                let (ca, cb, _, _) = pair_coefficients(a, eta, d);
                let mut m = [[0.0; 3]; 3];
                for al in 0..3 {
                    for be in 0..3 {
                        m[al][be] = cb * r[al] * r[be] + if al == be { ca } else { 0.0 };
                    }
                }
                m
            }
        }
    }

    /// Derivative of the pair block with respect to r: out[g][al][be] = dM_{al be} / dr_g (the reference of
    /// `grad_contract_pair` in the tests).
    #[allow(dead_code)]
    pub fn pair_grad(&self, r: &[f64; 3]) -> [[[f64; 3]; 3]; 3] {
        let mut out = [[[0.0; 3]; 3]; 3];
        if let Mobility::Rpy { a, eta } = *self {
            let d = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
            let (_, cb, da, db) = pair_coefficients(a, eta, d);
            for g in 0..3 {
                let e = r[g] / d;
                for al in 0..3 {
                    for be in 0..3 {
                        let mut v = db * e * r[al] * r[be];
                        if al == be {
                            v += da * e;
                        }
                        if al == g {
                            v += cb * r[be];
                        }
                        if be == g {
                            v += cb * r[al];
                        }
                        out[g][al][be] = v;
                    }
                }
            }
        }
        out
    }

    /// Contractions of the pair-block derivative with two 3 x 3 matrices, for the pair at r and at -r:
    /// out_al = sum_{g, be} (dM_{al be} / dr_g) y[be][g], i.e. A' (y e)_al + B' r_al (r . y e)
    /// + B (y^T r)_al + B r_al tr y (e = r / |r|, M = A I + B r r^T); the block's derivative is odd in r, so
    /// the second contraction (with y_rev at -r) is minus the first form applied to y_rev.
    /// Equal to contracting `pair_grad` (tested), with one square root and division per pair.
    pub fn grad_contract_pair(&self, r: &[f64; 3], y: &[[f64; 3]; 3], y_rev: &[[f64; 3]; 3]) -> ([f64; 3], [f64; 3]) {
        let Mobility::Rpy { a, eta } = *self else {
            return ([0.0; 3], [0.0; 3]);
        };
        let d = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
        let (_, cb, da, db) = pair_coefficients(a, eta, d);
        let e = [r[0] / d, r[1] / d, r[2] / d];
        let one = |y: &[[f64; 3]; 3]| -> [f64; 3] {
            let ye = [y[0][0] * e[0] + y[0][1] * e[1] + y[0][2] * e[2], y[1][0] * e[0] + y[1][1] * e[1] + y[1][2] * e[2],
                      y[2][0] * e[0] + y[2][1] * e[1] + y[2][2] * e[2]];
            let rye = r[0] * ye[0] + r[1] * ye[1] + r[2] * ye[2];
            let tr = y[0][0] + y[1][1] + y[2][2];
            let mut out = [0.0; 3];
            for al in 0..3 {
                let ytr = y[0][al] * r[0] + y[1][al] * r[1] + y[2][al] * r[2];
                out[al] = da * ye[al] + db * r[al] * rye + cb * (ytr + r[al] * tr);
            }
            out
        };
        let (f, b) = (one(y), one(y_rev));
        (f, [-b[0], -b[1], -b[2]])
    }

    /// The dense 3n x 3n mobility matrix (row-major, bead-major: index 3 i + alpha) of the beads x.
    pub fn dense(&self, x: &[[f64; 3]], m: &mut [f64]) {
        let n = x.len();
        let d = 3 * n;
        let s = self.self_mobility();
        let (a, eta) = match *self {
            Mobility::FreeDraining { .. } => {
                m[..d * d].fill(0.0);
                for k in 0..d {
                    m[k * d + k] = s;
                }
                return;
            }
            Mobility::Rpy { a, eta } => (a, eta),
        };
        let mut row = PairRow::new(n);
        for i in 0..n {
            let cnt = row.fill(a, eta, x, i);
            for al in 0..3 {
                let r = &mut m[(3 * i + al) * d..(3 * i + al + 1) * d];
                r[3 * i..3 * i + 3].fill(0.0);
                r[3 * i + al] = s;
                for q in 0..cnt {
                    let (ca, cb) = (row.ca[q], row.cb[q]);
                    let rv = [row.rx[q], row.ry[q], row.rz[q]];
                    let o = 3 * (i + 1 + q);
                    let t = cb * rv[al];
                    r[o] = t * rv[0];
                    r[o + 1] = t * rv[1];
                    r[o + 2] = t * rv[2];
                    r[o + al] += ca;
                }
            }
        }
        // strict lower triangle (left of the rows written above): M_ji = M_ij (each block is symmetric and
        // even in r), copied in tiles so that the column reads stay in cache
        const T: usize = 16;
        for bi in (0..d).step_by(T) {
            for bj in (0..=bi).step_by(T) {
                for i in bi..(bi + T).min(d) {
                    for j in bj..(bj + T).min(i) {
                        m[i * d + j] = m[j * d + i];
                    }
                }
            }
        }
    }
}

/// RPY coefficients A, B of the pair blocks of bead i with the beads j > i (index q = j - i - 1), and
/// the separations r = x_i - x_j: one square root and one division per pair, in loops the compiler can
/// vectorise (the blocks are then written row by row).
pub(crate) struct PairRow {
    pub rx: Vec<f64>,
    pub ry: Vec<f64>,
    pub rz: Vec<f64>,
    pub ca: Vec<f64>,
    pub cb: Vec<f64>,
}

impl PairRow {
    pub fn new(n: usize) -> Self {
        PairRow { rx: vec![0.0; n], ry: vec![0.0; n], rz: vec![0.0; n], ca: vec![0.0; n], cb: vec![0.0; n] }
    }

    /// Coefficients of the pairs (i, j > i); returns their number.
    pub fn fill(&mut self, a: f64, eta: f64, x: &[[f64; 3]], i: usize) -> usize {
        let cnt = x.len() - i - 1;
        let xi = x[i];
        for (q, xj) in x[i + 1..].iter().enumerate() {
            self.rx[q] = xi[0] - xj[0];
            self.ry[q] = xi[1] - xj[1];
            self.rz[q] = xi[2] - xj[2];
        }
        let c = 1.0 / (8.0 * std::f64::consts::PI * eta);
        let s = 1.0 / (6.0 * std::f64::consts::PI * eta * a);
        let (k1, k2) = (2.0 * a * a / 3.0, 2.0 * a * a);
        let (n1, n2) = (9.0 / (32.0 * a), 3.0 / (32.0 * a));
        for q in 0..cnt {
            let r2 = self.rx[q] * self.rx[q] + self.ry[q] * self.ry[q] + self.rz[q] * self.rz[q];
            let r = r2.sqrt();
            let inv = 1.0 / r;
            let inv2 = inv * inv;
            let inv3 = inv2 * inv;
            let (far_a, far_b) = (c * (inv + k1 * inv3), c * (inv3 - k2 * inv3 * inv2));
            let (near_a, near_b) = (s * (1.0 - n1 * r), s * n2 * inv);
            let far = r >= 2.0 * a;
            self.ca[q] = if far { far_a } else { near_a };
            self.cb[q] = if far { far_b } else { near_b };
        }
        cnt
    }
}

/// In-place Cholesky factorisation A = L L^T of the n x n row-major SPD matrix a (lower triangle
/// overwritten by L; the upper triangle is left as it was). Err(row) if a pivot is not positive.
pub fn cholesky(a: &mut [f64], n: usize) -> Result<(), usize> {
    crate::dense::cholesky(a, n)
}

/// out = L z for the lower Cholesky factor L (n x n row-major).
pub fn lower_mul(l: &[f64], n: usize, z: &[f64], out: &mut [f64]) {
    crate::dense::lower_mul(l, n, z, out)
}

/// Solve L L^T y = b in place (b overwritten by y).
pub fn chol_solve(l: &[f64], n: usize, b: &mut [f64]) {
    crate::dense::chol_solve(l, n, b)
}

/// Solve L L^T Y = B for the n x m row-major matrix B in place (all m columns at once).
pub fn chol_solve_rows(l: &[f64], n: usize, b: &mut [f64], m: usize) {
    crate::dense::chol_solve_rows(l, n, b, m)
}

/// out = A z for the dense symmetric n x n matrix A.
#[allow(dead_code)] // public kernel (the bead chain uses the matrix-free product of crate::rpy_pairs)
pub fn matvec(a: &[f64], n: usize, z: &[f64], out: &mut [f64]) {
    crate::dense::matvec(a, n, z, out)
}

/// Eigen-decomposition of a small symmetric matrix (k x k row-major, destroyed) by cyclic Jacobi rotations:
/// eigenvalues in `w`, eigenvectors as the columns of `v`.
fn jacobi_eigen(a: &mut [f64], k: usize, w: &mut [f64], v: &mut [f64]) {
    v[..k * k].fill(0.0);
    for i in 0..k {
        v[i * k + i] = 1.0;
    }
    for _sweep in 0..60 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for p in 0..k {
            diag += a[p * k + p] * a[p * k + p];
            for q in p + 1..k {
                off += a[p * k + q] * a[p * k + q];
            }
        }
        if off <= 1e-30 * diag {
            break;
        }
        for p in 0..k {
            for q in p + 1..k {
                let apq = a[p * k + q];
                if apq.abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q * k + q] - a[p * k + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for r in 0..k {
                    let (arp, arq) = (a[r * k + p], a[r * k + q]);
                    a[r * k + p] = c * arp - s * arq;
                    a[r * k + q] = s * arp + c * arq;
                }
                for r in 0..k {
                    let (apr, aqr) = (a[p * k + r], a[q * k + r]);
                    a[p * k + r] = c * apr - s * aqr;
                    a[q * k + r] = s * apr + c * aqr;
                }
                for r in 0..k {
                    let (vrp, vrq) = (v[r * k + p], v[r * k + q]);
                    v[r * k + p] = c * vrp - s * vrq;
                    v[r * k + q] = s * vrp + c * vrq;
                }
            }
        }
    }
    for i in 0..k {
        w[i] = a[i * k + i];
    }
}

/// Buffers and settings of the Lanczos square root.
pub struct Lanczos {
    pub tol: f64,
    pub max_iter: usize,
    basis: Vec<f64>,
    w: Vec<f64>,
    y_prev: Vec<f64>,
    alpha: Vec<f64>,
    beta: Vec<f64>,
    t: Vec<f64>,
    ev: Vec<f64>,
    evec: Vec<f64>,
}

impl Lanczos {
    pub fn new(tol: f64, max_iter: usize) -> Self {
        Lanczos { tol, max_iter, basis: Vec::new(), w: Vec::new(), y_prev: Vec::new(), alpha: Vec::new(),
                  beta: Vec::new(), t: Vec::new(), ev: Vec::new(), evec: Vec::new() }
    }

    /// y = |z| V_k T_k^{1/2} e_1 from the current basis (k vectors).
    fn estimate(&mut self, k: usize, d: usize, znorm: f64, y: &mut [f64]) {
        self.ev.resize(k, 0.0);
        self.evec.resize(k * k, 0.0);
        // T_k is tridiagonal: implicit QL, O(k^2) rotations (cyclic Jacobi on the dense T_k, the fallback,
        // cost more than the matrix-vector products at N ~ 100)
        if !dense::tridiagonal_eigen(&self.alpha[..k], &self.beta[..k - 1], &mut self.ev, &mut self.t, &mut self.evec) {
            self.t.clear();
            self.t.resize(k * k, 0.0);
            for i in 0..k {
                self.t[i * k + i] = self.alpha[i];
                if i + 1 < k {
                    self.t[i * k + i + 1] = self.beta[i];
                    self.t[(i + 1) * k + i] = self.beta[i];
                }
            }
            jacobi_eigen(&mut self.t, k, &mut self.ev, &mut self.evec);
        }
        // c = T^{1/2} e_1 = sum_j sqrt(lambda_j) q_j q_j[0]
        let mut c = vec![0.0; k];
        for j in 0..k {
            let s = self.ev[j].max(0.0).sqrt() * self.evec[j];
            for i in 0..k {
                c[i] += s * self.evec[i * k + j];
            }
        }
        y[..d].fill(0.0);
        for i in 0..k {
            dense::axpy(&mut y[..d], znorm * c[i], &self.basis[i * d..i * d + d]);
        }
    }

    /// y ~ M^{1/2} z for the dense SPD matrix m (d x d) by the Lanczos process with full reorthogonalisation,
    /// stopped when two successive estimates differ by less than tol |y| (Ando, Chow & Skolnick 2012).
    /// Returns the number of iterations, or None when `max_iter` was reached without meeting the tolerance
    /// (the caller then falls back to the Cholesky factor).
    #[allow(dead_code)] // the dense form; the bead chain calls sqrt_apply_with
    pub fn sqrt_apply(&mut self, m: &[f64], d: usize, z: &[f64], y: &mut [f64]) -> Option<usize> {
        self.sqrt_apply_with(|v, out| matvec(m, d, v, out), d, z, y)
    }

    /// `sqrt_apply` with the matrix given as its product: `op(v, out)` sets out = M v (matrix-free).
    pub fn sqrt_apply_with(&mut self, mut op: impl FnMut(&[f64], &mut [f64]), d: usize, z: &[f64], y: &mut [f64]) -> Option<usize> {
        let znorm = z[..d].iter().map(|v| v * v).sum::<f64>().sqrt();
        if znorm == 0.0 {
            y[..d].fill(0.0);
            return Some(0);
        }
        let kmax = self.max_iter.min(d).max(1);
        self.basis.clear();
        self.basis.extend(z[..d].iter().map(|v| v / znorm));
        self.alpha.clear();
        self.beta.clear();
        self.w.resize(d, 0.0);
        self.y_prev.resize(d, 0.0);
        for k in 1..=kmax {
            let vk = &self.basis[(k - 1) * d..k * d];
            op(vk, &mut self.w);
            let a = dense::dot(&self.w, vk);
            self.alpha.push(a);
            // the three-term recurrence, then one full reorthogonalisation against the whole basis (it removes
            // the components that rounding leaves along the older vectors, so the basis stays orthogonal to
            // rounding)
            dense::axpy(&mut self.w, -a, vk);
            if k >= 2 {
                let b = self.beta[k - 2];
                dense::axpy(&mut self.w, -b, &self.basis[(k - 2) * d..(k - 1) * d]);
            }
            for j in 0..k {
                let bj = &self.basis[j * d..j * d + d];
                let h = dense::dot(&self.w, bj);
                dense::axpy(&mut self.w, -h, bj);
            }
            let beta = dense::dot(&self.w, &self.w).sqrt();
            // an invariant subspace: the estimate is exact
            let exact = beta <= 1e-14 * a.abs().max(1e-300) || k == d;
            // the estimate (an eigen-decomposition of T_k) is formed every CHECK_EVERY iterations only: it
            // costs O(k^3), more than the matrix-vector products for k ~ 30 at N ~ 100; the error control
            // compares it with the previous estimate (CHECK_EVERY iterations earlier), which bounds the
            // error of the earlier one for a geometrically converging sequence
            const CHECK_EVERY: usize = 3;
            if k % CHECK_EVERY == 0 || exact || k == kmax {
                self.estimate(k, d, znorm, y);
                let ynorm = y[..d].iter().map(|v| v * v).sum::<f64>().sqrt();
                if k > CHECK_EVERY || exact {
                    let diff = y[..d].iter().zip(&self.y_prev).map(|(p, q)| (p - q) * (p - q)).sum::<f64>().sqrt();
                    if diff <= self.tol * ynorm || exact {
                        return Some(k);
                    }
                }
                self.y_prev.copy_from_slice(&y[..d]);
            }
            self.beta.push(beta);
            let inv = 1.0 / beta;
            self.basis.extend(self.w.iter().map(|v| v * inv));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Stream;

    fn chain(n: usize, b: f64, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = Stream::new(seed, 1, 0);
        let mut x = vec![[0.0; 3]; n];
        for i in 1..n {
            let v = [rng.normal(), rng.normal(), rng.normal()];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            for a in 0..3 {
                x[i][a] = x[i - 1][a] + b * v[a] / l;
            }
        }
        x
    }

    #[test]
    fn rpy_gradient_matches_finite_differences_on_both_branches() {
        let m = Mobility::Rpy { a: 2.0, eta: 1.0 };
        for r in [[3.0, -1.0, 2.5], [1.1, 0.7, -0.9]] {
            let g = m.pair_grad(&r);
            for c in 0..3 {
                let (mut rp, mut rm) = (r, r);
                rp[c] += 1e-6;
                rm[c] -= 1e-6;
                let (bp, bm) = (m.pair(&rp), m.pair(&rm));
                for al in 0..3 {
                    for be in 0..3 {
                        let fd = (bp[al][be] - bm[al][be]) / 2e-6;
                        assert!((fd - g[c][al][be]).abs() < 1e-7 * (1.0 + fd.abs()), "{r:?} {c} {al} {be}");
                    }
                }
            }
        }
        // continuous at r = 2a
        let (a, b) = (m.pair(&[4.0 - 1e-9, 0.0, 0.0]), m.pair(&[4.0 + 1e-9, 0.0, 0.0]));
        assert!((a[0][0] - b[0][0]).abs() < 1e-9 && (a[1][1] - b[1][1]).abs() < 1e-9);
    }

    #[test]
    fn gradient_contraction_matches_the_full_derivative() {
        let m = Mobility::Rpy { a: 2.0, eta: 1.0 };
        let y = [[0.3, -1.2, 0.5], [2.0, 0.1, -0.7], [-0.4, 0.9, 1.1]];
        let yr = [[1.0, 0.2, -0.3], [0.0, -2.0, 0.6], [0.8, 0.5, 0.4]];
        for r in [[3.0, -1.0, 2.5], [1.1, 0.7, -0.9]] {
            let (f, b) = m.grad_contract_pair(&r, &y, &yr);
            let (g, gm) = (m.pair_grad(&r), m.pair_grad(&[-r[0], -r[1], -r[2]]));
            for al in 0..3 {
                let (mut ef, mut eb) = (0.0, 0.0);
                for ga in 0..3 {
                    for be in 0..3 {
                        ef += g[ga][al][be] * y[be][ga];
                        eb += gm[ga][al][be] * yr[be][ga];
                    }
                }
                assert!((ef - f[al]).abs() < 1e-13 && (eb - b[al]).abs() < 1e-13, "{r:?} {al}");
            }
        }
    }

    #[test]
    fn jacobi_fallback_and_implicit_ql_give_the_same_spectrum() {
        let k = 12;
        let diag: Vec<f64> = (0..k).map(|i| 1.0 + 0.2 * i as f64).collect();
        let off: Vec<f64> = (0..k - 1).map(|i| 0.3 + 0.05 * i as f64).collect();
        let mut t = vec![0.0; k * k];
        for i in 0..k {
            t[i * k + i] = diag[i];
            if i + 1 < k {
                t[i * k + i + 1] = off[i];
                t[(i + 1) * k + i] = off[i];
            }
        }
        let (mut w1, mut v1, mut w2, mut v2, mut e) = (vec![0.0; k], vec![0.0; k * k], vec![0.0; k], vec![0.0; k * k], Vec::new());
        jacobi_eigen(&mut t, k, &mut w1, &mut v1);
        assert!(dense::tridiagonal_eigen(&diag, &off, &mut w2, &mut e, &mut v2));
        w1.sort_by(f64::total_cmp);
        w2.sort_by(f64::total_cmp);
        assert!(w1.iter().zip(&w2).all(|(a, b)| (a - b).abs() < 1e-12), "{w1:?} {w2:?}");
    }

    #[test]
    fn lanczos_error_control_bounds_the_error_against_the_exact_square_root() {
        // exact M^{1/2} z from a full eigen-decomposition (Jacobi) of a 36 x 36 RPY matrix
        let x = chain(12, 4.5, 7);
        let d = 36;
        let mob = Mobility::Rpy { a: 2.0, eta: 1.0 };
        let mut m = vec![0.0; d * d];
        mob.dense(&x, &mut m);
        let (mut a, mut w, mut v) = (m.clone(), vec![0.0; d], vec![0.0; d * d]);
        jacobi_eigen(&mut a, d, &mut w, &mut v);
        let mut rng = Stream::new(5, 2, 0);
        let z: Vec<f64> = (0..d).map(|_| rng.normal()).collect();
        let mut exact = vec![0.0; d];
        for j in 0..d {
            let c: f64 = (0..d).map(|i| v[i * d + j] * z[i]).sum::<f64>() * w[j].sqrt();
            for i in 0..d {
                exact[i] += c * v[i * d + j];
            }
        }
        let norm = exact.iter().map(|e| e * e).sum::<f64>().sqrt();
        let mut last_it = 0;
        for tol in [1e-3, 1e-5, 1e-7, 1e-9] {
            let mut lz = Lanczos::new(tol, 100);
            let mut y = vec![0.0; d];
            let it = lz.sqrt_apply(&m, d, &z, &mut y).expect("converges");
            let err = y.iter().zip(&exact).map(|(p, q)| (p - q) * (p - q)).sum::<f64>().sqrt() / norm;
            // the stopping test compares estimates 3 iterations apart: the error of the returned one is below it
            assert!(err < tol, "tol {tol}: error {err:.2e} after {it} iterations");
            assert!(it >= last_it);
            last_it = it;
        }
    }

    #[test]
    fn lanczos_square_root_matches_the_cholesky_covariance() {
        let x = chain(40, 5.0, 3);
        let d = 120;
        let mob = Mobility::Rpy { a: 2.0, eta: 1.0 };
        let mut m = vec![0.0; d * d];
        mob.dense(&x, &mut m);
        let mut rng = Stream::new(1, 2, 0);
        let z: Vec<f64> = (0..d).map(|_| rng.normal()).collect();
        let mut lz = Lanczos::new(1e-10, 200);
        let mut y = vec![0.0; d];
        let it = lz.sqrt_apply(&m, d, &z, &mut y).expect("converges");
        assert!(it < 60, "{it} iterations");
        // (M^{1/2} z) . (M^{1/2} z) = z^T M z, and M^{-1/2} applied back: y^T M^-1 y = z^T z
        let mut mz = vec![0.0; d];
        matvec(&m, d, &z, &mut mz);
        let zmz: f64 = z.iter().zip(&mz).map(|(a, b)| a * b).sum();
        let yy: f64 = y.iter().map(|v| v * v).sum();
        assert!((yy - zmz).abs() < 1e-8 * zmz, "{yy} {zmz}");
        let mut l = m.clone();
        cholesky(&mut l, d).unwrap();
        let mut sol = y.clone();
        chol_solve(&l, d, &mut sol);
        let ymy: f64 = y.iter().zip(&sol).map(|(a, b)| a * b).sum();
        let zz: f64 = z.iter().map(|v| v * v).sum();
        assert!((ymy - zz).abs() < 1e-7 * zz, "{ymy} {zz}");
        // too few iterations: reported as not converged (the caller's fallback)
        let mut short = Lanczos::new(1e-12, 3);
        assert!(short.sqrt_apply(&m, d, &z, &mut y).is_none());
    }

    #[test]
    fn cholesky_solves_and_multiplies() {
        let x = chain(12, 1.5, 5); // overlapping beads: the r < 2a branch
        let d = 36;
        let mob = Mobility::Rpy { a: 1.0, eta: 1.0 };
        let mut m = vec![0.0; d * d];
        mob.dense(&x, &mut m);
        let mut l = m.clone();
        cholesky(&mut l, d).expect("RPY is positive definite");
        let z: Vec<f64> = (0..d).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut y = z.clone();
        chol_solve(&l, d, &mut y);
        let mut back = vec![0.0; d];
        matvec(&m, d, &y, &mut back);
        assert!(back.iter().zip(&z).all(|(a, b)| (a - b).abs() < 1e-9));
        let mut rows = z.iter().chain(z.iter()).cloned().collect::<Vec<f64>>();
        // the same system for 2 right-hand sides stored as rows of a d x 2 matrix
        let mut bm = vec![0.0; 2 * d];
        for i in 0..d {
            bm[2 * i] = z[i];
            bm[2 * i + 1] = 2.0 * z[i];
        }
        chol_solve_rows(&l, d, &mut bm, 2);
        for i in 0..d {
            assert!((bm[2 * i] - y[i]).abs() < 1e-10 && (bm[2 * i + 1] - 2.0 * y[i]).abs() < 1e-10);
        }
        rows.truncate(d);
        let mut lz = vec![0.0; d];
        lower_mul(&l, d, &rows, &mut lz);
        assert!(lz[0] == l[0] * rows[0]);
    }
}

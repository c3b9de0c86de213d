//! The band solvers of the implicit step (`implicit`): the banded LDL^T of its symmetric KKT matrix, the
//! symmetric tridiagonal solve of the spins, and the Newton finish of the bond lengths.
//!
//! Bond lengths: when the midpoint forces of the fixed-point iteration have converged, the node right-hand side is held and
//! the bond constraints |u_j + d_j|^2 = ds^2 (d_j = dx_{j+1} - dx_j, u_j the start bond) are met to 1e-12.
//! The symmetric KKT matrix of the iteration carries the start rows u_j, so a sweep with it imposes
//! u_j . d_new = u_j . d - e_j (e_j = (|u_j + d_j|^2 - ds^2)/2) and the residual contracts only at the rate of
//! the bond turn, |d| / ds ~ 0.4-0.65 per sweep for a thermal step at 30 x the explicit limit (measured at
//! N = 76 on the lac loop: 12 sweeps per step from 1e-7 to 1e-12, a quarter of the step's time). Here the
//! same equations are solved by Newton: the KKT matrix with the bond rows linearised at the iterate,
//! (u_j + d_j) in the rows and the start rows u_j kept in the constraint force's columns (the equations are
//! unchanged: only their Jacobian is exact), is non-symmetric with the same band; a band LU without pivoting
//! factors it once (its leading minors are those of the symmetric matrix perturbed by d: nonsingular while
//! no bond turns by ~90 degrees in a step) and each correction [delta; delta mu] solves it with the node
//! residual 0 (held) and the bond residual -e: quadratic convergence, two or three solves.

/// Half bandwidth of the interleaved KKT matrix (node k at 4k..4k+2, bond j at 4j + 7).
pub(super) const BW: usize = 10;
const WW: usize = 2 * BW + 1;

/// In-place LDL^T of the symmetric band matrix (unit L below the diagonal, D on it); Err(row) on a pivot of the
/// wrong sign or non-finite (positive expected at node rows, negative at multiplier rows).
pub(super) fn ldl(a: &mut [f64], m: usize) -> Result<(), usize> {
    let w = BW + 1;
    let mut tmp = [0.0; BW];
    // 1 / D of the last BW + 1 rows (row j at j % (BW + 1))
    let mut dinv = [0.0; BW + 1];
    for i in 0..m {
        let lo = i.saturating_sub(BW);
        for j in lo..i {
            // (two partial sums: the running sum was a chain of dependent multiply-adds)
            let (mut s0, mut s1) = (a[i * w + (i - j)], 0.0);
            let mut k = lo.max(j.saturating_sub(BW));
            while k + 1 < j {
                s0 -= tmp[k - lo] * a[j * w + (j - k)];
                s1 -= tmp[k + 1 - lo] * a[j * w + (j - k - 1)];
                k += 2;
            }
            if k < j {
                s0 -= tmp[k - lo] * a[j * w + (j - k)];
            }
            let s = s0 + s1;
            // tmp holds L[i][k] D[k] for k < j; L[i][j] = s / D[j]
            tmp[j - lo] = s;
            a[i * w + (i - j)] = s * dinv[j % (BW + 1)];
        }
        let mut d = a[i * w];
        for k in lo..i {
            d -= tmp[k - lo] * a[i * w + (i - k)];
        }
        let want_neg = i % 4 == 3 && i >= 7;
        if !d.is_finite() || d == 0.0 || (d < 0.0) != want_neg {
            return Err(i);
        }
        a[i * w] = d;
        dinv[i % (BW + 1)] = 1.0 / d;
    }
    Ok(())
}

/// Solves L D L^T x = b in place. Forward: each row's dot product with the solved entries in two independent
/// partial sums (the sequential chain of BW dependent multiply-adds per row was the solve's latency bound);
/// backward column-wise: each solved entry updates the rows above it.
pub(super) fn ldl_solve(a: &[f64], m: usize, b: &mut [f64]) {
    let w = BW + 1;
    for i in 0..m {
        let lo = i.saturating_sub(BW);
        let row = &a[i * w..i * w + w];
        let (mut s0, mut s1) = (0.0, 0.0);
        let mut k = lo;
        while k + 1 < i {
            s0 += row[i - k] * b[k];
            s1 += row[i - k - 1] * b[k + 1];
            k += 2;
        }
        if k < i {
            s0 += row[i - k] * b[k];
        }
        b[i] -= s0 + s1;
    }
    for i in 0..m {
        b[i] /= a[i * w];
    }
    for r in (1..m).rev() {
        let lo = r.saturating_sub(BW);
        let br = b[r];
        let row = &a[r * w..r * w + w];
        for i in lo..r {
            b[i] -= row[r - i] * br;
        }
    }
}

/// Symmetric tridiagonal solve (diagonal d, off-diagonal o[j] = A[j][j+1]) of r in place; tmp scratch.
pub(super) fn tridiag(d: &[f64], o: &[f64], r: &mut [f64], tmp: &mut [f64]) {
    let n = d.len();
    let mut piv = d[0];
    r[0] /= piv;
    for i in 1..n {
        tmp[i - 1] = o[i - 1] / piv;
        piv = d[i] - o[i - 1] * tmp[i - 1];
        r[i] = (r[i] - o[i - 1] * r[i - 1]) / piv;
    }
    for i in (0..n - 1).rev() {
        r[i] -= tmp[i] * r[i + 1];
    }
}

/// Scratch of the Newton bond finish: the full band (row i holds A[i][j] at i * WW + j + BW - i).
pub(super) struct BondNewton {
    a: Vec<f64>,
    m: usize,
}

#[inline]
fn at(i: usize, j: usize) -> usize {
    debug_assert!(i.abs_diff(j) <= BW);
    i * WW + j + BW - i
}

impl BondNewton {
    pub(super) fn new(m: usize) -> Self {
        BondNewton { a: vec![0.0; m * WW], m }
    }

    /// The non-symmetric KKT matrix from the unfactored symmetric band `sym` (row i holds A[i][i - d] at
    /// i * (BW + 1) + d; bond j's row at 4 j + 7) with bond row j replaced by (u_j + d_j) on its free nodes,
    /// factored by LU. Err(()) on a non-finite or zero pivot (the caller keeps the sweeps).
    pub(super) fn factor(&mut self, sym: &[f64], u: &[[f64; 3]], dx: &[[f64; 3]], free: &[bool]) -> Result<(), ()> {
        let m = self.m;
        let w = BW + 1;
        self.a.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..m {
            for d in 0..=BW.min(i) {
                let v = sym[i * w + d];
                self.a[at(i, i - d)] = v;
                self.a[at(i - d, i)] = v;
            }
        }
        for (j, uj) in u.iter().enumerate() {
            let r = 4 * j + 7;
            if !free[j] && !free[j + 1] {
                continue;
            }
            for c in 0..3 {
                let b = uj[c] + dx[j + 1][c] - dx[j][c];
                if free[j + 1] {
                    self.a[at(r, 4 * (j + 1) + c)] = b;
                }
                if free[j] {
                    self.a[at(r, 4 * j + c)] = -b;
                }
            }
        }
        band_lu::<BW>(&mut self.a, m).map_err(|_| ())
    }

    /// Solves the factored system in place.
    pub(super) fn solve(&self, b: &mut [f64]) {
        band_solve::<BW>(&self.a, self.m, b);
    }
}

/// Solves L U x = b in place, the factors of `band_lu::<W>` (rows of 2 W + 1 entries).
pub(super) fn band_solve<const W: usize>(a: &[f64], m: usize, b: &mut [f64]) {
    let ww = 2 * W + 1;
    for i in 0..m {
        let (lo, r) = (i.saturating_sub(W), i * ww + W - i);
        let s = dot_acc(&a[r + lo..r + i], &b[lo..i]);
        b[i] -= s;
    }
    for i in (0..m).rev() {
        let (hi, r) = ((i + W).min(m - 1), i * ww + W - i);
        let s = dot_acc(&a[r + i + 1..=r + hi], &b[i + 1..=hi]);
        b[i] = (b[i] - s) / a[r + i];
    }
}

/// The dot product of two equal slices with four partial sums (the band solves are bound by the latency of
/// one running sum: 2-3 x faster for W = 14).
#[inline]
fn dot_acc(x: &[f64], y: &[f64]) -> f64 {
    let mut s = [0.0; 4];
    let (xc, yc) = (x.chunks_exact(4), y.chunks_exact(4));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (u, v) in xc.zip(yc) {
        for c in 0..4 {
            s[c] += u[c] * v[c];
        }
    }
    let mut t = (s[0] + s[1]) + (s[2] + s[3]);
    for (u, v) in xr.iter().zip(yr) {
        t += u * v;
    }
    t
}

/// In-place band LU (unit L), no pivoting, of a band matrix of half-width W stored by rows of 2 W + 1 entries
/// (entry (i, j) at i (2 W + 1) + j + W - i): the bond Newton's (W = BW) and the step Newton's
/// (`implicit_newton`, W = 14) and the split step's node system's (`implicit_split_band`, W = 10)
/// factorisation; the rows of full length as fixed-size arrays (unrolled: ~2 x faster at W = 10, the same
/// operations in the same order). Err(row) on a zero or non-finite pivot.
#[inline(always)]
pub(super) fn band_lu<const W: usize>(a: &mut [f64], m: usize) -> Result<(), usize> {
    let ww = 2 * W + 1;
    for k in 0..m {
        let piv = a[k * ww + W];
        if !piv.is_finite() || piv == 0.0 {
            return Err(k);
        }
        let inv = 1.0 / piv;
        let end = (k + W).min(m - 1);
        let len = end - k;
        // row k's entries k + 1..=end, and below it rows k + 1..=end (row i starts at i * ww)
        let (head, tail) = a.split_at_mut((k + 1) * ww);
        let rowk = &head[k * ww + W + 1..k * ww + W + 1 + len];
        let full: Option<[f64; W]> = rowk.try_into().ok();
        for i in k + 1..=end {
            let ik = (i - k - 1) * ww + k + W - i;
            let l = tail[ik] * inv;
            tail[ik] = l;
            if l == 0.0 {
                continue; // the structural zeros of the step Newton's blocks
            }
            match &full {
                Some(r) => {
                    let x: &mut [f64; W] = (&mut tail[ik + 1..ik + 1 + W]).try_into().expect("a band row");
                    for t in 0..W {
                        x[t] -= l * r[t];
                    }
                }
                None => {
                    for (x, y) in tail[ik + 1..ik + 1 + len].iter_mut().zip(rowk) {
                        *x -= l * y;
                    }
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The banded LDL^T of a symmetric KKT-patterned matrix (positive node blocks, zero multiplier diagonals
    /// coupled to their neighbouring nodes, couplings up to BW apart) solves like a dense elimination.
    #[test]
    fn band_ldl_solves_a_kkt_patterned_system() {
        let nn = 6; // nodes
        let m = 4 * nn;
        let mut dense = vec![vec![0.0; m]; m];
        let mut band = vec![0.0; m * (BW + 1)];
        let mut rng = crate::rng::Stream::new(3, 1, 0);
        let put = |band: &mut Vec<f64>, d: &mut Vec<Vec<f64>>, i: usize, j: usize, v: f64| {
            let (a, b) = if i >= j { (i, j) } else { (j, i) };
            band[a * (BW + 1) + (a - b)] += v;
            d[i][j] += v;
            if i != j {
                d[j][i] += v;
            }
        };
        put(&mut band, &mut dense, 3, 3, 1.0);
        for k in 0..nn {
            for r in 0..3 {
                put(&mut band, &mut dense, 4 * k + r, 4 * k + r, 2.0 + rng.uniform());
                if k + 2 < nn {
                    put(&mut band, &mut dense, 4 * (k + 2) + r, 4 * k + r, 0.2 * (rng.uniform() - 0.5));
                }
                if k + 1 < nn {
                    put(&mut band, &mut dense, 4 * (k + 1) + r, 4 * k + r, 0.3 * (rng.uniform() - 0.5));
                    // bond k: rows 4k + 7 coupled to nodes k and k + 1
                    let u = rng.uniform() - 0.3;
                    put(&mut band, &mut dense, 4 * k + 7, 4 * (k + 1) + r, u);
                    put(&mut band, &mut dense, 4 * k + 7, 4 * k + r, -u);
                }
            }
        }
        let b: Vec<f64> = (0..m).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut x = b.clone();
        ldl(&mut band, m).expect("factorisable");
        ldl_solve(&band, m, &mut x);
        for i in 0..m {
            let r: f64 = (0..m).map(|j| dense[i][j] * x[j]).sum::<f64>() - b[i];
            assert!(r.abs() < 1e-12, "row {i}: residual {r}");
        }
    }

    /// The LU of the bond-linearised KKT matrix solves like a dense elimination of the same matrix.
    #[test]
    fn bond_newton_matrix_solves_like_a_dense_elimination() {
        let nn = 6;
        let m = 4 * nn;
        let w = BW + 1;
        let mut rng = crate::rng::Stream::new(4, 1, 0);
        let mut sym = vec![0.0; m * w];
        let mut dense = vec![vec![0.0; m]; m];
        let put = |sym: &mut Vec<f64>, d: &mut Vec<Vec<f64>>, i: usize, j: usize, v: f64| {
            let (i, j) = if i >= j { (i, j) } else { (j, i) };
            sym[i * w + (i - j)] += v;
            d[i][j] += v;
            if i != j {
                d[j][i] += v;
            }
        };
        put(&mut sym, &mut dense, 3, 3, 1.0);
        let u: Vec<[f64; 3]> = (0..nn - 1).map(|_| [rng.uniform() - 0.3, rng.uniform() - 0.5, 0.8]).collect();
        let dx: Vec<[f64; 3]> = (0..nn).map(|_| [0.2 * rng.uniform(), -0.1 * rng.uniform(), 0.1 * rng.uniform()]).collect();
        for k in 0..nn {
            for r in 0..3 {
                put(&mut sym, &mut dense, 4 * k + r, 4 * k + r, 2.0 + rng.uniform());
                if k + 1 < nn {
                    put(&mut sym, &mut dense, 4 * (k + 1) + r, 4 * k + r, 0.3 * (rng.uniform() - 0.5));
                    put(&mut sym, &mut dense, 4 * k + 7, 4 * (k + 1) + r, u[k][r]);
                    put(&mut sym, &mut dense, 4 * k + 7, 4 * k + r, -u[k][r]);
                }
            }
        }
        // the rows of the linearised bonds: u + d in row 4 j + 7 (columns keep u)
        for j in 0..nn - 1 {
            for c in 0..3 {
                let b = u[j][c] + dx[j + 1][c] - dx[j][c];
                dense[4 * j + 7][4 * (j + 1) + c] = b;
                dense[4 * j + 7][4 * j + c] = -b;
            }
        }
        let free = vec![true; nn];
        let mut bn = BondNewton::new(m);
        bn.factor(&sym, &u, &dx, &free).expect("factorisable");
        let b: Vec<f64> = (0..m).map(|i| (i as f64 * 0.53).cos()).collect();
        let mut x = b.clone();
        bn.solve(&mut x);
        for i in 0..m {
            let r: f64 = (0..m).map(|j| dense[i][j] * x[j]).sum::<f64>() - b[i];
            assert!(r.abs() < 1e-12, "row {i}: residual {r}");
        }
    }
}

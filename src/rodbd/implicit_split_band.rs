//! The band kernels of the split step's node solve (`implicit_split_nodes`): the node-multiplier system's
//! half-width W4 = 10 (node k at 4k..4k+2, bond k - 1's multiplier at 4k + 3), stored by rows of 2 W4 + 1
//! entries (entry (i, j) at `at4(i, j)`). The LU without pivoting, its solve and its selected inversion (the
//! band of the inverse, which the step-metric force reads) are a third of a step's time (session 11), and each
//! is bound less by its multiply-adds than by chains of dependent ones: the kernels are written so that the
//! operations that wait on each other are few (fixed-size rows, column-wise substitution, the inverse's two
//! parts as sums of contiguous rows, one division per row).

/// Half bandwidth of the node-multiplier system.
pub(super) const W4: usize = 10;
pub(super) const WW4: usize = 2 * W4 + 1;

#[inline]
pub(super) fn at4(i: usize, j: usize) -> usize {
    debug_assert!(i.abs_diff(j) <= W4);
    i * WW4 + j + W4 - i
}

/// `implicit_band::band_lu::<W4>`, compiled a second time for AVX2 (chosen at run time; no FMA, so the same
/// bits). Err(row) on a zero or non-finite pivot.
pub(super) fn band_lu4(a: &mut [f64], m: usize) -> Result<(), usize> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked at run time)
        return unsafe { band_lu4_avx2(a, m) };
    }
    band_lu4_body(a, m)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn band_lu4_avx2(a: &mut [f64], m: usize) -> Result<(), usize> {
    band_lu4_body(a, m)
}

#[inline(always)]
fn band_lu4_body(a: &mut [f64], m: usize) -> Result<(), usize> {
    super::implicit_band::band_lu::<W4>(a, m)
}

/// Solves L U x = b in place with the factors of `band_lu4`, column-wise: each solved entry is subtracted from
/// the rows that need it at once, so that the next entry waits on one multiply-add, not on a row's dot product.
pub(super) fn band_solve4(lu: &[f64], m: usize, b: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked at run time)
        return unsafe { band_solve4_avx2(lu, m, b) };
    }
    band_solve4_body(lu, m, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn band_solve4_avx2(lu: &[f64], m: usize, b: &mut [f64]) {
    band_solve4_body(lu, m, b)
}

#[inline(always)]
fn band_solve4_body(lu: &[f64], m: usize, b: &mut [f64]) {
    for k in 0..m {
        let bk = b[k];
        for i in k + 1..=(k + W4).min(m - 1) {
            b[i] -= lu[at4(i, k)] * bk;
        }
    }
    for i in (0..m).rev() {
        let bi = b[i] / lu[at4(i, i)];
        b[i] = bi;
        for r in i.saturating_sub(W4)..i {
            b[r] -= lu[at4(r, i)] * bi;
        }
    }
}

/// The band of Z = A^-1 from the band LU of A (`band_lu4`) into `z`, and of Z^T into `zt` (scratch, the same
/// layout), by rows from the last (Takahashi's recurrences; every entry read lies in the band): the upper part
/// of row i from the rows below it, z[i][j] = -(1/d_i) sum_k U[i][k] z[k][j], the lower part of column i from
/// the columns right of it, z[j][i] = -sum_k L[k][i] z[j][k] (k, j in i + 1..=i + W4), then
/// z[i][i] = (1 - sum_k U[i][k] z[k][i]) / d_i. Both parts are sums of contiguous rows (of Z and of Z^T): the
/// lower part as dot products along Z's rows was a tenth of the multiply-adds in dependent chains.
pub(super) fn band_inverse4(lu: &[f64], m: usize, z: &mut [f64], zt: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked at run time)
        return unsafe { band_inverse4_avx2(lu, m, z, zt) };
    }
    band_inverse4_body(lu, m, z, zt)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn band_inverse4_avx2(lu: &[f64], m: usize, z: &mut [f64], zt: &mut [f64]) {
    band_inverse4_body(lu, m, z, zt)
}

#[inline(always)]
fn band_inverse4_body(lu: &[f64], m: usize, z: &mut [f64], zt: &mut [f64]) {
    for i in (0..m).rev() {
        let hi = (i + W4).min(m - 1);
        let len = hi - i;
        let dinv = 1.0 / lu[at4(i, i)];
        let mut urow = [0.0; W4];
        urow[..len].copy_from_slice(&lu[at4(i, i + 1)..at4(i, i + 1) + len]);
        let mut lcol = [0.0; W4];
        for (t, k) in (i + 1..=hi).enumerate() {
            lcol[t] = lu[at4(k, i)];
        }
        let (mut up, mut low) = ([0.0; W4], [0.0; W4]);
        if len == W4 {
            // the full-length rows (all but the last W4): fixed-size, unrolled
            for t in 0..W4 {
                let a = at4(i + 1 + t, i + 1);
                let zk: &[f64; W4] = z[a..a + W4].try_into().expect("a band row");
                let ztk: &[f64; W4] = zt[a..a + W4].try_into().expect("a band row");
                for c in 0..W4 {
                    up[c] += urow[t] * zk[c];
                    low[c] += lcol[t] * ztk[c];
                }
            }
        } else {
            for t in 0..len {
                let a = at4(i + 1 + t, i + 1);
                for c in 0..len {
                    up[c] += urow[t] * z[a + c];
                    low[c] += lcol[t] * zt[a + c];
                }
            }
        }
        let mut s = 0.0;
        for c in 0..len {
            let (u, l) = (-up[c] * dinv, -low[c]);
            z[at4(i, i + 1 + c)] = u;
            zt[at4(i + 1 + c, i)] = u;
            z[at4(i + 1 + c, i)] = l;
            zt[at4(i, i + 1 + c)] = l;
            s += urow[c] * l;
        }
        let d = (1.0 - s) * dinv;
        z[at4(i, i)] = d;
        zt[at4(i, i)] = d;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Stream;

    /// A non-symmetric band matrix of the node-multiplier pattern (3 x 3 node blocks coupled up to two nodes
    /// apart, bond rows with zero diagonal bordering their two nodes), its dense copy.
    fn pattern(nodes: usize, seed: u64) -> (usize, Vec<f64>, Vec<Vec<f64>>) {
        let m = 4 * nodes;
        let mut rng = Stream::new(seed, 0, 0);
        let mut dense = vec![vec![0.0; m]; m];
        for k in 0..nodes {
            for l in k.saturating_sub(2)..(k + 3).min(nodes) {
                for r in 0..3 {
                    for c in 0..3 {
                        dense[4 * k + r][4 * l + c] = 0.3 * rng.normal() + if k == l && r == c { 8.0 } else { 0.0 };
                    }
                }
            }
            if k == 0 {
                dense[3][3] = 1.0;
                continue;
            }
            let row = 4 * k + 3;
            for (node, sg) in [(k, 1.0), (k - 1, -1.0)] {
                for c in 0..3 {
                    let v = sg * (0.5 + 0.2 * rng.normal());
                    dense[4 * node + c][row] = v;
                    dense[row][4 * node + c] = v + 0.05 * rng.normal();
                }
            }
        }
        let mut band = vec![0.0; m * WW4];
        for i in 0..m {
            for j in i.saturating_sub(W4)..=(i + W4).min(m - 1) {
                band[at4(i, j)] = dense[i][j];
            }
        }
        (m, band, dense)
    }

    /// Gauss-Jordan inverse with partial pivoting (the reference).
    fn dense_inverse(a: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let m = a.len();
        let mut w: Vec<Vec<f64>> = a.iter().enumerate().map(|(i, r)| {
            let mut r = r.clone();
            r.extend((0..m).map(|j| if i == j { 1.0 } else { 0.0 }));
            r
        }).collect();
        for c in 0..m {
            let p = (c..m).max_by(|&x, &y| w[x][c].abs().total_cmp(&w[y][c].abs())).expect("rows");
            w.swap(c, p);
            let d = w[c][c];
            w[c].iter_mut().for_each(|v| *v /= d);
            for r in (0..m).filter(|&r| r != c) {
                let f = w[r][c];
                let pivot_row = w[c].clone();
                w[r].iter_mut().zip(&pivot_row).for_each(|(v, p)| *v -= f * p);
            }
        }
        w.into_iter().map(|r| r[m..].to_vec()).collect()
    }

    /// The LU solve and the selected inversion equal a dense pivoted elimination (to 1e-12 of the largest
    /// entry), on matrices long enough for full and short rows, the band of Z complete.
    #[test]
    fn band_solve_and_selected_inverse_equal_dense_elimination() {
        for (nodes, seed) in [(4, 1), (9, 2), (20, 3)] {
            let (m, mut band, dense) = pattern(nodes, seed);
            let inv = dense_inverse(&dense);
            band_lu4(&mut band, m).expect("factorisable");
            let (mut z, mut zt) = (vec![0.0; m * WW4], vec![0.0; m * WW4]);
            band_inverse4(&band, m, &mut z, &mut zt);
            let scale = inv.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
            for i in 0..m {
                for j in i.saturating_sub(W4)..=(i + W4).min(m - 1) {
                    assert!((z[at4(i, j)] - inv[i][j]).abs() < 1e-12 * scale, "{nodes} nodes: Z({i}, {j})");
                    assert_eq!(zt[at4(j, i)], z[at4(i, j)], "{nodes} nodes: Z^T ({j}, {i})");
                }
            }
            let mut rng = Stream::new(seed, 1, 0);
            let rhs: Vec<f64> = (0..m).map(|_| rng.normal()).collect();
            let mut x = rhs.clone();
            band_solve4(&band, m, &mut x);
            for i in 0..m {
                let want: f64 = (0..m).map(|j| inv[i][j] * rhs[j]).sum();
                assert!((x[i] - want).abs() < 1e-12 * scale * m as f64, "{nodes} nodes: x[{i}] {} vs {want}", x[i]);
            }
        }
    }
}

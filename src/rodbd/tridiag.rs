//! Tridiagonal solves of the explicit step's bond projection (`constraints::project`) and of its Fixman metric:
//! Thomas, its two-ended (twisted) form and the cyclic one (moved here from `constraints`, session 8).

/// Thomas' algorithm: solves the tridiagonal system (lo, di, up) x = rhs in place; `tmp` is scratch (n).
#[inline]
pub(super) fn thomas(lo: &[f64], di: &[f64], up: &[f64], rhs: &mut [f64], tmp: &mut [f64]) {
    let n = di.len();
    let mut piv = 1.0 / di[0];
    tmp[0] = up[0] * piv;
    rhs[0] *= piv;
    for i in 1..n {
        piv = 1.0 / (di[i] - lo[i] * tmp[i - 1]);
        tmp[i] = up[i] * piv;
        rhs[i] = (rhs[i] - lo[i] * rhs[i - 1]) * piv;
    }
    for i in (0..n - 1).rev() {
        rhs[i] -= tmp[i] * rhs[i + 1];
    }
}

/// Solves the tridiagonal system as `thomas` does, eliminating from both ends at once and meeting in the
/// middle (a twisted factorisation): the two recurrences, each a chain of divisions, are independent and
/// overlap, which halves the latency of the solve (the projection's Newton step is latency-bound). Equal to
/// `thomas` up to rounding. `tmp` and `w` are scratch (n).
#[inline]
pub(super) fn thomas_twisted(lo: &[f64], di: &[f64], up: &[f64], rhs: &mut [f64], tmp: &mut [f64], w: &mut [f64]) {
    let n = di.len();
    if n < 4 {
        return thomas(lo, di, up, rhs, tmp);
    }
    let m = n / 2;
    // top: rows 0..m-1 become x_i + tmp_i x_{i+1} = rhs_i; bottom: rows n-1..m+1 become x_i + w_i x_{i-1} = rhs_i
    let mut pa = 1.0 / di[0];
    tmp[0] = up[0] * pa;
    rhs[0] *= pa;
    let mut pb = 1.0 / di[n - 1];
    w[n - 1] = lo[n - 1] * pb;
    rhs[n - 1] *= pb;
    let (top, bot) = (m - 1, n - 2 - m); // remaining rows of each sweep
    for k in 1..=top.max(bot) {
        if k <= top {
            let i = k;
            pa = 1.0 / (di[i] - lo[i] * tmp[i - 1]);
            tmp[i] = up[i] * pa;
            rhs[i] = (rhs[i] - lo[i] * rhs[i - 1]) * pa;
        }
        if k <= bot {
            let i = n - 1 - k;
            pb = 1.0 / (di[i] - up[i] * w[i + 1]);
            w[i] = lo[i] * pb;
            rhs[i] = (rhs[i] - up[i] * rhs[i + 1]) * pb;
        }
    }
    // row m with x_{m-1} = rhs_{m-1} - tmp_{m-1} x_m and x_{m+1} = rhs_{m+1} - w_{m+1} x_m
    rhs[m] = (rhs[m] - lo[m] * rhs[m - 1] - up[m] * rhs[m + 1]) / (di[m] - lo[m] * tmp[m - 1] - up[m] * w[m + 1]);
    for k in 1..=m.max(n - 1 - m) {
        if k <= m {
            let i = m - k;
            rhs[i] -= tmp[i] * rhs[i + 1];
        }
        if m + k < n {
            let i = m + k;
            rhs[i] -= w[i] * rhs[i - 1];
        }
    }
}

/// Solves the cyclic tridiagonal system (corners lo[0] at (0, n-1) and up[n-1] at (n-1, 0)) by
/// Sherman-Morrison on `thomas`.
#[inline]
pub(super) fn cyclic_thomas(lo: &mut [f64], di: &mut [f64], up: &mut [f64], rhs: &mut [f64], tmp: &mut [f64], w: &mut [f64]) {
    let n = di.len();
    let (alpha, beta) = (up[n - 1], lo[0]); // A[n-1][0], A[0][n-1]
    let gamma = -di[0];
    di[0] -= gamma;
    di[n - 1] -= alpha * beta / gamma;
    lo[0] = 0.0;
    up[n - 1] = 0.0;
    thomas(lo, di, up, rhs, tmp);
    w.iter_mut().for_each(|v| *v = 0.0);
    w[0] = gamma;
    w[n - 1] = alpha;
    thomas(lo, di, up, w, tmp);
    let fact = (rhs[0] + beta * rhs[n - 1] / gamma) / (1.0 + w[0] + beta * w[n - 1] / gamma);
    for i in 0..n {
        rhs[i] -= fact * w[i];
    }
}

#[cfg(test)]
mod solver_tests {
    use super::{thomas, thomas_twisted};

    #[test]
    fn twisted_thomas_solves_as_thomas() {
        let mut rng = crate::rng::Stream::new(3, 0, 0);
        for n in 1..12 {
            let lo: Vec<f64> = (0..n).map(|i| if i > 0 { rng.uniform() - 0.5 } else { 0.0 }).collect();
            let up: Vec<f64> = (0..n).map(|i| if i + 1 < n { rng.uniform() - 0.5 } else { 0.0 }).collect();
            let di: Vec<f64> = (0..n).map(|_| 1.5 + rng.uniform()).collect();
            let b: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
            let (mut x1, mut x2, mut t, mut w) = (b.clone(), b.clone(), vec![0.0; n], vec![0.0; n]);
            thomas(&lo, &di, &up, &mut x1, &mut t);
            thomas_twisted(&lo, &di, &up, &mut x2, &mut t, &mut w);
            for i in 0..n {
                // the residual of the twisted solution, and its agreement with thomas
                let mut r = di[i] * x2[i] - b[i];
                if i > 0 {
                    r += lo[i] * x2[i - 1];
                }
                if i + 1 < n {
                    r += up[i] * x2[i + 1];
                }
                assert!(r.abs() < 1e-14 && (x1[i] - x2[i]).abs() < 1e-14, "n = {n}, row {i}: {r:e}");
            }
        }
    }
}

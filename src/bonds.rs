//! Bond-length constraints of bead chains, shared by the bead-rod BD (`bd`) and the Brownian rod (`rodbd`):
//! the rows of the Newton system that puts trial positions back on |r_{i+1} - r_i| = b.
use crate::chain::dot;

/// Residual rows of the bond constraints after moving the trial beads `y` (n + 1) by the constraint forces
/// along the old bond directions `u` (n) with multipliers `lam` (n): with
/// d_i = y_{i+1} - y_i - 2 lam_i u_i + lam_{i+1} u_{i+1} + lam_{i-1} u_{i-1}, the residual g_i = |d_i|^2 - b^2
/// goes to `rhs` (as -g_i) and the tridiagonal Jacobian dg_i/dlam to `lo`, `di`, `up`.
/// Returns max_i |g_i| / b^2 (non-finite if a position is).
pub fn residual_rows(y: &[[f64; 3]], u: &[[f64; 3]], lam: &[f64], b2: f64, rhs: &mut [f64], di: &mut [f64],
                     lo: &mut [f64], up: &mut [f64]) -> f64 {
    let n = u.len();
    let mut resid: f64 = 0.0;
    for i in 0..n {
        let mut d = [0.0; 3];
        for a in 0..3 {
            d[a] = y[i + 1][a] - y[i][a] - 2.0 * lam[i] * u[i][a];
            if i + 1 < n {
                d[a] += lam[i + 1] * u[i + 1][a];
            }
            if i > 0 {
                d[a] += lam[i - 1] * u[i - 1][a];
            }
        }
        let g = dot(&d, &d) - b2;
        resid = resid.max(g.abs() / b2);
        rhs[i] = -g;
        di[i] = -4.0 * dot(&d, &u[i]);
        lo[i] = if i > 0 { 2.0 * dot(&d, &u[i - 1]) } else { 0.0 };
        up[i] = if i + 1 < n { 2.0 * dot(&d, &u[i + 1]) } else { 0.0 };
    }
    resid
}

/// Leading and trailing minor ratios of the bond metric G = tridiag(-c, 2, -c) (n x n, c the n - 1 cosines
/// between neighbouring bonds), for the Fixman correction: r_0 = 2, r_i = 2 - c_{i-1}^2 / r_{i-1};
/// s_{n-1} = 2, s_k = 2 - c_k^2 / s_{k+1}; then (G^-1)_{i,i+1} = c_i / (r_i s_{i+1} - c_i^2).
pub fn metric_minors(c: &[f64], r: &mut [f64], s: &mut [f64]) {
    let n = c.len() + 1;
    r[0] = 2.0;
    for i in 1..n {
        r[i] = 2.0 - c[i - 1] * c[i - 1] / r[i - 1];
    }
    s[n - 1] = 2.0;
    for k in (0..n - 1).rev() {
        s[k] = 2.0 - c[k] * c[k] / s[k + 1];
    }
}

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

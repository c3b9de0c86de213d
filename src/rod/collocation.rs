//! The compressed Hermite-Simpson collocation of the rod BVP: stages, interval residual rows, the interval
//! blocks of the Newton matrix (and its LU straight from the states) and the interpolant's defect.

use super::lu::{AbdLu, Singular, NB};
use super::{jacobian_point, rhs_point, Mat, Material, State, NS};

/// Nodal derivatives F, midpoint states Ym and midpoint derivatives Fm of the compressed Hermite-Simpson
/// scheme; with a load g (per node, scaled) the midpoint takes the mean of the nodal loads.
pub struct Stages {
    pub f: Vec<State>,
    pub ym: Vec<State>,
    pub fm: Vec<State>,
}

pub fn stages(y: &[State], nodes: &[Material], mids: &[Material], h: &[f64], g: Option<&[[f64; 3]]>) -> Stages {
    let m = y.len();
    let mut f: Vec<State> = y.iter().zip(nodes).map(|(s, mat)| rhs_point(s, mat)).collect();
    if let Some(g) = g {
        for (fi, gi) in f.iter_mut().zip(g) {
            for c in 0..3 {
                fi[7 + c] -= gi[c];
            }
        }
    }
    let mut ym = Vec::with_capacity(m.saturating_sub(1));
    let mut fm = Vec::with_capacity(m.saturating_sub(1));
    for i in 0..m.saturating_sub(1) {
        let h8 = h[i] / 8.0;
        let mut s = [0.0; NS];
        for c in 0..NS {
            s[c] = 0.5 * (y[i][c] + y[i + 1][c]) + h8 * (f[i][c] - f[i + 1][c]);
        }
        let mut d = rhs_point(&s, &mids[i]);
        if let Some(g) = g {
            for c in 0..3 {
                d[7 + c] -= 0.5 * (g[i][c] + g[i + 1][c]);
            }
        }
        ym.push(s);
        fm.push(d);
    }
    Stages { f, ym, fm }
}

/// The interval rows y_{i+1} - y_i - h/6 (f_i + 4 f_m + f_{i+1}), interval-major.
pub fn interval_residual(y: &[State], st: &Stages, h: &[f64], out: &mut [f64]) {
    for i in 0..st.fm.len() {
        let h6 = h[i] / 6.0;
        for c in 0..NS {
            out[NS * i + c] = y[i + 1][c] - y[i][c] - h6 * (st.f[i][c] + 4.0 * st.fm[i][c] + st.f[i + 1][c]);
        }
    }
}

/// Inner indices k of the products Jm J, per row i of Jm: Jm[i][k] J[k][.] can be non-zero only for these
/// (r' depends on q; q' on q and M; M' on q and N; the rows of N' are zero and so is J[k] for k in N).
const INNER_R: &[usize] = &[3, 4, 5, 6];
const INNER_Q: &[usize] = &[3, 4, 5, 6, 10, 11, 12];

#[inline]
fn inner_indices(i: usize) -> &'static [usize] {
    match i {
        3..=6 => INNER_Q,
        7..=9 => &[],
        _ => INNER_R,
    }
}

/// Interval blocks A_i = dR_i/dy_i, B_i = dR_i/dy_{i+1} with the nodal and midpoint Jacobians J, Jm.
pub struct Blocks {
    pub a: Vec<Mat>,
    pub b: Vec<Mat>,
    pub j: Vec<Mat>,
    pub jm: Vec<Mat>,
}

pub fn interval_blocks(y: &[State], ym: &[State], nodes: &[Material], mids: &[Material], h: &[f64]) -> Blocks {
    let j: Vec<Mat> = y.iter().zip(nodes).map(|(s, m)| jacobian_point(s, m)).collect();
    let jm: Vec<Mat> = ym.iter().zip(mids).map(|(s, m)| jacobian_point(s, m)).collect();
    let (a, b) = (0..jm.len()).map(|i| block_pair(&j[i], &j[i + 1], &jm[i], h[i])).unzip();
    Blocks { a, b, j, jm }
}

/// A_i = -I - h/6 J_i - h/3 J_m - h^2/12 J_m J_i and B_i = I - h/6 J_{i+1} - h/3 J_m + h^2/12 J_m J_{i+1}.
/// Only the rows of r, q, M and the columns of q, N, M differ from +-I (J has zero N rows, zero r columns).
#[inline]
pub fn block_pair(ji: &Mat, jn: &Mat, jm: &Mat, h: f64) -> (Mat, Mat) {
    let (h6, h3, h12) = (h / 6.0, h / 3.0, h * h / 12.0);
    let mut a = [[0.0; NS]; NS];
    let mut b = [[0.0; NS]; NS];
    for r in 0..NS {
        a[r][r] = -1.0;
        b[r][r] = 1.0;
        if (7..10).contains(&r) {
            continue;
        }
        let mut pa = [0.0; NS - 3];
        let mut pb = [0.0; NS - 3];
        for &k in inner_indices(r) {
            let c = jm[r][k];
            for ((x, y), (u, v)) in pa.iter_mut().zip(pb.iter_mut()).zip(ji[k][3..].iter().zip(&jn[k][3..])) {
                *x += c * u;
                *y += c * v;
            }
        }
        for col in 3..NS {
            let e = (r == col) as u8 as f64;
            a[r][col] = -e - h6 * ji[r][col] - h3 * jm[r][col] - h12 * pa[col - 3];
            b[r][col] = e - h6 * jn[r][col] - h3 * jm[r][col] + h12 * pb[col - 3];
        }
    }
    (a, b)
}

/// LU of the Newton matrix straight from the states: the interval blocks are built one interval at a time
/// next to the elimination that consumes them (no arrays of blocks); `keep_jm` also returns the midpoint
/// Jacobians (the load block needs them).
#[allow(clippy::too_many_arguments)]
pub fn factor_collocation(y: &[State], ym: &[State], nodes: &[Material], mids: &[Material], h: &[f64],
                          ba: &[[f64; NS]; NB], bb: &[[f64; NS]; NS - NB], keep_jm: bool)
                          -> Result<(AbdLu, Vec<Mat>), Singular> {
    let mut jms = Vec::new();
    let mut ji = jacobian_point(&y[0], &nodes[0]);
    let lu = AbdLu::factor_with(ba, bb, ym.len(), |i| {
        let jn = jacobian_point(&y[i + 1], &nodes[i + 1]);
        let jm = jacobian_point(&ym[i], &mids[i]);
        let blocks = block_pair(&ji, &jn, &jm, h[i]);
        if keep_jm {
            jms.push(jm);
        }
        ji = jn;
        blocks
    })?;
    Ok((lu, jms))
}

/// h times the max defect |S' - f(S)| of the cubic Hermite interpolant at s_i + tau h, tau = 1/4, 3/4, per
/// interval; `at` holds the materials at those points (all intervals for tau = 1/4, then for 3/4).
pub fn defect(y: &[State], f: &[State], h: &[f64], at: &[Material], g: Option<&[[f64; 3]]>) -> Vec<f64> {
    let m = h.len();
    let mut out = vec![0.0f64; m];
    for (t, tau) in [0.25f64, 0.75].iter().enumerate() {
        let tau = *tau;
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let (h00, h10, h01, h11) = (2.0 * t3 - 3.0 * t2 + 1.0, t3 - 2.0 * t2 + tau, -2.0 * t3 + 3.0 * t2, t3 - t2);
        let (d00, d10, d01, d11) = (6.0 * t2 - 6.0 * tau, 3.0 * t2 - 4.0 * tau + 1.0, -6.0 * t2 + 6.0 * tau, 3.0 * t2 - 2.0 * tau);
        for i in 0..m {
            let hi = h[i];
            let mut s = [0.0; NS];
            let mut ds = [0.0; NS];
            for c in 0..NS {
                s[c] = h00 * y[i][c] + h10 * hi * f[i][c] + h01 * y[i + 1][c] + h11 * hi * f[i + 1][c];
                ds[c] = (d00 * y[i][c] + d01 * y[i + 1][c]) / hi + d10 * f[i][c] + d11 * f[i + 1][c];
            }
            let mut fs = rhs_point(&s, &at[t * m + i]);
            if let Some(g) = g {
                for c in 0..3 {
                    fs[7 + c] -= (1.0 - tau) * g[i][c] + tau * g[i + 1][c];
                }
            }
            // NaN propagates (as in NumPy's max) so that a broken state cannot pass for an accurate one
            let d = (0..NS).map(|c| (ds[c] - fs[c]).abs()).fold(out[i], nan_max);
            out[i] = d;
        }
    }
    for (o, hi) in out.iter_mut().zip(h) {
        *o *= hi;
    }
    out
}

#[inline]
fn nan_max(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

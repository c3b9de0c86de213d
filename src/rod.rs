//! The 13-state rod boundary-value problem (docs/rod_equations.md, docs/rod_solver.md): local right-hand
//! side with its analytic Jacobian, the compressed Hermite-Simpson residual, the interval blocks of the
//! Newton matrix, the interpolant's defect (error estimate) and an LU of the almost-block-diagonal
//! Newton matrix.
//!
//! `python/dnarod/rod/equations.py` and `python/dnarod/bvp/collocation.py` hold the NumPy reference; the
//! arithmetic here follows it operation by operation so that both agree to rounding. State layout per node:
//! r (0..3), q = (w, x, y, z) (3..7), N (7..10), M (10..13), all dimensionless, N and M in lab components.

pub const NS: usize = 13;
pub type State = [f64; NS];
pub type Mat = [[f64; NS]; NS];

/// Coefficient c of the norm-restoring term c (1 - |q|^2) q; equals `equations.QUAT_STABILISATION`.
pub const QUAT_STABILISATION: f64 = 1.0;

/// Rigidities B = (A1, A2, C) / A and intrinsic strains u0 at one point.
#[derive(Clone, Copy, Debug)]
pub struct Material {
    pub b: [f64; 3],
    pub u0: [f64; 3],
}

/// Quadratic form of the rotation (unnormalised) and |q|^2.
#[inline]
fn quadratic_frame(w: f64, x: f64, y: f64, z: f64) -> ([[f64; 3]; 3], f64) {
    let (ww, xx, yy, zz) = (w * w, x * x, y * y, z * z);
    let (xy, xz, yz, wx, wy, wz) = (x * y, x * z, y * z, w * x, w * y, w * z);
    let r = [
        [ww + xx - yy - zz, 2.0 * (xy - wz), 2.0 * (xz + wy)],
        [2.0 * (xy + wz), ww - xx + yy - zz, 2.0 * (yz - wx)],
        [2.0 * (xz - wy), 2.0 * (yz + wx), ww - xx - yy + zz],
    ];
    (r, ww + xx + yy + zz)
}

/// R(q) with columns d1, d2, d3, divided by |q|^2 so that it is orthonormal for any q != 0.
#[inline]
pub fn frame(q: &[f64]) -> [[f64; 3]; 3] {
    let (mut r, n2) = quadratic_frame(q[0], q[1], q[2], q[3]);
    for row in r.iter_mut() {
        for v in row.iter_mut() {
            *v /= n2;
        }
    }
    r
}

/// Body strains u = B^-1 R^T M + u0.
#[inline]
fn strains(r: &[[f64; 3]; 3], m: &[f64], mat: &Material) -> [f64; 3] {
    let mut u = [0.0; 3];
    for k in 0..3 {
        let mb = r[0][k] * m[0] + r[1][k] * m[1] + r[2][k] * m[2];
        u[k] = mb / mat.b[k] + mat.u0[k];
    }
    u
}

/// Bend and twist energy densities 1/2 (A1 k1^2 + A2 k2^2) and 1/2 C w^2 of the strain deviations.
pub fn energy_densities(y: &State, mat: &Material) -> (f64, f64) {
    let r = frame(&y[3..7]);
    let u = strains(&r, &y[10..13], mat);
    let du = [u[0] - mat.u0[0], u[1] - mat.u0[1], u[2] - mat.u0[2]];
    (0.5 * (mat.b[0] * du[0] * du[0] + mat.b[1] * du[1] * du[1]), 0.5 * mat.b[2] * du[2] * du[2])
}

/// dY/ds of one state without the external load (the caller subtracts the load from the N rows).
pub fn rhs_point(y: &State, mat: &Material) -> State {
    let (w, x, yq, z) = (y[3], y[4], y[5], y[6]);
    let r = frame(&y[3..7]);
    let u = strains(&r, &y[10..13], mat);
    let (u1, u2, u3) = (u[0], u[1], u[2]);
    let d3 = [r[0][2], r[1][2], r[2][2]];
    let n = &y[7..10];
    let stab = QUAT_STABILISATION * (1.0 - (w * w + x * x + yq * yq + z * z));
    let mut out = [0.0; NS];
    out[0] = d3[0];
    out[1] = d3[1];
    out[2] = d3[2];
    out[3] = 0.5 * (-x * u1 - yq * u2 - z * u3) + stab * w;
    out[4] = 0.5 * (w * u1 + yq * u3 - z * u2) + stab * x;
    out[5] = 0.5 * (w * u2 - x * u3 + z * u1) + stab * yq;
    out[6] = 0.5 * (w * u3 + x * u2 - yq * u1) + stab * z;
    out[10] = n[1] * d3[2] - n[2] * d3[1];
    out[11] = n[2] * d3[0] - n[0] * d3[2];
    out[12] = n[0] * d3[1] - n[1] * d3[0];
    out
}

/// Analytic Jacobian d rhs_point / dy (row: component of the derivative, column: state component).
///
/// The columns of r are zero and so are the rows of N (no load); the quaternion columns differentiate
/// R = Rq / |q|^2 as (dRq/dq_j - 2 q_j R) / |q|^2.
pub fn jacobian_point(y: &State, mat: &Material) -> Mat {
    let q = [y[3], y[4], y[5], y[6]];
    let (w, x, yq, z) = (q[0], q[1], q[2], q[3]);
    let (rq, n2) = quadratic_frame(w, x, yq, z);
    let mut r = rq;
    for row in r.iter_mut() {
        for v in row.iter_mut() {
            *v /= n2;
        }
    }
    let m = [y[10], y[11], y[12]];
    let n = [y[7], y[8], y[9]];
    let u = strains(&r, &m, mat);
    // dRq / dq_j, for j = w, x, y, z
    let drq: [[[f64; 3]; 3]; 4] = [
        [[2.0 * w, -2.0 * z, 2.0 * yq], [2.0 * z, 2.0 * w, -2.0 * x], [-2.0 * yq, 2.0 * x, 2.0 * w]],
        [[2.0 * x, 2.0 * yq, 2.0 * z], [2.0 * yq, -2.0 * x, -2.0 * w], [2.0 * z, 2.0 * w, -2.0 * x]],
        [[-2.0 * yq, 2.0 * x, 2.0 * w], [2.0 * x, 2.0 * yq, 2.0 * z], [-2.0 * w, 2.0 * z, -2.0 * yq]],
        [[-2.0 * z, -2.0 * w, 2.0 * x], [2.0 * w, -2.0 * z, 2.0 * yq], [2.0 * x, 2.0 * yq, 2.0 * z]],
    ];
    // q (0, u) = Q(q) u
    let qm = [[-x, -yq, -z], [w, -z, yq], [z, w, -x], [-yq, x, w]];
    let stab = QUAT_STABILISATION * (1.0 - n2);
    let mut jac = [[0.0; NS]; NS];
    for j in 0..4 {
        let mut dr = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                dr[a][b] = (drq[j][a][b] - 2.0 * q[j] * r[a][b]) / n2;
            }
        }
        let mut du = [0.0; 3];
        for k in 0..3 {
            du[k] = (dr[0][k] * m[0] + dr[1][k] * m[1] + dr[2][k] * m[2]) / mat.b[k];
        }
        let dd3 = [dr[0][2], dr[1][2], dr[2][2]];
        jac[0][3 + j] = dd3[0];
        jac[1][3 + j] = dd3[1];
        jac[2][3 + j] = dd3[2];
        // d/dq_j of Q(q) u: the columns of right multiplication by (0, u)
        let rmul: [[f64; 4]; 4] = [
            [0.0, -u[0], -u[1], -u[2]],
            [u[0], 0.0, u[2], -u[1]],
            [u[1], -u[2], 0.0, u[0]],
            [u[2], u[1], -u[0], 0.0],
        ];
        for i in 0..4 {
            let qdu = qm[i][0] * du[0] + qm[i][1] * du[1] + qm[i][2] * du[2];
            let mut v = 0.5 * (rmul[i][j] + qdu) - 2.0 * QUAT_STABILISATION * q[i] * q[j];
            if i == j {
                v += stab;
            }
            jac[3 + i][3 + j] = v;
        }
        jac[10][3 + j] = n[1] * dd3[2] - n[2] * dd3[1];
        jac[11][3 + j] = n[2] * dd3[0] - n[0] * dd3[2];
        jac[12][3 + j] = n[0] * dd3[1] - n[1] * dd3[0];
    }
    let d3 = [r[0][2], r[1][2], r[2][2]];
    // d(M')/dN = -[d3]x
    jac[10][8] = d3[2];
    jac[10][9] = -d3[1];
    jac[11][7] = -d3[2];
    jac[11][9] = d3[0];
    jac[12][7] = d3[1];
    jac[12][8] = -d3[0];
    // d(q')/dM = 1/2 Q(q) diag(1/B) R^T
    for i in 0..4 {
        for a in 0..3 {
            let mut v = 0.0;
            for k in 0..3 {
                v += qm[i][k] * (r[a][k] / mat.b[k]);
            }
            jac[3 + i][10 + a] = 0.5 * v;
        }
    }
    jac
}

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

// --- LU of the almost-block-diagonal Newton matrix ------------------------------------------------------
//
// Row order [bc(0) (7) | interval 0 (13) | ... | interval M-2 (13) | bc(L) (6)], unknowns node-major. Gaussian
// elimination with partial pivoting by columns: when the columns of node k are eliminated, the only rows with
// entries there are the 7 rows left over from node k-1 (which reach no further than node k) and the 13 rows
// of interval k (nodes k and k+1). So each step is a dense 20 x 26 elimination of 13 columns, and the search
// covers every structurally non-zero row, which is the pivoting of a band LU (LAPACK gbtrf) at about half
// its arithmetic and without the band storage.

const NB: usize = 7; // rows of bc(0): rows carried from one node to the next
const NR: usize = NB + NS; // rows active at one elimination step
const NC: usize = 2 * NS;

#[derive(Debug, PartialEq)]
pub struct Singular {
    pub column: usize,
}

// Blocks are stored by columns (w[column][row]) so that the eliminations and both triangular solves run
// down contiguous columns.
#[derive(Clone)]
struct Step {
    // after elimination: rows 0..13 are U rows (columns of this node and of the next), rows 13..20 the
    // carried rows (next node's columns); below the diagonal, the multipliers
    w: [[f64; NR]; NC],
    piv: [u8; NS],
}

#[derive(Clone)]
pub struct AbdLu {
    steps: Vec<Step>,
    last: [[f64; NS]; NS],
    last_piv: [u8; NS],
}

/// Partial-pivoting elimination of the first `NS` columns of the rows 0..R of the column-stored block `w`.
/// Row swaps exchange only the not yet eliminated columns, so a multiplier stays with the position at which
/// it was used and the forward solve interleaves swaps and updates in the same order.
fn eliminate<const R: usize>(w: &mut [[f64; R]], piv: &mut [u8; NS], col0: usize) -> Result<(), Singular> {
    for c in 0..NS {
        let mut p = c;
        let mut best = w[c][c].abs();
        for r in c + 1..R {
            let v = w[c][r].abs();
            if v > best {
                best = v;
                p = r;
            }
        }
        if best == 0.0 || best.is_nan() {
            return Err(Singular { column: col0 + c });
        }
        piv[c] = p as u8;
        if p != c {
            for col in w[c..].iter_mut() {
                col.swap(c, p);
            }
        }
        let (left, right) = w.split_at_mut(c + 1);
        let lc = &mut left[c];
        let inv = 1.0 / lc[c];
        lc[c + 1..].iter_mut().for_each(|v| *v *= inv);
        let lc = &*lc;
        for col in right.iter_mut() {
            let u = col[c];
            if u != 0.0 {
                for (v, l) in col[c + 1..].iter_mut().zip(&lc[c + 1..]) {
                    *v -= u * l;
                }
            }
        }
    }
    Ok(())
}

impl AbdLu {
    /// Factorise from the boundary blocks (bc(0) on node 0, bc(L) on the last node) and the interval blocks
    /// (row-major, as built by `interval_blocks`).
    #[cfg(test)]
    pub fn factor(ba: &[[f64; NS]; NB], a: &[Mat], b: &[Mat], bb: &[[f64; NS]; NS - NB]) -> Result<AbdLu, Singular> {
        AbdLu::factor_with(ba, bb, a.len(), |k| (a[k], b[k]))
    }

    /// `factor` with the interval blocks (A_k, B_k) supplied in order k = 0..nint by `blocks`.
    pub fn factor_with<F: FnMut(usize) -> (Mat, Mat)>(ba: &[[f64; NS]; NB], bb: &[[f64; NS]; NS - NB], nint: usize,
                                                     mut blocks: F) -> Result<AbdLu, Singular> {
        let mut carried = [[0.0; NB]; NS]; // columns of the carried rows
        for r in 0..NB {
            for c in 0..NS {
                carried[c][r] = ba[r][c];
            }
        }
        let mut steps = Vec::with_capacity(nint);
        for k in 0..nint {
            let (ak, bk) = blocks(k);
            let mut w = [[0.0; NR]; NC];
            for c in 0..NS {
                w[c][..NB].copy_from_slice(&carried[c]);
                for r in 0..NS {
                    w[c][NB + r] = ak[r][c];
                    w[NS + c][NB + r] = bk[r][c];
                }
            }
            let mut piv = [0u8; NS];
            eliminate(&mut w, &mut piv, NS * k)?;
            for c in 0..NS {
                carried[c].copy_from_slice(&w[NS + c][NS..]);
            }
            steps.push(Step { w, piv });
        }
        let mut last = [[0.0; NS]; NS];
        for c in 0..NS {
            last[c][..NB].copy_from_slice(&carried[c]);
            for r in 0..NS - NB {
                last[c][NB + r] = bb[r][c];
            }
        }
        let mut last_piv = [0u8; NS];
        eliminate(&mut last, &mut last_piv, NS * nint)?;
        Ok(AbdLu { steps, last, last_piv })
    }

    pub fn size(&self) -> usize {
        NS * (self.steps.len() + 1)
    }

    /// Solve J x = b for `nrhs` right-hand sides stored row-major (b[row * nrhs + j]); overwrites b with x
    /// (unknowns node-major).
    pub fn solve_in_place(&self, b: &mut [f64], nrhs: usize) {
        let k = nrhs;
        let n = self.size();
        assert_eq!(b.len(), n * k);
        if k == 0 {
            return;
        }
        if k == 1 {
            return self.solve_one(b);
        }
        let mut work = vec![0.0f64; NR * k];
        work[..NB * k].copy_from_slice(&b[..NB * k]);
        // forward: b's rows 7 + 13 i .. are read before the pivot rows of node i are written to 13 i ..
        for (i, st) in self.steps.iter().enumerate() {
            let src = (NB + NS * i) * k;
            work[NB * k..].copy_from_slice(&b[src..src + NS * k]);
            forward_many(&st.w[..NS], &st.piv, &mut work, k);
            b[NS * i * k..NS * (i + 1) * k].copy_from_slice(&work[..NS * k]);
            work.copy_within(NS * k..NR * k, 0);
        }
        let nint = self.steps.len();
        work[NB * k..NS * k].copy_from_slice(&b[(n - (NS - NB)) * k..]);
        let t = &mut work[..NS * k];
        forward_many(&self.last[..], &self.last_piv, t, k);
        backward_many(&self.last[..], t, k);
        b[NS * nint * k..].copy_from_slice(t);
        for i in (0..nint).rev() {
            let (head, tail) = b.split_at_mut(NS * (i + 1) * k);
            let xi = &mut head[NS * i * k..];
            let xn = &tail[..NS * k];
            let w = &self.steps[i].w;
            for j in 0..NS {
                let xj = &xn[j * k..(j + 1) * k];
                for r in 0..NS {
                    let u = w[NS + j][r];
                    if u != 0.0 {
                        axpy(&mut xi[r * k..(r + 1) * k], -u, xj);
                    }
                }
            }
            backward_many(&w[..NS], xi, k);
        }
    }

    /// `solve_in_place` for one right-hand side (Newton's case), on fixed-size arrays.
    fn solve_one(&self, b: &mut [f64]) {
        let n = self.size();
        let mut work = [0.0f64; NR];
        work[..NB].copy_from_slice(&b[..NB]);
        for (i, st) in self.steps.iter().enumerate() {
            let src = NB + NS * i;
            work[NB..].copy_from_slice(&b[src..src + NS]);
            forward_one(&st.w[..NS], &st.piv, &mut work);
            b[NS * i..NS * (i + 1)].copy_from_slice(&work[..NS]);
            work.copy_within(NS..NR, 0);
        }
        let nint = self.steps.len();
        let mut next = [0.0f64; NS];
        next[..NB].copy_from_slice(&work[..NB]);
        next[NB..].copy_from_slice(&b[n - (NS - NB)..]);
        forward_one(&self.last[..], &self.last_piv, &mut next);
        backward_one(&self.last[..], &mut next);
        b[NS * nint..].copy_from_slice(&next);
        for i in (0..nint).rev() {
            let w = &self.steps[i].w;
            let mut x = [0.0f64; NS];
            x.copy_from_slice(&b[NS * i..NS * (i + 1)]);
            for (j, &nj) in next.iter().enumerate() {
                if nj != 0.0 {
                    for (v, u) in x.iter_mut().zip(&w[NS + j][..NS]) {
                        *v -= u * nj;
                    }
                }
            }
            backward_one(&w[..NS], &mut x);
            b[NS * i..NS * (i + 1)].copy_from_slice(&x);
            next = x;
        }
    }
}

/// Apply the swaps and multipliers of the eliminated columns `l` (column-stored) to `work`.
fn forward_one<const R: usize>(l: &[[f64; R]], piv: &[u8; NS], work: &mut [f64; R]) {
    for (c, col) in l.iter().enumerate() {
        work.swap(c, piv[c] as usize);
        let pc = work[c];
        if pc != 0.0 {
            for (v, m) in work[c + 1..].iter_mut().zip(&col[c + 1..]) {
                *v -= m * pc;
            }
        }
    }
}

/// Back substitution with the upper triangle of the first NS rows of the column-stored `u`.
fn backward_one<const R: usize, const S: usize>(u: &[[f64; R]], x: &mut [f64; S]) {
    for c in (0..NS).rev() {
        let xc = x[c] / u[c][c];
        x[c] = xc;
        if xc != 0.0 {
            for (v, uc) in x[..c].iter_mut().zip(&u[c][..c]) {
                *v -= uc * xc;
            }
        }
    }
}

#[inline]
fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

fn forward_many<const R: usize>(l: &[[f64; R]], piv: &[u8; NS], work: &mut [f64], k: usize) {
    let nrows = work.len() / k;
    for (c, col) in l.iter().enumerate() {
        let p = piv[c] as usize;
        if p != c {
            let (a, bpart) = work.split_at_mut(p * k);
            a[c * k..(c + 1) * k].swap_with_slice(&mut bpart[..k]);
        }
        let (top, rest) = work.split_at_mut((c + 1) * k);
        let pc = &top[c * k..];
        for r in c + 1..nrows {
            let m = col[r];
            if m != 0.0 {
                axpy(&mut rest[(r - c - 1) * k..(r - c) * k], -m, pc);
            }
        }
    }
}

fn backward_many<const R: usize>(u: &[[f64; R]], x: &mut [f64], k: usize) {
    for c in (0..NS).rev() {
        let d = 1.0 / u[c][c];
        let (upper, lower) = x.split_at_mut(c * k);
        let xc = &mut lower[..k];
        xc.iter_mut().for_each(|v| *v *= d);
        for r in 0..c {
            let v = u[c][r];
            if v != 0.0 {
                axpy(&mut upper[r * k..(r + 1) * k], -v, xc);
            }
        }
    }
}

#[cfg(test)]
mod tests {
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
}

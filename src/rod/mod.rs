//! The 13-state rod boundary-value problem (docs/rod_equations.md, docs/rod_solver.md): local right-hand
//! side with its analytic Jacobian, the compressed Hermite-Simpson residual, the interval blocks of the
//! Newton matrix, the interpolant's defect (error estimate) and an LU of the almost-block-diagonal
//! Newton matrix.
//!
//! `python/dnarod/rod/equations.py` and `python/dnarod/bvp/collocation.py` hold the NumPy reference; the
//! arithmetic here follows it operation by operation so that both agree to rounding. State layout per node:
//! r (0..3), q = (w, x, y, z) (3..7), N (7..10), M (10..13), all dimensionless, N and M in lab components.
//!
//! Layout: this file holds the pointwise right-hand side and its Jacobian; `collocation` the compressed
//! Hermite-Simpson stages, residual rows, interval blocks and defect; `lu` the LU of the Newton matrix.

mod collocation;
mod lu;
#[cfg(test)]
mod tests;

pub use collocation::{defect, factor_collocation, interval_blocks, interval_residual, stages, Blocks};
pub use lu::AbdLu;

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

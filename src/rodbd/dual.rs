//! Forward-mode dual numbers with N tangents (value and its derivatives with respect to N inputs), for the
//! analytic Jacobians of the split step's node forces (`implicit_split_hess`). Only the operations those need.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// A value and its N directional derivatives.
#[derive(Clone, Copy, Debug)]
pub(super) struct D<const N: usize> {
    pub(super) v: f64,
    pub(super) d: [f64; N],
}

impl<const N: usize> D<N> {
    /// A constant (all derivatives zero).
    #[inline(always)]
    pub(super) fn c(v: f64) -> Self {
        D { v, d: [0.0; N] }
    }

    /// The input i (its derivative 1 in slot i).
    #[inline(always)]
    pub(super) fn var(v: f64, i: usize) -> Self {
        let mut d = [0.0; N];
        d[i] = 1.0;
        D { v, d }
    }

    /// f(v) with f'(v) = `df`.
    #[inline(always)]
    fn chain(self, v: f64, df: f64) -> Self {
        D { v, d: self.d.map(|x| df * x) }
    }

    /// sqrt; the derivative taken as zero at zero (where the callers' functions are even in the argument).
    #[inline(always)]
    pub(super) fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        if r == 0.0 {
            return D::c(0.0);
        }
        self.chain(r, 0.5 / r)
    }

    /// atan2(self, x).
    #[inline(always)]
    pub(super) fn atan2(self, x: Self) -> Self {
        let r2 = self.v * self.v + x.v * x.v;
        let (a, b) = (x.v / r2, -self.v / r2);
        D { v: self.v.atan2(x.v), d: std::array::from_fn(|i| a * self.d[i] + b * x.d[i]) }
    }
}

impl<const N: usize> Add for D<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        D { v: self.v + o.v, d: std::array::from_fn(|i| self.d[i] + o.d[i]) }
    }
}

impl<const N: usize> Sub for D<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        D { v: self.v - o.v, d: std::array::from_fn(|i| self.d[i] - o.d[i]) }
    }
}

impl<const N: usize> Mul for D<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        D { v: self.v * o.v, d: std::array::from_fn(|i| self.d[i] * o.v + self.v * o.d[i]) }
    }
}

impl<const N: usize> Div for D<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.v;
        let v = self.v * inv;
        D { v, d: std::array::from_fn(|i| (self.d[i] - v * o.d[i]) * inv) }
    }
}

impl<const N: usize> Neg for D<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        D { v: -self.v, d: self.d.map(|x| -x) }
    }
}

impl<const N: usize> Add<f64> for D<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: f64) -> Self {
        D { v: self.v + o, d: self.d }
    }
}

impl<const N: usize> Sub<f64> for D<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: f64) -> Self {
        D { v: self.v - o, d: self.d }
    }
}

impl<const N: usize> Mul<f64> for D<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        D { v: self.v * o, d: self.d.map(|x| x * o) }
    }
}

impl<const N: usize> Mul<D<N>> for f64 {
    type Output = D<N>;
    #[inline(always)]
    fn mul(self, o: D<N>) -> D<N> {
        o * self
    }
}

impl<const N: usize> Div<f64> for D<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: f64) -> Self {
        self * (1.0 / o)
    }
}

/// Dual 3-vectors and quaternions.
pub(super) type DV<const N: usize> = [D<N>; 3];
pub(super) type DQ<const N: usize> = [D<N>; 4];

#[inline(always)]
pub(super) fn ddot<const N: usize>(a: &DV<N>, b: &DV<N>) -> D<N> {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
pub(super) fn dcross<const N: usize>(a: &DV<N>, b: &DV<N>) -> DV<N> {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// `super::qmul` of dual quaternions.
#[inline(always)]
pub(super) fn dqmul<const N: usize>(p: &DQ<N>, q: &DQ<N>) -> DQ<N> {
    [
        p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3],
        p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2],
        p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1],
        p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0],
    ]
}

/// `super::frame` of a dual unit quaternion: the columns d1, d2, d3.
#[inline(always)]
pub(super) fn dframe<const N: usize>(q: &DQ<N>) -> [DV<N>; 3] {
    let [w, x, y, z] = *q;
    [
        [w * w + x * x - y * y - z * z, 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)],
        [2.0 * (x * y - w * z), w * w - x * x + y * y - z * z, 2.0 * (y * z + w * x)],
        [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The derivatives of a composite of every operation equal central differences of its values.
    #[test]
    fn dual_derivatives_equal_central_differences() {
        let f = |x: D<2>, y: D<2>| ((x * y + 0.3).sqrt() / (y - 2.5) - x.atan2(y * 1.5) * 2.0 + (-x) * 0.7) * y;
        let (x0, y0) = (0.8, 1.3);
        let r = f(D::var(x0, 0), D::var(y0, 1));
        let h = 1e-6;
        let val = |x: f64, y: f64| f(D::c(x), D::c(y)).v;
        let gx = (val(x0 + h, y0) - val(x0 - h, y0)) / (2.0 * h);
        let gy = (val(x0, y0 + h) - val(x0, y0 - h)) / (2.0 * h);
        assert!((r.d[0] - gx).abs() < 1e-8 && (r.d[1] - gy).abs() < 1e-8, "{:?} vs {gx} {gy}", r.d);
        assert_eq!(D::<1>::var(0.0, 0).sqrt().d, [0.0], "sqrt at zero");
    }
}

/// The half angle atan2(|v|, w) of a quaternion (w, v) as a dual number from the duals of |v| and w: its value
/// `half` where the caller has it (a batch of `fast_trig`), else `atan2` here; its derivatives either way.
#[inline(always)]
pub(super) fn half_angle<const N: usize>(nv: D<N>, w: D<N>, half: Option<f64>) -> D<N> {
    match half {
        Some(a) => {
            let r2 = nv.v * nv.v + w.v * w.v;
            D { v: a, d: std::array::from_fn(|i| (w.v * nv.d[i] - nv.v * w.d[i]) / r2) }
        }
        None => nv.atan2(w),
    }
}

/// `rodbd::log_beta` on a dual unit quaternion r: the rotation vector theta and the coefficient b of the inverse
/// SO(3) Jacobian, with `log_beta_of`'s branches (the sign of r fixed to w >= 0, the small-angle forms), one
/// division each for 1/|v| and 1/t (the dual quotients' reciprocals shared); `half`: the value of
/// atan2(|v|, w) where the caller has it (a `fast_trig` batch), its derivatives here.
#[inline(always)]
pub(super) fn dlog_beta<const N: usize>(r: &DQ<N>, half: Option<f64>) -> (DV<N>, D<N>) {
    let s = if r[0].v < 0.0 { -1.0 } else { 1.0 };
    let v: DV<N> = [r[1] * s, r[2] * s, r[3] * s];
    let w = r[0] * s;
    let nv = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let (fac, t, inv_t) = if nv.v > 1e-15 {
        let t = half_angle(nv, w, half) * 2.0;
        let inv_nv = D::c(1.0) / nv;
        let inv_t = D::c(1.0) / t;
        (t * inv_nv, t, Some((inv_t, inv_nv)))
    } else {
        (D::c(2.0) / w, nv * 2.0 / w, None)
    };
    let b = match inv_t {
        _ if t.v < 1e-4 => t * t / 720.0 + 1.0 / 12.0,
        Some((it, inv)) => it * it - w * it * inv * 0.5,
        None => D::c(1.0) / (t * t) - w / (t * nv * 2.0),
    };
    (v.map(|x| fac * x), b)
}

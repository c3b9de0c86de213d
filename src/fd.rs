//! Central finite differences for the tests of analytic forces and Jacobians.

/// Copies of `x` with coordinate `a` of point `k` moved by +h and by -h.
pub fn displaced(x: &[[f64; 3]], k: usize, a: usize, h: f64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut xp = x.to_vec();
    xp[k][a] += h;
    let mut xm = x.to_vec();
    xm[k][a] -= h;
    (xp, xm)
}

/// Asserts that `f` (one 3-vector per point) is minus the gradient of `energy` at `x` for the given points,
/// by central differences of step `h`, to `tol` (1 + |gradient|).
pub fn assert_minus_gradient(x: &[[f64; 3]], f: &[[f64; 3]], energy: impl Fn(&[[f64; 3]]) -> f64,
                             points: impl IntoIterator<Item = usize>, h: f64, tol: f64) {
    for k in points {
        for a in 0..3 {
            let (xp, xm) = displaced(x, k, a, h);
            let fd = -(energy(&xp) - energy(&xm)) / (2.0 * h);
            assert!((fd - f[k][a]).abs() < tol * (1.0 + fd.abs()), "point {k}, axis {a}: {fd} vs {}", f[k][a]);
        }
    }
}

//! Node mobilities, the bond-length projection and the Fixman metric force of the Brownian rod with
//! anisotropic translational drag and clamped nodes.
//!
//! Mobility of node k: M_k = alpha I + beta t_k t_k^T (alpha = 1/xi_perp, beta = 1/xi_par - 1/xi_perp), t_k the
//! node tangent: (b_{k-1} + b_k)/|b_{k-1} + b_k| inside, the end bond's direction at a free end; M_k = 0 at a
//! clamped node. Inside, t_k = (x_{k+1} - x_{k-1})/|..| does not depend on x_k, so div M has no interior
//! term; at a free end node it is -+ 2 beta t / |b| (returned by `ito_drift`).
//!
//! Constraints g_j = |b_j|^2 - ds^2 on every bond; the projection moves the nodes along M C^T (C the rows of
//! dg/dx at the start of the step), so that constraint forces act through the same mobility as the others.
//! Fixman: the a-priori density of the projected dynamics on the constraint manifold is
//! sqrt(det(C M C^T)) x (uniform bond directions) (det M is the same at every configuration), so the
//! pseudo-potential (kT/2) ln det(C M C^T) restores uniform bond directions (Haar measure on the frames).
//! For equal isotropic beads C M C^T = (ds^2/xi) tridiag(-c, 2, -c), the metric of `crate::bonds`.

use super::tridiag::{cyclic_thomas, thomas, thomas_twisted};
use super::{dot, RodParams, V3};

/// Per-node tangent and mobility coefficients (alpha, beta); `free[k]` false at clamped nodes.
pub struct Mobility {
    pub t: Vec<V3>,
    pub free: Vec<bool>,
    pub alpha: f64,
    pub beta: f64,
    /// Closed ring: node N is node 0, whose tangent joins the last and the first bond.
    pub ring: bool,
    /// sqrt(alpha) and sqrt(alpha + beta), the square root of M_k across and along t_k (computed once).
    sqrt_alpha: f64,
    sqrt_par: f64,
}

impl Mobility {
    pub fn new(p: &RodParams) -> Self {
        let n = p.n_segments;
        let mut free = vec![true; n + 1];
        free[0] = p.clamp[0].is_none();
        free[n] = p.clamp[1].is_none();
        let (alpha, beta) = (1.0 / p.xi_perp, 1.0 / p.xi_par - 1.0 / p.xi_perp);
        Mobility { t: vec![[0.0; 3]; n + 1], free, alpha, beta, ring: p.ring, sqrt_alpha: alpha.sqrt(),
                   sqrt_par: (alpha + beta).sqrt() }
    }

    /// Node tangents of the bonds u (N of them).
    pub fn update(&mut self, u: &[V3]) {
        let n = u.len();
        for k in 0..=n {
            let w = if self.ring && (k == 0 || k == n) {
                [u[n - 1][0] + u[0][0], u[n - 1][1] + u[0][1], u[n - 1][2] + u[0][2]]
            } else if k == 0 {
                u[0]
            } else if k == n {
                u[n - 1]
            } else {
                [u[k - 1][0] + u[k][0], u[k - 1][1] + u[k][1], u[k - 1][2] + u[k][2]]
            };
            let il = 1.0 / dot(&w, &w).sqrt();
            self.t[k] = [w[0] * il, w[1] * il, w[2] * il];
        }
    }

    /// M_k v.
    #[inline]
    pub fn apply(&self, k: usize, v: &V3) -> V3 {
        if !self.free[k] {
            return [0.0; 3];
        }
        let t = &self.t[k];
        let c = self.beta * dot(t, v);
        [self.alpha * v[0] + c * t[0], self.alpha * v[1] + c * t[1], self.alpha * v[2] + c * t[2]]
    }

    /// M_k^(1/2) v.
    #[inline]
    pub fn apply_sqrt(&self, k: usize, v: &V3) -> V3 {
        if !self.free[k] {
            return [0.0; 3];
        }
        let t = &self.t[k];
        let sa = self.sqrt_alpha;
        let c = (self.sqrt_par - sa) * dot(t, v);
        [sa * v[0] + c * t[0], sa * v[1] + c * t[1], sa * v[2] + c * t[2]]
    }

    /// div M at node k (nm/(pN ns)): nonzero only at a free end node, where t = +-b/|b| depends on x_k.
    pub fn ito_drift(&self, k: usize, u: &[V3]) -> V3 {
        let n = u.len();
        if !self.free[k] || self.beta == 0.0 || self.ring || (k != 0 && k != n) {
            return [0.0; 3];
        }
        let (b, sign) = if k == 0 { (&u[0], -1.0) } else { (&u[n - 1], 1.0) };
        let c = sign * 2.0 * self.beta / dot(b, b).sqrt();
        let t = &self.t[k];
        [c * t[0], c * t[1], c * t[2]]
    }
}

/// Scratch for the projection and the metric force.
pub struct Scratch {
    a: Vec<V3>,
    b: Vec<V3>,
    /// a + b.
    ab: Vec<V3>,
    /// M_j u_{j-1} and M_j u_j per node (the projection drift of `add_metric_local`).
    mu2: Vec<[V3; 2]>,
    lo: Vec<f64>,
    di: Vec<f64>,
    up: Vec<f64>,
    rhs: Vec<f64>,
    tmp: Vec<f64>,
    w: Vec<f64>,
    pub mu: Vec<f64>,
    /// Start of `project`'s Newton iteration: `warm` x the multipliers it left (the previous projection's),
    /// 0 for zero; the caller sets it (the ratio of the step lengths after a converged projection).
    pub warm: f64,
    gu: Vec<V3>,
    gt: Vec<V3>,
    r: Vec<f64>,
    s: Vec<f64>,
    /// d ln det G / d G_jj and -2 d ln det G / d G_{j,j+1} (the pair (N-1, 0) last for a ring).
    wd: Vec<f64>,
    wo: Vec<f64>,
    z0: Vec<f64>,
    z1: Vec<f64>,
    /// The ring's Woodbury matrix W (I + A W)^-1 (see `metric_weights`).
    kw: [[f64; 2]; 2],
}

impl Scratch {
    pub fn new(n: usize) -> Self {
        let v3 = |m: usize| vec![[0.0; 3]; m];
        let s = |m: usize| vec![0.0; m];
        Scratch { a: v3(n), b: v3(n), ab: v3(n), mu2: vec![[[0.0; 3]; 2]; n + 1], lo: s(n), di: s(n), up: s(n), rhs: s(n), tmp: s(n), w: s(n), mu: s(n), gu: v3(n),
                  gt: v3(n + 1), r: s(n), s: s(n),
                  wd: s(n), wo: s(n), z0: s(n), z1: s(n), kw: [[0.0; 2]; 2], warm: 0.0 }
    }
}

/// Projects y onto |b_j| = ds: x_k = y_k + M_k (mu_k u_k - mu_{k-1} u_{k-1}) with u the bonds at the start of
/// the step, by Newton on mu (tridiagonal; cyclic for a ring, whose node N is node 0: y[N] must equal y[0]). Writes x and leaves mu (pN ns/nm) in `sc.mu`; the constraint
/// force on node k over the step is (mu_k u_k - mu_{k-1} u_{k-1}) / dt. Err(residual) without convergence.
pub fn project(mob: &Mobility, sc: &mut Scratch, u: &[V3], y: &[V3], ds: f64, x: &mut [V3]) -> Result<(), f64> {
    let n = u.len();
    let ring = mob.ring;
    let b2 = ds * ds;
    let mut umax2: f64 = 0.0;
    for j in 0..n {
        sc.a[j] = mob.apply(j, &u[j]); // node j's response to bond j
        sc.b[j] = mob.apply(j + 1, &u[j]); // node j+1's response to bond j
        umax2 = umax2.max(dot(&u[j], &u[j]));
    }
    // g_j is quadratic in mu, so after an exact Newton step g_j = |dd_j|^2, dd_j = -s_j ab_j + s_{j+1} a_{j+1} +
    // s_{j-1} b_{j-1} the change of bond j (s the step): |dd_j|^2 <= 16 m^2 max|u|^2 |s|^2 (m the largest eigenvalue
    // of the M_k); below 1e-14 b2 the next residual is below tolerance to rounding (1e-12 b2) and is not evaluated:
    // the same x as after its evaluation (noise off ~98 % of the steps: one pass of two)
    let mmax = mob.alpha.max(mob.alpha + mob.beta);
    let skip_scale = 16.0 * mmax * mmax * umax2;
    let mut skip = false;
    for j in 0..n {
        sc.ab[j] = [sc.a[j][0] + sc.b[j][0], sc.a[j][1] + sc.b[j][1], sc.a[j][2] + sc.b[j][2]];
    }
    // a tension predictor: the previous step's multipliers (scaled by the step ratio) save a Newton pass
    let warm = sc.warm;
    sc.mu.iter_mut().for_each(|m| *m = if warm != 0.0 && m.is_finite() { *m * warm } else { 0.0 });
    let mut resid = f64::INFINITY;
    // neighbouring bonds of bond j (None at an open end)
    let next = |j: usize| if j + 1 < n { Some(j + 1) } else if ring { Some(0) } else { None };
    let prev = |j: usize| if j > 0 { Some(j - 1) } else if ring { Some(n - 1) } else { None };
    for _ in 0..50 {
        // the bonds d_j of the iterate and max |g_j|, then one division (division by b2 > 0 is monotone, so
        // this is max |g_j| / b2 exactly; a NaN is flagged apart, f64::max would drop it), with the Newton
        // matrix in the same pass (one pass over the bonds fewer; unused on the converged pass)
        if !skip {
            let mut gmax: f64 = 0.0;
            let mut nan = false;
            for j in 0..n {
                let mut d = [0.0; 3];
                let (jn, jp) = (next(j), prev(j));
                for c in 0..3 {
                    d[c] = y[j + 1][c] - y[j][c] - sc.mu[j] * sc.ab[j][c];
                    if let Some(i) = jn {
                        d[c] += sc.mu[i] * sc.a[i][c];
                    }
                    if let Some(i) = jp {
                        d[c] += sc.mu[i] * sc.b[i][c];
                    }
                }
                let g = dot(&d, &d) - b2;
                let ag = g.abs();
                if ag > gmax {
                    gmax = ag;
                }
                nan |= ag.is_nan();
                sc.rhs[j] = -g;
                sc.di[j] = -2.0 * dot(&d, &sc.ab[j]);
                sc.up[j] = jn.map_or(0.0, |i| 2.0 * dot(&d, &sc.a[i]));
                sc.lo[j] = jp.map_or(0.0, |i| 2.0 * dot(&d, &sc.b[i]));
            }
            if nan {
                gmax = f64::NAN;
            }
            resid = gmax / b2;
            if !resid.is_finite() {
                return Err(resid);
            }
        }
        if skip || resid < 1e-12 {
            finish(sc, y, ring, x);
            return Ok(());
        }
        if ring {
            cyclic_thomas(&mut sc.lo, &mut sc.di, &mut sc.up, &mut sc.rhs, &mut sc.tmp, &mut sc.w);
        } else {
            thomas_twisted(&sc.lo, &sc.di, &sc.up, &mut sc.rhs, &mut sc.tmp, &mut sc.w);
        }
        let mut s2 = 0.0;
        for j in 0..n {
            sc.mu[j] += sc.rhs[j];
            s2 += sc.rhs[j] * sc.rhs[j];
        }
        skip = skip_scale * s2 < 1e-14 * b2; // false for NaN
    }
    if skip {
        finish(sc, y, ring, x);
        return Ok(());
    }
    Err(resid)
}

/// x_k = y_k + M_k (mu_k u_k - mu_{k-1} u_{k-1}) of `project` (node N = node 0 on a ring).
#[inline(always)]
fn finish(sc: &Scratch, y: &[V3], ring: bool, x: &mut [V3]) {
    let n = sc.mu.len();
    for k in 0..=n {
        let mut v = y[k];
        for c in 0..3 {
            if k < n {
                v[c] += sc.mu[k] * sc.a[k][c];
            }
            if k > 0 {
                v[c] -= sc.mu[k - 1] * sc.b[k - 1][c];
            } else if ring {
                v[c] -= sc.mu[n - 1] * sc.b[n - 1][c];
            }
        }
        x[k] = v;
    }
    if ring {
        x[n] = x[0];
    }
}

/// The Gram matrix G = C M C^T (diagonal `di`, upper `up`) of the bonds u.
fn gram(mob: &Mobility, u: &[V3], di: &mut [f64], up: &mut [f64]) {
    let n = u.len();
    for j in 0..n {
        di[j] = dot(&u[j], &mob.apply(j, &u[j])) + dot(&u[j], &mob.apply(j + 1, &u[j]));
        up[j] = if j + 1 < n {
            -dot(&u[j], &mob.apply(j + 1, &u[j + 1]))
        } else if mob.ring {
            // the corner G_{N-1,0}: bonds N-1 and 0 share node N = node 0
            -dot(&u[n - 1], &mob.apply(n, &u[0]))
        } else {
            0.0
        };
    }
}

/// ln det(C M C^T) (for tests of `add_metric`).
#[cfg(test)]
pub fn log_det_metric(mob: &Mobility, sc: &mut Scratch, u: &[V3]) -> f64 {
    let n = u.len();
    gram(mob, u, &mut sc.di, &mut sc.up);
    let mut piv = sc.di[0];
    let mut ld = piv.ln();
    for i in 1..n {
        piv = sc.di[i] - sc.up[i - 1] * sc.up[i - 1] / piv;
        ld += piv.ln();
    }
    if mob.ring {
        // det G = det T det(I + A W) (see `ring_weights`)
        let (_, m2) = ring_corner(sc, n);
        ld += (m2[0][0] * m2[1][1] - m2[0][1] * m2[1][0]).ln();
    }
    ld
}

/// For the cyclic Gram matrix G = T + U W U^T (T: G without its corners, U = [e_0, e_{N-1}],
/// W = [[0, c], [c, 0]], c = G_{N-1,0} in `sc.up[N-1]`): Z = T^-1 U into `sc.z0`, `sc.z1` and A = U^T Z;
/// returns (c, I + A W). Needs `sc.di`, `sc.up` from `gram`.
fn ring_corner(sc: &mut Scratch, n: usize) -> (f64, [[f64; 2]; 2]) {
    let c = sc.up[n - 1];
    sc.lo[0] = 0.0;
    for i in 1..n {
        sc.lo[i] = sc.up[i - 1];
    }
    let mut upt = std::mem::take(&mut sc.w);
    upt.copy_from_slice(&sc.up);
    upt[n - 1] = 0.0;
    for (v, z) in [(0usize, &mut sc.z0), (n - 1, &mut sc.z1)] {
        z.iter_mut().for_each(|x| *x = 0.0);
        z[v] = 1.0;
        thomas(&sc.lo, &sc.di, &upt, z, &mut sc.tmp);
    }
    sc.w = upt;
    let a = [[sc.z0[0], sc.z1[0]], [sc.z0[n - 1], sc.z1[n - 1]]];
    (c, [[1.0 + a[0][1] * c, a[0][0] * c], [a[1][1] * c, 1.0 + a[1][0] * c]])
}

/// The derivatives of ln det G by its entries into `sc.wd`, `sc.wo` (see `Scratch`); G from `gram`.
fn metric_weights(mob: &Mobility, sc: &mut Scratch, n: usize) {
    // forward and backward pivots of T: (T^-1)_ii = 1/(r_i + s_i - T_ii), (T^-1)_{i,i+1} = -T_{i,i+1}/(r_i s_{i+1} - T_{i,i+1}^2)
    let tup = |sc: &Scratch, i: usize| if i + 1 < n { sc.up[i] } else { 0.0 };
    // the two recurrences are independent chains of divisions: interleaved so that they overlap
    sc.r[0] = sc.di[0];
    sc.s[n - 1] = sc.di[n - 1];
    for i in 1..n {
        sc.r[i] = sc.di[i] - tup(sc, i - 1).powi(2) / sc.r[i - 1];
        let k = n - 1 - i;
        sc.s[k] = sc.di[k] - tup(sc, k).powi(2) / sc.s[k + 1];
    }
    for j in 0..n {
        sc.wd[j] = 1.0 / (sc.r[j] + sc.s[j] - sc.di[j]);
        sc.wo[j] = if j + 1 < n {
            let g = sc.up[j];
            -2.0 * (-g / (sc.r[j] * sc.s[j + 1] - g * g))
        } else {
            0.0
        };
    }
    if !mob.ring {
        return;
    }
    // Woodbury: G^-1 = T^-1 - Z K Z^T with K = W (I + A W)^-1 (no inverse of W: c may vanish)
    let (c, m2) = ring_corner(sc, n);
    let det = m2[0][0] * m2[1][1] - m2[0][1] * m2[1][0];
    let inv = [[m2[1][1] / det, -m2[0][1] / det], [-m2[1][0] / det, m2[0][0] / det]];
    let k = [[c * inv[1][0], c * inv[1][1]], [c * inv[0][0], c * inv[0][1]]];
    sc.kw = k;
    let zkz = |sc: &Scratch, i: usize, j: usize| {
        let (zi, zj) = ([sc.z0[i], sc.z1[i]], [sc.z0[j], sc.z1[j]]);
        let mut v = 0.0;
        for a in 0..2 {
            for b in 0..2 {
                v += zi[a] * k[a][b] * zj[b];
            }
        }
        v
    };
    for j in 0..n {
        sc.wd[j] -= zkz(sc, j, j);
        if j + 1 < n {
            sc.wo[j] += 2.0 * zkz(sc, j, j + 1);
        }
    }
    // the corner pair (N-1, 0): (T^-1)_{N-1,0} = z0[N-1]
    sc.wo[n - 1] = -2.0 * (sc.z0[n - 1] - zkz(sc, n - 1, 0));
}

/// Adds the Fixman force -(kT/2) d/dx ln det(C M C^T) to f (N + 1 nodes); `mob` must hold the tangents of u.
/// Ring: G is cyclic (its corner joins bonds N - 1 and 0 at node N = node 0), the force on node 0 is kept in
/// f[0] and f[N] = f[0] on return.
pub fn add_metric(mob: &Mobility, sc: &mut Scratch, u: &[V3], kt: f64, f: &mut [V3]) {
    metric_force(mob, sc, u, kt, f, true);
}

/// The metric of the rod with the local mobility as the explicit step needs it: the Fixman force
/// -(kT/2) grad_C ln det(C M C^T) through the bond directions at fixed M into `f`, and into `drift` the
/// non-gradient term D = sum_j (d_j M)(C^T K^-1 C M)_{., j} (K = C M C^T) of the projected step with a
/// configuration-dependent mobility (derivation in `crate::bd::hi`: with the Ito drift kT div M added before
/// the projection, the step is reversible for exp(-U/kT) when its drift is M_S F + kT div M - (kT/2) M_S
/// grad_C ln det K - kT P D); the caller adds -kT D to the node velocities before projecting (P comes from
/// the projection). For isotropic M, D = 0 and this is `add_metric`. M_k depends on the tangent t_k,
/// (x_{k+1} - x_{k-1}) / |..| inside and the end bond at a free end, so D_k needs (K^-1)_{il} for
/// |i - l| <= 2 only: O(N). Ring (node N is node 0, every node interior-like, indices mod N): the same sum
/// with cyclic neighbours and the entries (K^-1)_{il} at cyclic distance <= 2 of the cyclic K (Woodbury on
/// its tridiagonal part, `metric_weights`); drift[N] = drift[0].
pub fn add_metric_local(mob: &Mobility, sc: &mut Scratch, u: &[V3], kt: f64, f: &mut [V3], drift: &mut [V3]) {
    metric_force(mob, sc, u, kt, f, false);
    let n = u.len();
    let ring = mob.ring;
    drift.iter_mut().for_each(|d| *d = [0.0; 3]);
    let be = mob.beta;
    if be == 0.0 {
        return;
    }
    // (K^-1)_{il} for the pairs D needs. Open rod: from the pivots of `metric_weights` (sc.wd = diagonal,
    // sc.wo = -2 x first off-diagonal, sc.r forward pivots): (K^-1)_{i,i+2} = e_i e_{i+1} / (r_i r_{i+1})
    // (K^-1)_{i+2,i+2}. Ring: K^-1 = T^-1 - Z W' Z^T (`ring_inverse`).
    let kinv = |sc: &Scratch, i: usize, l: usize| -> f64 {
        if ring {
            return ring_inverse(sc, n, i, l);
        }
        let (a, b) = (i.min(l), i.max(l));
        match b - a {
            0 => sc.wd[a],
            1 => -0.5 * sc.wo[a],
            2 => sc.up[a] * sc.up[a + 1] / (sc.r[a] * sc.r[a + 1]) * sc.wd[a + 2],
            _ => 0.0,
        }
    };
    // bonds at node k with the sign of node k in their constraint row (-u_i at node i, +u_i at node i + 1);
    // an index >= n marks a missing bond at an open end
    let bonds = |k: usize| -> [(usize, f64); 2] {
        if ring {
            [((k + n - 1) % n, 1.0), (k % n, -1.0)]
        } else {
            [(k.wrapping_sub(1), 1.0), (k, -1.0)]
        }
    };
    let nodes = if ring { n } else { n + 1 };
    // M_j u_l for the two bonds l of node j (index 0: bond j - 1, 1: bond j), once per node
    for j in 0..nodes {
        let [(lp, _), (ln, _)] = bonds(j);
        sc.mu2[j] = [if lp < n { mob.apply(j, &u[lp]) } else { [0.0; 3] },
                     if ln < n { mob.apply(j, &u[ln]) } else { [0.0; 3] }];
    }
    for k in 0..nodes {
        if !mob.free[k] {
            continue;
        }
        let t = &mob.t[k];
        // the nodes t_k depends on, with the sign of d t_k / d x_j = +-(I - t t)/|w|
        let (deps, wlen): ([(usize, f64); 2], f64) = if ring {
            let (a, b) = ((k + n - 1) % n, k);
            let w = [u[a][0] + u[b][0], u[a][1] + u[b][1], u[a][2] + u[b][2]];
            ([((k + 1) % n, 1.0), (a, -1.0)], dot(&w, &w).sqrt())
        } else if k == 0 {
            ([(1, 1.0), (0, -1.0)], dot(&u[0], &u[0]).sqrt())
        } else if k == n {
            ([(n, 1.0), (n - 1, -1.0)], dot(&u[n - 1], &u[n - 1]).sqrt())
        } else {
            let w = [u[k - 1][0] + u[k][0], u[k - 1][1] + u[k][1], u[k - 1][2] + u[k][2]];
            ([(k + 1, 1.0), (k - 1, -1.0)], dot(&w, &w).sqrt())
        };
        let mut acc = [0.0; 3];
        for (j, sj) in deps {
            if !mob.free[j] {
                continue; // M_j = 0: the block W_kj vanishes
            }
            // v = W_kj^T t and phi = <W_kj, I - t t>_F, W_kj = sum_{i, l} s_ik s_lj (K^-1)_il u_i (M_j u_l)^T
            let mut v = [0.0; 3];
            let mut phi = 0.0;
            for (i, si) in bonds(k) {
                if i >= n {
                    continue;
                }
                let ut = dot(&u[i], t);
                for (side, (l, sl)) in bonds(j).into_iter().enumerate() {
                    if l >= n {
                        continue;
                    }
                    let c = si * sl * kinv(sc, i, l);
                    let ml = sc.mu2[j][side];
                    let um = dot(&u[i], &ml) - ut * dot(t, &ml);
                    for a in 0..3 {
                        v[a] += c * ut * ml[a];
                    }
                    phi += c * um;
                }
            }
            let tv = dot(t, &v);
            let s = sj * be / wlen;
            for a in 0..3 {
                acc[a] += s * (v[a] - t[a] * tv + phi * t[a]);
            }
        }
        drift[k] = acc;
    }
    if ring {
        drift[n] = drift[0];
    }
}

/// (G^-1)_{il} of the cyclic Gram matrix after `metric_weights`: (T^-1)_{il} - (Z W' Z^T)_{il}, T^-1 of the
/// tridiagonal part from its forward and backward pivots (distance <= 2) or its columns Z = T^-1 [e_0, e_{N-1}]
/// (the pairs that wrap around: one index is 0 or N - 1), W' = `sc.kw`.
fn ring_inverse(sc: &Scratch, n: usize, i: usize, l: usize) -> f64 {
    let (a, b) = (i.min(l), i.max(l));
    let tdiag = |j: usize| 1.0 / (sc.r[j] + sc.s[j] - sc.di[j]);
    let t = match b - a {
        0 => tdiag(a),
        1 => {
            let g = sc.up[a];
            -g / (sc.r[a] * sc.s[a + 1] - g * g)
        }
        2 => sc.up[a] * sc.up[a + 1] / (sc.r[a] * sc.r[a + 1]) * tdiag(a + 2),
        _ if a == 0 => sc.z0[b],
        _ if b == n - 1 => sc.z1[a],
        _ => {
            // not needed by D (cyclic distance > 2); the general product formula for completeness
            let mut v = tdiag(b);
            for k in a..b {
                v *= -sc.up[k] / sc.r[k];
            }
            v
        }
    };
    let (zi, zl) = ([sc.z0[i], sc.z1[i]], [sc.z0[l], sc.z1[l]]);
    let mut w = 0.0;
    for p in 0..2 {
        for q in 0..2 {
            w += zi[p] * sc.kw[p][q] * zl[q];
        }
    }
    t - w
}

/// The Fixman force of `add_metric`; `through_m`: also the gradient through the tangents of M (the
/// pseudo-potential's full gradient), else through the bond directions at fixed M only.
fn metric_force(mob: &Mobility, sc: &mut Scratch, u: &[V3], kt: f64, f: &mut [V3], through_m: bool) {
    let n = u.len();
    let ring = mob.ring;
    gram(mob, u, &mut sc.di, &mut sc.up);
    metric_weights(mob, sc, n);
    let (al, be) = (mob.alpha, mob.beta);
    sc.gu.iter_mut().for_each(|g| *g = [0.0; 3]);
    sc.gt.iter_mut().for_each(|g| *g = [0.0; 3]);
    for j in 0..n {
        // d ln det / d G_jj = (G^-1)_jj; G_jj = Q_j(u_j, u_j) + Q_{j+1}(u_j, u_j), Q_k(v, w) = v.M_k w
        let w = sc.wd[j];
        for k in [j, j + 1] {
            if !mob.free[k] {
                continue;
            }
            let t = &mob.t[k];
            let tu = dot(t, &u[j]);
            for c in 0..3 {
                sc.gu[j][c] += 2.0 * w * (al * u[j][c] + be * t[c] * tu);
                sc.gt[k][c] += 2.0 * w * be * u[j][c] * tu;
            }
        }
        // G_{j,j+1} = -Q_{j+1}(u_j, u_{j+1}) (ring: j = N - 1 pairs with bond 0 at node N);
        // d ln det / d G_{j,j+1} = 2 (G^-1)_{j,j+1} (symmetric pair)
        let jn = if j + 1 < n { j + 1 } else if ring { 0 } else { continue };
        if mob.free[j + 1] {
            let w = sc.wo[j];
            let t = &mob.t[j + 1];
            let (t0, t1) = (dot(t, &u[j]), dot(t, &u[jn]));
            for c in 0..3 {
                sc.gu[j][c] += w * (al * u[jn][c] + be * t[c] * t1);
                sc.gu[jn][c] += w * (al * u[j][c] + be * t[c] * t0);
                sc.gt[j + 1][c] += w * be * (u[j][c] * t1 + u[jn][c] * t0);
            }
        }
    }
    if be != 0.0 && through_m {
        if ring {
            // node N is node 0: one tangent
            let g = sc.gt[n];
            for c in 0..3 {
                sc.gt[0][c] += g[c];
            }
        }
        // tangents t_k = w_k/|w_k|: d/dw = (I - t t) d/dt / |w|; w_k = u_{k-1} + u_k inside (and at a ring's node
        // 0, u_{N-1} + u_0), the end bond at the ends
        for k in 0..(if ring { n } else { n + 1 }) {
            if !mob.free[k] {
                continue;
            }
            let (prev, next) = if ring {
                (Some(if k == 0 { n - 1 } else { k - 1 }), Some(k))
            } else {
                (k.checked_sub(1), if k < n { Some(k) } else { None })
            };
            let mut wv = [0.0; 3];
            for b in [prev, next].into_iter().flatten() {
                for c in 0..3 {
                    wv[c] += u[b][c];
                }
            }
            let l = dot(&wv, &wv).sqrt();
            let t = &mob.t[k];
            let gt = sc.gt[k];
            let tg = dot(t, &gt);
            let gw = [(gt[0] - t[0] * tg) / l, (gt[1] - t[1] * tg) / l, (gt[2] - t[2] * tg) / l];
            for b in [prev, next].into_iter().flatten() {
                for c in 0..3 {
                    sc.gu[b][c] += gw[c];
                }
            }
        }
    }
    for j in 0..n {
        let jn = if ring && j + 1 == n { 0 } else { j + 1 };
        for c in 0..3 {
            // b_j = x_{j+1} - x_j
            f[jn][c] -= 0.5 * kt * sc.gu[j][c];
            f[j][c] += 0.5 * kt * sc.gu[j][c];
        }
    }
    if ring {
        f[n] = f[0];
    }
}

#[cfg(test)]
mod projection_tests {
    use super::{project, Mobility, Scratch};
    use crate::rodbd::{dot, RodParams, V3};

    #[test]
    fn projection_meets_its_tolerance_where_it_skips_the_last_residual() {
        // after a Newton step whose bound puts the next residual below the tolerance, `project` does not evaluate
        // it: the result must still meet the tolerance (max |g_j| < 1e-12 ds^2), for kicks from large (several
        // Newton steps) to tiny (the first step is the last); clamped anisotropic, free and ring rods
        let ds = 3.4;
        for (clamped, ring, n) in [(true, false, 12), (false, false, 30), (false, true, 9)] {
            let p = RodParams { n_segments: n, ds, k: [200.0; 3], kappa0: vec![[0.0; 3]; n], kt: 4.1, xi_par: 1.0,
                                xi_perp: 2.0, spin_friction: 10.0, dt: 0.1, metric: false,
                                clamp: if clamped { [Some([1.0, 0.0, 0.0, 0.0]); 2] } else { [None; 2] }, ring,
                                end_force: [0.0; 3], end_torque: [0.0; 3], elec: None, hydro: None };
            let x: Vec<V3> = if ring {
                let r = ds / (2.0 * (std::f64::consts::PI / n as f64).sin());
                (0..=n).map(|k| {
                    let a = 2.0 * std::f64::consts::PI * (k % n) as f64 / n as f64;
                    [r * a.cos(), r * a.sin(), 0.0]
                }).collect()
            } else {
                crate::rodbd::tests::jittered_rod(n, ds, [0.3, 0.2, 0.1]).1
            };
            let u: Vec<V3> = (0..n).map(|j| std::array::from_fn(|a| x[j + 1][a] - x[j][a])).collect();
            let mut mob = Mobility::new(&p);
            mob.update(&u);
            for amp in [0.2, 0.05, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8] {
                let mut y: Vec<V3> = (0..=n).map(|k| {
                    let fixed = clamped && (k == 0 || k == n);
                    std::array::from_fn(|a| x[k][a] + if fixed { 0.0 } else { amp * ((k % n * 3 + a) as f64).sin() })
                }).collect();
                if ring {
                    y[n] = y[0];
                }
                let mut sc = Scratch::new(n);
                let mut out = vec![[0.0; 3]; n + 1];
                project(&mob, &mut sc, &u, &y, ds, &mut out)
                    .unwrap_or_else(|r| panic!("clamped {clamped} ring {ring} kick {amp}: no convergence, {r:e}"));
                let worst = (0..n).map(|j| {
                    let d: V3 = std::array::from_fn(|a| out[j + 1][a] - out[j][a]);
                    (dot(&d, &d) - ds * ds).abs() / (ds * ds)
                }).fold(0.0, f64::max);
                assert!(worst < 1e-12, "clamped {clamped} ring {ring} kick {amp}: residual {worst:e}");
            }
        }
    }
}

//! The exact Jacobian of the split step's node forces (`implicit_split_fd::eval`: `elastic_scaled`'s node
//! forces with the radial part off, bending scaled by rho_j rho_{j+1}, the spins frozen) with respect to the
//! node increments, by forward-mode dual numbers (`dual`) over the local pieces of the force:
//!
//! * segment j: the midpoint bond c_j = u_j + (dx_{j+1} - dx_j)/2 -> the frame q_j transported onto it and
//!   rho_j = |c_j|/ds (3 tangents: c_j);
//! * joint j (segments j, j + 1): `joint_w`'s derivatives (before, after) with the weight rho_j rho_{j+1}
//!   (6 tangents: c_j, c_{j+1}); a clamp's half joint with the weight of its segment (3 tangents);
//! * segment j's force term g_j = (tau_j x d3_j)/|c_j|, tau_j = -R(q_j) (after_{j-1} + before_j [+ clamp]),
//!   i.e. (de^1 d2 - de^2 d1)/|c_j| in de's body components: its derivatives by c_{j-1}, c_j, c_{j+1} by the
//!   product rule from the joints' (de) and the segment's (d1, d2, rho_j) dual parts;
//!
//! and the node forces f_k = g_{k-1} - g_k with dc_j/d(dx_{j+1}) = 1/2, dc_j/d(dx_j) = -1/2. One evaluation
//! with derivatives replaces `take_b`'s 15 coloured finite differences (the same function differentiated
//! exactly instead of to ~1e-7; section 11 of docs/design/rod_bd_midpoint_rows.md for the costs).

use super::dual::{dcross, ddot, dframe, dlog_beta, dqmul, DQ, DV, D};
use super::{d3, fast_trig, qconj, qmul, Quat, RodParams, V3};

/// A 3 x 3 block (rows: force components, columns: increment components).
pub(super) type M3 = [[f64; 3]; 3];

/// Scratch of the Jacobian: the segments' and joints' dual values and, per segment j, the blocks
/// d g_j / d c_i for i = j - 1, j, j + 1 (`gblk[j][i + 1 - j]`), from which `block` sums the node blocks.
pub(super) struct Hess {
    q: Vec<DQ<3>>,
    rho: Vec<D<3>>,
    before: Vec<[D<6>; 2]>,
    after: Vec<[D<6>; 2]>,
    gblk: Vec<[M3; 3]>,
    /// The values g_j (the node forces are `implicit_split_fd::forces` of them).
    pub(super) g: Vec<V3>,
    /// The joints' w, |v| and half angles (batched through `fast_trig` before the duals).
    hw: Vec<f64>,
    hn: Vec<f64>,
    ha: Vec<f64>,
}

impl Hess {
    pub(super) fn new(n: usize) -> Self {
        let z3 = D::<3>::c(0.0);
        let z6 = D::<6>::c(0.0);
        Hess { q: vec![[z3; 4]; n], rho: vec![z3; n], before: vec![[z6; 2]; n], after: vec![[z6; 2]; n],
               gblk: vec![[[[0.0; 3]; 3]; 3]; n], g: vec![[0.0; 3]; n], hw: vec![0.0; n], hn: vec![0.0; n], ha: vec![0.0; n] }
    }

    /// The segment blocks at the increments `dx` (`row` gives the node forces' d f_k / d dx_l, pN/nm) and the
    /// values g_j.
    pub(super) fn eval(&mut self, p: &RodParams, q: &[Quat], u: &[V3], dx: &[V3]) {
        let n = p.n_segments;
        let ds = p.ds;
        for j in 0..n {
            (self.q[j], self.rho[j]) = segment(&q[j], &u[j], &dx[j], &dx[j + 1], ds);
        }
        // the joints' half angles atan2(|v|, w) first, in one vectorised pass (as `elastic`'s)
        for j in 0..n - 1 {
            let r = qmul(&qconj(&self.q[j].map(|x| x.v)), &self.q[j + 1].map(|x| x.v));
            let s = if r[0] < 0.0 { -1.0 } else { 1.0 };
            self.hw[j] = s * r[0];
            self.hn[j] = (r[1] * r[1] + r[2] * r[2] + r[3] * r[3]).sqrt();
        }
        fast_trig::atan2_nonneg_slices(&self.hn[..n - 1], &self.hw[..n - 1], &mut self.ha[..n - 1]);
        for j in 0..n - 1 {
            let r = rel(&self.q[j], &self.q[j + 1]);
            let (ra, rb) = (self.rho[j], self.rho[j + 1]);
            // rho_j rho_{j+1}: slots 0..3 from c_j, 3..6 from c_{j+1}
            let w = D { v: ra.v * rb.v, d: std::array::from_fn(|i| if i < 3 { ra.d[i] * rb.v } else { ra.v * rb.d[i - 3] }) };
            (self.before[j], self.after[j]) = joint(p, &r, ds, &p.kappa0[j], w, Some(self.ha[j]));
        }
        let conj = |q: &DQ<3>| [q[0], -q[1], -q[2], -q[3]];
        let clamp0 = p.clamp[0].map(|qc| joint(p, &dqmul(&qconj(&qc).map(D::c), &self.q[0]), 0.5 * ds, &p.kappa0[0], self.rho[0], None).1);
        let clamp1 = p.clamp[1].map(|qc| joint(p, &dqmul(&conj(&self.q[n - 1]), &qc.map(D::c)), 0.5 * ds, &p.kappa0[n - 2], self.rho[n - 1], None).0);
        for j in 0..n {
            // de_j's first two components (the third does not enter g_j) and their derivatives by (c_{j-1},
            // c_j, c_{j+1}) in slots 0..3, 3..6, 6..9
            let (mut e, mut dd) = ([0.0; 2], [[0.0; 9]; 2]);
            let mut add = |v: &[D<6>; 2], off: usize| {
                for a in 0..2 {
                    e[a] += v[a].v;
                    for (s, x) in v[a].d.iter().enumerate() {
                        dd[a][off + s] += x;
                    }
                }
            };
            if j >= 1 {
                add(&self.after[j - 1], 0);
            }
            if j + 1 < n {
                add(&self.before[j], 3);
            }
            let clamp = if j == 0 { clamp0.as_ref() } else { None }.or(if j == n - 1 { clamp1.as_ref() } else { None });
            if let Some(c) = clamp {
                for a in 0..2 {
                    e[a] += c[a].v;
                    for s in 0..3 {
                        dd[a][3 + s] += c[a].d[s];
                    }
                }
            }
            // g_j = (tau_j x d3_j)/|c_j| with tau_j = -(d1 de^1 + d2 de^2 + d3 de^3): (de^1 d2 - de^2 d1)/|c_j|
            // (d1 x d3 = -d2, d2 x d3 = d1); the frame and rho depend on c_j alone (slot 3..6)
            let fr = dframe(&self.q[j]);
            let inv = D::c(1.0) / (self.rho[j] * ds);
            let (pv, qv): (DV<3>, DV<3>) = (fr[1].map(|v| v * inv), fr[0].map(|v| v * inv));
            let mut gd = [[0.0; 9]; 3];
            for r in 0..3 {
                for s in 0..9 {
                    gd[r][s] = dd[0][s] * pv[r].v - dd[1][s] * qv[r].v;
                }
                for s in 0..3 {
                    gd[r][3 + s] += e[0] * pv[r].d[s] - e[1] * qv[r].d[s];
                }
            }
            for o in 0..3 {
                self.gblk[j][o] = std::array::from_fn(|r| std::array::from_fn(|c| gd[r][3 * o + c]));
            }
            self.g[j] = std::array::from_fn(|r| e[0] * pv[r].v - e[1] * qv[r].v);
        }
    }

    /// Node k's row of blocks d f_k / d dx_l, l = k - 2..=k + 2 (`[l + 2 - k]`; zero where l is not a node), from
    /// the segment blocks: f_k = g_{k-1} - g_k, and c_i moves with dx_{i+1} (+1/2) and dx_i (-1/2).
    #[inline]
    pub(super) fn row(&self, k: usize, n: usize) -> [M3; 5] {
        let mut b = [[[0.0; 3]; 3]; 5];
        for (j, sr) in [(k.wrapping_sub(1), 0.5), (k, -0.5)] {
            if j >= n {
                continue;
            }
            for o in 0..3 {
                // c_i, i = j - 1 + o, enters blocks l = i + 1 (+) and l = i (-): slots i + 3 - k and i + 2 - k
                let Some(i) = (j + o).checked_sub(1).filter(|&i| i < n) else { continue };
                let g = &self.gblk[j][o];
                let (hi, lo) = (i + 3 - k, i + 2 - k);
                for r in 0..3 {
                    for c in 0..3 {
                        let v = sr * g[r][c];
                        b[hi][r][c] += v;
                        b[lo][r][c] -= v;
                    }
                }
            }
        }
        b
    }

    /// d f_k / d dx_l (|k - l| <= 2, both in 0..=N): `row`'s block (tests).
    #[cfg(test)]
    pub(super) fn block(&self, k: usize, l: usize, n: usize) -> M3 {
        self.row(k, n)[l + 2 - k]
    }
}

/// Segment j's frame transported onto its midpoint bond and rho_j, with derivatives by the bond c_j.
#[inline(always)]
fn segment(q0: &Quat, u: &V3, dxa: &V3, dxb: &V3, ds: f64) -> (DQ<3>, D<3>) {
    let c: DV<3> = std::array::from_fn(|a| D::var(u[a] + 0.5 * (dxb[a] - dxa[a]), a));
    let l = ddot(&c, &c).sqrt();
    let t: DV<3> = c.map(|v| v / l);
    let a = d3(q0).map(D::c);
    let cd = ddot(&a, &t);
    let ax = dcross(&a, &t);
    let r = dqmul(&[cd + 1.0, ax[0], ax[1], ax[2]], &q0.map(D::c));
    let inv = D::c(1.0) / (r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]).sqrt();
    (r.map(|v| v * inv), l / ds)
}

/// The relative rotation q_a^* q_b of two dual frames that depend on different bonds (c_j, c_{j+1}): its
/// derivatives in slots 0..3 (through q_a) and 3..6 (through q_b), by seven plain quaternion products.
#[inline(always)]
fn rel(qa: &DQ<3>, qb: &DQ<3>) -> DQ<6> {
    let (av, bv): (Quat, Quat) = (qa.map(|x| x.v), qb.map(|x| x.v));
    let ac = qconj(&av);
    let v = qmul(&ac, &bv);
    let da: [Quat; 3] = std::array::from_fn(|i| qmul(&qconj(&qa.map(|x| x.d[i])), &bv));
    let db: [Quat; 3] = std::array::from_fn(|i| qmul(&ac, &qb.map(|x| x.d[i])));
    std::array::from_fn(|c| D { v: v[c], d: std::array::from_fn(|i| if i < 3 { da[i][c] } else { db[i - 3][c] }) })
}

/// `implicit_mid::joint_w` with `bend_only` and the twist weight 1 on a dual relative rotation r = q_a^* q_b:
/// the first two (bending) components of (before, after), the only ones the node forces use.
#[inline(always)]
fn joint<const N: usize>(p: &RodParams, r: &DQ<N>, h: f64, kappa0: &V3, wb: D<N>, half: Option<f64>) -> ([D<N>; 2], [D<N>; 2]) {
    let (th, b) = dlog_beta(r, half);
    let m: DV<N> = std::array::from_fn(|a| {
        let d = th[a] / h - kappa0[a];
        if a < 2 { wb * d * p.k[a] } else { d * p.k[a] }
    });
    let tm = dcross(&th, &m);
    // the first two components of th x tm
    let ttm = [th[1] * tm[2] - th[2] * tm[1], th[2] * tm[0] - th[0] * tm[2]];
    let (half, bt): ([D<N>; 2], [D<N>; 2]) = (std::array::from_fn(|a| tm[a] * 0.5), std::array::from_fn(|a| b * ttm[a]));
    (std::array::from_fn(|a| -(m[a] + half[a] + bt[a])), std::array::from_fn(|a| m[a] - half[a] + bt[a]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Stream;
    use crate::rodbd::implicit_split_fd::Fd;

    /// The jittered anisotropic rod (kappa0 != 0) with node increments of ~0.08 ds that turn the bonds away
    /// from the frames' d3 (so the transport and rho_j != 1 matter): (params, frames, bonds u, increments).
    fn case(clamped: bool) -> (RodParams, Vec<Quat>, Vec<V3>, Vec<V3>) {
        let (p, q, x, _) = crate::rodbd::tests::jittered_case(clamped);
        let n = p.n_segments;
        let u: Vec<V3> = (0..n).map(|j| std::array::from_fn(|c| x[j + 1][c] - x[j][c])).collect();
        let mut rng = Stream::new(5, 2, 0);
        let dx = (0..=n).map(|_| std::array::from_fn(|_| 0.04 * rng.normal())).collect();
        (p, q, u, dx)
    }

    /// The exact Jacobian equals central differences of `implicit_split_fd`'s node forces (the function the
    /// residual evaluates; step 1e-5 nm, truncation ~1e-10 relative) to 1e-8 of its largest entry, every block
    /// within two nodes and zero beyond, free and clamped anisotropic rods with kappa0 != 0.
    #[test]
    fn exact_b_equals_central_differences_of_the_forces() {
        for clamped in [false, true] {
            let (p, q, u, dx) = case(clamped);
            let n = p.n_segments;
            let mut hs = Hess::new(n);
            hs.eval(&p, &q, &u, &dx);
            let scale = (0..=n).flat_map(|k| (k.saturating_sub(2)..=(k + 2).min(n)).map(move |l| (k, l))).flat_map(|(k, l)| hs.block(k, l, n).into_iter().flatten()).fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(scale > 100.0, "a stiff rod ({scale:e} pN/nm)");
            let mut fd = Fd::new(n);
            let (mut fp, mut fm) = (vec![[0.0; 3]; n + 1], vec![[0.0; 3]; n + 1]);
            let e = 1e-5;
            let mut worst = 0.0f64;
            for l in 0..=n {
                for c in 0..3 {
                    let mut d = dx.clone();
                    d[l][c] += e;
                    fd.base(&p, &q, &u, &d, &mut fp);
                    d[l][c] -= 2.0 * e;
                    fd.base(&p, &q, &u, &d, &mut fm);
                    for k in 0..=n {
                        for r in 0..3 {
                            let num = (fp[k][r] - fm[k][r]) / (2.0 * e);
                            let ana = if k.abs_diff(l) <= 2 { hs.block(k, l, n)[r][c] } else { 0.0 };
                            worst = worst.max((num - ana).abs() / scale);
                        }
                    }
                }
            }
            assert!(worst < 1e-8, "clamped {clamped}: exact vs central differences {worst:e} of {scale:e}");
        }
    }
}

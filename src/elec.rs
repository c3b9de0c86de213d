//! Screened Coulomb (Debye-Hueckel) interactions between point charges.
//!
//!     E = C sum_{pairs} q_i q_j exp(-kappa r_ij) / r_ij
//!
//! with C the Bjerrum length (so that E is in kT when charges are in e and lengths in nm) and kappa the
//! inverse Debye length (0: unscreened). Pairs beyond `cutoff` are skipped (cell list of side `cutoff`);
//! for the discretised rod, pairs closer than `s_exclude` in arclength are excluded (the near-diagonal of
//! the self-interaction, where the line-charge model is not valid). For a closed ring (`period` > 0, the
//! contour length) the arclength distance is periodic, min(|s - s'|, period - |s - s'|): otherwise the
//! points on either side of the junction s = 0 = L would interact as if they were far apart along the rod.
//!
//! Each point's force is summed over its own neighbours in a fixed order, so the result is deterministic
//! and independent of the thread count (every pair is evaluated twice, once for each partner: no races,
//! no reduction).

use crate::cells::CellList;
use rayon::prelude::*;

pub struct Pairs<'a> {
    pub x: &'a [[f64; 3]],
    pub q: &'a [f64],
    pub s: Option<&'a [f64]>,
    pub s_exclude: f64,
    /// contour length of a closed ring (periodic arclength distance); 0 for an open rod
    pub period: f64,
    pub kappa: f64,
    pub cutoff: f64,
    pub c: f64,
}

/// phi(r) and its derivative, with F_i = phi(r) (x_i - x_j) q_i q_j C and E_pair = C q q exp(-k r)/r.
#[inline]
fn kernel(r: f64, kappa: f64) -> (f64, f64, f64) {
    let e = (-kappa * r).exp();
    let u = e / r; // energy per C q q
    // -dU/dr / r = e (1 + k r) / r^3
    let phi = e * (1.0 + kappa * r) / (r * r * r);
    // dphi/dr
    let dphi = -e * (3.0 + 3.0 * kappa * r + kappa * kappa * r * r) / (r * r * r * r);
    (u, phi, dphi)
}

/// Arclength distance of two points, periodic on a closed ring of contour length `period` (> 0).
#[inline]
pub fn arc_distance(a: f64, b: f64, period: f64) -> f64 {
    let d = (a - b).abs();
    if period > 0.0 {
        let d = d % period;
        d.min(period - d)
    } else {
        d
    }
}

/// Visit, for point i, all partners j within the cutoff (and outside the arclength exclusion).
fn for_partners(p: &Pairs, grid: Option<&CellList>, i: usize, mut f: impl FnMut(usize, [f64; 3], f64)) {
    let xi = p.x[i];
    let rc2 = p.cutoff * p.cutoff;
    let mut visit = |j: usize| {
        if j == i {
            return;
        }
        if let Some(s) = p.s {
            if arc_distance(s[i], s[j], p.period) < p.s_exclude {
                return;
            }
        }
        let d = [xi[0] - p.x[j][0], xi[1] - p.x[j][1], xi[2] - p.x[j][2]];
        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        if r2 < rc2 && r2 > 0.0 {
            f(j, d, r2.sqrt());
        }
    };
    match grid {
        Some(g) => g.around(&xi, &mut visit),
        None => (0..p.x.len()).for_each(&mut visit),
    }
}

fn grid_for(p: &Pairs) -> Option<CellList> {
    // a cell list pays off only when the cutoff is small against the extent of the points
    if p.cutoff.is_finite() && p.x.len() > 64 {
        Some(CellList::new(p.x, p.cutoff))
    } else {
        None
    }
}

/// Energy and forces of the self-interaction of a set of point charges.
pub fn self_energy_forces(p: &Pairs) -> (f64, Vec<[f64; 3]>) {
    let grid = grid_for(p);
    let per: Vec<(f64, [f64; 3])> = (0..p.x.len())
        .into_par_iter()
        .map(|i| {
            let mut e = 0.0;
            let mut f = [0.0; 3];
            for_partners(p, grid.as_ref(), i, |j, d, r| {
                let (u, phi, _) = kernel(r, p.kappa);
                let qq = p.c * p.q[i] * p.q[j];
                e += 0.5 * qq * u;
                for k in 0..3 {
                    f[k] += qq * phi * d[k];
                }
            });
            (e, f)
        })
        .collect();
    let e = per.iter().map(|t| t.0).sum();
    (e, per.into_iter().map(|t| t.1).collect())
}

/// Energy of the charges `x, q` in the field of fixed charges `y, qy`, and the forces on `x`.
pub fn external_energy_forces(x: &[[f64; 3]], q: &[f64], y: &[[f64; 3]], qy: &[f64], kappa: f64, cutoff: f64, c: f64)
                              -> (f64, Vec<[f64; 3]>) {
    let rc2 = cutoff * cutoff;
    let grid = if cutoff.is_finite() && y.len() > 64 { Some(CellList::new(y, cutoff)) } else { None };
    let per: Vec<(f64, [f64; 3])> = (0..x.len())
        .into_par_iter()
        .map(|i| {
            let mut e = 0.0;
            let mut f = [0.0; 3];
            let mut visit = |k: usize| {
                let d = [x[i][0] - y[k][0], x[i][1] - y[k][1], x[i][2] - y[k][2]];
                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                if r2 < rc2 && r2 > 0.0 {
                    let (u, phi, _) = kernel(r2.sqrt(), kappa);
                    let qq = c * q[i] * qy[k];
                    e += qq * u;
                    for a in 0..3 {
                        f[a] += qq * phi * d[a];
                    }
                }
            };
            match &grid {
                Some(g) => g.around(&x[i], &mut visit),
                None => (0..y.len()).for_each(&mut visit),
            }
            (e, f)
        })
        .collect();
    let e = per.iter().map(|t| t.0).sum();
    (e, per.into_iter().map(|t| t.1).collect())
}

/// Dense Jacobian dF_i/dx_j (3M x 3M, row-major) of the self-interaction forces, for Newton solvers.
pub fn self_force_jacobian(p: &Pairs) -> Vec<f64> {
    let m = p.x.len();
    let grid = grid_for(p);
    let rows: Vec<Vec<f64>> = (0..m)
        .into_par_iter()
        .map(|i| {
            // rows 3i..3i+3 of the Jacobian
            let mut row = vec![0.0; 3 * 3 * m];
            for_partners(p, grid.as_ref(), i, |j, d, r| {
                let (_, phi, dphi) = kernel(r, p.kappa);
                let qq = p.c * p.q[i] * p.q[j];
                // dF_i/dx_i = qq (phi I + dphi/r d d^T); dF_i/dx_j = -(same)
                for a in 0..3 {
                    for b in 0..3 {
                        let v = qq * ((if a == b { phi } else { 0.0 }) + dphi / r * d[a] * d[b]);
                        row[a * 3 * m + 3 * i + b] += v;
                        row[a * 3 * m + 3 * j + b] -= v;
                    }
                }
            });
            row
        })
        .collect();
    rows.concat()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize) -> (Vec<[f64; 3]>, Vec<f64>) {
        let mut rng = crate::rng::Stream::new(2, 0, 0);
        let x: Vec<[f64; 3]> = (0..n).map(|_| [rng.uniform() * 20.0, rng.uniform() * 20.0, rng.uniform() * 20.0]).collect();
        let q: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.3).collect();
        (x, q)
    }

    #[test]
    fn forces_are_minus_gradient_and_grid_matches_all_pairs() {
        let (x, q) = cloud(150);
        for cutoff in [f64::INFINITY, 8.0] {
            let p = Pairs { x: &x, q: &q, s: None, s_exclude: 0.0, period: 0.0, kappa: 0.3, cutoff, c: 0.7 };
            let (e, f) = self_energy_forces(&p);
            // all-pairs reference
            let mut eref = 0.0;
            for i in 0..x.len() {
                for j in i + 1..x.len() {
                    let d = [x[i][0] - x[j][0], x[i][1] - x[j][1], x[i][2] - x[j][2]];
                    let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    if r < cutoff {
                        eref += 0.7 * q[i] * q[j] * (-0.3 * r).exp() / r;
                    }
                }
            }
            assert!((e - eref).abs() < 1e-10 * eref.abs().max(1.0));
            if cutoff.is_infinite() {
                let energy = |y: &[[f64; 3]]| self_energy_forces(&Pairs { x: y, ..p }).0;
                crate::fd::assert_minus_gradient(&x, &f, energy, [0usize, 17, 99], 1e-6, 1e-6);
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let (x, q) = cloud(30);
        let p = Pairs { x: &x, q: &q, s: None, s_exclude: 0.0, period: 0.0, kappa: 0.2, cutoff: f64::INFINITY, c: 1.0 };
        let jac = self_force_jacobian(&p);
        let m = x.len();
        let h = 1e-6;
        for &j in &[0usize, 7] {
            for b in 0..3 {
                let (xp, xm) = crate::fd::displaced(&x, j, b, h);
                let fp = self_energy_forces(&Pairs { x: &xp, ..p }).1;
                let fm = self_energy_forces(&Pairs { x: &xm, ..p }).1;
                for i in 0..m {
                    for a in 0..3 {
                        let fd = (fp[i][a] - fm[i][a]) / (2.0 * h);
                        let an = jac[(3 * i + a) * 3 * m + 3 * j + b];
                        assert!((fd - an).abs() < 1e-5 * (1.0 + fd.abs()), "i={i} a={a} j={j} b={b}: {fd} vs {an}");
                    }
                }
            }
        }
    }

    #[test]
    fn periodic_exclusion_on_a_ring() {
        // points on a circle: with the periodic distance, the neighbours across s = 0 = L are excluded too,
        // so every point has the same number of partners and the same |force| (rotational symmetry)
        let m = 40;
        let l = 40.0;
        let rad = l / (2.0 * std::f64::consts::PI);
        let s: Vec<f64> = (0..m).map(|k| k as f64 * l / m as f64).collect();
        let x: Vec<[f64; 3]> = s.iter().map(|&t| [rad * (t / rad).cos(), rad * (t / rad).sin(), 0.0]).collect();
        let q = vec![1.0; m];
        let p = Pairs { x: &x, q: &q, s: Some(&s), s_exclude: 3.0, period: l, kappa: 0.5, cutoff: f64::INFINITY, c: 1.0 };
        let (_, f) = self_energy_forces(&p);
        let norm = |v: &[f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        for fi in &f {
            assert!((norm(fi) - norm(&f[m / 2])).abs() < 1e-12 * norm(&f[m / 2]));
        }
        let open = Pairs { period: 0.0, ..p };
        let (_, fo) = self_energy_forces(&open);
        assert!((norm(&fo[0]) - norm(&fo[m / 2])).abs() > 1e-3 * norm(&fo[m / 2]));
        assert!((arc_distance(0.5, 39.5, l) - 1.0).abs() < 1e-12 && (arc_distance(0.5, 39.5, 0.0) - 39.0).abs() < 1e-12);
        let jac = self_force_jacobian(&p);
        // translation invariance of the forces: each row of the Jacobian sums to zero over the columns j
        for r in 0..3 * m {
            let mut sums = [0.0; 3];
            for j in 0..m {
                for b in 0..3 {
                    sums[b] += jac[r * 3 * m + 3 * j + b];
                }
            }
            assert!(sums.iter().all(|v| v.abs() < 1e-10));
        }
    }

    #[test]
    fn tiny_cutoff_finds_no_pair() {
        // a cutoff 1e-9 of the extent: same (empty) result as all pairs (the cell list stays small, see cells.rs)
        let (x, q) = cloud(200);
        let p = Pairs { x: &x, q: &q, s: None, s_exclude: 0.0, period: 0.0, kappa: 1e9, cutoff: 2e-8, c: 1.0 };
        let (e, _) = self_energy_forces(&p);
        assert_eq!(e, 0.0);
    }
}

//! Excluded volume between non-adjacent segments of the bead-rod chain: a steep smooth repulsion of the
//! closest distance d between two segments (Weeks-Chandler-Andersen form),
//!
//!     U(d) = 4 eps [(sigma/d)^12 - (sigma/d)^6] + eps   for d < 2^(1/6) sigma,   0 beyond,
//!
//! with eps = kT. Its Barker-Henderson diameter d_BH = integral_0^rc (1 - exp(-U/kT)) dd is the hard-core
//! diameter it stands for; `dnarod.wlc.bd` chooses sigma so that d_BH is the requested DNA diameter, and
//! the pivot Monte Carlo with hard segments of that diameter is the reference. The force acts along the
//! line of closest approach and is shared between a segment's beads with the weights (1 - s, s) of the
//! closest point (the exact gradient of U(d(x)) wherever the closest points are unique).

use crate::cells::CellList;
use crate::chain::{closest_points, dot};

/// Steep repulsion between segments i, j with |i - j| >= 2 (energies in units of eps_kt kT).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExcludedVolume {
    pub sigma: f64,
    pub eps: f64,
}

impl ExcludedVolume {
    fn cutoff(&self) -> f64 {
        self.sigma * 2f64.powf(1.0 / 6.0)
    }

    /// U(d) / eps and -dU/dd / eps.
    #[inline]
    fn energy_force(&self, d: f64) -> (f64, f64) {
        let x6 = (self.sigma / d).powi(6);
        (4.0 * (x6 * x6 - x6) + 1.0, 24.0 * (2.0 * x6 * x6 - x6) / d)
    }

    /// Total energy (pN nm) and forces (pN, added to f) of the chain x at thermal energy kt. From
    /// `CELLS_FROM` segments on, the candidate pairs come from a cell list of the segment midpoints
    /// (O(N) instead of the O(N^2) pair loop, which cost 77 % of a freely draining step at 300 beads);
    /// each segment's candidates are sorted, so the pairs, and the order in which their forces are added,
    /// are those of the pair loop: the same bits.
    pub fn add_forces(&self, x: &[[f64; 3]], kt: f64, f: &mut [[f64; 3]]) -> f64 {
        if x.len() - 1 >= CELLS_FROM {
            self.add_forces_cells(x, kt, f)
        } else {
            self.add_forces_pairs(x, kt, f)
        }
    }

    /// Midpoints and lengths of the segments.
    fn segments(x: &[[f64; 3]]) -> (Vec<[f64; 3]>, Vec<f64>) {
        let n = x.len() - 1;
        let m = (0..n).map(|i| [(x[i][0] + x[i + 1][0]) * 0.5, (x[i][1] + x[i + 1][1]) * 0.5, (x[i][2] + x[i + 1][2]) * 0.5]).collect();
        let l = (0..n).map(|i| dot(&sub(&x[i + 1], &x[i]), &sub(&x[i + 1], &x[i])).sqrt()).collect();
        (m, l)
    }

    /// The O(N^2) loop over all pairs i < j - 1.
    fn add_forces_pairs(&self, x: &[[f64; 3]], kt: f64, f: &mut [[f64; 3]]) -> f64 {
        let n = x.len() - 1;
        let (m, l) = Self::segments(x);
        let mut e = 0.0;
        for i in 0..n {
            for j in i + 2..n {
                e += self.pair(x, i, j, &m, &l, kt, f);
            }
        }
        e
    }

    /// The same pairs from a cell list of the midpoints (radius: cutoff + the longest segment, beyond which
    /// the midpoint bound of `pair` rejects a pair anyway).
    fn add_forces_cells(&self, x: &[[f64; 3]], kt: f64, f: &mut [[f64; 3]]) -> f64 {
        let n = x.len() - 1;
        let (m, l) = Self::segments(x);
        let lmax = l.iter().cloned().fold(0.0, f64::max);
        let cells = CellList::new(&m, self.cutoff() + lmax);
        let mut cand = Vec::new();
        let mut e = 0.0;
        for i in 0..n {
            cand.clear();
            cells.around(&m[i], |j| {
                if j >= i + 2 {
                    cand.push(j)
                }
            });
            cand.sort_unstable();
            for &j in &cand {
                e += self.pair(x, i, j, &m, &l, kt, f);
            }
        }
        e
    }

    /// Energy (pN nm) of the pair of segments i, j and its forces added to f.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn pair(&self, x: &[[f64; 3]], i: usize, j: usize, m: &[[f64; 3]], l: &[f64], kt: f64, f: &mut [[f64; 3]]) -> f64 {
        let rc = self.cutoff();
        // two points of the segments are at least |m_i - m_j| - (l_i + l_j)/2 apart
        let reach = rc + 0.5 * (l[i] + l[j]);
        let dm = sub(&m[i], &m[j]);
        if dot(&dm, &dm) > reach * reach {
            return 0.0;
        }
        let (s, t, r) = closest_points(&x[i], &x[i + 1], &x[j], &x[j + 1]);
        let d2 = dot(&r, &r);
        if d2 >= rc * rc {
            return 0.0;
        }
        let d = d2.sqrt().max(1e-9);
        let (u, fm) = self.energy_force(d);
        let scale = fm * self.eps * kt / d;
        for a in 0..3 {
            let g = scale * r[a];
            f[i][a] += (1.0 - s) * g;
            f[i + 1][a] += s * g;
            f[j][a] -= (1.0 - t) * g;
            f[j + 1][a] -= t * g;
        }
        u * self.eps * kt
    }
}

/// Segments from which the cell list replaces the pair loop (below, building it costs more than it saves).
const CELLS_FROM: usize = 48;

#[inline]
fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_list_gives_the_pair_loop_bit_for_bit() {
        // a compact random chain of 150 segments (many contacts), bonds of 10 nm, cutoff ~ 4.5 nm
        let ev = ExcludedVolume { sigma: 4.0, eps: 1.0 };
        let mut rng = crate::rng::Stream::new(3, 1, 0);
        let mut x = vec![[0.0f64; 3]; 151];
        for k in 1..x.len() {
            let v = [rng.normal(), rng.normal(), rng.normal()];
            let n = dot(&v, &v).sqrt();
            // pulled back towards the origin: a globule
            for a in 0..3 {
                x[k][a] = x[k - 1][a] + 10.0 * v[a] / n - 0.05 * x[k - 1][a];
            }
        }
        let (mut f1, mut f2) = (vec![[0.0; 3]; 151], vec![[0.0; 3]; 151]);
        let e1 = ev.add_forces_pairs(&x, 4.1, &mut f1);
        let e2 = ev.add_forces_cells(&x, 4.1, &mut f2);
        assert!(e1 > 0.0 && e1.to_bits() == e2.to_bits(), "{e1} {e2}");
        assert!(f1.iter().flatten().zip(f2.iter().flatten()).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(150 >= CELLS_FROM);
    }

    #[test]
    fn forces_are_minus_the_gradient_of_the_energy() {
        let ev = ExcludedVolume { sigma: 4.0, eps: 1.0 };
        // a folded chain whose segments 0 and 3, 0 and 2 come close (crossing and end-point cases)
        let x = vec![[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 9.0, 1.0], [2.0, 3.5, 2.0], [3.0, -2.0, 2.5]];
        let mut f = vec![[0.0; 3]; 5];
        let e0 = ev.add_forces(&x, 4.1, &mut f);
        assert!(e0 > 0.0);
        let fmax = f.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        for k in 0..5 {
            for a in 0..3 {
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[k][a] += 1e-6;
                xm[k][a] -= 1e-6;
                let mut g = vec![[0.0; 3]; 5];
                let fd = -(ev.add_forces(&xp, 4.1, &mut g) - ev.add_forces(&xm, 4.1, &mut g)) / 2e-6;
                assert!((fd - f[k][a]).abs() < 1e-6 * fmax, "{k} {a}: {fd} vs {}", f[k][a]);
            }
        }
    }
}

//! Screened electrostatics of the discrete worm-like chain (segment-segment Debye-Hueckel).
//!
//! Each segment carries its charge nu b spread uniformly along it, represented by `nq` equal point
//! charges at the midpoints of nq equal sub-intervals (composite midpoint rule of the exact
//! segment-segment double integral; nq is chosen by the caller so that the spacing b / nq is below the
//! Debye length). Segments closer than `exclude + 1` in index (bonded neighbours by default) do not
//! interact: their interaction is part of the effective bending stiffness. Pairs whose segments are
//! farther apart than the cutoff are skipped by a bounding-sphere test on the midpoints.
//! Energies are in kT (charges in e, Bjerrum length in nm); forces in kT/nm, with the force on a charge
//! point at fraction t of segment (x_i, x_{i+1}) shared (1 - t, t) between the two beads.

#[derive(Clone, Copy, Debug)]
pub struct ChainElec {
    pub nq: usize,
    pub q_point: f64,
    pub kappa: f64,
    pub cutoff: f64,
    pub lb: f64,
    pub exclude: usize,
}

#[inline]
fn lerp(a: &[f64; 3], b: &[f64; 3], t: f64) -> [f64; 3] {
    [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])]
}

impl ChainElec {
    #[inline]
    fn t(&self, k: usize) -> f64 {
        (k as f64 + 0.5) / self.nq as f64
    }

    #[inline]
    fn far(&self, a0: &[f64; 3], a1: &[f64; 3], b0: &[f64; 3], b1: &[f64; 3]) -> bool {
        // two points on the segments are at least |m_a - m_b| - (l_a + l_b) / 2 apart
        let ma = lerp(a0, a1, 0.5);
        let mb = lerp(b0, b1, 0.5);
        let d2 = (ma[0] - mb[0]).powi(2) + (ma[1] - mb[1]).powi(2) + (ma[2] - mb[2]).powi(2);
        let la = ((a1[0] - a0[0]).powi(2) + (a1[1] - a0[1]).powi(2) + (a1[2] - a0[2]).powi(2)).sqrt();
        let lb = ((b1[0] - b0[0]).powi(2) + (b1[1] - b0[1]).powi(2) + (b1[2] - b0[2]).powi(2)).sqrt();
        let reach = self.cutoff + 0.5 * (la + lb);
        d2 > reach * reach
    }

    /// Interaction energy (kT) of two segments.
    pub fn pair_energy(&self, a0: &[f64; 3], a1: &[f64; 3], b0: &[f64; 3], b1: &[f64; 3]) -> f64 {
        if self.far(a0, a1, b0, b1) {
            return 0.0;
        }
        let rc2 = self.cutoff * self.cutoff;
        let mut e = 0.0;
        for k in 0..self.nq {
            let p = lerp(a0, a1, self.t(k));
            for l in 0..self.nq {
                let q = lerp(b0, b1, self.t(l));
                let r2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                if r2 < rc2 {
                    let r = r2.sqrt();
                    e += (-self.kappa * r).exp() / r;
                }
            }
        }
        e * self.lb * self.q_point * self.q_point
    }

    /// Energy (kT) and forces (kT/nm) on the four beads of two segments, added into f.
    fn pair_forces(&self, x: &[[f64; 3]], i: usize, j: usize, f: &mut [[f64; 3]]) -> f64 {
        let (a0, a1, b0, b1) = (&x[i], &x[i + 1], &x[j], &x[j + 1]);
        if self.far(a0, a1, b0, b1) {
            return 0.0;
        }
        let rc2 = self.cutoff * self.cutoff;
        let c = self.lb * self.q_point * self.q_point;
        let mut e = 0.0;
        for k in 0..self.nq {
            let tk = self.t(k);
            let p = lerp(a0, a1, tk);
            for l in 0..self.nq {
                let tl = self.t(l);
                let q = lerp(b0, b1, tl);
                let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                if r2 < rc2 {
                    let r = r2.sqrt();
                    let ex = (-self.kappa * r).exp();
                    e += c * ex / r;
                    let phi = c * ex * (1.0 + self.kappa * r) / (r2 * r);
                    for a in 0..3 {
                        let g = phi * d[a];
                        f[i][a] += (1.0 - tk) * g;
                        f[i + 1][a] += tk * g;
                        f[j][a] -= (1.0 - tl) * g;
                        f[j + 1][a] -= tl * g;
                    }
                }
            }
        }
        e
    }

    /// Total electrostatic energy (kT) of the chain with vertices x.
    pub fn energy(&self, x: &[[f64; 3]]) -> f64 {
        let n = x.len() - 1;
        let mut e = 0.0;
        for i in 0..n {
            for j in (i + self.exclude + 1)..n {
                e += self.pair_energy(&x[i], &x[i + 1], &x[j], &x[j + 1]);
            }
        }
        e
    }

    /// Adds the electrostatic forces (kT/nm) on every bead to f; returns the energy (kT).
    pub fn add_forces(&self, x: &[[f64; 3]], f: &mut [[f64; 3]]) -> f64 {
        let n = x.len() - 1;
        let mut e = 0.0;
        for i in 0..n {
            for j in (i + self.exclude + 1)..n {
                e += self.pair_forces(x, i, j, f);
            }
        }
        e
    }

    /// Energy change of a pivot move: only pairs (moved segment, fixed segment) change.
    /// `moved(s)` says whether segment s moved; `old` and `new` are the vertex positions.
    pub fn move_delta(&self, old: &[[f64; 3]], new: &[[f64; 3]], moved: impl Fn(usize) -> bool) -> f64 {
        let n = old.len() - 1;
        let mut de = 0.0;
        for s in 0..n {
            if !moved(s) {
                continue;
            }
            for t in 0..n {
                if moved(t) || s.abs_diff(t) <= self.exclude {
                    continue;
                }
                de += self.pair_energy(&new[s], &new[s + 1], &new[t], &new[t + 1])
                    - self.pair_energy(&old[s], &old[s + 1], &old[t], &old[t + 1]);
            }
        }
        de
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_forces_are_minus_gradient() {
        let el = ChainElec { nq: 5, q_point: 0.7, kappa: 0.5, cutoff: 25.0, lb: 0.7, exclude: 1 };
        let mut rng = crate::rng::Stream::new(4, 0, 0);
        let x: Vec<[f64; 3]> = (0..8).map(|i| [3.0 * rng.normal(), 3.0 * rng.normal(), 4.0 * i as f64]).collect();
        let mut f = vec![[0.0; 3]; 8];
        let e = el.add_forces(&x, &mut f);
        assert!((e - el.energy(&x)).abs() < 1e-12 * e.abs().max(1.0));
        crate::fd::assert_minus_gradient(&x, &f, |y| el.energy(y), 0..8, 1e-6, 1e-6);
    }

    #[test]
    fn move_delta_equals_energy_difference() {
        let el = ChainElec { nq: 4, q_point: 1.0, kappa: 0.3, cutoff: 30.0, lb: 0.7, exclude: 1 };
        let mut rng = crate::rng::Stream::new(9, 0, 0);
        let x: Vec<[f64; 3]> = (0..10).map(|i| [2.0 * rng.normal(), 2.0 * rng.normal(), 5.0 * i as f64]).collect();
        let mut y = x.clone();
        // rotate vertices 6.. about vertex 5 (segments 5.. move)
        for v in y.iter_mut().skip(6) {
            let d = [v[0] - x[5][0], v[1] - x[5][1]];
            v[0] = x[5][0] - d[1];
            v[1] = x[5][1] + d[0];
        }
        let de = el.move_delta(&x, &y, |s| s >= 5);
        assert!((de - (el.energy(&y) - el.energy(&x))).abs() < 1e-10);
    }
}

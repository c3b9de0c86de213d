//! Pivot Metropolis Monte Carlo of the discrete worm-like chain (Madras & Sokal 1988), as in the paper:
//! a random interior vertex k is chosen, the part of the chain on a random side of it is rotated about
//! vertex k by an angle uniform in [-d, d] about a uniformly random axis, and the move is accepted with
//! the Metropolis probability. Rotations keep every bond length and every other joint angle, so the energy
//! change is that of joint k alone. During equilibration d is adapted towards a target acceptance; it is
//! then frozen so that production is a proper (time-homogeneous) Markov chain.
//!
//! Optional excluded volume: segments are hard cylinders of diameter D (spherocylinder distance between
//! non-adjacent segments must be >= D). Overlaps of the moved part with the fixed part are found with a
//! cell list of segment midpoints (side b + D: two segments closer than D have midpoints closer than b + D),
//! not by testing all pairs.

use crate::cells::CellList;
use crate::chain::{closest_points, cross, dot, norm, Bending};
use crate::chain_elec::ChainElec;
use crate::rng::Stream;
use rayon::prelude::*;

const PURPOSE_PIVOT: u64 = 10;

pub struct PivotJob {
    pub n_segments: usize,
    pub b: f64,
    pub bending: Bending,
    pub equil_moves: usize,
    pub records: usize,
    pub moves_per_record: usize,
    pub d0: f64,
    pub target: f64,
    pub ev_diameter: f64,
    pub elec: Option<ChainElec>,
}

pub struct PivotChain {
    pub r: Vec<f64>,
    pub mean_cos: Vec<f64>,
    pub acceptance: f64,
    pub d_final: f64,
    pub overlaps_seen: u64,
    pub final_positions: Vec<[f64; 3]>,
}

/// Minimal distance between segments [p0, p1] and [q0, q1].
pub fn segment_distance(p0: &[f64; 3], p1: &[f64; 3], q0: &[f64; 3], q1: &[f64; 3]) -> f64 {
    norm(&closest_points(p0, p1, q0, q1).2)
}

fn rotation(axis: &[f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    let (x, y, z) = (axis[0], axis[1], axis[2]);
    let oc = 1.0 - c;
    [
        [c + x * x * oc, x * y * oc - z * s, x * z * oc + y * s],
        [y * x * oc + z * s, c + y * y * oc, y * z * oc - x * s],
        [z * x * oc - y * s, z * y * oc + x * s, c + z * z * oc],
    ]
}

#[inline]
fn joint_cs(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], bond2: f64) -> (f64, f64) {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - b[0], c[1] - b[1], c[2] - b[2]];
    (dot(&u, &v) / bond2, norm(&cross(&u, &v)) / bond2)
}

pub fn run_chain(job: &PivotJob, seed: u64, chain: u64) -> PivotChain {
    let n = job.n_segments;
    let b = job.b;
    let bond2 = b * b;
    let mut rng = Stream::new(seed, PURPOSE_PIVOT, chain);
    // straight start: overlap-free for any diameter < b, and equilibration removes the memory of it
    let mut x: Vec<[f64; 3]> = (0..=n).map(|i| [0.0, 0.0, i as f64 * b]).collect();
    let mut trial = x.clone();
    let ev = job.ev_diameter > 0.0;
    let mut cells = CellList::default();
    let mut mids: Vec<[f64; 3]> = Vec::with_capacity(n);
    let mut d = job.d0.clamp(1e-4, std::f64::consts::PI);
    let total_moves = job.equil_moves + job.records * job.moves_per_record;
    let mut out = PivotChain { r: Vec::with_capacity(job.records), mean_cos: Vec::with_capacity(job.records),
        acceptance: 0.0, d_final: 0.0, overlaps_seen: 0, final_positions: Vec::new() };
    let window = 500usize;
    let (mut win_acc, mut win_n, mut nwin) = (0usize, 0usize, 0usize);
    let mut prod_acc = 0u64;
    if n < 2 {
        // a single rigid segment has no internal degree of freedom
        for _ in 0..job.records {
            out.r.push(b);
            out.mean_cos.push(f64::NAN);
        }
        out.acceptance = 1.0;
        out.d_final = d;
        out.final_positions = x;
        return out;
    }
    for mv in 0..total_moves {
        let production = mv >= job.equil_moves;
        let k = 1 + rng.below(n - 1);
        let forward = rng.next_u64() & 1 == 1;
        let axis = rng.unit_sphere();
        let alpha = d * (2.0 * rng.uniform() - 1.0);
        let rot = rotation(&axis, alpha);
        let pk = x[k];
        let range = if forward { (k + 1)..(n + 1) } else { 0..k };
        for i in range.clone() {
            let rel = [x[i][0] - pk[0], x[i][1] - pk[1], x[i][2] - pk[2]];
            for a in 0..3 {
                trial[i][a] = pk[a] + rot[a][0] * rel[0] + rot[a][1] * rel[1] + rot[a][2] * rel[2];
            }
        }
        let (c_old, s_old) = joint_cs(&x[k - 1], &x[k], &x[k + 1], bond2);
        let (c_new, s_new) = if forward {
            joint_cs(&x[k - 1], &x[k], &trial[k + 1], bond2)
        } else {
            joint_cs(&trial[k - 1], &x[k], &x[k + 1], bond2)
        };
        let mut de = job.bending.energy_cs(c_new, s_new) - job.bending.energy_cs(c_old, s_old);
        if let Some(el) = &job.elec {
            // the moved part is rigidly rotated: only pairs across the pivot change
            for i in 0..=n {
                if !range.contains(&i) {
                    trial[i] = x[i];
                }
            }
            de += if forward { el.move_delta(&x, &trial, |s| s >= k) } else { el.move_delta(&x, &trial, |s| s < k) };
        }
        let mut accept = de <= 0.0 || rng.uniform() < (-de).exp();
        if accept && ev {
            // fixed part: segments wholly on the other side; moved part: those on this side of k
            let (fixed, moved): (std::ops::Range<usize>, std::ops::Range<usize>) =
                if forward { (0..k, k..n) } else { (k..n, 0..k) };
            mids.clear();
            mids.extend(fixed.clone().map(|s| [0.5 * (x[s][0] + x[s + 1][0]), 0.5 * (x[s][1] + x[s + 1][1]), 0.5 * (x[s][2] + x[s + 1][2])]));
            cells.rebuild(&mids, b + job.ev_diameter);
            let seg_trial = |s: usize| -> ([f64; 3], [f64; 3]) {
                let p0 = if range.contains(&s) { trial[s] } else { x[s] };
                let p1 = if range.contains(&(s + 1)) { trial[s + 1] } else { x[s + 1] };
                (p0, p1)
            };
            for s in moved {
                let (p0, p1) = seg_trial(s);
                let m = [0.5 * (p0[0] + p1[0]), 0.5 * (p0[1] + p1[1]), 0.5 * (p0[2] + p1[2])];
                let mut hit = false;
                cells.around(&m, |j| {
                    let q = fixed.start + j;
                    // segments sharing a vertex are bonded neighbours, not excluded
                    if !hit && q + 1 != s && s + 1 != q && q != s && segment_distance(&p0, &p1, &x[q], &x[q + 1]) < job.ev_diameter {
                        hit = true;
                    }
                });
                if hit {
                    accept = false;
                    out.overlaps_seen += 1;
                    break;
                }
            }
        }
        if accept {
            for i in range {
                x[i] = trial[i];
            }
            if production {
                prod_acc += 1;
            }
        }
        if !production {
            win_n += 1;
            if accept {
                win_acc += 1;
            }
            if win_n == window {
                // Robbins-Monro step on log d with a decaying gain: converges to the target acceptance
                nwin += 1;
                let rate = win_acc as f64 / window as f64;
                let gain = 2.0 / (1.0 + nwin as f64).sqrt();
                d = (d.ln() + gain * (rate - job.target)).exp().clamp(1e-4, std::f64::consts::PI);
                win_n = 0;
                win_acc = 0;
            }
        } else if (mv - job.equil_moves + 1) % job.moves_per_record == 0 {
            let cos_sum: f64 = (1..n).map(|k| joint_cs(&x[k - 1], &x[k], &x[k + 1], bond2).0).sum();
            let e = [x[n][0] - x[0][0], x[n][1] - x[0][1], x[n][2] - x[0][2]];
            out.r.push(norm(&e));
            out.mean_cos.push(cos_sum / (n - 1) as f64);
        }
    }
    let prod_moves = (job.records * job.moves_per_record) as f64;
    out.acceptance = if prod_moves > 0.0 { prod_acc as f64 / prod_moves } else { f64::NAN };
    out.d_final = d;
    out.final_positions = x;
    out
}

pub fn run(job: &PivotJob, seed: u64, first_chain: u64, n_chains: usize) -> Vec<PivotChain> {
    (0..n_chains).into_par_iter().map(|i| run_chain(job, seed, first_chain + i as u64)).collect()
}

/// True when any two non-adjacent segments of the polyline are closer than `diameter`.
pub fn has_overlap(x: &[[f64; 3]], diameter: f64) -> bool {
    let n = x.len() - 1;
    for i in 0..n {
        for j in (i + 2)..n {
            if segment_distance(&x[i], &x[i + 1], &x[j], &x[j + 1]) < diameter {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_of_crossing_and_parallel_segments() {
        let d = segment_distance(&[0., 0., 0.], &[1., 0., 0.], &[0.5, -1., 1.], &[0.5, 1., 1.]);
        assert!((d - 1.0).abs() < 1e-12);
        let d = segment_distance(&[0., 0., 0.], &[1., 0., 0.], &[0., 2., 0.], &[1., 2., 0.]);
        assert!((d - 2.0).abs() < 1e-12);
        let d = segment_distance(&[0., 0., 0.], &[1., 0., 0.], &[3., 0., 0.], &[4., 0., 0.]);
        assert!((d - 2.0).abs() < 1e-12);
    }
}

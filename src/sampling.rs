//! Exact equilibrium sampling of the phantom discrete worm-like chain.
//!
//! * `direct`: independent chains grown joint by joint from the exact joint-angle distribution.
//!   Statistics are accumulated per block of `BLOCK` chains, each block with its own random stream,
//!   and blocks are combined in index order: the result does not depend on the number of threads.
//! * `split`: the probability that the ends lie within a radius a, P(|R| < a), by the split-chain
//!   (convolution) estimator. Conditional on the tangent of segment m, the two halves of a Markov chain of
//!   tangents are independent; by isotropy that tangent may be fixed along z. Every pair of an independently
//!   grown head (segments 1..m, grown backwards from t_m = z) and tail (segments m+1..N) is a valid chain,
//!   so n_head * n_tail pairs are counted from n_head + n_tail grown halves. It is exact and unbiased, and
//!   its error comes from independent batches.

use crate::cells::CellList;
use crate::chain::{dot, Bending, Frame, JointSampler};
use crate::rng::Stream;
use rayon::prelude::*;

pub const BLOCK: usize = 4096;
const PURPOSE_DIRECT: u64 = 1;
const PURPOSE_SPLIT_HEAD: u64 = 2;
const PURPOSE_SPLIT_TAIL: u64 = 3;

pub struct DirectStats {
    pub n: u64,
    pub hist: Vec<u64>,
    pub within: Vec<u64>,
    pub s_r2: f64,
    pub s_r4: f64,
    pub s_cos: f64,
    pub s_cos2: f64,
    pub s_rg2: f64,
    pub s_rg4: f64,
    pub s_corr: Vec<f64>,
}

impl DirectStats {
    fn new(nbins: usize, nradii: usize, ncorr: usize) -> Self {
        DirectStats {
            n: 0,
            hist: vec![0; nbins],
            within: vec![0; nradii],
            s_r2: 0.0,
            s_r4: 0.0,
            s_cos: 0.0,
            s_cos2: 0.0,
            s_rg2: 0.0,
            s_rg4: 0.0,
            s_corr: vec![0.0; ncorr],
        }
    }

}

pub struct DirectJob {
    pub n_segments: usize,
    pub b: f64,
    pub bending: Bending,
    pub r_max: f64,
    pub nbins: usize,
    pub radii: Vec<f64>,
    pub gyration: bool,
    pub ncorr: usize,
}

fn direct_block(job: &DirectJob, sampler: &JointSampler, seed: u64, block: u64, count: usize) -> DirectStats {
    let mut st = DirectStats::new(job.nbins, job.radii.len(), job.ncorr);
    let mut rng = Stream::new(seed, PURPOSE_DIRECT, block);
    let n = job.n_segments;
    let radii2: Vec<f64> = job.radii.iter().map(|r| r * r).collect();
    let inv_bin = job.nbins as f64 / job.r_max;
    let mut t0 = [0.0; 3];
    for _ in 0..count {
        let mut f = Frame::z();
        // end-to-end vector in units of b; the first tangent is fixed along z, which isotropy allows
        let mut r = f.t;
        let mut s_cos = 0.0;
        // running sums for the radius of gyration: positions x_k = sum_{j<k} t_j (x_0 = 0)
        let (mut sx, mut sxx) = ([0.0f64; 3], 0.0f64);
        if job.gyration {
            // x_1 = t_0
            sx = r;
            sxx = dot(&r, &r);
        }
        if job.ncorr > 0 {
            t0 = f.t;
            st.s_corr[0] += 1.0;
        }
        let s_corr = &mut st.s_corr;
        sampler.grow(&mut rng, &mut f, n.saturating_sub(1), |j0, c, t| {
            let j = j0 + 1;
            s_cos += c;
            for k in 0..3 {
                r[k] += t[k];
            }
            if job.gyration {
                for k in 0..3 {
                    sx[k] += r[k];
                }
                sxx += dot(&r, &r);
            }
            if j < job.ncorr {
                s_corr[j] += dot(&t0, t);
            }
        });
        let r2 = dot(&r, &r) * job.b * job.b;
        st.s_r2 += r2;
        st.s_r4 += r2 * r2;
        if n > 1 {
            let mc = s_cos / (n - 1) as f64;
            st.s_cos += mc;
            st.s_cos2 += mc * mc;
        }
        if job.gyration {
            let np1 = (n + 1) as f64;
            let rg2 = (sxx / np1 - dot(&sx, &sx) / (np1 * np1)) * job.b * job.b;
            st.s_rg2 += rg2;
            st.s_rg4 += rg2 * rg2;
        }
        let rr = r2.sqrt();
        let bin = (rr * inv_bin) as usize;
        if bin < job.nbins {
            st.hist[bin] += 1;
        }
        for (w, a2) in st.within.iter_mut().zip(&radii2) {
            if r2 < *a2 {
                *w += 1;
            }
        }
    }
    st.n = count as u64;
    st
}

/// Sample `count` chains from global block index `first_block` on, returning the statistics of each
/// block in order. Callers sum the per-block floats themselves, so that a run split into chunks sums
/// exactly the same numbers in the same order as one uninterrupted run.
pub fn direct(job: &DirectJob, seed: u64, first_block: u64, count: usize) -> Vec<DirectStats> {
    let nblocks = count.div_ceil(BLOCK);
    let sampler = JointSampler::new(job.bending);
    (0..nblocks)
        .into_par_iter()
        .map(|i| {
            let c = BLOCK.min(count - i * BLOCK);
            direct_block(job, &sampler, seed, first_block + i as u64, c)
        })
        .collect()
}

/// End vector (in units of b) of a half chain of `len` segments whose first segment is bent from z
/// (tail) or, for the head, whose segments are z followed by `len - 1` segments bent backwards.
/// The kernel is symmetric in its two tangents, so growing backwards uses the same law.
#[inline]
fn half_end(sampler: &JointSampler, rng: &mut Stream, len: usize, include_z: bool) -> [f64; 3] {
    let mut f = Frame::z();
    let mut r = if include_z { f.t } else { [0.0; 3] };
    let extra = if include_z { len - 1 } else { len };
    sampler.grow(rng, &mut f, extra, |_, _, t| {
        for k in 0..3 {
            r[k] += t[k];
        }
    });
    r
}

pub struct SplitJob {
    pub n_segments: usize,
    pub b: f64,
    pub bending: Bending,
    pub head: usize,
    pub radii: Vec<f64>,
    pub halves: usize,
}

fn grow_halves(job: &SplitJob, seed: u64, purpose: u64, batch: u64, len: usize, include_z: bool) -> Vec<[f64; 3]> {
    // each half chain lives in a fixed sub-block of the batch so that the set does not depend on threads
    let nsub = job.halves.div_ceil(BLOCK);
    let sampler = JointSampler::new(job.bending);
    let parts: Vec<Vec<[f64; 3]>> = (0..nsub)
        .into_par_iter()
        .map(|i| {
            let c = BLOCK.min(job.halves - i * BLOCK);
            let mut rng = Stream::new(seed, purpose, batch * 1_000_003 + i as u64);
            (0..c)
                .map(|_| {
                    let e = half_end(&sampler, &mut rng, len, include_z);
                    [e[0] * job.b, e[1] * job.b, e[2] * job.b]
                })
                .collect()
        })
        .collect();
    parts.concat()
}

/// Pair counts of one batch: for each radius, the number of (head, tail) pairs with |R| < radius.
pub fn split_batch(job: &SplitJob, seed: u64, batch: u64) -> Vec<u64> {
    let n = job.n_segments;
    let heads = grow_halves(job, seed, PURPOSE_SPLIT_HEAD, batch, job.head, true);
    let tails = if job.head < n {
        grow_halves(job, seed, PURPOSE_SPLIT_TAIL, batch, n - job.head, false)
    } else {
        vec![[0.0; 3]; 1]
    };
    let a_max = job.radii.iter().cloned().fold(0.0, f64::max);
    // pairs are binned into shells between sorted radii (binary search per close pair), and the shell
    // counts summed into cumulative counts at the end: cost independent of the number of radii
    let mut order: Vec<usize> = (0..job.radii.len()).collect();
    order.sort_by(|&i, &j| job.radii[i].partial_cmp(&job.radii[j]).unwrap());
    let sorted2: Vec<f64> = order.iter().map(|&i| job.radii[i] * job.radii[i]).collect();
    let a_max2 = a_max * a_max;

    // cell list of the tail ends (side >= a_max): a query scans the cells around it
    // (on a copy of the tails in cell order, so that a cell's scan runs through contiguous memory)
    let (cells, sorted) = CellList::sorted(&tails, a_max);

    let counts: Vec<Vec<u64>> = heads
        .par_chunks(BLOCK)
        .map(|chunk| {
            let mut cnt = vec![0u64; sorted2.len()];
            for hp in chunk {
                // the tail end must lie within a of -R_head
                let q = [-hp[0], -hp[1], -hp[2]];
                cells.around_runs(&q, |run| {
                    for p in &sorted[run] {
                        let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                        let d2 = dot(&d, &d);
                        if d2 < a_max2 {
                            // first shell whose radius exceeds the distance
                            cnt[sorted2.partition_point(|&a2| a2 <= d2)] += 1;
                        }
                    }
                });
            }
            cnt
        })
        .collect();
    let mut shells = vec![0u64; sorted2.len()];
    for c in counts {
        for (a, b) in shells.iter_mut().zip(c) {
            *a += b;
        }
    }
    let mut total = vec![0u64; sorted2.len()];
    let mut run = 0u64;
    for (k, &i) in order.iter().enumerate() {
        run += shells[k];
        total[i] = run;
    }
    total
}

//! Exact sampling of the end frames of the free discrete twisted chain (`dnarod.jfactor.chain`).
//!
//! Step j has strains theta = (b1, b2, tw) drawn from exp(-E_j) x Haar: a Gaussian proposal N(theta0_j,
//! 1/k_j) accepted with probability sin|b| / |b| (|b| < pi, |tw - tw0| < pi). The step rotation is the
//! quaternion (cos(x/2) cos(tw/2), sin(x/2) b1/x, sin(x/2) b2/x, cos(x/2) sin(tw/2)), x = |b| (the mid-step
//! splitting Rz(tw/2) exp(b) Rz(tw/2)); the position moves by ds along the tangent of the frame before the
//! step. Chains are independent; block `i` of `BLOCK` chains draws from its own stream (seed, stream, i), so
//! a seed gives the same frames whatever the number of threads.

use crate::rng::Stream;
use rayon::prelude::*;
use std::f64::consts::PI;

/// Chains per random stream (the unit of parallel work).
pub const BLOCK: usize = 1024;
const PURPOSE: u64 = 0x4A46_4143_5452_4E47; // "JFACTRNG"

/// The chain: per-step stiffnesses k = (A1, A2, C) / (kT ds) and intrinsic strains theta0 (rad).
pub struct TwistedChain {
    pub k: Vec<[f64; 3]>,
    pub theta0: Vec<[f64; 3]>,
    pub ds: f64,
}

/// sin(x) / x, sin(x/2) / x and cos(x/2) of the bend angle x from x^2: Taylor series below x = 0.3 (the
/// typical bend is 0.08 rad; the first omitted terms are < 3e-11 relative there), libm above.
#[inline]
fn bend_functions(x2: f64) -> (f64, f64, f64) {
    if x2 < 0.09 {
        let sinc = 1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0)));
        let sh = 0.5 * (1.0 - x2 / 24.0 * (1.0 - x2 / 80.0 * (1.0 - x2 / 168.0 * (1.0 - x2 / 288.0))));
        let c = 1.0 - x2 / 8.0 * (1.0 - x2 / 48.0 * (1.0 - x2 / 120.0 * (1.0 - x2 / 224.0)));
        (sinc, sh, c)
    } else {
        let x = x2.sqrt();
        let (s2, c2) = (0.5 * x).sin_cos();
        (x.sin() / x, s2 / x, c2)
    }
}

/// One step's strains from exp(-E_j) x Haar, with its quaternion.
#[inline]
fn sample_step(s: &mut Stream, sig: &[f64; 3], t0: &[f64; 3]) -> [f64; 4] {
    loop {
        let b1 = t0[0] + sig[0] * s.normal();
        let b2 = t0[1] + sig[1] * s.normal();
        let tw = t0[2] + sig[2] * s.normal();
        let x2 = b1 * b1 + b2 * b2;
        if x2 >= PI * PI || (tw - t0[2]).abs() >= PI {
            continue;
        }
        let (sinc, sh, c) = bend_functions(x2);
        if s.uniform() < sinc {
            let (st, ct) = (0.5 * tw).sin_cos();
            return [c * ct, sh * b1, sh * b2, c * st];
        }
    }
}

#[inline]
fn qmul(p: &[f64; 4], q: &[f64; 4]) -> [f64; 4] {
    [
        p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3],
        p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2],
        p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1],
        p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0],
    ]
}

/// One chain's end frame: (unit quaternion w, x, y, z; position).
fn one_chain(ch: &TwistedChain, sig: &[[f64; 3]], s: &mut Stream) -> ([f64; 4], [f64; 3]) {
    let mut q = [1.0, 0.0, 0.0, 0.0];
    let mut r = [0.0; 3];
    for (j, t0) in ch.theta0.iter().enumerate() {
        let [w, x, y, z] = q;
        r[0] += 2.0 * ch.ds * (x * z + w * y);
        r[1] += 2.0 * ch.ds * (y * z - w * x);
        r[2] += ch.ds * (1.0 - 2.0 * (x * x + y * y));
        q = qmul(&q, &sample_step(s, &sig[j], t0));
        if j % 64 == 63 {
            let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
            q.iter_mut().for_each(|v| *v /= n);
        }
    }
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    q.iter_mut().for_each(|v| *v /= n);
    (q, r)
}

/// End frames of `count` free chains: quaternions (count x 4, w first) and positions (count x 3), row-major.
/// `stream` selects an independent family of streams (e.g. one per batch and half chain).
pub fn end_frames(ch: &TwistedChain, count: usize, seed: u64, stream: u64) -> (Vec<f64>, Vec<f64>) {
    let sig: Vec<[f64; 3]> = ch.k.iter().map(|k| [1.0 / k[0].sqrt(), 1.0 / k[1].sqrt(), 1.0 / k[2].sqrt()]).collect();
    let mut q = vec![0.0; 4 * count];
    let mut r = vec![0.0; 3 * count];
    let fam = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(17);
    q.par_chunks_mut(4 * BLOCK).zip(r.par_chunks_mut(3 * BLOCK)).enumerate().for_each(|(b, (qb, rb))| {
        let mut s = Stream::new(fam, PURPOSE, b as u64);
        for i in 0..qb.len() / 4 {
            let (qi, ri) = one_chain(ch, &sig, &mut s);
            qb[4 * i..4 * i + 4].copy_from_slice(&qi);
            rb[3 * i..3 * i + 3].copy_from_slice(&ri);
        }
    });
    (q, r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain(n: usize) -> TwistedChain {
        TwistedChain { k: vec![[147.0, 147.0, 220.6]; n], theta0: vec![[0.0, 0.0, 0.5984]; n], ds: 0.34 }
    }

    #[test]
    fn same_frames_with_one_or_two_threads() {
        let ch = chain(50);
        let run = |t: usize| {
            rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(|| end_frames(&ch, 3000, 7, 1))
        };
        assert_eq!(run(1), run(2));
    }

    #[test]
    fn bend_series_match_libm() {
        for i in 0..300 {
            let x = 0.001 * i as f64;
            let (a, b, c) = bend_functions(x * x);
            let (ea, eb, ec) = if x > 0.0 { (x.sin() / x, (0.5 * x).sin() / x, (0.5 * x).cos()) } else { (1.0, 0.5, 1.0) };
            assert!((a - ea).abs() < 1e-12 && (b - eb).abs() < 1e-12 && (c - ec).abs() < 1e-12, "x = {x}");
        }
    }

    #[test]
    fn straight_stiff_chain_and_unit_quaternions() {
        let ch = TwistedChain { k: vec![[1e9, 1e9, 1e9]; 10], theta0: vec![[0.0, 0.0, 0.0]; 10], ds: 0.5 };
        let (q, r) = end_frames(&ch, 10, 1, 0);
        for i in 0..10 {
            assert!((r[3 * i + 2] - 5.0).abs() < 1e-6 && r[3 * i].abs() < 1e-3);
            let n: f64 = q[4 * i..4 * i + 4].iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-12);
        }
    }
}

//! The discrete worm-like chain: bending laws and the exact sampler of one bending angle.
//!
//! A joint between two segments of the chain costs E(theta) in units of kT:
//! * `Quadratic`:    E = (g/2) theta^2          (the paper's eq. 4.2)
//! * `KratkyPorod`:  E = g (1 - cos theta)
//! The joint angle is distributed as sin(theta) exp(-E(theta)) on [0, pi] with a uniform azimuth.

#[derive(Clone, Copy, Debug)]
pub enum Law {
    Quadratic,
    KratkyPorod,
}

impl Law {
    pub fn from_code(code: u32) -> Option<Law> {
        match code {
            0 => Some(Law::Quadratic),
            1 => Some(Law::KratkyPorod),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct Bending {
    pub law: Law,
    pub g: f64,
}

impl Bending {
    /// Energy in kT of a joint with the given cosine and sine of the bending angle.
    #[inline]
    pub fn energy_cs(&self, c: f64, s: f64) -> f64 {
        match self.law {
            Law::Quadratic => {
                // atan2 keeps full precision for nearly straight joints, where acos(c) would not
                let th = s.atan2(c);
                0.5 * self.g * th * th
            }
            Law::KratkyPorod => self.g * (1.0 - c),
        }
    }

    /// Draw (cos theta, sin theta) exactly from sin(theta) exp(-E(theta)) by a second, independent
    /// algorithm (used to test `JointSampler`).
    #[cfg(test)]
    pub fn sample_reference(&self, rng: &mut crate::rng::Stream) -> (f64, f64) {
        match self.law {
            Law::Quadratic => loop {
                // Rayleigh proposal theta exp(-g theta^2 / 2) on [0, inf); accept with sin(theta)/theta <= 1
                // and reject theta > pi. Exact, acceptance about 1 - 1/(3g).
                let th = (-2.0 * rng.uniform_open0().ln() / self.g).sqrt();
                if th >= std::f64::consts::PI {
                    continue;
                }
                let (s, c) = th.sin_cos();
                if th == 0.0 || rng.uniform() * th < s {
                    return (c, s);
                }
            },
            Law::KratkyPorod => {
                // exact inverse of the CDF of cos(theta), density exp(g c) on [-1, 1]
                let u = rng.uniform();
                let c = if self.g > 1e-8 {
                    1.0 + (u + (1.0 - u) * (-2.0 * self.g).exp()).ln() / self.g
                } else {
                    2.0 * u - 1.0
                };
                let c = c.clamp(-1.0, 1.0);
                (c, (1.0 - c * c).max(0.0).sqrt())
            }
        }
    }
}

/// Exact sampler of cos(theta) for a joint, fast enough for 1e8 joints per second.
///
/// The density of c = cos(theta) is p(c) ~ exp(-E(acos c)), increasing in c for both laws. It is
/// majorised by a histogram of equal bins in c whose heights are the bin maxima p(c_{i+1});
/// a bin is drawn from that histogram by Walker's alias method, c uniformly inside it, and c is accepted
/// with probability p(c) / p(c_{i+1}) (rejection sampling, hence exact). The ratio p(c_i) / p(c_{i+1}) of
/// the bin's ends is a squeeze: below it acceptance needs no evaluation of p (> 98 % of draws). The bin
/// count grows with the stiffness so that this stays true, and the table is kept small (L1-resident),
/// since its random lookups dominate the cost.
pub struct JointSampler {
    bending: Bending,
    azimuth: Vec<(f64, f64)>,
    bins: Vec<Bin>,
    bits: u32,
    dc: f64,
    log_norm: f64,
}

const AZ_BITS: u32 = 10;
const AZ_BINS: usize = 1 << AZ_BITS;

#[derive(Clone, Copy)]
struct Bin {
    prob: f64,
    squeeze: f64,
    hi: f64,
    alias: u32,
}

impl JointSampler {
    pub fn new(bending: Bending) -> JointSampler {
        // within a bin the density changes by about exp(g dc); 64 g bins keep that below ~3 %
        let want = (64.0 * bending.g.max(1.0)).clamp(256.0, 65536.0) as usize;
        let bits = usize::BITS - (want - 1).leading_zeros();
        let nb = 1usize << bits;
        let dc = 2.0 / nb as f64;
        // log-density relative to its maximum at c = 1 keeps everything finite for stiff joints
        let log_norm = -bending.energy_cs(1.0, 0.0);
        let logp = |c: f64| -> f64 { -bending.energy_cs(c, (1.0 - c * c).max(0.0).sqrt()) - log_norm };
        let mut lo = Vec::with_capacity(nb);
        let mut hi = Vec::with_capacity(nb);
        for i in 0..nb {
            let a = -1.0 + dc * i as f64;
            let b = if i + 1 == nb { 1.0 } else { -1.0 + dc * (i + 1) as f64 };
            lo.push(logp(a).exp());
            hi.push(logp(b).exp());
        }
        let total: f64 = hi.iter().sum();
        let mut prob: Vec<f64> = hi.iter().map(|h| h * nb as f64 / total).collect();
        let mut alias: Vec<u32> = (0..nb as u32).collect();
        // Vose's construction of the alias table
        let (mut small, mut large): (Vec<usize>, Vec<usize>) = (0..nb).partition(|&i| prob[i] < 1.0);
        while let (Some(s), Some(l)) = (small.pop(), large.last().copied()) {
            alias[s] = l as u32;
            prob[l] -= 1.0 - prob[s];
            if prob[l] < 1.0 {
                large.pop();
                small.push(l);
            }
        }
        for i in small.into_iter().chain(large) {
            prob[i] = 1.0;
        }
        let bins = (0..nb)
            .map(|i| Bin {
                prob: prob[i],
                squeeze: if hi[i] > 0.0 { lo[i] / hi[i] } else { 0.0 },
                hi: hi[i],
                alias: alias[i],
            })
            .collect();
        let azimuth = (0..AZ_BINS)
            .map(|k| {
                let (s, c) = (2.0 * std::f64::consts::PI * k as f64 / AZ_BINS as f64).sin_cos();
                (c, s)
            })
            .collect();
        JointSampler { bending, azimuth, bins, bits, dc, log_norm }
    }

    /// A uniformly random azimuth as (cos phi, sin phi), without a branch or a library call:
    /// phi = 2 pi (k + f) / K with k from a table of K angles and the small remainder
    /// delta = 2 pi f / K < 0.0062 applied by its Taylor series, which is exact to rounding
    /// (the first omitted terms are below 1e-19).
    #[inline]
    pub fn azimuth(&self, rng: &mut crate::rng::Stream) -> (f64, f64) {
        let w = rng.next_u64();
        let k = (w >> (64 - AZ_BITS)) as usize;
        let f = (w & ((1u64 << (64 - AZ_BITS)) - 1)) as f64 * (1.0 / (1u64 << (64 - AZ_BITS)) as f64);
        let d = f * (2.0 * std::f64::consts::PI / AZ_BINS as f64);
        let d2 = d * d;
        let cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)));
        let sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)));
        let (ck, sk) = self.azimuth[k];
        (ck * cd - sk * sd, sk * cd + ck * sd)
    }

    /// Grow `joints` joints of a chain from the frame `f`, the one chain-growth routine of the samplers:
    /// per joint its angle (cos, sin) is drawn, then its azimuth, the frame is bent, and
    /// `visit(j, cos theta, new tangent)` sees the joint's number j (from 0) and the new tangent.
    #[inline]
    pub fn grow(&self, rng: &mut crate::rng::Stream, f: &mut Frame, joints: usize, mut visit: impl FnMut(usize, f64, &[f64; 3])) {
        for j in 0..joints {
            let (c, s) = self.sample(rng);
            let (cp, sp) = self.azimuth(rng);
            f.bend(c, s, cp, sp);
            visit(j, c, &f.t);
        }
    }

    /// Draw (cos theta, sin theta).
    #[inline]
    pub fn sample(&self, rng: &mut crate::rng::Stream) -> (f64, f64) {
        loop {
            let w = rng.next_u64();
            let j = (w >> (64 - self.bits)) as usize;
            let coin = (w & ((1u64 << 40) - 1)) as f64 * (1.0 / (1u64 << 40) as f64);
            let bj = &self.bins[j];
            let i = if coin < bj.prob { j } else { bj.alias as usize };
            let bin = &self.bins[i];
            let c = -1.0 + self.dc * (i as f64 + rng.uniform());
            let u = rng.uniform();
            let s = (1.0 - c * c).max(0.0).sqrt();
            if u <= bin.squeeze || u * bin.hi <= (-self.bending.energy_cs(c, s) - self.log_norm).exp() {
                return (c, s);
            }
        }
    }
}

#[inline]
pub fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[inline]
pub fn norm(a: &[f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Closest points of segments [p0, p1] and [q0, q1]: (s, t, p(s) - q(t)).
pub fn closest_points(p0: &[f64; 3], p1: &[f64; 3], q0: &[f64; 3], q1: &[f64; 3]) -> (f64, f64, [f64; 3]) {
    let d1 = [p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]];
    let d2 = [q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]];
    let r = [p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]];
    let (a, e, f, c, bb) = (dot(&d1, &d1), dot(&d2, &d2), dot(&d2, &r), dot(&d1, &r), dot(&d1, &d2));
    let denom = a * e - bb * bb;
    // parameters of the closest points, clamped to the segments; the parallel case falls back to s = 0
    let mut s = if denom > 1e-12 * a * e { ((bb * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
    let mut t = (bb * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((bb - c) / a).clamp(0.0, 1.0);
    }
    (s, t, [r[0] + s * d1[0] - t * d2[0], r[1] + s * d1[1] - t * d2[1], r[2] + s * d1[2] - t * d2[2]])
}

/// An orthonormal frame (t, u, v) with u x v = t, advanced joint by joint.
#[derive(Clone, Copy)]
pub struct Frame {
    pub t: [f64; 3],
    pub u: [f64; 3],
    pub v: [f64; 3],
}

impl Frame {
    pub fn z() -> Frame {
        Frame { t: [0.0, 0.0, 1.0], u: [1.0, 0.0, 0.0], v: [0.0, 1.0, 0.0] }
    }

    /// Bend the tangent by the angle with cosine `c` and sine `s` towards the azimuth (cphi, sphi).
    /// The new frame stays orthonormal and right-handed: (t', w', n) with w = cphi u + sphi v and
    /// n = t x w, rotated in the (t, w) plane.
    #[inline]
    pub fn bend(&mut self, c: f64, s: f64, cphi: f64, sphi: f64) {
        let mut w = [0.0; 3];
        let mut n = [0.0; 3];
        for k in 0..3 {
            w[k] = cphi * self.u[k] + sphi * self.v[k];
            n[k] = -sphi * self.u[k] + cphi * self.v[k];
        }
        let mut t2 = [0.0; 3];
        let mut w2 = [0.0; 3];
        for k in 0..3 {
            t2[k] = c * self.t[k] + s * w[k];
            w2[k] = -s * self.t[k] + c * w[k];
        }
        self.t = t2;
        self.u = w2;
        self.v = n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Stream;

    fn moments(f: &mut dyn FnMut(&mut Stream) -> (f64, f64), n: usize) -> (f64, f64) {
        let mut rng = Stream::new(11, 0, 0);
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let (c, s) = f(&mut rng);
            assert!((c * c + s * s - 1.0).abs() < 1e-12);
            s1 += c;
            s2 += c * c;
        }
        (s1 / n as f64, s2 / n as f64)
    }

    #[test]
    fn azimuth_is_unit_and_uniform() {
        let js = JointSampler::new(Bending { law: Law::Quadratic, g: 4.82 });
        let mut rng = Stream::new(5, 0, 0);
        let n = 200_000;
        let mut hist = [0usize; 8];
        for _ in 0..n {
            let (c, s) = js.azimuth(&mut rng);
            assert!((c * c + s * s - 1.0).abs() < 1e-15);
            let phi = s.atan2(c).rem_euclid(2.0 * std::f64::consts::PI);
            hist[((phi / (2.0 * std::f64::consts::PI)) * 8.0) as usize % 8] += 1;
        }
        // each octant count is binomial(n, 1/8): sigma = 148; 5 sigma
        for h in hist {
            assert!((h as f64 - n as f64 / 8.0).abs() < 740.0, "{hist:?}");
        }
    }

    #[test]
    fn alias_sampler_matches_reference_sampler() {
        for law in [Law::Quadratic, Law::KratkyPorod] {
            for g in [0.5, 4.82, 40.0] {
                let b = Bending { law, g };
                let js = JointSampler::new(b);
                let n = 400_000;
                let (m1, m2) = moments(&mut |r| js.sample(r), n);
                let (r1, r2) = moments(&mut |r| b.sample_reference(r), n);
                // each mean has sigma <= sqrt(var/n) <= 1/sqrt(n) = 1.6e-3; 5 sigma on the difference
                let tol = 5.0 * (2.0f64).sqrt() * ((m2 - m1 * m1).max(1e-12) / n as f64).sqrt();
                assert!((m1 - r1).abs() < tol, "{law:?} g={g}: {m1} vs {r1} (tol {tol})");
                assert!((m2 - r2).abs() < 2.0 * tol + 1e-4, "{law:?} g={g}: {m2} vs {r2}");
            }
        }
    }
}

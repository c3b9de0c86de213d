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

    /// Draw (cos theta, sin theta) exactly from sin(theta) exp(-E(theta)).
    #[inline]
    pub fn sample(&self, rng: &mut crate::rng::Stream) -> (f64, f64) {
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

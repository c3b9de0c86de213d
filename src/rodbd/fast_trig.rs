//! Inline fdlibm kernels for the explicit step's hot loops (docs/rod_bd.md "Performance", session 8): atan2 of
//! the joints' half angles (the library call was 15 % of a step at N = 30) and sin/cos of the spins' half
//! angles (4 %), each as a loop without branches over a column, which the compiler vectorises (two lanes with
//! the portable x86-64 baseline), the entries outside the kernel's range redone by the library or the reduction.
//!
//! atan2(n, w) (n = |v| >= 0, w >= 0 of a relative quaternion): fdlibm's atan (s_atan.c): for z = n / w < 7/16
//! (joints bent by less than 47 degrees, the common case) its odd polynomial x - x (s1 + s2) (the even and odd coefficient chains in z^4, here in Estrin's form; error
//! < 1 ulp) after one division; above, its reduction atan(z) = atan(c) + atan((z - c) / (1 + c z)) about c = 1/2,
//! 1, 3/2 and infinity (atan(c) as hi + lo), with the reduced argument formed from n and w directly
//! ((n - c w) / (w + c n), one rounding fewer than through z). Zeros, NaN and infinities go to the library.
//! Against `f64::atan2` the result differs by at most 2 ulp (tested: `fast_atan2_matches_the_library`); the
//! kernel calls the loop form `atan2_nonneg_slices` (the same bits).
//!
//! sin and cos of x / 2 (`half_sin_cos_slices`): fdlibm's __kernel_sin and __kernel_cos (k_sin.c, k_cos.c, error
//! < 1 ulp) for |x / 2| <= pi/4, the library beyond and for NaN; against `f64::sin_cos` at most 1 ulp (tested:
//! `fast_sin_cos_matches_the_library`). (The scalar kernels inline in `spin` were slower than the library.)

/// fdlibm's aT[0..10] (s_atan.c; the hex words there are these doubles).
const AT: [f64; 11] = [
    3.333_333_333_333_293_180_27e-1,
    -1.999_999_999_987_648_324_76e-1,
    1.428_571_427_250_346_637_11e-1,
    -1.111_111_040_546_235_578_80e-1,
    9.090_887_133_436_506_561_96e-2,
    -7.691_876_205_044_829_994_95e-2,
    6.661_073_137_387_531_206_69e-2,
    -5.833_570_133_790_573_486_45e-2,
    4.976_877_994_615_932_360_17e-2,
    -3.653_157_274_421_691_552_70e-2,
    1.628_582_011_536_578_236_23e-2,
];

/// fdlibm's S1..S6 (k_sin.c) and C1..C6 (k_cos.c).
const S: [f64; 6] = [-1.666_666_666_666_663_243_48e-1, 8.333_333_333_322_489_461_24e-3, -1.984_126_982_985_794_931_34e-4,
                     2.755_731_370_707_006_767_89e-6, -2.505_076_025_340_686_341_95e-8, 1.589_690_995_211_550_102_21e-10];
const C: [f64; 6] = [4.166_666_666_666_660_190_37e-2, -1.388_888_888_887_410_957_49e-3, 2.480_158_728_947_672_941_78e-5,
                     -2.755_731_435_139_066_330_35e-7, 2.087_572_321_298_174_827_90e-9, -1.135_964_755_778_819_482_65e-11];

/// sin and cos of x / 2 for each x into (s, c): fdlibm's __kernel_sin and __kernel_cos (error < 1 ulp) for
/// |x / 2| <= pi/4 in a loop without branches (vectorised), then the library for the others (and NaN).
#[inline(always)]
pub(super) fn half_sin_cos_slices(x: &[f64], s: &mut [f64], c: &mut [f64]) {
    for ((&x, s), c) in x.iter().zip(s.iter_mut()).zip(c.iter_mut()) {
        let h = 0.5 * x;
        let z = h * h;
        *s = h + z * h * (S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5])))));
        let w = z * z;
        let r = z * (C[0] + z * (C[1] + z * C[2])) + w * w * (C[3] + z * (C[4] + z * C[5]));
        // 1 - z/2 + z r with the rounding of 1 - z/2 carried (k_cos.c)
        let hz = 0.5 * z;
        let c1 = 1.0 - hz;
        *c = c1 + (((1.0 - c1) - hz) + z * r);
    }
    for ((&x, s), c) in x.iter().zip(s.iter_mut()).zip(c.iter_mut()) {
        if !((0.5 * x).abs() <= std::f64::consts::FRAC_PI_4) {
            (*s, *c) = (0.5 * x).sin_cos();
        }
    }
}

/// fdlibm's atanhi / atanlo: atan(1/2), atan(1), atan(3/2), pi/2 as hi + lo.
const AT_HI: [f64; 4] = [4.636_476_090_008_060_935_15e-1, 7.853_981_633_974_482_789_99e-1, 9.827_937_232_473_290_540_82e-1,
                         1.570_796_326_794_896_558_00];
const AT_LO: [f64; 4] = [2.269_877_745_296_168_709_24e-17, 3.061_616_997_868_383_017_93e-17, 1.390_331_103_123_099_845_16e-17,
                         6.123_233_995_736_766_035_87e-17];

/// x (s1 + s2) of fdlibm's atan: atan(x) = x - x (s1 + s2) for |x| < 7/16.
#[inline(always)]
fn tail(x: f64) -> f64 {
    let z = x * x;
    let q = z * z;
    let q2 = q * q;
    let q4 = q2 * q2;
    let s1 = z * ((AT[0] + q * AT[2]) + q2 * (AT[4] + q * AT[6]) + q4 * (AT[8] + q * AT[10]));
    let s2 = q * ((AT[1] + q * AT[3]) + q2 * (AT[5] + q * AT[7]) + q4 * AT[9]);
    x * (s1 + s2)
}

/// atan2(n, w) for n, w >= 0 (any other input: the library's value); the kernel uses the loop form
/// `atan2_nonneg_slices` (the same values, tested).
#[cfg(test)]
pub(super) fn atan2_nonneg(n: f64, w: f64) -> f64 {
    // NaN, zeros and w <= 0 fail the test
    if 16.0 * n < 7.0 * w {
        let x = n / w;
        x - tail(x)
    } else {
        reduced(n, w)
    }
}

/// `atan2_nonneg` of each (n[j], w[j]) into out[j], the same values: the polynomial for every entry in one loop
/// without branches (which the compiler vectorises), then the entries outside its range again.
#[inline(always)]
pub(super) fn atan2_nonneg_slices(n: &[f64], w: &[f64], out: &mut [f64]) {
    for ((o, &a), &b) in out.iter_mut().zip(n).zip(w) {
        let x = a / b;
        *o = x - tail(x);
    }
    for ((o, &a), &b) in out.iter_mut().zip(n).zip(w) {
        if !(16.0 * a < 7.0 * b) {
            *o = reduced(a, b);
        }
    }
}

/// `atan2_nonneg` for z = n / w >= 7/16 (and the library's cases), out of line: rods whose joints bend
/// by less than 47 degrees never come here.
#[inline(never)]
fn reduced(n: f64, w: f64) -> f64 {
    if !(n > 0.0 && w >= 0.0 && n < f64::INFINITY && w < f64::INFINITY) {
        return n.atan2(w);
    }
    let (x, i) = if 16.0 * n < 11.0 * w {
        ((2.0 * n - w) / (2.0 * w + n), 0)
    } else if 16.0 * n < 19.0 * w {
        ((n - w) / (n + w), 1)
    } else if 16.0 * n < 39.0 * w {
        ((n - 1.5 * w) / (w + 1.5 * n), 2)
    } else {
        (-w / n, 3)
    };
    AT_HI[i] - ((tail(x) - AT_LO[i]) - x)
}

#[cfg(test)]
mod tests {
    use super::atan2_nonneg;

    /// Distance in units in the last place (both finite, same sign).
    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn fast_atan2_matches_the_library() {
        let mut rng = crate::rng::Stream::new(11, 0, 0);
        let mut worst = 0;
        let mut off = 0usize;
        let m = 400_000;
        for i in 0..m {
            // the whole quadrant, uniform in (n, w) and in the half angle of unit quaternions, the small joint
            // angles of rods, then many decades of n
            let (n, w) = match i % 4 {
                0 => (rng.uniform(), rng.uniform()),
                1 => {
                    let h = std::f64::consts::FRAC_PI_2 * rng.uniform();
                    (h.sin(), h.cos())
                }
                2 => {
                    let h = 0.3 * rng.uniform();
                    (h.sin(), h.cos())
                }
                _ => (10f64.powf(-30.0 * rng.uniform()), 0.5 + rng.uniform()),
            };
            let (a, b) = (atan2_nonneg(n, w), n.atan2(w));
            let d = ulps(a, b);
            worst = worst.max(d);
            off += (d > 0) as usize;
        }
        assert!(worst <= 2, "worst {worst} ulp");
        // the loop form gives the same bits, with arguments on both sides of 7/16 and the library's mixed in
        let mut ns: Vec<f64> = (0..1000).map(|i| (i as f64 * 0.37).sin().abs()).collect();
        let ws: Vec<f64> = (0..1000).map(|i| (i as f64 * 0.61).cos().abs()).collect();
        ns[3] = f64::NAN;
        ns[5] = 0.0;
        let mut out = vec![0.0; 1000];
        super::atan2_nonneg_slices(&ns, &ws, &mut out);
        for j in 0..1000 {
            let a = atan2_nonneg(ns[j], ws[j]);
            assert!(out[j].to_bits() == a.to_bits(), "{j}: {:e} against {a:e}", out[j]);
        }
        assert!(off < m / 5, "{off} of {m} differ");
        // the edges and the library path: the boundary z = 7/16, zeros, large angles, NaN, infinities
        for (n, w) in [(7.0, 16.0), (7.0 * (1.0 - 1e-16), 16.0), (11.0, 16.0), (19.0, 16.0), (39.0, 16.0), (0.0, 1.0),
                       (0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (1e-300, 1.0), (5e-324, 1.0), (1.0, 1e-300), (1.0, 5e-324),
                       (1e300, 1e-300), (f64::INFINITY, 1.0), (1.0, f64::INFINITY), (f64::INFINITY, f64::INFINITY)] {
            let (a, b) = (atan2_nonneg(n, w), n.atan2(w));
            assert!(ulps(a, b) <= 2, "atan2({n:e}, {w:e}): {a:e} against {b:e}");
        }
        assert!(atan2_nonneg(f64::NAN, 1.0).is_nan() && atan2_nonneg(1.0, f64::NAN).is_nan());
    }

    #[test]
    fn fast_sin_cos_matches_the_library() {
        let mut rng = crate::rng::Stream::new(12, 0, 0);
        let close = |a: f64, b: f64| if a == b { 0 } else { ulps(a, b) };
        // the kernels' range (|x/2| <= pi/4), the spins' small angles, many decades, beyond the range (library),
        // and the edges
        let mut x: Vec<f64> = (0..300_000).map(|i| match i % 4 {
            0 => std::f64::consts::FRAC_PI_2 * (2.0 * rng.uniform() - 1.0),
            1 => 0.1 * (2.0 * rng.uniform() - 1.0),
            2 => 10f64.powf(-30.0 * rng.uniform()) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 },
            _ => 40.0 * (2.0 * rng.uniform() - 1.0),
        }).collect();
        x.extend([0.0, std::f64::consts::FRAC_PI_2, -std::f64::consts::FRAC_PI_2, 5e-324, 2.0, 1e300, f64::INFINITY]);
        let (mut s, mut c) = (vec![0.0; x.len()], vec![0.0; x.len()]);
        super::half_sin_cos_slices(&x, &mut s, &mut c);
        let mut worst = 0;
        for j in 0..x.len() {
            let (sl, cl) = (0.5 * x[j]).sin_cos();
            if sl.is_nan() {
                assert!(s[j].is_nan() && c[j].is_nan(), "sin_cos({:e})", x[j]);
                continue;
            }
            worst = worst.max(close(s[j], sl)).max(close(c[j], cl));
        }
        assert!(worst <= 1, "worst {worst} ulp");
        let (mut s, mut c) = ([0.0], [0.0]);
        super::half_sin_cos_slices(&[f64::NAN], &mut s, &mut c);
        assert!(s[0].is_nan() && c[0].is_nan());
    }
}

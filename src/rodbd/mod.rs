//! Brownian dynamics of the discrete Kirchhoff rod with a material frame (seed paper section 2(b); the
//! NumPy reference and its documentation are `python/dnarod/rodbd/model.py`, the design `docs/rod_bd.md`).
//!
//! State: nodes r_0..r_N (nm) and one unit quaternion per segment (w, x, y, z; the columns of R(q) are
//! d1, d2, d3 in the lab), with d3_j = (r_{j+1} - r_j) / ds exactly. Strains: the rotation vector theta_j
//! of q_j^* q_{j+1} over ds; energy sum_j ds/2 sum_a K_a (theta_ja / ds - kappa0_ja)^2.
//!
//! Layout: this file holds the parameters, the quaternion algebra and the elastic energy with its analytic
//! gradient (torques on segments, forces on nodes); `integrator` the time step; `tests` the unit tests.

mod anderson;
mod constraints;
mod dual;
pub mod elec;
mod fast_trig;
pub mod hydro;
mod implicit;
mod implicit_adapt;
mod implicit_band;
mod implicit_mid;
mod implicit_newton;
mod implicit_split;
mod implicit_split_band;
mod implicit_split_fd;
mod implicit_split_hess;
mod implicit_split_nodes;
mod implicit_split_spin;
#[cfg(test)] mod implicit_tests;
mod integrator;
mod tridiag;
#[cfg(test)]
mod tests;

pub use implicit::run as run_implicit;
pub use implicit_adapt::{relax as relax_adaptive, AdaptParams, AdaptRun};
pub use integrator::{run, Run, StepError};

/// The rod and integrator settings (nm, pN, ns; kt in pN nm).
#[derive(Clone, Debug)]
pub struct RodParams {
    pub n_segments: usize,
    pub ds: f64,
    /// (A1, A2, C) in pN nm^2.
    pub k: [f64; 3],
    /// Intrinsic strains per joint (N - 1), nm^-1.
    pub kappa0: Vec<[f64; 3]>,
    pub kt: f64,
    /// Friction of one node along and across its tangent (pN ns / nm), and of one segment spinning about d3
    /// (pN nm ns).
    pub xi_par: f64,
    pub xi_perp: f64,
    pub spin_friction: f64,
    /// Clamp frames at the start (node 0) and the end (node N): the node is fixed and the frame is joined to
    /// segment 0 (N - 1) by a half joint of length ds/2 with the intrinsic strain of joint 0 (N - 2).
    pub clamp: [Option<Quat>; 2],
    /// Closed ring: node N is node 0 (kept equal), a closing joint joins segment N - 1 to segment 0 with
    /// kappa0[N - 1] (kappa0 then has N entries); no clamps; the Fixman metric is the cyclic one (`constraints`).
    pub ring: bool,
    /// External load on a free end (magnetic tweezers): a force on node N (pN) and a torque on frame N - 1
    /// (pN nm), both in the lab frame and constant.
    pub end_force: V3,
    pub end_torque: V3,
    pub dt: f64,
    /// Fixman metric pseudo-force on the bond directions (makes them uniform a priori, as Haar measure wants).
    pub metric: bool,
    /// Debye-Hueckel self-interaction and external charges (open rods only).
    pub elec: Option<elec::RodElec>,
    /// RPY hydrodynamic interactions between the nodes (None: the local anisotropic drag xi_par, xi_perp).
    pub hydro: Option<hydro::RodHydro>,
}

impl RodParams {
    /// Stability limit (ns) of the explicit step: min(xi ds^3 / (8 A_max), spin_friction ds / (2 C)), xi the
    /// smaller node friction; with RPY the bending part is `hydro::bending_limit`.
    pub fn stability_limit(&self) -> f64 {
        let a = self.k[0].max(self.k[1]);
        let bend = match &self.hydro {
            Some(h) => hydro::bending_limit(h, self.n_segments, self.ds, a),
            None => self.xi_par.min(self.xi_perp) * self.ds.powi(3) / (8.0 * a),
        };
        let twist = self.spin_friction * self.ds / (2.0 * self.k[2]);
        bend.min(twist)
    }
}

pub type Quat = [f64; 4];
pub type V3 = [f64; 3];

pub use crate::chain::{cross, dot};


#[inline]
pub fn qmul(p: &Quat, q: &Quat) -> Quat {
    [
        p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3],
        p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2],
        p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1],
        p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0],
    ]
}

#[inline]
pub fn qconj(q: &Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

#[inline]
pub fn qnormalize(q: &Quat) -> Quat {
    let inv = 1.0 / (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] * inv, q[1] * inv, q[2] * inv, q[3] * inv]
}

/// Columns d1, d2, d3 of R(q) (unit q).
#[inline]
pub fn frame(q: &Quat) -> [V3; 3] {
    let [w, x, y, z] = *q;
    [
        [w * w + x * x - y * y - z * z, 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)],
        [2.0 * (x * y - w * z), w * w - x * x + y * y - z * z, 2.0 * (y * z + w * x)],
        [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z],
    ]
}

#[inline]
pub fn d3(q: &Quat) -> V3 {
    let [w, x, y, z] = *q;
    [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z]
}

/// Rotation vector (angle in [0, pi]) of a unit quaternion, sign of q ignored.
#[inline]
#[cfg(test)]
pub fn qlog(q: &Quat) -> V3 {
    let s = if q[0] < 0.0 { -1.0 } else { 1.0 };
    let v = [s * q[1], s * q[2], s * q[3]];
    let n = dot(&v, &v).sqrt();
    let fac = if n > 1e-15 { 2.0 * n.atan2(s * q[0]) / n } else { 2.0 / (s * q[0]) };
    [fac * v[0], fac * v[1], fac * v[2]]
}

/// Body rotation by `angle` about d3: q exp(angle e3 / 2) (the product with (c, 0, 0, s) written out).
#[inline]
pub fn spin(q: &Quat, angle: f64) -> Quat {
    let (s, c) = (0.5 * angle).sin_cos();
    spin_sc(q, s, c)
}

/// `spin` from sin and cos of angle / 2.
#[inline(always)]
pub(super) fn spin_sc(q: &Quat, s: f64, c: f64) -> Quat {
    [q[0] * c - q[3] * s, q[1] * c + q[2] * s, q[2] * c - q[1] * s, q[3] * c + q[0] * s]
}

/// The frame q carried by the minimal rotation that takes its d3 to the unit vector t (horizontal transport).
#[inline]
pub fn transport(q: &Quat, t: &V3) -> Quat {
    transport_from(q, &d3(q), t)
}

/// `transport` with the frame's d3 (= `d3(q)`) given.
#[inline(always)]
pub(super) fn transport_from(q: &Quat, a: &V3, t: &V3) -> Quat {
    let c = dot(a, t);
    let ax = cross(a, t);
    // (1 + c, a x t) is |.| x the half-angle quaternion of the rotation a -> t (c > -1 for any step taken here);
    // the product is normalised once, so the factor |.| needs no normalisation of its own
    qnormalize(&qmul(&[1.0 + c, ax[0], ax[1], ax[2]], q))
}

/// The relative rotation q_a^* q_b of a joint, sign fixed to w >= 0: (vector part v, w, |v|).
#[inline(always)]
fn rel(qa: &Quat, qb: &Quat) -> (V3, f64, f64) {
    let q = qmul(&qconj(qa), qb);
    let s = if q[0] < 0.0 { -1.0 } else { 1.0 };
    let v = [s * q[1], s * q[2], s * q[3]];
    (v, s * q[0], dot(&v, &v).sqrt())
}

/// Rotation vector theta (as `qlog`) and beta(|theta|) = 1/t^2 - (1 + cos t) / (2 t sin t) of the inverse SO(3)
/// Jacobians from `rel`'s (v, w, n) and a = atan2(n, w). With w = cos(t/2), n = sin(t/2), 1 + cos t = 2 w^2 and
/// sin t = 2 w n, so beta = 1/t^2 - w / (2 t n): no cos or sin.
#[inline(always)]
fn log_beta_of(v: &V3, w: f64, n: f64, a: f64) -> (V3, f64) {
    let (fac, t) = if n > 1e-15 {
        let t = 2.0 * a;
        (t / n, t)
    } else {
        (2.0 / w, 2.0 * n / w)
    };
    let b = if t < 1e-4 { 1.0 / 12.0 + t * t / 720.0 } else { 1.0 / (t * t) - w / (2.0 * t * n) };
    ([fac * v[0], fac * v[1], fac * v[2]], b)
}

/// `log_beta_of` of the unit quaternion q (sign of q ignored).
#[inline]
fn log_beta(q: &Quat) -> (V3, f64) {
    let s = if q[0] < 0.0 { -1.0 } else { 1.0 };
    let v = [s * q[1], s * q[2], s * q[3]];
    let w = s * q[0];
    let n = dot(&v, &v).sqrt();
    log_beta_of(&v, w, n, n.atan2(w))
}

/// Energy of the joint between frames qa (before) and qb (after) of length h (pN nm) with the body
/// derivatives Jl^-1 m (to the frame after) and -Jr^-1 m (to the frame before) of a rotation of each frame.
#[inline(always)]
fn joint(p: &RodParams, qa: &Quat, qb: &Quat, h: f64, kappa0: &V3) -> (f64, V3, V3) {
    joint_of(p, log_beta(&qmul(&qconj(qa), qb)), h, kappa0)
}

/// `joint` from the joint's (theta, beta).
#[inline(always)]
fn joint_of(p: &RodParams, (th, b): (V3, f64), h: f64, kappa0: &V3) -> (f64, V3, V3) {
    let mut m = [0.0; 3];
    let mut e = 0.0;
    for a in 0..3 {
        let d = th[a] / h - kappa0[a];
        m[a] = p.k[a] * d;
        e += 0.5 * h * p.k[a] * d * d;
    }
    let tm = cross(&th, &m);
    let ttm = cross(&th, &tm);
    let after = std::array::from_fn(|a| m[a] - 0.5 * tm[a] + b * ttm[a]);
    let before = std::array::from_fn(|a| -(m[a] + 0.5 * tm[a] + b * ttm[a]));
    (e, before, after)
}

#[inline]
fn lab_torque(q: &Quat, de: &V3) -> V3 {
    let fr = frame(q);
    std::array::from_fn(|a| -(fr[0][a] * de[0] + fr[1][a] * de[1] + fr[2][a] * de[2]))
}

/// Elastic energy (pN nm), lab torques on the segments (pN nm) and forces on the nodes (pN) of frames q
/// (see model.py for the derivation); `tau` has N entries, `f` N + 1, `de` is scratch (N). The torques
/// on the clamp frames (the moment each clamp receives from the rod, lab) go to `clamp_tau`.
pub fn elastic(p: &RodParams, q: &[Quat], tau: &mut [V3], f: &mut [V3], de: &mut [V3], clamp_tau: &mut [V3; 2]) -> f64 {
    elastic_d3(p, q, tau, f, de, clamp_tau, None)
}

/// `elastic`, also writing each frame's d3 into `d3s` (N) when given (the explicit step's `advance` reuses them:
/// the same bits as `d3` of the unchanged frames).
#[inline(always)]
pub(super) fn elastic_d3(p: &RodParams, q: &[Quat], tau: &mut [V3], f: &mut [V3], de: &mut [V3], clamp_tau: &mut [V3; 2],
                         mut d3s: Option<&mut [V3]>) -> f64 {
    let n = p.n_segments;
    let ds = p.ds;
    for v in de.iter_mut() {
        *v = [0.0; 3];
    }
    let mut e = 0.0;
    // the interior joints in passes with short loop bodies (measured faster than one: sessions 7 and 8), their
    // scalars in `f` as flat columns (w, |v|, then the half angle and beta; f is zeroed below) and the vectors in
    // `tau` (v, then theta): the relative rotations; their half angles (`fast_trig`, fdlibm's atan, a loop the
    // compiler vectorises); the rotation vectors and beta (the divisions); the strains, energies and derivatives
    {
        let m = n - 1;
        let (fw, rest) = f.as_flattened_mut().split_at_mut(m);
        let (fnv, rest) = rest.split_at_mut(m);
        let fat = &mut rest[..m];
        for j in 0..m {
            let (v, w, nv) = rel(&q[j], &q[j + 1]);
            tau[j] = v;
            fw[j] = w;
            fnv[j] = nv;
        }
        fast_trig::atan2_nonneg_slices(fnv, fw, fat);
        for j in 0..m {
            let (th, b) = log_beta_of(&tau[j], fw[j], fnv[j], fat[j]);
            tau[j] = th;
            fat[j] = b;
        }
        for j in 0..m {
            let (ej, before, after) = joint_of(p, (tau[j], fat[j]), ds, &p.kappa0[j]);
            e += ej;
            for a in 0..3 {
                de[j + 1][a] += after[a];
                de[j][a] += before[a];
            }
        }
    }
    if p.ring {
        let (ej, before, after) = joint(p, &q[n - 1], &q[0], ds, &p.kappa0[n - 1]);
        e += ej;
        for a in 0..3 {
            de[0][a] += after[a];
            de[n - 1][a] += before[a];
        }
    }
    *clamp_tau = [[0.0; 3]; 2];
    if let Some(qc) = &p.clamp[0] {
        let (ej, before, after) = joint(p, qc, &q[0], 0.5 * ds, &p.kappa0[0]);
        e += ej;
        for a in 0..3 {
            de[0][a] += after[a];
        }
        clamp_tau[0] = lab_torque(qc, &before);
    }
    if let Some(qc) = &p.clamp[1] {
        let (ej, before, after) = joint(p, &q[n - 1], qc, 0.5 * ds, &p.kappa0[n - 2]);
        e += ej;
        for a in 0..3 {
            de[n - 1][a] += before[a];
        }
        clamp_tau[1] = lab_torque(qc, &after);
    }
    for v in f.iter_mut() {
        *v = [0.0; 3];
    }
    let inv_ds = 1.0 / ds;
    // two passes (shorter loop bodies, measured faster): the lab torques and the node-force pairs, parked in
    // `de` (consumed here), then their sums on the nodes (the same order of additions as in one pass)
    for j in 0..n {
        let fr = frame(&q[j]);
        let mut t = [0.0; 3];
        for a in 0..3 {
            t[a] = -(fr[0][a] * de[j][0] + fr[1][a] * de[j][1] + fr[2][a] * de[j][2]);
        }
        tau[j] = t;
        let fb = cross(&t, &fr[2]);
        if let Some(d) = d3s.as_deref_mut() {
            d[j] = fr[2];
        }
        de[j] = std::array::from_fn(|a| fb[a] * inv_ds);
    }
    for j in 0..n {
        for a in 0..3 {
            f[j + 1][a] += de[j][a];
            f[j][a] -= de[j][a];
        }
    }
    e
}

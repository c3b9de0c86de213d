//! The coloured finite differences of B (`implicit_split_nodes::Nodes::fd_elastic`; since session 10 the tests'
//! reference for the exact B of `implicit_split_hess`, which differentiates `eval`) evaluated incrementally: the
//! midpoint node forces of `implicit_mid::Chord::eval` for the split step's node part (bending-scaled
//! energies, radial part off, the spins frozen: `mid_elastic` with `Some((false, true))`), where a colour's
//! perturbation (nodes five apart) changes only the segments next to a perturbed node, the joints next to
//! those and the forces through them: per colour, 2 of 5 midpoint frames, 3 of 5 joints and 4 of 5 segment
//! torques are recomputed, the rest taken from the base evaluation. The same operations in the same order as
//! `elastic_scaled`, so the same bits (tested through B: `node_block_metric_force_equals_the_five_block_one`).

use super::implicit_mid::joint_w;
use super::{dot, frame, transport, Quat, RodParams, V3};
use crate::chain::cross;

/// The parts of one evaluation: midpoint frames, rho, the joints' derivatives (before, after) and the clamps',
/// the segments' summed derivatives and the node-force terms g_j = (tau_j x d3_j) / |c_j|.
#[derive(Clone)]
struct Parts {
    q: Vec<Quat>,
    rho: Vec<f64>,
    before: Vec<V3>,
    after: Vec<V3>,
    clamp: [V3; 2],
    de: Vec<V3>,
    g: Vec<V3>,
}

/// The base evaluation and a perturbed copy.
pub(super) struct Fd {
    base: Parts,
    pert: Parts,
    seg: Vec<bool>,
    joint: Vec<bool>,
}

impl Fd {
    pub(super) fn new(n: usize) -> Self {
        let parts = Parts { q: vec![[1.0, 0.0, 0.0, 0.0]; n], rho: vec![0.0; n], before: vec![[0.0; 3]; n], after: vec![[0.0; 3]; n],
                            clamp: [[0.0; 3]; 2], de: vec![[0.0; 3]; n], g: vec![[0.0; 3]; n] };
        Fd { base: parts.clone(), pert: parts, seg: vec![false; n], joint: vec![false; n + 1] }
    }

    /// The base evaluation at the increments `dx`; its node forces into `f`.
    pub(super) fn base(&mut self, p: &RodParams, q: &[Quat], u: &[V3], dx: &[V3], f: &mut [V3]) {
        let n = p.n_segments;
        self.seg.iter_mut().for_each(|v| *v = true);
        self.joint.iter_mut().for_each(|v| *v = true);
        eval(p, q, u, dx, &self.seg, &self.joint, &mut self.base);
        forces(n, &self.base.g, f);
        // the perturbed copy equals the base outside what a colour changes (`perturbed` restores it)
        self.pert.clone_from(&self.base);
    }

    /// The node forces into `f` at the increments `pdx`, which differ from the base's only at the nodes `moved`.
    pub(super) fn perturbed(&mut self, p: &RodParams, q: &[Quat], u: &[V3], pdx: &[V3], moved: &[usize], f: &mut [V3]) {
        let n = p.n_segments;
        self.seg.iter_mut().for_each(|v| *v = false);
        for &b in moved {
            // the segments of node b
            if b >= 1 {
                self.seg[b - 1] = true;
            }
            if b < n {
                self.seg[b] = true;
            }
        }
        // joint j (0..n-1: between segments j and j + 1; index n - 1 the end clamp's, the start clamp at n)
        for j in 0..n - 1 {
            self.joint[j] = self.seg[j] || self.seg[j + 1];
        }
        self.joint[n - 1] = self.seg[n - 1];
        self.joint[n] = self.seg[0];
        let Fd { base, pert, seg, joint } = self;
        eval(p, q, u, pdx, seg, joint, pert);
        forces(n, &pert.g, f);
        for j in 0..n {
            if seg[j] {
                (pert.q[j], pert.rho[j]) = (base.q[j], base.rho[j]);
            }
            if joint[j] {
                (pert.before[j], pert.after[j]) = (base.before[j], base.after[j]);
            }
            if touched(j, n, seg, joint) {
                (pert.de[j], pert.g[j]) = (base.de[j], base.g[j]);
            }
        }
        pert.clamp = base.clamp;
    }
}

/// `elastic_scaled`'s node forces (radial off, bending scaled) for the segments and joints marked, the others
/// left as they are in `s`.
fn eval(p: &RodParams, q: &[Quat], u: &[V3], dx: &[V3], seg: &[bool], joint: &[bool], s: &mut Parts) {
    let n = p.n_segments;
    let ds = p.ds;
    for j in (0..n).filter(|&j| seg[j]) {
        // `frames_at` at s = 1/2 without the (zero) spin, and `mid_rho`
        let mut t: V3 = std::array::from_fn(|c| u[j][c] + 0.5 * (dx[j + 1][c] - dx[j][c]));
        let l = dot(&t, &t).sqrt();
        t.iter_mut().for_each(|v| *v /= l);
        s.q[j] = transport(&q[j], &t);
        let c: V3 = std::array::from_fn(|a| u[j][a] + 0.5 * (dx[j + 1][a] - dx[j][a]));
        s.rho[j] = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() / p.ds;
    }
    for j in (0..n - 1).filter(|&j| joint[j]) {
        let w = s.rho[j] * s.rho[j + 1];
        let (_, _, before, after) = joint_w(p, &s.q[j], &s.q[j + 1], ds, &p.kappa0[j], w, 1.0, true);
        (s.before[j], s.after[j]) = (before, after);
    }
    if let (Some(qc), true) = (&p.clamp[0], joint[n]) {
        s.clamp[0] = joint_w(p, qc, &s.q[0], 0.5 * ds, &p.kappa0[0], s.rho[0], 1.0, true).3;
    }
    if let (Some(qc), true) = (&p.clamp[1], joint[n - 1]) {
        s.clamp[1] = joint_w(p, &s.q[n - 1], qc, 0.5 * ds, &p.kappa0[n - 2], s.rho[n - 1], 1.0, true).2;
    }
    for j in 0..n {
        // segment j's derivative: joint j - 1's `after`, joint j's `before`, a clamp's (in `elastic_scaled`'s order)
        if !touched(j, n, seg, joint) {
            continue;
        }
        let mut de = [0.0; 3];
        if j >= 1 {
            for a in 0..3 {
                de[a] += s.after[j - 1][a];
            }
        }
        if j + 1 < n {
            for a in 0..3 {
                de[a] += s.before[j][a];
            }
        }
        if j == 0 && p.clamp[0].is_some() {
            for a in 0..3 {
                de[a] += s.clamp[0][a];
            }
        }
        if j == n - 1 && p.clamp[1].is_some() {
            for a in 0..3 {
                de[a] += s.clamp[1][a];
            }
        }
        s.de[j] = de;
        let fr = frame(&s.q[j]);
        let t: V3 = std::array::from_fn(|a| -(fr[0][a] * de[0] + fr[1][a] * de[1] + fr[2][a] * de[2]));
        let inv = 1.0 / (s.rho[j] * ds);
        let fb = cross(&t, &fr[2]);
        s.g[j] = std::array::from_fn(|a| fb[a] * inv);
    }
}

/// Whether segment j's derivative and force term change: its frame, or a joint (or clamp) of it.
fn touched(j: usize, n: usize, seg: &[bool], joint: &[bool]) -> bool {
    seg[j] || (j >= 1 && joint[j - 1]) || (j + 1 < n && joint[j]) || (j == 0 && joint[n]) || (j == n - 1 && joint[n - 1])
}

/// The node forces from the segments' terms: f_k = g_{k-1} - g_k (`elastic_scaled`'s order).
/// The node forces f_k = g_{k-1} - g_k from the segment terms g_j (also `implicit_split_hess`'s values).
pub(super) fn forces(n: usize, g: &[V3], f: &mut [V3]) {
    for k in 0..=n {
        for a in 0..3 {
            let mut v = 0.0;
            if k >= 1 {
                v += g[k - 1][a];
            }
            if k < n {
                v -= g[k][a];
            }
            f[k][a] = v;
        }
    }
}

//! The Newton solver of the implicit midpoint step (`implicit`): an inexact Newton iteration on the midpoint
//! equations with the exact banded Jacobian of the elastic forces (twist-bend coupling and the frame transport
//! included), the bond rows linearised exactly at the current iterate, and a backtracking line search.
//!
//! Unknowns, interleaved in blocks of `NB`: block k holds the increment of node k (3), the multiplier of bond
//! k - 1 and the spin increment of segment k - 1 (block 0: two dummy unknowns). The midpoint force on node k
//! depends on nodes k - 2..k + 2 and spins k - 2..k + 1, the spin torque of segment j on nodes j - 1..j + 2 and
//! spins j - 1..j + 1: every coupling lies within two blocks, so the Jacobian is a band of half-width `W` = 14,
//! factored by an LU without pivoting (O(N); in this order the pivots are those of a symmetric quasi-definite
//! KKT matrix perturbed by the non-symmetric parts: positive node and spin rows, negative bond rows). The
//! elastic part of the Jacobian is computed by finite differences with a colouring (variables five blocks
//! apart perturbed together: 20 force evaluations), so it is the Jacobian of exactly what is iterated,
//! including the non-symmetric transport terms; the Fixman force is iterated but left out of the Jacobian (its
//! stiffness is ~kT/ds^2, 1 % of the bending's at 1 bp, and it is non-local).

use super::implicit_mid::{step_metric_force, Chord, MidRows};
use super::constraints::{add_metric, Mobility};
use super::integrator::{carry_frames, StepError, Workspace};
use super::{d3, dot, elastic, Quat, RodParams, V3};

/// Unknowns per block.
pub(super) const NB: usize = 5;
/// Half bandwidth of the Jacobian.
pub(super) const W: usize = 14;
const WW: usize = 2 * W + 1;
/// Finite-difference steps of the Jacobian (relative to ds for the nodes, rad for the spins).
pub(super) const FD_REL: f64 = 1e-7;
/// Tolerances: the largest Newton increment (nodes / ds, spins in rad) and the relative bond residual.
const TOL_INC: f64 = 1e-6;
const TOL_BOND: f64 = 1e-12;
/// Iteration limits of one (sub)step: Newton iterations, Jacobian evaluations, halvings of the line search.
const MAX_IT: usize = 40;
const MAX_JAC: u64 = 4;
pub(super) const MAX_HALVINGS: usize = 6;
/// A fresh Jacobian when an iteration shrinks the increment by less than this factor; the constraint rows are
/// relinearised (a new factorisation without new forces) while the increment exceeds `REFACTOR_INC`.
const REFRESH: f64 = 0.5;
const REFACTOR_INC: f64 = 1e-2;
/// `MidRows::Consistent`: the largest distance (nodes / ds, spins in rad) of the solution from the iterate of
/// the force's B, and the number of renewals of B per (sub)step.
const TOL_B: f64 = 1e-6;
const MAX_HOLDS: usize = 8;
/// The constraint force along the midpoint bonds u_j + (dx_{j+1} - dx_j)/2 (then exactly tangent: C_mid dx = 0)
/// instead of the start bonds u_j of the explicit scheme. Measured (docs/rod_bd.md, "Implicit integrator"):
/// at 300-1000 x the explicit limit it keeps bending within ~1-5 % where the start rows lose 13-36 %, but at
/// 30 x it is ~1 % low (4 sigma in the suite's test) where the start rows are exact within their errors; the
/// default stays the start rows (the explicit scheme's, whose Fixman metric is derived for them).
const MID_ROWS: bool = false;

/// Scratch and counters of the Newton solver.
pub(super) struct Newton {
    m: usize,
    jac: Vec<f64>,
    /// The elastic and friction part of the Jacobian (without the constraint terms).
    pub(super) jel: Vec<f64>,
    lu: Vec<f64>,
    res: Vec<f64>,
    del: Vec<f64>,
    pub(super) dx: Vec<V3>,
    pub(super) dphi: Vec<f64>,
    pub(super) mu: Vec<f64>,
    /// The trial iterate of the line search.
    tdx: Vec<V3>,
    tdphi: Vec<f64>,
    tmu: Vec<f64>,
    /// Node right-hand side held over the step (h F_other + noise) and the spin one.
    pub(super) fixed: Vec<V3>,
    sfixed: Vec<f64>,
    /// Elastic + Fixman forces at the start (to separate the held rest of ws.f) and the start torques.
    pub(super) f0: Vec<V3>,
    t0: Vec<V3>,
    /// Midpoint state and its forces (elastic + Fixman), spin torques and clamp torques.
    pub(super) qm: Vec<Quat>,
    pub(super) fm: Vec<V3>,
    pub(super) tm: Vec<V3>,
    pub(super) sm: Vec<f64>,
    pub(super) de: Vec<V3>,
    pub(super) ct: [V3; 2],
    /// Finite-difference scratch.
    fb: Vec<V3>,
    sb: Vec<f64>,
    fp: Vec<V3>,
    tp: Vec<V3>,
    qp: Vec<Quat>,
    pdx: Vec<V3>,
    pdphi: Vec<f64>,
    um: Vec<V3>,
    mm: Mobility,
    /// Totals over the run (diagnostics): Newton iterations, Jacobians, (sub)steps solved.
    pub iterations: u64,
    pub jacobians: u64,
    pub solves: u64,
    /// The constraint force along the midpoint bonds instead of the start ones (`MID_ROWS`, or the run's
    /// `MidRows` option); the elastic part (scaled energies, the chord average: `MidRows`) and its scratch.
    cmid: bool,
    pub(super) chord: Chord,
    sp: Vec<f64>,
    node_b: bool,
    fresh_b: bool,
    /// `MidRows::Consistent`/`BendOnly`: the force's B held in `jsm`, taken at the iterate (bdx, bdphi), renewed
    /// until the solution lies within `TOL_B` of it.
    consistent: bool,
    jsm: Vec<f64>,
    bdx: Vec<V3>,
    bdphi: Vec<f64>,
    /// The step-metric Fixman force instead of the bare one (`MidRows::StepMetric`), its matrix and scratch.
    step_metric: bool,
    /// `MidRows::Split`'s node part: the spin rows are dphi = 0 (`implicit_split`).
    pub(super) frozen_spins: bool,
    /// `MidRows::Split`'s spin substeps (their scratch).
    pub(super) spins: Option<super::implicit_split::Spins>,
    /// `MidRows::SplitFast`'s node solve (`implicit_split_nodes`); `SplitStrang`: the Strang order.
    pub(super) nodes: Option<super::implicit_split_nodes::Nodes>,
    pub(super) strang: bool,
    wsm: Vec<f64>,
    csm: Vec<f64>,
}

#[inline]
pub(super) fn at(i: usize, j: usize) -> usize {
    debug_assert!(i.abs_diff(j) <= W);
    i * WW + j + W - i
}

/// In-place LU of the band matrix (unit L), no pivoting; Err(row) on a zero or non-finite pivot.
pub(super) fn band_lu(a: &mut [f64], m: usize) -> Result<(), usize> {
    super::implicit_band::band_lu::<W>(a, m)
}

/// Solves L U x = b in place.
pub(super) fn band_solve(a: &[f64], m: usize, b: &mut [f64]) {
    super::implicit_band::band_solve::<W>(a, m, b)
}

/// Xi_k v (the node friction tensor at the start of the step).
#[inline]
pub(super) fn xi_apply(p: &RodParams, t: &V3, v: &V3) -> V3 {
    let c = (p.xi_par - p.xi_perp) * dot(t, v);
    std::array::from_fn(|r| p.xi_perp * v[r] + c * t[r])
}

impl Newton {
    pub(super) fn new(p: &RodParams) -> Self {
        let n = p.n_segments;
        let m = NB * (n + 1);
        let v3 = |k: usize| vec![[0.0; 3]; k];
        let s = |k: usize| vec![0.0; k];
        Newton { m, jac: s(m * WW), jel: s(m * WW), lu: s(m * WW), res: s(m), del: s(m), dx: v3(n + 1), dphi: s(n), mu: s(n), tdx: v3(n + 1),
                 tdphi: s(n), tmu: s(n), fixed: v3(n + 1), sfixed: s(n), f0: v3(n + 1), t0: v3(n),
                 qm: vec![[1.0, 0.0, 0.0, 0.0]; n], fm: v3(n + 1), tm: v3(n), sm: s(n), de: v3(n), ct: [[0.0; 3]; 2],
                 fb: v3(n + 1), sb: s(n), fp: v3(n + 1), tp: v3(n), qp: vec![[1.0, 0.0, 0.0, 0.0]; n],
                 pdx: v3(n + 1), pdphi: s(n), um: v3(n), mm: Mobility::new(p), iterations: 0, jacobians: 0, solves: 0, cmid: MID_ROWS,
                 chord: Chord::new(n), sp: s(n), node_b: false, fresh_b: false, step_metric: false, frozen_spins: false, spins: None, nodes: None, strang: false, wsm: Vec::new(), csm: Vec::new(),
                 consistent: false, jsm: Vec::new(), bdx: v3(n + 1), bdphi: s(n) }
    }

    /// The run's choice of constraint rows (`implicit_mid::MidRows`; `Start` leaves `MID_ROWS`).
    pub(super) fn set_rows(&mut self, rows: MidRows) {
        self.cmid = MID_ROWS || rows != MidRows::Start;
        use MidRows::*;
        let split = matches!(rows, Split | SplitFast | SplitStrang);
        self.step_metric = split || matches!(rows, StepMetric | Radial | NodeB | FreshB | Consistent | BendOnly | FreshBend | Chord);
        self.consistent = matches!(rows, Consistent | BendOnly);
        let scaled = self.step_metric || rows == Scaled;
        let radial = matches!(rows, Radial | Chord);
        self.chord.scaled = scaled.then_some((radial, split || matches!(rows, BendOnly | FreshBend | Chord)));
        self.chord.avf = rows == Chord;
        (self.node_b, self.fresh_b) = (rows == NodeB, split || matches!(rows, FreshB | FreshBend | Chord));
        self.frozen_spins = split;
        self.spins = split.then(|| super::implicit_split::Spins::new(self.dphi.len()));
        self.nodes = matches!(rows, SplitFast | SplitStrang).then(|| super::implicit_split_nodes::Nodes::new(self.dphi.len()));
        self.strang = rows == SplitStrang;
        if self.step_metric {
            self.wsm = vec![0.0; self.jel.len()];
            self.csm = vec![0.0; self.jel.len()];
            self.jsm = vec![0.0; self.jel.len()];
        }
    }

    /// Whether every step goes to Newton (the fixed-point tier has the start rows only).
    pub(super) fn newton_only(&self) -> bool {
        self.cmid && !MID_ROWS
    }

    /// The residual of the trial iterate (tdx, tdphi, tmu) into `res`, its midpoint state and forces into
    /// qm, fm, tm, sm, ct; returns (scaled 2-norm, worst relative bond residual).
    fn residual(&mut self, p: &RodParams, ws: &mut Workspace, q: &[Quat], h: f64, metric: bool) -> (f64, f64) {
        let n = p.n_segments;
        self.chord.eval(p, q, &ws.u, &self.tdx, &self.tdphi, &mut self.qm, &mut self.tm, &mut self.fm, &mut self.sm, &mut self.de, &mut self.ct);
        if metric && self.step_metric {
            let b = if self.consistent { &self.jsm } else { &self.jel };
            if step_metric_force(p, b, &ws.mob.free, &ws.u, &self.tdx, &self.tmu, &mut self.wsm, &mut self.csm,
                                 &mut self.fm, self.node_b).is_err() {
                return (f64::NAN, f64::NAN);
            }
        } else if metric {
            for j in 0..n {
                let d = d3(&self.qm[j]);
                self.um[j] = std::array::from_fn(|c| p.ds * d[c]);
            }
            self.mm.update(&self.um);
            add_metric(&self.mm, &mut ws.sc, &self.um, p.kt, &mut self.fm);
        }
        let free = &ws.mob.free;
        let b2 = p.ds * p.ds;
        let (sx, sl) = (1.0 / (p.xi_perp * p.ds), 1.0 / p.spin_friction);
        let mut norm = 0.0;
        let mut bond: f64 = 0.0;
        self.res[3] = 0.0;
        self.res[4] = 0.0;
        for k in 0..=n {
            if !free[k] {
                for c in 0..3 {
                    self.res[NB * k + c] = 0.0;
                }
            } else {
                let xv = xi_apply(p, &ws.mob.t[k], &self.tdx[k]);
                let cm = |j: usize, c: usize| if self.cmid { ws.u[j][c] + 0.5 * (self.tdx[j + 1][c] - self.tdx[j][c]) } else { ws.u[j][c] };
                for c in 0..3 {
                    let mut r = xv[c] - h * self.fm[k][c] - self.fixed[k][c];
                    if k > 0 {
                        r += self.tmu[k - 1] * cm(k - 1, c);
                    }
                    if k < n {
                        r -= self.tmu[k] * cm(k, c);
                    }
                    self.res[NB * k + c] = r;
                    norm += (r * sx) * (r * sx);
                }
            }
            if k == 0 {
                continue;
            }
            let j = k - 1;
            let r = if !free[j] && !free[j + 1] {
                -self.tmu[j]
            } else {
                let b: V3 = std::array::from_fn(|c| ws.u[j][c] + self.tdx[j + 1][c] - self.tdx[j][c]);
                let g = 0.5 * (dot(&b, &b) - b2);
                bond = bond.max(2.0 * g.abs() / b2);
                g
            };
            self.res[NB * k + 3] = r;
            norm += (r / b2) * (r / b2);
            let r = if self.frozen_spins { p.spin_friction * self.tdphi[j] } else { p.spin_friction * self.tdphi[j] - h * self.sm[j] - self.sfixed[j] };
            self.res[NB * k + 4] = r;
            norm += (r * sl) * (r * sl);
        }
        (norm.sqrt(), bond)
    }

    /// Assembles the Jacobian at the current iterate (dx, dphi) into `jac` (elastic part by coloured finite
    /// differences, bond rows at the current bonds) and factors it into `lu`.
    pub(super) fn jacobian(&mut self, p: &RodParams, ws: &Workspace, q: &[Quat], h: f64) -> Result<(), usize> {
        self.assemble(p, ws, q, h);
        self.bond_rows(ws, p.n_segments);
        self.factor()
    }

    /// The friction and elastic part of the Jacobian at the current iterate (dx, dphi) into `jel` (and `jac`):
    /// `jacobian` without the constraint terms and the factorisation.
    pub(super) fn assemble(&mut self, p: &RodParams, ws: &Workspace, q: &[Quat], h: f64) {
        let n = p.n_segments;
        let free = &ws.mob.free;
        self.jac.iter_mut().for_each(|v| *v = 0.0);
        let mut ct = [[0.0; 3]; 2];
        self.chord.eval(p, q, &ws.u, &self.dx, &self.dphi, &mut self.qp, &mut self.tp, &mut self.fb, &mut self.sb, &mut self.de, &mut ct);
        let (ex, ep) = (FD_REL * p.ds, FD_REL);
        for ph in 0..5 {
            for ty in 0..4 {
                self.pdx.copy_from_slice(&self.dx);
                self.pdphi.copy_from_slice(&self.dphi);
                let mut any = false;
                for b in (ph..=n).step_by(5) {
                    if ty < 3 && free[b] {
                        self.pdx[b][ty] += ex;
                        any = true;
                    } else if ty == 3 && b >= 1 && !self.frozen_spins {
                        self.pdphi[b - 1] += ep;
                        any = true;
                    }
                }
                if !any {
                    continue;
                }
                self.chord.eval(p, q, &ws.u, &self.pdx, &self.pdphi, &mut self.qp, &mut self.tp, &mut self.fp, &mut self.sp, &mut self.de, &mut ct);
                let eps = if ty < 3 { ex } else { ep };
                for br in 0..=n {
                    // the perturbed block within two of br
                    let off = (ph + 5 - br % 5) % 5;
                    let b = if off > 2 { br as isize + off as isize - 5 } else { (br + off) as isize };
                    if b < 0 || b > n as isize {
                        continue;
                    }
                    let b = b as usize;
                    let col = if ty < 3 {
                        if !free[b] {
                            continue;
                        }
                        NB * b + ty
                    } else {
                        if b == 0 {
                            continue;
                        }
                        NB * b + 4
                    };
                    if free[br] {
                        for c in 0..3 {
                            self.jac[at(NB * br + c, col)] -= h * (self.fp[br][c] - self.fb[br][c]) / eps;
                        }
                    }
                    if br >= 1 {
                        let j = br - 1;
                        self.jac[at(NB * br + 4, col)] -= h * (self.sp[j] - self.sb[j]) / eps;
                    }
                }
            }
        }
        // friction, constraint coupling, dummies and fixed nodes
        self.jac[at(3, 3)] = 1.0;
        self.jac[at(4, 4)] = 1.0;
        for k in 0..=n {
            if !free[k] {
                for c in 0..3 {
                    self.jac[at(NB * k + c, NB * k + c)] = 1.0;
                }
            } else {
                let t = ws.mob.t[k];
                for r in 0..3 {
                    for c in 0..3 {
                        self.jac[at(NB * k + r, NB * k + c)] +=
                            (p.xi_par - p.xi_perp) * t[r] * t[c] + if r == c { p.xi_perp } else { 0.0 };
                    }
                }
            }
            if k >= 1 {
                self.jac[at(NB * k + 4, NB * k + 4)] += p.spin_friction;
            }
        }
        self.jel.copy_from_slice(&self.jac);
        self.jacobians += 1;
    }

    /// From the elastic and friction part `jel`: the Jacobian `jac` with the constraint terms at the current
    /// iterate: the bond rows (u + dx_{j+1} - dx_j, the exact linearisation of |b|^2), the constraint force's
    /// columns mu_j c_j on nodes j + 1 (+) and j (-) along the midpoint bond c_j = u_j + (dx_{j+1} - dx_j)/2,
    /// and its derivative by the node increments (+-mu_j/2 I).
    fn bond_rows(&mut self, ws: &Workspace, n: usize) {
        let free = &ws.mob.free;
        self.jac.copy_from_slice(&self.jel);
        for j in 0..n {
            let r = NB * (j + 1) + 3;
            if !free[j] && !free[j + 1] {
                self.jac[at(r, r)] = -1.0;
                continue;
            }
            let cm: V3 = if self.cmid {
                std::array::from_fn(|c| ws.u[j][c] + 0.5 * (self.dx[j + 1][c] - self.dx[j][c]))
            } else {
                ws.u[j]
            };
            let hm = if self.cmid { 0.5 * self.mu[j] } else { 0.0 };
            let b: V3 = std::array::from_fn(|c| ws.u[j][c] + self.dx[j + 1][c] - self.dx[j][c]);
            for (node, sg) in [(j + 1, 1.0), (j, -1.0)] {
                if !free[node] {
                    continue;
                }
                for c in 0..3 {
                    self.jac[at(NB * node + c, r)] = sg * cm[c];
                    self.jac[at(r, NB * node + c)] = sg * b[c];
                    for (other, so) in [(j + 1, 1.0), (j, -1.0)] {
                        if free[other] {
                            self.jac[at(NB * node + c, NB * other + c)] += sg * so * hm;
                        }
                    }
                }
            }
        }
    }

    fn factor(&mut self) -> Result<(), usize> {
        self.lu.copy_from_slice(&self.jac);
        band_lu(&mut self.lu, self.m)
    }

    /// The force's B (`consistent`): the Jacobian's friction and elastic part at the current iterate, held.
    fn hold_b(&mut self) {
        if self.consistent {
            self.jsm.copy_from_slice(&self.jel);
            self.bdx.copy_from_slice(&self.dx);
            self.bdphi.copy_from_slice(&self.dphi);
        }
    }

    /// How far the current iterate is from the one of the held B (nodes / ds, spins in rad).
    fn b_offset(&self, ds: f64) -> f64 {
        let a = self.dx.iter().zip(&self.bdx).flat_map(|(u, v)| (0..3).map(move |c| (u[c] - v[c]).abs() / ds));
        a.chain(self.dphi.iter().zip(&self.bdphi).map(|(u, v)| (u - v).abs())).fold(0.0, f64::max)
    }

    /// Copies the trial iterate onto the current one.
    fn accept(&mut self) {
        self.dx.copy_from_slice(&self.tdx);
        self.dphi.copy_from_slice(&self.tdphi);
        self.mu.copy_from_slice(&self.tmu);
    }

    /// Sets the trial iterate to the current one plus lam times the increment `del`.
    fn trial(&mut self, lam: f64, n: usize) {
        for k in 0..=n {
            for c in 0..3 {
                self.tdx[k][c] = self.dx[k][c] + lam * self.del[NB * k + c];
            }
            if k >= 1 {
                self.tmu[k - 1] = self.mu[k - 1] + lam * self.del[NB * k + 3];
                self.tdphi[k - 1] = self.dphi[k - 1] + lam * self.del[NB * k + 4];
            }
        }
    }
}

/// A fraction `frac` of a step with the forces in ws (at the start) and the noise ws.z (standard normal,
/// nodes) and ws.sn (spin displacements of the full step): the constrained implicit midpoint
///     Xi dx = h F(mid) + h F_other + noise - C^T mu,  g(x + dx) = 0,
///     Lambda dphi = h tau_el(mid).d3(mid) + h tau_other.d3 + Lambda noise,
/// (F the elastic + Fixman forces; Xi and C at the start), solved by Newton (module notes). Err(Constraint)
/// when the iteration does not converge (the caller's substeps).
/// The parts of the midpoint equations held over a (sub)step of fraction `frac`: the start forces f0, t0 and
/// the held node and spin right-hand sides (other forces, Ito drift, noise).
pub(super) fn prepare(p: &RodParams, ws: &mut Workspace, nw: &mut Newton, q: &[Quat], frac: f64, metric: bool) {
    let n = p.n_segments;
    let h = frac * p.dt;
    let sig = frac * (2.0 * p.kt * p.dt).sqrt();
    let (xpar, xperp) = (p.xi_par, p.xi_perp);
    let (spar, sperp) = (xpar.sqrt(), xperp.sqrt());
    let mut ct = [[0.0; 3]; 2];
    elastic(p, q, &mut nw.t0, &mut nw.f0, &mut nw.de, &mut ct);
    if metric {
        add_metric(&ws.mob, &mut ws.sc, &ws.u, p.kt, &mut nw.f0);
    }
    for k in 0..=n {
        if !ws.mob.free[k] {
            nw.fixed[k] = [0.0; 3];
            continue;
        }
        let t = ws.mob.t[k];
        let dv = ws.mob.ito_drift(k, &ws.u);
        let (tz, td) = (dot(&t, &ws.z[k]), dot(&t, &dv));
        for r in 0..3 {
            let fz = sperp * ws.z[k][r] + (spar - sperp) * tz * t[r];
            // the Ito drift kT div M of the explicit step as the force Xi kT div M
            let fi = p.kt * (xperp * dv[r] + (xpar - xperp) * td * t[r]);
            nw.fixed[k][r] = h * (ws.f[k][r] - nw.f0[k][r] + fi) + sig * fz;
        }
    }
    for j in 0..n {
        let other: V3 = std::array::from_fn(|c| ws.tau[j][c] - nw.t0[j][c]);
        nw.sfixed[j] = h * dot(&other, &d3(&q[j])) + p.spin_friction * frac * ws.sn[j];
    }
}

pub(super) fn advance(p: &RodParams, ws: &mut Workspace, nw: &mut Newton, x: &mut [V3], q: &mut [Quat], frac: f64, s: u64)
                      -> Result<(), StepError> {
    let n = p.n_segments;
    let h = frac * p.dt;
    let metric = p.metric && p.kt > 0.0 && !ws.taut;
    prepare(p, ws, nw, q, frac, metric);
    nw.dx.iter_mut().for_each(|v| *v = [0.0; 3]);
    nw.dphi.iter_mut().for_each(|v| *v = 0.0);
    nw.mu.iter_mut().for_each(|v| *v = 0.0);
    nw.tdx.copy_from_slice(&nw.dx);
    nw.tdphi.copy_from_slice(&nw.dphi);
    nw.tmu.copy_from_slice(&nw.mu);
    let nonfinite = |_| StepError::NonFinite { step: s };
    if nw.step_metric {
        // the step-metric force needs B (the Jacobian's friction and elastic part) before the first residual
        nw.jacobian(p, ws, q, h).map_err(nonfinite)?;
        nw.hold_b();
    }
    let (mut norm, mut bond) = nw.residual(p, ws, q, h, metric);
    if !nw.step_metric {
        nw.jacobian(p, ws, q, h).map_err(nonfinite)?;
    }
    nw.solves += 1;
    let mut prev_inc = f64::INFINITY;
    let mut converged = false;
    let mut jac0 = nw.jacobians;
    let mut holds = 0;
    for it in 0..MAX_IT {
        nw.iterations += 1;
        for i in 0..nw.m {
            nw.del[i] = -nw.res[i];
        }
        band_solve(&nw.lu, nw.m, &mut nw.del);
        let mut inc: f64 = 0.0;
        for k in 0..=n {
            for c in 0..3 {
                inc = inc.max(nw.del[NB * k + c].abs() / p.ds);
            }
            if k >= 1 {
                inc = inc.max(nw.del[NB * k + 4].abs());
            }
        }
        if !inc.is_finite() {
                return Err(StepError::NonFinite { step: s });
        }
        // backtracking line search on the scaled residual norm
        let mut lam = 1.0;
        let mut ok = false;
        for _ in 0..=MAX_HALVINGS {
            nw.trial(lam, n);
            let (nt, bt) = nw.residual(p, ws, q, h, metric);
            if nt.is_finite() && (nt < (1.0 - 1e-4 * lam) * norm || inc * lam < TOL_INC) {
                norm = nt;
                bond = bt;
                ok = true;
                break;
            }
            lam *= 0.5;
        }
        if !ok {
            return Err(StepError::Constraint { step: s, residual: norm });
        }
        nw.accept();
        let step_inc = lam * inc;
        if step_inc < TOL_INC && bond < TOL_BOND {
            if nw.consistent && nw.b_offset(p.ds) > TOL_B {
                // the force's B from an iterate away from this solution: renew it here and iterate on
                if holds == MAX_HOLDS {
                    break;
                }
                holds += 1;
                nw.jacobian(p, ws, q, h).map_err(nonfinite)?;
                nw.hold_b();
                jac0 = nw.jacobians;
                nw.trial(0.0, n);
                (norm, bond) = nw.residual(p, ws, q, h, metric);
                prev_inc = f64::INFINITY;
                continue;
            }
            converged = true;
            break;
        }
        // a slow chord (or a damped step): a fresh Jacobian at this iterate; otherwise only the bond rows
        let slow = it > 0 && step_inc > REFRESH * prev_inc;
        if (lam < 1.0 || slow || nw.fresh_b) && nw.jacobians - jac0 < MAX_JAC {
            nw.jacobian(p, ws, q, h).map_err(nonfinite)?;
        } else if step_inc > REFACTOR_INC {
            nw.bond_rows(ws, n);
            nw.factor().map_err(nonfinite)?;
        }
        prev_inc = step_inc;
    }
    if !converged {
        return Err(StepError::Constraint { step: s, residual: norm.max(bond) });
    }
    finish(p, ws, nw, x, q, frac, s)
}

/// The end of a converged (sub)step at the solution (nw.dx, nw.mu, nw.dphi; nw.fm, nw.ct its midpoint forces):
/// the clamps' loads, the nodes and the frames.
pub(super) fn finish(p: &RodParams, ws: &mut Workspace, nw: &Newton, x: &mut [V3], q: &mut [Quat], frac: f64, s: u64)
                     -> Result<(), StepError> {
    let n = p.n_segments;
    let h = frac * p.dt;
    // loads on the clamps as in the explicit step: the force on the fixed node (elastic at the midpoint) plus
    // the bond tension; nw.fm, nw.ct hold the midpoint of the accepted iterate
    let clamp = [p.clamp[0].is_some(), p.clamp[1].is_some()];
    for (end, node, bond, sign) in [(0usize, 0usize, 0usize, 1.0), (1, n, n - 1, -1.0)] {
        if clamp[end] {
            for a in 0..3 {
                let fel = ws.f[node][a] - nw.f0[node][a] + nw.fm[node][a];
                let cm = ws.u[bond][a] + if nw.cmid { 0.5 * (nw.dx[bond + 1][a] - nw.dx[bond][a]) } else { 0.0 };
                ws.hand_f[end][a] += frac * (fel + sign * nw.mu[bond] * cm / h);
                ws.hand_t[end][a] += frac * nw.ct[end][a];
            }
        }
    }
    ws.hand_w += frac;
    for k in 0..=n {
        if ws.mob.free[k] {
            for c in 0..3 {
                x[k][c] += nw.dx[k][c];
            }
        }
    }
    carry_frames(p, x, q, &nw.dphi, s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Stream;

    /// The band LU solves a non-symmetric band system of the Jacobian's pattern like a dense elimination.
    #[test]
    fn band_lu_solves_a_band_system() {
        let m = 40;
        let mut rng = Stream::new(5, 2, 0);
        let mut band = vec![0.0; m * WW];
        let mut dense = vec![vec![0.0; m]; m];
        for i in 0..m {
            for j in i.saturating_sub(W)..=(i + W).min(m - 1) {
                let v = if i == j { 20.0 + rng.uniform() } else { rng.uniform() - 0.5 };
                band[at(i, j)] = v;
                dense[i][j] = v;
            }
        }
        let b: Vec<f64> = (0..m).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut x = b.clone();
        band_lu(&mut band, m).expect("factorisable");
        band_solve(&band, m, &mut x);
        for i in 0..m {
            let r: f64 = (0..m).map(|j| dense[i][j] * x[j]).sum::<f64>() - b[i];
            assert!(r.abs() < 1e-12, "row {i}: residual {r}");
        }
    }

    /// The Newton matrix is the Jacobian of the residual (metric off, whose force the Jacobian leaves out):
    /// every column against central differences of the residual at an iterate away from zero (nodes moved,
    /// spins turned, multipliers nonzero), free and clamped rods, anisotropic bending and drag.
    #[test]
    fn newton_matrix_is_the_jacobian_of_the_midpoint_residual() {
        for (clamped, rows) in [(false, MidRows::Start), (true, MidRows::Start), (false, MidRows::Mid), (false, MidRows::Scaled),
                                (true, MidRows::Scaled), (true, MidRows::Radial), (false, MidRows::Chord), (true, MidRows::Chord)] {
            let (p, q, _x, mut ws) = crate::rodbd::tests::jittered_case(clamped);
            let n = p.n_segments;
            let mut rng = Stream::new(9, 1, 0);
            for k in 0..=n {
                ws.z[k] = [rng.normal(), rng.normal(), rng.normal()];
            }
            for j in 0..n {
                ws.sn[j] = 0.01 * rng.normal();
            }
            let mut nw = Newton::new(&p);
            nw.set_rows(rows);
            prepare(&p, &mut ws, &mut nw, &q, 1.0, false);
            let h = p.dt;
            for k in 0..=n {
                if ws.mob.free[k] {
                    nw.dx[k] = [0.03 * rng.normal(), 0.03 * rng.normal(), 0.03 * rng.normal()];
                }
            }
            for j in 0..n {
                nw.dphi[j] = 0.1 * rng.normal();
                nw.mu[j] = 0.5 * rng.normal();
            }
            nw.jacobian(&p, &ws, &q, h).expect("factorisable");
            let m = nw.m;
            let base = (nw.dx.clone(), nw.dphi.clone(), nw.mu.clone());
            let eval = |nw: &mut Newton, ws: &mut Workspace, col: usize, e: f64| -> Vec<f64> {
                nw.tdx.copy_from_slice(&base.0);
                nw.tdphi.copy_from_slice(&base.1);
                nw.tmu.copy_from_slice(&base.2);
                let (b, t) = (col / NB, col % NB);
                if t < 3 {
                    nw.tdx[b][t] += e;
                } else if b >= 1 && t == 3 {
                    nw.tmu[b - 1] += e;
                } else if b >= 1 {
                    nw.tdphi[b - 1] += e;
                }
                nw.residual(&p, ws, &q, h, false);
                nw.res.clone()
            };
            let mut worst: f64 = 0.0;
            let scale = nw.jac.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            for col in 0..m {
                let (b, t) = (col / NB, col % NB);
                if (t < 3 && !ws.mob.free[b]) || (b == 0 && t >= 3) {
                    continue;
                }
                let e = 1e-6;
                let rp = eval(&mut nw, &mut ws, col, e);
                let rm = eval(&mut nw, &mut ws, col, -e);
                for row in 0..m {
                    let (br, tr) = (row / NB, row % NB);
                    if (tr < 3 && !ws.mob.free[br]) || (br == 0 && tr >= 3) {
                        continue;
                    }
                    let fd = (rp[row] - rm[row]) / (2.0 * e);
                    let jv = if row.abs_diff(col) <= W { nw.jac[at(row, col)] } else { 0.0 };
                    worst = worst.max((fd - jv).abs() / scale);
                }
            }
            assert!(worst < 1e-6, "clamped {clamped}, {rows:?}: worst relative Jacobian error {worst:e}");
        }
    }
}

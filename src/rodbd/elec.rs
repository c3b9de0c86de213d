//! Debye-Hueckel electrostatics of the Brownian rod. Each segment carries its line charge as `nq` equal point
//! charges at the midpoints of nq equal sub-segments (the parameters of `crate::chain_elec::ChainElec`, as
//! `DebyeHuckel.chain_kernel_args` gives them). The self-interaction is `crate::elec::self_energy_forces` (the
//! BVP's kernel): point pairs closer than `exclude_nm` in arclength (periodic on a ring) do not interact, the
//! others within the cutoff do (a cell list makes it O(N) for long rods); fixed external charges interact with
//! the same points through `crate::elec::external_energy_forces`. Both depend on the node positions only (not on
//! the spins), so they enter the dynamics as node forces (each point's force shared (1 - t, t) between the nodes
//! of its segment); the kernels' energies are in kT and are converted with `scale` = k_B T (pN nm) of the
//! model's temperature, which is kept also when the noise is off (kT = 0 in the dynamics).

use super::V3;
use crate::chain_elec::ChainElec;

/// Fixed external point charges (nm, e).
#[derive(Clone, Debug)]
pub struct External {
    pub y: Vec<V3>,
    pub qy: Vec<f64>,
}

/// The rod's electrostatics.
#[derive(Clone, Debug)]
pub struct RodElec {
    pub chain: ChainElec,
    /// Self-interaction of the rod on (false: external charges only).
    pub self_interaction: bool,
    pub external: Option<External>,
    /// pN nm per kT.
    pub scale: f64,
    /// Arclength exclusion of the self-interaction (nm) and the ring's contour length (0: open rod).
    pub exclude_nm: f64,
    pub period_nm: f64,
    /// Segment length (nm).
    pub ds: f64,
}

impl RodElec {
    /// Adds the electrostatic forces (pN) on the nodes x (N + 1) to f; returns the energy (pN nm).
    /// `tmp` is scratch of N + 1 entries.
    pub fn add_forces(&self, x: &[V3], f: &mut [V3], tmp: &mut [V3]) -> f64 {
        for v in tmp.iter_mut() {
            *v = [0.0; 3];
        }
        let c = &self.chain;
        let n = x.len() - 1;
        let mut pts: Vec<V3> = Vec::with_capacity(n * c.nq);
        let mut arc = Vec::with_capacity(n * c.nq);
        for j in 0..n {
            for k in 0..c.nq {
                let t = (k as f64 + 0.5) / c.nq as f64;
                pts.push(std::array::from_fn(|a| x[j][a] + t * (x[j + 1][a] - x[j][a])));
                arc.push((j as f64 + t) * self.ds);
            }
        }
        let q = vec![c.q_point; pts.len()];
        let mut e = 0.0;
        let mut fp = vec![[0.0; 3]; pts.len()];
        if self.self_interaction {
            let pairs = crate::elec::Pairs { x: &pts, q: &q, s: Some(&arc), s_exclude: self.exclude_nm,
                                             period: self.period_nm, kappa: c.kappa, cutoff: c.cutoff, c: c.lb };
            let (es, fs) = crate::elec::self_energy_forces(&pairs);
            e += es;
            fp = fs;
        }
        if let Some(ext) = &self.external {
            let (ee, fe) = crate::elec::external_energy_forces(&pts, &q, &ext.y, &ext.qy, c.kappa, c.cutoff, c.lb);
            e += ee;
            for (a, b) in fp.iter_mut().zip(fe.iter()) {
                for i in 0..3 {
                    a[i] += b[i];
                }
            }
        }
        for j in 0..n {
            for k in 0..c.nq {
                let t = (k as f64 + 0.5) / c.nq as f64;
                let g = &fp[j * c.nq + k];
                for a in 0..3 {
                    tmp[j][a] += (1.0 - t) * g[a];
                    tmp[j + 1][a] += t * g[a];
                }
            }
        }
        for (fk, tk) in f.iter_mut().zip(tmp.iter()) {
            for a in 0..3 {
                fk[a] += self.scale * tk[a];
            }
        }
        self.scale * e
    }
}

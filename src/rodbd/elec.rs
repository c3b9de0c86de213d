//! Debye-Hueckel electrostatics of the Brownian rod: the screened self-interaction of the segments
//! (`crate::chain_elec::ChainElec`, the bead-rod chain's kernel: each segment a row of `nq` equal point
//! charges, segments closer than `exclude + 1` in index excluded) and the interaction of the same point
//! charges with fixed external charges (`crate::elec::external_energy_forces`). Both depend on the node
//! positions only (not on the spins), so they enter the dynamics as node forces; the energies of those
//! kernels are in kT and are converted with `scale` = k_B T (pN nm) of the model's temperature, which is
//! kept also when the noise is off (kT = 0 in the dynamics).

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
}

impl RodElec {
    /// Adds the electrostatic forces (pN) on the nodes x (N + 1) to f; returns the energy (pN nm).
    /// `tmp` is scratch of N + 1 entries.
    pub fn add_forces(&self, x: &[V3], f: &mut [V3], tmp: &mut [V3]) -> f64 {
        for v in tmp.iter_mut() {
            *v = [0.0; 3];
        }
        let mut e = if self.self_interaction { self.chain.add_forces(x, tmp) } else { 0.0 };
        if let Some(ext) = &self.external {
            let c = &self.chain;
            let n = x.len() - 1;
            let mut pts = Vec::with_capacity(n * c.nq);
            for j in 0..n {
                for k in 0..c.nq {
                    let t = (k as f64 + 0.5) / c.nq as f64;
                    pts.push(std::array::from_fn(|a| x[j][a] + t * (x[j + 1][a] - x[j][a])));
                }
            }
            let q = vec![c.q_point; pts.len()];
            let (ee, fp) = crate::elec::external_energy_forces(&pts, &q, &ext.y, &ext.qy, c.kappa, c.cutoff, c.lb);
            e += ee;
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
        }
        for (fk, tk) in f.iter_mut().zip(tmp.iter()) {
            for a in 0..3 {
                fk[a] += self.scale * tk[a];
            }
        }
        self.scale * e
    }
}

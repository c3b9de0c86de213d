//! Brownian dynamics of the freely draining bead-rod worm-like chain (Hinch 1994; seed paper eq. 4.3).
//!
//! N + 1 beads of friction xi joined by N rigid bonds of length b:
//!
//!     xi dx_k/dt = F_k + R_k + lambda_k u_k - lambda_{k-1} u_{k-1},     u_k = x_{k+1} - x_k,
//!
//! with F the bending force of eq. (4.2) plus the metric (Fixman) pseudo-force, R the Brownian force
//! (<R R> = 2 kT xi / dt per component and step) and lambda the constraint tensions.
//!
//! Time step (midpoint, Hinch 1994 / Grassia, Hinch & Nitsche 1995): the tensions that keep the bond
//! lengths fixed to first order at x(t) give a half step to x*; forces and bond directions are then
//! taken at x*, the same Brownian force is reused, and the tensions of the full step from x(t) are found
//! by Newton's method so that every bond has length b exactly at x(t + dt). Each linearised system is
//! tridiagonal (O(N)).
//!
//! Metric pseudo-force. Rigid constraints sample exp(-U/kT) sqrt(det G) instead of the flexible-chain
//! (Monte Carlo) distribution exp(-U/kT), with G the N x N constraint metric, G = tridiag(-c_i, 2, -c_i)
//! for equal beads (c_i the cosine of joint i). Adding U_F = (kT/2) ln det G removes the factor. U_F
//! depends on the joint cosines only: dU_F/dc_i = -kT (G^-1)_{i,i+1}, computed in O(N) from the ratios of
//! leading and trailing principal minors.
//!
//! With hydrodynamic interactions (`Scheme::ErmakMcCammon`, module `hi`) the friction xi is replaced by a
//! dense configuration-dependent mobility M(x) (Rotne-Prager-Yamakawa, `crate::hydro`).
//!
//! Layout: `integrator` (forces, constraint projection and the two time steps), `observe` (what a run
//! measures along the way, the Brownian-bridge closure test, and the observer that drives the step loops),
//! `runs` (the four runs: equilibrium, first passage and the two forward-flux stages, with typed outcomes).

mod ev;
mod hi;
mod integrator;
mod observe;
mod runs;
#[cfg(test)]
mod tests;

use crate::chain::Bending;
use crate::chain_elec::ChainElec;
use crate::hydro::Mobility;

pub use ev::ExcludedVolume;
pub use runs::{equilibrium_configuration, ffs_flux, ffs_trial, run_equilibrium, run_first_passage, State, TrialOutcome};

/// The chain and integrator settings of one run (lengths in nm, energies in pN nm, time in ns).
#[derive(Clone, Copy, Debug)]
pub struct BdParams {
    pub n_segments: usize,
    pub b: f64,
    pub bending: Bending,
    pub kt: f64,
    pub xi: f64,
    pub dt: f64,
    pub metric: bool,
    pub scheme: Scheme,
    pub elec: Option<ChainElec>,
    /// The mobility and noise method of the Ermak-McCammon scheme (the other schemes use xi).
    pub hydro: Hydro,
    /// Steep repulsion between non-adjacent segments (excluded volume), if any.
    pub ev: Option<ev::ExcludedVolume>,
}

/// How the correlated Brownian displacement B z (B B^T = M) is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Noise {
    /// Cholesky factor of M every step (O(N^3)).
    Cholesky,
    /// Lanczos (Krylov) square root M^{1/2} z to a relative tolerance, Cholesky when it fails to converge.
    Lanczos,
}

/// Settings of the configuration-dependent-mobility step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hydro {
    pub mobility: Mobility,
    pub noise: Noise,
    pub lanczos_tol: f64,
    pub lanczos_max: usize,
}

impl Hydro {
    /// The freely draining chain of bead friction xi with Cholesky noise.
    pub fn free_draining(xi: f64) -> Self {
        Hydro { mobility: Mobility::FreeDraining { xi }, noise: Noise::Cholesky, lanczos_tol: 1e-6, lanczos_max: 100 }
    }
}

/// Time-stepping scheme.
/// * `Midpoint`: Hinch's predictor-corrector (the paper's), weak order 1.
/// * `LeimkuhlerMatthews`: one force evaluation per step, Brownian increments averaged over consecutive
///   steps ((R_n + R_{n+1}) / 2), projection onto the constraints along the bond directions at the start
///   of the step (Ciccotti, Lelievre & Vanden-Eijnden 2008). Weak order 1 for the dynamics but second
///   order for equilibrium averages (Leimkuhler & Matthews 2013), at half the cost of the midpoint step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scheme {
    Midpoint,
    LeimkuhlerMatthews,
    /// Euler (Ermak-McCammon) step with the dense mobility of `BdParams::hydro` (RPY hydrodynamic
    /// interactions), projection along M C^T and the metric drift of a configuration-dependent mobility
    /// (`hi`). Weak order 1.
    ErmakMcCammon,
}

/// Why a step failed (the step index counts from 1 within the run).
#[derive(Debug)]
pub enum StepError {
    NonFinite { step: u64 },
    Constraint { step: u64, residual: f64 },
}


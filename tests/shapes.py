"""Test shapes shared by several test files (exact discrete equilibria and contact geometries)."""
from __future__ import annotations

import numpy as np

from dnarod.geometry import quat_exp, quat_mul, quat_normalize
from dnarod.rodbd import Clamp, RodModel
from dnarod.rodbd.model import positions_from_frames


def clamped_arc(A: float, n: int = 12, ds: float = 1.7, kappa: float = 0.08):
    """A planar arc bent about d1 (curvature kappa, no twist): the clamped equilibrium with zero force and the
    constant moment A kappa d1 (exact for the discrete rod: every joint and half joint has strain kappa).
    Returns (model, x, q, q0, qe, kappa)."""
    k = np.array([kappa, 0.0, 0.0])
    q0 = quat_normalize(np.array([0.9, 0.2, -0.3, 0.1]))
    q = np.stack([quat_mul(q0, quat_exp(k * ds * (j + 0.5))) for j in range(n)])
    qe = quat_mul(q0, quat_exp(k * ds * n))
    base = RodModel(n_segments=n, ds_nm=ds, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0))
    x = positions_from_frames(base, q, r0=(1.0, 2.0, 3.0))
    model = RodModel(n_segments=n, ds_nm=ds, A1_pN_nm2=A, A2_pN_nm2=A, kappa0_per_nm=(0.0, 0.0, 0.0),
                     clamp_start=Clamp(tuple(x[0]), tuple(q0)), clamp_end=Clamp(tuple(x[-1]), tuple(qe)))
    return model, x, q, q0, qe, kappa


def hairpin(s, rng, radius_nm: float, lift_nm: float):
    """A hairpin centreline at arclengths s (nm): 12 nm straight, a half turn of radius_nm lifted out of plane
    by lift_nm, straight back; jittered by 0.01 nm noise from rng."""
    a, R = 12.0, radius_nm
    out = np.zeros((len(s), 3))
    for i, x in enumerate(s):
        if x < a:
            out[i] = [x, 0, 0]
        elif x < a + np.pi * R:
            t = (x - a) / R
            out[i] = [a + R * np.sin(t), R - R * np.cos(t), lift_nm * np.sin(t)]
        else:
            out[i] = [a - (x - a - np.pi * R), 2 * R, 0]
    return out + 0.01 * rng.standard_normal((len(s), 3))


def stiff_arc_closure():
    """150 steps, l_p = 200 nm, l_tw = 300 nm, closing on the end frame of its planar arc of total bend pi/2
    (E* = 4.8 kT, an off-axis target without a zero mode): the plain split MC closes often and the harmonic J is
    within 1.4(26) % of it. Returns (chain, target, harmonic LoopJ)."""
    from dnarod.jfactor.chain import dna_chain
    from dnarod.jfactor.harmonic import Target, kinematics, ring_guess
    from dnarod.jfactor.loops import loop_j

    ch = dna_chain(150, lp_nm=200.0, ltw_nm=300.0)
    th = ring_guess(ch, None)
    th[:, :2] *= 0.25
    cl = kinematics(ch, th)
    tg = Target(cl.Q[-1], cl.r[-1])
    h, _ = loop_j(ch, tg)
    return ch, tg, h

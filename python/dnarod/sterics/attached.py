"""A rigid body carried by the rod: spheres attached to the rod's frame at a site (CAP on the lac loop).

The body's spheres (centres b_j in a reference frame, radii R_j, nm) are placed on the rod by the least-squares
rigid superposition (Kabsch) of reference points X_i (nm, the body's DNA base-pair origins) on the rod points
Y_i = x(s_i) at the site's arclengths s_i (linear interpolation of the contact grid x = P r, so Y is linear in
the rod state):

    G, t = argmin sum_i |G X_i + t - Y_i|^2,     c_j = G (b_j - Xbar) + Ybar.

The body moves with the solution. It repels (a) the rod's contact-grid points outside its own footprint
(arclengths ``exclude_nm``) with the rod-obstacle penalty c_k D u(|x_k - c_j|; R_j + D/2), and (b) the spheres
of fixed ``partners`` (the repressor's clouds) with D^2 u(|c_j - p_l|; R_j + R_l) (the same kernel and stiffness;
the weight D^2 is a contact area of the duplex's size, so that the energy is in pN nm), u the kernel of
:mod:`dnarod.sterics.contact`.

Gradient. dU/dx_k directly for the touching rod points, and through the placement for the site points: with the
sphere gradients g_j = dU/dc_j, g = sum_j g_j, tau = sum_j (b_j - Xbar) x (G^T g_j) (the body-frame torque),
A = G^T M (M = sum_i (Y_i - Ybar)(X_i - Xbar)^T, symmetric for the optimal G) and B = tr(A) 1 - A, the first
variation of the polar factor (G^T dG = [w]x with B w = sum_i Z_i x G^T dY_i, Z_i = X_i - Xbar) gives

    dU/dY_i = g / n + G ((B^-1 tau) x Z_i).

The energy depends on the rod only through distances and a rigid placement that moves with the rod, so the
forces it puts on the rod from (a) sum to zero and so do their torques (tested: the body's internal forces
cancel); only (b) leaves a resultant, the partners' push on the body carried to the site.

Jacobian. The point Hessian among the involved grid points (the rod points touching the body and the two grid
neighbours of every site point) is the central difference of the analytic gradient at fixed candidate pairs
(step 1e-6 nm; the kernel is C^2, so the difference error is O(step^2) relative), handed to the solver as the
3x3 blocks of :class:`dnarod.sterics.contact.StericForce`. It is exact to ~1e-8 relative, which Newton needs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from dnarod.sterics.protein import SphereCloud

__all__ = ["AttachedCloud", "kabsch"]

Array = NDArray[np.float64]

_FD_STEP_NM = 1e-6
_PAIR_MARGIN_NM = 0.05
"""Margin (nm) beyond the kernel's reach within which candidate pairs are gathered."""
_BATCH = 96
"""Perturbations per vectorised gradient evaluation of the Hessian (bounds the temporary arrays)."""
_ACTIVE_MARGIN_NM = 1e-3
"""Pairs farther than this (nm) beyond the kernel's reach are left out of the Hessian's perturbed gradients."""


def kabsch(X: Array, Y: Array) -> tuple[Array, Array, Array]:
    """Rotation G, translation t with G X_i + t ~ Y_i (least squares, proper rotation) and A = G^T M."""
    Xb, Yb = X.mean(axis=0), Y.mean(axis=0)
    M = (Y - Yb).T @ (X - Xb)
    U, S, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    G = U @ np.diag([1.0, 1.0, d]) @ Vt
    return G, Yb - G @ Xb, G.T @ M


class AttachedCloud:
    """Spheres attached to the rod's frame at a site (module notes).

    Parameters
    ----------
    body_centres_nm, radii_nm : array_like
        The body's sphere centres in its reference frame (nm, (n, 3)) and radii (nm).
    site_ref_nm : array_like
        Reference points X_i (nm, (p, 3), p >= 3, not collinear) superposed on the rod at ``site_s_nm``.
    site_s_nm : array_like
        Rod arclengths (nm, (p,)) of the site points.
    exclude_nm : (float, float)
        Rod arclength interval [a, b] (nm) that does not feel the body (its own footprint).
    partners : sequence of SphereCloud
        Fixed sphere clouds the body's spheres repel (every sphere of them, no footprint).
    label : str
        Name in the contact reports.
    """

    def __init__(self, body_centres_nm: ArrayLike, radii_nm: ArrayLike, site_ref_nm: ArrayLike, site_s_nm: ArrayLike,
                 exclude_nm: tuple[float, float], partners: Any = (), label: str = "CAP") -> None:
        b = np.asarray(body_centres_nm, dtype=float)
        r = np.asarray(radii_nm, dtype=float).ravel()
        X = np.asarray(site_ref_nm, dtype=float)
        s = np.asarray(site_s_nm, dtype=float).ravel()
        if b.ndim != 2 or b.shape[1] != 3 or not len(b) or r.shape != (len(b),) or np.any(r < 0):
            raise ValueError(f"body_centres_nm must be (n, 3) with n radii >= 0 (nm), got {b.shape} and {r.shape}")
        if X.ndim != 2 or X.shape[1] != 3 or len(X) < 3 or s.shape != (len(X),):
            raise ValueError(f"site_ref_nm must be (p, 3), p >= 3, with p arclengths site_s_nm, got {X.shape}, {s.shape}")
        if np.linalg.matrix_rank(X - X.mean(axis=0), tol=1e-6) < 2:
            raise ValueError("site_ref_nm must not be collinear (the superposition's rotation is undefined)")
        if np.any(s < 0) or np.any(np.diff(s) <= 0):
            raise ValueError("site_s_nm must be increasing arclengths >= 0 (nm)")
        a, e = (float(v) for v in exclude_nm)
        if not 0 <= a <= e:
            raise ValueError(f"exclude_nm must be an interval [a, b] with 0 <= a <= b (nm), got {exclude_nm!r}")
        for p in partners:
            if not isinstance(p, SphereCloud):
                raise TypeError(f"partners must be SphereCloud instances, got {type(p).__name__}")
        self.body_nm, self.radii_nm, self.site_ref_nm, self.site_s_nm = b, r, X, s
        self.exclude_nm, self.partners, self.label = (a, e), tuple(partners), str(label)
        self._bc = b - X.mean(axis=0)                                  # b_j - Xbar

    def __len__(self) -> int:
        return len(self.radii_nm)

    # --- geometry --------------------------------------------------------------------------------------
    def site_weights(self, sigma: Array) -> tuple[Array, Array]:
        """Grid indices (p, 2) and linear-interpolation weights (p, 2) of the site points on the grid sigma."""
        if self.site_s_nm[-1] > sigma[-1]:
            raise ValueError(f"site arclength {self.site_s_nm[-1]:.4g} nm beyond the rod's length {sigma[-1]:.4g} nm")
        i = np.clip(np.searchsorted(sigma, self.site_s_nm, side="right") - 1, 0, len(sigma) - 2)
        u = (self.site_s_nm - sigma[i]) / (sigma[i + 1] - sigma[i])
        return np.stack([i, i + 1], axis=1), np.stack([1 - u, u], axis=1)

    def placed(self, x: Array, sigma: Array) -> tuple[Array, Array, Array, Array]:
        """Sphere centres (nm) on the rod points x (grid sigma), and G, t, the site points Y."""
        idx, w = self.site_weights(sigma)
        Y = np.einsum("pk,pkd->pd", w, x[idx])
        G, t, _ = kabsch(self.site_ref_nm, Y)
        return self._bc @ G.T + Y.mean(axis=0), G, t, Y

    def cloud(self, x: Array, sigma: Array) -> SphereCloud:
        """The placed spheres as a fixed :class:`SphereCloud` (for reports and gaps)."""
        c = self.placed(x, sigma)[0]
        return SphereCloud(c, self.radii_nm, self.label, (0.0, 0.0))

    def window(self, sigma: Array) -> Array:
        """Indices of the grid points sigma outside the footprint (the points that feel the body)."""
        return np.nonzero((sigma < self.exclude_nm[0]) | (sigma > self.exclude_nm[1]))[0]

    # --- energy and gradient ---------------------------------------------------------------------------
    def candidates(self, x: Array, sigma: Array, D: float) -> dict:
        """Candidate pairs within the penalty's reach (+ a margin): rod point/sphere and sphere/partner."""
        c = self.placed(x, sigma)[0]
        idx = self.window(sigma)
        reach = float(self.radii_nm.max()) + D / 2 + _PAIR_MARGIN_NM
        if len(idx):
            m = cKDTree(x[idx]).sparse_distance_matrix(cKDTree(c), reach, output_type="coo_matrix")
            ri, rj = idx[m.row], m.col
        else:
            ri, rj = np.zeros(0, int), np.zeros(0, int)
        parts = []
        for n, p in enumerate(self.partners):
            reach_p = float(self.radii_nm.max() + p.radii_nm.max()) + _PAIR_MARGIN_NM
            mm = cKDTree(c).sparse_distance_matrix(p.tree, reach_p, output_type="coo_matrix")
            parts.append((n, mm.row.astype(int), mm.col.astype(int)))
        sidx, sw = self.site_weights(sigma)
        return {"ri": ri, "rj": rj, "partners": parts, "sidx": sidx, "sw": sw}

    def terms(self, x: Array, cand: dict, c_len: Array, D: float, k: float) -> dict:
        """Energy (pN nm), the gradient on the grid points (K, 3) and the pieces for the reports."""
        sidx, sw = cand["sidx"], cand["sw"]
        Y = np.einsum("pk,pkd->pd", sw, x[sidx])
        G, _, A = kabsch(self.site_ref_nm, Y)
        c = self._bc @ G.T + Y.mean(axis=0)
        gx = np.zeros_like(x)
        gc = np.zeros_like(c)
        U = 0.0
        ri, rj = cand["ri"], cand["rj"]
        rod = (np.zeros(0, int), np.zeros((0, 3)), np.zeros(0))
        if len(ri):
            d = x[ri] - c[rj]
            r = np.linalg.norm(d, axis=1)
            a = self.radii_nm[rj] + D / 2
            on = r < a
            if np.any(r[on] == 0):
                raise ValueError(f"rod point at a sphere centre of {self.label!r}: the contact normal is undefined")
            p = a[on] - r[on]
            w = c_len[ri[on]] * D
            U += float(np.sum(w * k / 3 * p**3))
            gpair = -(w * k * p**2 / r[on])[:, None] * d[on]            # dU/dx on the rod point
            np.add.at(gx, ri[on], gpair)
            np.add.at(gc, rj[on], -gpair)
            rod = (ri[on], -gpair, r[on] - self.radii_nm[rj[on]])
        part = []
        for n, i, j in cand["partners"]:
            if not len(i):
                continue
            P = self.partners[n]
            d = c[i] - P.centres_nm[j]
            r = np.linalg.norm(d, axis=1)
            a = self.radii_nm[i] + P.radii_nm[j]
            on = r < a
            if not np.any(on):
                continue
            p = a[on] - r[on]
            U += float(np.sum(D * D * k / 3 * p**3))
            gp = -(D * D * k * p**2 / r[on])[:, None] * d[on]
            np.add.at(gc, i[on], gp)
            part.append((n, i[on], -gp, r[on] - self.radii_nm[i[on]] - P.radii_nm[j[on]]))
        if np.any(gc):
            Z = self.site_ref_nm - self.site_ref_nm.mean(axis=0)
            tau = np.cross(self._bc, gc @ G).sum(axis=0)               # (b_j - Xbar) x G^T g_j
            B = np.trace(A) * np.eye(3) - A
            v = np.linalg.solve(B, tau)
            gY = gc.sum(axis=0) / len(Y) + np.cross(v, Z) @ G.T
            np.add.at(gx, sidx[:, 0], sw[:, :1] * gY)
            np.add.at(gx, sidx[:, 1], sw[:, 1:] * gY)
        return {"U": U, "grad": gx, "rod": rod, "partners": part, "centres": c}

    def _involved(self, x: Array, cand: dict, c_len: Array, D: float, k: float) -> tuple[dict, Array, Array]:
        """The terms at x, the involved grid points (touching or on CAP's site) and a zero Hessian for them."""
        t0 = self.terms(x, cand, c_len, D, k)
        S = np.unique(np.concatenate([t0["rod"][0], cand["sidx"].ravel()]))
        return t0, S, np.zeros((len(S), 3, len(S), 3))

    def hessian_blocks(self, x: Array, cand: dict, c_len: Array, D: float, k: float) -> tuple[Array, Array]:
        """The involved grid points and their point Hessian (n, 3, n, 3): central differences of the analytic
        gradient, all 6n perturbed gradients evaluated at once (:meth:`_gradient_batch`; the same differences
        as :meth:`hessian_blocks_reference`, to rounding)."""
        t0, S, H = self._involved(x, cand, c_len, D, k)
        if not (len(t0["rod"][0]) or t0["partners"]):
            return S, H
        h = _FD_STEP_NM
        near = self._near(x, cand, t0["centres"], D)
        a, d = np.divmod(np.arange(3 * len(S)), 3)                      # perturbed point (index in S), direction
        for lo in range(0, len(a), _BATCH):
            sl = slice(lo, lo + _BATCH)
            gp = self._gradient_batch(x, near, c_len, D, k, S, a[sl], d[sl], h)
            gm = self._gradient_batch(x, near, c_len, D, k, S, a[sl], d[sl], -h)
            H[:, :, a[sl], d[sl]] = ((gp - gm) / (2 * h)).transpose(1, 2, 0)
        H = 0.5 * (H + H.transpose(2, 3, 0, 1))                         # the Hessian of an energy is symmetric
        return S, H

    def hessian_blocks_reference(self, x: Array, cand: dict, c_len: Array, D: float, k: float) -> tuple[Array, Array]:
        """:meth:`hessian_blocks` one perturbation at a time through :meth:`terms` (the reference of the tests)."""
        t0, S, H = self._involved(x, cand, c_len, D, k)
        if not (len(t0["rod"][0]) or t0["partners"]):
            return S, H
        h = _FD_STEP_NM
        xp = x.copy()
        for a, kpt in enumerate(S):
            for d in range(3):
                xp[kpt, d] = x[kpt, d] + h
                gp = self.terms(xp, cand, c_len, D, k)["grad"][S]
                xp[kpt, d] = x[kpt, d] - h
                gm = self.terms(xp, cand, c_len, D, k)["grad"][S]
                xp[kpt, d] = x[kpt, d]
                H[:, :, a, d] = (gp - gm) / (2 * h)
        H = 0.5 * (H + H.transpose(2, 3, 0, 1))
        return S, H

    def _near(self, x: Array, cand: dict, c: Array, D: float) -> dict:
        """The candidate pairs a +-h perturbation can bring within the kernel's reach (the others contribute zero
        to every perturbed gradient): a change h of one point moves a sphere by at most h times the site's lever
        (|b_j - Xbar| / |Z|, a few), far below :data:`_ACTIVE_MARGIN_NM`."""
        ri, rj = cand["ri"], cand["rj"]
        keep = np.linalg.norm(x[ri] - c[rj], axis=1) < self.radii_nm[rj] + D / 2 + _ACTIVE_MARGIN_NM
        parts = []
        for n, i, j in cand["partners"]:
            P = self.partners[n]
            kp = np.linalg.norm(c[i] - P.centres_nm[j], axis=1) < self.radii_nm[i] + P.radii_nm[j] + _ACTIVE_MARGIN_NM
            parts.append((n, i[kp], j[kp]))
        return {**cand, "ri": ri[keep], "rj": rj[keep], "partners": parts}

    def _gradient_batch(self, x: Array, cand: dict, c_len: Array, D: float, k: float, S: Array, a: Array,
                        d: Array, h: float) -> Array:
        """The gradient of :meth:`terms` on the grid points S (B, |S|, 3) for the B rod states x + h e(S[a_b], d_b).

        The same formulas as :meth:`terms`, vectorised over the perturbations: the site points, the placement
        (batched Kabsch), the pair terms of every candidate pair (a pair outside the kernel's reach gives zero)
        and the chain rule back to the site points."""
        B, nS = len(a), len(S)
        pos = np.full(len(x), -1)
        pos[S] = np.arange(nS)
        sidx, sw = cand["sidx"], cand["sw"]
        p = len(sidx)
        wS = np.zeros((p, nS))                                          # site weight of each point of S
        np.add.at(wS, (np.repeat(np.arange(p), 2), pos[sidx.ravel()]), sw.ravel())
        Y0 = np.einsum("pk,pkd->pd", sw, x[sidx])
        dY = np.zeros((B, p, 3))
        dY[np.arange(B), :, d] = h * wS[:, a].T
        Y = Y0[None] + dY                                               # (B, p, 3)
        Xc = self.site_ref_nm - self.site_ref_nm.mean(axis=0)
        Yb = Y.mean(axis=1)
        M = np.einsum("bpi,pj->bij", Y - Yb[:, None], Xc)
        U_, _, Vt = np.linalg.svd(M)
        sgn = np.sign(np.linalg.det(U_ @ Vt))
        sgn[sgn == 0] = 1.0
        U_[:, :, 2] *= sgn[:, None]
        G = U_ @ Vt                                                     # (B, 3, 3)
        A = np.transpose(G, (0, 2, 1)) @ M
        ri, rj = cand["ri"], cand["rj"]
        parts = cand["partners"]
        used = np.unique(np.concatenate([rj] + [i for _, i, _ in parts]).astype(int))
        loc = np.full(len(self), -1)
        loc[used] = np.arange(len(used))
        c = np.einsum("ji,bki->bjk", self._bc[used], G) + Yb[:, None]   # (B, n_used, 3)
        gc = np.zeros((len(used), B, 3))
        gx = np.zeros((nS, B, 3))
        if len(ri):
            xr = np.broadcast_to(x[ri], (B, len(ri), 3)).copy()
            hit = pos[ri][None] == a[:, None]                           # the perturbed point is this pair's rod point
            bb, qq = np.nonzero(hit)
            xr[bb, qq, d[bb]] += h
            dv = xr - c[:, loc[rj]]
            r = np.linalg.norm(dv, axis=2)
            pen = np.maximum(self.radii_nm[rj] + D / 2 - r, 0.0)
            gpair = -((c_len[ri] * D * k) * pen**2 / r)[..., None] * dv   # (B, npair, 3)
            np.add.at(gc, loc[rj], -gpair.transpose(1, 0, 2))
            ins = pos[ri] >= 0
            np.add.at(gx, pos[ri][ins], gpair[:, ins].transpose(1, 0, 2))
        for n, i, j in parts:
            if not len(i):
                continue
            P = self.partners[n]
            dv = c[:, loc[i]] - P.centres_nm[j][None]
            r = np.linalg.norm(dv, axis=2)
            pen = np.maximum(self.radii_nm[i] + P.radii_nm[j] - r, 0.0)
            gp = -(D * D * k * pen**2 / r)[..., None] * dv
            np.add.at(gc, loc[i], gp.transpose(1, 0, 2))
        gc = gc.transpose(1, 0, 2)                                      # (B, n_used, 3)
        tau = np.cross(self._bc[used][None], np.einsum("bjk,bki->bji", gc, G)).sum(axis=1)
        Bm = np.trace(A, axis1=1, axis2=2)[:, None, None] * np.eye(3) - A
        v = np.linalg.solve(Bm, tau[..., None])[..., 0]
        gY = gc.sum(axis=1)[:, None] / p + np.einsum("bpi,bji->bpj", np.cross(v[:, None], Xc[None]), G)
        return gx.transpose(1, 0, 2) + np.einsum("ps,bpd->bsd", wS, gY)

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "spheres": len(self), "attached": True, "site_s_nm": [float(self.site_s_nm[0]),
                float(self.site_s_nm[-1])], "exclude_nm": list(self.exclude_nm),
                "partners": [p.label for p in self.partners]}

"""An equilibrium rod: shape, frames, strains, internal loads, energies, topology, and file export.

The HDF5 layout is documented in docs/rod_solution_format.md (other tools read it: keep the names).
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from dnarod import __version__
from dnarod.bvp.solver import BVPResult
from dnarod.geometry import (chord_closure_twist_turns, frames_from_quaternions, slerp, twist_turns,
                             writhe_of_curve_turns, writhe_turns)
from dnarod.io import write_csv, write_hdf5
from dnarod.rod.discretisation import RodDiscretisation
from dnarod.rod.energy import energy_densities
from dnarod.rod.equations import Scales, body_strains
from dnarod.rod.model import RodModel
from dnarod.rod.problem import BoundaryConditions, ClampedEnd, RodProblem
from dnarod.rod.stability import stability as rod_stability
from dnarod.units import DEFAULT_TEMPERATURE_K, kT_pN_nm

__all__ = ["RodSolution"]


class RodSolution:
    """Equilibrium state of a Kirchhoff rod on a mesh.

    Attributes
    ----------
    problem : RodProblem or None
        The problem solved (None for a file whose model cannot be rebuilt).
    s_nm : ndarray (M,)
        Arclength nodes (nm).
    state : ndarray (13, M)
        r (nm), q (w, x, y, z), N (pN, lab), M (pN nm, lab).
    energies_pN_nm : dict
        ``bend``, ``twist``, ``external`` and ``total`` (pN nm); fourth-order Simpson quadrature with the
        collocation midpoints when produced by the solver.
    diagnostics : dict
        Solver information (Newton iterations, residual history, mesh sizes, error estimate, elapsed time).
    stability : dict or None
        Filled by :func:`dnarod.rod.stability.stability` (``stable``, ``lowest_eigenvalue``...).
    scaled_mesh, scaled_state : ndarray or None
        The solver's dimensionless mesh (M,) in [0, 1] and states (13, M); None for a file.
    scales : Scales or None
        Their units.
    result : BVPResult or None
        The solver's result this solution was built on (its ``warm_start`` seeds the next solve of a nearby
        problem); None for a file or a state built outside the solver.
    load_parameters : dict or None
        The record of an external load stored in a file (``parameters_json['electrostatics']``), kept as read
        by :meth:`load_hdf5`: this room does not rebuild loads (``dnarod.electrostatics.read_solution`` does).
    """

    def __init__(self, problem: RodProblem | None, s_nm: NDArray, state: NDArray,
                 energies_pN_nm: dict[str, float] | None = None, diagnostics: dict[str, Any] | None = None,
                 temperature_K: float | None = None) -> None:
        self.problem = problem
        self.s_nm = np.asarray(s_nm, dtype=float)
        self.state = np.asarray(state, dtype=float)
        if self.state.shape != (13, len(self.s_nm)):
            raise ValueError(f"state must be (13, M) with M = len(s_nm), got {self.state.shape}")
        self.diagnostics = dict(diagnostics or {})
        self.stability: dict[str, Any] | None = None
        self.scaled_mesh: NDArray | None = None
        self.scaled_state: NDArray | None = None
        self.scales: Scales | None = None
        self.result: BVPResult | None = None
        self.load_parameters: dict[str, Any] | None = None
        if temperature_K is None:
            temperature_K = problem.model.temperature_K if problem is not None else DEFAULT_TEMPERATURE_K
        self.temperature_K = float(temperature_K)
        if energies_pN_nm is None:
            energies_pN_nm = self._trapezoid_energies()
        self.energies_pN_nm = dict(energies_pN_nm)

    # --- construction from the solver --------------------------------------------------------------
    @classmethod
    def from_bvp(cls, problem: RodProblem, result: BVPResult) -> "RodSolution":
        """The solution of ``problem`` from the collocation result (keeps ``result`` and its warm start)."""
        sol = cls.from_scaled(problem, result.discretisation, result.state, result.diagnostics)
        sol.result = result
        return sol

    @classmethod
    def from_scaled(cls, problem: RodProblem, disc: RodDiscretisation, Z: NDArray,
                    diagnostics: dict[str, Any]) -> "RodSolution":
        """The solution of a dimensionless state Z (13, M) on ``disc`` (energies by Simpson's rule with the
        collocation midpoints); ``result`` holds Z without a warm start."""
        sc = disc.scales
        bn, tn, bm, tm = disc.energy_densities(Z)
        h = disc.h
        bend = float(np.sum(h / 6 * (bn[:-1] + 4 * bm + bn[1:]))) * sc.energy_pN_nm
        twist = float(np.sum(h / 6 * (tn[:-1] + 4 * tm + tn[1:]))) * sc.energy_pN_nm
        L = problem.model.length_nm
        ext = 0.0
        ef = problem.model.external_force
        if ef is not None and getattr(ef, "energy", None) is not None:
            ext = float(ef.energy(disc.s * L, (Z[0:3] * L).T))
        en = {"bend": bend, "twist": twist, "external": ext, "total": bend + twist + ext}
        sol = cls(problem, disc.s * L, sc.to_physical(Z), en, diagnostics)
        sol.scaled_mesh = disc.s.copy()
        sol.scaled_state = Z.copy()
        sol.scales = sc
        sol.result = BVPResult(disc, Z, sol.diagnostics)
        return sol

    def discretisation(self) -> RodDiscretisation:
        """A fresh discretisation of the problem on the solver's mesh (for interpolation and stability)."""
        if self.scaled_mesh is None or self.problem is None:
            raise ValueError("this solution has no collocation mesh (loaded from a file)")
        return RodDiscretisation(self.problem, self.scaled_mesh)

    def _trapezoid_energies(self) -> dict[str, float]:
        if self.problem is None:
            return {"bend": float("nan"), "twist": float("nan"), "external": 0.0, "total": float("nan")}
        m = self.problem.model
        b, t = energy_densities(self.state, m.rigidities(self.s_nm), m.intrinsic_strains(self.s_nm))
        bend, twist = float(np.trapezoid(b, self.s_nm)), float(np.trapezoid(t, self.s_nm))
        return {"bend": bend, "twist": twist, "external": 0.0, "total": bend + twist}

    # --- fields ---------------------------------------------------------------------------------------
    @property
    def nodes(self) -> int:
        return len(self.s_nm)

    @property
    def r_nm(self) -> NDArray:
        return self.state[0:3].T.copy()

    @property
    def quaternion(self) -> NDArray:
        q = self.state[3:7].T
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    @property
    def frames(self) -> tuple[NDArray, NDArray, NDArray]:
        """d1, d2, d3, each (M, 3), lab frame."""
        return frames_from_quaternions(self.quaternion)

    @property
    def force_pN(self) -> NDArray:
        """Internal force N(s) (M, 3), lab frame: the force the part s+ exerts on the part s-."""
        return self.state[7:10].T.copy()

    @property
    def moment_pN_nm(self) -> NDArray:
        """Internal moment M(s) (M, 3), lab frame."""
        return self.state[10:13].T.copy()

    def at(self, s_nm: NDArray) -> tuple[NDArray, NDArray]:
        """Centreline (k, 3) nm and unit quaternions (k, 4) at arbitrary arclengths (e.g. base-pair steps).

        Uses the cubic Hermite interpolant of the collocation solution (fourth order, the solver's own
        representation), or linear interpolation and slerp for a solution loaded from a file.
        """
        s = np.atleast_1d(np.asarray(s_nm, dtype=float))
        L = self.s_nm[-1]
        if np.any(s < -1e-12 * L) or np.any(s > L * (1 + 1e-12)):
            raise ValueError(f"s_nm must lie in [0, {L:g}] nm")
        if self.scaled_mesh is not None and self.problem is not None:
            Z = self.discretisation().interpolant(self.scaled_state)(s / L)
            Y = self.scales.to_physical(Z)
            r, q = Y[0:3].T, Y[3:7].T
        else:
            r = np.stack([np.interp(s, self.s_nm, self.r_nm[:, k]) for k in range(3)], axis=1)
            idx = np.clip(np.searchsorted(self.s_nm, s) - 1, 0, self.nodes - 2)
            t = (s - self.s_nm[idx]) / (self.s_nm[idx + 1] - self.s_nm[idx])
            qs = self.quaternion
            q = np.stack([slerp(qs[i], qs[i + 1], ti) for i, ti in zip(idx, t)])
        return r, q / np.linalg.norm(q, axis=1, keepdims=True)

    def strains_per_nm(self) -> NDArray:
        """Body strains (K1, K2, Omega) (M, 3) in rad/nm (totals, intrinsic parts included)."""
        m = self._model()
        return body_strains(self.state, m.rigidities(self.s_nm), m.intrinsic_strains(self.s_nm)).T

    def energy_density_kT_per_nm(self) -> NDArray:
        m = self._model()
        b, t = energy_densities(self.state, m.rigidities(self.s_nm), m.intrinsic_strains(self.s_nm))
        return (b + t) / m.kT

    def _model(self) -> RodModel:
        if self.problem is None:
            raise ValueError("this solution has no model (loaded from a file with callable parameters)")
        return self.problem.model

    @property
    def kT(self) -> float:
        return kT_pN_nm(self.temperature_K)

    @property
    def energy_kT(self) -> float:
        return self.energies_pN_nm["total"] / self.kT

    def energies_kT(self) -> dict[str, float]:
        return {f"energy_{k}_kT" if k != "total" else "energy_kT": v / self.kT for k, v in self.energies_pN_nm.items()}

    # --- topology -------------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return bool(self.problem.closed) if self.problem is not None else bool(
            np.allclose(self.r_nm[0], self.r_nm[-1], atol=1e-6 * self.s_nm[-1]))

    def twist_turns(self) -> float:
        """Total twist (1/2 pi) int Omega ds (turns): the twist of the d1 ribbon (Calugareanu-White)."""
        return twist_turns(self.s_nm, self.strains_per_nm()[:, 2])

    def excess_twist_turns(self) -> float:
        """Twist of the deviation, (1/2 pi) int (Omega - omega_0) ds (turns)."""
        om0 = self._model().intrinsic_strains(self.s_nm)[2]
        return twist_turns(self.s_nm, self.strains_per_nm()[:, 2] - om0)

    def centreline_curve(self):
        """The centreline as a function of t = s / L in [0, 1] -> (k, 3) nm, for the writhe.

        The cubic collocation interpolant when the solver's data are present; otherwise (a loaded file) the
        cubic Hermite interpolant of the nodes with r' = d3 (inextensible rod), also fourth order, so a file
        and the solution it was written from give the same writhe.
        """
        L = float(self.s_nm[-1])
        if self.scaled_mesh is not None and self.problem is not None:
            f = self.discretisation().interpolant(self.scaled_state)
            return lambda t: f(np.asarray(t, dtype=float))[0:3].T * L
        s, r, tan = self.s_nm, self.r_nm, self.frames[2]

        def hermite(t: NDArray) -> NDArray:
            x = np.asarray(t, dtype=float) * L
            i = np.clip(np.searchsorted(s, x, side="right") - 1, 0, len(s) - 2)
            h = (s[i + 1] - s[i])[:, None]
            u = ((x - s[i]) / h[:, 0])[:, None]
            h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
            h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
            return h00 * r[i] + h10 * h * tan[i] + h01 * r[i + 1] + h11 * h * tan[i + 1]

        return hermite

    def writhe_turns(self, points: int | None = None) -> float:
        """Writhe (turns); an open rod is closed by the chord r(L) -> r(0).

        :func:`dnarod.geometry.writhe_of_curve_turns` on :meth:`centreline_curve`: Chebyshev-Lobatto sampling
        for an open rod (uniform for a ring), n and 2n points (n = ``points``, default 400), Richardson at
        second order; converged to about 1e-6 turns (module notes of :mod:`dnarod.geometry`), so every
        writer (JSON, HDF5, reports) reports the same value whatever ``points`` it asks for.
        """
        n = int(points or 400)
        c = self.__dict__.setdefault("_writhe_cache", {}).get(n)
        if c is not None and np.array_equal(c[0], self.state):
            return c[1]
        w = writhe_of_curve_turns(self.centreline_curve(), closed=self.closed, points=n)
        self._writhe_cache[n] = (self.state.copy(), w)
        return w

    def closure_twist_turns(self) -> float:
        """Twist (turns) of the documented chord closure of an open rod's frame (0 for a ring).

        See :func:`dnarod.geometry.chord_closure_twist_turns`: d1 carried by minimal rotations around the two
        corners and along the chord r(L) -> r(0), twisted uniformly to meet d1(0).
        """
        if self.closed:
            return 0.0
        q = self.quaternion
        return chord_closure_twist_turns(self.r_nm[0], q[0], self.r_nm[-1], q[-1])

    def open_link_turns(self) -> float:
        """Tw + Wr of the open rod (chord-closed writhe, no frame closure): not integer-valued."""
        return self.twist_turns() + self.writhe_turns()

    def link_turns(self) -> float:
        """Linking number Lk (turns): Tw + Wr for a ring, Tw + Wr + :meth:`closure_twist_turns` for a clamped rod.

        Both are integers (to the solver's accuracy) for a frame that closes: the ring's, or the ribbon closed
        through the chord closure. Two clamped loops with the same ends differ by whole turns.
        """
        return self.open_link_turns() + self.closure_twist_turns()

    # --- end loads ------------------------------------------------------------------------------------
    def end_forces_pN(self) -> NDArray:
        """(2, 3): force each end exerts on its support (s = 0: N(0); s = L: -N(L))."""
        N = self.force_pN
        return np.stack([N[0], -N[-1]])

    def end_torques_pN_nm(self) -> NDArray:
        """(2, 3): torque (about the end point) each end exerts on its support (M(0); -M(L))."""
        M = self.moment_pN_nm
        return np.stack([M[0], -M[-1]])

    def check_stability(self) -> dict[str, Any] | None:
        """Stability of this equilibrium (computed once, see :func:`dnarod.rod.stability.stability`).

        None for a solution without its collocation data (e.g. loaded from a file without a stored verdict).
        """
        if self.stability is None and self.scaled_mesh is not None and self.problem is not None:
            rod_stability(self)
        return self.stability

    def summary(self) -> dict[str, Any]:
        """The scalar results, JSON-ready (energies in kT at the model temperature), stability included."""
        out: dict[str, Any] = dict(self.energies_kT())
        en = self.energies_pN_nm
        ef = self.problem.model.external_force if self.problem is not None else None
        # the external load's energy is electrostatic when the load is the Debye-Hueckel one (rod.electrostatics)
        elec = en.get("external", 0.0) if getattr(ef, "electrostatic", False) else 0.0
        out["energy_elastic_kT"] = (en["bend"] + en["twist"]) / self.kT
        out["energy_electrostatic_kT"] = elec / self.kT
        out.update({
            "twist_turns": self.twist_turns(),
            "writhe_turns": self.writhe_turns(),
            "link_turns": self.link_turns(),
            "closure_twist_turns": self.closure_twist_turns(),
            "end_force_pN": self.end_forces_pN().tolist(),
            "end_torque_pN_nm": self.end_torques_pN_nm().tolist(),
            "mesh_nodes": self.nodes,
            "newton_iterations": self.diagnostics.get("newton_iterations"),
        })
        if self.problem is not None:
            out["excess_twist_turns"] = self.excess_twist_turns()
        self.check_stability()
        if self.stability is not None:
            out["stable"] = self.stability["stable"]
            out["lowest_eigenvalue"] = self.stability["lowest_eigenvalue"]
        return out

    # --- I/O ------------------------------------------------------------------------------------------
    def datasets(self) -> dict[str, Any]:
        """The per-node arrays of the file format (docs/rod_solution_format.md), by dataset name."""
        d1, d2, d3 = self.frames
        u = self.strains_per_nm()
        return {
            "s_nm": self.s_nm, "r_nm": self.r_nm, "d1": d1, "d2": d2, "d3": d3, "quaternion": self.quaternion,
            "kappa1_per_nm": u[:, 0], "kappa2_per_nm": u[:, 1], "omega_per_nm": u[:, 2],
            "intrinsic_strains_per_nm": self._model().intrinsic_strains(self.s_nm).T,
            "force_pN": self.force_pN, "moment_pN_nm": self.moment_pN_nm,
            "energy_density_kT_per_nm": self.energy_density_kT_per_nm(),
        }

    def save_hdf5(self, path: str | Path, command: str = "") -> Path:
        """Write the solution (schema in docs/rod_solution_format.md) atomically."""
        group: dict[str, Any] = dict(self.datasets())
        params = self.problem.parameters() if self.problem is not None else {}
        ef0 = self.problem.model.external_force if self.problem is not None else None
        if getattr(ef0, "electrostatic", False) and hasattr(ef0, "record"):
            # everything that rebuilds the electrostatic load on load_hdf5 (charge profile sampled on this mesh)
            params["electrostatics"] = ef0.record(self.s_nm)
        group["parameters_json"] = json.dumps(params)
        group["provenance_json"] = json.dumps({
            "dnarod_version": __version__, "date": _dt.datetime.now(_dt.timezone.utc).isoformat(),
            "command": command})
        group["temperature_K"] = self.temperature_K
        for k, v in self.energies_kT().items():
            group[k] = float(v)
        ef = self.problem.model.external_force if self.problem is not None else None
        elec = self.energies_pN_nm.get("external", 0.0) if getattr(ef, "electrostatic", False) else 0.0
        group["energy_elastic_kT"] = (self.energies_pN_nm["bend"] + self.energies_pN_nm["twist"]) / self.kT
        group["energy_electrostatic_kT"] = float(elec / self.kT)
        group["twist_turns"] = self.twist_turns()
        group["writhe_turns"] = self.writhe_turns()
        group["link_turns"] = self.link_turns()
        group["closure_twist_turns"] = self.closure_twist_turns()
        group["closed"] = bool(self.closed)
        self.check_stability()
        if self.stability is not None:
            group["stable"] = bool(self.stability["stable"])
            group["lowest_eigenvalue"] = float(self.stability["lowest_eigenvalue"])
        return write_hdf5(path, {"solution": group})

    @classmethod
    def load_hdf5(cls, path: str | Path) -> "RodSolution":
        """Read a file written by :meth:`save_hdf5`; the model is rebuilt when its parameters are plain.

        The record of an external load (``parameters_json['electrostatics']``) is kept as
        :attr:`load_parameters` (and in ``problem.meta``); the load itself is not rebuilt here:
        ``dnarod.electrostatics.read_solution`` reads a file and puts its electrostatic load back on the model.
        """
        with h5py.File(path, "r") as f:
            g = f["solution"]
            s = g["s_nm"][()]
            r = g["r_nm"][()]
            q = g["quaternion"][()]
            N = g["force_pN"][()]
            M = g["moment_pN_nm"][()]
            attrs = {k: g.attrs[k] for k in g.attrs}
        params = json.loads(attrs["parameters_json"])
        problem = _problem_from_parameters(params)
        state = np.vstack([r.T, q.T, N.T, M.T])
        T = float(attrs.get("temperature_K", DEFAULT_TEMPERATURE_K))
        kT = kT_pN_nm(T)
        en = {"bend": float(attrs["energy_bend_kT"]) * kT, "twist": float(attrs["energy_twist_kT"]) * kT,
              "external": float(attrs.get("energy_external_kT", 0.0)) * kT, "total": float(attrs["energy_kT"]) * kT}
        sol = cls(problem, s, state, en, {"loaded_from": str(path)}, temperature_K=T)
        sol.load_parameters = params.get("electrostatics") or None
        if "stable" in attrs:
            sol.stability = {"stable": bool(attrs["stable"]), "lowest_eigenvalue": float(attrs["lowest_eigenvalue"])}
        return sol

    def to_csv(self, path: str | Path) -> Path:
        """One row per node: s, r, quaternion, strains, force, moment, energy density."""
        d = self.datasets()
        cols: dict[str, Any] = {"s_nm": d["s_nm"]}
        for name, arr, comps in (("r_nm", d["r_nm"], "xyz"), ("q", d["quaternion"], "wxyz"),
                                 ("force_pN", d["force_pN"], "xyz"), ("moment_pN_nm", d["moment_pN_nm"], "xyz")):
            for i, c in enumerate(comps):
                cols[f"{name}_{c}"] = arr[:, i]
        for k in ("kappa1_per_nm", "kappa2_per_nm", "omega_per_nm", "energy_density_kT_per_nm"):
            cols[k] = d[k]
        return write_csv(path, cols, header_comment=f"dnarod rod solution; energy {self.energy_kT:.6g} kT "
                                                    f"at {self.temperature_K} K; lab frame")

    def to_pdb(self, path: str | Path, spacing_nm: float | None = None) -> Path:
        """Centreline pseudo-atoms (one CA per node or per ``spacing_nm``) bonded in a chain, Angstrom units."""
        from dnarod.io import write_chain_pdb

        s, r = self.s_nm, self.r_nm
        if spacing_nm is not None:
            from dnarod._validate import positive

            positive("spacing_nm", spacing_nm, "nm")
            s_new = np.linspace(0, s[-1], max(2, int(round(s[-1] / spacing_nm)) + 1))
            r = np.stack([np.interp(s_new, s, r[:, k]) for k in range(3)], axis=1)
        n = len(r)
        if n > 9999:
            raise ValueError(f"PDB holds at most 9999 pseudo-atoms here, got {n}; pass spacing_nm")
        return write_chain_pdb(path, r, resname="ROD", atom_name="CA",
                               remark="dnarod rod centreline pseudo-atoms (coordinates in Angstrom)")

    def plot_3d(self, ax: Any = None, *, frames_every: int = 0, color: str = "C0", title: str | None = None):
        """Draw the centreline (and optionally d1 every ``frames_every`` nodes) on a 3-D matplotlib axis."""
        import matplotlib.pyplot as plt

        if ax is None:
            fig = plt.figure(figsize=(6, 6))
            ax = fig.add_subplot(projection="3d")
        r = self.r_nm
        ax.plot(r[:, 0], r[:, 1], r[:, 2], color=color, lw=2)
        if frames_every:
            d1 = self.frames[0]
            sc = 0.05 * self.s_nm[-1]
            for i in range(0, len(r), frames_every):
                ax.plot(*[[r[i, k], r[i, k] + sc * d1[i, k]] for k in range(3)], color="C3", lw=1)
        ax.set_xlabel("x (nm)"); ax.set_ylabel("y (nm)"); ax.set_zlabel("z (nm)")
        span = np.ptp(r, axis=0).max() / 2 or 1.0
        mid = 0.5 * (r.max(0) + r.min(0))
        for k, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
            setter(mid[k] - span, mid[k] + span)
        ax.set_title(title or f"E = {self.energy_kT:.3f} kT")
        return ax.figure


def _problem_from_parameters(params: dict[str, Any]) -> RodProblem | None:
    """The problem of a file's ``parameters_json`` (None when its model has callable profiles); without a load."""
    try:
        m = params["model"]

        def prof(v: Any) -> Any:
            if isinstance(v, dict):
                return (np.asarray(v["s_nm"]), np.asarray(v["values"]))
            if isinstance(v, str):
                raise ValueError("callable profile")
            return float(v)

        model = RodModel(length_nm=m["length_nm"], A1=prof(m["A1_pN_nm2"]), A2=prof(m["A2_pN_nm2"]),
                         C=prof(m["C_pN_nm2"]), kappa1_0=prof(m["kappa1_0_per_nm"]),
                         kappa2_0=prof(m["kappa2_0_per_nm"]), omega_0=prof(m["omega_0_per_nm"]),
                         temperature_K=m["temperature_K"])
        b = params["bc"]
        start = ClampedEnd(b["start"]["r_nm"], b["start"]["q"])
        end = None if b["end"] is None else ClampedEnd(b["end"]["r_nm"], b["end"]["q"])
        meta = {k: v for k, v in params.items() if k not in ("model", "bc", "closed")}
        problem = RodProblem(model, BoundaryConditions(start, end), closed=bool(params.get("closed", False)),
                             meta=meta)
    except (KeyError, ValueError, TypeError):
        return None
    return problem

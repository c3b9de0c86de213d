"""The collocation solver of dnarod.bvp on a problem that is not a rod: the kernel interface is enough."""

from __future__ import annotations

import numpy as np

from dnarod.bvp import BVPResult, Discretisation, SolverOptions, solve
from dnarod.bvp.mesh import defect_estimate, hermite_points

K = 2.0


class Oscillator(Discretisation):
    """y1' = y2, y2' = -K^2 y1 with y1(0) = 0, y1(1) = 1: exact y1 = sin(K s) / sin(K)."""

    nstate, n_left = 2, 1
    load_rows = load_cols = slice(0, 0)
    has_load = False

    def __init__(self, s):
        self.s = np.asarray(s, dtype=float)
        self.h = np.diff(self.s)
        self.M = len(self.s)
        self.init_collocation()

    @staticmethod
    def rhs(Y):
        return np.stack([Y[1], -K**2 * Y[0]])

    def jac(self, m):
        return np.broadcast_to(np.array([[0.0, 1.0], [-K**2, 0.0]]), (m, 2, 2)).copy()

    def compute_stages(self, Y):
        F = self.rhs(Y)
        Ym = 0.5 * (Y[:, :-1] + Y[:, 1:]) + (self.h / 8.0) * (F[:, :-1] - F[:, 1:])
        return F, Ym, self.rhs(Ym), None

    def residual(self, Y):
        return self.collocation_residual(Y)

    def bc_residual(self, Y):
        return np.array([Y[0, 0]]), np.array([Y[0, -1] - 1.0])

    def bc_blocks(self):
        return np.array([[1.0, 0.0]]), np.array([[1.0, 0.0]])

    def local_jacobians(self, Y):
        return self.jac(self.M), self.jac(self.M - 1)

    def interval_blocks(self, Y, Ym):
        J, Jm = self.local_jacobians(Y)
        h = self.h[:, None, None]
        I = np.eye(2)
        A = -I - (h / 6) * J[:-1] - (h / 3) * Jm - (h**2 / 12) * (Jm @ J[:-1])
        B = I - (h / 6) * J[1:] - (h / 3) * Jm + (h**2 / 12) * (Jm @ J[1:])
        return A, B, J, Jm

    def local_factor(self, Y):
        return self.banded_factor(Y)

    def defect(self, Y, F, g):
        S, dS = hermite_points(Y, F, self.h)
        return defect_estimate(dS, self.rhs(np.concatenate(S, axis=1)), self.h)

    def metric_blocks(self, Y, Ym):
        raise NotImplementedError


class OscillatorProblem:
    def discretise(self, s, template=None):
        return Oscillator(s)


def test_generic_solver_meets_the_tolerance_and_leaves_a_warm_start():
    s = np.linspace(0.0, 1.0, 9)
    res = solve(OscillatorProblem(), s, np.zeros((2, 9)), SolverOptions(tol=1e-9, min_nodes=5))
    assert isinstance(res, BVPResult)
    exact = np.sin(K * res.mesh) / np.sin(K)
    assert np.abs(res.state[0] - exact).max() < 1e-8
    assert np.allclose(res.derivatives[0], res.state[1])
    assert res.diagnostics["max_error_estimate"] <= 1e-9
    # the warm start of a linear problem: the next solve from it converges at once with the stored LU
    again = solve(OscillatorProblem(), res.mesh, res.state, SolverOptions(tol=1e-9, min_nodes=5), res.warm_start)
    assert again.diagnostics["newton_iterations"] == 0
    assert res.warm_start.factor_for(res.discretisation.M) is not None
    assert np.abs(res.on_mesh(np.linspace(0, 1, 5))[0] - np.sin(K * np.linspace(0, 1, 5)) / np.sin(K)).max() < 1e-8

"""Options and the failure report of the boundary-value solver (all tolerances dimensionless)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dnarod import _validate as V

__all__ = ["ConvergenceError", "SolverOptions"]


class ConvergenceError(RuntimeError):
    """The solver did not converge. Attributes hold the diagnostics.

    Attributes
    ----------
    residual_history : list of float
        Max-norm of the collocation residual after each Newton iteration (dimensionless).
    mesh_nodes : int
        Nodes of the mesh on which it failed.
    last_step : float
        Max-norm of the last Newton correction.
    damping : list of float
        Damping factors used.
    """

    def __init__(self, message: str, *, residual_history: list[float] | None = None, mesh_nodes: int = 0,
                 last_step: float = float("nan"), damping: list[float] | None = None, **extra: Any) -> None:
        self.residual_history = list(residual_history or [])
        self.mesh_nodes = int(mesh_nodes)
        self.last_step = float(last_step)
        self.damping = list(damping or [])
        self.extra = extra
        hist = ", ".join(f"{r:.2e}" for r in self.residual_history[-8:])
        super().__init__(f"{message} [mesh nodes {self.mesh_nodes}; residual history (last 8): {hist}; "
                         f"last step {self.last_step:.2e}; damping {self.damping[-8:]}]")


@dataclass
class SolverOptions:
    """Options of the collocation solver (all tolerances dimensionless, e.g. lengths / L, loads in units of A).

    Parameters
    ----------
    tol : float
        Target local error per interval for mesh adaptation.
    newton_tol : float
        Newton stops when the residual max-norm is below this.
    max_newton : int
        Newton iterations per mesh.
    nodes : int
        Nodes of the initial mesh when the guess has none.
    min_nodes, max_nodes : int
        Bounds of the adapted mesh.
    max_remesh : int
        Adaptation cycles.
    adapt : bool
        If False, solve on the initial mesh only (used for convergence-order studies).
    coarsen_factor : float
        Coarsen when the mesh needed is smaller than this fraction of the current one.
    """

    tol: float = 1e-6
    newton_tol: float = 1e-10
    max_newton: int = 40
    nodes: int = 65
    min_nodes: int = 17
    max_nodes: int = 4000
    max_remesh: int = 8
    adapt: bool = True
    coarsen_factor: float = 0.5

    def __post_init__(self) -> None:
        V.positive("tol", self.tol)
        V.positive("newton_tol", self.newton_tol)
        V.integer("max_newton", self.max_newton, 1)
        V.integer("nodes", self.nodes, 3)
        V.integer("min_nodes", self.min_nodes, 3)
        V.integer("max_nodes", self.max_nodes, self.min_nodes)
        V.integer("max_remesh", self.max_remesh, 0)
        V.in_range("coarsen_factor", self.coarsen_factor, 0.0, 1.0)

    def updated(self, **changes: Any) -> "SolverOptions":
        """A copy with some fields changed (validated again)."""
        return SolverOptions(**{**self.__dict__, **changes})

"""Box-constrained QP back ends for the MPC: minimize 1/2 x^T H x + g^T x s.t. lb <= x <= ub.

The condensed MPC problem (:mod:`mpc_fmu.algorithm`) has only simple bounds (the force limits of
Eq. 4 on every blocked force), a dense positive definite H of a few dozen variables, and changes
a little from one cycle to the next. Each back end keeps its workspace between cycles and
warm-starts from the previous cycle's solution or active set.

``daqp`` (the default, see docs/mpc.md for the measured comparison)
    DAQP, a dual active-set solver for dense QPs; ``Model.update`` keeps the previous cycle's
    active set as the warm start. Exact (active-set) solutions. The QP is passed Jacobi-scaled
    (x = D y, D = diag(H)^-1/2: unit diagonal, bounds divided by D; the same minimizer and
    active set): the condensed Hessian of the force-actuated platform, open-loop unstable, has
    entries from ~0.1 to ~1e12 at an 80-step horizon, and unscaled DAQP then cycles to its
    iteration limit (docs/mpc.md, "Computational cost").
``osqp``
    OSQP (ADMM, sparse), warm-started from the previous primal/dual solution, with polishing.
``scipy``
    :func:`scipy.optimize.lsq_linear` (BVLS) on the equivalent bounded least-squares problem
    min |L^T x + L^-1 g|^2 with H = L L^T: a slow, independent reference for tests.

All back ends return a :class:`QpResult`; ``status`` uses the MPC's codes (:data:`QP_STATUS`).
osqp is imported only when selected (it is needed only for the comparison). proxsuite 0.8.0
(ProxQP dense) was tried too and crashed with SIGSEGV in its solve on this problem, on this
machine (docs/mpc.md), so it is not offered.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

__all__ = [
    "QP_STATUS",
    "SOLVED",
    "INFEASIBLE",
    "ITERATION_LIMIT",
    "SOLVER_ERROR",
    "MODEL_ERROR",
    "INVALID_SOLUTION",
    "QpResult",
    "QpSolver",
    "make_solver",
    "SOLVERS",
]

# qp_status codes of the MPC (also the FMU output qp_status)
SOLVED = 0
INFEASIBLE = 1
ITERATION_LIMIT = 2
SOLVER_ERROR = 3
MODEL_ERROR = 4
INVALID_SOLUTION = 5
QP_STATUS = {
    SOLVED: "solved",
    INFEASIBLE: "QP infeasible (the force limits contradict: f_min > f_max)",
    ITERATION_LIMIT: "iteration limit reached",
    SOLVER_ERROR: "solver failure (numerical or setup error)",
    MODEL_ERROR: "prediction model undefined at the measured state",
    INVALID_SOLUTION: "solver returned a non-finite or out-of-bounds solution",
}

# ASSUMPTION: iteration caps per cycle. An active-set solve of this problem (<= m Nc bounds that
# can switch) needs far fewer than 200 iterations (measured: at most 17 on the shipped robots, m = 4
# to 12, in docs/mpc.md's runs); 4000 ADMM iterations is OSQP's default.
DEFAULT_ITER_LIMIT = {"daqp": 200, "osqp": 4000, "scipy": 1000}


class QpResult(NamedTuple):
    """x: solution (n,); status: MPC code; iterations; raw: the back end's own status."""

    x: np.ndarray
    status: int
    iterations: int
    raw: str


class QpSolver(Protocol):
    """A warm-started solver of min 1/2 x^T H x + g^T x s.t. lb <= x <= ub."""

    name: str

    def solve(
        self, H: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> QpResult: ...  # pragma: no cover

    def reset(self) -> None: ...  # pragma: no cover


class DaqpSolver:
    """DAQP through its reusable ``Model``; the previous active set is the warm start."""

    name = "daqp"

    def __init__(self, n: int, iter_limit: int | None = None) -> None:
        import daqp

        self._daqp = daqp
        self.n = n
        self.iter_limit = DEFAULT_ITER_LIMIT["daqp"] if iter_limit is None else iter_limit
        self._A = np.zeros((0, n))
        self.reset()

    def reset(self) -> None:
        """Drop the workspace (and with it the warm start)."""
        self._model = None

    def solve(self, H: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> QpResult:
        """One QP; the first call (or the first after a failure) sets the workspace up."""
        if np.any(lb > ub):  # DAQP's update refuses such bounds without a solver status
            self._model = None
            return QpResult(np.full(self.n, np.nan), INFEASIBLE, 0, "lb > ub")
        diag = np.diag(H)
        if not np.all(diag > 0.0):
            self._model = None
            return QpResult(np.full(self.n, np.nan), SOLVER_ERROR, 0, "H diagonal not > 0")
        d = 1.0 / np.sqrt(diag)  # Jacobi scaling x = d y (module docstring)
        Hs, gs, lbs, ubs = H * np.outer(d, d), g * d, lb / d, ub / d
        if self._model is None:
            model = self._daqp.Model()
            flag, _ = model.setup(Hs, gs, self._A, ubs, lbs)
            if flag < 0:
                return QpResult(np.full(self.n, np.nan), SOLVER_ERROR, 0, f"setup {flag}")
            model.settings = {"iter_limit": self.iter_limit}
            self._model = model
        else:
            flag = self._model.update(H=Hs, f=gs, bupper=ubs, blower=lbs)
            if flag < 0:
                self._model = None
                return QpResult(np.full(self.n, np.nan), SOLVER_ERROR, 0, f"update {flag}")
        y, _, exitflag, info = self._model.solve()
        if exitflag > 0:
            status = SOLVED
        else:
            self._model = None  # start the next cycle from a clean workspace
            status = {-1: INFEASIBLE, -4: ITERATION_LIMIT}.get(exitflag, SOLVER_ERROR)
        x = np.asarray(y, dtype=float) * d
        return QpResult(x, status, int(info["iterations"]), str(exitflag))


class OsqpSolver:
    """OSQP with a dense upper-triangular P pattern whose values are updated in place each cycle.

    OSQP warm-starts from the previous primal and dual solution (``warm_starting``); solutions
    are polished (an active-set refinement) to reach the accuracy of the active-set solvers.
    """

    name = "osqp"

    def __init__(self, n: int, iter_limit: int | None = None, eps: float = 1e-7) -> None:
        import osqp
        from scipy import sparse

        self._osqp, self._sparse = osqp, sparse
        self.n = n
        self.iter_limit = DEFAULT_ITER_LIMIT["osqp"] if iter_limit is None else iter_limit
        self.eps = eps
        # CSC order of a full upper triangle: column j holds rows 0..j
        cols = np.concatenate([np.full(j + 1, j) for j in range(n)])
        rows = np.concatenate([np.arange(j + 1) for j in range(n)])
        self._rows, self._cols = rows, cols
        self._indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
        self.reset()

    def reset(self) -> None:
        """Drop the workspace (and with it the warm start)."""
        self._prob = None

    def solve(self, H: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> QpResult:
        """One QP: setup on the first call (or after a failure), value updates afterwards."""
        if np.any(lb > ub):  # OSQP rejects such data in update/setup without a status
            self._prob = None
            return QpResult(np.full(self.n, np.nan), INFEASIBLE, 0, "lb > ub")
        Px = H[self._rows, self._cols]
        if self._prob is None:
            P = self._sparse.csc_matrix((Px, self._rows, self._indptr), shape=(self.n, self.n))
            prob = self._osqp.OSQP()
            prob.setup(
                P,
                g,
                self._sparse.identity(self.n, format="csc"),
                lb,
                ub,
                verbose=False,
                eps_abs=self.eps,
                eps_rel=self.eps,
                polishing=True,
                warm_starting=True,
                max_iter=self.iter_limit,
            )
            self._prob = prob
        else:
            self._prob.update(Px=Px, q=g, l=lb, u=ub)
        res = self._prob.solve()
        st = self._osqp.SolverStatus
        val = res.info.status_val
        if val == st.OSQP_SOLVED:
            status = SOLVED
        elif val in (st.OSQP_PRIMAL_INFEASIBLE, st.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            status = INFEASIBLE
        elif val == st.OSQP_MAX_ITER_REACHED:
            status = ITERATION_LIMIT
        else:
            status = SOLVER_ERROR
        if status != SOLVED:
            self._prob = None
        return QpResult(np.asarray(res.x, dtype=float), status, int(res.info.iter), res.info.status)


class ScipySolver:
    """Reference: bounded least squares (BVLS) on the Cholesky factor of H. No warm start."""

    name = "scipy"

    def __init__(self, n: int, iter_limit: int | None = None) -> None:
        self.n = n
        self.iter_limit = DEFAULT_ITER_LIMIT["scipy"] if iter_limit is None else iter_limit

    def reset(self) -> None:
        """Nothing to reset."""

    def solve(self, H: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> QpResult:
        """1/2 x^T H x + g^T x = 1/2 |L^T x + L^-1 g|^2 + const, H = L L^T."""
        from scipy.optimize import lsq_linear

        if np.any(lb > ub):
            return QpResult(np.full(self.n, np.nan), INFEASIBLE, 0, "lb > ub")
        try:
            L = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            return QpResult(np.full(self.n, np.nan), SOLVER_ERROR, 0, "H not positive definite")
        b = -np.linalg.solve(L, g)
        res = lsq_linear(
            L.T, b, bounds=(lb, ub), method="bvls", tol=1e-14, max_iter=self.iter_limit
        )
        status = SOLVED if res.status > 0 else ITERATION_LIMIT if res.status == 0 else SOLVER_ERROR
        return QpResult(res.x, status, int(res.nit), str(res.status))


SOLVERS = {
    "daqp": DaqpSolver,
    "osqp": OsqpSolver,
    "scipy": ScipySolver,
}


def make_solver(name: str, n: int, iter_limit: int | None = None) -> QpSolver:
    """A solver back end by name (see the module docstring) for n variables."""
    try:
        cls = SOLVERS[name]
    except KeyError:
        raise ValueError(f"QP solver must be one of {sorted(SOLVERS)}, got {name!r}") from None
    return cls(n, iter_limit)

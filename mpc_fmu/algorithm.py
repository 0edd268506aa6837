r"""The MPC baseline of Section 4.2 (Santos et al., the paper's reference [20]).

Each cycle (sample time T, default 1 ms) solves one quadratic program over the cable forces:

    minimize   (1/N) sum_{k=1..N} |z_k - z_ref,k|^2_Q                       (pose/twist error)
             + w_df sum_{j=0..Nc-1} |U_j - U_{j-1}|^2                       (force variation)
             + (w_f / N) sum_{k=0..N-1} |u_k - f_ref 1|^2                   (|f^|, Eq. 9)
             + |t_N - t_ref,N|^2_Qterm                       (terminal twist: able to stop)
    subject to f_min <= U_j <= f_max   for every block j                    (Eq. 4, hard)

Prediction model: z = [x; t] (pose x = [r; Cardan angles], twist t = [v; omega], omega in K0),
the rigid-platform dynamics of Eq. 6 (:mod:`mpc_fmu.platform`: full inertia tensor, gyroscopic
terms, gravity, the structure matrix A^T at the measured pose and the cables' geometric
stiffness) linearized about the measured state z0 and the previous command u_{-1}, and
discretized exactly (zero-order hold) at T: dz_{k+1} = Ad dz_k + Bd du_k + cd, dz_0 = 0.

Move blocking: the N prediction steps are split into Nc blocks (``np.array_split``); the force
u_k is constant within a block, U_j is the value of block j and U_{-1} = u_{-1}. The decision
variables are the m Nc block values (m cables; condensed QP: the states are eliminated), so the
QP is small and dense with simple bounds only; it is always feasible when f_min <= f_max. Only the
first force U_0 is applied (receding horizon).

Reference: the controller only receives x_des at the current time. Over the horizon the
reference is extrapolated with the desired velocity and acceleration,
x_ref,k = x_des + k T xd_des + (k T)^2 / 2 xdd_des, v_ref,k = v_des + k T a_des (omega from the
Cardan rates), where xd_des and xdd_des are the caller's or, by :class:`ReferenceEstimator`,
the derivatives of the quadratic through the last three x_des samples. ASSUMPTION: without it
(a constant reference over the horizon) the MPC lags a 1 m/s motion by several millimetres,
which would not be a fair comparison with FCN, whose IK follows x_des without lag.

Cost scaling: the tracking and force-level terms are means over the horizon (1/N), so the
defaults keep their balance when the horizon changes; w_df is per force change.

Any robot (issue 20): the default weights are the Mini's carried over to the robot's control
authority (:meth:`MpcWeights.for_robot`; the Mini's own are unchanged bit for bit). A planar
robot (n = 3) is predicted with its z, a, b locked at 0 (the constrained inverse mass of
:func:`mpc_fmu.platform.constrained_inverse`); the cost weights only its DoFs' rows, and the
locked components of the poses and twists given to :meth:`MpcController.step` are not used.

Compiled kernels (:mod:`cdpr.jit`): :func:`prediction_kernel` (IK, linearization, zero-order
hold and condensing, :mod:`mpc_fmu.platform`) and :func:`qp_data_kernel` (the weighted
residuals, the linear term and the bounds) are the two compiled calls of a cycle; H and g are
two numpy BLAS products, and the QP is solved by the back end of :mod:`mpc_fmu.qp` (DAQP by
default) as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cdpr.forces import P_SCALE_PAPER, mean_force, reference_distribution, violation_p
from cdpr.jit import njit
from cdpr.kinematics import IK_OK, ik_error, inverse_kinematics, kinematics_arrays, uses_pulleys
from cdpr.pose import angular_velocity_into, rotation_matrix
from cdpr.robot import Robot, ipanema_mini

from .platform import (
    discretize,
    discretize_kernel,
    inverse_mass_matrix,
    linearize,
    linearize_kernel,
    platform_arrays,
)
from .qp import INVALID_SOLUTION, MODEL_ERROR, QP_STATUS, SOLVED, make_solver

__all__ = [
    "MpcWeights",
    "control_authority",
    "MpcController",
    "MpcOutput",
    "ReferenceEstimator",
    "DEFAULTS",
    "condense_kernel",
    "prediction_kernel",
    "qp_data_kernel",
]

NEEDS_EXPM, NON_FINITE = -1, -2
"""Statuses of :func:`prediction_kernel` besides the IK's: the series of
:func:`mpc_fmu.platform.discretize_kernel` did not converge (scipy's expm takes over), and a
non-finite prediction."""


@njit
def condense_kernel(
    Ad: np.ndarray,
    Bd: np.ndarray,
    cd: np.ndarray,
    ia: np.ndarray,
    ib: np.ndarray,
    du: np.ndarray,
    G: np.ndarray,
    psi: np.ndarray,
) -> None:
    """Condensed prediction (:meth:`MpcController.prediction`) from the discrete model, into
    G (N, 12, Nc m) and psi (N, 12).

    ia, ib: (N, Nc) index maps of the blocks into the cumulative sums C; du: (d, m) pending
    inputs minus u0. P[l] = Ad^l [Bd, cd] by repeated doubling, C[n] = sum_{l<n} P[l],
    Gamma[k, j] = C[ia] - C[ib]; psi_k = C[d + 1 + k] (last column) plus the pending inputs.
    """
    N, nz = psi.shape
    d, m = du.shape[0], Bd.shape[1]
    Nc = ia.shape[1]
    n_pred = N + d
    P = np.empty((n_pred, nz, m + 1))  # P[l] = Ad^l [Bd, cd]
    P[0, :, :m] = Bd
    P[0, :, m] = cd
    n, A_pow = 1, Ad.copy()
    while n < n_pred:
        c = min(n, n_pred - n)
        for i in range(c):
            P[n + i] = np.dot(A_pow, P[i])
        n += c
        if n < n_pred:
            A_pow = np.dot(A_pow, A_pow)
    C = np.zeros((n_pred + 1, nz, m + 1))
    for i in range(n_pred):
        for r in range(nz):
            for c in range(m + 1):
                C[i + 1, r, c] = C[i, r, c] + P[i, r, c]
    for k in range(N):
        for j in range(Nc):
            Ca, Cb = C[ia[k, j]], C[ib[k, j]]
            for r in range(nz):
                for i in range(m):
                    G[k, r, j * m + i] = Ca[r, i] - Cb[r, i]
        for r in range(nz):
            psi[k, r] = C[d + 1 + k, r, m]
    if d > 0 and np.any(du != 0.0):
        # z_k += sum_{l < min(k, d)} Ad^(k-1-l) Bd (u_l - u0) for the commanded inputs
        for ll in range(d):
            for k in range(N):
                Pk = P[d - ll + k]
                for r in range(nz):
                    acc = 0.0
                    for i in range(m):
                        acc += Pk[r, i] * du[ll, i]
                    psi[k, r] += acc


@njit
def prediction_kernel(
    plat: np.ndarray,
    geo: np.ndarray,
    pulley: bool,
    x: np.ndarray,
    xd: np.ndarray,
    u0: np.ndarray,
    T: float,
    ia: np.ndarray,
    ib: np.ndarray,
    du: np.ndarray,
    G: np.ndarray,
    psi: np.ndarray,
) -> int:
    """One cycle's prediction model: IK at x, :func:`~mpc_fmu.platform.linearize_kernel` about
    (x, xd, u0), :func:`~mpc_fmu.platform.discretize_kernel` at T, :func:`condense_kernel`.

    Returns IK_OK, an IK status, :data:`NEEDS_EXPM` or :data:`NON_FINITE`.
    """
    m = geo.shape[1]
    l, AT, RbT, wrap = np.empty(m), np.empty((6, m)), np.empty((3, m)), np.empty(m)
    Ac, Bc, F0 = np.empty((12, 12)), np.empty((12, m)), np.empty(12)
    status = linearize_kernel(plat, geo, pulley, x, xd, u0, False, l, AT, RbT, wrap, Ac, Bc, F0)
    if status != IK_OK:
        return status
    Ad, Bd, cd = np.empty((12, 12)), np.empty((12, m)), np.empty(12)
    if not discretize_kernel(Ac, Bc, F0, T, Ad, Bd, cd):
        return NEEDS_EXPM
    condense_kernel(Ad, Bd, cd, ia, ib, du, G, psi)
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(psi))):
        return NON_FINITE
    return IK_OK


@njit
def qp_data_kernel(
    G: np.ndarray,
    psi: np.ndarray,
    z0: np.ndarray,
    x_des: np.ndarray,
    xd_des: np.ndarray,
    xdd_des: np.ndarray,
    k_T: np.ndarray,
    rows: np.ndarray,
    sq: np.ndarray,
    sq_term: np.ndarray,
    level_weight: np.ndarray,
    u0: np.ndarray,
    f_ref: float,
    f_min: float,
    f_max: float,
    Gw: np.ndarray,
    e0: np.ndarray,
    g_level: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
) -> None:
    """The data of the condensed QP of the module docstring (n_var = Nc m), into arrays.

    Gw, e0: the weighted residuals e = sqrt(Q / N) (z0 + psi_k - z_ref,k) and their Jacobian
    over the weighted components ``rows`` (weights ``sq``) and the terminal twist rows (weights
    ``sq_term``; empty: no terminal cost), with the reference z_ref,k extrapolated from x_des
    by xd_des and xdd_des at the times k_T; g_level = level_weight (u0 - f_ref) per block;
    lb = f_min - u0, ub = f_max - u0 per block. The caller forms H = Gw^T Gw + H0 and
    g = Gw^T e0 + g_level with numpy's BLAS (a second, multi-threaded BLAS inside the kernel
    fought numpy's for the two cores: 40x slower at the 80-step horizon).
    """
    N, nz, n_var = G.shape
    nr, nt, m = rows.shape[0], sq_term.shape[0], u0.shape[0]
    E = np.empty((3, 3))
    angular_velocity_into(x_des[3:], E)
    ref = np.empty(nz)
    rate = np.empty(6)
    for k in range(N):
        t = k_T[k]
        for i in range(6):
            ref[i] = x_des[i] + t * xd_des[i] + (0.5 * t * t) * xdd_des[i]
            rate[i] = xd_des[i] + t * xdd_des[i]
        for i in range(3):
            ref[6 + i] = rate[i]
            ref[9 + i] = rate[3] * E[i, 0] + rate[4] * E[i, 1] + rate[5] * E[i, 2]
        for r in range(nr):
            row, idx = rows[r], k * nr + r
            w = sq[idx]
            e0[idx] = (z0[row] + psi[k, row] - ref[row]) * w
            for j in range(n_var):
                Gw[idx, j] = G[k, row, j] * w
    if nt > 0:
        t = k_T[N - 1]
        for i in range(6):
            rate[i] = xd_des[i] + t * xdd_des[i]
        for i in range(6):
            t_ref = (
                rate[i]
                if i < 3
                else (E[i - 3, 0] * rate[3] + E[i - 3, 1] * rate[4] + E[i - 3, 2] * rate[5])
            )
            idx = N * nr + i
            e0[idx] = sq_term[i] * (z0[6 + i] + psi[N - 1, 6 + i] - t_ref)
            for j in range(n_var):
                Gw[idx, j] = sq_term[i] * G[N - 1, 6 + i, j]
    for b in range(n_var // m):
        for i in range(m):
            j = b * m + i
            g_level[j] = level_weight[j] * (u0[i] - f_ref)
            lb[j] = f_min - u0[i]
            ub[j] = f_max - u0[i]


@dataclass(frozen=True)
class MpcWeights:
    """Cost weights of the QP (module docstring). All are ASSUMPTIONS (the paper gives none),
    tuned for the IPAnema Mini (other robots: :meth:`for_robot`) on the rigid-platform
    simulation of tests/mpc_fmu so that the paper's 1 m/s motions
    at 27 m/s^2 are tracked to well under 1 mm inside the wrench-feasible workspace while the
    forces stay close to f_ref:

    q_pos (1/m^2): 1 mm of position error costs 10 per step, as much as |f^| = 3.2 N (1.1 N
        on each of 8 cables, w_f = 1): the pose comes first, as in Santos et al.
    q_rot (1/rad^2): the same for 1 mrad, which moves the distal anchors by ~0.1 mm.
    q_vel (s^2/m^2), q_angvel (s^2/rad^2): velocity errors, weighted as the position error that
        they produce in 30 ms (damping of the predicted motion; lower values overshoot more at
        the border of the wrench-feasible workspace, higher ones slow the settling).
    w_f (1/N^2): the |f - f_ref 1| term (Eq. 9's f^, the paper's fair variant). Like any input
        cost it leaves a small static pose offset where holding the platform needs forces away
        from f_ref (about 0.01 mm at r2 on the rigid platform).
    w_df (1/N^2): force changes between blocks (smoothness; 1 N of change costs as much as
        0.3 N of f^ held over the horizon).
    q_term_vel (s^2/m^2), q_term_angvel (s^2/rad^2): the twist at the end of the horizon
        against the reference's (zero at rest): every plan must end able to stop. Without it
        the 20 ms horizon is greedy outside the wrench-feasible workspace and the platform
        swings about the border (r3: 24 to 72 mm); 3e5 (1 mm/s like 0.17 mm) settles it
        (docs/mpc.md, "Settling outside the workspace").
    """

    q_pos: float = 1.0e7
    q_rot: float = 1.0e7
    q_vel: float = 1.0e4
    q_angvel: float = 1.0e4
    w_f: float = 1.0
    w_df: float = 0.1
    q_term_vel: float = 3.0e5
    q_term_angvel: float = 3.0e5

    def for_robot(self, robot: Robot) -> MpcWeights:
        r"""These weights (tuned on the IPAnema Mini) carried over to ``robot``.

        Why the weights must change with the robot: the closed loop of the QP trades the
        tracking terms, q |dz|^2 with dz ~ B du (T N)^2 / 2 over the horizon, against the force
        terms w |du|^2, where B = M^-1 A^T maps forces to accelerations (Eq. 6). The cheapest
        force change that gives an acceleration a costs w_f a^T (B B^T)^-1 a, so the same q and
        w on a robot with a heavier platform (or fewer, or shorter-armed cables) buy less
        acceleration per unit of cost: its loop is slower and the static pose offset that the
        force-level term leaves (the class docstring) grows with (B B^T)^-1. On the 10 kg
        IPAnema 2 (40 times the Mini's mass) the Mini's weights hold the platform 77 mm off the
        target; scaled, 0.03 mm (docs/mpc.md, "Other robots").

        The scaling: Q' B' B'^T = Q B B^T on average over each block of DoFs, i.e. every
        translational weight (q_pos, q_vel, q_term_vel) is multiplied by
        s_t = c_t(Mini) / c_t(robot) and every rotational one (q_rot, q_angvel,
        q_term_angvel) by s_r = c_r(Mini) / c_r(robot), with c_t, c_r of
        :func:`control_authority` (the mean squared acceleration per N of cable force at the
        home pose, per translational and rotational DoF of the robot). The force weights w_f
        and w_df stay (they set the nullspace distribution, which the tracking terms do not
        see). With the same sample time and horizon the predicted closed loop then has about
        the Mini's accelerations, so its tracking errors (m, rad) on a motion of the same
        accelerations are about the Mini's. For the Mini s_t = s_r = 1.0 exactly (the same
        numbers divided by themselves) and the weights are these, bit for bit.

        Parameters
        ----------
        robot : the robot the MPC controls (spatial or planar).

        Returns
        -------
        MpcWeights with the state weights scaled (the force weights unchanged).
        """
        c_t0, c_r0 = control_authority(ipanema_mini())
        c_t, c_r = control_authority(robot)
        s_t, s_r = c_t0 / c_t, c_r0 / c_r
        return MpcWeights(
            q_pos=self.q_pos * s_t,
            q_rot=self.q_rot * s_r,
            q_vel=self.q_vel * s_t,
            q_angvel=self.q_angvel * s_r,
            w_f=self.w_f,
            w_df=self.w_df,
            q_term_vel=self.q_term_vel * s_t,
            q_term_angvel=self.q_term_angvel * s_r,
        )


def control_authority(robot: Robot) -> tuple[float, float]:
    r"""Mean squared acceleration per newton of cable force at the robot's home pose, per DoF:
    (c_t, c_r) = (sum_{i in t} |B_i|^2 / |t|, sum_{i in r} |B_i|^2 / |r|), B = M^-1 A^T (Eq. 6;
    the constrained inverse of :func:`mpc_fmu.platform.constrained_inverse` for a planar robot),
    B_i its row i, t and r the robot's translational and rotational DoFs in :attr:`Robot.dof_index`
    (x, y, z and a, b, c spatial; x, y and c planar). A^T of the point model (Eq. 2; the pulleys
    change it by the pulley radius over the cable length, a scale estimate does not need it).

    Parameters
    ----------
    robot : a spatial or planar robot.

    Returns
    -------
    (c_t, c_r): (m/s^2 / N)^2 and (rad/s^2 / N)^2.

    Raises
    ------
    ValueError
        c_t or c_r is not a positive finite number (A^T without rank in a block at home).
    """
    x = robot.spatial_pose(robot.home)
    AT = inverse_kinematics(robot, x, "point").AT
    B = inverse_mass_matrix(robot, rotation_matrix(x[3:])) @ AT
    t = [i for i in robot.dof_index if i < 3]
    r = [i for i in robot.dof_index if i >= 3]
    c_t, c_r = float(np.sum(B[t] ** 2) / len(t)), float(np.sum(B[r] ** 2) / len(r))
    if not (c_t > 0.0 and c_r > 0.0 and math.isfinite(c_t) and math.isfinite(c_r)):
        raise ValueError(
            f"robot {robot.name!r}: the cables cannot accelerate the platform at its home pose "
            f"(mean squared acceleration per N: translation {c_t}, rotation {c_r})"
        )
    return c_t, c_r


# ASSUMPTION: 20 steps of 1 ms = 20 ms prediction, in 4 blocks of 5 ms (32 decision variables):
# longer than the predicted closed loop's settling time on the paper's motions (the error peaks
# 0.4 mm at 27 m/s^2 on r0 -> r2 and settles within about 10 ms), short enough that the cycle
# stays cheap. docs/mpc.md reports tracking and cost for other horizons.
DEFAULTS = {"horizon": 20, "blocks": 4, "sample_time": 1.0e-3, "solver": "daqp", "input_delay": 0}


class MpcOutput(NamedTuple):
    """One cycle: command (N), diagnostics (p of the measured forces, Eq. 12; f_mean of the
    measured forces, Eq. 20, N), QP iterations and status (:data:`mpc_fmu.qp.QP_STATUS`)."""

    f_cmd: np.ndarray
    p: float
    f_mean: float
    iterations: int
    status: int
    message: str


class ReferenceEstimator:
    """Desired velocity and acceleration from the samples of x_des (quadratic through the last
    three samples, evaluated at the newest): xd = (3 x_k - 4 x_{k-1} + x_{k-2}) / (2 dt),
    xdd = (x_k - 2 x_{k-1} + x_{k-2}) / dt^2; with fewer samples, first differences and zero."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the history."""
        self.history: list[np.ndarray] = []

    def update(self, x_des: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Add a sample taken dt (s) after the previous one; return (xd_des, xdd_des)."""
        self.history = [*self.history[-2:], np.array(x_des, dtype=float)]
        h = self.history
        if len(h) == 1:
            return np.zeros(6), np.zeros(6)
        if len(h) == 2:
            return (h[1] - h[0]) / dt, np.zeros(6)
        return (3.0 * h[2] - 4.0 * h[1] + h[0]) / (2.0 * dt), (h[2] - 2.0 * h[1] + h[0]) / dt**2


class MpcController:
    """The MPC of the module docstring for one robot; holds the state between cycles.

    ``step(x_des, x, xd, f)`` takes the desired pose, the measured pose and twist [v; omega]
    (m, rad, m/s, rad/s) and the measured forces f (N) and returns the force command. If the QP
    or the model fails, the command is the last feasible one and ``status`` is non-zero.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        horizon: int = DEFAULTS["horizon"],
        blocks: int = DEFAULTS["blocks"],
        sample_time: float = DEFAULTS["sample_time"],
        weights: MpcWeights | None = None,
        f_ref: float | None = None,
        f_min: float | None = None,
        f_max: float | None = None,
        p_scale: float = P_SCALE_PAPER,
        kinematics: str = "pulley",
        solver: str = DEFAULTS["solver"],
        iter_limit: int | None = None,
        input_delay: int = DEFAULTS["input_delay"],
    ) -> None:
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1 step, got {horizon}")
        if not 1 <= int(blocks) <= int(horizon):
            raise ValueError(f"blocks must be in [1, horizon = {horizon}], got {blocks}")
        if not (math.isfinite(sample_time) and sample_time > 0.0):
            raise ValueError(f"sample_time must be > 0, got {sample_time}")
        if int(input_delay) < 0:
            raise ValueError(f"input_delay must be >= 0 cycles, got {input_delay}")
        self.robot = robot
        self.N, self.Nc, self.T = int(horizon), int(blocks), float(sample_time)
        self.delay = d = int(input_delay)
        self.weights = MpcWeights().for_robot(robot) if weights is None else weights
        w = self.weights
        for name in (
            "q_pos",
            "q_rot",
            "q_vel",
            "q_angvel",
            "w_f",
            "w_df",
            "q_term_vel",
            "q_term_angvel",
        ):
            if not getattr(w, name) >= 0.0:
                raise ValueError(f"weight {name} must be >= 0, got {getattr(w, name)}")
        if w.w_f + w.w_df <= 0.0:
            raise ValueError("need w_f > 0 or w_df > 0 (else the QP Hessian can be singular)")
        self.f_ref = robot.f_ref if f_ref is None else float(f_ref)
        self.f_min = robot.f_min if f_min is None else float(f_min)
        self.f_max = robot.f_max if f_max is None else float(f_max)
        if not self.f_min < self.f_max:
            raise ValueError(f"need f_min < f_max, got f_min={self.f_min}, f_max={self.f_max}")
        self.p_scale = float(p_scale)
        self.kinematics = kinematics
        m = self.m = robot.m
        N, Nc = self.N, self.Nc
        self.n_var = m * Nc
        self.solver = make_solver(solver, self.n_var, iter_limit)

        # --- structure fixed at construction: blocking, index maps, constant cost parts ---
        # inputs u_0 .. u_{d-1} are already commanded (the delay); the blocks cover u_d ..
        # u_{N+d-1} and the cost weights the states z_{d+1} .. z_{N+d} that they move
        steps = np.array_split(np.arange(d, N + d), Nc)
        start = np.array([s[0] for s in steps])
        stop = np.array([s[-1] + 1 for s in steps])
        self.block_len = stop - start
        k = np.arange(d + 1, N + d + 1)[:, None]
        # Gamma[k, j] = C[k - s_j] - C[k - min(e_j, k)], C[n] = sum_{l<n} Ad^l Bd (module doc)
        self._ia = np.clip(k - start[None, :], 0, None)
        self._ib = np.clip(k - np.minimum(stop[None, :], k), 0, None)
        q = np.array([w.q_pos] * 3 + [w.q_rot] * 3 + [w.q_vel] * 3 + [w.q_angvel] * 3)
        # weighted state components: the robot's DoFs (a planar robot's z, a, b and their rates
        # are locked at 0: the model cannot move them, platform.constrained_inverse)
        self._dof = np.array(robot.dof_index)
        free = np.zeros(12, dtype=bool)
        free[self._dof] = free[6 + self._dof] = True
        self._rows = np.flatnonzero((q > 0.0) & free)
        self._sq = np.tile(np.sqrt(q[self._rows] / N), N)
        # constant Hessian part: force variation (D^T D) and force level (S^T S)
        D = np.eye(Nc) - np.eye(Nc, k=-1)
        H0 = w.w_df * (D.T @ D) + (w.w_f / N) * np.diag(self.block_len.astype(float))
        self._H0 = np.kron(H0, np.eye(m))
        self._level_weight = np.repeat((w.w_f / N) * self.block_len, m)
        self._k_T = self.T * np.arange(d + 1, N + d + 1)
        self._sq_term = np.sqrt(np.array([w.q_term_vel] * 3 + [w.q_term_angvel] * 3))
        self._sq_term[~free[6:]] = 0.0
        self._terminal = bool(np.any(self._sq_term > 0.0))
        # the kernels' arrays: robot data, int64 index maps, weights (empty: no terminal rows)
        self._plat, self._geo = platform_arrays(robot), kinematics_arrays(robot)
        self._pulley = uses_pulleys(robot, kinematics)
        self._ia = np.ascontiguousarray(self._ia, dtype=np.int64)
        self._ib = np.ascontiguousarray(self._ib, dtype=np.int64)
        self._rows = np.ascontiguousarray(self._rows, dtype=np.int64)
        self._sq_term_rows = self._sq_term if self._terminal else np.zeros(0)
        self._n_res = N * self._rows.size + self._sq_term_rows.size
        self._no_du = np.zeros((0, m))
        self.reset()

    def reset(self) -> None:
        """Start of a run: no previous command, cold solver."""
        self.f_prev: np.ndarray | None = None  # last applied (feasible) command
        self._pending: list[np.ndarray] = []  # the last d commands, oldest first
        self.solver.reset()

    def _predict(
        self, x: np.ndarray, xd: np.ndarray, u0: np.ndarray, pending: list[np.ndarray] | None
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """(G, psi, status) of :func:`prediction_kernel`, with scipy's expm if it asks for it."""
        N, d = self.N, self.delay
        x, xd, u0 = (np.ascontiguousarray(v, dtype=np.float64) for v in (x, xd, u0))
        if x.shape != (6,) or xd.shape != (6,) or u0.shape != (self.m,):
            raise ValueError(
                f"need x, xd of shape (6,) and u0 of ({self.m},), got {x.shape}, {xd.shape}, "
                f"{u0.shape}"
            )
        if pending is not None and d > 0:
            du = np.asarray(pending, dtype=np.float64) - u0  # (d, m)
        else:
            du = self._no_du
        G, psi = np.empty((N, 12, self.n_var)), np.empty((N, 12))
        status = prediction_kernel(
            self._plat, self._geo, self._pulley, x, xd, u0, self.T, self._ia, self._ib, du, G, psi
        )
        if status == NEEDS_EXPM:
            Ad, Bd, cd = discretize(linearize(self.robot, x, xd, u0, self.kinematics), self.T)
            condense_kernel(Ad, Bd, cd, self._ia, self._ib, du, G, psi)
            finite = np.isfinite(G).all() and np.isfinite(psi).all()
            status = IK_OK if finite else NON_FINITE
        return G, psi, status

    def prediction(
        self, x: np.ndarray, xd: np.ndarray, u0: np.ndarray, pending: list[np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Condensed prediction about (x, xd, u0): (Gamma, psi) with
        z_k - z0 = psi_k + Gamma_k dU for k = d+1..N+d, dU the block forces minus u0.

        pending: the d inputs already commanded, applied during the first d steps (oldest
        first; default u0 for all). Gamma: (N, 12, m Nc); psi: (N, 12). Powers Ad^l [Bd, cd]
        by repeated doubling (:func:`condense_kernel`).
        """
        G, psi, status = self._predict(x, xd, u0, pending)
        if status not in (IK_OK, NON_FINITE):
            raise ik_error(status)
        return G, psi

    def step(
        self,
        x_des: np.ndarray,
        x: np.ndarray,
        xd: np.ndarray,
        f: np.ndarray,
        xd_des: np.ndarray | None = None,
        xdd_des: np.ndarray | None = None,
    ) -> MpcOutput:
        """One cycle (module docstring); see the class docstring for the arguments."""
        m = self.m
        p = violation_p(f, self.f_min, self.f_max, self.p_scale)
        f_mean = mean_force(f)
        if self.f_prev is None:
            # ASSUMPTION: the first cycle starts from the measured forces, clipped to the limits
            self.f_prev = np.clip(np.asarray(f, dtype=float), self.f_min, self.f_max)
        u0 = self.f_prev
        d = self.delay
        if len(self._pending) != d:
            self._pending = [u0.copy() for _ in range(d)]
        zero = np.zeros(6)
        xd_des = zero if xd_des is None else np.ascontiguousarray(xd_des, dtype=np.float64)
        xdd_des = zero if xdd_des is None else np.ascontiguousarray(xdd_des, dtype=np.float64)
        if self.robot.motion != "spatial":
            # the locked coordinates (a planar robot's z, a, b) are held by the constraint: only
            # the DoF components of the poses and twists enter the model and the cost
            x, xd, x_des, xd_des, xdd_des = (
                self._locked_zero(v) for v in (x, xd, x_des, xd_des, xdd_des)
            )
        try:
            G, psi, status = self._predict(x, xd, u0, self._pending)
            if status == NON_FINITE:
                raise ValueError("non-finite prediction model")
            if status != IK_OK:
                raise ik_error(status)
        except (ValueError, np.linalg.LinAlgError) as exc:
            msg = f"{QP_STATUS[MODEL_ERROR]}: {exc}; holding the last feasible command"
            self._hold(u0)
            return MpcOutput(u0.copy(), p, f_mean, 0, MODEL_ERROR, msg)
        n_var, n_res = self.n_var, self._n_res
        Gw, e0 = np.empty((n_res, n_var)), np.empty(n_res)
        g_level, lb, ub = np.empty(n_var), np.empty(n_var), np.empty(n_var)
        qp_data_kernel(
            G,
            psi,
            np.concatenate([x, xd]).astype(np.float64, copy=False),
            np.ascontiguousarray(x_des, dtype=np.float64),
            xd_des,
            xdd_des,
            self._k_T,
            self._rows,
            self._sq,
            self._sq_term_rows,
            self._level_weight,
            u0,
            float(self.f_ref),
            float(self.f_min),
            float(self.f_max),
            Gw,
            e0,
            g_level,
            lb,
            ub,
        )
        H = Gw.T @ Gw + self._H0
        g = Gw.T @ e0 + g_level
        res = self.solver.solve(H, g, lb, ub)
        status = res.status
        if status == SOLVED:
            dU0 = res.x[:m]
            f_cmd = u0 + dU0
            tol = 1e-6 * max(1.0, abs(self.f_max))
            if (
                not np.isfinite(f_cmd).all()
                or np.any(f_cmd < self.f_min - tol)
                or np.any(f_cmd > self.f_max + tol)
            ):
                status = INVALID_SOLUTION
            else:
                # remove the solver's tolerance-level excursions: never command beyond Eq. 4
                f_cmd = np.clip(f_cmd, self.f_min, self.f_max)
        if status != SOLVED:
            msg = (
                f"{QP_STATUS[status]} ({self.solver.name} status {res.raw}, "
                f"{res.iterations} iterations); holding the last feasible command"
            )
            self._hold(u0)
            return MpcOutput(u0.copy(), p, f_mean, res.iterations, status, msg)
        self.f_prev = f_cmd
        self._hold(f_cmd)
        return MpcOutput(f_cmd.copy(), p, f_mean, res.iterations, SOLVED, "")

    def _locked_zero(self, v: np.ndarray) -> np.ndarray:
        """A spatial pose or twist (6,) with the robot's locked coordinates set to 0."""
        out = np.zeros(6)
        out[self._dof] = np.asarray(v, dtype=np.float64)[self._dof]
        return out

    def _hold(self, f_cmd: np.ndarray) -> None:
        """Record the command of this cycle among the d pending ones."""
        if self.delay:
            self._pending = [*self._pending[1:], np.array(f_cmd, dtype=float)]

    def get_state(self) -> tuple:
        """What the controller carries between cycles (the solver warm start aside): the last
        feasible command and the commands still pending in the input delay."""
        f_prev = None if self.f_prev is None else self.f_prev.copy()
        return (f_prev, [u.copy() for u in self._pending])

    def set_state(self, state: tuple) -> None:
        """Restore :meth:`get_state`; the solver restarts cold (same optimum, more iterations)."""
        f_prev, pending = state
        self.f_prev = None if f_prev is None else np.array(f_prev, dtype=float)
        self._pending = [np.array(u, dtype=float) for u in pending]
        self.solver.reset()


def static_reference_forces(
    robot: Robot, x: np.ndarray, f_ref: float, kinematics: str = "pulley"
) -> np.ndarray:
    """f* = f_ref 1 + A^T+ (-g - A^T f_ref 1): the force distribution nearest f_ref 1 that holds
    the platform at pose x (Eqs. 3, 5, 9), ignoring the force limits.

    Parameters
    ----------
    robot : the robot; a planar one balances only the DoF rows of A^T and g
        (:meth:`cdpr.Robot.dof_rows`: the plane takes the others).
    x : (6,) spatial pose (m, rad).
    f_ref : force level, N.
    kinematics : "point" or "pulley".

    Returns
    -------
    (m,) forces, N.
    """
    kin = inverse_kinematics(robot, x, kinematics)
    g = robot.gravity_wrench(rotation_matrix(np.asarray(x)[3:]))
    return reference_distribution(robot.dof_rows(kin.AT), robot.dof_rows(g), f_ref)

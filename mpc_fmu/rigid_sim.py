"""A small closed-loop simulation for the MPC: the rigid platform of Eq. 6 driven by the force
command (force actuation, no cable elasticity, no drive dynamics), for tests and tuning.

Each controller cycle (T) the MPC gets x_des(t), the platform's pose and twist and the applied
forces of the previous cycle; its command is held for T while the platform is integrated with
``substeps`` RK4 steps (:func:`mpc_fmu.platform.rk4_step`). Not bundled into the FMU.

A planar robot (n = 3) is simulated with its z, a and b locked at 0 (the constrained dynamics of
:func:`mpc_fmu.platform.constrained_inverse`); poses stay spatial (6,).

:func:`followable_acceleration` gives a robot's motions an acceleration its forces can follow
(docs/mpc.md, "Other robots", runs the shipped robots with it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cdpr.forces import followable_acceleration as cdpr_followable_acceleration
from cdpr.robot import Robot

from .algorithm import MpcController, ReferenceEstimator
from .platform import rk4_step

__all__ = ["SimResult", "simulate", "followable_acceleration"]

A_MAX_PAPER = 27.0
"""m/s^2: the acceleration of the paper's trajectories (Section 4.4)."""


@dataclass
class SimResult:
    """Time series, one row per controller cycle (the state at the start of the cycle)."""

    t: np.ndarray  # (K,) s
    x: np.ndarray  # (K, 6) pose
    x_des: np.ndarray  # (K, 6)
    f_cmd: np.ndarray  # (K, m) N
    status: np.ndarray  # (K,) qp_status
    iterations: np.ndarray  # (K,)
    p: np.ndarray  # (K,)

    @property
    def position_error(self) -> np.ndarray:
        """|r - r_des| per cycle, m."""
        return np.linalg.norm(self.x[:, :3] - self.x_des[:, :3], axis=1)


def simulate(
    ctrl: MpcController,
    x_des_of_t: Callable[[float], np.ndarray],
    duration: float,
    x0: np.ndarray | None = None,
    substeps: int = 1,
    delay: int = 1,
) -> SimResult:
    """Run the closed loop for ``duration`` s from rest at x0 (default x_des(0)).

    delay: cycles between the state a command is computed from and the cycle it is applied in;
    1 (default) is the Jacobi co-simulation loop of sims/cosim/systems/CdprMpc.ssd (the command
    computed at t_k from the state at t_k acts during [t_k+1, t_k+2]), 0 an ideal loop.
    """
    robot, T = ctrl.robot, ctrl.T
    n = int(round(duration / T))
    x0 = np.asarray(x_des_of_t(0.0) if x0 is None else x0, dtype=float)
    z = np.concatenate([x0, np.zeros(6)])
    f = np.full(robot.m, ctrl.f_ref)
    est = ReferenceEstimator()
    queue = [f.copy() for _ in range(int(delay))]
    out = {k: [] for k in ("t", "x", "x_des", "f_cmd", "status", "iterations", "p")}
    for i in range(n):
        t = i * T
        xdes = np.asarray(x_des_of_t(t), dtype=float)
        xd_des, xdd_des = est.update(xdes, T)
        res = ctrl.step(xdes, z[:6], z[6:], f, xd_des, xdd_des)
        queue.append(res.f_cmd)
        f = queue.pop(0)  # applied during this cycle
        for k, v in (
            ("t", t),
            ("x", z[:6].copy()),
            ("x_des", xdes),
            ("f_cmd", res.f_cmd.copy()),
            ("status", res.status),
            ("iterations", res.iterations),
            ("p", res.p),
        ):
            out[k].append(v)
        h = T / substeps
        for _ in range(substeps):
            z = rk4_step(robot, z, f, h, ctrl.kinematics)
    return SimResult(**{k: np.array(v) for k, v in out.items()})


def followable_acceleration(robot: Robot, d: np.ndarray, a_cap: float = A_MAX_PAPER) -> float:
    """The acceleration along the unit direction d that half the robot's force slack at home
    allows, at most ``a_cap`` (default the paper's): :func:`cdpr.check.followable_acceleration`
    (a motion that asks more saturates the forces whatever the controller: the KNTU robot's
    5 kg on 4 cables of at most 60 N at the paper's 27 m/s^2).

    Parameters
    ----------
    robot : spatial or planar robot.
    d : (6,) unit direction in [x, y, z, a, b, c] (translations in m, rotations in rad).
    a_cap : upper bound, m/s^2.

    Returns
    -------
    Acceleration, m/s^2.
    """
    return cdpr_followable_acceleration(robot, d, a_cap)

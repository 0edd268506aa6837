"""Inverse and forward kinematics of a CDPR: cable lengths, directions and the structure matrix.

Two cable models (``model``):

``"point"``
    Straight cables between point anchors a_i and b_i (Eq. 1).
``"pulley"``
    The cable runs into a pulley of radius r_p along the pulley's swivel axis e_w through a_i,
    wraps around it by the angle phi_i and leaves tangentially towards b_i (the pulley model of
    the paper's reference [39], Section 3.1). The pulley turns about e_w so that its plane
    contains b_i. In that plane, with e_u the unit direction from the axis towards b_i and the
    pulley centre at c_i = a_i + r_p e_u, w = (r + R b_i) - c_i has components
    (w_u, w_w) and length rho; then

        phi_i = atan2(w_u, w_w) + asin(r_p / rho),   l_i = r_p phi_i + sqrt(rho^2 - r_p^2).

    As r_p -> 0 this is the point model.

Sign convention: u_i points from the platform towards the (tangent point of the) anchor, so a
positive cable force f_i pulls the platform along u_i and the wrench of the cables is A^T f
(Eqs. 2, 3). Cable lengths change as dl/dt = -A [v; omega] (v the platform velocity, omega its
angular velocity, both in K0): A^T is the negative transpose of the length Jacobian. With the
pulley model this still holds exactly, since the wrapped arc and the pulley's swivel change the
length only at second order (the tangent point moves along the cable).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .pose import angular_velocity_matrix, rotation_matrix
from .robot import Robot

__all__ = [
    "Kinematics",
    "inverse_kinematics",
    "structure_matrix",
    "length_jacobian",
    "forward_kinematics",
    "exit_points",
    "check_model",
    "KINEMATIC_MODELS",
]

KINEMATIC_MODELS = ("point", "pulley")


@dataclass
class Kinematics:
    """Result of the inverse kinematics at one pose.

    l : (m,) cable lengths, m (for the pulley model including the wrapped arc).
    u : (m, 3) unit cable directions from the platform towards the anchor (Eq. 1).
    Rb : (m, 3) distal anchors in K0 relative to r, R b_i, m.
    AT : (6, m) structure matrix A^T (Eq. 2).
    wrap : (m,) wrap angle phi_i on the pulley, rad (zeros for the point model).
    """

    l: np.ndarray
    u: np.ndarray
    Rb: np.ndarray
    AT: np.ndarray
    wrap: np.ndarray


def exit_points(robot: Robot, kin: Kinematics) -> np.ndarray:
    """(m, 3) points where the cables leave their anchors: a_i, or the pulley tangent points.

    With the wrap angle phi_i and e_u from u_i = -(sin phi_i e_u + cos phi_i e_w):
    t_i = a_i + r_p (1 - cos phi_i) e_u + r_p sin phi_i e_w.
    """
    s, c = np.sin(kin.wrap), np.cos(kin.wrap)
    e_w = robot.swivel_axis
    with np.errstate(invalid="ignore", divide="ignore"):
        e_u = np.where(s[:, None] > 1e-12, -(kin.u + c[:, None] * e_w) / s[:, None], 0.0)
    r_p = robot.pulley_radius
    return robot.a + (r_p * (1.0 - c))[:, None] * e_u + (r_p * s)[:, None] * e_w


def structure_matrix(u: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """A^T in R^{6 x m} from directions u_i and rotated anchors R b_i (Eq. 2): [u; Rb x u]."""
    AT = np.empty((6, u.shape[0]))
    AT[:3] = u.T
    # the cross product written out: np.cross costs more than the rest of this function
    AT[3] = Rb[:, 1] * u[:, 2] - Rb[:, 2] * u[:, 1]
    AT[4] = Rb[:, 2] * u[:, 0] - Rb[:, 0] * u[:, 2]
    AT[5] = Rb[:, 0] * u[:, 1] - Rb[:, 1] * u[:, 0]
    return AT


def check_model(model: str, name: str = "kinematics model") -> None:
    """Raise ValueError (naming ``name``) unless ``model`` is one of :data:`KINEMATIC_MODELS`."""
    if model not in KINEMATIC_MODELS:
        raise ValueError(f"{name} must be one of {KINEMATIC_MODELS}, got {model!r}")


def inverse_kinematics(
    robot: Robot,
    x: np.ndarray | None = None,
    model: str = "pulley",
    *,
    r: np.ndarray | None = None,
    R: np.ndarray | None = None,
) -> Kinematics:
    """Cable lengths, directions and structure matrix at pose x = [r; phi] (or r and R given).

    Eqs. 1 and 2 for ``model="point"``; the pulley model of the module docstring otherwise.
    """
    check_model(model)
    if x is not None:
        x = np.asarray(x, dtype=float)
        if x.shape != (6,):
            raise ValueError(f"pose x must have shape (6,), got {x.shape}")
        r, R = x[:3], rotation_matrix(x[3:])
    elif r is None or R is None:
        raise ValueError("give either the pose x or both r and R")
    RbT = R @ robot.b_T
    Rb = RbT.T
    r_p = robot.pulley_radius
    if model == "point" or not robot.has_pulleys:
        d = robot.a - (Rb + r)
        l = np.sqrt((d * d).sum(axis=1))
        u = d / l[:, None]
        return Kinematics(l, u, Rb, structure_matrix(u, Rb), np.zeros(robot.m))

    # hot path of every controller cycle: whole-array numpy calls on (3, m) rows, so that no
    # broadcast needs an [:, None] and the structure matrix is filled in place
    e_w = robot.swivel_axis_T
    v = RbT - robot.a_T
    v += r[:, None]
    v_w = (v * e_w).sum(axis=0)
    v_perp = v - v_w * e_w
    n_perp = np.sqrt((v_perp * v_perp).sum(axis=0))
    if n_perp.min() < 1e-9:
        i = int(np.argmin(n_perp)) + 1
        raise ValueError(f"pulley model undefined: distal anchor {i} lies on its swivel axis")
    w_u = n_perp - r_p
    rho2 = w_u * w_u + v_w * v_w
    l_free2 = rho2 - r_p * r_p
    if l_free2.min() <= 0.0:
        i = int(np.argmin(l_free2)) + 1
        raise ValueError(f"pulley model undefined: distal anchor {i} lies inside its pulley")
    l_free = np.sqrt(l_free2)
    # sin and cos of phi = atan2(w_u, v_w) + asin(r_p / rho) by the addition theorem; then phi
    # itself in [0, 2 pi) from them (one arctan2 instead of arctan2 + arcsin)
    inv_rho2 = 1.0 / rho2
    s = (w_u * l_free + v_w * r_p) * inv_rho2
    c = (v_w * l_free - w_u * r_p) * inv_rho2
    phi = np.arctan2(s, c) % (2.0 * np.pi)
    # u = -(sin phi e_u + cos phi e_w), with e_u = v_perp / |v_perp|, written into A^T's rows
    AT = np.empty((6, robot.m))
    uT = AT[:3]
    np.multiply(s / n_perp, v_perp, out=uT)
    uT += c * e_w
    np.negative(uT, out=uT)
    AT[3] = RbT[1] * uT[2] - RbT[2] * uT[1]
    AT[4] = RbT[2] * uT[0] - RbT[0] * uT[2]
    AT[5] = RbT[0] * uT[1] - RbT[1] * uT[0]
    return Kinematics(r_p * phi + l_free, uT.T, Rb, AT, phi)


def length_jacobian(kin: Kinematics, x: np.ndarray) -> np.ndarray:
    """dl/dx in R^{m x 6} for the pose vector x = [r; phi]: -A diag(I, E(phi))."""
    A = kin.AT.T
    J = np.empty_like(A)
    J[:, :3] = -A[:, :3]
    J[:, 3:] = -A[:, 3:] @ angular_velocity_matrix(np.asarray(x)[3:])
    return J


def forward_kinematics(
    robot: Robot,
    l: np.ndarray,
    x0: np.ndarray | None = None,
    model: str = "pulley",
    *,
    tol: float = 1e-14,
    max_nfev: int = 100,
) -> np.ndarray:
    """Pose x whose inverse kinematics gives the cable lengths l (Levenberg-Marquardt).

    Starts from ``x0`` (default: the origin). With m > 6 cables the problem is overdetermined;
    for consistent lengths the residual vanishes and the solution is exact near x0.
    """
    check_model(model)
    l = np.asarray(l, dtype=float)
    if l.shape != (robot.m,):
        raise ValueError(f"cable lengths must have shape ({robot.m},), got {l.shape}")
    x0 = np.zeros(6) if x0 is None else np.asarray(x0, dtype=float)

    def residual(x: np.ndarray) -> np.ndarray:
        return inverse_kinematics(robot, x, model).l - l

    def jac(x: np.ndarray) -> np.ndarray:
        return length_jacobian(inverse_kinematics(robot, x, model), x)

    sol = least_squares(
        residual, x0, jac=jac, method="lm", xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev
    )
    return sol.x


def pose_from_rR(r: np.ndarray, R: np.ndarray) -> np.ndarray:
    """x = [r; phi] from position and rotation matrix (Cardan XYZ)."""
    from .pose import cardan_angles

    return np.concatenate([np.asarray(r, float), cardan_angles(R)])


# re-exported for callers that build poses by hand
__all__ += ["pose_from_rR", "rotation_matrix"]

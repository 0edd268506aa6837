r"""Rigid-platform dynamics of a CDPR (Eq. 6) and its linearization, as plain numpy.

State. z = [x; t] in R^12 with the pose x = [r; phi] (position r in m, Cardan XYZ angles phi in
rad, :mod:`cdpr.pose`) and the twist t = [v; omega]: v = dr/dt (m/s) and the angular velocity
omega in the fixed frame K0 (rad/s), as the plant outputs them. The pose rate is

    dx/dt = [v; E(phi)^-1 omega]          (E of :func:`cdpr.pose.angular_velocity_matrix`).

Newton-Euler about the platform origin r (Eq. 6, M t' + C t = A^T f + g, written with the bias
wrench h(t) = C t). With c0 = R c the centre of mass offset in K0 and I_c = R I R^T the inertia
tensor about the centre of mass in K0 (c and I from :class:`cdpr.Robot`):

    M = [[ m 1,      -m [c0]x         ],        h = [ m w x (w x c0)                    ]
         [ m [c0]x,   I_c - m [c0]x^2 ]]            [ w x I_c w + m c0 x (w x (w x c0)) ]

(w = omega; [a]x the cross-product matrix). These follow from F = m a_c with
a_c = v' + w' x c0 + w x (w x c0) and tau_r = I_c w' + w x I_c w + c0 x F. The cable wrench is
A^T(x) f (Eq. 2) and g(R) the gravity wrench about r (:meth:`cdpr.Robot.gravity_wrench`), so

    dt/dt = M^-1 (A^T f + g - h(t)).

Linearization (:func:`linearize`) about the current state z0 and force u0, in deviations
dz = z - z0, du = u - u0: d(dz)/dt = F0 + Ac dz + Bc du with F0 = dz/dt at (z0, u0),
Bc = [0; M^-1 A^T] (the structure matrix at the current pose, Section 4.2) and Ac containing the
Cardan rate Jacobian, the gyroscopic Jacobian -M^-1 dh/dt and the pose Jacobian of the wrench,
M^-1 d(A^T u0 + g)/dx (the cables' geometric stiffness: directions and moment arms turn with
the pose). :func:`discretize` turns it into dz_{k+1} = Ad dz_k + Bd du_k + cd by the exact
zero-order hold (matrix exponential of the augmented matrix).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from cdpr.kinematics import Kinematics, inverse_kinematics
from cdpr.pose import angular_velocity_matrix, rotation_matrix
from cdpr.robot import Robot

__all__ = [
    "skew",
    "mass_matrix",
    "inverse_mass_matrix",
    "bias_wrench",
    "cardan_rate",
    "cardan_rate_jacobian",
    "state_derivative",
    "rk4_step",
    "LinearModel",
    "cable_stiffness",
    "linearize",
    "discretize",
]


def skew(a: np.ndarray) -> np.ndarray:
    """[a]x, the matrix with [a]x b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def mass_matrix(robot: Robot, R: np.ndarray) -> np.ndarray:
    """M in R^{6x6} of Eq. 6 about the platform origin, in K0 (kg, kg m, kg m^2)."""
    m = robot.mass
    c0 = R @ robot.center_of_mass
    C = skew(c0)
    M = np.empty((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = -m * C
    M[3:, :3] = m * C
    M[3:, 3:] = R @ robot.inertia @ R.T - m * (C @ C)
    return M


def inverse_mass_matrix(robot: Robot, R: np.ndarray) -> np.ndarray:
    """M^-1 of :func:`mass_matrix`: M = T M_p T^T with T = diag(R, R) and M_p the (constant)
    mass matrix in the platform frame, so M^-1 = T M_p^-1 T^T (no factorization per cycle)."""
    Mp_inv = _body_inverse_mass(robot)
    T = np.zeros((6, 6))
    T[:3, :3] = R
    T[3:, 3:] = R
    return T @ Mp_inv @ T.T


def _body_inverse_mass(robot: Robot) -> np.ndarray:
    """M_p^-1 cached on the (immutable) robot object."""
    cached = _MP_INV.get(id(robot))
    if cached is None or cached[0] is not robot:
        cached = (robot, np.linalg.inv(mass_matrix(robot, np.eye(3))))
        _MP_INV[id(robot)] = cached
    return cached[1]


_MP_INV: dict[int, tuple[Robot, np.ndarray]] = {}


def bias_wrench(robot: Robot, R: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """h = C t of Eq. 6 (N, N m): centripetal force and gyroscopic moment (module docstring)."""
    I_c = R @ robot.inertia @ R.T
    out = np.zeros(6)
    out[3:] = _cross(omega, I_c @ omega)
    c = robot.center_of_mass
    if np.any(c):
        c0 = R @ c
        centripetal = robot.mass * _cross(omega, _cross(omega, c0))
        out[:3] = centripetal
        out[3:] += _cross(c0, centripetal)
    return out


def cardan_rate(phi: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """dphi/dt = E(phi)^-1 omega for Cardan XYZ angles (rad/s); singular at cos(phi[1]) = 0.

    With q = -sin(a) w_y + cos(a) w_z: a' = w_x - tan(b) q, b' = cos(a) w_y + sin(a) w_z,
    c' = q / cos(b).
    """
    ca, sa = math.cos(phi[0]), math.sin(phi[0])
    cb, tb = math.cos(phi[1]), math.tan(phi[1])
    q = -sa * omega[1] + ca * omega[2]
    return np.array([omega[0] - tb * q, ca * omega[1] + sa * omega[2], q / cb])


def cardan_rate_jacobian(phi: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(d phi'/d phi, d phi'/d omega) of :func:`cardan_rate`, both 3 x 3 (the latter E^-1)."""
    ca, sa = math.cos(phi[0]), math.sin(phi[0])
    cb, sb = math.cos(phi[1]), math.sin(phi[1])
    tb = sb / cb
    q = -sa * omega[1] + ca * omega[2]
    bd = ca * omega[1] + sa * omega[2]
    d_phi = np.array(
        [
            [tb * bd, -q / (cb * cb), 0.0],
            [q, 0.0, 0.0],
            [-bd / cb, q * sb / (cb * cb), 0.0],
        ]
    )
    d_omega = np.array([[1.0, tb * sa, -tb * ca], [0.0, ca, sa], [0.0, -sa / cb, ca / cb]])
    return d_phi, d_omega


def state_derivative(
    robot: Robot, z: np.ndarray, f: np.ndarray, kinematics: str = "pulley"
) -> np.ndarray:
    """dz/dt of the nonlinear rigid platform (module docstring) under cable forces f (N)."""
    x, t = z[:6], z[6:]
    R = rotation_matrix(x[3:])
    kin = inverse_kinematics(robot, x, kinematics)
    wrench = kin.AT @ f + robot.gravity_wrench(R) - bias_wrench(robot, R, t[3:])
    out = np.empty(12)
    out[:3] = t[:3]
    out[3:6] = cardan_rate(x[3:], t[3:])
    out[6:] = np.linalg.solve(mass_matrix(robot, R), wrench)
    return out


def rk4_step(
    robot: Robot, z: np.ndarray, f: np.ndarray, h: float, kinematics: str = "pulley"
) -> np.ndarray:
    """One classical Runge-Kutta step of length h (s) with the forces f held constant."""
    k1 = state_derivative(robot, z, f, kinematics)
    k2 = state_derivative(robot, z + 0.5 * h * k1, f, kinematics)
    k3 = state_derivative(robot, z + 0.5 * h * k2, f, kinematics)
    k4 = state_derivative(robot, z + h * k3, f, kinematics)
    return z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class LinearModel(NamedTuple):
    """Affine model d(dz)/dt = F0 + Ac dz + Bc du about (z0, u0); kin is the IK at the pose."""

    Ac: np.ndarray  # (12, 12)
    Bc: np.ndarray  # (12, m)
    F0: np.ndarray  # (12,)
    kin: Kinematics


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross costs several times more on such small arrays)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def cable_stiffness(robot: Robot, kin: Kinematics, f: np.ndarray) -> np.ndarray:
    """d(A^T f)/d[r; theta] in R^{6x6} at fixed f: the cables' geometric stiffness (N/m, N, N m).

    theta is a small rotation vector in K0. With d_i the cable vector from the platform anchor
    towards the proximal anchor, S_i = [R b_i]x and B_i = [1; S_i] (so A_i^T = B_i u_i):
    d(d_i) = -B_i^T d[r; theta], du_i = (1 - u_i u_i^T) d(d_i) / l_i and d(R b_i) = -S_i dtheta.
    Summed over the cables, with w_i = f_i / l_i:

        K = -sum w_i B_i B_i^T + A^T diag(w) A + [[0, 0], [0, Y]],
        Y = sum f_i (R b_i u_i^T - (u_i . R b_i) 1),

    where sum w_i B_i B_i^T = [[W 1, -[rho]x], [[rho]x, (sum w_i |R b_i|^2) 1 - Z]] with
    Z = sum w_i R b_i R b_i^T, W = sum w_i, rho = sum w_i R b_i.

    ASSUMPTION (pulley model): l_i is the free length l_i - r_p phi_i from the tangent point, and
    the tangent point is taken as fixed: its motion on the pulley turns u_i only at higher order
    (to first order it moves along the cable). tests/mpc_fmu checks K against finite differences.
    """
    u, Rb, AT = kin.u, kin.Rb, kin.AT
    w = f / (kin.l - robot.pulley_radius * kin.wrap)
    W = float(w.sum())
    rho = w @ Rb
    wRb = Rb * w[:, None]
    K = (AT * w) @ AT.T
    K[0, 0] -= W
    K[1, 1] -= W
    K[2, 2] -= W
    S = skew(rho)
    K[:3, 3:] += S
    K[3:, :3] -= S
    rot = Rb.T @ (u * f[:, None]) + Rb.T @ wRb
    diag = float(f @ (u * Rb).sum(axis=1)) + float((wRb * Rb).sum())
    rot[0, 0] -= diag
    rot[1, 1] -= diag
    rot[2, 2] -= diag
    K[3:, 3:] += rot
    return K


def _inertial_pose_jacobian(
    robot: Robot, R: np.ndarray, omega: np.ndarray, acc: np.ndarray
) -> np.ndarray:
    """d(M t' + h)/dtheta in R^{6x3} at fixed t' = acc and omega (the pose dependence of Eq. 6's
    left-hand side: M and h turn with the platform).

    With c0 = R c, dc0 = -[c0]x dtheta and d(I_c y) = -[I_c y]x dtheta + I_c [y]x dtheta:
    force row  m a_w x dc0 + m [w]x^2 dc0,
    moment row m dc0 x a_v + d(I_c a_w) - m d(c0 x (c0 x a_w)) + [w]x d(I_c w) + d(c0 x h_F),
    with h_F = m w x (w x c0) and d(c x (c x y)) = ((c . y) 1 + c y^T - 2 y c^T) dc.
    """
    m = robot.mass
    a_v, a_w = acc[:3], acc[3:]
    I_c = R @ robot.inertia @ R.T
    Ow = skew(omega)
    out = np.empty((6, 3))
    out[:3] = 0.0
    out[3:] = -skew(I_c @ a_w) + I_c @ skew(a_w) + Ow @ (I_c @ Ow - skew(I_c @ omega))
    c = robot.center_of_mass
    if np.any(c):
        c0 = R @ c
        C = skew(c0)
        dc = -C  # dc0/dtheta
        OO = Ow @ Ow
        h_F = m * (OO @ c0)
        out[:3] += m * (skew(a_w) + OO) @ dc
        cc = float(c0 @ a_w) * np.eye(3) + np.outer(c0, a_w) - 2.0 * np.outer(a_w, c0)
        out[3:] += (-m * skew(a_v) - m * cc - skew(h_F) + m * C @ OO) @ dc
    return out


def _bias_twist_jacobian(robot: Robot, R: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """dh/d omega in R^{6x3} (h of :func:`bias_wrench`; h does not depend on v).

    d(w x I w) = [w]x I - [I w]x; d(w x (w x c)) = w c^T + (w . c) 1 - 2 c w^T.
    """
    m = robot.mass
    c0 = R @ robot.center_of_mass
    I_c = R @ robot.inertia @ R.T
    d_cent = m * (np.outer(omega, c0) + float(omega @ c0) * np.eye(3) - 2.0 * np.outer(c0, omega))
    out = np.empty((6, 3))
    out[:3] = d_cent
    out[3:] = skew(omega) @ I_c - skew(I_c @ omega) + skew(c0) @ d_cent
    return out


def linearize(
    robot: Robot,
    x: np.ndarray,
    twist: np.ndarray,
    u0: np.ndarray,
    kinematics: str = "pulley",
    kin: Kinematics | None = None,
) -> LinearModel:
    """The affine model of the module docstring about pose x, twist [v; omega] and forces u0.

    Pose Jacobian of the acceleration: M^-1 (d(A^T u0 + g)/d[r; theta] - d(M t' + h)/dtheta)
    with dtheta = E(phi) dphi (:func:`cable_stiffness`, :func:`_inertial_pose_jacobian`);
    twist Jacobian: -M^-1 dh/d omega. The model is the exact first-order expansion of
    :func:`state_derivative` up to the pulley ASSUMPTION of :func:`cable_stiffness`.
    """
    phi, omega = x[3:], twist[3:]
    R = rotation_matrix(phi)
    if kin is None:
        kin = inverse_kinematics(robot, x, kinematics)
    Minv = inverse_mass_matrix(robot, R)
    wrench = kin.AT @ u0 + robot.gravity_wrench(R) - bias_wrench(robot, R, omega)
    m = kin.AT.shape[1]
    rhs = np.empty((6, 4 + m))
    rhs[:, 0] = wrench
    rhs[:, 1:4] = _bias_twist_jacobian(robot, R, omega)
    rhs[:, 4:] = kin.AT
    sol = Minv @ rhs
    acc = sol[:, 0]
    K = cable_stiffness(robot, kin, u0)
    c = robot.center_of_mass
    if np.any(c):
        g_force = robot.mass * robot.gravity
        K[3:, 3:] += skew(g_force) @ skew(R @ c)
    K[:, 3:] -= _inertial_pose_jacobian(robot, R, omega, acc)
    K[:, 3:] = K[:, 3:] @ angular_velocity_matrix(phi)
    d_phi, d_omega = cardan_rate_jacobian(phi, omega)
    Ac = np.zeros((12, 12))
    Ac[0, 6] = Ac[1, 7] = Ac[2, 8] = 1.0
    Ac[3:6, 3:6] = d_phi
    Ac[3:6, 9:12] = d_omega
    Ac[6:, :6] = Minv @ K
    Ac[6:, 9:12] = -sol[:, 1:4]
    Bc = np.zeros((12, m))
    Bc[6:] = sol[:, 4:]
    F0 = np.empty(12)
    F0[:3] = twist[:3]
    F0[3:6] = d_omega @ omega
    F0[6:] = acc
    return LinearModel(Ac, Bc, F0, kin)


def discretize(model: LinearModel, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization at sample time T (s): (Ad, Bd, cd).

    exp(T [[Ac, Bc, F0], [0, 0, 0]]) = [[Ad, Bd, cd], [0, 1, 0], [0, 0, 1]], so that
    dz_{k+1} = Ad dz_k + Bd du_k + cd with du held constant over each sample.

    The exponential is summed as its Taylor series until a term is below 1e-16 of the sum (at
    T = 1 ms the platform's eigenvalues are |lambda T| < 0.2 and 8 to 10 terms suffice; the
    series is exact to rounding then). If 20 terms do not get there, scipy's expm (Pade with
    scaling and squaring) is used instead.
    """
    n, m = model.Bc.shape
    aug = np.zeros((n + m + 1, n + m + 1))
    aug[:n, :n] = model.Ac * T
    aug[:n, n : n + m] = model.Bc * T
    aug[:n, -1] = model.F0 * T
    E = np.eye(n + m + 1) + aug
    term = aug
    for k in range(2, 21):
        term = term @ aug * (1.0 / k)
        E += term
        if np.abs(term).max() <= 1e-16 * np.abs(E).max():
            break
    else:
        E = expm(aug)
    return E[:n, :n], E[:n, n : n + m], E[:n, -1]

r"""Rigid-platform dynamics of a CDPR (Eq. 6) and its linearization, as compiled kernels.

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

Planar robots (``robot.motion == "planar"``, n = 3: x, y and the angle c about z; the pose and
the twist stay spatial with z = a = b = 0 and v_z = omega_x = omega_y = 0): the plane takes the
wrench's locked rows, so Eq. 6 holds on the DoF rows only, (S^T M S) q'' = S^T (A^T f + g - h)
(:func:`constrained_inverse`). :func:`platform_arrays` stores that constrained inverse in place
of M_p^-1, so every formula below (the dynamics, the linearization, the ZOH) keeps its spatial
form: the locked rows of M^-1 are zero, the locked coordinates get no acceleration from any
wrench and, starting at zero, stay exactly zero in the simulation and the prediction.

Compiled kernels (:mod:`cdpr.jit`): every formula above is a ``*_kernel`` function on float64
arrays (the robot as :func:`platform_arrays` and :func:`cdpr.kinematics.kinematics_arrays`);
the public functions of the same names without ``_kernel`` wrap them for Python callers, and
:mod:`mpc_fmu.algorithm` chains them into its per-cycle kernel.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from cdpr.jit import njit
from cdpr.kinematics import (
    IK_OK,
    Kinematics,
    ik_error,
    ik_pose_kernel,
    kinematics_arrays,
    uses_pulleys,
)
from cdpr.pose import angular_velocity_into, rotation_into
from cdpr.robot import Robot, gravity_wrench_kernel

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
    "platform_arrays",
    "constrained_inverse",
    "PLATFORM_LAYOUT",
    "state_derivative_kernel",
    "rk4_kernel",
    "linearize_kernel",
    "discretize_kernel",
]

PLATFORM_LAYOUT = {
    "mass": 0,
    "center_of_mass": slice(1, 4),
    "inertia": slice(4, 13),
    "gravity": slice(13, 16),
    "body_inverse_mass": slice(16, 52),
    "constrained": 52,
}
"""Entries of :func:`platform_arrays`: kg, m (in K_p), kg m^2 (3 x 3 row-major, about the centre
of mass, in K_p), m/s^2 (in K0), M_p^-1 (6 x 6 row-major, the mass matrix of Eq. 6 at R = 1;
for a planar robot the constrained inverse of :func:`constrained_inverse`), and 1.0 for a
robot whose locked coordinates are held by the constraint (planar), else 0.0."""


def constrained_inverse(M: np.ndarray, dof: tuple[int, ...]) -> np.ndarray:
    r"""S (S^T M S)^-1 S^T (6, 6): the inverse mass matrix of a platform that moves only in the
    coordinates ``dof`` (S = the identity's columns ``dof``), zero in the locked rows and columns.

    A planar robot (:attr:`cdpr.Robot.dof_index` (0, 1, 5)) moves in the plane z = 0 and turns
    about z; the plane's reaction takes every wrench component along the locked coordinates
    (z, a, b), an ideal constraint (no work on the motion). With the generalized coordinates
    q = S^T [r; theta], Eq. 6 becomes (S^T M S) q'' = S^T (A^T f + g - h): the DoF rows of the
    wrench (:meth:`cdpr.Robot.dof_rows`) act through (S^T M S)^-1, the sub-block of M (not of
    M^-1: they differ when the centre of mass is off the origin). A rotation R about z maps the
    span of S onto itself, so T S = S T_d with T = diag(R, R) and T_d orthogonal; then
    S (S^T M S)^-1 S^T = T (S (S^T M_p S)^-1 S^T) T^T, and :func:`inverse_mass_kernel` turns this
    matrix of M_p into the one of M at every pose of the planar robot.

    Parameters
    ----------
    M : (6, 6) mass matrix (kg, kg m, kg m^2).
    dof : indices of the free coordinates in [x, y, z, a, b, c].

    Returns
    -------
    (6, 6) array (1/kg, 1/(kg m), 1/(kg m^2)).
    """
    idx = list(dof)
    out = np.zeros((6, 6))
    out[np.ix_(idx, idx)] = np.linalg.inv(M[np.ix_(idx, idx)])
    return out


@lru_cache(maxsize=64)
def platform_arrays(robot: Robot) -> np.ndarray:
    """The platform's inertial data as one read-only float64 array (:data:`PLATFORM_LAYOUT`).

    Built once per (immutable) robot; M_p^-1 is inverted here, so no cycle factorizes M. A
    planar robot (``robot.motion == "planar"``) stores the constrained inverse of
    :func:`constrained_inverse` and the flag ``constrained`` = 1.
    """
    plat = np.zeros(53)
    plat[0] = robot.mass
    plat[1:4] = robot.center_of_mass
    plat[4:13] = robot.inertia.reshape(-1)
    plat[13:16] = robot.gravity
    M = np.empty((6, 6))
    mass_matrix_kernel(plat, np.eye(3), M)
    if robot.motion == "spatial":
        plat[16:52] = np.linalg.inv(M).reshape(-1)
    else:
        plat[16:52] = constrained_inverse(M, robot.dof_index).reshape(-1)
        plat[52] = 1.0
    plat.setflags(write=False)
    return plat


# --- small 3-vector and 3 x 3 kernels -------------------------------------------------------


@njit
def skew_into(a: np.ndarray, S: np.ndarray) -> None:
    """Kernel: [a]x into the (3, 3) array S."""
    S[0, 0], S[0, 1], S[0, 2] = 0.0, -a[2], a[1]
    S[1, 0], S[1, 1], S[1, 2] = a[2], 0.0, -a[0]
    S[2, 0], S[2, 1], S[2, 2] = -a[1], a[0], 0.0


@njit
def _skew(a: np.ndarray) -> np.ndarray:
    S = np.empty((3, 3))
    skew_into(a, S)
    return S


@njit
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit
def _mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x for a small matrix, summed in index order."""
    out = np.empty(A.shape[0])
    for i in range(A.shape[0]):
        acc = 0.0
        for j in range(A.shape[1]):
            acc += A[i, j] * x[j]
        out[i] = acc
    return out


@njit
def _mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B for small matrices, summed in index order."""
    out = np.empty((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            acc = 0.0
            for k in range(A.shape[1]):
                acc += A[i, k] * B[k, j]
            out[i, j] = acc
    return out


@njit
def _inertia_K0(plat: np.ndarray, R: np.ndarray) -> np.ndarray:
    """I_c = R I R^T, the inertia about the centre of mass in K0."""
    return _mm(_mm(R, plat[4:13].reshape((3, 3))), R.T.copy())


@njit
def _has_offset(plat: np.ndarray) -> bool:
    return plat[1] != 0.0 or plat[2] != 0.0 or plat[3] != 0.0


# --- Eq. 6 ------------------------------------------------------------------------------------


@njit
def mass_matrix_kernel(plat: np.ndarray, R: np.ndarray, M: np.ndarray) -> None:
    """Kernel of :func:`mass_matrix`, into M (6, 6)."""
    m = plat[0]
    c0 = _mv(R, plat[1:4])
    C = _skew(c0)
    CC = _mm(C, C)
    I_c = _inertia_K0(plat, R)
    for i in range(3):
        for j in range(3):
            M[i, j] = m if i == j else 0.0
            M[i, 3 + j] = -m * C[i, j]
            M[3 + i, j] = m * C[i, j]
            M[3 + i, 3 + j] = I_c[i, j] - m * CC[i, j]


@njit
def inverse_mass_kernel(plat: np.ndarray, R: np.ndarray, Minv: np.ndarray) -> None:
    """Kernel of :func:`inverse_mass_matrix`: T M_p^-1 T^T with T = diag(R, R), into Minv."""
    Mp = plat[16:52].reshape((6, 6))
    Rt = R.T.copy()
    for a in range(2):
        for b in range(2):
            blk = _mm(_mm(R, Mp[3 * a : 3 * a + 3, 3 * b : 3 * b + 3].copy()), Rt)
            Minv[3 * a : 3 * a + 3, 3 * b : 3 * b + 3] = blk


@njit
def bias_wrench_kernel(plat: np.ndarray, R: np.ndarray, omega: np.ndarray, h: np.ndarray) -> None:
    """Kernel of :func:`bias_wrench`, into h (6,)."""
    I_c = _inertia_K0(plat, R)
    h[:3] = 0.0
    h[3:] = _cross(omega, _mv(I_c, omega))
    if _has_offset(plat):
        c0 = _mv(R, plat[1:4])
        w_c = _cross(omega, _cross(omega, c0))
        for i in range(3):
            h[i] = plat[0] * w_c[i]
        moment = _cross(c0, h[:3])
        for i in range(3):
            h[3 + i] += moment[i]


@njit
def cardan_rate_kernel(phi: np.ndarray, omega: np.ndarray, out: np.ndarray) -> None:
    """Kernel of :func:`cardan_rate`, into out (3,)."""
    ca, sa = math.cos(phi[0]), math.sin(phi[0])
    cb, tb = math.cos(phi[1]), math.tan(phi[1])
    q = -sa * omega[1] + ca * omega[2]
    out[0] = omega[0] - tb * q
    out[1] = ca * omega[1] + sa * omega[2]
    out[2] = q / cb


@njit
def cardan_rate_jacobian_kernel(
    phi: np.ndarray, omega: np.ndarray, d_phi: np.ndarray, d_omega: np.ndarray
) -> None:
    """Kernel of :func:`cardan_rate_jacobian`, into the (3, 3) arrays d_phi and d_omega."""
    ca, sa = math.cos(phi[0]), math.sin(phi[0])
    cb, sb = math.cos(phi[1]), math.sin(phi[1])
    tb = sb / cb
    q = -sa * omega[1] + ca * omega[2]
    bd = ca * omega[1] + sa * omega[2]
    d_phi[0, 0], d_phi[0, 1], d_phi[0, 2] = tb * bd, -q / (cb * cb), 0.0
    d_phi[1, 0], d_phi[1, 1], d_phi[1, 2] = q, 0.0, 0.0
    d_phi[2, 0], d_phi[2, 1], d_phi[2, 2] = -bd / cb, q * sb / (cb * cb), 0.0
    d_omega[0, 0], d_omega[0, 1], d_omega[0, 2] = 1.0, tb * sa, -tb * ca
    d_omega[1, 0], d_omega[1, 1], d_omega[1, 2] = 0.0, ca, sa
    d_omega[2, 0], d_omega[2, 1], d_omega[2, 2] = 0.0, -sa / cb, ca / cb


@njit
def state_derivative_kernel(
    plat: np.ndarray, geo: np.ndarray, pulley: bool, z: np.ndarray, f: np.ndarray, out: np.ndarray
) -> int:
    """Kernel of :func:`state_derivative`, into out (12,); returns the IK status."""
    m = geo.shape[1]
    R = np.empty((3, 3))
    l, AT, RbT, wrap = np.empty(m), np.empty((6, m)), np.empty((3, m)), np.empty(m)
    status = ik_pose_kernel(geo, pulley, z[:6], R, l, AT, RbT, wrap)
    if status != IK_OK:
        return status
    g, h = np.empty(6), np.empty(6)
    gravity_wrench_kernel(plat[0], plat[1:4], 0.0, plat[1:4], plat[13:16], R, g)  # no payload
    bias_wrench_kernel(plat, R, z[9:12], h)
    wrench = _mv(AT, f)
    for i in range(6):
        wrench[i] = wrench[i] + g[i] - h[i]
    out[:3] = z[6:9]
    cardan_rate_kernel(z[3:6], z[9:12], out[3:6])
    if plat[52] != 0.0:  # planar: the constraint takes the locked rows (constrained_inverse)
        Minv = np.empty((6, 6))
        inverse_mass_kernel(plat, R, Minv)
        out[6:] = _mv(Minv, wrench)
    else:
        M = np.empty((6, 6))
        mass_matrix_kernel(plat, R, M)
        out[6:] = np.linalg.solve(M, wrench)
    return IK_OK


@njit
def rk4_kernel(
    plat: np.ndarray,
    geo: np.ndarray,
    pulley: bool,
    z: np.ndarray,
    f: np.ndarray,
    h: float,
    out: np.ndarray,
) -> int:
    """Kernel of :func:`rk4_step`, into out (12,); returns the first non-zero IK status."""
    k1, k2, k3, k4 = np.empty(12), np.empty(12), np.empty(12), np.empty(12)
    status = state_derivative_kernel(plat, geo, pulley, z, f, k1)
    if status == IK_OK:
        status = state_derivative_kernel(plat, geo, pulley, z + 0.5 * h * k1, f, k2)
    if status == IK_OK:
        status = state_derivative_kernel(plat, geo, pulley, z + 0.5 * h * k2, f, k3)
    if status == IK_OK:
        status = state_derivative_kernel(plat, geo, pulley, z + h * k3, f, k4)
    if status == IK_OK:
        out[:] = z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return status


# --- linearization ----------------------------------------------------------------------------


@njit
def cable_stiffness_kernel(
    r_p: np.ndarray,
    l: np.ndarray,
    wrap: np.ndarray,
    AT: np.ndarray,
    RbT: np.ndarray,
    f: np.ndarray,
    K: np.ndarray,
) -> None:
    """Kernel of :func:`cable_stiffness`, into K (6, 6)."""
    m = l.shape[0]
    w = np.empty(m)
    W = 0.0
    for i in range(m):
        w[i] = f[i] / (l[i] - r_p[i] * wrap[i])
        W += w[i]
    rho = np.zeros(3)
    for k in range(3):
        for i in range(m):
            rho[k] += w[i] * RbT[k, i]
    for a in range(6):
        for b in range(6):
            acc = 0.0
            for i in range(m):
                acc += (AT[a, i] * w[i]) * AT[b, i]
            K[a, b] = acc
    S = _skew(rho)
    for a in range(3):
        K[a, a] -= W
        for b in range(3):
            K[a, 3 + b] += S[a, b]
            K[3 + a, b] -= S[a, b]
    diag = 0.0
    diag_w = 0.0
    for i in range(m):
        ub, wbb = 0.0, 0.0
        for k in range(3):
            ub += AT[k, i] * RbT[k, i]
            wbb += (RbT[k, i] * w[i]) * RbT[k, i]
        diag += f[i] * ub
        diag_w += wbb
    diag = diag + diag_w
    for a in range(3):
        for b in range(3):
            acc_f, acc_w = 0.0, 0.0
            for i in range(m):
                acc_f += RbT[a, i] * (AT[b, i] * f[i])
                acc_w += RbT[a, i] * (RbT[b, i] * w[i])
            K[3 + a, 3 + b] += acc_f + acc_w - (diag if a == b else 0.0)


@njit
def _inertial_pose_jacobian_kernel(
    plat: np.ndarray, R: np.ndarray, omega: np.ndarray, acc: np.ndarray, out: np.ndarray
) -> None:
    """d(M t' + h)/dtheta in R^{6x3} (:func:`linearize`'s docstring), into out."""
    m = plat[0]
    a_v, a_w = acc[:3], acc[3:]
    I_c = _inertia_K0(plat, R)
    Ow = _skew(omega)
    out[:3] = 0.0
    out[3:] = (
        -_skew(_mv(I_c, a_w))
        + _mm(I_c, _skew(a_w))
        + _mm(Ow, _mm(I_c, Ow) - _skew(_mv(I_c, omega)))
    )
    if _has_offset(plat):
        c0 = _mv(R, plat[1:4])
        C = _skew(c0)
        dc = -C  # dc0/dtheta
        OO = _mm(Ow, Ow)
        h_F = m * _mv(OO, c0)
        out[:3] += _mm(m * (_skew(a_w) + OO), dc)
        # (c0 . a_w) 1 + c0 a_w^T - 2 a_w c0^T, summed in that order
        ca = c0[0] * a_w[0] + c0[1] * a_w[1] + c0[2] * a_w[2]
        cc = np.outer(c0, a_w)
        for i in range(3):
            cc[i, i] = ca + cc[i, i]
        cc -= 2.0 * np.outer(a_w, c0)
        out[3:] += _mm(-m * _skew(a_v) - m * cc - _skew(h_F) + _mm(m * C, OO), dc)


@njit
def _bias_twist_jacobian_kernel(
    plat: np.ndarray, R: np.ndarray, omega: np.ndarray, out: np.ndarray
) -> None:
    """dh/d omega in R^{6x3} (h of :func:`bias_wrench`; h does not depend on v), into out.

    d(w x I w) = [w]x I - [I w]x; d(w x (w x c)) = w c^T + (w . c) 1 - 2 c w^T.
    """
    m = plat[0]
    c0 = _mv(R, plat[1:4])
    I_c = _inertia_K0(plat, R)
    wc = omega[0] * c0[0] + omega[1] * c0[1] + omega[2] * c0[2]
    inner = np.outer(omega, c0)
    for i in range(3):
        inner[i, i] = inner[i, i] + wc
    d_cent = m * (inner - 2.0 * np.outer(c0, omega))
    out[:3] = d_cent
    out[3:] = _mm(_skew(omega), I_c) - _skew(_mv(I_c, omega)) + _mm(_skew(c0), d_cent)


@njit
def linearize_kernel(
    plat: np.ndarray,
    geo: np.ndarray,
    pulley: bool,
    x: np.ndarray,
    twist: np.ndarray,
    u0: np.ndarray,
    have_kin: bool,
    l: np.ndarray,
    AT: np.ndarray,
    RbT: np.ndarray,
    wrap: np.ndarray,
    Ac: np.ndarray,
    Bc: np.ndarray,
    F0: np.ndarray,
) -> int:
    """Kernel of :func:`linearize`: Ac (12, 12), Bc (12, m), F0 (12,) about (x, twist, u0).

    With ``have_kin`` the kinematics l, AT, RbT, wrap are given; else they are computed (and
    written) here. Returns the IK status (the outputs are valid only for IK_OK).
    """
    m = geo.shape[1]
    phi, omega = x[3:], twist[3:]
    R = np.empty((3, 3))
    if have_kin:
        rotation_into(phi, R)
    else:
        status = ik_pose_kernel(geo, pulley, x, R, l, AT, RbT, wrap)
        if status != IK_OK:
            return status
    Minv = np.empty((6, 6))
    inverse_mass_kernel(plat, R, Minv)
    g, h = np.empty(6), np.empty(6)
    gravity_wrench_kernel(plat[0], plat[1:4], 0.0, plat[1:4], plat[13:16], R, g)  # no payload
    bias_wrench_kernel(plat, R, omega, h)
    wrench = _mv(AT, u0)
    rhs = np.empty((6, 4 + m))
    for i in range(6):
        rhs[i, 0] = wrench[i] + g[i] - h[i]
    _bias_twist_jacobian_kernel(plat, R, omega, rhs[:, 1:4])
    rhs[:, 4:] = AT
    sol = _mm(Minv, rhs)
    acc = sol[:, 0].copy()
    K = np.empty((6, 6))
    cable_stiffness_kernel(geo[9], l, wrap, AT, RbT, u0, K)
    if _has_offset(plat):
        g_force = plat[0] * plat[13:16]
        K[3:, 3:] += _mm(_skew(g_force), _skew(_mv(R, plat[1:4])))
    J = np.empty((6, 3))
    _inertial_pose_jacobian_kernel(plat, R, omega, acc, J)
    K[:, 3:] -= J
    E = np.empty((3, 3))
    angular_velocity_into(phi, E)
    K[:, 3:] = _mm(K[:, 3:].copy(), E)
    d_phi, d_omega = np.empty((3, 3)), np.empty((3, 3))
    cardan_rate_jacobian_kernel(phi, omega, d_phi, d_omega)
    Ac[:, :] = 0.0
    Ac[0, 6] = Ac[1, 7] = Ac[2, 8] = 1.0
    Ac[3:6, 3:6] = d_phi
    Ac[3:6, 9:12] = d_omega
    Ac[6:, :6] = _mm(Minv, K)
    Ac[6:, 9:12] = -sol[:, 1:4]
    Bc[:6] = 0.0
    Bc[6:] = sol[:, 4:]
    F0[:3] = twist[:3]
    F0[3:6] = _mv(d_omega, omega)
    F0[6:] = acc
    return IK_OK


@njit
def discretize_kernel(
    Ac: np.ndarray,
    Bc: np.ndarray,
    F0: np.ndarray,
    T: float,
    Ad: np.ndarray,
    Bd: np.ndarray,
    cd: np.ndarray,
) -> bool:
    """Kernel of :func:`discretize`'s Taylor series; False if 20 terms do not converge (the
    caller then uses scipy's expm). Only the top n rows of the augmented matrix are non-zero,
    and so are those of every power of it: the series is summed on those rows."""
    n, m = Bc.shape
    aug = np.empty((n, n + m + 1))  # top rows [Ac T, Bc T, F0 T]; the others are zero
    aug[:, :n] = Ac * T
    aug[:, n : n + m] = Bc * T
    aug[:, n + m] = F0 * T
    E = aug.copy()
    for i in range(n):
        E[i, i] += 1.0
    term = aug.copy()
    converged = False
    for k in range(2, 21):
        term = np.dot(term[:, :n].copy(), aug) * (1.0 / k)
        E += term
        # max |E| over the full matrix: its lower rows are the identity's
        if np.abs(term).max() <= 1e-16 * max(np.abs(E).max(), 1.0):
            converged = True
            break
    Ad[:, :] = E[:, :n]
    Bd[:, :] = E[:, n : n + m]
    cd[:] = E[:, n + m]
    return converged


# --- the Python interface -----------------------------------------------------------------


def _arr(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def skew(a: np.ndarray) -> np.ndarray:
    """[a]x, the matrix with [a]x b = a x b."""
    S = np.empty((3, 3))
    skew_into(_arr(a), S)
    return S


def mass_matrix(robot: Robot, R: np.ndarray) -> np.ndarray:
    """M in R^{6x6} of Eq. 6 about the platform origin, in K0 (kg, kg m, kg m^2)."""
    M = np.empty((6, 6))
    mass_matrix_kernel(platform_arrays(robot), _arr(R), M)
    return M


def inverse_mass_matrix(robot: Robot, R: np.ndarray) -> np.ndarray:
    """M^-1 of :func:`mass_matrix`: M = T M_p T^T with T = diag(R, R) and M_p the (constant)
    mass matrix in the platform frame, so M^-1 = T M_p^-1 T^T (no factorization per cycle).

    For a planar robot the constrained inverse S (S^T M S)^-1 S^T (:func:`constrained_inverse`;
    R a rotation about z), zero in the locked rows and columns."""
    Minv = np.empty((6, 6))
    inverse_mass_kernel(platform_arrays(robot), _arr(R), Minv)
    return Minv


def bias_wrench(robot: Robot, R: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """h = C t of Eq. 6 (N, N m): centripetal force and gyroscopic moment (module docstring)."""
    h = np.empty(6)
    bias_wrench_kernel(platform_arrays(robot), _arr(R), _arr(omega), h)
    return h


def cardan_rate(phi: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """dphi/dt = E(phi)^-1 omega for Cardan XYZ angles (rad/s); singular at cos(phi[1]) = 0.

    With q = -sin(a) w_y + cos(a) w_z: a' = w_x - tan(b) q, b' = cos(a) w_y + sin(a) w_z,
    c' = q / cos(b).
    """
    out = np.empty(3)
    cardan_rate_kernel(_arr(phi), _arr(omega), out)
    return out


def cardan_rate_jacobian(phi: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(d phi'/d phi, d phi'/d omega) of :func:`cardan_rate`, both 3 x 3 (the latter E^-1)."""
    d_phi, d_omega = np.empty((3, 3)), np.empty((3, 3))
    cardan_rate_jacobian_kernel(_arr(phi), _arr(omega), d_phi, d_omega)
    return d_phi, d_omega


def _z(z: np.ndarray) -> np.ndarray:
    z = _arr(z)
    if z.shape != (12,):
        raise ValueError(f"state z must have shape (12,), got {z.shape}")
    return z


def state_derivative(
    robot: Robot, z: np.ndarray, f: np.ndarray, kinematics: str = "pulley"
) -> np.ndarray:
    """dz/dt of the nonlinear rigid platform (module docstring) under cable forces f (N)."""
    out = np.empty(12)
    status = state_derivative_kernel(
        platform_arrays(robot),
        kinematics_arrays(robot),
        uses_pulleys(robot, kinematics),
        _z(z),
        _arr(f),
        out,
    )
    if status != IK_OK:
        raise ik_error(status)
    return out


def rk4_step(
    robot: Robot, z: np.ndarray, f: np.ndarray, h: float, kinematics: str = "pulley"
) -> np.ndarray:
    """One classical Runge-Kutta step of length h (s) with the forces f held constant."""
    out = np.empty(12)
    status = rk4_kernel(
        platform_arrays(robot),
        kinematics_arrays(robot),
        uses_pulleys(robot, kinematics),
        _z(z),
        _arr(f),
        float(h),
        out,
    )
    if status != IK_OK:
        raise ik_error(status)
    return out


class LinearModel(NamedTuple):
    """Affine model d(dz)/dt = F0 + Ac dz + Bc du about (z0, u0); kin is the IK at the pose."""

    Ac: np.ndarray  # (12, 12)
    Bc: np.ndarray  # (12, m)
    F0: np.ndarray  # (12,)
    kin: Kinematics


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
    K = np.empty((6, 6))
    cable_stiffness_kernel(
        _arr(robot.pulley_radius),
        _arr(kin.l),
        _arr(kin.wrap),
        _arr(kin.AT),
        _arr(kin.Rb.T),
        _arr(f),
        K,
    )
    return K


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
    with dtheta = E(phi) dphi (:func:`cable_stiffness`, the inertial pose Jacobian of
    :func:`linearize_kernel`); twist Jacobian: -M^-1 dh/d omega. The model is the exact
    first-order expansion of :func:`state_derivative` up to the pulley ASSUMPTION of
    :func:`cable_stiffness`.
    """
    m = robot.m
    if kin is None:
        buf = np.empty((11, m))
        l, AT, RbT, wrap = buf[0], buf[1:7], buf[7:10], buf[10]
    else:
        l, AT, RbT, wrap = _arr(kin.l), _arr(kin.AT), _arr(kin.Rb.T), _arr(kin.wrap)
    Ac, Bc, F0 = np.empty((12, 12)), np.empty((12, m)), np.empty(12)
    status = linearize_kernel(
        platform_arrays(robot),
        kinematics_arrays(robot),
        uses_pulleys(robot, kinematics),
        _arr(x),
        _arr(twist),
        _arr(u0),
        kin is not None,
        l,
        AT,
        RbT,
        wrap,
        Ac,
        Bc,
        F0,
    )
    if status != IK_OK:
        raise ik_error(status)
    if kin is None:
        kin = Kinematics(l, AT[:3].T, RbT.T, AT, wrap)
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
    Ad, Bd, cd = np.empty((n, n)), np.empty((n, m)), np.empty(n)
    if discretize_kernel(_arr(model.Ac), _arr(model.Bc), _arr(model.F0), float(T), Ad, Bd, cd):
        return Ad, Bd, cd
    aug = np.zeros((n + m + 1, n + m + 1))
    aug[:n, :n] = model.Ac * T
    aug[:n, n : n + m] = model.Bc * T
    aug[:n, -1] = model.F0 * T
    E = expm(aug)
    return E[:n, :n], E[:n, n : n + m], E[:n, -1]

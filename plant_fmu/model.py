"""Dynamic model of a CDPR plant (Section 2.1 of Fabritius et al.) as plain numpy code.

Continuous equations (all in the fixed frame K0 unless noted; SI units)
-----------------------------------------------------------------------
State y = [r (3), phi (3, Cardan XYZ), v (3), omega (3), theta (m), dtheta (m), z (m)].

Platform (Eq. 6, Newton-Euler about the platform origin r, full inertia, centre of mass
rho = R c_t off the origin, payload as a point mass)::

    dr/dt = v,        dphi/dt = E(phi)^-1 omega                      (cdpr.pose)
    m_t (dv/dt + domega/dt x rho + omega x (omega x rho)) = F
    I_O domega/dt + omega x (I_O omega) + m_t rho x dv/dt = M_O
    F   = sum_i u_i f_i + m_t g_vec + w_ext[:3]                          (A^T f + g, Eqs. 2, 3)
    M_O = sum_i (R b_i) x u_i f_i + rho x m_t g_vec + w_ext[3:]

m_t = true platform mass + payload mass, c_t their joint centre of mass in K_p, I_O the inertia
about the platform origin (platform inertia about its centre of mass moved by the parallel-axis
theorem, plus the payload point mass). w_ext: force and moment (about the platform origin r) in
K0. Solved in the body frame where the 6 x 6 mass matrix is constant.

Cables (Eq. 7, Kelvin-Voigt, unilateral), with L0_i = r_w theta_i the unstrained length::

    f_i = max(0, k_c (l_i / L0_i - 1) + eta (dl_i/dt - r_w dtheta_i/dt) / L0_i)

l_i and u_i from the pulley (default) or point kinematics of the TRUE geometry,
dl/dt = -A [v; omega]. The rate in Eq. 7 is read as the elongation rate d(l - L0)/dt: read as the
geometric dl/dt alone, a cable reeled in at 1 m/s by a perfectly tracking drive would see
eta * 1 m/s / L0 ~ 256 N of damping force, which the paper's experiments (Fig. 8) do not show.

Winches (Eq. 8). Sign convention: theta > 0 pays cable out (so r_w theta is the unstrained length
of Eq. 7); the paper's tau is positive when reeling in, and tau_theta = -tau is the motor torque
in the direction of theta::

    J d(dtheta)/dt = r_w f - nu dtheta + tau_theta        i.e. tau = -J ddtheta - nu dtheta + r_w f

which has the static part tau = r_w f of Eq. 8. tau_theta comes from the drive
(:class:`plant_fmu.params.DriveParams`): cascaded P position / PI velocity loop with torque
limit tracking theta_ref = (l_ref + delta_cal + e_zero) / r_w (actuation 0), or the torque of a
commanded force (actuation 1). delta_cal (:func:`plant_fmu.statics.calibration`) makes the
nominal robot at the calibration pose carry the pretension f_cal.

Integrator
----------
The cable/winch/drive part is stiff (k_c / l ~ 36 kN/m and eta / l ~ 256 N s/m per cable on a
0.25 kg platform: eigenvalues down to about -2e4 1/s for the platform rotations; the winch with
J / r_w^2 = 0.05 kg and its 2000 rad/s velocity loop about -7e3 1/s), while the 1 ms
communication step resolves only the slow motion. Explicit schemes would need ~20 substeps.
We use ROS2, the 2-stage L-stable Rosenbrock-W method (Verwer et al. 1999)::

    (I - gamma h W) k1 = f(t, y) + gamma h f_t,
    (I - gamma h W) k2 = f(t + h, y + h k1) - 2 k1 - gamma h f_t,
    y_new = y + h (3/2 k1 + 1/2 k2)

(f_t the explicit time derivative, from the drive's interpolated setpoint; without it the
method loses an order in the stiff drive loop: several N of force error at 1 m/s)

with gamma = 1 - 1/sqrt(2) (also L-stable; about 6x smaller error constant than Verwer's
gamma = 1 + 1/sqrt(2) here). The method is second order for ANY matrix W, so W can be a cheap
structured approximation of the
Jacobian: the exact stiff terms (cable stiffness and damping, winch inertia, friction, drive
gains; linear per cable given the geometry) plus the kinematic couplings, leaving out geometric
stiffness, gyroscopic and the slow mass-matrix/orientation derivatives. Its linear systems are
solved by eliminating the per-cable winch/drive unknowns (scalar formulas vectorized over the m
cables), which leaves one symmetric 6 x 6 system (M + a A^T K_eff A) per step. Cost: two
function evaluations and one 6 x 6 inverse per internal step; the geometry of the end state is
kept for the outputs and reused as the first stage of the next step. The drive's
interpolated setpoint is continuous in time, so no stage straddles a discontinuity. W is formed
once per communication step and reused by its substeps.

Accuracy/speed: the default ``internal_step`` 0.5 ms (2 substeps per 1 ms step) keeps the cable
forces within 0.03 N of a Radau (rtol 1e-9) solution on a 1 m/s, 27 m/s^2 motion (test suite);
one 1 ms substep gives about 0.18 N (the setpoint's 1 kHz slope changes excite the
cable/drive modes, |lambda| ~ 1e3 1/s, which a 1 ms step does not resolve).
"""

from __future__ import annotations

import math

import numpy as np

from cdpr.kinematics import KINEMATIC_MODELS, inverse_kinematics
from cdpr.robot import Robot, ipanema_mini

from .errors import (
    PlantDivergedError,
    PlantInputError,
    PlantParameterError,
    PlantStateError,
    PlantStepRejected,
)
from .params import (
    FORCE_MODE,
    POSITION_MODE,
    DriveParams,
    ModelErrors,
    SensorParams,
    drive_from_robot,
    errors_from_robot,
    sensor_from_robot,
)
from .presets import preset_errors
from .statics import calibration, static_equilibrium

__all__ = ["CdprPlant", "GAMMA"]

GAMMA = 1.0 - 1.0 / math.sqrt(2.0)
_TWO32 = 2.0**32


def _u128_to_floats(v: int) -> list[float]:
    return [float((v >> (32 * i)) & 0xFFFFFFFF) for i in range(4)]


def _floats_to_u128(x: np.ndarray) -> int:
    return sum(int(x[i]) << (32 * i) for i in range(4))


class CdprPlant:
    """CDPR plant: platform (Eq. 6), Kelvin-Voigt cables (Eq. 7), winches with servo drives (Eq. 8),
    force sensors. See the module docstring for the equations.

    Parameters
    ----------
    robot : nominal robot (default: the shipped IPAnema Mini). Its ``[model_errors]``,
        ``[drive]``, ``[sensor]`` tables are used unless overridden here.
    x0 : (6,) pose [r; phi] whose nominal IK lengths are the initial command (default origin).
    errors : ModelErrors, a preset name ("none", "table2") or None (robot file).
    drive, sensor : parameter sets (default: robot file, else the documented defaults).
    kinematics : "pulley" (default) or "point", used for the true plant and the calibration.
    internal_step : maximum internal (ROS2) step, s; each step(dt) uses ceil(dt / internal_step)
        equal substeps.

    Inputs (attributes, validated on assignment and at each step): ``l_cmd`` (m,) m,
    ``f_cmd`` (m,) N, ``payload_mass`` kg, ``payload_offset`` (3,) m in K_p, ``w_ext`` (6,)
    [N, N m] in K0, ``actuation`` (0 position, 1 force).
    Outputs (read-only arrays): ``f`` measured forces, ``f_true``, ``l`` true cable lengths,
    ``theta``, ``r``, ``phi``, ``v``, ``omega``, ``g_xyz`` (Eq. 22 from ``f`` and the true cable
    directions), ``tau`` (paper sign, N m), ``time``.
    """

    force_limit_diverged = 1.0e4  # N; a cable force beyond this is treated as divergence
    # A cable counts as taut in the W matrix while its unclipped force exceeds -w_slack_margin (N).
    # Overestimating the stiffness in W is harmless (the W-method stays 2nd order, more damped);
    # underestimating it for a cable that re-tensions within the step makes the stiff spring
    # explicit and chatters at the slack boundary.
    w_slack_margin = 5.0

    def __init__(
        self,
        robot: Robot | None = None,
        *,
        x0: np.ndarray | None = None,
        errors: ModelErrors | str | None = None,
        drive: DriveParams | None = None,
        sensor: SensorParams | None = None,
        kinematics: str = "pulley",
        internal_step: float = 5.0e-4,
    ) -> None:
        self.robot = robot = robot if robot is not None else ipanema_mini()
        if kinematics not in KINEMATIC_MODELS:
            raise PlantParameterError(
                f"parameter 'kinematics' must be one of {KINEMATIC_MODELS}, got {kinematics!r}"
            )
        self.kinematics = kinematics
        if isinstance(errors, str):
            errors = preset_errors(errors, robot)
        self.errors = errors if errors is not None else errors_from_robot(robot)
        self.drive = (drive if drive is not None else drive_from_robot(robot)).validated()
        self.sensor = (sensor if sensor is not None else sensor_from_robot(robot)).validated(
            robot.m
        )
        if not (isinstance(internal_step, float | int) and internal_step > 0.0) or not (
            math.isfinite(internal_step)
        ):
            raise PlantParameterError(
                f"parameter 'internal_step' must be a finite number > 0 s, got {internal_step!r}"
            )
        self.internal_step = float(internal_step)
        self._fractions: dict[int, list[float]] = {}
        self.true_robot = true = self.errors.true_robot(robot)
        _, e_zero = self.errors.arrays(robot.m)
        self.calib = calibration(robot, kinematics)
        m = self.m = robot.m
        self.n_y = 12 + 3 * m

        # ---- constants of the hot path ----
        self._aT = np.ascontiguousarray(true.a.T)
        self._bT = np.ascontiguousarray(true.b.T)
        self._ewT = np.ascontiguousarray(true.swivel_axis.T)
        self._rp = true.pulley_radius.copy()
        self._rp2 = self._rp**2
        self._point = kinematics == "point" or not np.any(self._rp)
        ew = true.swivel_axis
        zax = np.all(ew[:, :2] == 0.0)
        self._zaxis = ew[:, 2].copy() if zax else None
        self._zneg = -ew[:, 2].copy()
        self._kp = self.drive.kp
        self._i1 = np.array([1, 2, 0])  # cross product (R b) x u, rows y z x / z x y
        self._i2 = np.array([2, 0, 1])
        self._k = true.k_c
        self._eta = true.eta
        self._rw = true.winch_radius
        self._nu = true.winch_friction
        self._J = true.winch_inertia
        self._tmax = self.drive.torque_limit or true.torque_limit
        self._off = self.calib.delta + e_zero  # unstrained length = l_ref + _off
        self._gvec = true.gravity.astype(float)
        self._lo = true.a.min(axis=0).tolist()
        self._hi = true.a.max(axis=0).tolist()
        if self.sensor.filter_tau > 0.0 or self.sensor.noise_std > 0.0:
            self._sensor_active = True
        else:
            self._sensor_active = False
        self._bias = np.broadcast_to(np.asarray(self.sensor.bias, float), (m,)).copy()

        x0 = np.zeros(6) if x0 is None else np.asarray(x0, dtype=float)
        if x0.shape != (6,) or not np.all(np.isfinite(x0)):
            raise PlantParameterError(f"parameter 'x0' must be 6 finite values, got {x0!r}")
        self.x0 = x0
        # inputs
        self._l_cmd = np.zeros(m)
        self._f_cmd = np.zeros(m)
        self._payload_mass = 0.0
        self._payload_offset = np.zeros(3)
        self._w_ext = np.zeros(6)
        self._actuation = int(self.drive.actuation)
        self.reset()

    # ------------------------------------------------------------------ inputs
    def _vec(self, name: str, value: np.ndarray, n: int) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.shape != (n,):
            raise PlantInputError(f"input '{name}' must have shape ({n},), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise PlantInputError(f"input '{name}' must be finite, got {arr}")
        return arr

    @property
    def l_cmd(self) -> np.ndarray:
        """Commanded (geometric, nominal) cable lengths, m (actuation 0)."""
        return self._l_cmd

    @l_cmd.setter
    def l_cmd(self, value: np.ndarray) -> None:
        arr = self._vec("l_cmd", value, self.m)
        if np.any(arr <= 0.0):
            raise PlantInputError(f"input 'l_cmd' must be > 0 m, got {arr}")
        self._l_cmd[:] = arr

    @property
    def f_cmd(self) -> np.ndarray:
        """Commanded cable forces, N (actuation 1)."""
        return self._f_cmd

    @f_cmd.setter
    def f_cmd(self, value: np.ndarray) -> None:
        self._f_cmd[:] = self._vec("f_cmd", value, self.m)

    @property
    def payload_mass(self) -> float:
        """Point mass placed on the platform, kg (>= 0)."""
        return self._payload_mass

    @payload_mass.setter
    def payload_mass(self, value: float) -> None:
        v = float(value)
        if not math.isfinite(v) or v < 0.0:
            raise PlantInputError(f"input 'payload_mass' must be finite and >= 0 kg, got {value}")
        if v != self._payload_mass:
            self._payload_mass = v
            self._mass_props()

    @property
    def payload_offset(self) -> np.ndarray:
        """Payload position in the platform frame K_p, m."""
        return self._payload_offset

    @payload_offset.setter
    def payload_offset(self, value: np.ndarray) -> None:
        arr = self._vec("payload_offset", value, 3)
        if np.any(arr != self._payload_offset):
            self._payload_offset[:] = arr
            self._mass_props()

    @property
    def w_ext(self) -> np.ndarray:
        """External wrench [force N; moment N m about the platform origin] in K0."""
        return self._w_ext

    @w_ext.setter
    def w_ext(self, value: np.ndarray) -> None:
        self._w_ext[:] = self._vec("w_ext", value, 6)

    @property
    def actuation(self) -> int:
        """0: position mode (l_cmd), 1: force mode (f_cmd)."""
        return self._actuation

    @actuation.setter
    def actuation(self, value: int) -> None:
        if value not in (POSITION_MODE, FORCE_MODE):
            raise PlantInputError(f"input 'actuation' must be 0 or 1, got {value!r}")
        self._actuation = int(value)

    def _check_inputs(self) -> None:
        s = (
            float(self._l_cmd.sum())
            + float(self._f_cmd.sum())
            + float(self._w_ext.sum())
            + self._payload_mass
            + float(self._payload_offset.sum())
        )
        if not math.isfinite(s):
            for name in ("l_cmd", "f_cmd", "w_ext", "payload_offset"):
                if not np.all(np.isfinite(getattr(self, "_" + name))):
                    raise PlantInputError(f"input '{name}' must be finite")
            raise PlantInputError("input 'payload_mass' must be finite")
        if self._l_cmd.min() <= 0.0:
            raise PlantInputError(f"input 'l_cmd' must be > 0 m, got {self._l_cmd}")
        if self._payload_mass < 0.0:
            raise PlantInputError("input 'payload_mass' must be >= 0 kg")

    # ------------------------------------------------------------ mass properties
    def _mass_props(self) -> None:
        """m_t, c_t (K_p), I_O (K_p, about the origin) and the body-frame mass matrix."""
        t = self.true_robot
        mp, c = t.mass, t.center_of_mass
        mq, o = self._payload_mass, self._payload_offset
        m_t = mp + mq
        c_t = (mp * c + mq * o) / m_t
        eye = np.eye(3)
        I_O = t.inertia + mp * (c @ c * eye - np.outer(c, c)) + mq * (o @ o * eye - np.outer(o, o))
        cx = np.array([[0.0, -c_t[2], c_t[1]], [c_t[2], 0.0, -c_t[0]], [-c_t[1], c_t[0], 0.0]])
        Mb = np.zeros((6, 6))
        Mb[:3, :3] = m_t * eye
        Mb[:3, 3:] = -m_t * cx
        Mb[3:, :3] = m_t * cx
        Mb[3:, 3:] = I_O
        self._m_t = m_t
        self._c_t = c_t.tolist()
        self._I_O = I_O
        self._I_Ol = I_O.tolist()
        self._Mb = Mb
        self._Mbinv = np.linalg.inv(Mb)

    # --------------------------------------------------------------- geometry
    def _geometry(self, y: np.ndarray) -> tuple:
        """Kinematics of the true plant at state y: (R, RbT, uT, l, AT, nperp, rho2)."""
        ph = y[3:6].tolist()
        ca, sa = math.cos(ph[0]), math.sin(ph[0])
        cb, sb = math.cos(ph[1]), math.sin(ph[1])
        cc, sc = math.cos(ph[2]), math.sin(ph[2])
        Rl = [
            [cb * cc, -cb * sc, sb],
            [ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb],
            [sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb],
        ]
        R = np.array(Rl)
        RbT = R @ self._bT
        pT = RbT - self._aT
        pT += y[0:3, None]
        AT = np.empty((6, self.m))
        uT = AT[:3]
        if self._point:
            l = np.sqrt((pT * pT).sum(0))
            np.divide(pT, -l, out=uT)
            nperp = rho2 = None
        elif self._zaxis is not None:
            # swivel axes +-z: e_u in the xy plane (fast path of the general branch below)
            rp = self._rp
            px, py, pz = pT
            nperp = np.hypot(px, py)
            wu = nperp - rp
            vw = pz * self._zaxis
            rho2 = wu * wu + pz * pz
            lfree = np.sqrt(rho2 - self._rp2)
            sphi = wu * lfree + vw * rp
            cphi = vw * lfree - wu * rp
            l = rp * np.arctan2(sphi, cphi) + lfree
            sn = sphi / (-rho2 * nperp)
            np.multiply(sn, px, out=uT[0])
            np.multiply(sn, py, out=uT[1])
            np.multiply(cphi, self._zneg / rho2, out=uT[2])
        else:
            ewT = self._ewT
            rp = self._rp
            vw = (pT * ewT).sum(0)
            pp = pT - vw * ewT
            nperp = np.sqrt((pp * pp).sum(0))
            wu = nperp - rp
            rho2 = wu * wu + vw * vw
            lfree = np.sqrt(rho2 - self._rp2)
            sphi = (wu * lfree + vw * rp) / rho2
            cphi = (vw * lfree - wu * rp) / rho2
            l = rp * np.arctan2(sphi, cphi) + lfree
            np.multiply(sphi / (-nperp), pp, out=uT)
            uT -= cphi * ewT
        AT[3:] = RbT[self._i1] * uT[self._i2]
        AT[3:] -= RbT[self._i2] * uT[self._i1]
        return Rl, R, uT, l, AT, nperp, rho2, (ca, sa, cb, sb)

    def _cable_forces(self, y: np.ndarray, geo: tuple) -> tuple:
        """(f, f_raw, L0, inv L0, elongation rate) at y (Eq. 7)."""
        m = self.m
        L0 = self._rw * y[12 : 12 + m]
        inv = 1.0 / L0
        erate = -(y[6:12] @ geo[4]) - self._rw * y[12 + m : 12 + 2 * m]
        fraw = (self._k * (geo[3] - L0) + self._eta * erate) * inv
        return np.maximum(fraw, 0.0), fraw, L0, inv, erate

    # ----------------------------------------------------------- derivative
    def begin_interval(self, dt: float) -> None:
        """Fix the drive setpoint of the communication interval [t, t + dt] from the previous and
        the current command (linear interpolation and slope feedforward, DriveParams)."""
        self._t0 = self._time
        self._T = dt
        if self.drive.interpolate:
            self._dl = self._l_cmd - self._l_prev
            self._thd_ff = self._dl / (dt * self._rw)
            self._lbase = (self._l_prev + self._off) / self._rw
        else:
            self._dl = None
            self._thd_ff = 0.0
            self._lbase = (self._l_cmd + self._off) / self._rw

    def _deriv(self, t: float, y: np.ndarray, geo: tuple, out: np.ndarray) -> tuple:
        """dy/dt into ``out``; returns force and drive data for the W matrix."""
        m = self.m
        f, fraw, L0, inv, erate = self._cable_forces(y, geo)
        Rl, R, uT, l, AT = geo[:5]
        W = AT @ f
        # ---- platform, body frame (constant mass matrix) ----
        Wl = W.tolist()
        we = self._w_ext.tolist()
        mt = self._m_t
        g0, g1, g2 = (self._gvec * mt).tolist()
        c0, c1, c2 = self._c_t
        # rho = R c_t
        r0 = Rl[0][0] * c0 + Rl[0][1] * c1 + Rl[0][2] * c2
        r1 = Rl[1][0] * c0 + Rl[1][1] * c1 + Rl[1][2] * c2
        r2 = Rl[2][0] * c0 + Rl[2][1] * c1 + Rl[2][2] * c2
        F0, F1, F2 = Wl[0] + g0 + we[0], Wl[1] + g1 + we[1], Wl[2] + g2 + we[2]
        M0 = Wl[3] + r1 * g2 - r2 * g1 + we[3]
        M1 = Wl[4] + r2 * g0 - r0 * g2 + we[4]
        M2 = Wl[5] + r0 * g1 - r1 * g0 + we[5]
        w0, w1, w2 = y[9:12].tolist()
        # to body frame: x_b = R^T x
        (Fb, Mbd, wb) = (R.T @ np.array([[F0, M0, w0], [F1, M1, w1], [F2, M2, w2]])).T.tolist()
        # centripetal m_t wb x (wb x c), gyroscopic wb x (I_O wb)
        a0 = wb[1] * c2 - wb[2] * c1
        a1 = wb[2] * c0 - wb[0] * c2
        a2 = wb[0] * c1 - wb[1] * c0
        I = self._I_Ol
        h0 = I[0][0] * wb[0] + I[0][1] * wb[1] + I[0][2] * wb[2]
        h1 = I[1][0] * wb[0] + I[1][1] * wb[1] + I[1][2] * wb[2]
        h2 = I[2][0] * wb[0] + I[2][1] * wb[1] + I[2][2] * wb[2]
        q = np.array(
            [
                Fb[0] - mt * (wb[1] * a2 - wb[2] * a1),
                Fb[1] - mt * (wb[2] * a0 - wb[0] * a2),
                Fb[2] - mt * (wb[0] * a1 - wb[1] * a0),
                Mbd[0] - (wb[1] * h2 - wb[2] * h1),
                Mbd[1] - (wb[2] * h0 - wb[0] * h2),
                Mbd[2] - (wb[0] * h1 - wb[1] * h0),
            ]
        )
        acc_b = self._Mbinv @ q
        out[6:9] = R @ acc_b[:3]
        out[9:12] = R @ acc_b[3:]
        out[0:3] = y[6:9]
        # dphi/dt = E^-1 omega
        ca, sa, cb, sb = geo[7]
        dc = (-sa * w1 + ca * w2) / cb
        out[3] = w0 - sb * dc
        out[4] = ca * w1 + sa * w2
        out[5] = dc
        # ---- winch and drive ----
        th = y[12 : 12 + m]
        thd = y[12 + m : 12 + 2 * m]
        out[12 : 12 + m] = thd
        dr = self.drive
        rw = self._rw
        if self._actuation == POSITION_MODE:
            if self._dl is not None:
                thref = self._lbase + self._dl * ((t - self._t0) / (self._T * rw))
            else:
                thref = self._lbase
            eth = thref - th
            ew = dr.kp * eth
            ew += self._thd_ff
            ew -= thd
            tu = dr.kv * ew + dr.ki * y[12 + 2 * m :]
            if dr.k_theta:
                tu += dr.k_theta * eth
            tau = np.minimum(np.maximum(tu, -self._tmax), self._tmax)
            sat = tau != tu
            if sat.any():
                out[12 + 2 * m :] = np.where(sat & (ew * tu > 0.0), 0.0, ew)
            else:
                out[12 + 2 * m :] = ew
            Jw = self._J
        else:
            tu = -rw * self._f_cmd + dr.friction_comp * self._nu * thd
            tau = np.minimum(np.maximum(tu, -self._tmax), self._tmax)
            sat = tau != tu
            out[12 + 2 * m :] = 0.0
            Jw = self._J * (1.0 - dr.inertia_comp)
        out[12 + m : 12 + 2 * m] = (rw * f - self._nu * thd + tau) / Jw
        return f, fraw, L0, inv, erate, sat, tau, Jw

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """The continuous equations dy/dt = F(t, y) within the current communication interval
        (after :meth:`begin_interval`); for reference integrators such as scipy's Radau."""
        out = np.empty(self.n_y)
        self._deriv(t, y, self._geometry(y), out)
        return out

    # ------------------------------------------------------------ W matrix
    def _prepare(self, a: float, y: np.ndarray, geo: tuple, d: tuple) -> tuple:
        """Data of the structured W (module docstring) for (I - a W) k = b."""
        f, fraw, L0, inv, erate, sat, tau, Jw = d
        dr = self.drive
        rw = self._rw
        taut = fraw > -self.w_slack_margin
        kL = self._k * inv
        eL = self._eta * inv
        cth = (self._k * geo[3] + self._eta * erate) * rw * inv * inv
        if self._actuation == POSITION_MODE:
            kk = dr.kv * dr.kp + dr.k_theta
            c1 = -kk - dr.ki * a * dr.kp
            D = kk * a + dr.kv + dr.ki * (a * a * dr.kp + a)
            if sat.any():
                ok = ~sat
                c1 = np.where(ok, c1, 0.0)
                c2 = np.where(ok, dr.ki, 0.0)
                D = np.where(ok, D, 0.0)
                zc = np.where(ok, a, 0.0)
            else:
                c2 = dr.ki
                zc = a
        else:
            c1 = 0.0
            c2 = 0.0
            D = np.where(sat, 0.0, -dr.friction_comp * self._nu)
            zc = 0.0
        invW = 1.0 / (1.0 + a * (self._nu + D) / Jw)
        gW = (a * rw / Jw) * invW
        Q = a * cth + eL * rw
        rho = np.where(taut, 1.0 / (1.0 + Q * gW), 0.0)
        Keff = rho * (a * kL + eL)
        R = geo[1]
        T = np.zeros((6, 6))
        T[:3, :3] = R
        T[3:, 3:] = R
        M0 = T @ self._Mb @ T.T
        AT = geo[4]
        S = M0 + a * ((AT * Keff) @ AT.T)
        Sinv = np.linalg.inv(S)
        ca, sa, cb, sb = geo[7]
        E = np.array([[1.0, 0.0, sb], [0.0, ca, -sa * cb], [0.0, sa, ca * cb]])
        Einv = np.array(
            [[1.0, -sb * -sa / cb, -sb * ca / cb], [0.0, ca, sa], [0.0, -sa / cb, ca / cb]]
        )
        ATE = AT.copy()
        ATE[3:] = E.T @ AT[3:]  # A [b_r; E b_phi] = [b_r; b_phi] @ ATE
        aJi = (a / Jw) * invW
        return (
            a,
            AT,
            ATE,
            Sinv @ M0,
            a * (Sinv @ AT),
            a * Einv,
            aJi * c1,
            aJi * c2,
            invW,
            gW,
            -rho * Q,
            -rho * kL,
            -rho * cth,
            Keff,
            zc,
        )

    def _solve(self, b: np.ndarray, P: tuple) -> np.ndarray:
        """k with (I - a W) k = b (elimination of the module docstring)."""
        a, AT, ATE, SM, SA, aEinv, cb1, cb2, invW, gW, nrQ, nrkL, nrcth, Keff, zc = P
        m = self.m
        bth = b[12 : 12 + m]
        bthd = b[12 + m : 12 + 2 * m]
        bz = b[12 + 2 * m :]
        beta = bthd * invW + cb1 * bth + cb2 * bz
        Fb = nrkL * (b[0:6] @ ATE) + nrcth * bth + nrQ * beta
        kvw = SM @ b[6:12] + SA @ Fb
        k = np.empty(self.n_y)
        kthd = k[12 + m : 12 + 2 * m]
        np.multiply(gW, Fb - Keff * (kvw @ AT), out=kthd)
        kthd += beta
        kth = k[12 : 12 + m]
        np.multiply(a, kthd, out=kth)
        kth += bth
        k[0:3] = b[0:3] + a * kvw[:3]
        k[3:6] = b[3:6] + aEinv @ kvw[3:]
        k[6:12] = kvw
        k[12 + 2 * m :] = bz - zc * (self._kp * kth + kthd)
        return k

    def _grading(self, n: int) -> list[float]:
        """Substep fractions of a communication step (n equal substeps)."""
        return [1.0 / n] * n

    def _f_t(self, sat: np.ndarray, a: float) -> np.ndarray | None:
        """gamma h df/dt (the explicit time dependence is the drive's interpolated setpoint),
        the term of the non-autonomous Rosenbrock method; None if zero."""
        if self._dl is None or self._actuation != POSITION_MODE:
            return None
        m = self.m
        dr = self.drive
        ff = self._thd_ff
        ft = np.zeros(self.n_y)
        dtau = ((dr.kv * dr.kp + dr.k_theta) / self._J) * ff
        dz = dr.kp * ff
        if sat.any():
            dtau = np.where(sat, 0.0, dtau)
            dz = np.where(sat, 0.0, dz)
        ft[12 + m : 12 + 2 * m] = a * dtau
        ft[12 + 2 * m :] = a * dz
        return ft

    # ---------------------------------------------------------------- stepping
    def step(self, dt: float) -> None:
        """Advance one communication step dt (s) with the current inputs.

        Raises PlantInputError (bad dt or inputs), PlantStepRejected (retry with a smaller step),
        PlantDivergedError or PlantStateError; on any of these the state is left unchanged.
        """
        if not (isinstance(dt, float | int) and math.isfinite(dt) and dt > 0.0):
            raise PlantInputError(f"step size 'dt' must be a finite number > 0 s, got {dt!r}")
        self._check_inputs()
        n_sub = max(1, math.ceil(dt / self.internal_step - 1e-9))
        fr = self._fractions.get(n_sub)
        if fr is None:
            fr = self._fractions[n_sub] = self._grading(n_sub)
        y = self._y
        geo = self._geo
        t = self._time
        self.begin_interval(dt)
        k1 = np.empty(self.n_y)
        dy2 = np.empty(self.n_y)
        P = None
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            for frac in fr:
                h = dt * frac
                a = GAMMA * h
                d = self._deriv(t, y, geo, k1)
                if P is None:  # W of the step start, reused by all substeps (W-method)
                    P = self._prepare(a, y, geo, d)
                ft = self._f_t(d[5], a)
                if ft is not None:
                    k1 += ft
                k1 = self._solve(k1, P)
                y2 = y + h * k1
                self._deriv(t + h, y2, self._geometry(y2), dy2)
                dy2 -= 2.0 * k1
                if ft is not None:
                    dy2 -= ft
                k2 = self._solve(dy2, P)
                ynew = y + h * (1.5 * k1 + 0.5 * k2)
                err = (0.5 * h) * (k1 + k2)
                errn = float(np.max(np.abs(err) * self._err_scale))
                if not (errn < 1.0):  # also catches NaN
                    raise PlantStepRejected(
                        f"integration step rejected at t = {t:.6g} s (h = {h:.3g} s, scaled "
                        f"local error {errn:.3g}); the state was kept at the start of the "
                        "step, retry with a smaller dt or internal_step"
                    )
                y = ynew
                t += h
                geo = self._geometry(y)
                k1 = np.empty(self.n_y)
            fd = self._cable_forces(y, geo)
        self._check_state(y, geo, fd[0], fd[2])
        self._y = y
        self._geo = geo
        self._fd = fd
        self._time = self._t0 + dt
        self._l_prev[:] = self._l_cmd
        self._update_sensor(dt)

    def _check_state(self, y: np.ndarray, geo: tuple, f: np.ndarray, L0: np.ndarray) -> None:
        if not math.isfinite(float(y.sum()) + float(f.sum())):
            raise PlantDivergedError(
                f"integration diverged at t = {self._time:.6g} s (non-finite state); state kept "
                "at the start of the step"
            )
        fmax = float(f.max())
        if fmax > self.force_limit_diverged:
            raise PlantDivergedError(
                f"integration diverged at t = {self._time:.6g} s: cable force {fmax:.3g} N "
                f"exceeds {self.force_limit_diverged:.3g} N"
            )
        r = y[0:3].tolist()
        for i in range(3):
            if not self._lo[i] < r[i] < self._hi[i]:
                raise PlantStateError(
                    f"platform left the frame at t = {self._time:.6g} s: r = {np.round(r, 4)} m "
                    f"outside [{self._lo}, {self._hi}]"
                )
        if L0.min() <= 0.0:
            raise PlantStateError("unstrained cable length r_w theta became <= 0")
        if abs(math.cos(float(y[4]))) < 1e-3:
            raise PlantStateError("platform pitch reached the Cardan singularity (+-90 deg)")
        if geo[5] is not None and (geo[5].min() < 1e-9 or np.any(geo[6] <= self._rp2)):
            raise PlantStateError("pulley kinematics undefined: a distal anchor reached a pulley")

    def _update_sensor(self, dt: float) -> None:
        f_true = self._fd[0]
        if not self._sensor_active:
            np.add(f_true, self._bias, out=self._f_meas)
            return
        raw = f_true + self._bias
        if self.sensor.noise_std > 0.0:
            raw += self.sensor.noise_std * self._rng.standard_normal(self.m)
        if self.sensor.filter_tau > 0.0:
            alpha = 1.0 - math.exp(-dt / self.sensor.filter_tau)
            self._f_meas += alpha * (raw - self._f_meas)
        else:
            self._f_meas[:] = raw

    # ---------------------------------------------------------------- reset
    def reset(self, l_cmd: np.ndarray | None = None) -> None:
        """Start at rest in the static equilibrium of the TRUE plant for the command ``l_cmd``
        (default: the nominal IK lengths at x0), with the current payload and w_ext.

        The drive holds theta at its target exactly (integral action) with z giving the holding
        torque -r_w f (or, with ki = 0, at the proportional offset that produces it); f_cmd is
        set to the equilibrium forces; time 0; sensor filter settled; RNG reseeded.
        """
        m = self.m
        if l_cmd is None:
            l_cmd = inverse_kinematics(self.robot, self.x0, self.kinematics).l
        self.l_cmd = l_cmd
        self._mass_props()
        dr = self.drive
        rw = self._rw
        th_ref = (self._l_cmd + self._off) / rw
        L0 = th_ref * rw
        kk = dr.kv * dr.kp + dr.k_theta
        if self._actuation == POSITION_MODE and dr.ki == 0.0 and kk == 0.0:
            raise PlantParameterError(
                "drive parameters kv * kp + k_theta = 0 and ki = 0: the drive cannot hold the "
                "cable tension in position mode"
            )
        x = self.x0.copy()
        for _ in range(50 if (dr.ki == 0.0 and self._actuation == POSITION_MODE) else 1):
            x, f = static_equilibrium(
                self.true_robot,
                L0,
                x,
                self.kinematics,
                extra_mass=self._payload_mass,
                extra_offset=self._payload_offset,
                w_ext=self._w_ext,
            )
            if dr.ki == 0.0 and self._actuation == POSITION_MODE:
                # kk (th_ref - th) = -r_w f: series spring of drive and cable. Newton-like
                # update with the per-cable slope d(L0_new)/d(L0) = -r_w^2 k_c / (L0 kk).
                L0_new = rw * (th_ref + rw * f / kk)
                if np.max(np.abs(L0_new - L0)) < 1e-15:
                    break
                L0 = L0 + (L0_new - L0) / (1.0 + rw * rw * self._k / (L0 * kk))
        if np.any(rw * f > self._tmax):
            raise PlantStateError(
                f"initial cable forces {np.round(f, 2)} N need more than the drive torque limit "
                f"{self._tmax} N m"
            )
        y = np.zeros(self.n_y)
        y[0:6] = x
        y[12 : 12 + m] = L0 / rw
        if dr.ki > 0.0:
            y[12 + 2 * m :] = -rw * f / dr.ki
        self._y = y
        self._time = 0.0
        self._l_prev = self._l_cmd.copy()
        self._f_cmd[:] = f
        self._err_scale = self._error_scales()
        self._geo = self._geometry(y)
        self._fd = self._cable_forces(y, self._geo)
        self._rng = np.random.Generator(np.random.PCG64(self.sensor.seed))
        self._f_meas = self._fd[0] + self._bias
        self.begin_interval(self.robot.cycle_time)

    def _error_scales(self) -> np.ndarray:
        """1 / tolerated local error per state for step rejection (generous: only steps that are
        clearly unresolved are rejected). r 10 mm, phi 0.1 rad, v 10 m/s, omega 100 rad/s,
        theta 1 rad (10 mm of cable), dtheta 1e4 rad/s, z 10 rad."""
        m = self.m
        s = np.empty(self.n_y)
        s[0:3] = 1e-2
        s[3:6] = 1e-1
        s[6:9] = 10.0
        s[9:12] = 100.0
        s[12 : 12 + m] = 1.0
        s[12 + m : 12 + 2 * m] = 1e4
        s[12 + 2 * m :] = 10.0
        return 1.0 / s

    # ---------------------------------------------------------------- state
    def state_layout(self) -> dict[str, slice]:
        """Names and slices of :meth:`get_state`'s array."""
        m, ny = self.m, self.n_y
        names = [
            ("time", 1),
            ("r", 3),
            ("phi", 3),
            ("v", 3),
            ("omega", 3),
            ("theta", m),
            ("dtheta", m),
            ("z", m),
            ("l_prev", m),
            ("f_meas", m),
            ("l_cmd", m),
            ("f_cmd", m),
            ("payload_mass", 1),
            ("payload_offset", 3),
            ("w_ext", 6),
            ("actuation", 1),
            ("rng", 10),
        ]
        out, i = {}, 0
        for name, n in names:
            out[name] = slice(i, i + n)
            i += n
        assert out["z"].stop == 1 + ny
        return out

    def get_state(self) -> np.ndarray:
        """The full internal state as one float64 array (layout: :meth:`state_layout`): time,
        integrator states y, drive setpoint memory l_prev, sensor filter output, inputs, and the
        PCG64 noise generator state (128-bit words split into exact 32-bit chunks)."""
        st = self._rng.bit_generator.state
        rng = (
            _u128_to_floats(st["state"]["state"])
            + _u128_to_floats(st["state"]["inc"])
            + [float(st["has_uint32"]), float(st["uinteger"])]
        )
        return np.concatenate(
            [
                [self._time],
                self._y,
                self._l_prev,
                self._f_meas,
                self._l_cmd,
                self._f_cmd,
                [self._payload_mass],
                self._payload_offset,
                self._w_ext,
                [float(self._actuation)],
                rng,
            ]
        )

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from :meth:`get_state` (same model configuration)."""
        state = np.asarray(state, dtype=float)
        L = self.state_layout()
        if state.shape != (L["rng"].stop,):
            raise PlantInputError(
                f"set_state: state must have shape ({L['rng'].stop},), got {state.shape}"
            )
        self._time = float(state[0])
        self._y = state[1 : 1 + self.n_y].copy()
        self._l_prev = state[L["l_prev"]].copy()
        self._f_meas = state[L["f_meas"]].copy()
        self._l_cmd[:] = state[L["l_cmd"]]
        self._f_cmd[:] = state[L["f_cmd"]]
        self._payload_mass = float(state[L["payload_mass"]][0])
        self._payload_offset[:] = state[L["payload_offset"]]
        self._w_ext[:] = state[L["w_ext"]]
        self._actuation = int(state[L["actuation"]][0])
        rs = state[L["rng"]]
        bg = np.random.PCG64()
        bg.state = {
            "bit_generator": "PCG64",
            "state": {"state": _floats_to_u128(rs[0:4]), "inc": _floats_to_u128(rs[4:8])},
            "has_uint32": int(rs[8]),
            "uinteger": int(rs[9]),
        }
        self._rng = np.random.Generator(bg)
        self._mass_props()
        self._geo = self._geometry(self._y)
        self._fd = self._cable_forces(self._y, self._geo)

    # ---------------------------------------------------------------- outputs
    @property
    def time(self) -> float:
        """Simulation time, s."""
        return self._time

    @property
    def y(self) -> np.ndarray:
        """Copy of the continuous state vector (module docstring)."""
        return self._y.copy()

    @property
    def f(self) -> np.ndarray:
        """Measured cable forces, N (sensor model)."""
        return self._f_meas.copy()

    @property
    def f_true(self) -> np.ndarray:
        """True cable forces (Eq. 7), N."""
        return self._fd[0].copy()

    @property
    def l(self) -> np.ndarray:  # noqa: E743 - the paper's symbol
        """True geometric cable lengths, m."""
        return self._geo[3].copy()

    @property
    def theta(self) -> np.ndarray:
        """Winch angles, rad (r_w theta = unstrained length)."""
        return self._y[12 : 12 + self.m].copy()

    @property
    def r(self) -> np.ndarray:
        """Platform position, m (K0)."""
        return self._y[0:3].copy()

    @property
    def phi(self) -> np.ndarray:
        """Platform Cardan XYZ angles, rad."""
        return self._y[3:6].copy()

    @property
    def v(self) -> np.ndarray:
        """Platform velocity, m/s (K0)."""
        return self._y[6:9].copy()

    @property
    def omega(self) -> np.ndarray:
        """Platform angular velocity, rad/s (K0)."""
        return self._y[9:12].copy()

    @property
    def u(self) -> np.ndarray:
        """(m, 3) true unit cable directions (platform towards anchor)."""
        return self._geo[2].T.copy()

    @property
    def AT(self) -> np.ndarray:
        """(6, m) true structure matrix (Eq. 2)."""
        return self._geo[4].copy()

    @property
    def g_xyz(self) -> np.ndarray:
        """g_xyz = -sum_i u_i f_i (Eq. 22) from the measured forces and true directions, N."""
        return -(self._geo[2] @ self._f_meas)

    @property
    def tau(self) -> np.ndarray:
        """Drive torques in the paper's sign (positive reeling in, Eq. 8), N m."""
        d = self._deriv(self._time, self._y, self._geo, np.empty(self.n_y))
        return -d[6]

    def energy(self) -> dict[str, float]:
        """Mechanical energy terms, J: platform kinetic, gravity potential (zero at r = 0 with the
        centre of mass at the origin), winch kinetic, cable springs (sum k_c max(0, l - L0)^2 /
        (2 L0), the potential of Eq. 7 at fixed L0), drive spring (k_theta (theta_ref - theta)^2
        / 2)."""
        y = self._y
        m = self.m
        R = self._geo[1]
        T = np.zeros((6, 6))
        T[:3, :3] = R
        T[3:, 3:] = R
        M0 = T @ self._Mb @ T.T
        vw = y[6:12]
        rho = R @ np.array(self._c_t)
        L0 = self._rw * y[12 : 12 + m]
        s = np.maximum(self._geo[3] - L0, 0.0)
        Jw = (
            self._J
            if self._actuation == POSITION_MODE
            else self._J * (1.0 - self.drive.inertia_comp)
        )
        thref = (self._l_cmd + self._off) / self._rw
        return {
            "platform_kinetic": 0.5 * float(vw @ M0 @ vw),
            "gravity": -self._m_t * float(self._gvec @ (y[0:3] + rho)),
            "winch_kinetic": 0.5 * Jw * float(y[12 + m : 12 + 2 * m] @ y[12 + m : 12 + 2 * m]),
            "cable_spring": float(np.sum(self._k * s * s / (2.0 * L0))),
            "drive_spring": 0.5 * self.drive.k_theta * float(np.sum((thref - y[12 : 12 + m]) ** 2)),
        }

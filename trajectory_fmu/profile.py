r"""Straight-line point-to-point motion with a sin^2 acceleration profile (plain numpy, no FMI).

The pose ``x = [r; phi]`` (position in m, Cardan angles in rad, as in :mod:`cdpr.pose`) moves on
the straight line from ``x_start`` to ``x_goal``::

    x(t) = x_start + (s(t) / L) (x_goal - x_start),    L = |r_goal - r_start|

so the orientation is interpolated linearly in Cardan angles with the same path parameter and
reaches ``phi_goal`` exactly when the position reaches ``r_goal``. ``s`` is the distance travelled
by the platform's reference point (m).

Path profile ``s(t)``: rest at ``s = 0`` until ``t_start``, accelerate during ``T``, cruise at the
peak speed ``v_p`` during ``T_c``, decelerate during ``T``, then rest at ``s = L``. During
acceleration (``0 <= tau = t - t_start <= T``) the acceleration is a sin^2 pulse::

    a(tau) = a_max sin^2(pi tau / T)
    v(tau) = a_max (tau / 2 - T / (4 pi) sin(2 pi tau / T))
    s(tau) = a_max (tau^2 / 4 + T^2 / (8 pi^2) (cos(2 pi tau / T) - 1))

The mean acceleration is ``a_max / 2``, hence ``T = 2 v_p / a_max`` and the distance needed to
reach ``v_p`` is ``s(T) = v_p T / 2 = v_p^2 / a_max``. Deceleration is the mirror image
(``a(t) = -a_acc(t - t_dec)``). Jerk ``a_max pi / T sin(2 pi tau / T)`` vanishes at both ends of
each pulse, so acceleration is continuous and jerk is continuous: ``s`` is C^3 in time, which keeps
the plant free of the force steps a trapezoidal velocity profile would cause.

If ``L < 2 v_max^2 / a_max`` the speed ``v_max`` cannot be reached: there is no cruise phase and
the peak speed becomes ``v_p = sqrt(L a_max / 2)``.

With ``a_max = 27 m/s^2`` (Section 4.4 of the paper), reaching 1 m/s takes ``T = 74.07 ms`` and
``1 / 27 m = 37.04 mm``. The paper states 13.55 mm for 1 m/s at a maximal acceleration of
27 m/s^2; no profile can do that (even constant acceleration needs ``v^2 / (2 a) = 18.52 mm``),
so the paper's profile peaks higher than 27 m/s^2 or its 27 m/s^2 is a different measure.

Phases (``phase``): 0 resting before ``t_start``, 1 accelerating, 2 cruising, 3 decelerating,
4 stopped at the goal. Each phase holds on its half-open interval ``[begin, end)``; phase 2 is
skipped when there is no cruise, and a zero-length motion goes from 0 straight to 4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "DEFAULT_A_MAX",
    "PHASE_REST",
    "PHASE_ACCELERATING",
    "PHASE_CRUISING",
    "PHASE_DECELERATING",
    "PHASE_STOPPED",
    "PathSample",
    "PointToPoint",
    "acceleration_distance",
]

DEFAULT_A_MAX = 27.0  # m/s^2, Section 4.4
PHASE_REST, PHASE_ACCELERATING, PHASE_CRUISING, PHASE_DECELERATING, PHASE_STOPPED = range(5)


def acceleration_distance(v: float, a_max: float = DEFAULT_A_MAX) -> float:
    """Distance (m) the sin^2 profile needs to go from rest to ``v`` (m/s): ``v^2 / a_max``."""
    return v * v / a_max


@dataclass(frozen=True)
class PathSample:
    """The motion at one time: pose and its derivatives, path distance and phase."""

    x: np.ndarray  # (6,) pose [r (m); phi (rad)]
    xd: np.ndarray  # (6,) dx/dt
    xdd: np.ndarray  # (6,) d2x/dt2
    s: float  # distance travelled (m)
    sd: float  # path speed (m/s)
    sdd: float  # path acceleration (m/s^2)
    phase: int


@dataclass(frozen=True, eq=False)
class PointToPoint:
    """A rest-to-rest straight-line motion from ``x_start`` to ``x_goal`` (see module docstring).

    Raises ValueError for non-finite input, ``v_max <= 0`` or ``a_max <= 0``, or an orientation
    change without a position change (``v_max`` is a linear speed; a pure rotation has no
    distance to scale it by).
    """

    x_start: np.ndarray
    x_goal: np.ndarray
    v_max: float
    a_max: float = DEFAULT_A_MAX
    t_start: float = 0.0
    length: float = field(init=False)  # L (m)
    v_peak: float = field(init=False)  # v_p (m/s)
    t_acc: float = field(init=False)  # T (s), duration of acceleration and of deceleration
    t_cruise: float = field(init=False)  # T_c (s)

    def __post_init__(self) -> None:
        x0 = np.array(self.x_start, dtype=float)
        x1 = np.array(self.x_goal, dtype=float)
        if x0.shape != (6,) or x1.shape != (6,):
            raise ValueError(f"poses must have shape (6,), got {x0.shape} and {x1.shape}")
        for name, value in (("x_start", x0), ("x_goal", x1)):
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name} is not finite: {value.tolist()}")
        for name, value in (("v_max", self.v_max), ("a_max", self.a_max)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not math.isfinite(self.t_start):
            raise ValueError(f"t_start must be finite, got {self.t_start!r}")
        x0.flags.writeable = False
        x1.flags.writeable = False
        length = float(np.linalg.norm(x1[:3] - x0[:3]))
        if length == 0.0 and np.any(x1[3:] != x0[3:]):
            raise ValueError("an orientation change needs a position change (pure rotation)")
        v_peak = min(float(self.v_max), math.sqrt(length * self.a_max / 2.0))
        t_acc = 2.0 * v_peak / self.a_max
        t_cruise = max(0.0, (length - v_peak * t_acc) / v_peak) if v_peak > 0.0 else 0.0
        set_ = object.__setattr__  # frozen dataclass: derived fields are set once, here
        set_(self, "x_start", x0)
        set_(self, "x_goal", x1)
        set_(self, "length", length)
        set_(self, "v_peak", v_peak)
        set_(self, "t_acc", t_acc)
        set_(self, "t_cruise", t_cruise)

    @property
    def t_end(self) -> float:
        """Time at which the goal is reached and the motion stops (s)."""
        return self.t_start + 2.0 * self.t_acc + self.t_cruise

    @property
    def phase_times(self) -> tuple[float, float, float, float]:
        """Begin of phases 1, 2, 3, 4 (s); equal entries mark skipped phases."""
        t1 = self.t_start + self.t_acc
        t2 = t1 + self.t_cruise
        return self.t_start, t1, t2, t2 + self.t_acc

    def _accel_pulse(self, tau: float) -> tuple[float, float, float]:
        """(s, v, a) of the sin^2 acceleration pulse from rest, ``0 <= tau <= T``."""
        a_max, big_t = self.a_max, self.t_acc
        w = 2.0 * math.pi / big_t
        a = a_max * math.sin(0.5 * w * tau) ** 2
        v = a_max * (0.5 * tau - math.sin(w * tau) / (2.0 * w))
        s = a_max * (0.25 * tau * tau + (math.cos(w * tau) - 1.0) / (2.0 * w * w))
        return s, v, a

    def path(self, t: float) -> tuple[float, float, float, int]:
        """``(s, ds/dt, d2s/dt2, phase)`` at time ``t`` (s)."""
        t0, t1, t2, t3 = self.phase_times
        if t < t0:
            return 0.0, 0.0, 0.0, PHASE_REST
        if t >= t3:
            return self.length, 0.0, 0.0, PHASE_STOPPED
        if t < t1:
            s, v, a = self._accel_pulse(t - t0)
            return s, v, a, PHASE_ACCELERATING
        s1 = 0.5 * self.v_peak * self.t_acc
        if t < t2:
            return s1 + self.v_peak * (t - t1), self.v_peak, 0.0, PHASE_CRUISING
        tau = t - t2
        s, v, a = self._accel_pulse(tau)
        s2 = s1 + self.v_peak * self.t_cruise
        s_dec = min(s2 + self.v_peak * tau - s, self.length)
        return s_dec, self.v_peak - v, -a, PHASE_DECELERATING

    def sample(self, t: float) -> PathSample:
        """Pose, pose derivatives, path values and phase at time ``t`` (s)."""
        s, sd, sdd, phase = self.path(t)
        if self.length == 0.0:
            zero = np.zeros(6)
            return PathSample(self.x_start.copy(), zero, zero.copy(), 0.0, 0.0, 0.0, phase)
        direction = (self.x_goal - self.x_start) / self.length
        x = self.x_goal.copy() if phase == PHASE_STOPPED else self.x_start + s * direction
        return PathSample(x, sd * direction, sdd * direction, s, sd, sdd, phase)

    def pose(self, t: float) -> np.ndarray:
        """Desired pose x(t), shape (6,)."""
        return self.sample(t).x

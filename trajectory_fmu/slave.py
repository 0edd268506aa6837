"""The slave of ``Trajectory.fmu``: thin FMI glue over :mod:`trajectory_fmu.profile`.

Parameters ``x_start[1..6]``, ``x_goal[1..6]`` (m, m, m, rad, rad, rad), ``v_max`` (m/s),
``a_max`` (m/s2, default 27), ``t_start`` (s). Outputs ``x_des[1..6]``, ``s`` (m) and the Integer
``phase`` (0 rest, 1 accelerating, 2 cruising, 3 decelerating, 4 stopped). After
``fmi2DoStep(t, h)`` the outputs are the profile's values at ``t + h``; after initialization,
at the start time. The profile is exact at any time, so any step size is accepted.

The FMU's script is ``trajectory_fmu_slave.py``, which imports this class; script file names
must be unique in a process, since pythonfmu imports a script as a top-level module by its name.
"""

from __future__ import annotations

from typing import Any

from fmu_common import FmuSlave
from trajectory_fmu.profile import DEFAULT_A_MAX, PointToPoint

POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
# Default motion: trajectory 3 of the paper, r0 -> r3 (cdpr.R3, Eq. 21), at 1 m/s. Not imported
# from cdpr so that this FMU does not need to bundle it.
DEFAULT_GOAL = (-0.140, 0.150, -0.035, 0.0, 0.0, 0.0)


class Trajectory(FmuSlave):
    """Desired platform pose of a rest-to-rest straight-line motion (see profile.py)."""

    description = "Straight-line point-to-point platform trajectory with sin^2 acceleration"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_vector_parameter(
            "x_start", [0.0] * 6, unit=POSE_UNITS, description="start pose [r; Cardan angles]"
        )
        self.add_vector_parameter(
            "x_goal", DEFAULT_GOAL, unit=POSE_UNITS, description="goal pose [r; Cardan angles]"
        )
        self.add_parameter("v_max", 1.0, unit="m/s", description="peak path speed")
        self.add_parameter("a_max", DEFAULT_A_MAX, unit="m/s2", description="peak acceleration")
        self.add_parameter("t_start", 0.0, unit="s", description="time the motion starts")
        self.add_vector_output(
            "x_des", [0.0] * 6, unit=POSE_UNITS, description="desired pose [r; Cardan angles]"
        )
        self.add_output("s", 0.0, unit="m", description="distance travelled along the line")
        self.add_output(
            "phase",
            0,
            description="0 rest, 1 accelerating, 2 cruising, 3 decelerating, 4 stopped",
        )
        self.profile: PointToPoint | None = None

    def initialize(self, start_time: float) -> None:
        """Build the profile from the (now final) parameters and output the start-time values."""
        self.profile = PointToPoint(
            self.x_start.copy(), self.x_goal.copy(), self.v_max, self.a_max, self.t_start
        )
        self._output(start_time)

    def step(self, current_time: float, step_size: float) -> None:
        """Output the profile at the end of the step."""
        if self.profile is None:
            raise RuntimeError("fmi2DoStep before fmi2ExitInitializationMode")
        self._output(current_time + step_size)

    def _output(self, t: float) -> None:
        sample = self.profile.sample(t)
        self.x_des[:] = sample.x
        self.s = sample.s
        self.phase = sample.phase

    def get_internal_state(self) -> Any:
        """The profile is derived from fixed parameters, but save it so a restore is complete."""
        return self.profile

    def set_internal_state(self, state: Any) -> None:
        """Restore the profile object."""
        self.profile = state

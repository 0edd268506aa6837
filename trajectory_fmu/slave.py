"""The slave of ``Trajectory.fmu``: thin FMI glue over :mod:`trajectory_fmu.profile`.

Parameters ``x_start[1..6]``, ``x_goal[1..6]`` (m, m, m, rad, rad, rad), ``v_max`` (m/s),
``a_max`` (m/s2, default 27), ``t_start`` (s). Outputs ``x_des[1..6]``, ``s`` (m) and the Integer
``phase`` (0 rest, 1 accelerating, 2 cruising, 3 decelerating, 4 stopped). After
``fmi2DoStep(t, h)`` the outputs are the profile's values at ``t + h``; after initialization,
at the start time. The profile is exact at any time, so any step size is accepted.

In Initialization Mode (outputs read before ``fmi2ExitInitializationMode``, see
:class:`fmu_common.FmuSlave`) the outputs are those at the start time for the parameters set so
far.

The FMU's script is ``trajectory_fmu_slave.py``, which imports this class; script file names
must be unique in a process, since pythonfmu imports a script as a top-level module by its name.
"""

from __future__ import annotations

from typing import Any

from fmu_common import FmuSlave, built_robot
from trajectory_fmu.profile import PointToPoint

POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")


def default_motion() -> tuple[list[float], list[float], float, float]:
    """(x_start, x_goal, v_max, a_max) start values: the built robot's home, its default goal
    (``Robot.default_goal``, the robot file's ``[trajectory] goal``; the IPAnema Mini: r0 -> r3,
    trajectory 3 of Eq. 21) as spatial poses [r; Cardan angles] (a planar robot's z, a, b = 0),
    and the file's ``trajectory.v_max``, ``trajectory.a_max`` (default the paper's 1 m/s,
    27 m/s^2)."""
    robot = built_robot()
    start = robot.spatial_pose(robot.home)
    goal = robot.spatial_pose(robot.default_goal)
    return (
        [float(v) for v in start],
        [float(v) for v in goal],
        robot.trajectory_v_max,
        robot.trajectory_a_max,
    )


class Trajectory(FmuSlave):
    """Desired platform pose of a rest-to-rest straight-line motion (see profile.py)."""

    description = "Straight-line point-to-point platform trajectory with sin^2 acceleration"
    initial_dependencies = {
        name: ("x_start", "x_goal", "v_max", "a_max", "t_start") for name in ("x_des", "s", "phase")
    }

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        x_start, x_goal, v_max, a_max = default_motion()
        self.add_vector_parameter(
            "x_start",
            x_start,
            unit=POSE_UNITS,
            description="start pose [r; Cardan angles] (default: the robot's home)",
        )
        self.add_vector_parameter(
            "x_goal",
            x_goal,
            unit=POSE_UNITS,
            description="goal pose [r; Cardan angles] (default: the robot file's trajectory.goal)",
        )
        self.add_parameter("v_max", v_max, unit="m/s", description="peak path speed")
        self.add_parameter("a_max", a_max, unit="m/s2", description="peak acceleration")
        self.add_parameter("t_start", 0.0, unit="s", description="time the motion starts")
        self.add_vector_output(
            "x_des", x_start, unit=POSE_UNITS, description="desired pose [r; Cardan angles]"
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
        self.initial_outputs()

    def initial_outputs(self) -> None:
        """The profile of the parameters set so far, sampled at the start time."""
        self.profile = PointToPoint(
            self.x_start.copy(), self.x_goal.copy(), self.v_max, self.a_max, self.t_start
        )
        self._output(self.start_time)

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

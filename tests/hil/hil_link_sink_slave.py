"""Test-only ``HilLinkSink.fmu``: Boolean input ``f_valid`` and Integer input ``frames_lost``
(like the FCN controller's ``f_valid``), echoed as the outputs ``seen_valid`` and ``seen_lost``,
for the connection :func:`sims.hil.substitute.link_connections` adds."""

from __future__ import annotations

from typing import Any

from fmu_common import FmuSlave


class HilLinkSink(FmuSlave):
    """Echoes the socket FMU's link outputs."""

    description = "HIL test sink of f_valid and frames_lost"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_input("f_valid", True, description="the force frame of this step arrived")
        self.add_input("frames_lost", 0, description="frames lost so far")
        self.add_output("seen_valid", True, description="f_valid")
        self.add_output("seen_lost", 0, description="frames_lost")

    def initialize(self, start_time: float) -> None:
        """Echo the inputs."""
        self._echo()

    def step(self, current_time: float, step_size: float) -> None:
        """Echo the inputs."""
        self._echo()

    def _echo(self) -> None:
        self.seen_valid = bool(self.f_valid)
        self.seen_lost = int(self.frames_lost)

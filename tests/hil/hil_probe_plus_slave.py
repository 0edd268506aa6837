"""Test-only ``HilProbePlus.fmu``: ``HilProbe`` plus the parameter ``extra`` (same interface).

y = gain * u + offset + k (m); count = number of steps done; positive = y > 0. The String
parameter ``label`` and the Integer parameter ``fail_at`` (fail the step with that number,
0: never) exercise settings and peer-side model errors.
"""

from __future__ import annotations

from typing import Any

from fmu_common import FmuSlave


class HilProbePlus(FmuSlave):
    """A minimal model for the HIL tests."""

    description = "HIL test probe"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_parameter("gain", 2.0, description="gain")
        self.add_parameter("offset", 0.1, unit="m", description="offset")
        self.add_parameter("label", "probe", description="a String parameter")
        self.add_parameter("fail_at", 0, description="fail this step (0: never)")
        self.add_parameter("extra", 0.0, description="a parameter HilProbe does not have")
        self.add_input("u", 0.3, unit="m", description="Real input")
        self.add_input("k", 0, description="Integer input")
        self.add_output("y", 0.0, unit="m", description="gain * u + offset + k")
        self.add_output("count", 0, description="steps done")
        self.add_output("positive", False, description="y > 0")

    def initialize(self, start_time: float) -> None:
        """Outputs at the start time."""
        if not self.label:
            raise ValueError("label must not be empty")
        self._compute()

    def step(self, current_time: float, step_size: float) -> None:
        """One step."""
        self.count += 1
        if self.count == self.fail_at:
            raise RuntimeError(f"probe failure at step {self.count} as requested")
        self._compute()

    def _compute(self) -> None:
        self.y = self.gain * self.u + self.offset + self.k
        self.positive = self.y > 0.0

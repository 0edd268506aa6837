"""Test-only pythonfmu slave for the FMI shim tests (tests/fmu_common/test_shim.py).

``y`` integrates ``u`` over time. A step longer than ``max_step`` raises
:class:`fmu_common.StepRejected` (the shim must answer ``fmi2Discard``), a negative ``u`` raises
ValueError (the shim must answer ``fmi2Error``).
"""

from __future__ import annotations

from typing import Any

from fmu_common import FmuSlave, StepRejected


class ShimProbe(FmuSlave):
    """y(t) = integral of u; rejects steps longer than max_step; fails on u < 0."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_input("u", 1.0, unit="m", description="rate, must be >= 0")
        self.add_parameter("max_step", 0.1, unit="s", description="longest accepted step")
        self.add_output("y", 0.0, unit="m", description="integral of u")

    def initialize(self, start_time: float) -> None:
        """Start the integral at zero."""
        self.y = 0.0

    def step(self, current_time: float, step_size: float) -> None:
        """Reject long steps (before changing anything), fail on a negative input."""
        if step_size > self.max_step:
            raise StepRejected(f"step size {step_size} s > max_step {self.max_step} s")
        if self.u < 0.0:
            raise ValueError(f"u must be >= 0, got {self.u}")
        self.y += self.u * step_size

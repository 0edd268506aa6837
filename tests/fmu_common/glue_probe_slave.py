"""Test-only pythonfmu slave exercising the ``fmu_common.FmuSlave`` behaviours.

Built into ``GlueProbe.fmu`` by the ``glue_probe_fmu`` fixture (tests/conftest.py). Its output
depends on hidden internal state (a random generator and an accumulator array) that is not
visible through any FMI variable, so only a full state save/restore repeats a step exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fmu_common import FmuSlave


class GlueProbe(FmuSlave):
    """y = u + acc[0] with acc a random walk sampled every ``sample_time``; fails on u < 0."""

    sample_time = 0.01

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_input("u", 0.0, unit="m", description="input")
        self.add_vector_input("w", [0.0, 0.0], unit="N", description="unused vector input")
        self.add_parameter("seed", 1, description="random seed")
        self.add_parameter("gain", 1.0, description="must be > 0")
        self.add_parameter("enabled", True, description="Boolean parameter")
        self.add_parameter("label", "probe", description="String parameter")
        self.add_output("y", 0.0, unit="m", description="u plus the hidden random walk")
        self.add_output("samples", 0, description="internal samples taken so far")
        self.add_output("ok", True, description="Boolean output")
        self.rng = np.random.default_rng(0)
        self.acc = np.zeros(3)

    def initialize(self, start_time: float) -> None:
        """Validate the parameters and seed the generator."""
        if not self.gain > 0.0:
            raise ValueError(f"gain must be > 0, got {self.gain}")
        self.rng = np.random.default_rng(self.seed)
        self.y = self.u

    def step(self, current_time: float, step_size: float) -> None:
        """Take ``step_size / sample_time`` random-walk samples."""
        n = self.check_sample_time(step_size)
        if self.u < 0.0:
            raise ValueError(f"u must be >= 0, got {self.u}")
        for _ in range(n):
            self.acc += self.gain * self.rng.standard_normal(3)
            self.samples += 1
        self.y = self.u + float(self.acc[0])

    def get_internal_state(self) -> Any:
        """The generator state and the accumulator."""
        return {"rng": self.rng.bit_generator.state, "acc": self.acc}

    def set_internal_state(self, state: Any) -> None:
        """Restore the generator state and the accumulator."""
        self.rng.bit_generator.state = state["rng"]
        self.acc = state["acc"]

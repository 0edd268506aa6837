"""Injected faults of the plant: one force sensor that misreads, or one cable that breaks.

A :class:`PlantFault` is given to :class:`plant_fmu.CdprPlant` (``fault=``) or set through the
FMU's parameters ``fault_type``, ``fault_cable``, ``fault_t_start``, ``fault_t_end``,
``fault_value`` and ``fault_seed`` (docs/plant.md, "Fault injection").

Sensor faults (``stuck``, ``dead``, ``offset``, ``drift``, ``noisy``, ``saturate``) act on the
reading the plant outputs as ``f``, after the whole measurement chain (bias, noise, moving
average, low-pass filters, delay): they model a fault of the measuring terminal, its amplifier
or the fieldbus as the PLC sees it. (A fault of the load cell itself would pass through the
terminal's filters: a load cell that goes dead would read 0 only after the 20 ms filter, which
hides exactly the step a detector must see; such a fault is the ``break`` case's chain.) The
true forces and the dynamics are unchanged by them. The reading of the output at time t (the end
of the communication step it belongs to, or 0 after the reset) is faulted when

    fault_t_start <= t + TIME_TOLERANCE  and  t + TIME_TOLERANCE < fault_t_end

``break`` cuts the cable: from the start of the first communication step that starts at t with
fault_t_start <= t + TIME_TOLERANCE, the cable carries no force, permanently (fault_t_end is
ignored); its winch is free of the load (its drive keeps tracking its setpoint), and its sensor
reads what the normal measurement chain makes of the true force 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import PlantParameterError

__all__ = [
    "FAULT_TYPES",
    "SENSOR_FAULTS",
    "NEVER",
    "TIME_TOLERANCE",
    "PlantFault",
    "apply_sensor_fault",
]

SENSOR_FAULTS = ("stuck", "dead", "offset", "drift", "noisy", "saturate")
"""The fault types that change the reading only."""
FAULT_TYPES = ("none", *SENSOR_FAULTS, "break")
NEVER = 1.0e30
"""fault_t_end's default, s: the sensor fault never clears."""
TIME_TOLERANCE = 1.0e-9
"""s; absorbs the rounding of the plant's accumulated time t_k = t_(k-1) + dt (a few 1e-16 s
per step), so that a fault at t_start = 0.25 s acts from the output at t = 0.25 s exactly;
far below any communication step."""

_STUCK, _DEAD, _OFFSET, _DRIFT, _NOISY, _SATURATE = range(6)


@dataclass(frozen=True)
class PlantFault:
    """One injected fault (module docstring). Units: times in s; ``value`` in N for ``offset``,
    ``saturate`` (the reading) and ``noisy`` (the standard deviation, >= 0), in N/s for
    ``drift``, unused for ``none``, ``stuck``, ``dead`` and ``break``.

    Parameters
    ----------
    type : one of :data:`FAULT_TYPES`; "none" (the default) changes nothing.
    cable : the faulty sensor's or the broken cable's number, 1-based (1..m).
    t_start, t_end : the fault acts for output times t in [t_start, t_end) (s); t_end > t_start,
        :data:`NEVER` by default; ``break`` ignores t_end.
    value : see above.
    seed : seed of the ``noisy`` fault's own PCG64 generator (>= 0), independent of the sensor
        noise's ``SensorParams.seed``.
    """

    type: str = "none"
    cable: int = 1
    t_start: float = 0.0
    t_end: float = NEVER
    value: float = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        """Whether this is a fault at all (type other than "none")."""
        return self.type != "none"

    @property
    def is_sensor(self) -> bool:
        """A fault of the reading only (:data:`SENSOR_FAULTS`)."""
        return self.type in SENSOR_FAULTS

    @property
    def index(self) -> int:
        """The 0-based cable index."""
        return int(self.cable) - 1

    def validated(self, m: int) -> PlantFault:
        """This fault, checked for a robot with m cables; PlantParameterError naming the FMU
        parameter and its value otherwise."""
        if not isinstance(self.type, str) or self.type not in FAULT_TYPES:
            raise PlantParameterError(
                f"parameter 'fault_type' must be one of {', '.join(FAULT_TYPES)}, got {self.type!r}"
            )
        cable = self.cable
        if (
            isinstance(cable, bool)
            or not isinstance(cable, int | np.integer)
            or not (1 <= cable <= m)
        ):
            raise PlantParameterError(
                f"parameter 'fault_cable' must be a cable number 1..{m}, got {cable!r}"
            )
        for name in ("t_start", "t_end", "value"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float | np.number)
                or not (math.isfinite(v))
            ):
                raise PlantParameterError(
                    f"parameter 'fault_{name}' must be a finite number, got {v!r}"
                )
        if not self.t_end > self.t_start:
            raise PlantParameterError(
                f"parameter 'fault_t_end' must be > fault_t_start = {self.t_start!r} s, got "
                f"{self.t_end!r} s"
            )
        if self.type == "noisy" and self.value < 0.0:
            raise PlantParameterError(
                "parameter 'fault_value' (the noise standard deviation of fault_type 'noisy') "
                f"must be >= 0 N, got {self.value!r}"
            )
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise PlantParameterError(
                f"parameter 'fault_seed' must be an integer >= 0, got {seed!r}"
            )
        return PlantFault(
            self.type,
            int(cable),
            float(self.t_start),
            float(self.t_end),
            float(self.value),
            int(seed),
        )

    def sensor_active_at(self, t: float) -> bool:
        """Whether the sensor fault acts on the reading of the output at time t (s)."""
        tt = t + TIME_TOLERANCE
        return self.is_sensor and self.t_start <= tt < self.t_end

    def broken_at(self, t: float) -> bool:
        """Whether the cable is broken in a communication step that starts at t (s)."""
        return self.type == "break" and self.t_start <= t + TIME_TOLERANCE

    @property
    def code(self) -> int:
        """Index of a sensor fault type (for :func:`apply_sensor_fault`)."""
        return SENSOR_FAULTS.index(self.type)


def apply_sensor_fault(
    fault: PlantFault,
    t: float,
    reading: float,
    stuck: np.ndarray,
    rng: np.random.Generator,
) -> float:
    """The faulty reading (N) of the sensor at output time t (s) whose normal reading is
    ``reading``, for an active sensor fault (:meth:`PlantFault.sensor_active_at`).

    ``stuck`` (1,): the frozen reading of a ``stuck`` fault, NaN until the first faulty output
    captures it (part of the plant's state). ``rng``: the ``noisy`` fault's generator (one
    standard normal draw per faulty output).
    """
    code = fault.code
    if code == _STUCK:
        if stuck[0] != stuck[0]:  # NaN: the first faulty output freezes the reading
            stuck[0] = reading
        return float(stuck[0])
    if code == _DEAD:
        return 0.0
    if code == _OFFSET:
        return reading + fault.value
    if code == _DRIFT:
        return reading + fault.value * (t - fault.t_start)
    if code == _NOISY:
        return reading + fault.value * float(rng.standard_normal())
    return fault.value  # saturate

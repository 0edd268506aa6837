"""Exceptions of the CDPR plant model. Every message names the offending quantity."""

from __future__ import annotations

__all__ = [
    "PlantError",
    "PlantInputError",
    "PlantParameterError",
    "PlantStateError",
    "PlantStepRejected",
    "PlantDivergedError",
]


class PlantError(Exception):
    """Base class of all plant-model errors."""


class PlantInputError(PlantError, ValueError):
    """An input (l_cmd, f_cmd, payload_mass, payload_offset, w_ext, dt) is NaN/inf, has the wrong
    shape or is physically impossible (e.g. a non-positive commanded cable length)."""


class PlantParameterError(PlantError, ValueError):
    """A construction parameter is physically impossible (e.g. k_c (1 + k_c_rel) <= 0)."""


class PlantStateError(PlantError):
    """The simulated state left the region where the model is defined: the platform left the
    frame, a cable's unstrained length became non-positive, the pulley geometry broke down or the
    Cardan parameterization reached its singularity."""


class PlantStepRejected(PlantError):
    """The integrator's step failed (non-finite stage or local error estimate far too large) from
    a state that was valid. The model state was restored to the start of the communication step;
    the step could succeed with a smaller step size (smaller dt or ``internal_step``). In FMI terms
    this is ``fmi2Discard``."""


class PlantDivergedError(PlantError):
    """The integration produced an unphysical state (non-finite values or cable forces beyond
    ``PlantModel.force_limit_diverged``); a smaller step is not expected to help. The state was
    restored to the start of the communication step."""

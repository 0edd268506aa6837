"""plant_fmu: dynamic model of a CDPR plant (platform, Kelvin-Voigt cables, winches with servo
drives, force sensors) in plain numpy; the FMU wrapper lives in a separate module."""

from .errors import (
    PlantDivergedError,
    PlantError,
    PlantInputError,
    PlantParameterError,
    PlantStateError,
    PlantStepRejected,
)
from .model import CdprPlant
from .params import FORCE_MODE, POSITION_MODE, DriveParams, ModelErrors, SensorParams
from .presets import PRESETS, preset_errors

__all__ = [
    "CdprPlant",
    "DriveParams",
    "ModelErrors",
    "SensorParams",
    "POSITION_MODE",
    "FORCE_MODE",
    "PRESETS",
    "preset_errors",
    "PlantError",
    "PlantInputError",
    "PlantParameterError",
    "PlantStateError",
    "PlantStepRejected",
    "PlantDivergedError",
]

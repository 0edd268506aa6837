"""Shared FMI 2.0 glue for the project's pythonfmu co-simulation slaves.

Every FMU of the project (trajectory, plant, controller) derives its slave class from
:class:`FmuSlave`, so that variable registration, error reporting, NaN checks, sample-time checks
and FMU state handling behave the same everywhere. :mod:`fmu_common.model_description` fixes the
``modelDescription.xml`` pythonfmu writes so that it passes ``fmpy validate``; it is used by the
build (``sims/cosim/build.py``) and is not needed at run time.

This package is bundled into each FMU's ``resources/`` folder; it must only import the standard
library, numpy and pythonfmu at import time (:mod:`fmu_common.built_robot` imports ``cdpr`` when
called). :func:`built_robot` is the robot the FMU was built for.
"""

from .built_robot import BUILD_ROBOT_ENV, BUILT_ROBOT_FILE, built_robot, built_robot_path
from .module_sets import KEEP_ALIVE  # the slave scripts' namespaces (see there)
from .slave import (
    ERROR_CODE_ERROR,
    ERROR_CODE_OK,
    ERROR_CODE_STEP_REJECTED,
    ERROR_CODE_VARIABLE,
    FmuSlave,
    SampleTimeError,
    StepRejected,
    check_finite,
)

__all__ = [
    "BUILD_ROBOT_ENV",
    "BUILT_ROBOT_FILE",
    "built_robot",
    "built_robot_path",
    "KEEP_ALIVE",
    "ERROR_CODE_ERROR",
    "ERROR_CODE_OK",
    "ERROR_CODE_STEP_REJECTED",
    "ERROR_CODE_VARIABLE",
    "FmuSlave",
    "SampleTimeError",
    "StepRejected",
    "check_finite",
]

"""Shared FMI 2.0 glue for the project's pythonfmu co-simulation slaves.

Every FMU of the project (trajectory, plant, controller) derives its slave class from
:class:`FmuSlave`, so that variable registration, error reporting, NaN checks, sample-time checks
and FMU state handling behave the same everywhere. :mod:`fmu_common.model_description` fixes the
``modelDescription.xml`` pythonfmu writes so that it passes ``fmpy validate``; it is used by the
build (``sims/build.py``) and is not needed at run time.

This package is bundled into each FMU's ``resources/`` folder; it must only import the standard
library, numpy and pythonfmu.
"""

from .slave import FmuSlave, SampleTimeError, check_finite

__all__ = ["FmuSlave", "SampleTimeError", "check_finite"]

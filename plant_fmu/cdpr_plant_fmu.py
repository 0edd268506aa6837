"""pythonfmu script of ``CdprPlant.fmu``; the slave class is ``plant_fmu.slave.CdprPlant``.

This file is all pythonfmu bundles as the FMU's script, and pythonfmu 0.7 executes it again at
every fmi2Instantiate: keeping the class in a package module makes that a cached import (one
class object per process, not one leaked per instance). See ``fmu_common.KEEP_ALIVE``.
"""

import fmu_common
from plant_fmu.slave import CdprPlant  # noqa: F401  (pythonfmu takes the slave class from this namespace)

fmu_common.KEEP_ALIVE.append(globals())

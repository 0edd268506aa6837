"""pythonfmu script of ``CdprPlant.fmu`` (slave class ``plant_fmu.slave.CdprPlant``),
executed again at every fmi2Instantiate: the class comes from THIS FMU's bundled packages, also
beside other builds in one process (:mod:`fmu_common.module_sets`: why, the bundled
``cdpr_fcn_module_sets``, the fallback import in the source tree, ``KEEP_ALIVE``)."""

try:
    from cdpr_fcn_module_sets import KEEP_ALIVE, slave_class
except ModuleNotFoundError as exc:  # the source tree: pythonfmu's builder imports this script
    if exc.name != "cdpr_fcn_module_sets":
        raise
    from fmu_common.module_sets import KEEP_ALIVE, slave_class

# pythonfmu takes the class from the module it imported first: bind it there and in the locals
CdprPlant = globals()["CdprPlant"] = slave_class("plant_fmu.slave", "CdprPlant")
KEEP_ALIVE.append(globals())

"""pythonfmu script of ``FcnController.fmu`` (slave class ``fcn_fmu.slave.FcnController``),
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
FcnController = globals()["FcnController"] = slave_class("fcn_fmu.slave", "FcnController")
KEEP_ALIVE.append(globals())

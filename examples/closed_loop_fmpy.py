"""The FCN loop Trajectory -> FcnController <-> CdprPlant with fmpy's FMU2Slave alone.

Nothing of this project is imported: build the FMUs first (`cdpr-fcn build`), then

    python examples/closed_loop_fmpy.py [FMU_DIR] [--stop-time T]

Jacobi at 1 ms, as on a PLC (and as the project's master): every input is set from the outputs
of the previous communication point, then every FMU steps. The trajectory is the FMU's default
(for the IPAnema Mini r0 -> r3 of Eq. 21 at 1 m/s); the loop's parameters are the bindings of
the build's FMU_DIR/CdprFcn.ssp (read with fmpy's SSD reader). The number of cables m is the
plant's (its f[1..m] outputs): the same script runs the build of any robot (`cdpr-fcn build
--robot FILE`).
"""

import argparse
import tempfile

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.ssd import read_ssd

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("fmu_dir", nargs="?", default="build/fmus")
p.add_argument("--stop-time", type=float, default=2.0, help="s (default 2)")
args = p.parse_args()
h, n_steps = 1e-3, round(args.stop_time / 1e-3)
tmp = tempfile.TemporaryDirectory()
fmus, refs = {}, {}
for name, model in (
    ("Trajectory", "Trajectory"),
    ("Controller", "FcnController"),
    ("Plant", "CdprPlant"),
):
    path = f"{args.fmu_dir}/{model}.fmu"
    md = read_model_description(path)
    unzipped = extract(path, f"{tmp.name}/{name}")
    fmus[name] = FMU2Slave(
        guid=md.guid, unzipDirectory=unzipped, modelIdentifier=model, instanceName=name
    )
    fmus[name].instantiate()
    refs[name] = {v.name: v.valueReference for v in md.modelVariables}
traj, ctrl, plant = fmus.values()


def vr(name, var, n):
    return [refs[name][f"{var}[{i}]"] for i in range(1, n + 1)]


m = sum(1 for name in refs["Plant"] if name.startswith("f["))  # the robot's cables
if sum(1 for name in refs["Controller"] if name.startswith("l_cmd[")) != m:
    raise SystemExit(f"FcnController.fmu and CdprPlant.fmu in {args.fmu_dir} differ in m")
x_out, x_in = vr("Trajectory", "x_des", 6), vr("Controller", "x_des", 6)
l_out, l_in = vr("Controller", "l_cmd", m), vr("Plant", "l_cmd", m)
f_out, f_in = vr("Plant", "f", m), vr("Controller", "f", m)
# the loop's parameter bindings (for the Mini: FCN on with the paper's gains and the derivative
# filter, docs/tuning.md, and the plant's Table 2 model errors)
setters = {
    "Real": "setReal",
    "Integer": "setInteger",
    "Boolean": "setBoolean",
    "String": "setString",
}
for element in read_ssd(f"{args.fmu_dir}/CdprFcn.ssp").system.elements:
    for binding in element.parameterBindings:
        for parameter_set in binding.parameterValues:
            for par in parameter_set.parameters:
                value = {
                    "Real": float,
                    "Integer": int,
                    "Boolean": lambda v: v == "true",
                    "String": str,
                }[par.type](par.value)
                setter = getattr(fmus[element.name], setters[par.type])
                setter([refs[element.name][par.name]], [value])
for fmu in fmus.values():
    fmu.setupExperiment(startTime=0.0, stopTime=n_steps * h)
    fmu.enterInitializationMode()
# leave initialization along the connections: the first command is for the start pose
traj.exitInitializationMode()
ctrl.setReal(x_in, traj.getReal(x_out))
ctrl.exitInitializationMode()
plant.setReal(l_in, ctrl.getReal(l_out))
plant.exitInitializationMode()
x, l_cmd, f = traj.getReal(x_out), ctrl.getReal(l_out), plant.getReal(f_out)
f_lo, f_hi = min(f), max(f)
for k in range(n_steps):
    ctrl.setReal(x_in + f_in, x + f)  # the outputs of t_k, for every component
    plant.setReal(l_in, l_cmd)
    for fmu in fmus.values():
        fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    x, l_cmd, f = traj.getReal(x_out), ctrl.getReal(l_out), plant.getReal(f_out)
    f_lo, f_hi = min(f_lo, *f), max(f_hi, *f)
for fmu in fmus.values():
    fmu.terminate()
    fmu.freeInstance()
print(f"{n_steps} steps of {h * 1e3:g} ms: cable forces from {f_lo:.6f} N to {f_hi:.6f} N")

"""Two builds in one process (issue 21 item 4): each Python FMU runs its own build's code and data.

Build A is the project's default build (``built_fmus``). Build B is CdprPlant.fmu built from a copy
of the sources whose shipped IPAnema Mini file has another platform mass (0.40 kg instead of
0.25 kg), with that file as its robot: B differs from A in data only, so the plant's forces tell
which data ran. Each plant run alone in a fresh interpreter gives the reference; loaded side by
side in this process -- which has its own copies of ``cdpr``, ``fmu_common`` and ``plant_fmu``
imported, like every host of the project -- each must give its own reference bit for bit (same
code, same inputs, same machine: a run is deterministic), whichever is loaded first.
"""

from __future__ import annotations

import gc
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu_common.module_sets import MARK
from sims.cosim.build import FMUS, PROJECT_ROOT, build_fmu

STEPS = 40
H = 1e-3
HEAVY_MASS = 0.40  # kg; the Mini's is 0.25: a 1.5 N heavier platform
PLANT = next(s for s in FMUS if s.script.startswith("plant_fmu/"))

# Runs one or more plants given on the command line side by side (interleaved calls), prints
# {path: [f after init, f after STEPS steps, f after restoring a serialized state and stepping
# again]}.
_RUNNER = r"""
import json, sys
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

STEPS, H = int(sys.argv[1]), float(sys.argv[2])
plants = []
for k, path in enumerate(sys.argv[3:]):
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"p{k}")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    m = sum(1 for n in vr if n.startswith("f["))
    plants.append((path, fmu, [vr[f"f[{i}]"] for i in range(1, m + 1)]))
for _, fmu, _ in plants:
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
for _, fmu, _ in plants:
    fmu.exitInitializationMode()
out = {path: [list(fmu.getReal(f))] for path, fmu, f in plants}
states = {}
for k in range(STEPS):
    if k == STEPS // 2:
        states = {p: fmu.serializeFMUstate(fmu.getFMUstate()) for p, fmu, _ in plants}
    for _, fmu, _ in plants:
        fmu.doStep(k * H, H)
for path, fmu, f in plants:
    out[path].append(list(fmu.getReal(f)))
for path, fmu, _ in plants:
    fmu.setFMUstate(fmu.deSerializeFMUstate(states[path]))
for k in range(STEPS // 2, STEPS):
    for _, fmu, _ in plants:
        fmu.doStep(k * H, H)
for path, fmu, f in plants:
    out[path].append(list(fmu.getReal(f)))
print(json.dumps(out))
"""


def _run(paths: list[Path], in_process: bool) -> dict[str, np.ndarray]:
    args = [str(STEPS), repr(H), *map(str, paths)]
    if in_process:
        import contextlib
        import io

        buf = io.StringIO()
        argv = sys.argv
        sys.argv = ["runner", *args]
        try:
            with contextlib.redirect_stdout(buf):
                exec(compile(_RUNNER, "<runner>", "exec"), {"__name__": "runner"})
        finally:
            sys.argv = argv
        text = buf.getvalue()
    else:
        proc = subprocess.run(
            [sys.executable, "-c", _RUNNER, *args], capture_output=True, text=True, check=False
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        text = proc.stdout
    return {p: np.array(v) for p, v in json.loads(text.strip().splitlines()[-1]).items()}


@pytest.fixture(scope="module")
def heavy_plant(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """CdprPlant.fmu of build B: the sources with a heavier Mini (module docstring)."""
    root = tmp_path_factory.mktemp("heavy_sources")
    for pkg in PLANT.packages:
        shutil.copytree(
            PROJECT_ROOT / pkg, root / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
        )
    robot = root / "cdpr" / "data" / "ipanema_mini.toml"
    text, n = re.subn(
        r"^mass = 0\.25\b", f"mass = {HEAVY_MASS}", robot.read_text(), count=1, flags=re.M
    )
    assert n == 1, "the Mini file has no 'mass = 0.25' line any more: adapt this test"
    robot.write_text(text)
    return build_fmu(PLANT, tmp_path_factory.mktemp("heavy_fmu"), root=root, robot_file=robot)


@pytest.fixture(scope="module")
def solo(built_fmus: dict[str, Path], heavy_plant: Path) -> dict[str, np.ndarray]:
    """Each plant alone in a fresh interpreter."""
    a, b = built_fmus["CdprPlant"], heavy_plant
    return {**_run([a], in_process=False), **_run([b], in_process=False)}


def test_the_builds_differ_in_what_they_compute(solo: dict[str, np.ndarray]) -> None:
    """Else the side-by-side test could not fail: 0.15 kg more weight is 1.5 N over 8 cables."""
    fa, fb = solo.values()
    assert np.max(np.abs(fa - fb)) > 0.05
    # the heavier platform hangs on more force in total (the cables pull upwards)
    assert fb[0].sum() > fa[0].sum()


@pytest.mark.parametrize("order", ["default first", "heavy first"])
def test_two_builds_side_by_side_each_run_their_own(
    built_fmus: dict[str, Path], heavy_plant: Path, solo: dict[str, np.ndarray], order: str
) -> None:
    """In a fresh interpreter with nothing of the project imported (a third-party host)."""
    paths = [built_fmus["CdprPlant"], heavy_plant]
    if order == "heavy first":
        paths.reverse()
    together = _run(paths, in_process=False)
    for p in paths:
        # bit for bit: same code and data as alone, and a serialized state restores exactly
        np.testing.assert_array_equal(together[str(p)], solo[str(p)])
        np.testing.assert_array_equal(together[str(p)][2], together[str(p)][1])


@pytest.fixture(scope="module")
def host_modules() -> dict[str, object]:
    """The project modules this process (the host) imported itself, before any FMU ran here."""
    import cdpr
    import fmu_common  # noqa: F401
    import plant_fmu
    import plant_fmu.slave  # noqa: F401  (the very module the FMUs' scripts take the class from)

    host = {n: m for n, m in sys.modules.items() if n.partition(".")[0] in PLANT.packages}
    assert host["cdpr"] is cdpr and host["plant_fmu"] is plant_fmu
    return host


@pytest.fixture(scope="module")
def in_process(
    built_fmus: dict[str, Path], heavy_plant: Path, host_modules: dict[str, object]
) -> dict[str, np.ndarray]:
    """Both plants side by side in this process (heavy first)."""
    return _run([heavy_plant, built_fmus["CdprPlant"]], in_process=True)


def test_two_builds_beside_the_hosts_own_modules(
    in_process: dict[str, np.ndarray],
    solo: dict[str, np.ndarray],
    host_modules: dict[str, object],
) -> None:
    """In this process, which has the project imported itself: the FMUs run their own copies,
    the host's modules stay where they were, and the classes the instances run come from each
    FMU's own resources folder."""
    import fmu_common

    for p, f in in_process.items():
        np.testing.assert_array_equal(f, solo[p])
    after = {n: m for n, m in sys.modules.items() if n.partition(".")[0] in PLANT.packages}
    assert all(after.get(n) is m for n, m in host_modules.items()), "host modules replaced"
    assert not set(after) - set(host_modules), (
        f"FMU modules in sys.modules: {set(after) - set(host_modules)}"
    )
    assert fmu_common.module_sets.KEEP_ALIVE is fmu_common.KEEP_ALIVE

    sets = _module_sets(in_process)
    assert len(sets) == 2
    folders = {str(ms.folder) for ms in sets}
    for ms in sets:
        slave = ms.modules["plant_fmu.slave"]
        assert Path(slave.__file__).is_relative_to(ms.folder)
        assert slave.CdprPlant is not sys.modules["plant_fmu.slave"].CdprPlant
    masses = sorted(ms.modules["cdpr.robot"].ipanema_mini().mass for ms in sets)
    assert masses == [0.25, HEAVY_MASS]
    # the runner freed no instance, so gc finds them: each runs the classes of its FMU's own
    # folder (other tests of the session may leave instances of other builds alive)
    classes = {ms.modules["plant_fmu.slave"].CdprPlant: str(ms.folder) for ms in sets}
    live = [o for o in gc.get_objects() if type(o) in classes]
    assert len(live) >= 2 and {type(o) for o in live} == set(classes)
    for o in live:
        file = type(o).__init__.__code__.co_filename
        assert file.startswith(classes[type(o)]) and file.startswith(tuple(folders)), file


def _module_sets(in_process: dict[str, np.ndarray]) -> list:
    """The module sets of the two plants loaded side by side (the bundled loader's registry
    holds a set per build content; other tests of the session load other builds): those whose
    content key is one of the two FMUs' resources folders."""
    from fmpy import extract

    loader = sys.modules["cdpr_fcn_module_sets"]
    keys = set()
    for path in in_process:
        resources = Path(extract(path)) / "resources"
        keys.add(loader._content_key(resources, loader._packages(resources)))
    return [ms for ms in loader._SETS.values() if ms.key in keys]


def test_imports_inside_functions_and_pickles_use_the_fmus_own_set(
    in_process: dict[str, np.ndarray],
) -> None:
    """A function-level import in a module of a set (absolute, relative, a submodule not loaded
    yet) answers from that set, and the slave class' state serialization pickles the set's own
    classes (pickle finds a class by its module's name)."""
    import cdpr.robot as host_robot

    sets = _module_sets(in_process)
    assert len(sets) == 2
    for ms in sets:
        ns = {MARK: ms, "__name__": "cdpr.kinematics", "__package__": "cdpr"}
        exec("from cdpr import robot as a\nfrom .robot import Robot\nfrom . import workspace", ns)
        assert ns["a"] is ms.modules["cdpr.robot"]
        assert ns["Robot"] is ms.modules["cdpr.robot"].Robot
        assert Path(ns["workspace"].__file__).is_relative_to(ms.folder)  # loaded on demand
        assert sys.modules.get("cdpr.workspace") is not ns["workspace"]
        cls = ms.modules["plant_fmu.slave"].CdprPlant
        robot = ms.modules["cdpr.robot"].ipanema_mini()
        back = cls._fmu_state_from_bytes(cls._fmu_state_to_bytes({"robot": robot}))
        assert type(back["robot"]) is ms.modules["cdpr.robot"].Robot
        assert type(back["robot"]) is not host_robot.Robot and back["robot"].mass == robot.mass

"""The co-simulation master (sims.cosim.master) on the shipped closed loop
sims/cosim/systems/CdprFcn.ssd:
routing, the Jacobi/PLC ordering, determinism, the CSV format, failures (a failing FMU is
freed and named; bad parameters, step and stop time; a missing FMU), and the instance pool
(reset instances give the runs of fresh ones; failed runs, rebuilt FMUs, failing resets).

Closed-loop runs cost about 1 ms of wall time per simulated ms: they are kept at 0.03-0.1 s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cdpr import ipanema_mini
from fcn_fmu.algorithm import FcnController
from sims.cosim.loops import FCN_LOOP_SSD, LOOP_GAINS
from sims.cosim.master import InstancePool, MasterError, Result, read_ssd, simulate, write_csv

DT = 1e-3
M = 8
X_DES = [f"x_des[{i}]" for i in range(1, 7)]
F = [f"f[{i}]" for i in range(1, M + 1)]
L_CMD = [f"l_cmd[{i}]" for i in range(1, M + 1)]
RECORD = (
    [f"Trajectory.{n}" for n in X_DES]
    + [f"Controller.{n}" for n in X_DES + F + L_CMD + ["alpha[1]", "alpha[2]", "p"]]
    + [f"Plant.{n}" for n in L_CMD + F + ["r[1]", "r[2]", "r[3]"]]
)


@pytest.fixture(scope="module")
def fmu_dir(built_fmus: dict[str, Path]) -> Path:
    return built_fmus["CdprPlant"].parent


@pytest.fixture(scope="module")
def loop(fmu_dir: Path) -> Result:
    """0.1 s of the closed FCN loop during the default 1 m/s motion, every routed signal."""
    return simulate(FCN_LOOP_SSD, fmu_dir, 0.1, DT, record=RECORD)


def _cols(result: Result, component: str, names: list[str]) -> np.ndarray:
    return np.column_stack([result[f"{component}.{n}"] for n in names])


def test_the_shipped_system_is_the_closed_loop() -> None:
    spec = read_ssd(FCN_LOOP_SSD)
    assert [c.name for c in spec.components] == ["Trajectory", "Controller", "Plant"]
    assert [c.source for c in spec.components] == [
        "Trajectory.fmu",
        "FcnController.fmu",
        "CdprPlant.fmu",
    ]
    ends = {(c.start, c.end) for c in spec.connections}
    assert (("Controller", "l_cmd[3]"), ("Plant", "l_cmd[3]")) in ends
    assert (("Plant", "f[8]"), ("Controller", "f[8]")) in ends
    assert (("Trajectory", "x_des[6]"), ("Controller", "x_des[6]")) in ends
    assert len(spec.connections) == 6 + 2 * M


def test_routing_and_the_jacobi_ordering(loop: Result) -> None:
    """Row k holds the values at t_k. An input read back at t_k holds what the master set at
    t_(k-1), i.e. the source's output at t_(k-1): during the step [t_(k-1), t_k] every component
    worked on the others' outputs of t_(k-1), none saw an output of the same step."""
    np.testing.assert_allclose(loop.time, np.arange(101) * DT, rtol=0, atol=1e-15)
    traj = _cols(loop, "Trajectory", X_DES)
    assert np.ptp(traj[:, 0]) > 0.02  # the trajectory moves
    np.testing.assert_array_equal(_cols(loop, "Controller", X_DES)[1:], traj[:-1])
    ctrl_l = _cols(loop, "Controller", L_CMD)
    np.testing.assert_array_equal(_cols(loop, "Plant", L_CMD)[1:], ctrl_l[:-1])
    plant_f = _cols(loop, "Plant", F)
    np.testing.assert_array_equal(_cols(loop, "Controller", F)[1:], plant_f[:-1])
    # the check can tell Jacobi from Gauss-Seidel: the signals change from step to step
    assert np.all(np.any(np.diff(ctrl_l[1:], axis=0) != 0.0, axis=1))
    assert np.all(np.any(np.diff(plant_f[1:], axis=0) != 0.0, axis=1))


def test_the_controller_sees_the_forces_of_the_previous_cycle(loop: Result) -> None:
    """Replaying the controller's algorithm on the recorded trajectory and plant forces of t_k
    reproduces its outputs of t_(k+1) exactly (the PLC: read inputs, compute, write)."""
    algo = FcnController(
        ipanema_mini(),
        enable_fcn=True,
        K_p=LOOP_GAINS["K_p"],
        K_i=LOOP_GAINS["K_i"],
        K_d=LOOP_GAINS["K_d"],
        p_scale=LOOP_GAINS["p_scale"],
        T_f=LOOP_GAINS["T_f"],
    )
    traj, plant_f = _cols(loop, "Trajectory", X_DES), _cols(loop, "Plant", F)
    outs = [algo.step(traj[k], plant_f[k]) for k in range(traj.shape[0] - 1)]
    tol = dict(rtol=0, atol=1e-12)
    np.testing.assert_allclose(_cols(loop, "Controller", L_CMD)[1:], [o.l_cmd for o in outs], **tol)
    np.testing.assert_allclose(loop["Controller.alpha[1]"][1:], [o.alpha[0] for o in outs], **tol)
    np.testing.assert_allclose(loop["Controller.p"][1:], [o.p for o in outs], **tol)
    # with forces one cycle later (Gauss-Seidel) the replay would not match
    late = FcnController(ipanema_mini(), enable_fcn=True, **{**LOOP_GAINS})
    shifted = [late.step(traj[k], plant_f[k + 1]) for k in range(traj.shape[0] - 1)]
    assert not np.allclose([o.l_cmd for o in shifted], [o.l_cmd for o in outs], rtol=0, atol=1e-12)


def test_two_runs_are_identical_and_give_byte_identical_csvs(
    loop: Result, fmu_dir: Path, tmp_path: Path
) -> None:
    again = simulate(FCN_LOOP_SSD, fmu_dir, 0.1, DT, record=RECORD)
    assert again.names == loop.names
    np.testing.assert_array_equal(again.data, loop.data)
    a = write_csv(loop, tmp_path / "a" / "run.csv")
    b = write_csv(again, tmp_path / "b" / "run.csv")
    assert a.read_bytes() == b.read_bytes()


def test_csv_format_time_first_quoted_names(loop: Result, tmp_path: Path) -> None:
    from fmpy.util import read_csv

    path = write_csv(loop, tmp_path / "run.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(f'"{n}"' for n in ["time", *RECORD])
    assert len(lines) == 1 + 101
    assert lines[1].split(",")[0] == "0"
    table = read_csv(str(path))
    assert table.dtype.names[0] == "time"
    assert list(table.dtype.names[1:]) == RECORD
    np.testing.assert_array_equal(table["Plant.f[3]"], loop["Plant.f[3]"])  # full precision
    np.testing.assert_array_equal(table["time"], loop.time)


def test_default_record_is_every_output_and_external_input(fmu_dir: Path) -> None:
    res = simulate(
        FCN_LOOP_SSD,
        fmu_dir,
        0.005,
        DT,
        inputs={"Plant.payload_mass": lambda t: 0.1 * t},
        progress=False,
    )
    for name in ("Trajectory.s", "Controller.beta_norm", "Plant.g_xyz[3]", "Plant.theta[8]"):
        assert name in res.names
    assert res.names[-1] == "Plant.payload_mass"
    np.testing.assert_allclose(res["Plant.payload_mass"], 0.1 * res.time, rtol=0, atol=1e-15)


def _count_frees(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    import sims.cosim.master

    freed: list[str] = []
    original = sims.cosim.master.FMU2Slave.freeInstance

    def free_instance(self) -> None:  # noqa: ANN001
        freed.append(self.instanceName)
        original(self)

    monkeypatch.setattr(sims.cosim.master.FMU2Slave, "freeInstance", free_instance)
    return freed


def test_failing_fmu_is_named_freed_and_the_next_run_works(
    fmu_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    freed = _count_frees(monkeypatch)
    with pytest.raises(MasterError) as info:
        simulate(
            FCN_LOOP_SSD,
            fmu_dir,
            0.05,
            DT,
            inputs={"Plant.payload_mass": lambda t: math.nan if t > 0.0195 else 0.0},
        )
    message = str(info.value)
    assert "component Plant failed in fmi2DoStep at t = 0.02 s" in message
    assert "input payload_mass is not finite" in message  # the FMU's own log message
    assert sorted(freed) == ["Controller", "Plant", "Trajectory"]
    res = simulate(FCN_LOOP_SSD, fmu_dir, 0.01, DT, record=["Plant.f[1]"])
    assert np.all(np.isfinite(res["Plant.f[1]"]))


def test_platform_pushed_out_of_the_frame_fails_with_the_plant_message(
    fmu_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    freed = _count_frees(monkeypatch)
    with pytest.raises(MasterError) as info:
        simulate(
            FCN_LOOP_SSD,
            fmu_dir,
            0.1,
            DT,
            inputs={"Plant.w_ext[3]": lambda t: -500.0 if t > 0.0095 else 0.0},
        )
    message = str(info.value)
    assert "component Plant failed in fmi2DoStep at t = 0.0" in message  # 0.03 s or so
    assert "platform left the frame" in message
    assert sorted(freed) == ["Controller", "Plant", "Trajectory"]


def test_bad_parameter_fails_at_initialization(
    fmu_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    freed = _count_frees(monkeypatch)
    with pytest.raises(MasterError) as info:
        simulate(FCN_LOOP_SSD, fmu_dir, 0.01, DT, parameters={"Plant.k_c_rel": -2.0})
    message = str(info.value)
    assert "component Plant failed in " in message  # initialization (shim) or the first step
    assert "k_c_rel' = -2.0 gives a true k_c" in message
    assert sorted(freed) == ["Controller", "Plant", "Trajectory"]


@pytest.mark.parametrize(
    ("parameters", "text"),
    [
        ({"Nope.K_p": 1.0}, "parameter 'Nope.K_p': no component 'Nope' in the system"),
        ({"Controller.K_q": 1.0}, "component Controller has no variable 'K_q'"),
    ],
)
def test_unknown_component_or_variable_is_an_error(
    fmu_dir: Path, monkeypatch: pytest.MonkeyPatch, parameters, text
) -> None:
    freed = _count_frees(monkeypatch)
    with pytest.raises(MasterError) as info:
        simulate(FCN_LOOP_SSD, fmu_dir, 0.01, DT, parameters=parameters)
    assert text in str(info.value)
    assert sorted(freed) == ["Controller", "Plant", "Trajectory"]


def test_unknown_record_or_input_component_is_an_error(fmu_dir: Path) -> None:
    with pytest.raises(MasterError, match="record 'Nope.f': no component 'Nope'"):
        simulate(FCN_LOOP_SSD, fmu_dir, 0.01, DT, record=["Nope.f"])
    with pytest.raises(MasterError, match="input 'Nope.u': no component 'Nope'"):
        simulate(FCN_LOOP_SSD, fmu_dir, 0.01, DT, inputs={"Nope.u": lambda t: 0.0})


@pytest.mark.parametrize(("stop", "step"), [(0.0105, 1e-3), (0.0, 1e-3), (0.01, 0.0)])
def test_stop_time_must_be_a_multiple_of_the_step(fmu_dir: Path, stop, step) -> None:
    with pytest.raises(MasterError, match="must be a positive"):
        simulate(FCN_LOOP_SSD, fmu_dir, stop, step)


def test_missing_fmu_tells_to_build(tmp_path: Path) -> None:
    with pytest.raises(MasterError) as info:
        simulate(FCN_LOOP_SSD, tmp_path, 0.01, DT)
    message = str(info.value)
    assert f"FMU Trajectory.fmu of component Trajectory not found in {tmp_path}" in message
    assert "run `cdpr-fcn build` first" in message


def test_pooled_runs_are_the_runs_of_fresh_instances(
    loop: Result, fmu_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    freed = _count_frees(monkeypatch)
    with InstancePool() as pool:
        first = simulate(FCN_LOOP_SSD, fmu_dir, 0.1, DT, record=RECORD, pool=pool)
        other = simulate(
            FCN_LOOP_SSD,
            fmu_dir,
            0.1,
            DT,
            record=RECORD,
            pool=pool,
            parameters={"Controller.K_p": 0.01, "Plant.mass_error": 0.05},
        )
        again = simulate(FCN_LOOP_SSD, fmu_dir, 0.1, DT, record=RECORD, pool=pool)
        assert (pool.instantiated, pool.reused, pool.discarded, pool.idle()) == (3, 6, 0, 3)
        assert freed == []
    assert sorted(freed) == ["Controller", "Plant", "Trajectory"]  # by close()
    np.testing.assert_array_equal(first.data, loop.data)
    # the parameters of the run before do not survive the reset
    assert not np.array_equal(other.data, loop.data)
    np.testing.assert_array_equal(again.data, loop.data)


def test_a_failed_run_leaves_its_instances_reset_for_the_next(loop: Result, fmu_dir: Path) -> None:
    with InstancePool() as pool:
        with pytest.raises(MasterError, match="input payload_mass is not finite"):
            simulate(
                FCN_LOOP_SSD,
                fmu_dir,
                0.05,
                DT,
                pool=pool,
                inputs={"Plant.payload_mass": lambda t: math.nan if t > 0.0195 else 0.0},
            )
        with pytest.raises(MasterError, match="gives a true k_c"):
            simulate(FCN_LOOP_SSD, fmu_dir, 0.01, DT, pool=pool, parameters={"Plant.k_c_rel": -2.0})
        res = simulate(FCN_LOOP_SSD, fmu_dir, 0.1, DT, record=RECORD, pool=pool)
        assert (pool.instantiated, pool.discarded) == (3, 0)  # the error state resets
    np.testing.assert_array_equal(res.data, loop.data)


def test_an_instance_whose_reset_fails_is_freed_and_replaced(
    fmu_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sims.cosim.master

    freed = _count_frees(monkeypatch)
    original = sims.cosim.master.FMU2Slave.reset

    def reset(self) -> None:  # noqa: ANN001
        if self.instanceName == "Plant":
            raise RuntimeError("reset refused")
        original(self)

    monkeypatch.setattr(sims.cosim.master.FMU2Slave, "reset", reset)
    with InstancePool() as pool:
        simulate(FCN_LOOP_SSD, fmu_dir, 0.005, DT, pool=pool, record=["Plant.f[1]"])
        assert freed == ["Plant"] and pool.discarded == 1 and pool.idle() == 2
        simulate(FCN_LOOP_SSD, fmu_dir, 0.005, DT, pool=pool, record=["Plant.f[1]"])
        assert (pool.instantiated, pool.reused, pool.discarded) == (4, 2, 2)


def test_a_rebuilt_fmu_gets_new_instances(
    fmu_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os
    import shutil

    for name in ("Trajectory", "FcnController", "CdprPlant"):
        shutil.copy(fmu_dir / f"{name}.fmu", tmp_path)
    freed = _count_frees(monkeypatch)
    with InstancePool() as pool:
        simulate(FCN_LOOP_SSD, tmp_path, 0.005, DT, pool=pool, record=["Plant.f[1]"])
        plant = tmp_path / "CdprPlant.fmu"
        os.utime(plant, ns=(plant.stat().st_atime_ns, plant.stat().st_mtime_ns + 10**9))
        res = simulate(FCN_LOOP_SSD, tmp_path, 0.005, DT, pool=pool, record=["Plant.f[1]"])
        assert freed == ["Plant"] and (pool.instantiated, pool.reused) == (4, 2)
    assert np.all(np.isfinite(res["Plant.f[1]"]))


def test_a_run_started_inside_a_pooled_run_gets_private_instances(
    loop: Result, fmu_dir: Path
) -> None:
    """E.g. from the log callback: it must neither wait for the pool its own thread holds nor
    take the outer run's messages."""
    import threading

    pool = InstancePool()
    nested: list[Result] = []
    outer_messages: list[str] = []

    def log(text: str) -> None:
        outer_messages.append(text)
        if not nested:
            nested.append(simulate(FCN_LOOP_SSD, fmu_dir, 0.1, DT, record=RECORD, pool=pool))

    def outer() -> None:
        with pytest.raises(MasterError, match="gives a true k_c"):
            simulate(
                FCN_LOOP_SSD,
                fmu_dir,
                0.01,
                DT,
                pool=pool,
                log=log,
                parameters={"Plant.k_c_rel": -2.0},
            )

    thread = threading.Thread(target=outer)
    thread.start()
    thread.join(timeout=120)
    assert not thread.is_alive(), "the nested run waited for the pool its thread holds"
    np.testing.assert_array_equal(nested[0].data, loop.data)
    assert pool.instantiated == 3 and pool.idle() == 3  # the nested run's were private
    assert any("gives a true k_c" in m for m in outer_messages)
    pool.close()


def test_an_instance_dead_after_fmi2fatal_is_replaced(
    loop: Result, fmu_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A Python exception escaping a getter (outside the glue's guard) is fmi2Fatal: the shim
    marks the instance dead and refuses its reset; the pool frees it, the next run gets a new
    one and the numbers of fresh instances."""
    import sys

    with InstancePool() as pool:
        simulate(FCN_LOOP_SSD, fmu_dir, 0.005, DT, pool=pool, record=["Plant.f[1]"])
        # the classes the instances run: each FMU's own module set (fmu_common.module_sets)
        loader = sys.modules["cdpr_fcn_module_sets"]
        slaves = {
            ms.modules["plant_fmu.slave"].CdprPlant
            for ms in list(loader._SETS.values())
            if "plant_fmu.slave" in ms.modules
        }
        calls = {"n": 0}
        for cls in slaves:
            original = cls.get_real

            def get_real(self, vrs, _original=original):  # noqa: ANN001, ANN202
                calls["n"] += 1
                if calls["n"] == 5:
                    raise RuntimeError("getter failed")
                return _original(self, vrs)

            monkeypatch.setattr(cls, "get_real", get_real)
        with pytest.raises(MasterError, match="component Plant failed"):
            simulate(FCN_LOOP_SSD, fmu_dir, 0.02, DT, pool=pool, record=["Plant.f[1]"])
        monkeypatch.undo()
        assert pool.discarded == 1 and pool.idle() == 2
        res = simulate(FCN_LOOP_SSD, fmu_dir, 0.1, DT, record=RECORD, pool=pool)
        assert (pool.instantiated, pool.discarded) == (4, 1)
    np.testing.assert_array_equal(res.data, loop.data)

"""The tuning procedure of Section 3.4 (sims/experiments/tuning/) on synthetic step data from known
M(s).

Truth data are generated independently of the identification's simulator: python-control's
step response of the delay-free M(s) (the step starts exactly at t_step + T, a sample instant)
or the closed-form second-order step response for a delay between samples; seeded noise.
The margins are checked with python-control's ``stability_margins``/``margin``.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import control
import numpy as np
import pytest

from sims.cli import main
from sims.experiments.tuning import (
    DEFAULT_K_P_STEP,
    DEFAULT_T_F,
    PAPER,
    DiscreteIdentifiedModel,
    StepData,
    TuningError,
    closed_loop_step,
    design_pid,
    fit_discrete_model,
    fit_pi_step_model,
    fit_step_model,
    g_from_closed_loop,
    g_tf_from_closed_loop,
    pid_discrete,
    read_step_csv,
    run_step_experiment,
    step_metrics,
    tune,
)

TRUE2 = {"K": 0.8, "w": 40.0, "zeta": 0.15, "T": 0.012}
K_P_STEP = 2.0
PROJECT_ROOT = Path(__file__).resolve().parents[2]


def synth(
    K: float = 0.8,
    w: float = 40.0,
    zeta: float = 0.15,
    T: float = 0.012,
    p: float | None = None,
    noise: float = 0.01,
    seed: int = 1,
    dt: float = 1e-3,
    t_end: float = 1.5,
    t_step: float = 0.3,
    u0: float = 15.0,
    u1: float = 20.0,
    y0: float = 14.0,
) -> StepData:
    """Mean force of a known M(s) = K w^2 [p/(s+p)] e^{-sT} / (s^2 + 2 zeta w s + w^2)."""
    t = np.arange(round(t_end / dt) + 1) * dt
    y = np.full(t.size, y0)
    k = int(round((t_step + T) / dt))
    if abs(k * dt - (t_step + T)) < 1e-12:  # delay on the grid: python-control's step response
        num, den = [K * w**2], [1.0, 2 * zeta * w, w**2]
        if p is not None:
            num, den = [K * w**2 * p], np.polymul(den, [1.0, p])
        r = control.step_response(control.tf(num, den), T=t[k:] - t[k])
        y[k:] += (u1 - u0) * r.outputs
    else:  # closed-form underdamped second-order step response
        assert p is None and zeta < 1.0
        tau = t - t_step - T
        wd = w * math.sqrt(1 - zeta**2)
        s = 1 - np.exp(-zeta * w * tau) * (
            np.cos(wd * tau) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * tau)
        )
        y += np.where(tau > 0, (u1 - u0) * K * s, 0.0)
    y += noise * np.random.default_rng(seed).standard_normal(t.size)
    return StepData(t, np.where(t >= t_step - 1e-12, u1, u0), y, "synthetic", K_P_STEP)


@pytest.fixture(scope="module")
def data2() -> StepData:
    return synth()


@pytest.fixture(scope="module")
def model2(data2):
    return fit_step_model(data2)


def G_independent(m, w: float) -> complex:
    """G(jw) = M / (K_p (1 - M)) (Eq. 16) from the model parameters, computed here."""
    s = 1j * w
    M = m.K * m.w**2 * np.exp(-s * m.T) / (s**2 + 2 * m.zeta * m.w * s + m.w**2)
    if m.order == 3:
        M *= m.p / (s + m.p)
    return M / (m.K_p_step * (1 - M))


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


# --- identification -----------------------------------------------------------------------------


def test_second_order_recovered(model2):
    assert model2.order == 2
    for key, true in TRUE2.items():
        assert rel(getattr(model2, key), true) < 0.01, key
    assert abs(model2.y0 - 14.0) < 0.01
    assert model2.fit_r2 > 0.99


def test_delay_between_samples_recovered():
    m = fit_step_model(synth(T=0.0123, zeta=0.3, w=30.0, seed=2))
    assert m.order == 2
    assert rel(m.T, 0.0123) < 0.02
    assert rel(m.w, 30.0) < 0.01 and rel(m.zeta, 0.3) < 0.01
    assert m.fit_r2 > 0.99


def test_third_order_selected_and_recovered():
    m = fit_step_model(synth(p=60.0, seed=3))
    assert m.order == 3
    assert m.candidates[3]["bic"] < m.candidates[2]["bic"] - 10
    for key, true in {**TRUE2, "p": 60.0}.items():
        assert rel(getattr(m, key), true) < 0.03, key
    assert m.fit_r2 > 0.99


def test_nonuniform_time_grid_is_resampled():
    d = synth(seed=4)
    jitter = np.random.default_rng(5).uniform(-2e-5, 2e-5, d.time.size)
    jitter[0] = 0.0
    m = fit_step_model(StepData(d.time + jitter, d.f_ref, d.f_mean, "jittered", K_P_STEP))
    assert rel(m.w, TRUE2["w"]) < 0.01 and rel(m.T, TRUE2["T"]) < 0.05


def _sampled_truth(w: float, K_p: float = K_P_STEP, dt: float = 1e-3) -> complex:
    """G(e^{jw dt}) of the sampled loop of TRUE2: the ZOH equivalent of M (python-control),
    its delay of 12 whole samples, Eq. 16."""
    t = TRUE2
    M = control.tf([t["K"] * t["w"] ** 2], [1.0, 2 * t["zeta"] * t["w"], t["w"] ** 2])
    Md = control.sample_system(M, dt, method="zoh")
    z = np.exp(1j * w * dt)
    m = complex(Md(z)) * z ** (-round(t["T"] / dt))
    return m / (K_p * (1.0 - m))


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_discrete_model_recovers_the_sampled_loop(noise):
    """The output-error model of a step of a known continuous M with dead time recovers the
    sampled loop's G (python-control's ZOH discretization) at 17.6 and 194 rad/s, also with
    measurement noise (the simulation error is minimized, so noise does not bias it)."""
    m = fit_discrete_model(synth(noise=noise, seed=12))
    assert m.fit_r2 > 0.999
    scale = abs(_sampled_truth(17.6))
    for w in (17.6, 100.0, 194.0):
        g, g0 = complex(m.G_response(w)), _sampled_truth(w)
        if noise:  # error against the loop's scale |G(j w_gc)| (|G(j194)| is 0.018 here)
            assert abs(g - g0) < 0.01 * scale, w
        else:
            assert abs(g) == pytest.approx(abs(g0), rel=1e-4), w
            assert math.degrees(np.angle(g / g0)) == pytest.approx(0.0, abs=0.01), w
    assert np.max(np.abs(m.poles())) < 1.0


def test_discrete_model_given_orders_and_bad_orders():
    d = synth(noise=0.0)
    m = fit_discrete_model(d, orders=(2, 20))
    assert (m.na, m.nb, m.nk) == (2, 20, 1) and len(m.b) == 21 and m.a[0] == 1.0
    with pytest.raises(TuningError, match="orders"):
        fit_discrete_model(d, orders="two")
    with pytest.raises(TuningError, match=">= 1"):
        fit_discrete_model(d, orders=(0, 3))


def test_k_p_step_is_required():
    d = synth()
    d.K_p = None
    with pytest.raises(TuningError, match="K_p"):
        fit_step_model(d)


def test_no_step_is_an_error():
    t = np.arange(100) * 1e-3
    with pytest.raises(TuningError, match="never changes"):
        fit_step_model(StepData(t, np.full(100, 15.0), 14.0 + 0.01 * np.sin(t), "flat", 1.0))


# --- design -------------------------------------------------------------------------------------


def test_design_satisfies_eqs_17_18(model2):
    w_gc, phi_m = 17.6, 80.0
    d = design_pid(model2, w_gc, phi_m, K_i=14.3)
    R = -np.exp(1j * math.radians(phi_m)) / G_independent(model2, w_gc)
    assert d.K_p == pytest.approx(R.real, rel=1e-9)  # Eq. 17
    assert d.K_d * w_gc - d.K_i / w_gc == pytest.approx(R.imag, rel=1e-9)  # Eq. 18
    # checked through python-control on the identified (Pade) loop
    assert abs(d.H(1j * w_gc)) == pytest.approx(1.0, abs=1e-6)
    _, pms, _, _, wgcs, _ = control.stability_margins(d.H, returnall=True)
    i = int(np.argmin(np.abs(wgcs - w_gc)))
    assert wgcs[i] == pytest.approx(w_gc, abs=1e-6)
    assert pms[i] == pytest.approx(phi_m, abs=1e-6)
    # the exact-delay frequency-response cross-check agrees
    assert d.margins_frd["phase_margin_deg"] == pytest.approx(phi_m, abs=1e-6)
    assert d.margins_frd["gain_margin_db"] == pytest.approx(d.margins["gain_margin_db"], abs=1e-3)
    assert d.closed_loop_stable and not d.warnings


@pytest.mark.parametrize("K_i", [14.3, 25.0])
def test_k_i_given_gives_k_d_from_eq18(model2, K_i):
    w_gc = 17.6
    d = design_pid(model2, w_gc, 80.0, K_i=K_i)
    R = -np.exp(1j * math.radians(80.0)) / G_independent(model2, w_gc)
    assert d.K_i == K_i
    assert d.K_d == pytest.approx((R.imag + K_i / w_gc) / w_gc, rel=1e-9)
    # K_d given is the inverse
    back = design_pid(model2, w_gc, 80.0, K_d=d.K_d)
    assert back.K_i == pytest.approx(K_i, rel=1e-9) and back.K_p == d.K_p


def R_independent(K_p: float, K_i: float, K_d: float, T_f: float, w: float) -> complex:
    """R(jw) of the filtered PID, written out here: K_p + K_i/(jw) + K_d jw/(1 + jw T_f)."""
    s = 1j * w
    return K_p + K_i / s + K_d * s / (1.0 + s * T_f)


def _wrap_deg(x: float) -> float:
    return (x + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize("T_f", [0.0, 0.0005, 0.002])
@pytest.mark.parametrize("target", [{"gain_margin_db": 10.0}, {"w_pc": 100.0}])
def test_designed_loop_meets_its_targets(model2, T_f, target):
    """H(jw) = R(jw) G(jw) of the design, both factors computed here from the gains and the
    identified parameters: at w_gc |H| = 1 and arg H = -180 + phi_m (Eqs. 17/18 with the
    filtered derivative); at the phase crossover arg H = -180 and |H| = 1 / K_g, with K_g or
    w_pc the requested one."""
    w_gc, phi_m = 17.6, 80.0
    d = design_pid(model2, w_gc, phi_m, T_f=T_f, **target)

    def H(w: float) -> complex:
        return R_independent(d.K_p, d.K_i, d.K_d, T_f, w) * G_independent(model2, w)

    assert abs(H(w_gc)) == pytest.approx(1.0, abs=1e-9)
    assert _wrap_deg(math.degrees(np.angle(H(w_gc))) + 180.0 - phi_m) == pytest.approx(
        0.0, abs=1e-7
    )
    w_pc = target.get("w_pc", d.margins["w_pc"])
    assert _wrap_deg(math.degrees(np.angle(H(w_pc))) + 180.0) == pytest.approx(0.0, abs=1e-5)
    K_g_db = -20.0 * math.log10(abs(H(w_pc)))
    if "gain_margin_db" in target:
        assert K_g_db == pytest.approx(target["gain_margin_db"], abs=1e-5)
    assert d.margins["gain_margin_db"] == pytest.approx(K_g_db, abs=1e-4)
    assert d.margins["w_pc"] == pytest.approx(w_pc, rel=1e-5)
    assert d.K_p > 0 and d.closed_loop_stable


def test_derivative_filter_shifts_the_design(model2):
    """With T_f > 0 the filtered derivative has a real part: Eq. 17 gives a smaller K_p, Eq. 18
    a larger K_d than with Eq. 15's ideal derivative, for the same R(j w_gc)."""
    d0 = design_pid(model2, 17.6, 80.0, K_i=14.3)
    d1 = design_pid(model2, 17.6, 80.0, K_i=14.3, T_f=0.002)
    assert d0.R_gc == d1.R_gc
    assert d1.K_p < d0.K_p and d1.K_d > d0.K_d
    for d, T_f in ((d0, 0.0), (d1, 0.002)):
        assert R_independent(d.K_p, d.K_i, d.K_d, T_f, 17.6) == pytest.approx(d.R_gc, rel=1e-12)


def test_default_t_f_is_the_controller_fmus():
    from fcn_fmu.slave import T_F_DEFAULT

    assert DEFAULT_T_F == T_F_DEFAULT


def test_discrete_pid_is_the_controllers():
    """pid_discrete's (num, den) give the impulse response of fcn_fmu.algorithm.Pid."""
    from scipy import signal

    from fcn_fmu.algorithm import Pid

    gains = {"K_p": 0.206, "K_i": 14.3, "K_d": 0.0063, "T_f": 0.0005}
    pid = Pid(1, 1e-3, **gains)
    u = np.zeros(50)
    u[3] = 1.0
    out = np.array([pid.step(np.array([v]))[0] for v in u])
    num, den = pid_discrete(*gains.values(), 1e-3)
    np.testing.assert_allclose(signal.lfilter(num, den, u), out, rtol=1e-12, atol=1e-14)


def test_gain_margin_mode_achieves_it(model2):
    d = design_pid(model2, 17.6, 80.0, gain_margin_db=10.0)
    assert d.mode == "gain_margin_db"
    gm, pm, wpc, wgc = control.margin(d.H)
    assert 20 * math.log10(gm) == pytest.approx(10.0, abs=1e-6)
    assert d.margins["gain_margin_db"] == pytest.approx(10.0, abs=1e-6)
    assert pm == pytest.approx(80.0, abs=1e-6) and wgc == pytest.approx(17.6, abs=1e-6)
    assert abs(d.H(1j * wpc)) == pytest.approx(10 ** (-10.0 / 20), rel=1e-6)
    assert d.K_i > 0 and d.K_d > 0
    # the K_i = 14.3 design has a larger margin: more K_i is needed for only 10 dB
    assert d.K_i > design_pid(model2, 17.6, 80.0, K_i=14.3).K_i


def test_unreachable_gain_margin_is_an_error(model2):
    with pytest.raises(TuningError, match="gain margin of 60"):
        design_pid(model2, 17.6, 80.0, gain_margin_db=60.0)


def test_phase_crossover_mode(model2):
    d = design_pid(model2, 17.6, 80.0, w_pc=120.0)
    assert d.mode == "w_pc"
    _, _, _, wpcs, _, _ = control.stability_margins(d.H, returnall=True)
    assert np.min(np.abs(wpcs - 120.0)) < 1e-6
    h = complex(d.H(1j * 120.0))
    assert h.real < 0 and abs(h.imag) < 1e-8 * abs(h)  # on the negative real axis
    assert abs(d.H(1j * 17.6)) == pytest.approx(1.0, abs=1e-6)  # Eqs. 17/18 still hold
    R = -np.exp(1j * math.radians(80.0)) / G_independent(model2, 17.6)
    assert d.K_d * 17.6 - d.K_i / 17.6 == pytest.approx(R.imag, rel=1e-9)


def test_unreachable_phase_crossover_is_an_error(model2):
    with pytest.raises(TuningError, match="phase crossover"):
        design_pid(model2, 17.6, 80.0, w_pc=150.0)


def test_infeasible_crossover_is_an_error_that_names_the_feasible_phase_margins(model2):
    with pytest.raises(TuningError, match="K_p = Re R") as info:
        design_pid(model2, 60.0, 80.0)
    lo, hi = map(float, re.search(r"in \((\S+), (\S+)\) deg", str(info.value)).groups())
    arg = math.degrees(np.angle(G_independent(model2, 60.0)))
    assert math.cos(math.radians(0.5 * (lo + hi) - arg)) < 0.0  # the middle is feasible...
    assert design_pid(model2, 60.0, 0.5 * (lo + hi)).K_p > 0.0  # ...and designs
    for edge in (lo, hi):  # K_p changes sign at the interval's inner edges
        if 0.0 < edge < 180.0:
            assert math.cos(math.radians(edge - arg)) == pytest.approx(0.0, abs=2e-3)


def test_tune_result_keys(data2):
    res = tune(data2)
    for key in ("K_p", "K_i", "K_d", "gain_margin_db", "w_pc", "phase_margin_deg", "fit_r2"):
        assert isinstance(res[key], float), key
    assert res["K_i"] == 14.3 and res["phase_margin_deg"] == pytest.approx(80.0, abs=1e-6)
    assert res["w_gc"] == pytest.approx(17.6, abs=1e-6)
    assert res["oscillations"] >= 2 and res["warnings"] == []
    assert res["paper"]["K_p"] == 0.206


def test_no_design_from_a_model_that_does_not_fit():
    t = np.arange(1000) * 1e-3
    noise = np.random.default_rng(7).standard_normal(t.size)
    d = StepData(t, np.where(t >= 0.3, 20.0, 15.0), 17.0 + noise, "noise", 0.5)
    with pytest.raises(TuningError, match="does not fit"):
        tune(d)


# --- CSV ----------------------------------------------------------------------------------------


def test_csv_plain_header(tmp_path, data2):
    path = tmp_path / "robot.csv"
    rows = np.column_stack([data2.time, data2.f_ref, data2.f_mean])
    np.savetxt(path, rows, delimiter=";", header="Time;F_REF;f_mean", comments="", fmt="%.10g")
    d = read_step_csv(path)
    # "%.10g" keeps 10 significant digits: a relative error of at most 5e-10 (3.6e-10 measured)
    np.testing.assert_allclose(d.f_mean, data2.f_mean, rtol=1e-9)
    assert d.step_index == data2.step_index and d.K_p is None


def test_csv_master_header(tmp_path, data2):
    from sims.cosim.master import Result, write_csv

    names = ["Plant.f[1]", "Controller.f_mean", "Controller.f_ref"]
    cols = np.column_stack([data2.time, data2.f_mean + 1, data2.f_mean, data2.f_ref])
    path = write_csv(Result(names, cols), tmp_path / "master.csv")
    assert path.read_text().startswith('"time","Plant.f[1]","Controller.f_mean"')
    d = read_step_csv(path)
    np.testing.assert_array_equal(d.f_mean, data2.f_mean)
    np.testing.assert_array_equal(d.f_ref, data2.f_ref)


def test_csv_missing_column_is_named(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time,f_ref,force\n0,1,2\n0.001,1,2\n")
    with pytest.raises(TuningError, match=r"missing column 'f_mean'.*'Controller.f_mean'"):
        read_step_csv(path)


def test_csv_bad_value_is_an_error(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time,f_ref,f_mean\n0,1,2\n0.001,x,2\n")
    with pytest.raises(TuningError, match="non-numeric"):
        read_step_csv(path)


# --- CLI ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def step_csv(tmp_path_factory, data2) -> Path:
    path = tmp_path_factory.mktemp("tune") / "step.csv"
    rows = np.column_stack([data2.time, data2.f_ref, data2.f_mean])
    np.savetxt(path, rows, delimiter=",", header="time,f_ref,f_mean", comments="", fmt="%.12g")
    return path


def test_cli_json(step_csv, tmp_path, capsys):
    plot = tmp_path / "tune.png"
    argv = ["tune", "--from-csv", str(step_csv), "--k-p-step", str(K_P_STEP)]
    assert main([*argv, "--json", "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    res = json.loads(out)
    required = {"K_p", "K_i", "K_d", "gain_margin_db", "w_pc", "phase_margin_deg", "fit_r2"}
    assert required <= set(res)
    direct = tune(read_step_csv(step_csv), K_p_step=K_P_STEP)
    assert res["K_p"] == pytest.approx(direct["K_p"], rel=1e-9)
    assert res["fit_r2"] > 0.99 and res["plot"] == str(plot)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_gain_margin_text(step_csv, capsys):
    argv = ["tune", "--from-csv", str(step_csv), "--k-p-step", "2", "--gain-margin-db", "10"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "free parameter fixed by gain_margin_db" in out and "paper" in out


def test_cli_csv_needs_k_p_step(step_csv, capsys):
    assert main(["tune", "--from-csv", str(step_csv), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "--k-p-step" in captured.err


def test_cli_bad_csv(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("time,f_mean\n0,1\n")
    assert main(["tune", "--from-csv", str(path), "--k-p-step", "1", "--json"]) == 2
    assert "missing column 'f_ref'" in capsys.readouterr().err


def test_cli_without_fmus_says_build(tmp_path, capsys):
    assert main(["tune", "--fmu-dir", str(tmp_path), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "cdpr-fcn build" in captured.err


# --- co-simulation ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def default_step(built_fmus) -> StepData:
    """The step experiment `cdpr-fcn tune` runs by default on the default plant."""
    return run_step_experiment(DEFAULT_K_P_STEP, fmu_dir=built_fmus["CdprPlant"].parent)


def test_step_experiment_in_cosimulation(built_fmus):
    """The P-only step experiment on the plant FMU: the mean force follows Eq. 16's static gain.

    The true cables are stiffer than Eq. 19 assumes by the plant's stiffness ratio kappa
    (plant_fmu.DriveParams), so G(0) = kappa and a P-only loop moves the mean force by
    K_p kappa / (1 + K_p kappa) of the f_ref step.
    """
    from plant_fmu.params import DriveParams

    K_p, kappa = 0.1, DriveParams().stiffness_ratio
    data = run_step_experiment(K_p, 15.0, 20.0, 0.5, 1.5, fmu_dir=built_fmus["CdprPlant"].parent)
    assert data.time.size == 1501 and data.K_p == K_p
    assert data.f_ref[0] == 15.0 and data.f_ref[-1] == 20.0
    assert data.step_index == 500
    rise = data.f_mean[-100:].mean() - data.f_mean[400:500].mean()
    assert rise == pytest.approx(5.0 * K_p * kappa / (1.0 + K_p * kappa), rel=0.05)


def test_step_data_pair_f_ref_with_the_forces_the_controller_reads(built_fmus):
    """The recorded mean force at t_k is the mean of the plant's forces at t_k (what the
    controller computes from with f_ref(t_k)), not Controller.f_mean, which the Jacobi step
    from t_(k-1) computed from the forces of t_(k-1)."""
    from sims.cosim import loops, master

    fmu_dir = built_fmus["CdprPlant"].parent
    data = run_step_experiment(1.0, 15.0, 20.0, 0.1, 0.2, fmu_dir=fmu_dir)
    params = {"Controller.K_p": 1.0, "Controller.K_i": 0.0, "Controller.K_d": 0.0}
    params |= {f"Plant.x0[{i}]": 0.0 for i in range(1, 7)}
    params |= {f"Trajectory.x_{e}[{i}]": 0.0 for i in range(1, 7) for e in ("start", "goal")}
    res = master.simulate(
        loops.FCN_LOOP_SSD,
        fmu_dir,
        0.2,
        1e-3,
        parameters=params,
        inputs={"Controller.f_ref": lambda t: 15.0 if t < 0.1 - 1e-12 else 20.0},
        record=["Controller.f_mean", *[f"Plant.f[{i}]" for i in range(1, 9)]],
    )
    plant_mean = res.vector("Plant", "f").mean(axis=1)
    np.testing.assert_allclose(data.f_mean, plant_mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["Controller.f_mean"][1:], plant_mean[:-1], rtol=0, atol=1e-9)


def test_identification_recovers_the_default_plants_G(default_step):
    """Issue 12's ranges for G at the design frequencies, from the tool's identification of the
    default step alone: from G(j17.6), Eqs. 17/18 (phi_m 80 deg, K_i 14.3) give K_p within 25 %
    and K_d within 40 % of the paper's 0.206 / 0.0063; at 194 rad/s the paper's R (Eq. 15) with
    the identified G leaves 15.2 +- 2.5 dB of gain margin with the phase within 20 deg of
    -180 deg (docs/plant.md: the same criteria for the sine-measured G)."""
    m = fit_discrete_model(default_step)
    assert isinstance(m, DiscreteIdentifiedModel) and m.fit_r2 > 0.999
    g_gc, g_pc = complex(m.G_response(17.6)), complex(m.G_response(194.0))
    R_gc = -np.exp(1j * math.radians(80.0)) / g_gc
    K_p, K_d = R_gc.real, (R_gc.imag + 14.3 / 17.6) / 17.6
    assert abs(K_p / 0.206 - 1.0) < 0.25, K_p
    assert abs(K_d / 0.0063 - 1.0) < 0.40, K_d
    H = R_independent(0.206, 14.3, 0.0063, 0.0, 194.0) * g_pc
    assert abs(-20.0 * math.log10(abs(H)) - 15.2) < 2.5
    assert abs(_wrap_deg(math.degrees(np.angle(H)) + 180.0)) < 20.0


def test_cli_tune_defaults_give_the_papers_design(built_fmus, capsys):
    """`cdpr-fcn tune --json` with no design options on the default plant: issue 12's ranges."""
    assert main(["tune", "--json", "--fmu-dir", str(built_fmus["CdprPlant"].parent)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert abs(res["K_p"] / PAPER["K_p"] - 1.0) <= 0.25
    assert abs(res["K_d"] / PAPER["K_d"] - 1.0) <= 0.40
    assert abs(res["gain_margin_db"] - PAPER["gain_margin_db"]) <= 2.5
    assert abs(res["w_pc"] / PAPER["w_pc"] - 1.0) <= 0.25
    assert res["K_i"] == 14.3 and res["T_f"] == DEFAULT_T_F and res["closed_loop_stable"]
    assert res["oscillations"] >= 3 and res["model_class"] == "discrete"


# --- checking a design: closed-loop step metrics ---------------------------------------------


def _step_signal(y_of_tau, t_step=0.5, t_end=1.5, dt=1e-3, u0=15.0, u1=20.0):
    t = np.arange(round(t_end / dt) + 1) * dt
    tau = t - t_step
    y = u0 + np.where(tau >= 0.0, y_of_tau(np.maximum(tau, 0.0)), 0.0)
    return t, np.where(t >= t_step - 1e-12, u1, u0), y


def test_step_metrics_first_order_with_delay():
    """y = 15 + 5 K (1 - e^{-(t - t_s - T)/tau}): no overshoot, t_settle = T + tau ln 50,
    t_rise = tau ln 9, steady-state error 5 (K - 1)."""
    T, tau, K = 0.004, 0.05, 0.99
    t, u, y = _step_signal(lambda s: 5 * K * np.where(s > T, 1 - np.exp(-(s - T) / tau), 0.0))
    m = step_metrics(t, u, y)
    assert m["status"] == "settled" and not m["diverged"]
    assert m["overshoot_pct"] == pytest.approx(0.0, abs=1e-4)
    assert m["settling_time_s"] == pytest.approx(T + tau * math.log(50.0), abs=2e-5)
    assert m["rise_time_s"] == pytest.approx(tau * math.log(9.0), abs=2e-5)
    assert m["steady_state_error_n"] == pytest.approx(5 * (K - 1), abs=1e-6)


def test_step_metrics_second_order():
    """Underdamped 2nd order: overshoot exp(-pi zeta / sqrt(1 - zeta^2)); the 2 % settling time
    is the last root of |y - 1| = 0.02 of the closed form (found here with brentq)."""
    from scipy.optimize import brentq

    zeta, w = 0.3, 40.0
    wd = w * math.sqrt(1 - zeta**2)

    def unit(s):
        return 1 - np.exp(-zeta * w * s) * (
            np.cos(wd * s) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * s)
        )

    t, u, y = _step_signal(lambda s: 5 * unit(s))
    m = step_metrics(t, u, y)
    assert m["overshoot_pct"] == pytest.approx(
        100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=0.01
    )
    s = np.linspace(0, 1.0, 1_000_001)
    out = np.flatnonzero(np.abs(unit(s) - 1) > 0.02)[-1]
    t_settle = brentq(lambda x: abs(unit(x) - 1) - 0.02, s[out], s[out + 1])
    assert m["settling_time_s"] == pytest.approx(t_settle, abs=1e-3)
    assert m["steady_state_error_n"] == pytest.approx(0.0, abs=1e-4)
    # a response that runs away is a result, not an exception
    t, u, y = _step_signal(lambda s: -15.0 * np.minimum(s / 0.01, 1.0))
    assert step_metrics(t, u, y)["status"] == "diverged"


def test_closed_loop_step_in_cosimulation(built_fmus):
    """The co-simulation's gains (the paper's with T_f) settle a step of f_ref quickly with
    little overshoot; a failure would be a result, not an exception (the status)."""
    from sims.cosim.loops import LOOP_GAINS

    fmu_dir = built_fmus["CdprPlant"].parent
    gains = {k: LOOP_GAINS[k] for k in ("K_p", "K_i", "K_d", "T_f")}
    res = closed_loop_step(gains, 15.0, 20.0, 0.5, 1.5, fmu_dir=fmu_dir)
    assert res["ok"] and res["status"] == "settled"
    assert res["settling_time_s"] < 0.3  # w_gc 17.6 rad/s: t_s ~ pi / w_gc = 0.18 s
    assert abs(res["steady_state_error_n"]) < 0.02 and res["overshoot_pct"] < 5.0
    assert res["data"].time.size == 1501
    # ten times the paper's K_p, no K_d: more than the P-only loop's gain margin (|G| about 0.55
    # where arg G = -180 deg, docs/tuning.md), the loop diverges or fails, and that is reported
    bad = closed_loop_step({"K_p": 2.06, "K_i": 14.3, "K_d": 0.0}, fmu_dir=fmu_dir)
    assert bad["status"] in ("diverged", "failed", "not settled")
    assert bad["settling_time_s"] is None


# --- identification from a PI loop (generalized Eq. 16) ---------------------------------------


G_TRUE = control.tf([1.2], [0.02, 1.0])  # a known plant: 1.2 / (1 + 0.02 s)
PI_ID = {"K_p": 0.01, "K_i": 20.0}


def test_eq16_inversion_with_pid_recovers_G():
    """M = R G / (1 + R G) with R = K_p + K_i / s + K_d s; G back, rational and pointwise."""
    for kp, ki, kd in ((0.01, 20.0, 0.0), (0.5, 0.0, 0.0), (0.2, 10.0, 0.003)):
        R = control.tf([kd, kp, ki], [1.0, 0.0]) if (ki or kd) else control.tf([kp], [1.0])
        M = control.feedback(R * G_TRUE, 1)
        G = g_tf_from_closed_loop(M, kp, ki, kd)
        w = np.logspace(-1, 3, 50)
        np.testing.assert_allclose(G(1j * w), G_TRUE(1j * w), rtol=1e-8)
        assert np.min(np.abs(_poles_of(G))) > 1.0  # the pole at s = 0 of R (1 - M) cancelled
        np.testing.assert_allclose(g_from_closed_loop(M(1j * w), w, kp, ki, kd), G_TRUE(1j * w))


def _poles_of(sys):
    return np.asarray((getattr(control, "poles", None) or control.pole)(sys))


def test_pi_identification_recovers_G_on_synthetic_step():
    """Step of the PI loop around the known G (python-control), fit M, invert Eq. 16."""
    R = control.tf([PI_ID["K_p"], PI_ID["K_i"]], [1.0, 0.0])
    M = control.feedback(R * G_TRUE, 1)
    t = np.arange(1001) * 1e-3
    k = 300
    y = np.full(t.size, 15.0)
    y[k:] += 5.0 * control.step_response(M, T=t[k:] - t[k]).outputs
    y += 0.002 * np.random.default_rng(11).standard_normal(t.size)
    data = StepData(t, np.where(t >= t[k] - 1e-12, 20.0, 15.0), y, "synthetic PI", PI_ID["K_p"])
    m = fit_pi_step_model(data, PI_ID["K_p"], PI_ID["K_i"])
    assert m.fit_r2 > 0.9999 and m.K_static == pytest.approx(1.0, abs=2e-3)
    for w in (5.0, 14.3, 30.0):
        g, g0 = complex(m.G_response(w)), complex(G_TRUE(1j * w))
        assert abs(g) == pytest.approx(abs(g0), rel=0.01), w
        assert math.degrees(np.angle(g / g0)) == pytest.approx(0.0, abs=0.5), w
    res = tune(data, K_i_step=PI_ID["K_i"], w_gc=14.3, phi_m=80.0, K_d=0.0, model=m)
    assert res["identification"] == "PI" and res["closed_loop_stable"]
    R_true = -np.exp(1j * math.radians(80.0)) / complex(G_TRUE(1j * 14.3))
    assert res["K_p"] == pytest.approx(R_true.real, rel=0.05)  # Eq. 17 on the true G
    assert res["phase_margin_deg"] == pytest.approx(80.0, abs=1e-6)

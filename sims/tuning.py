r"""The FCN's PID tuning procedure of Section 3.4 (Eqs. 15-18) as a tool: ``cdpr-fcn tune``.

The procedure, as in the paper:

1. **Step experiment.** With the controller reduced to a proportional term, ``R(s) = K_p``
   (``K_i = K_d = 0``; ``K_p`` large enough that the mean force oscillates a few times), step the
   force level ``f_ref`` and record the mean cable force ``f_bar`` (Eq. 20). The data come from
   the co-simulation (:func:`run_step_experiment`) or from a CSV recorded on a real robot
   (:func:`read_step_csv`).
2. **Identification.** Fit a low-order linear model ``M(s)`` from ``f_ref`` to ``f_bar``
   (:func:`fit_step_model`)::

       order 2:  M(s) = K w^2 e^{-sT} / (s^2 + 2 zeta w s + w^2)
       order 3:  M(s) = K w^2 p e^{-sT} / ((s^2 + 2 zeta w s + w^2) (s + p))

   and compute the plant seen by the PID from Eq. 16, ``M = R G / (1 + R G)`` with ``R = K_p``::

       G(s) = M(s) / (K_p (1 - M(s))).

3. **Design** (:func:`design_pid`). For the wanted gain crossover ``w_gc`` and phase margin
   ``phi_m`` the open loop ``H = R G`` must satisfy ``H(j w_gc) = -e^{j phi_m}`` (|H| = 1 and
   arg H = -180 deg + phi_m), i.e. the controller's value at ``w_gc`` is

       R(j w_gc) = -e^{j phi_m} / G(j w_gc),

   and with ``R(jw) = K_p + j (K_d w - K_i / w)`` (Eq. 15 on the imaginary axis)::

       Re{R(j w_gc)} = K_p                          (Eq. 17)
       Im{R(j w_gc)} = K_d w_gc - K_i / w_gc        (Eq. 18)

   One degree of freedom remains on the line of Eq. 18. It is fixed by a given ``K_i`` (the
   paper's choice, ``K_i = 14.3``), a given ``K_d``, a wanted gain margin ``K_g`` (1-D root
   search over ``K_i``), or a wanted phase crossover ``w_pc`` (closed form, see
   :func:`design_pid`).
4. **Check.** The margins of the designed open loop are computed with python-control
   (``control.stability_margins``) on the identified model, see :func:`loop_margins`.

5. **Check in the co-simulation** (:func:`closed_loop_step`): a closed-loop step of ``f_ref``
   with the designed gains; overshoot, 2 % settling time, rise time and steady-state error of
   the mean force (:func:`step_metrics`).

PI identification path (for plants whose P-only step a model without zeros cannot represent,
like this project's plant, see docs/tuning.md): :func:`fit_pi_step_model` identifies ``M``
from a step of the loop closed by a stable PI(D) ``R = K_p + K_i / s + K_d s``, and Eq. 16 is
solved for ``G`` with that ``R``: ``G = M / (R (1 - M))`` (:func:`g_from_closed_loop`,
:func:`g_tf_from_closed_loop`); :func:`measure_g_sine` cross-checks ``G(jw)`` with a
sinusoidal ``f_ref``. :func:`tuning_report_section` writes the report's tuning section.

Delay handling (explicit): the identified dead time ``T`` is kept exact wherever a frequency
response is evaluated (``e^{-j w T}``: the design values ``G(j w_gc)`` and ``G(j w_pc)``, the
cross-check of the margins). The margins that are *reported* are those python-control's
polynomial method finds on the rational open loop ``H(s) = R(s) G_n(s)`` in which ``e^{-sT}``
is replaced by a Pade approximation (``control.pade``) of order ``n``: the smallest ``n <= 20``
whose phase error is below 1e-6 rad for every ``w <= w_max = min(pi / dt, 20 w_gc)``, widened
to ``2 w_pc`` when the exact loop's phase crossover ``w_pc`` lies beyond ``w_max / 2`` (a Pade
approximant is all-pass, so the magnitude is exact). They are cross-checked against the margins
python-control finds on a frequency-response object (``control.frd``) of the exact-delay loop
on a log grid from ``w_gc / 1000`` to ``pi / dt``; both sets are in the result, and a
disagreement is reported as a warning.

Assumptions (the paper's, and the tool's):

* The closed loop from ``f_ref`` to ``f_bar`` at a fixed pose behaves like a linear
  time-invariant SISO system that is a unity-feedback loop of ``R`` and ``G`` (Eq. 16). It is a
  local model: identify it at the pose and force level the controller will work at.
* The recording starts at rest: the system is in steady state with the first sample's ``f_ref``
  (the fitted offset ``y0`` is the mean force there, ``K`` the gain of the deviations).
* ``f_ref`` is sampled with a zero-order hold (it is set at the start of a cycle and held, as
  the master and a PLC do), the mean force is compared at the sample instants. A recording with
  a non-uniform time grid is resampled to its median step (``f_ref`` held, ``f_bar`` linearly
  interpolated) before fitting.
* The PID of Eq. 15 is continuous: ``R(s) = K_p + K_i / s + K_d s`` with an ideal derivative.
  The FCN controller implements it at 1 ms (Euler integral, backward-difference derivative);
  the identified ``M`` already contains the controller's sampling and I/O delay, but the extra
  phase of the discrete derivative (about ``w dt / 2``) is not modelled.
"""

from __future__ import annotations

import csv
import functools
import math
import tempfile
import textwrap
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import control
import numpy as np
from scipy import optimize, signal

__all__ = [
    "PAPER",
    "DEFAULT_K_I",
    "TuningError",
    "StepData",
    "IdentifiedModel",
    "Design",
    "TIME_COLUMNS",
    "F_REF_COLUMNS",
    "F_MEAN_COLUMNS",
    "read_step_csv",
    "run_step_experiment",
    "fit_step_model",
    "pade_order_for",
    "pid_tf",
    "loop_margins",
    "design_pid",
    "tune",
    "plot_tuning",
    "PiIdentifiedModel",
    "DEFAULT_PI_STEP",
    "REPORT_TARGETS",
    "pid_response",
    "g_from_closed_loop",
    "g_tf_from_closed_loop",
    "fit_pi_step_model",
    "measure_g_sine",
    "step_metrics",
    "closed_loop_step",
    "paper_plant",
    "tuning_report_section",
]

#: The paper's design (Section 4.1): inputs w_gc (rad/s), phi_m (deg), K_i and its results.
PAPER: dict[str, float] = {
    "K_p": 0.206,
    "K_i": 14.3,
    "K_d": 0.0063,
    "gain_margin_db": 15.2,
    "w_pc": 194.0,
    "w_gc": 17.6,
    "phi_m": 80.0,
}
DEFAULT_K_I = PAPER["K_i"]

#: Accepted CSV header names (matched case-insensitively, quotes and blanks stripped). The
#: first two styles are a recording ``time,f_ref,f_mean`` and the co-simulation master's CSV
#: (:func:`sims.master.write_csv`: ``"time","Controller.f_ref","Controller.f_mean",...``).
TIME_COLUMNS: tuple[str, ...] = ("time", "t", "time_s", "t_s")
F_REF_COLUMNS: tuple[str, ...] = ("f_ref", "Controller.f_ref", "fref", "f_ref_n")
F_MEAN_COLUMNS: tuple[str, ...] = (
    "f_mean",
    "Controller.f_mean",
    "f_bar",
    "fbar",
    "mean_force",
    "f_mean_n",
)

_PADE_TOL = 1e-6  # rad: largest Pade phase error accepted below w_max
_PADE_MAX = 20
#: :func:`tune` refuses to design from a model that explains less than this of the variance.
MIN_FIT_R2 = 0.5
_BIC_MARGIN = 10.0  # a higher order must lower the BIC by this much ("very strong" evidence)


def _order_stats(
    fits: dict[int, Any], yscale: float, sst: float, n: int, n_params: dict[int, int]
) -> dict[int, dict[str, float]]:
    """SSE, R^2 and BIC = n ln(SSE / n) + k ln(n) of each candidate order's least-squares fit."""
    stats: dict[int, dict[str, float]] = {}
    for ordr, fr in fits.items():
        sse = float(np.sum((fr.fun * yscale) ** 2))
        stats[ordr] = {
            "sse": sse,
            "fit_r2": 1.0 - sse / sst,
            "bic": n * math.log(max(sse, 1e-300) / n) + n_params[ordr] * math.log(n),
        }
    return stats


def _choose_order(stats: dict[int, dict[str, float]], order: int | str, low: int, high: int) -> int:
    """The given order, or for "auto" the higher one only if it lowers the BIC by _BIC_MARGIN."""
    if order != "auto":
        return int(order)
    if high in stats and stats[high]["bic"] < stats[low]["bic"] - _BIC_MARGIN:
        return high
    return low


class TuningError(ValueError):
    """Bad input data or an infeasible design; the message says what and why."""


# --- step data ----------------------------------------------------------------------------------


@dataclass
class StepData:
    """A step experiment: sample times (s), force level ``f_ref`` (N), mean force (N, Eq. 20).

    ``source`` says where the data came from (file name or "co-simulation"), ``K_p`` is the
    proportional gain of the experiment when known (the co-simulation sets it).
    """

    time: np.ndarray
    f_ref: np.ndarray
    f_mean: np.ndarray
    source: str = ""
    K_p: float | None = None

    def __post_init__(self) -> None:
        self.time = np.asarray(self.time, dtype=float).ravel()
        self.f_ref = np.asarray(self.f_ref, dtype=float).ravel()
        self.f_mean = np.asarray(self.f_mean, dtype=float).ravel()
        n = self.time.size
        if self.f_ref.size != n or self.f_mean.size != n:
            raise TuningError(
                f"time, f_ref and f_mean must have the same length, got {n}, "
                f"{self.f_ref.size}, {self.f_mean.size}"
            )
        if n < 20:
            raise TuningError(f"a step experiment needs at least 20 samples, got {n}")
        for name in ("time", "f_ref", "f_mean"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise TuningError(f"{name} contains non-finite values ({self.source})")
        if np.any(np.diff(self.time) <= 0.0):
            raise TuningError(f"time must be strictly increasing ({self.source})")

    @property
    def step_index(self) -> int:
        """Index of the first sample whose ``f_ref`` differs from the first one."""
        changed = np.flatnonzero(np.abs(self.f_ref - self.f_ref[0]) > 1e-12 * _scale(self.f_ref))
        if changed.size == 0:
            raise TuningError(f"f_ref never changes: no step in the data ({self.source})")
        return int(changed[0])

    def uniform(self) -> StepData:
        """The data on a uniform grid (median step): ``f_ref`` held (ZOH), ``f_mean`` linear."""
        dt = np.diff(self.time)
        h = float(np.median(dt))
        if np.max(np.abs(dt - h)) <= 1e-6 * h:
            return self
        n = int(math.floor((self.time[-1] - self.time[0]) / h + 1e-9)) + 1
        t = self.time[0] + h * np.arange(n)
        idx = np.searchsorted(self.time, t + 1e-9 * h, side="right") - 1
        return StepData(
            t, self.f_ref[idx], np.interp(t, self.time, self.f_mean), self.source, self.K_p
        )


def _scale(x: np.ndarray) -> float:
    return max(1.0, float(np.max(np.abs(x))))


def _norm(name: str) -> str:
    return name.strip().strip('"').strip("'").strip().lower()


def _find_column(header: list[str], wanted: tuple[str, ...], override: str | None) -> int | None:
    names = [_norm(h) for h in header]
    for cand in (override,) if override else wanted:
        if _norm(cand) in names:
            return names.index(_norm(cand))
    return None


def read_step_csv(
    path: str | Path,
    *,
    time_column: str | None = None,
    f_ref_column: str | None = None,
    f_mean_column: str | None = None,
) -> StepData:
    """Read a step experiment from a CSV file with a header line.

    Columns are found by name (case-insensitive, quotes stripped): time in
    :data:`TIME_COLUMNS`, force level in :data:`F_REF_COLUMNS`, mean force in
    :data:`F_MEAN_COLUMNS` - e.g. ``time,f_ref,f_mean`` from a robot, or the master's
    ``"time","Controller.f_ref","Controller.f_mean",...``. Other columns are ignored. The
    ``*_column`` arguments name a column explicitly instead. Delimiter: comma, semicolon or tab
    (from the header line); lines starting with ``#`` are skipped. Units: s and N.

    Raises :class:`TuningError` naming a missing column and the accepted names.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"step data file {path} not found")
    with path.open(newline="", encoding="utf-8-sig") as fh:
        lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise TuningError(f"{path} is empty")
    delimiter = max((",", ";", "\t"), key=lines[0].count)
    rows = list(csv.reader(lines, delimiter=delimiter))
    header = rows[0]
    cols = {}
    for label, wanted, override in (
        ("time", TIME_COLUMNS, time_column),
        ("f_ref", F_REF_COLUMNS, f_ref_column),
        ("f_mean", F_MEAN_COLUMNS, f_mean_column),
    ):
        idx = _find_column(header, wanted, override)
        if idx is None:
            accepted = repr(override) if override else ", ".join(repr(w) for w in wanted)
            raise TuningError(
                f"{path}: missing column {label!r} (accepted header names: {accepted}; "
                f"found: {', '.join(repr(_norm(h)) for h in header)})"
            )
        cols[label] = idx
    try:
        data = np.array(
            [[float(r[cols[k]]) for k in ("time", "f_ref", "f_mean")] for r in rows[1:]]
        )
    except (ValueError, IndexError) as exc:
        raise TuningError(f"{path}: non-numeric or missing value in a data row ({exc})") from None
    if data.size == 0:
        raise TuningError(f"{path} has a header but no data rows")
    return StepData(data[:, 0], data[:, 1], data[:, 2], source=str(path))


def run_step_experiment(
    K_p: float,
    f_ref0: float = 15.0,
    f_ref1: float = 20.0,
    t_step: float = 1.0,
    t_end: float = 3.0,
    position: Sequence[float] = (0.0, 0.0, 0.0),
    fmu_dir: str | Path = "build/fmus",
    *,
    system: Any = None,
    step_size: float = 1e-3,
    parameters: Mapping[str, Any] | None = None,
    progress: bool | None = None,
    f_ref_signal: Callable[[float], float] | None = None,
) -> StepData:
    """The P-only step experiment of Section 3.4, run by :func:`sims.master.simulate`.

    The closed loop ``Trajectory -> Controller <-> Plant`` (``system``: an .ssd path or a
    :class:`sims.master.SystemSpec`, default :data:`sims.systems.FCN_LOOP_SSD`) runs with
    ``Controller.K_p = K_p``, ``K_i = K_d = 0`` (``R(s) = K_p``), the platform at rest at
    ``position`` (m; orientation zero: ``Trajectory.x_start = x_goal``, and ``Plant.x0`` if the
    plant FMU has that initial pose parameter), and the external input
    ``Controller.f_ref(t) = f_ref0`` for ``t < t_step``, ``f_ref1`` after. ``t_step`` must leave
    the loop time to settle after the start. ``parameters`` adds or overrides master parameters
    (e.g. the plant's; ``Controller.K_i``/``K_d`` for a PI(D) experiment). ``f_ref_signal``, a
    function of t, replaces the step as the input (e.g. a sinusoid). Returns the recorded
    ``time``, ``Controller.f_ref`` and ``Controller.f_mean`` (Eq. 20) at every communication
    point. If the shipped .ssd file does
    not exist, the system generated by :func:`sims.systems.fcn_loop_ssd` is used (the same).

    Raises FileNotFoundError (telling to run ``cdpr-fcn build``) if an FMU is missing.
    """
    from sims import master, systems

    fmu_dir = Path(fmu_dir)
    if isinstance(system, master.SystemSpec):
        spec = system
    elif system is not None or systems.FCN_LOOP_SSD.is_file():
        spec = master.read_ssd(system or systems.FCN_LOOP_SSD)
    else:  # the shipped .ssd is not there (yet): the generator's text is the same system
        with tempfile.TemporaryDirectory() as tmp:
            ssd = Path(tmp) / "CdprFcn.ssd"
            ssd.write_text(systems.fcn_loop_ssd(), encoding="utf-8")
            spec = master.read_ssd(ssd)
    missing = [c.source for c in spec.components if not (fmu_dir / c.source).is_file()]
    if missing:
        raise FileNotFoundError(
            f"FMU(s) {', '.join(missing)} not found in {fmu_dir}: run `cdpr-fcn build` first "
            f"(or `cdpr-fcn build --out {fmu_dir}`)"
        )
    if not 0.0 < t_step < t_end:
        raise TuningError(f"need 0 < t_step < t_end, got t_step = {t_step}, t_end = {t_end}")
    pos = [float(v) for v in position]
    if len(pos) != 3:
        raise TuningError(f"position must have 3 coordinates (m), got {position!r}")
    params: dict[str, Any] = {
        "Controller.K_p": float(K_p),
        "Controller.K_i": 0.0,
        "Controller.K_d": 0.0,
        "Trajectory.v_max": 1.0,  # any v_max > 0: the motion has zero length
    }
    for i, v in enumerate([*pos, 0.0, 0.0, 0.0], start=1):
        params[f"Trajectory.x_start[{i}]"] = v
        params[f"Trajectory.x_goal[{i}]"] = v
    plant = next((c for c in spec.components if c.name == "Plant"), None)
    if plant is not None and _has_variable(fmu_dir / plant.source, "x0[1]"):
        for i, v in enumerate([*pos, 0.0, 0.0, 0.0], start=1):  # start the plant at rest there
            params[f"Plant.x0[{i}]"] = v
    params.update(parameters or {})
    f0, f1, ts = float(f_ref0), float(f_ref1), float(t_step)
    stop = round(t_end / step_size) * step_size
    try:
        result = master.simulate(
            spec,
            fmu_dir,
            stop,
            step_size,
            parameters=params,
            inputs={"Controller.f_ref": f_ref_signal or (lambda t: f0 if t < ts - 1e-12 else f1)},
            record=["Controller.f_ref", "Controller.f_mean"],
            progress=progress,
        )
    except master.MasterError as exc:
        raise TuningError(f"step experiment failed: {exc}") from None
    return StepData(
        result.time,
        result["Controller.f_ref"],
        result["Controller.f_mean"],
        source="co-simulation",
        K_p=float(K_p),
    )


def _has_variable(fmu: Path, name: str) -> bool:
    from fmpy import read_model_description

    return any(v.name == name for v in read_model_description(str(fmu)).modelVariables)


# --- identification -----------------------------------------------------------------------------


@dataclass(frozen=True)
class IdentifiedModel:
    r"""The identified closed loop ``M(s)`` (P-only, gain ``K_p_step``) and ``G(s)`` of Eq. 16.

    ``M(s) = K w^2 e^{-sT} / (s^2 + 2 zeta w s + w^2)`` (order 2) or the same times
    ``p / (s + p)`` (order 3); ``f_bar = y0 + M * (f_ref - f_ref[0])`` for data that start at
    rest. ``G(s) = M / (K_p_step (1 - M))``.
    """

    order: int
    K: float
    w: float
    zeta: float
    T: float
    p: float | None
    y0: float
    K_p_step: float
    fit_r2: float = float("nan")
    rmse: float = float("nan")
    bic: float = float("nan")
    n_samples: int = 0
    dt: float = 1e-3
    candidates: dict[int, dict[str, float]] = field(default_factory=dict)

    def _rational_parts(self) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator of ``M(s) e^{sT}`` (the delay-free part)."""
        num = np.array([self.K * self.w**2])
        den = np.array([1.0, 2.0 * self.zeta * self.w, self.w**2])
        if self.order == 3:
            num = num * self.p
            den = np.polymul(den, [1.0, self.p])
        return num, den

    def M_response(self, w: np.ndarray | float) -> np.ndarray:
        """``M(jw)`` with the exact delay ``e^{-jwT}``."""
        s = 1j * np.asarray(w, dtype=float)
        num, den = self._rational_parts()
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * self.T)

    def G_response(self, w: np.ndarray | float) -> np.ndarray:
        """``G(jw) = M / (K_p (1 - M))`` (Eq. 16 solved for G) with the exact delay."""
        m = self.M_response(w)
        return m / (self.K_p_step * (1.0 - m))

    def M_tf(self, pade_order: int) -> Any:
        """``M(s)`` as a ``control.TransferFunction``, delay by a Pade approximant (order n)."""
        num, den = self._rational_parts()
        m = control.tf(num, den)
        if self.T > 0.0 and pade_order > 0:
            m = m * control.tf(*control.pade(self.T, pade_order))
        return m

    def G_tf(self, pade_order: int) -> Any:
        """``G(s) = M / (K_p (1 - M))`` (Eq. 16) as a rational transfer function.

        ``control.feedback(M, 1, sign=+1) = M / (1 - M)``; no pole-zero cancellation happens
        (numerator ``K w^2 (p) P_num``, denominator ``den P_den - K w^2 (p) P_num``).
        """
        return control.feedback(self.M_tf(pade_order), 1, sign=1) / self.K_p_step

    def simulate(self, time: np.ndarray, f_ref: np.ndarray) -> np.ndarray:
        """The model's mean force on a uniform grid: ZOH input, exact (interpolated) delay."""
        time = np.asarray(time, dtype=float)
        return _model_response(
            self.order,
            self.y0,
            self.K,
            self.w,
            self.zeta,
            self.T,
            self.p,
            time,
            np.asarray(f_ref, dtype=float) - float(f_ref[0]),
        )

    def as_dict(self) -> dict[str, Any]:
        """Parameters and fit statistics, JSON-friendly."""
        return {
            "order": self.order,
            "K": self.K,
            "w": self.w,
            "zeta": self.zeta,
            "T": self.T,
            "p": self.p,
            "y0": self.y0,
            "K_p_step": self.K_p_step,
            "fit_r2": self.fit_r2,
            "rmse": self.rmse,
            "bic": self.bic,
            "n_samples": self.n_samples,
            "candidates": {str(k): v for k, v in self.candidates.items()},
        }


def _model_response(
    order: int,
    y0: float,
    K: float,
    w: float,
    zeta: float,
    T: float,
    p: float | None,
    time: np.ndarray,
    du: np.ndarray,
) -> np.ndarray:
    """``y0 + M * du`` at the sample times: exact ZOH discretization of the delay-free part
    (``scipy.signal.cont2discrete``, then ``lfilter`` from rest), then the dead time ``T`` as a
    shift of the output, linearly interpolated between samples (continuous in ``T``)."""
    dt = time[1] - time[0]
    num = [K * w**2]
    den = [1.0, 2.0 * zeta * w, w**2]
    if order == 3:
        num = [K * w**2 * p]
        den = np.polymul(den, [1.0, p])
    numd, dend, _ = signal.cont2discrete((num, den), dt, method="zoh")
    y = signal.lfilter(np.ravel(numd), np.ravel(dend), du)
    if T > 0.0:
        y = np.interp(time - T, time, y, left=0.0)
    return y0 + y


def _initial_guesses(t: np.ndarray, u: np.ndarray, y: np.ndarray, k: int) -> list[np.ndarray]:
    """Start values ``[y0, K, ln w, zeta, T]`` from the step's shape (overshoot, period)."""
    du = u[-1] - u[0]
    y0 = float(np.mean(y[max(0, k - max(5, k // 2)) : k])) if k > 0 else float(y[0])
    tail = y[int(0.9 * len(y)) :]
    yf = float(np.mean(tail))
    K = (yf - y0) / du if du != 0.0 else 1.0
    ts = t[k]
    r = (y[k:] - y0) / (yf - y0) if yf != y0 else np.zeros(len(y) - k)
    tr = t[k:] - ts
    duration = t[-1] - ts
    above = np.flatnonzero(r > 0.1)
    t10 = float(tr[above[0]]) if above.size else 0.1 * duration
    peaks, _ = signal.find_peaks(r, prominence=0.02)
    peaks = [i for i in peaks if r[i] > 1.0]
    guesses = []
    if peaks:
        os_ = min(max(r[peaks[0]] - 1.0, 1e-3), 0.99)
        lo = math.log(os_)
        zeta = -lo / math.sqrt(math.pi**2 + lo**2)
        troughs, _ = signal.find_peaks(-r, prominence=0.02)
        troughs = [i for i in troughs if i > peaks[0]]
        if len(peaks) > 1:
            wd = 2.0 * math.pi / (tr[peaks[1]] - tr[peaks[0]])
        elif troughs:
            wd = math.pi / (tr[troughs[0]] - tr[peaks[0]])
        else:
            wd = math.pi / max(tr[peaks[0]] - 0.5 * t10, 1e-3 * duration)
        pairs = [(zeta, wd / math.sqrt(1.0 - zeta**2))]
    else:
        above63 = np.flatnonzero(r > 0.63)
        t63 = float(tr[above63[0]]) if above63.size else 0.5 * duration
        pairs = [(0.8, 2.0 / max(t63, 1e-6)), (1.5, 3.0 / max(t63, 1e-6))]
    for zeta, w in pairs:
        for frac in (0.0, 0.5, 0.8):
            guesses.append(np.array([y0, K, math.log(w), zeta, frac * t10]))
    return guesses


def fit_step_model(
    data: StepData,
    K_p_step: float | None = None,
    *,
    order: int | str = "auto",
    max_delay: float | None = None,
) -> IdentifiedModel:
    r"""Fit ``M(s)`` (second or third order with dead time) to a step response.

    Method: nonlinear least squares (``scipy.optimize.least_squares``, trust-region reflective,
    multi-start from the step's overshoot and oscillation period) of the simulated response of
    the model to the recorded ``f_ref`` (:meth:`IdentifiedModel.simulate`) against the recorded
    mean force, over all samples. Parameters ``y0, K, ln w, zeta in [0.005, 5], T in [0, T_max],
    (ln p)``; ``T_max = max_delay`` or half of the time after the step.

    Order selection (``order="auto"``): both orders are fitted; the third order is taken only if
    it lowers the Bayesian information criterion ``BIC = n ln(SSE/n) + k ln n`` by more than 10
    (k = 5 or 6 parameters). Fit quality: ``fit_r2 = 1 - SSE / sum((y - mean(y))^2)``.

    ``K_p_step``: the proportional gain of the experiment (needed for G, Eq. 16); default
    ``data.K_p``.
    """
    kp = K_p_step if K_p_step is not None else data.K_p
    if kp is None or not np.isfinite(kp) or kp <= 0.0:
        raise TuningError(
            "the step experiment's proportional gain K_p (> 0) is needed to compute G from "
            f"Eq. 16; got {kp!r} (give --k-p-step)"
        )
    if order not in ("auto", 2, 3):
        raise TuningError(f"order must be 2, 3 or 'auto', got {order!r}")
    d = data.uniform()
    t, u, y = d.time, d.f_ref, d.f_mean
    k = d.step_index
    du_in = u - u[0]
    dt = float(t[1] - t[0])
    n = y.size
    t_max = max_delay if max_delay is not None else 0.5 * (t[-1] - t[k])
    sst = float(np.sum((y - np.mean(y)) ** 2))
    if sst <= 0.0:
        raise TuningError("the mean force is constant: nothing to identify")
    yscale = max(float(np.std(y)), 1e-12)
    w_hi = math.log(math.pi / dt * 2.0)
    w_lo = math.log(0.1 / (t[-1] - t[0]))

    def resid(x: np.ndarray, ordr: int) -> np.ndarray:
        p = math.exp(x[5]) if ordr == 3 else None
        yy = _model_response(ordr, x[0], x[1], math.exp(x[2]), x[3], x[4], p, t, du_in)
        return (yy - y) / yscale

    lo2 = [-np.inf, -np.inf, w_lo, 0.005, 0.0]
    hi2 = [np.inf, np.inf, w_hi, 5.0, t_max]

    def run(x0: np.ndarray, ordr: int) -> optimize.OptimizeResult:
        lo = lo2 + ([w_lo] if ordr == 3 else [])
        hi = hi2 + ([w_hi] if ordr == 3 else [])
        x0 = np.clip(x0, np.array(lo) + 1e-12, np.array(hi) - 1e-12)
        return optimize.least_squares(
            resid, x0, bounds=(lo, hi), args=(ordr,), x_scale="jac", method="trf", max_nfev=200
        )

    fits: dict[int, optimize.OptimizeResult] = {}
    best2 = min((run(g, 2) for g in _initial_guesses(t, u, y, k)), key=lambda r: r.cost)
    fits[2] = best2
    if order in ("auto", 3):
        x2 = best2.x
        starts = [
            np.r_[x2[:4], x2[4] * f, x2[2] + math.log(m)] for m in (3.0, 10.0) for f in (1.0, 0.5)
        ]
        starts.append(np.r_[x2[:2], x2[2] + math.log(1.5), x2[3], 0.0, x2[2]])
        fits[3] = min((run(g, 3) for g in starts), key=lambda r: r.cost)

    stats = _order_stats(fits, yscale, sst, n, {2: 5, 3: 6})
    chosen = _choose_order(stats, order, 2, 3)
    x = fits[chosen].x
    return IdentifiedModel(
        order=chosen,
        K=float(x[1]),
        w=math.exp(x[2]),
        zeta=float(x[3]),
        T=float(x[4]),
        p=math.exp(x[5]) if chosen == 3 else None,
        y0=float(x[0]),
        K_p_step=float(kp),
        fit_r2=stats[chosen]["fit_r2"],
        rmse=math.sqrt(stats[chosen]["sse"] / n),
        bic=stats[chosen]["bic"],
        n_samples=n,
        dt=dt,
        candidates=stats,
    )


# --- design -------------------------------------------------------------------------------------


def pade_order_for(T: float, w_max: float, tol: float = _PADE_TOL) -> tuple[int, float]:
    """Smallest Pade order n <= 20 whose phase error ``|arg(P_n(jw) e^{jwT})|`` stays below
    ``tol`` rad for all ``w <= w_max``; returns ``(n, largest error below w_max)`` (``(0, 0)``
    for ``T = 0``). If 20 is not enough, returns 20 and its (larger) error."""
    if T <= 0.0:
        return 0, 0.0
    s = 1j * np.linspace(0.0, w_max, 400)[1:]
    err = math.inf
    for n in range(1, _PADE_MAX + 1):
        num, den = control.pade(T, n)
        err = float(
            np.max(np.abs(np.angle(np.polyval(num, s) / np.polyval(den, s) * np.exp(s * T))))
        )
        if err <= tol:
            return n, err
    return _PADE_MAX, err


def pid_tf(K_p: float, K_i: float, K_d: float) -> Any:
    """``R(s) = K_p + K_i / s + K_d s = (K_d s^2 + K_p s + K_i) / s`` (Eq. 15)."""
    return control.tf([K_d, K_p, K_i], [1.0, 0.0])


def _finite(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def loop_margins(H: Any) -> dict[str, Any]:
    """Margins of an open loop with python-control's ``stability_margins``.

    ``gain_margin_db = 20 log10(K_g)`` at the phase crossover ``w_pc`` (arg H = -180 deg) that
    python-control selects (the one with GM closest to 0 dB), ``phase_margin_deg`` at the gain
    crossover ``w_gc`` (|H| = 1) with the smallest |PM|; ``None`` when there is no crossover
    (infinite margin). All crossovers are listed too. Works for a ``TransferFunction``
    (polynomial method) and an ``FRD`` (spline interpolation, only inside its grid).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        gm, pm, sm, wpc, wgc, wms = control.stability_margins(H)
        gms, pms, _, wpcs, wgcs, _ = control.stability_margins(H, returnall=True)
    gm_db = 20.0 * math.log10(gm) if gm > 0 and math.isfinite(gm) else None
    return {
        "gain_margin_db": gm_db,
        "w_pc": _finite(wpc) if gm_db is not None else None,
        "phase_margin_deg": _finite(pm),
        "w_gc": _finite(wgc) if math.isfinite(pm) else None,
        "stability_margin": _finite(sm),
        "w_pc_all": [float(v) for v in np.atleast_1d(wpcs)],
        "gain_margin_db_all": [
            20.0 * math.log10(v) if v > 0 and math.isfinite(v) else None for v in np.atleast_1d(gms)
        ],
        "w_gc_all": [float(v) for v in np.atleast_1d(wgcs)],
        "phase_margin_deg_all": [float(v) for v in np.atleast_1d(pms)],
    }


@dataclass
class Design:
    """A PID design: gains, how the free parameter was fixed, the loop and its margins."""

    K_p: float
    K_i: float
    K_d: float
    w_gc: float
    phi_m: float
    mode: str
    R_gc: complex
    pade_order: int
    margins: dict[str, Any]
    margins_frd: dict[str, Any]
    closed_loop_stable: bool
    H: Any  # control.TransferFunction: R(s) G_n(s)
    warnings: list[str] = field(default_factory=list)


class _Loop:
    """Everything the design needs from an identified model (G on the jw axis, rational G)."""

    def __init__(self, model: IdentifiedModel, w_max: float):
        self.model = model
        self.w_max = w_max
        self.n, self.pade_error = pade_order_for(model.T, w_max)
        self.G = model.G_tf(self.n)

    def H(self, K_p: float, K_i: float, K_d: float) -> Any:
        return pid_tf(K_p, K_i, K_d) * self.G


def _gains_from_ki(R_gc: complex, w_gc: float, K_i: float) -> tuple[float, float, float]:
    """Eq. 17: ``K_p = Re R``; Eq. 18 solved for ``K_d = (Im R + K_i / w_gc) / w_gc``."""
    return R_gc.real, K_i, (R_gc.imag + K_i / w_gc) / w_gc


def _feasible_phase_margins(arg_g_deg: float) -> str:
    """The phase margins in (0, 180) deg for which Eq. 17 gives K_p > 0 at a frequency where
    arg G = ``arg_g_deg``: phi_m - arg G in (90, 270) deg modulo 360, as text."""
    lo = (90.0 + arg_g_deg) % 360.0
    parts = []
    for start in (lo - 360.0, lo):  # the open interval (start, start + 180), and one turn up
        a, b = max(start, 0.0), min(start + 180.0, 180.0)
        if a < b:
            parts.append(f"({a:.1f}, {b:.1f})")
    return " or ".join(parts) or "none of (0, 180)"


def design_pid(
    model: IdentifiedModel,
    w_gc: float = PAPER["w_gc"],
    phi_m: float = PAPER["phi_m"],
    *,
    K_i: float | None = None,
    K_d: float | None = None,
    gain_margin_db: float | None = None,
    w_pc: float | None = None,
    w_max: float | None = None,
) -> Design:
    r"""PID gains from Eqs. 17 and 18 for the gain crossover ``w_gc`` (rad/s), phase margin
    ``phi_m`` (deg), and exactly one of (default ``K_i = 14.3``, the paper's):

    * ``K_i``: ``K_d = (Im R(j w_gc) + K_i / w_gc) / w_gc`` (Eq. 18).
    * ``K_d``: ``K_i = w_gc (K_d w_gc - Im R(j w_gc))`` (Eq. 18).
    * ``gain_margin_db``: the ``K_i`` on the line of Eq. 18 whose loop has this gain margin
      (python-control's margins on the Pade loop), searched with ``K_i, K_d >= 0``, i.e.
      ``K_i >= max(0, -w_gc Im R)``: a log scan of ``K_i`` then Brent's method; the smallest
      such ``K_i`` is returned.
    * ``w_pc``: the phase crossover at ``w_pc``, i.e. ``arg R(j w_pc) = -pi - arg G(j w_pc)``
      (mod 2 pi). With ``Re R = K_p > 0`` this needs the angle ``theta`` in (-90, 90) deg;
      then ``K_d w_pc - K_i / w_pc = K_p tan(theta)`` and Eq. 18 are two linear equations in
      ``K_i, K_d`` (regular for ``w_pc != w_gc``).

    ``R(j w_gc) = -e^{j phi_m} / G(j w_gc)`` uses the exact delay. Raises TuningError for an
    infeasible request (``K_p <= 0``, an unreachable gain margin or phase crossover).
    """
    given = [v is not None for v in (K_i, K_d, gain_margin_db, w_pc)]
    if sum(given) > 1:
        raise TuningError("give only one of K_i, K_d, gain_margin_db, w_pc")
    if sum(given) == 0:
        K_i = DEFAULT_K_I
    if not (w_gc > 0.0 and math.isfinite(w_gc)):
        raise TuningError(f"w_gc must be > 0 rad/s, got {w_gc}")
    if not 0.0 < phi_m < 180.0:
        raise TuningError(f"phi_m must be in (0, 180) deg, got {phi_m}")
    w_nyq = math.pi / model.dt
    w_max_given = w_max
    if w_max is None:
        w_max = min(w_nyq, 20.0 * w_gc)
    loop = _Loop(model, w_max)
    G_gc = complex(model.G_response(w_gc))
    R_gc = -np.exp(1j * math.radians(phi_m)) / G_gc
    if R_gc.real <= 0.0:
        arg_gc = math.degrees(np.angle(G_gc))
        raise TuningError(
            f"Eq. 17 gives K_p = Re R(j w_gc) = {R_gc.real:.4g} <= 0 for w_gc = {w_gc} rad/s and "
            f"phi_m = {phi_m} deg (arg G(j w_gc) = {arg_gc:.1f} deg): K_p > 0 needs "
            f"cos(phi_m - arg G(j w_gc)) < 0, at this w_gc a phase margin in "
            f"{_feasible_phase_margins(arg_gc)} deg; or another w_gc"
        )
    notes: list[str] = []
    if K_i is not None:
        mode = "K_i"
        gains = _gains_from_ki(R_gc, w_gc, float(K_i))
    elif K_d is not None:
        mode = "K_d"
        gains = (R_gc.real, w_gc * (float(K_d) * w_gc - R_gc.imag), float(K_d))
    elif w_pc is not None:
        mode = "w_pc"
        if not w_pc > 0.0 or abs(w_pc - w_gc) < 1e-9 * w_gc:
            raise TuningError(f"w_pc must be > 0 and differ from w_gc, got {w_pc}")
        G_pc = complex(model.G_response(w_pc))
        theta = float(np.angle(np.exp(1j * (-math.pi - np.angle(G_pc)))))
        if abs(theta) >= math.pi / 2 - 1e-9:
            raise TuningError(
                f"no PID with K_p = {R_gc.real:.4g} > 0 puts the phase crossover at w_pc = {w_pc} "
                f"rad/s: R(j w_pc) would need the angle {math.degrees(theta):.1f} deg "
                "(|angle| < 90 deg needed)"
            )
        a = np.array([[w_gc, -1.0 / w_gc], [w_pc, -1.0 / w_pc]])
        b = np.array([R_gc.imag, R_gc.real * math.tan(theta)])
        kd, ki = np.linalg.solve(a, b)
        gains = (R_gc.real, float(ki), float(kd))
    else:
        mode = "gain_margin_db"
        gains = _search_gain_margin(loop, R_gc, w_gc, float(gain_margin_db))
    kp, ki, kd = (float(g) for g in gains)
    if ki < 0.0:
        notes.append(f"K_i = {ki:.4g} < 0")
    if kd < 0.0:
        notes.append(f"K_d = {kd:.4g} < 0 (K_i >= {-w_gc * R_gc.imag:.4g} gives K_d >= 0)")
    margins_frd = loop_margins(_frd_loop(model, kp, ki, kd, w_gc, w_nyq))
    w_pc_exact = margins_frd["w_pc"]
    if w_max_given is None and w_pc_exact is not None and 2.0 * w_pc_exact > loop.w_max:
        # the phase crossover lies beyond the range the Pade order was chosen for: widen it
        loop = _Loop(model, min(w_nyq, 2.0 * w_pc_exact))
    if loop.pade_error > _PADE_TOL:
        notes.append(
            f"the Pade approximation of order {loop.n} of the delay {model.T:.4g} s has a phase "
            f"error up to {loop.pade_error:.2g} rad below {loop.w_max:.4g} rad/s"
        )
    H = loop.H(kp, ki, kd)
    margins = loop_margins(H)
    cl_poles = _poles(control.feedback(H, 1))
    stable = bool(np.all(np.real(cl_poles) < 0.0))
    if not stable:
        notes.append("the designed closed loop (Pade model) is unstable")
    n_rhp = int(np.sum(np.real(_poles(loop.G)) > 0.0))
    if n_rhp:
        notes.append(
            f"G(s) has {n_rhp} unstable pole(s) (M(0) = K = {model.K:.4g} >= 1?): gain and phase "
            "margins do not certify stability; check the closed-loop poles"
        )
    for key in ("gain_margin_db", "phase_margin_deg"):
        a_, b_ = margins[key], margins_frd[key]
        if (a_ is None) != (b_ is None) or (
            a_ is not None and abs(a_ - b_) > 1e-3 * max(1.0, abs(a_))
        ):
            notes.append(
                f"{key}: Pade loop (order {loop.n}) gives {a_}, exact-delay FRD gives {b_}"
            )
    return Design(
        kp,
        ki,
        kd,
        float(w_gc),
        float(phi_m),
        mode,
        complex(R_gc),
        loop.n,
        margins,
        margins_frd,
        stable,
        H,
        notes,
    )


def _poles(sys: Any) -> np.ndarray:
    """Poles of a transfer function (``control.poles``; ``control.pole`` before 0.9.1)."""
    return np.asarray((getattr(control, "poles", None) or control.pole)(sys))


def _frd_loop(model: IdentifiedModel, kp: float, ki: float, kd: float, w_gc: float, w_hi: float):
    """``control.frd`` of ``R(jw) G(jw)`` with the exact delay on a log grid (w_gc included)."""
    w = np.unique(np.r_[np.logspace(math.log10(w_gc / 1000.0), math.log10(w_hi), 4000), w_gc])
    R = kp + 1j * (kd * w - ki / w)
    return control.frd(R * model.G_response(w), w)


def _search_gain_margin(
    loop: _Loop, R_gc: complex, w_gc: float, target_db: float
) -> tuple[float, float, float]:
    """``K_i`` on Eq. 18's line (``K_i, K_d >= 0``) with gain margin ``target_db``."""
    ki_lo = max(0.0, -w_gc * R_gc.imag)
    span = abs(R_gc) * w_gc
    kis = np.r_[ki_lo, ki_lo + span * np.logspace(-4, 3, 57)]

    def gm_db(ki: float) -> float:
        kp, ki_, kd = _gains_from_ki(R_gc, w_gc, ki)
        g = loop_margins(loop.H(kp, ki_, kd))["gain_margin_db"]
        return math.inf if g is None else g

    values = np.array([gm_db(k) for k in kis])
    diff = values - target_db
    for i in range(len(kis) - 1):
        a, b = diff[i], diff[i + 1]
        if not (np.isfinite(a) and np.isfinite(b)) or a * b > 0.0:
            continue
        if a == 0.0:
            return _gains_from_ki(R_gc, w_gc, float(kis[i]))
        ki = optimize.brentq(lambda k: gm_db(k) - target_db, kis[i], kis[i + 1], xtol=1e-12)
        if abs(gm_db(ki) - target_db) < 1e-6:
            return _gains_from_ki(R_gc, w_gc, float(ki))
    finite = values[np.isfinite(values)]
    reach = (
        f"{finite.min():.3g} to {finite.max():.3g} dB" if finite.size else "no finite gain margin"
    )
    raise TuningError(
        f"no K_i >= {ki_lo:.4g} (with K_d >= 0) gives a gain margin of {target_db} dB at "
        f"w_gc = {w_gc} rad/s: the scan reaches {reach}"
    )


# --- identification from a PI closed loop (Eq. 16 with R = K_p + K_i / s + K_d s) ---------------


def pid_response(K_p: float, K_i: float, K_d: float, w: np.ndarray | float) -> np.ndarray:
    """``R(jw) = K_p + K_i / (jw) + K_d jw`` (Eq. 15 on the imaginary axis, ``w > 0``)."""
    s = 1j * np.asarray(w, dtype=float)
    return K_p + K_i / s + K_d * s


def g_from_closed_loop(
    M: np.ndarray | complex, w: np.ndarray | float, K_p: float, K_i: float = 0.0, K_d: float = 0.0
) -> np.ndarray:
    r"""Eq. 16 solved for ``G`` with the full PID of Eq. 15, pointwise on the ``jw`` axis.

    ``M = R G / (1 + R G)``  =>  ``G(jw) = M(jw) / (R(jw) (1 - M(jw)))``, with
    ``R(jw) = K_p + K_i / (jw) + K_d jw``. For ``K_i = K_d = 0`` it is the P-only inversion
    ``G = M / (K_p (1 - M))`` of :meth:`IdentifiedModel.G_response`.
    """
    M = np.asarray(M, dtype=complex)
    return M / (pid_response(K_p, K_i, K_d, w) * (1.0 - M))


def _tf_coeffs(sys: Any) -> tuple[np.ndarray, np.ndarray]:
    num, den = control.tfdata(sys)
    return np.atleast_1d(np.asarray(num[0][0], float)), np.atleast_1d(np.asarray(den[0][0], float))


def g_tf_from_closed_loop(M: Any, K_p: float, K_i: float = 0.0, K_d: float = 0.0) -> Any:
    r"""Eq. 16 solved for ``G`` as a rational transfer function, for ``R`` of Eq. 15.

    With ``M = N_M / D_M`` and ``R = (K_d s^2 + K_p s + K_i) / s``::

        G = M / (R (1 - M)) = s N_M / ((K_d s^2 + K_p s + K_i) (D_M - N_M)).

    With integral action (``K_i > 0``) and a loop that is stable with a finite ``G(0) != 0``,
    ``M(0) = 1``: ``D_M - N_M`` has a root at ``s = 0`` that cancels the ``s`` of the numerator.
    Its constant coefficient is set exactly to zero when it is below ``1e-9 |D_M(0)|`` and common
    factors ``s`` of numerator and denominator are removed, so no spurious pole/zero pair at the
    origin is left for the margins and closed-loop poles. For ``K_i = K_d = 0`` this is
    ``M / (K_p (1 - M))``.
    """
    nm, dm = _tf_coeffs(M)
    n = max(nm.size, dm.size)
    nm = np.r_[np.zeros(n - nm.size), nm]
    dm = np.r_[np.zeros(n - dm.size), dm]
    diff = dm - nm
    if abs(diff[-1]) <= 1e-9 * max(abs(dm[-1]), 1e-300):
        diff[-1] = 0.0
    rnum = np.trim_zeros(np.array([K_d, K_p, K_i], dtype=float), "f")
    if rnum.size == 0:
        raise TuningError("the controller of the experiment is zero (K_p = K_i = K_d = 0)")
    num = np.polymul(nm, [1.0, 0.0])
    den = np.polymul(rnum, diff)
    while num.size > 1 and den.size > 1 and num[-1] == 0.0 and den[-1] == 0.0:
        num, den = num[:-1], den[:-1]
    num = np.trim_zeros(num, "f")
    den = np.trim_zeros(den, "f")
    return control.tf(num, den)


def _lti_response(
    num: Sequence[float], den: Sequence[float], T: float, time: np.ndarray, du: np.ndarray
) -> np.ndarray:
    """Response of ``e^{-sT} num/den`` to the zero-order-held ``du`` from rest (exact ZOH
    discretization, then the dead time as a linearly interpolated output shift)."""
    dt = time[1] - time[0]
    numd, dend, _ = signal.cont2discrete((num, den), dt, method="zoh")
    y = signal.lfilter(np.ravel(numd), np.ravel(dend), du)
    if T > 0.0:
        y = np.interp(time - T, time, y, left=0.0)
    return y


@dataclass(frozen=True)
class PiIdentifiedModel:
    r"""``M(s)`` identified from a step of a loop closed by a PI(D) ``R`` (Eq. 15), and ``G``.

    Structure (integral action: ``M(0) = 1``, a zero for the proportional feedthrough)::

        order 1:  M(s) = e^{-sT} (1 + z s) / (1 + tau s)
        order 2:  M(s) = e^{-sT} w^2 (1 + z s) / (s^2 + 2 zeta w s + w^2)

    ``f_bar = y0 + M * (f_ref - f_ref[0])``; ``G = M / (R (1 - M))`` (Eq. 16, generalized:
    :func:`g_from_closed_loop`, :func:`g_tf_from_closed_loop`) with the experiment's
    ``R(s) = K_p_id + K_i_id / s + K_d_id s``. ``K_static`` is the measured ratio of the mean
    force's change to the ``f_ref`` step (1 for an ideal loop with integral action), a check.
    """

    order: int
    tau: float | None
    w: float | None
    zeta: float | None
    z: float
    T: float
    y0: float
    K_p_id: float
    K_i_id: float
    K_d_id: float = 0.0
    fit_r2: float = float("nan")
    rmse: float = float("nan")
    bic: float = float("nan")
    n_samples: int = 0
    dt: float = 1e-3
    K_static: float = float("nan")
    candidates: dict[int, dict[str, float]] = field(default_factory=dict)

    K = 1.0  # M(0) by construction (used by the design's warnings)
    identification = "PI"

    @property
    def K_p_step(self) -> float:
        """The experiment's proportional gain (the name the P-only model uses)."""
        return self.K_p_id

    def _rational_parts(self) -> tuple[np.ndarray, np.ndarray]:
        if self.order == 1:
            return np.array([self.z, 1.0]), np.array([self.tau, 1.0])
        w2 = self.w**2
        return np.array([w2 * self.z, w2]), np.array([1.0, 2.0 * self.zeta * self.w, w2])

    def M_response(self, w: np.ndarray | float) -> np.ndarray:
        """``M(jw)`` with the exact delay."""
        s = 1j * np.asarray(w, dtype=float)
        num, den = self._rational_parts()
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * self.T)

    def G_response(self, w: np.ndarray | float) -> np.ndarray:
        """``G(jw) = M / (R (1 - M))`` (generalized Eq. 16) with the exact delay."""
        return g_from_closed_loop(self.M_response(w), w, self.K_p_id, self.K_i_id, self.K_d_id)

    def M_tf(self, pade_order: int) -> Any:
        """``M(s)`` as a ``control.TransferFunction``, the delay by a Pade approximant."""
        m = control.tf(*self._rational_parts())
        if self.T > 0.0 and pade_order > 0:
            m = m * control.tf(*control.pade(self.T, pade_order))
        return m

    def G_tf(self, pade_order: int) -> Any:
        """``G(s)`` rational (:func:`g_tf_from_closed_loop` of :meth:`M_tf`)."""
        return g_tf_from_closed_loop(self.M_tf(pade_order), self.K_p_id, self.K_i_id, self.K_d_id)

    def simulate(self, time: np.ndarray, f_ref: np.ndarray) -> np.ndarray:
        """The model's mean force on a uniform grid: ZOH input, exact (interpolated) delay."""
        num, den = self._rational_parts()
        f_ref = np.asarray(f_ref, dtype=float)
        return self.y0 + _lti_response(
            num, den, self.T, np.asarray(time, float), f_ref - float(f_ref[0])
        )

    def describe(self) -> str:
        """One line: structure and parameters."""
        core = (
            f"tau = {self.tau:.4g} s"
            if self.order == 1
            else f"w = {self.w:.4g} rad/s, zeta = {self.zeta:.3g}"
        )
        return (
            f"PI loop (K_p = {self.K_p_id:g}, K_i = {self.K_i_id:g}): order {self.order}, {core}, "
            f"z = {self.z * 1e3:.3g} ms, T = {self.T * 1e3:.3g} ms, R^2 = {self.fit_r2:.5f}"
        )

    def as_dict(self) -> dict[str, Any]:
        """Parameters and fit statistics, JSON-friendly."""
        return {
            "identification": "PI",
            "order": self.order,
            "tau": self.tau,
            "w": self.w,
            "zeta": self.zeta,
            "z": self.z,
            "T": self.T,
            "p": None,
            "K": 1.0,
            "K_static": self.K_static,
            "y0": self.y0,
            "K_p_step": self.K_p_id,
            "K_i_step": self.K_i_id,
            "K_d_step": self.K_d_id,
            "fit_r2": self.fit_r2,
            "rmse": self.rmse,
            "bic": self.bic,
            "n_samples": self.n_samples,
            "candidates": {str(k): v for k, v in self.candidates.items()},
        }


def fit_pi_step_model(
    data: StepData,
    K_p: float,
    K_i: float,
    K_d: float = 0.0,
    *,
    order: int | str = "auto",
    max_delay: float | None = None,
) -> PiIdentifiedModel:
    r"""Fit ``M(s)`` of :class:`PiIdentifiedModel` to a step of the loop closed by
    ``R = K_p + K_i / s + K_d s`` (the identification path for plants whose P-only step cannot
    be fitted, see the module docstring).

    The experiment: a PI that is stable with margin (small ``K_p``, moderate ``K_i``), so that
    the mean force settles smoothly within ~0.1-0.3 s. Then the loop's dynamics near its
    bandwidth, which is where a PID designed for a similar ``w_gc`` needs ``G``, dominate the
    response and a first- or second-order ``M`` with a zero and a dead time fits it.

    Method as :func:`fit_step_model`: nonlinear least squares of the simulated ZOH response
    (parameters ``y0, ln tau | (ln w, zeta in [0.005, 5]), z in [-1, 1] s, T in [0, T_max]``),
    multi-start; ``order="auto"`` takes order 2 only if it lowers the BIC by more than 10;
    ``fit_r2 = 1 - SSE / SST`` over the samples from half-way to the step on (a start-up
    transient before is left out; the loop must be at rest there). ``M(0) = 1`` is imposed
    (integral action, Eq. 16 with a finite ``G(0) != 0``); the measured static
    ratio is ``K_static``.
    """
    if not (K_i > 0.0 and math.isfinite(K_i)):
        raise TuningError(f"the PI identification needs K_i > 0, got {K_i!r}")
    if K_p < 0.0 or K_d < 0.0:
        raise TuningError(f"K_p and K_d of the experiment must be >= 0, got {K_p}, {K_d}")
    if order not in ("auto", 1, 2):
        raise TuningError(f"order must be 1, 2 or 'auto', got {order!r}")
    d = data.uniform()
    k0 = d.step_index // 2  # fit from half-way to the step: leave a start-up transient out
    t, u, y = d.time[k0:], d.f_ref[k0:], d.f_mean[k0:]
    k = d.step_index - k0
    du_in = u - u[0]
    du = float(u[-1] - u[0])
    dt = float(t[1] - t[0])
    n = y.size
    t_max = max_delay if max_delay is not None else 0.25 * (t[-1] - t[k])
    sst = float(np.sum((y - np.mean(y)) ** 2))
    if sst <= 0.0:
        raise TuningError("the mean force is constant: nothing to identify")
    yscale = max(float(np.std(y)), 1e-12)
    y0g = float(np.mean(y[max(0, k - max(5, k // 4)) : k])) if k > 0 else float(y[0])
    yf = float(np.mean(y[int(0.9 * n) :]))
    K_static = (yf - y0g) / du
    r = (y[k:] - y0g) / du
    tr = t[k:] - t[k]
    first = np.flatnonzero(np.abs(r) > 0.01)
    t_first = float(tr[first[0]]) if first.size else 0.0
    above = np.flatnonzero(r > 0.63)
    t63 = max(float(tr[above[0]]) - t_first, 2.0 * dt) if above.size else 0.3 * tr[-1]
    i_jump = min(first[0] + 1, r.size - 1) if first.size else 0
    jump = float(np.clip(r[i_jump], 0.0, 0.9))
    w_lo, w_hi = math.log(0.1 / (t[-1] - t[0])), math.log(math.pi / dt * 2.0)
    tau_lo, tau_hi = math.log(0.1 * dt), math.log(10.0 * (t[-1] - t[0]))

    def model_y(x: np.ndarray, ordr: int) -> np.ndarray:
        if ordr == 1:
            tau = math.exp(x[1])
            num, den, z, T = [x[2], 1.0], [tau, 1.0], x[2], x[3]
        else:
            w = math.exp(x[1])
            z, T = x[3], x[4]
            num, den = [w * w * z, w * w], [1.0, 2.0 * x[2] * w, w * w]
        return x[0] + _lti_response(num, den, T, t, du_in)

    def resid(x: np.ndarray, ordr: int) -> np.ndarray:
        return (model_y(x, ordr) - y) / yscale

    bounds = {
        1: ([-np.inf, tau_lo, -1.0, 0.0], [np.inf, tau_hi, 1.0, t_max]),
        2: ([-np.inf, w_lo, 0.005, -1.0, 0.0], [np.inf, w_hi, 5.0, 1.0, t_max]),
    }

    def run(x0: np.ndarray, ordr: int) -> optimize.OptimizeResult:
        lo, hi = (np.array(b, dtype=float) for b in bounds[ordr])
        x0 = np.clip(x0, lo + 1e-12, hi - 1e-12)
        return optimize.least_squares(
            resid, x0, bounds=(lo, hi), args=(ordr,), x_scale="jac", method="trf", max_nfev=300
        )

    fits: dict[int, optimize.OptimizeResult] = {}
    starts1 = [
        np.array([y0g, math.log(t63 * f), jump * t63 * f, T])
        for f in (1.0, 0.7)
        for T in (max(t_first - dt, 0.0), 0.5 * t_first)
    ]
    fits[1] = min((run(g, 1) for g in starts1), key=lambda r_: r_.cost)
    if order in ("auto", 2):
        x1 = fits[1].x
        tau1 = math.exp(x1[1])
        starts2 = [
            np.array([x1[0], -math.log(tau1 * f), zeta, x1[2], x1[3]])
            for f, zeta in ((0.5, 1.0), (0.3, 1.5), (1.0, 0.7), (0.7, 0.4))
        ]
        fits[2] = min((run(g, 2) for g in starts2), key=lambda r_: r_.cost)
    stats = _order_stats(fits, yscale, sst, n, {1: 4, 2: 5})
    chosen = _choose_order(stats, order, 1, 2)
    x = fits[chosen].x
    common = {
        "y0": float(x[0]),
        "K_p_id": float(K_p),
        "K_i_id": float(K_i),
        "K_d_id": float(K_d),
        "fit_r2": stats[chosen]["fit_r2"],
        "rmse": math.sqrt(stats[chosen]["sse"] / n),
        "bic": stats[chosen]["bic"],
        "n_samples": n,
        "dt": dt,
        "K_static": float(K_static),
        "candidates": stats,
    }
    if chosen == 1:
        return PiIdentifiedModel(1, math.exp(x[1]), None, None, float(x[2]), float(x[3]), **common)
    return PiIdentifiedModel(
        2, None, math.exp(x[1]), float(x[2]), float(x[3]), float(x[4]), **common
    )


def measure_g_sine(
    w: float,
    K_p: float,
    K_i: float,
    K_d: float = 0.0,
    *,
    f_level: float = 17.5,
    amplitude: float = 1.0,
    t_start: float = 0.5,
    settle_periods: int = 3,
    periods: int = 4,
    position: Sequence[float] = (0.0, 0.0, 0.0),
    fmu_dir: str | Path = "build/fmus",
    parameters: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    r"""A direct cross-check of ``G(j w)``: a sinusoidal ``f_ref`` through the closed loop.

    ``f_ref(t) = f_level + amplitude sin(w (t - t_start))`` from ``t_start`` on, with the loop
    closed by ``R = K_p + K_i / s + K_d s`` in the co-simulation (:func:`run_step_experiment`'s
    system). After ``settle_periods`` periods the complex amplitudes ``U, Y`` of ``f_ref`` and
    of the mean force (Eq. 20) are fitted by linear least squares (``a sin + b cos + c`` over
    ``periods`` whole periods; ``a sin + b cos = Im((a + j b) e^{j w t})``), so ``M(jw) = Y / U``
    and, by Eq. 16 solved for ``G`` (:func:`g_from_closed_loop`), ``G(jw) = M / (R (1 - M))``
    with the continuous ``R(jw)``. Returns ``w``, ``M``, ``G`` (complex), ``G_abs``,
    ``G_phase_deg``, ``M_abs``, ``M_phase_deg``.
    """
    period = 2.0 * math.pi / w
    t_end = math.ceil((t_start + (settle_periods + periods) * period + 0.01) / 1e-3) * 1e-3
    t0, f, a = float(t_start), float(f_level), float(amplitude)
    data = run_step_experiment(
        K_p,
        f,
        f + a,
        t0,
        t_end,
        position,
        fmu_dir,
        parameters={
            "Controller.K_i": float(K_i),
            "Controller.K_d": float(K_d),
            **(parameters or {}),
        },
        f_ref_signal=lambda t: f + (a * math.sin(w * (t - t0)) if t >= t0 - 1e-12 else 0.0),
    )
    t = data.time
    sel = (t >= t0 + settle_periods * period) & (t < t0 + (settle_periods + periods) * period)
    X = np.column_stack([np.sin(w * (t[sel] - t0)), np.cos(w * (t[sel] - t0)), np.ones(sel.sum())])
    cu = np.linalg.lstsq(X, data.f_ref[sel], rcond=None)[0]
    cy = np.linalg.lstsq(X, data.f_mean[sel], rcond=None)[0]
    M = complex(cy[0], cy[1]) / complex(cu[0], cu[1])
    G = complex(g_from_closed_loop(M, w, K_p, K_i, K_d))
    return {
        "w": float(w),
        "M": M,
        "G": G,
        "M_abs": abs(M),
        "M_phase_deg": math.degrees(np.angle(M)),
        "G_abs": abs(G),
        "G_phase_deg": math.degrees(np.angle(G)),
    }


# --- checking a design: the closed-loop step ------------------------------------------------------


def step_metrics(
    time: np.ndarray,
    f_ref: np.ndarray,
    f_mean: np.ndarray,
    *,
    band: float = 0.02,
    tail: float = 0.1,
    diverge_factor: float = 2.0,
) -> dict[str, Any]:
    r"""Step-response metrics of the mean force ``f_bar`` (Eq. 20) for a step of ``f_ref``.

    With the step at ``t_s`` (first sample whose ``f_ref`` differs from the first), the initial
    value ``y_0`` (mean of ``f_bar`` over the last quarter before the step), the final value
    ``y_inf`` (mean over the last ``tail`` fraction of the record) and ``A = y_inf - y_0``:

    * ``overshoot_pct = 100 max(0, max_{t >= t_s} sign(A) (f_bar - y_inf)) / |A|``;
    * ``rise_time_s``: from the first crossing of ``y_0 + 0.1 A`` to the first of
      ``y_0 + 0.9 A`` (linear interpolation between samples);
    * ``settling_time_s``: from ``t_s`` until ``|f_bar - y_inf| <= band |A|`` for good (the
      exit of the last sample outside the band, linearly interpolated); ``None`` if the last
      sample is outside, or the tail varies by more than the band (not settled);
    * ``steady_state_error_n = y_inf - f_ref(t_end)`` (N), the error of the mean force;
    * ``diverged``: a non-finite value or ``|f_bar - f_ref| > diverge_factor |f_ref step|``
      anywhere from half-way to the step on (e.g. slack cables, ``f_bar -> 0``);
    * ``status``: ``"diverged"``, ``"settled"`` or ``"not settled"``.
    """
    t = np.asarray(time, float)
    r = np.asarray(f_ref, float)
    y = np.asarray(f_mean, float)
    changed = np.flatnonzero(np.abs(r - r[0]) > 1e-12 * _scale(r))
    if changed.size == 0:
        raise TuningError("f_ref never changes: no step")
    k = int(changed[0])
    t_s = float(t[k])
    step = float(r[-1] - r[0])
    out: dict[str, Any] = {
        "t_step": t_s,
        "f_ref0": float(r[0]),
        "f_ref1": float(r[-1]),
        "overshoot_pct": None,
        "rise_time_s": None,
        "settling_time_s": None,
        "steady_state_error_n": None,
        "y0": None,
        "y_final": None,
        "f_mean_min": float(np.nanmin(y)) if np.any(np.isfinite(y)) else None,
        "f_mean_max": float(np.nanmax(y)) if np.any(np.isfinite(y)) else None,
        "pre_step_std_n": None,
        "diverged": False,
        "status": "not settled",
    }
    watch = t >= 0.5 * t_s
    if not np.all(np.isfinite(y)) or np.any(np.abs(y - r)[watch] > diverge_factor * abs(step)):
        out["diverged"] = True
        out["status"] = "diverged"
        return out
    pre = y[max(0, k - max(2, k // 4)) : k]
    y0 = float(np.mean(pre)) if pre.size else float(y[0])
    n_tail = max(2, int(round(tail * (t.size - k))))
    yf = float(np.mean(y[-n_tail:]))
    A = yf - y0
    out.update(
        y0=y0,
        y_final=yf,
        steady_state_error_n=yf - float(r[-1]),
        pre_step_std_n=float(np.std(pre)) if pre.size > 1 else 0.0,
    )
    if A == 0.0:
        return out
    sgn = 1.0 if A > 0 else -1.0
    ya, ta = y[k:], t[k:]
    out["overshoot_pct"] = 100.0 * max(0.0, float(np.max(sgn * (ya - yf)))) / abs(A)

    def first_crossing(level: float) -> float | None:
        idx = np.flatnonzero(sgn * (ya - level) >= 0.0)
        if idx.size == 0:
            return None
        i = int(idx[0])
        if i == 0:
            return float(ta[0])
        y1, y2 = ya[i - 1], ya[i]
        return float(ta[i - 1] + (ta[i] - ta[i - 1]) * (level - y1) / (y2 - y1))

    t10, t90 = first_crossing(y0 + 0.1 * A), first_crossing(y0 + 0.9 * A)
    if t10 is not None and t90 is not None:
        out["rise_time_s"] = t90 - t10
    err = np.abs(ya - yf)
    lim = band * abs(A)
    outside = np.flatnonzero(err > lim)
    tail_ok = float(np.ptp(y[-n_tail:])) <= 2.0 * lim
    if outside.size == 0:
        out["settling_time_s"] = 0.0
    elif outside[-1] < ya.size - 1 and tail_ok:
        i = int(outside[-1])
        e1, e2 = err[i], err[i + 1]
        frac = (e1 - lim) / (e1 - e2) if e1 != e2 else 1.0
        out["settling_time_s"] = float(ta[i] + frac * (ta[i + 1] - ta[i]) - t_s)
    out["status"] = "settled" if out["settling_time_s"] is not None else "not settled"
    return out


def closed_loop_step(
    gains: Mapping[str, float],
    f_ref0: float = 15.0,
    f_ref1: float = 20.0,
    t_step: float = 0.5,
    t_end: float = 1.5,
    position: Sequence[float] = (0.0, 0.0, 0.0),
    fmu_dir: str | Path = "build/fmus",
    *,
    system: Any = None,
    step_size: float = 1e-3,
    parameters: Mapping[str, Any] | None = None,
    band: float = 0.02,
    progress: bool | None = False,
) -> dict[str, Any]:
    r"""The design check of Section 3.4: a closed-loop step of ``f_ref`` with the PID ``gains``.

    ``gains``: ``K_p``, ``K_i``, ``K_d`` (missing ones 0) and optionally further controller
    parameters (e.g. ``p_scale``), set as ``Controller.<name>``. The co-simulation is the one of
    :func:`run_step_experiment` (same system, platform at rest at ``position``, ``f_ref`` from
    ``f_ref0`` to ``f_ref1`` at ``t_step``), now with ``R(s) = K_p + K_i / s + K_d s``
    (Eq. 15). Metrics of the mean force (Eq. 20) by :func:`step_metrics` (``band``: the
    settling band, 2 %).

    Returns the metrics plus ``gains``, ``ok`` (the co-simulation ran to the end), ``error``
    (the master's message when it did not: a failure is a result, not an exception) and
    ``data`` (the :class:`StepData`, None on failure). ``status`` is ``"settled"``,
    ``"not settled"``, ``"diverged"`` or ``"failed"``. Missing FMUs still raise
    FileNotFoundError.
    """
    g = {"K_p": 0.0, "K_i": 0.0, "K_d": 0.0, **{k: float(v) for k, v in gains.items()}}
    params = {f"Controller.{k}": v for k, v in g.items() if k != "K_p"}
    params.update(parameters or {})
    base: dict[str, Any] = {"gains": g, "ok": True, "error": None}
    try:
        data = run_step_experiment(
            g["K_p"],
            f_ref0,
            f_ref1,
            t_step,
            t_end,
            position,
            fmu_dir,
            system=system,
            step_size=step_size,
            parameters=params,
            progress=progress,
        )
    except TuningError as exc:
        if "need 0 < t_step" in str(exc) or "coordinates" in str(exc):
            raise
        return {
            **base,
            "ok": False,
            "error": str(exc),
            "status": "failed",
            "diverged": True,
            "overshoot_pct": None,
            "rise_time_s": None,
            "settling_time_s": None,
            "steady_state_error_n": None,
            "data": None,
        }
    metrics = step_metrics(data.time, data.f_ref, data.f_mean, band=band)
    return {**base, **metrics, "data": data}


# --- the whole procedure ------------------------------------------------------------------------


def _oscillations(data: StepData, model: IdentifiedModel) -> int:
    """Number of overshoot peaks of the mean force after the step (the paper wants several)."""
    d = data.uniform()
    k = d.step_index
    y = d.f_mean[k:]
    yf = model.y0 + model.K * (d.f_ref[-1] - d.f_ref[0])
    amp = abs(yf - model.y0)
    if amp == 0.0:
        return 0
    sign = 1.0 if yf > model.y0 else -1.0
    peaks, _ = signal.find_peaks(sign * (y - yf), prominence=0.02 * amp)
    return int(sum(1 for i in peaks if sign * (y[i] - yf) > 0.01 * amp))


def tune(
    data: StepData,
    *,
    K_p_step: float | None = None,
    w_gc: float = PAPER["w_gc"],
    phi_m: float = PAPER["phi_m"],
    K_i: float | None = None,
    K_d: float | None = None,
    gain_margin_db: float | None = None,
    w_pc: float | None = None,
    order: int | str = "auto",
    K_i_step: float | None = None,
    K_d_step: float = 0.0,
    model: IdentifiedModel | PiIdentifiedModel | None = None,
) -> dict[str, Any]:
    """Identify ``M`` from the step data, design the PID, check the margins (Section 3.4).

    Identification: the paper's P-only path (:func:`fit_step_model`, ``G = M / (K_p (1 - M))``)
    by default; with ``K_i_step`` the data are a step of the loop closed by the PI(D)
    ``K_p_step + K_i_step / s + K_d_step s`` and :func:`fit_pi_step_model` with the generalized
    Eq. 16 ``G = M / (R (1 - M))`` is used (``order`` then 1, 2 or "auto"). ``model``: an
    already identified model of these data (skips the fit).

    Returns a JSON-friendly dict: ``K_p``, ``K_i``, ``K_d``, ``gain_margin_db`` (None:
    infinite), ``w_pc`` (rad/s), ``phase_margin_deg``, ``fit_r2`` (the required keys), and
    ``w_gc`` (achieved gain crossover, rad/s), ``w_gc_design``, ``phi_m_design``, ``mode``,
    ``model`` (identified parameters), ``pade_order``, ``margins`` (all crossovers, Pade loop),
    ``margins_frd`` (exact-delay cross-check), ``closed_loop_stable``, ``oscillations``,
    ``warnings`` and ``paper`` (:data:`PAPER`). The free parameter: see :func:`design_pid`.
    Raises TuningError if the fit explains less than ``MIN_FIT_R2 = 0.5`` of the variance.
    """
    if model is not None:
        pass
    elif K_i_step is not None:
        kp_step = K_p_step if K_p_step is not None else data.K_p
        if kp_step is None:
            raise TuningError("the PI identification needs the experiment's K_p (--k-p-step)")
        model = fit_pi_step_model(data, kp_step, K_i_step, K_d_step, order=order)
    else:
        model = fit_step_model(data, K_p_step, order=order)
    if model.fit_r2 < MIN_FIT_R2:
        raise TuningError(
            f"M(s) does not fit the step response (R^2 = {model.fit_r2:.3f} < {MIN_FIT_R2}): "
            "no design from it. Is the P-only loop unstable (lower K_p of the experiment) or "
            "the response not a step response of a low-order system?"
        )
    design = design_pid(
        model, w_gc, phi_m, K_i=K_i, K_d=K_d, gain_margin_db=gain_margin_db, w_pc=w_pc
    )
    notes = list(design.warnings)
    pi_path = isinstance(model, PiIdentifiedModel)
    osc = 0 if pi_path else _oscillations(data, model)
    if pi_path:
        bw = 1.0 / model.tau if model.order == 1 else model.w
        if abs(model.K_static - 1.0) > 0.02:
            notes.append(
                f"the mean force's static gain is {model.K_static:.4g}, not 1: the loop has no "
                "integral action on f_bar, or it is not settled at the end"
            )
        w_pc_ = design.margins["w_pc"]
        if w_pc_ is not None and w_pc_ > 20.0 * bw:
            notes.append(
                f"G from the PI loop is reliable near its bandwidth (~{bw:.3g} rad/s); the phase "
                f"crossover at {w_pc_:.4g} rad/s lies far above: the gain margin is an "
                "extrapolation, check the design with closed_loop_step"
            )
    elif osc < 2:
        notes.append(
            f"the step response shows {osc} overshoot peak(s); the paper's procedure wants "
            "several oscillations (raise K_p of the step experiment)"
        )
    if model.fit_r2 < 0.95:
        notes.append(f"poor fit of M(s): R^2 = {model.fit_r2:.3f}")
    d = data.uniform()
    k = d.step_index
    pre = d.f_mean[max(0, k // 2) : k]
    jump = abs(model.K * (d.f_ref[-1] - d.f_ref[0]))
    if pre.size > 1 and jump > 0.0 and float(np.std(pre)) > 0.05 * jump:
        notes.append(
            f"the mean force is not at rest before the step (std {float(np.std(pre)):.3g} N "
            f"against a response of {jump:.3g} N)"
        )
    m = design.margins
    return {
        "K_p": design.K_p,
        "K_i": design.K_i,
        "K_d": design.K_d,
        "gain_margin_db": m["gain_margin_db"],
        "w_pc": m["w_pc"],
        "phase_margin_deg": m["phase_margin_deg"],
        "fit_r2": model.fit_r2,
        "w_gc": m["w_gc"],
        "w_gc_design": design.w_gc,
        "phi_m_design": design.phi_m,
        "mode": design.mode,
        "model": model.as_dict(),
        "pade_order": design.pade_order,
        "margins": m,
        "margins_frd": design.margins_frd,
        "closed_loop_stable": design.closed_loop_stable,
        "oscillations": osc,
        "identification": "PI" if pi_path else "P",
        "source": data.source,
        "warnings": notes,
        "paper": dict(PAPER),
        "_model": model,
        "_design": design,
    }


def public(result: Mapping[str, Any]) -> dict[str, Any]:
    """The result without the private objects (``_model``, ``_design``), for JSON."""
    return {k: v for k, v in result.items() if not k.startswith("_")}


# --- the report section -------------------------------------------------------------------------


def paper_plant() -> dict[str, complex]:
    r"""The paper's identified plant at its two design frequencies, solved backwards from its
    Section 4.1 numbers: at ``w_gc = 17.6`` the open loop is ``H = -e^{j phi_m}`` (Eqs. 17/18
    hold), so ``G(j w_gc) = -e^{j phi_m} / R(j w_gc)``; at ``w_pc = 194`` it is ``H = -10^{-K_g
    / 20}``, so ``G(j w_pc) = -10^{-K_g/20} / R(j w_pc)``, with the paper's ``R`` (Eq. 15)."""
    p = PAPER
    R = functools.partial(pid_response, p["K_p"], p["K_i"], p["K_d"])
    g_gc = -np.exp(1j * math.radians(p["phi_m"])) / complex(R(p["w_gc"]))
    g_pc = -(10.0 ** (-p["gain_margin_db"] / 20.0)) / complex(R(p["w_pc"]))
    return {"w_gc": complex(g_gc), "w_pc": complex(g_pc)}


#: Targets the report designs for on this plant (see docs/tuning.md): the gain crossover of the
#: co-simulation's gains, the smallest round phase margin above the one that K_p -> 0 gives.
REPORT_TARGETS = {"w_gc": 14.3, "phi_m": 95.0, "K_d": 0.0}


def _g_cell(g: complex) -> str:
    return f"{abs(g):.3g} at {math.degrees(np.angle(g)):+.1f} deg"


def _num(v: Any, fmt: str = ".3g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "-"
    return format(v, fmt)


def tuning_report_section(
    fmu_dir: str | Path,
    *,
    position: Sequence[float] = (0.0, 0.0, 0.0),
    f_ref0: float = 15.0,
    f_ref1: float = 20.0,
) -> list[str]:
    r"""Markdown lines of the report's "Tuning (Section 3.4)" section, run on the FMUs in
    ``fmu_dir`` (about 12 s of co-simulated time, ~10 s wall here).

    1. The paper's path: P-only step (``K_p = 0.1``), :func:`tune` at the paper's targets and
       at ``w_gc = 14.3``, ``phi_m = 90`` (``K_i = 14.3``).
    2. The PI path: step of the loop closed by :data:`DEFAULT_PI_STEP`, :func:`fit_pi_step_model`,
       ``G = M / (R (1 - M))``, design for :data:`REPORT_TARGETS`; ``G(j 14.3)`` cross-checked
       with a sinusoidal ``f_ref`` (:func:`measure_g_sine`).
    3. :func:`closed_loop_step` (overshoot, 2 % settling time, rise time, steady-state error of
       the mean force, Eq. 20) for the co-simulation's :data:`sims.systems.LOOP_GAINS`, the
       paper's gains and the designed ones. Failures and infeasible designs are table entries.
    """
    from sims.systems import LOOP_GAINS

    fmu_dir = Path(fmu_dir)
    pos = tuple(float(v) for v in position)
    kw = {"position": pos, "fmu_dir": fmu_dir}
    wg, w_pc_p = PAPER["w_gc"], PAPER["w_pc"]
    wt, phit = REPORT_TARGETS["w_gc"], REPORT_TARGETS["phi_m"]
    paper_g = paper_plant()

    def attempt(fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        try:
            return fn()
        except TuningError as exc:
            return {"error": str(exc)}

    # 1. the paper's P-only path
    kp_step = 0.1
    p_data = run_step_experiment(kp_step, f_ref0, f_ref1, 0.5, 1.5, pos, fmu_dir)
    p_model = fit_step_model(p_data)
    p_paper = attempt(lambda: tune(p_data, model=p_model))
    p_alt = attempt(lambda: tune(p_data, w_gc=wt, phi_m=90.0, K_i=PAPER["K_i"], model=p_model))
    # 2. the PI path
    pi = DEFAULT_PI_STEP
    pi_data = run_step_experiment(
        pi["K_p"], f_ref0, f_ref1, 0.5, 1.5, pos, fmu_dir, parameters={"Controller.K_i": pi["K_i"]}
    )
    pi_model = fit_pi_step_model(pi_data, pi["K_p"], pi["K_i"])
    pi_kw = {"model": pi_model}
    pi_paper = attempt(lambda: tune(pi_data, **pi_kw))
    pi_design = attempt(lambda: tune(pi_data, w_gc=wt, phi_m=phit, K_d=0.0, **pi_kw))
    sine = measure_g_sine(wt, pi["K_p"], pi["K_i"], **kw)

    lines = [
        "## Tuning (Section 3.4)",
        "",
        "`cdpr-fcn tune` (sims/tuning.py, docs/tuning.md) on this plant at "
        f"r = ({pos[0]:g}, {pos[1]:g}, {pos[2]:g}) m, f_ref {f_ref0:g} -> {f_ref1:g} N. "
        "G is the loop seen by the PID (Eq. 16). The paper's path identifies M(s) from a P-only "
        f"step (K_p = {kp_step:g}; 2nd/3rd order with dead time, no zeros); the PI path from a "
        f"step of the loop closed by K_p = {pi['K_p']:g}, K_i = {pi['K_i']:g} (1st/2nd order "
        "with a zero and dead time, M(0) = 1) and G = M / (R (1 - M)), Eq. 16 with R = K_p + "
        "K_i / s. The sine test measures M(j w) with f_ref = 17.5 + sin(w t) through the same PI "
        "loop. The paper's G is solved backwards from its Section 4.1 numbers.",
        "",
        f"| G | paper's robot | P-only step | PI-loop step | sine test at {wt:g} rad/s |",
        "|---|---|---|---|---|",
        f"| fit R^2 | - | {p_model.fit_r2:.4f} (order {p_model.order}) | "
        f"{pi_model.fit_r2:.5f} (order {pi_model.order}) | - |",
        f"| G(j {wt:g}) | - | {_g_cell(complex(p_model.G_response(wt)))} | "
        f"{_g_cell(complex(pi_model.G_response(wt)))} | {_g_cell(sine['G'])} |",
        f"| G(j {wg:g}) | {_g_cell(paper_g['w_gc'])} | "
        f"{_g_cell(complex(p_model.G_response(wg)))} | "
        f"{_g_cell(complex(pi_model.G_response(wg)))} | - |",
        f"| G(j {w_pc_p:g}) | {_g_cell(paper_g['w_pc'])} | "
        f"{_g_cell(complex(p_model.G_response(w_pc_p)))} | "
        f"{_g_cell(complex(pi_model.G_response(w_pc_p)))} (extrapolated) | - |",
        "",
    ]

    def design_row(label: str, res: dict[str, Any], targets: str) -> str:
        if "error" in res:
            err = res["error"]
            short = err.split(":")[0] if "Eq. 17 gives" in err else err
            return f"| {label} | {targets} | infeasible: {short} | | | | | | |"
        stable = "yes" if res["closed_loop_stable"] else "**no**"
        return (
            f"| {label} | {targets} | {res['K_p']:.4g} | {res['K_i']:.4g} | {res['K_d']:.3g} | "
            f"{_num(res['gain_margin_db'])} | {_num(res['w_pc'], '.4g')} | "
            f"{_num(res['phase_margin_deg'], '.4g')} | {stable} |"
        )

    lines += [
        "| design | w_gc, phi_m, free parameter | K_p | K_i | K_d | K_g [dB] | w_pc [rad/s] "
        "| phase margin [deg] | stable (model) |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| paper (Section 4.1) | {wg:g}, {PAPER['phi_m']:g}, K_i = 14.3 | {PAPER['K_p']} | "
        f"{PAPER['K_i']} | {PAPER['K_d']} | {PAPER['gain_margin_db']} | {PAPER['w_pc']:g} | "
        f"{PAPER['phi_m']:g} | yes |",
        design_row("tool, P-only step", p_paper, f"{wg:g}, {PAPER['phi_m']:g}, K_i = 14.3"),
        design_row("tool, PI-loop step", pi_paper, f"{wg:g}, {PAPER['phi_m']:g}, K_i = 14.3"),
        design_row("tool, P-only step", p_alt, f"{wt:g}, 90, K_i = 14.3"),
        design_row("tool, PI-loop step", pi_design, f"{wt:g}, {phit:g}, K_d = 0"),
        "",
    ]

    sets: list[tuple[str, dict[str, float] | None]] = [
        ("co-simulation (LOOP_GAINS)", {k: LOOP_GAINS[k] for k in ("K_p", "K_i", "K_d")}),
        ("paper", {k: PAPER[k] for k in ("K_p", "K_i", "K_d")}),
    ]
    for label, res in (
        (f"tool, P-only, {wt:g}/90", p_alt),
        (f"tool, PI-loop, {wt:g}/{phit:g}", pi_design),
    ):
        if "error" not in res:
            sets.append((label, {k: res[k] for k in ("K_p", "K_i", "K_d")}))
    lines += [
        f"Closed-loop step of f_ref {f_ref0:g} -> {f_ref1:g} N at 0.5 s (1 s recorded after "
        "it) in the co-simulation, metrics of the mean force (Eq. 20): overshoot over the final "
        "value, 2 % settling time and 10-90 % rise time from the step, steady-state error "
        "= final value - f_ref.",
        "",
        "| gains | K_p | K_i | K_d | result | overshoot [%] | settling 2 % [s] | rise [s] "
        "| steady-state error [N] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, g in sets:
        c = closed_loop_step(g, f_ref0, f_ref1, **kw)
        status = c["status"]
        if status in ("diverged", "failed"):
            lo, hi = c.get("f_mean_min"), c.get("f_mean_max")
            extra = f" (f_mean {lo:.3g} to {hi:.3g} N)" if lo is not None else ""
            status = f"**{status}**{extra}"
        lines.append(
            f"| {label} | {g['K_p']:.4g} | {g['K_i']:.4g} | {g['K_d']:.3g} | {status} | "
            f"{_num(c['overshoot_pct'])} | {_num(c['settling_time_s'])} | "
            f"{_num(c['rise_time_s'])} | {_num(c['steady_state_error_n'], '.2g')} |"
        )
    lines += [
        "",
        f"On this plant G has almost no phase at {wt:g}-{wg:g} rad/s (the PI-loop step and the "
        "sine test agree on a small lead; the P-only model, without zeros, extrapolates a small "
        "lag from its dead time), against about -26 deg on the paper's robot. With Eq. 17, "
        "K_p = -cos(phi_m - arg G) / |G| is then positive only for phase margins above about "
        "90 deg + arg G: the paper's 80 deg needs K_p < 0 and the tool refuses. The paper's gains "
        "diverge here (their K_d amplifies the first-sample force spike of the cable damping, "
        "G's high-frequency gain ~3, where the paper's robot had |G| 0.15 at 194 rad/s). A PI "
        "close to integral-only control at w_gc = K_i / |G| ~ 14 rad/s is what this plant takes.",
        "",
    ]
    return lines


# --- plot ---------------------------------------------------------------------------------------


def plot_tuning(result: Mapping[str, Any], data: StepData, path: str | Path) -> Path:
    """Figure: the step response with the fitted model, and the Bode plot of the designed open
    loop ``H = R G`` (the Pade loop the margins are computed on) with the gain crossover, phase
    crossover and both margins marked. Written with matplotlib's Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model: IdentifiedModel = result["_model"]
    design: Design = result["_design"]
    d = data.uniform()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax0, ax1, ax2) = plt.subplots(
        3, 1, figsize=(7.5, 9.0), gridspec_kw={"height_ratios": [1.2, 1, 1]}
    )
    fit = model.simulate(d.time, d.f_ref)
    ax0.plot(d.time, d.f_mean, ".", ms=2, color="0.4", label="mean force (data)")
    ax0.plot(d.time, fit, "C0", lw=1.5, label="fit M(s)")
    ax0.plot(d.time, d.f_ref, "C1--", lw=1, label="f_ref")
    # the ringing after the step lasts tens of ms: a zoom, or the fit's shape is invisible
    jumps = np.flatnonzero(np.diff(d.f_ref))
    if jumps.size:
        t0 = d.time[jumps[0] + 1]
        near = (d.time >= t0 - 0.01) & (d.time <= t0 + 0.08)
        inset = ax0.inset_axes([0.55, 0.12, 0.42, 0.5])
        inset.plot(d.time[near], d.f_mean[near], ".", ms=3, color="0.4")
        inset.plot(d.time[near], fit[near], "C0", lw=1.2)
        inset.tick_params(labelsize=6)
        inset.set_title("zoom on the step", fontsize=7)
        inset.grid(True, alpha=0.3)
    if isinstance(model, PiIdentifiedModel):
        title = f"step experiment, {model.describe()}"
    else:
        delay = f", T = {model.T * 1e3:.2f} ms" if model.T > 0 else ""
        extra = f", p = {model.p:.3g} rad/s" if model.order == 3 else ""
        title = (
            f"step experiment (K_p = {model.K_p_step:g}): order {model.order}, K = {model.K:.3g}, "
            f"w = {model.w:.3g} rad/s, zeta = {model.zeta:.3g}{delay}{extra}, "
            f"R^2 = {model.fit_r2:.4f}"
        )
    # two lines: one line of the model's parameters is wider than the figure
    ax0.set_title(textwrap.fill(title, 95), fontsize=8)
    ax0.set_xlabel("time (s)")
    ax0.set_ylabel("force (N)")
    ax0.legend(fontsize=8)
    m = design.margins
    w_top = math.pi / model.dt
    w_pc = m["w_pc"] or design.w_gc
    w = np.logspace(math.log10(design.w_gc / 100.0), math.log10(min(w_top, 10.0 * w_pc)), 1500)
    h = np.asarray(design.H(1j * w)).ravel()  # python-control evaluates the loop
    mag = np.abs(h)
    phase = np.degrees(np.unwrap(np.angle(h)))
    # put the phase on the branch where it is -180 + phi_m at w_gc
    ph_gc = np.interp(design.w_gc, w, phase)
    phase = phase - 360.0 * round((ph_gc - (design.phi_m - 180.0)) / 360.0)
    ax1.semilogx(w, 20 * np.log10(mag), "C0")
    ax1.axhline(0.0, color="0.6", lw=0.8)
    ax2.semilogx(w, phase, "C0")
    ax2.axhline(-180.0, color="0.6", lw=0.8)
    ax2.set_ylim(max(float(phase.min()), -540.0) - 10.0, float(phase.max()) + 10.0)
    if m["w_gc"]:
        ax1.axvline(m["w_gc"], color="C2", ls=":", lw=1)
        ax2.axvline(m["w_gc"], color="C2", ls=":", lw=1)
        ax2.annotate(
            "",
            xy=(m["w_gc"], -180.0),
            xytext=(m["w_gc"], -180.0 + m["phase_margin_deg"]),
            arrowprops={"arrowstyle": "<->", "color": "C2"},
        )
        ax2.text(
            m["w_gc"],
            -180.0 + 0.5 * m["phase_margin_deg"],
            f"  phi_m = {m['phase_margin_deg']:.1f} deg at {m['w_gc']:.3g} rad/s",
            color="C2",
            fontsize=8,
        )
    if m["w_pc"] and m["gain_margin_db"] is not None:
        ax1.axvline(m["w_pc"], color="C3", ls=":", lw=1)
        ax2.axvline(m["w_pc"], color="C3", ls=":", lw=1)
        ax1.annotate(
            "",
            xy=(m["w_pc"], 0.0),
            xytext=(m["w_pc"], -m["gain_margin_db"]),
            arrowprops={"arrowstyle": "<->", "color": "C3"},
        )
        ax1.text(
            m["w_pc"],
            -0.5 * m["gain_margin_db"],
            f"  K_g = {m['gain_margin_db']:.1f} dB at {m['w_pc']:.3g} rad/s",
            color="C3",
            fontsize=8,
        )
    ax1.set_title(
        f"open loop H = R G: K_p = {design.K_p:.4g}, K_i = {design.K_i:.4g}, "
        f"K_d = {design.K_d:.4g} (Pade order {design.pade_order})",
        fontsize=8,
    )
    ax1.set_ylabel("|H| (dB)")
    ax2.set_ylabel("arg H (deg)")
    ax2.set_xlabel("frequency (rad/s)")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --- command line -------------------------------------------------------------------------------


def cli_run(args: Any, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """``cdpr-fcn tune``: the step data (CSV or co-simulation), :func:`tune`, the plot, and with
    ``--check`` the closed-loop step of the designed gains (:func:`closed_loop_step`).

    ``--k-i-step KI`` selects the PI identification path (the experiment's loop is closed by
    ``K_p_step + KI / s``; co-simulated with ``K_p_step`` default :data:`DEFAULT_PI_STEP`)."""
    free = {
        "K_i": args.k_i,
        "K_d": getattr(args, "k_d", None),
        "gain_margin_db": args.gain_margin_db,
        "w_pc": args.w_pc,
    }
    if sum(v is not None for v in free.values()) > 1:
        raise TuningError("give only one of --k-i, --k-d, --gain-margin-db, --w-pc")
    k_i_step = getattr(args, "k_i_step", None)
    if args.from_csv:
        if args.k_p_step is None:
            raise TuningError(
                "--from-csv needs --k-p-step: the proportional gain the step was recorded with "
                "(Eq. 16)"
            )
        data = read_step_csv(args.from_csv)
    else:
        if log:
            log(f"running the step experiment in the co-simulation (FMUs in {args.fmu_dir})")
        if k_i_step is not None:
            kp = args.k_p_step if args.k_p_step is not None else DEFAULT_PI_STEP["K_p"]
        else:
            kp = args.k_p_step if args.k_p_step is not None else DEFAULT_K_P_STEP
        data = run_step_experiment(
            kp,
            args.f_ref0,
            args.f_ref1,
            args.t_step,
            args.t_end,
            tuple(args.position),
            args.fmu_dir,
            parameters={"Controller.K_i": k_i_step} if k_i_step is not None else None,
        )
    order = args.order if args.order == "auto" else int(args.order)
    result = tune(
        data,
        K_p_step=args.k_p_step if args.from_csv else data.K_p,
        K_i_step=k_i_step,
        w_gc=args.w_gc,
        phi_m=args.phi_m,
        order=order,
        **free,
    )
    if args.plot:
        plot_tuning(result, data, args.plot)
        result["plot"] = str(args.plot)
    if getattr(args, "check", False):
        if log:
            log("closed-loop step of f_ref with the designed gains (co-simulation)")
        chk = closed_loop_step(
            {k: result[k] for k in ("K_p", "K_i", "K_d")},
            args.f_ref0,
            args.f_ref1,
            position=tuple(args.position),
            fmu_dir=args.fmu_dir,
        )
        result["check"] = {k: v for k, v in chk.items() if k != "data"}
    return public(result)


#: The PI of the co-simulated identification experiment (``--k-i-step`` without
#: ``--k-p-step`` takes this K_p): on this plant the mean force settles in ~0.2 s, smoothly.
DEFAULT_PI_STEP = {"K_p": 0.01, "K_i": 20.0}

#: K_p of the co-simulated step experiment when --k-p-step is not given: on CdprPlant.fmu at
#: r = 0 the mean force then rings 4 times after the step (Section 3.4 asks for "a few") and
#: the 3rd-order fit reaches R^2 = 0.99; at K_p = 1 the P-only loop is unstable (R^2 ~ 0). On
#: another plant check ``oscillations`` >= 2 in the result.
DEFAULT_K_P_STEP = 0.1


def cli_text(res: Mapping[str, Any]) -> str:
    """Human-readable report, with the paper's values beside."""
    p = res["paper"]

    def f(v: Any, fmt: str) -> str:
        return "inf" if v is None else format(v, fmt)

    mdl = res["model"]
    if mdl.get("identification") == "PI":
        core = (
            f"tau = {mdl['tau']:.4g} s"
            if mdl["order"] == 1
            else f"w = {mdl['w']:.4g} rad/s, zeta = {mdl['zeta']:.4g}"
        )
        ident = (
            f"identified M(s) of the PI loop (K_p = {mdl['K_p_step']:g}, K_i = "
            f"{mdl['K_i_step']:g}): order {mdl['order']}, {core}, z = {mdl['z'] * 1e3:.3g} ms, "
            f"T = {mdl['T'] * 1e3:.3g} ms, static gain {mdl['K_static']:.4g}; "
            f"fit R^2 = {res['fit_r2']:.5f}"
        )
    else:
        ident = (
            f"identified M(s): order {mdl['order']}, K = {mdl['K']:.4g}, w = {mdl['w']:.4g} "
            f"rad/s, zeta = {mdl['zeta']:.4g}, T = {mdl['T'] * 1e3:.3g} ms"
            + (f", p = {mdl['p']:.4g} rad/s" if mdl["p"] else "")
            + f"; fit R^2 = {res['fit_r2']:.5f}"
        )
    lines = [
        f"step data: {res['source']}  (oscillations: {res['oscillations']})",
        ident,
        f"design: w_gc = {res['w_gc_design']:g} rad/s, phi_m = {res['phi_m_design']:g} deg, "
        f"free parameter fixed by {res['mode']}",
        f"{'':>18} {'tool':>10} {'paper':>10}",
        f"{'K_p':>18} {res['K_p']:>10.4g} {p['K_p']:>10.4g}",
        f"{'K_i (1/s)':>18} {res['K_i']:>10.4g} {p['K_i']:>10.4g}",
        f"{'K_d (s)':>18} {res['K_d']:>10.4g} {p['K_d']:>10.4g}",
        f"{'gain margin (dB)':>18} {f(res['gain_margin_db'], '>10.3g')} "
        f"{p['gain_margin_db']:>10.3g}",
        f"{'w_pc (rad/s)':>18} {f(res['w_pc'], '>10.4g')} {p['w_pc']:>10.4g}",
        f"{'phase margin (deg)':>18} {f(res['phase_margin_deg'], '>10.4g')} {p['phi_m']:>10.4g}",
        f"{'w_gc (rad/s)':>18} {f(res['w_gc'], '>10.4g')} {p['w_gc']:>10.4g}",
        f"closed loop stable (Pade order {res['pade_order']}): {res['closed_loop_stable']}",
    ]
    if "check" in res:
        c = res["check"]
        lines.append(
            f"closed-loop step check: {c['status']}; overshoot {f(c['overshoot_pct'], '.3g')} %, "
            f"settling (2 %) {f(c['settling_time_s'], '.3g')} s, rise {f(c['rise_time_s'], '.3g')} "
            f"s, steady-state error of the mean force {f(c['steady_state_error_n'], '.3g')} N"
            + (f" ({c['error']})" if c.get("error") else "")
        )
    lines += [f"warning: {w}" for w in res["warnings"]]
    if "plot" in res:
        lines.append(f"plot written to {res['plot']}")
    return "\n".join(lines)

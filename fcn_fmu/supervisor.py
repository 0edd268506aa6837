"""Fault supervision of the FCN controller: sensor-fault detection, the reaction to a fault and
the limits of the length offsets (docs/faults.md). No FMI in it.

The FCN loop closes over the measured cable forces; a finite but wrong force (a saturated
amplifier, a broken wire, a frozen value, a lost frame) would otherwise drive the PID's integral
and, through Eq. 19, the cable length offsets without bound. The supervisor runs inside the
controller cycle (:func:`fcn_fmu.algorithm.fcn_cycle_kernel`), on the same float64 arrays:

Detection, per cable i, on the reading f_i of cycle k (a cause stays latched until its own
clearing condition holds; bit values of the output ``fault``):

* ``RANGE`` (1): f_i < ``f_plausible_min`` or f_i >= ``f_plausible_max`` (a reading at or
  beyond the load cell's full scale is saturated by definition). Clears when back in range.
* ``FROZEN`` (2): f_i bit-identical for ``n_frozen`` consecutive cycles while the commanded
  length of that cable moved enough to change its force by ``df_frozen``:
  k_c / l_i |l_cmd,i - l_cmd,i at the last change of the reading| >= df_frozen (Eq. 7; the net
  move, so that a command dithering about a value at rest does not add up). A live sensor
  does not repeat a value bit for bit while its cable is wound; a converged loop at rest
  (nothing commanded) is no evidence either way. Clears when the reading changes.
* ``JUMP`` (4): |f_i(k) - f_i(k-1)| > ``df_jump``, more than the measurement chain lets a true
  force change in one cycle. An event: set in the cycle of the jump only (f_pre and J, the
  reading before it and the jump, are kept for diagnosis), so that the reaction lasts at
  least t_recover from it; what stays wrong after it (a dead sensor's constant 0 N, a reading
  at full scale) is held by FROZEN or RANGE. Not latched, because the end of a fault (an offset
  removed) jumps as much as its start and would otherwise latch a healthy sensor for good. A
  jump that ends a frozen run (>= n_frozen identical readings) is the end of that fault.
* ``LOST`` (8): the input ``f_valid`` false for ``n_lost`` consecutive cycles (in HIL: the
  frame of the cycle was late, lost or repeated). One invalid cycle is not yet a fault, but its
  forces are not used: beta is held for that cycle. Applies to every cable.

Reaction (``on_fault``), whatever the cause:

* ``fallback`` (default): the PID is frozen (no integration on wrong forces), the beta applied
  at the fault is held and ramped linearly to zero over ``t_fallback``, so that l_cmd returns
  smoothly to the inverse kinematics; the controller stays in IK until no cause has been seen
  for ``t_recover``; then the PID restarts from zero (integral and derivative memory) and its
  output is blended in over ``t_fallback``: beta = (1 - s) beta_from + s beta_PID, s: 0 -> 1
  (bumpless: beta starts where it was, 0 after a fallback). Measured on the Mini at r1
  (docs/faults.md): the forces then overshoot FCN's stationary state by 1.1 N; resuming with
  the integral frozen at the fault instead overshot by 2.0 N.
* ``hold``: the beta applied at the fault is held (the offsets keep their nullspace
  coordinates); the same recovery, blended from the held beta.
* ``error``: the cycle fails (:class:`FaultError`; the FMU returns fmi2Error).

Limits that hold whatever the inputs, applied to the offsets Delta l of Eq. 19 in this order:

* rate: |Delta l_i(k) - Delta l_i(k-1)| <= ``dl_rate_max`` T, by scaling the whole change
  (so that the increment keeps the nullspace shape of Eq. 19);
* magnitude: |Delta l_i| <= ``dl_max``, clipped per cable (a safety bound; with it the rate
  bound still holds, as clipping only moves an offset towards 0).

While a limit acts, the PID does not integrate (anti-windup by conditional integration: the
cycle's integral update is undone); the output ``limited`` says so. With no cause latched and
no limit acting, the cycle is bit for bit the unsupervised one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from cdpr.jit import njit
from cdpr.robot import Robot

__all__ = [
    "RANGE",
    "FROZEN",
    "JUMP",
    "LOST",
    "CAUSES",
    "ON_FAULT",
    "MODES",
    "EVENTS",
    "FaultError",
    "SupervisorParams",
    "default_dl_max",
    "default_dl_rate_max",
    "cause_names",
    "supervisor_arrays",
    "detect_kernel",
    "transition_kernel",
    "limit_offsets_kernel",
    "track_kernel",
    "supervisor_beta_hold",
    "supervisor_beta_from",
    "first_faulty_cable",
    "NORMAL",
    "FALLBACK",
    "HOLD",
    "RECOVER",
    "EV_NONE",
    "EV_FALLBACK",
    "EV_HOLD",
    "EV_RECOVER",
    "EV_RESUMED",
    "EV_ERROR",
    "SUP_PAR",
    "SUPERVISOR_PARAMETERS",
    "transition_message",
    "SUP_OUT",
]

RANGE, FROZEN, JUMP, LOST = 1, 2, 4, 8
#: bit of the output ``fault`` -> cause name
CAUSES = {RANGE: "range", FROZEN: "frozen", JUMP: "jump", LOST: "lost"}
ON_FAULT = ("fallback", "hold", "error")
#: controller modes (the value of the state's mode word)
NORMAL, FALLBACK, HOLD, RECOVER = 0, 1, 2, 3
MODES = ("normal", "fallback", "hold", "recover")
#: transitions of a cycle (the output event): none, fault -> fallback, fault -> hold,
#: recovery starts (blending in), FCN fully active again, fault -> error
EV_NONE, EV_FALLBACK, EV_HOLD, EV_RECOVER, EV_RESUMED, EV_ERROR = 0, 1, 2, 3, 4, 5
EVENTS = ("none", "fallback", "hold", "recover", "resumed", "error")

# ASSUMPTION: a slack cable reads 0 N plus the load cell's zero error and noise (0.1..1 N for
# the small load cells of a laboratory CDPR) and the force filter's undershoot when a cable
# slackens (a few N at most); -5 N (the example) leaves margin for all of it.
F_PLAUSIBLE_MIN = -5.0
# ASSUMPTION: f_plausible_max = 4 f_max: CDPR load cells are chosen for 2..5 times the working
# maximum f_max (the IPAnema Mini's 25 N: 100 N), and the cables break far above (1.5 mm
# Dyneema: about 2.5 kN). A reading there is a saturated amplifier, not a force.
F_PLAUSIBLE_MAX_PER_F_MAX = 4.0
# ASSUMPTION: 20 cycles (20 ms at 1 kHz): a load-cell terminal refreshes its value every cycle
# with noise in its last bits (EL3356: 24 bit); 20 identical readings while the cable is being
# wound cannot come from a live sensor, and 20 ms is well inside the 50 ms.
N_FROZEN = 20
# ASSUMPTION: the force change that makes a frozen reading evidence, N: 0.05 N is 5..50 times a
# load-cell terminal's resolution on a 100 N range and below any force change FCN cares about.
DF_FROZEN = 0.05
# ASSUMPTION: df_jump = (f_max - f_min) / 10 per cycle (1.5 N on the Mini): the reading of a
# true force cannot change that fast behind a force filter. Measured on the Mini's chain (a 20
# ms moving average and a 14 Hz low-pass, Beckhoff EL3356 defaults, docs/plant.md): at most
# 0.32 N per 1 ms cycle over the 54 fault-free runs of `cdpr-fcn reproduce` (weights placed by
# hand, 1 m/s moves), a fifth of it; a moving average of n cycles moves at most 1/n of a raw
# step per cycle. Low, because FCN's derivative amplifies a noisy reading within a few cycles
# (measured at r0: a 3 N noise, seen after 9 ms at df_jump = 7.5 N, gave an 8 N force peak; at
# 1.5 N, seen after 3 ms, 3.4 N). A robot read without any force filter (the plant's loop
# preset "ideal") needs a larger value.
DF_JUMP_PER_RANGE = 0.1
# ASSUMPTION: 3 cycles: EtherCAT masters tolerate single lost frames (a working-counter error
# in one cycle) and raise an error after a few; one lost sample is held, three in a row are a
# lost measurement.
N_LOST = 3
# ASSUMPTION: 0.1 s, about two time constants of the FCN loop (crossover 17.6 rad/s, Section
# 4.1): slow enough not to excite the platform, fast enough to undo a wrong correction before
# it matters.
T_FALLBACK = 0.1
# ASSUMPTION: 0.5 s without any cause before FCN resumes: longer than a noisy sensor's quiet
# spells and than the force filter's settling (about 0.1 s), short against an experiment.
T_RECOVER = 0.5
# ASSUMPTION: dl_max = 2 l_max (f_max - f_min) / k_c: the offset that moves a cable's force
# across twice the working range (Eq. 7, a cable of the longest length at home); FCN needs
# less than one range to bring forces into [f_min, f_max].
DL_MAX_RANGES = 2.0
# ASSUMPTION: dl_rate_max = 200 dl_max / s (a whole dl_max in 5 ms; the Mini: 168 mm/s, 0.17
# mm per cycle, a force step of 6 N in a 0.8 m cable): above what the paper's loop needs, so
# that the limit stays out of the way of its tuning. Measured on the Mini with the paper's gains:
# the offsets move at up to 70 mm/s while the 2.9 kg weight is placed at r1 and r2 (Section 4.3;
# the proportional and derivative parts follow the hand's force ramp), 1.2 mm/s at r0; 20
# dl_max / s (17 mm/s) acted in 3,400 cycles of the r1 run and changed Table 2's cell.
DL_RATE_PER_DL_MAX = 200.0


class FaultError(ValueError):
    """A fault with ``on_fault = "error"``: the cycle fails, naming the cause and the cable."""


def default_dl_max(robot: Robot, l_home: np.ndarray) -> float:
    """Default ``dl_max``, m: :data:`DL_MAX_RANGES` working ranges of force of the longest cable
    at home (Eq. 7: Delta f = k_c Delta l / l).

    Parameters
    ----------
    robot : the robot (k_c, f_min, f_max).
    l_home : cable lengths at home (m,), m: the pulley model's (where the robot has pulleys),
        whatever kinematic model a controller uses, so that an FMU's start value is fixed.
    """
    return float(DL_MAX_RANGES * np.max(l_home) * (robot.f_max - robot.f_min) / robot.k_c)


def default_dl_rate_max(dl_max: float) -> float:
    """Default ``dl_rate_max``, m/s: :data:`DL_RATE_PER_DL_MAX` times ``dl_max`` per second."""
    return float(DL_RATE_PER_DL_MAX * dl_max)


def cause_names(mask: int) -> str:
    """The causes of a ``fault`` bit mask, e.g. ``"jump+frozen"`` ("none" for 0)."""
    names = [name for bit, name in CAUSES.items() if mask & bit]
    return "+".join(names) if names else "none"


def _start(value: float) -> float:
    return float(f"{value:.16g}")


@dataclass(frozen=True)
class SupervisorParams:
    """The supervisor's parameters (module docstring; units N, s, m, m/s, cycles)."""

    f_plausible_min: float
    f_plausible_max: float
    n_frozen: int
    df_frozen: float
    df_jump: float
    n_lost: int
    on_fault: str
    t_fallback: float
    t_recover: float
    dl_max: float
    dl_rate_max: float

    @classmethod
    def defaults(cls, robot: Robot, l_home: np.ndarray) -> SupervisorParams:
        """The documented defaults for ``robot`` (module constants), each rounded to the 16
        significant digits a modelDescription's start value holds, so that an FMU's default is
        this value exactly."""
        dl_max = _start(default_dl_max(robot, l_home))
        return cls(
            f_plausible_min=F_PLAUSIBLE_MIN,
            f_plausible_max=_start(F_PLAUSIBLE_MAX_PER_F_MAX * robot.f_max),
            n_frozen=N_FROZEN,
            df_frozen=DF_FROZEN,
            df_jump=_start(DF_JUMP_PER_RANGE * (robot.f_max - robot.f_min)),
            n_lost=N_LOST,
            on_fault="fallback",
            t_fallback=T_FALLBACK,
            t_recover=T_RECOVER,
            dl_max=dl_max,
            dl_rate_max=_start(default_dl_rate_max(dl_max)),
        )

    @classmethod
    def inactive(cls) -> SupervisorParams:
        """Detectors and limits that never act (finite bounds of 1e300): the unsupervised cycle
        of the paper, e.g. to feed a controller synthetic forces that jump."""
        big = 1e300
        return cls(-big, big, 2**62, big, big, 2**62, "fallback", T_FALLBACK, 0.0, big, big)

    def validated(self) -> SupervisorParams:
        """Return self after checking every value (ValueError naming the parameter)."""
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "on_fault":
                if v not in ON_FAULT:
                    raise ValueError(
                        f"parameter on_fault must be one of {', '.join(ON_FAULT)}, got {v!r}"
                    )
            elif not (isinstance(v, int | float | np.integer | np.floating) and math.isfinite(v)):
                raise ValueError(f"parameter {f.name} must be a finite number, got {v!r}")
        if not self.f_plausible_min < self.f_plausible_max:
            raise ValueError(
                f"need f_plausible_min < f_plausible_max, got {self.f_plausible_min} and "
                f"{self.f_plausible_max}"
            )
        for name in ("n_frozen", "n_lost"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"parameter {name} must be an integer >= 1, got {v!r}")
        for name in ("df_jump", "dl_max", "dl_rate_max", "t_fallback"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"parameter {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("df_frozen", "t_recover"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"parameter {name} must be >= 0, got {getattr(self, name)!r}")
        return self

    def array(self, T: float) -> np.ndarray:
        """The kernel's parameter array (:data:`SUP_PAR`), for sample time T (s)."""
        return np.array(
            [
                self.f_plausible_min,
                self.f_plausible_max,
                float(self.n_frozen),
                self.df_frozen,
                self.df_jump,
                float(self.n_lost),
                float(ON_FAULT.index(self.on_fault)),
                T / self.t_fallback,
                math.ceil(self.t_recover / T - 1e-9),
                self.dl_max,
                self.dl_rate_max * T,
            ],
            dtype=np.float64,
        )


#: the FMU parameters of :class:`SupervisorParams`: (name, unit, description)
SUPERVISOR_PARAMETERS = (
    ("f_plausible_min", "N", "fault below this measured force"),
    ("f_plausible_max", "N", "fault at or above this measured force (full scale)"),
    ("n_frozen", None, "fault after this many bit-identical readings while wound"),
    ("df_frozen", "N", "force change the winding must imply for a frozen fault"),
    ("df_jump", "N", "fault if a reading changes more than this in one cycle"),
    ("n_lost", None, "fault after this many cycles with f_valid false"),
    ("on_fault", None, "reaction to a fault: fallback, hold or error"),
    ("t_fallback", "s", "ramp time of beta to 0 at a fault (and back at recovery)"),
    ("t_recover", "s", "time without a fault before FCN resumes"),
    ("dl_max", "m", "bound of |Delta l_i|"),
    ("dl_rate_max", "m/s", "bound of |d Delta l_i / dt|"),
)


def transition_message(out: object, t: float, f: np.ndarray) -> str:
    """The log line of a cycle's transition (``out``: a ControllerOutput with event != 0)."""
    ev, cable, cause = int(out.event), int(out.event_cable), int(out.event_cause)
    where = f"t = {t:.4f} s: "
    if ev in (EV_FALLBACK, EV_HOLD, EV_ERROR):
        what = {
            EV_FALLBACK: "falling back to inverse kinematics (beta ramped to 0)",
            EV_HOLD: "holding beta",
            EV_ERROR: "stopping (on_fault = error)",
        }[ev]
        return (
            f"{where}fault {cause_names(cause)} on cable {cable} (measured f[{cable}] = "
            f"{float(f[cable - 1]):.6g} N): {what}"
        )
    if ev == EV_RECOVER:
        return f"{where}no fault for t_recover: FCN resumes (blended in over t_fallback)"
    return f"{where}FCN fully active again"


#: names of the kernel's parameter array (:meth:`SupervisorParams.array`): the ramp's step per
#: cycle (T / t_fallback), t_recover and the rate limit in cycles and m per cycle
SUP_PAR = (
    "f_plausible_min",
    "f_plausible_max",
    "n_frozen",
    "df_frozen",
    "df_jump",
    "n_lost",
    "on_fault",
    "ramp_step",
    "n_recover",
    "dl_max",
    "dl_step_max",
)
#: the kernel's outputs: fault (bit mask), fault_cable (1-based, 0 none), fcn_active, limited,
#: the cycle's event (:data:`EVENTS`), its cable and cause
SUP_OUT = ("fault", "fault_cable", "fcn_active", "limited", "event", "event_cable", "event_cause")

# the state array's scalar words, then per-cable and per-coordinate blocks (supervisor_arrays)
_MODE, _S, _HEALTHY, _HAS_PREV, _LOST_COUNT = 0, 1, 2, 3, 4
_NSCALAR = 5
_NBLOCKS = 8  # per-cable blocks, in the order of _blocks; the causes are the last


def supervisor_arrays(m: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(state, out) arrays for m cables and k nullspace coordinates, the state at the start of a
    run (normal mode, nothing seen yet).

    state = [mode, s, healthy cycles, has previous sample, lost count, beta_hold (k),
    beta_from (k), f_prev (m), l_cmd_prev (m), dl_prev (m), frozen count (m), l_cmd where the
    reading last changed (m), f_pre (m), J (m), causes (m)] (:data:`_NBLOCKS` per-cable
    blocks).
    """
    state = np.zeros(_NSCALAR + 2 * k + _NBLOCKS * m)
    state[_S] = 1.0
    return state, np.zeros(len(SUP_OUT))


@njit
def _blocks(state: np.ndarray, m: int, k: int) -> tuple:
    o = _NSCALAR
    bh = state[o : o + k]
    bf = state[o + k : o + 2 * k]
    o += 2 * k
    return (
        bh,
        bf,
        state[o : o + m],
        state[o + m : o + 2 * m],
        state[o + 2 * m : o + 3 * m],
        state[o + 3 * m : o + 4 * m],
        state[o + 4 * m : o + 5 * m],
        state[o + 5 * m : o + 6 * m],
        state[o + 6 * m : o + 7 * m],
        state[o + 7 * m : o + 8 * m],
    )


@njit
def detect_kernel(
    sp: np.ndarray, state: np.ndarray, f: np.ndarray, f_valid: bool, k: int, k_c: float
) -> int:
    """Update the latched causes of every cable from the reading f (m,) and ``f_valid``; return
    the cycle's fault mask (OR over the cables, with LOST). k_c: the controller's specific
    cable stiffness, N (Eq. 7, for the frozen detector's length change)."""
    m = f.shape[0]
    _, _, f_prev, l_prev, _, n_same, l_anchor, f_pre, jump, cause = _blocks(state, m, k)
    has_prev = state[_HAS_PREV] != 0.0
    lo, hi, n_frozen, df_frozen, df_jump = sp[0], sp[1], sp[2], sp[3], sp[4]
    mask = 0
    for i in range(m):
        c = int(cause[i])
        fi = f[i]
        if fi < lo or fi >= hi:
            c |= RANGE
        else:
            c &= ~RANGE
        if has_prev:
            d = fi - f_prev[i]
            ended_frozen = n_same[i] >= n_frozen
            if fi == f_prev[i]:
                n_same[i] += 1.0
            else:
                n_same[i] = 0.0
                c &= ~FROZEN
            # the net length change since the reading last changed, as a force (Eq. 7)
            wound = k_c * abs(l_prev[i] - l_anchor[i]) / l_prev[i]
            if n_same[i] >= n_frozen and wound >= df_frozen:
                c |= FROZEN
            # an event, not a state: set in the cycle of the jump only (t_recover then runs
            # from it); a constant wrong reading after it is FROZEN's or RANGE's to hold
            c &= ~JUMP
            if abs(d) > df_jump and not ended_frozen:
                c |= JUMP
                f_pre[i] = f_prev[i]
                jump[i] = d
        cause[i] = c
        mask |= c
    if f_valid:
        state[_LOST_COUNT] = 0.0
    else:
        state[_LOST_COUNT] += 1.0
        if state[_LOST_COUNT] >= sp[5]:
            mask |= LOST
    return mask


@njit
def transition_kernel(
    sp: np.ndarray, state: np.ndarray, mask: int, beta_prev: np.ndarray, out: np.ndarray
) -> int:
    """The mode of this cycle from the fault mask (module docstring); returns the mode.

    ``beta_prev`` is the beta applied in the previous cycle (held at a fault). Writes the event
    (and its cable and cause) into ``out``; the caller resets the PID when the event is
    EV_RECOVER.
    """
    k = beta_prev.shape[0]
    m = (state.shape[0] - _NSCALAR - 2 * k) // _NBLOCKS
    bh, bf, _, _, _, _, _, _, _, cause = _blocks(state, m, k)
    mode = int(state[_MODE])
    out[4], out[5], out[6] = 0.0, 0.0, 0.0
    if mask != 0:
        state[_HEALTHY] = 0.0
    else:
        state[_HEALTHY] += 1.0
    if mask != 0 and (mode == NORMAL or mode == RECOVER):
        cable = 0
        for i in range(m):
            if cause[i] != 0.0:
                cable = i + 1
                break
        out[5] = float(cable if cable else 1)
        out[6] = float(mask)
        on_fault = int(sp[6])
        if on_fault == 2:
            out[4] = EV_ERROR
            return mode
        for q in range(k):
            bh[q] = beta_prev[q]
        if on_fault == 0:
            mode = FALLBACK
            state[_S] = max(0.0, 1.0 - sp[7])  # the ramp starts in the cycle of the fault
            out[4] = EV_FALLBACK
        else:
            mode = HOLD
            out[4] = EV_HOLD
    elif mode == FALLBACK or mode == HOLD:
        if mode == FALLBACK:
            state[_S] = max(0.0, state[_S] - sp[7])
        if state[_HEALTHY] >= sp[8] and (mode == HOLD or state[_S] == 0.0):
            for q in range(k):
                bf[q] = bh[q] * state[_S] if mode == FALLBACK else bh[q]
            mode = RECOVER
            state[_S] = 0.0
            out[4] = EV_RECOVER
    elif mode == RECOVER:
        state[_S] = min(1.0, state[_S] + sp[7])
        if state[_S] == 1.0:
            mode = NORMAL
            out[4] = EV_RESUMED
    state[_MODE] = float(mode)
    return mode


@njit
def limit_offsets_kernel(sp: np.ndarray, state: np.ndarray, dl: np.ndarray, k: int) -> bool:
    """Apply the rate and magnitude limits to the offsets dl (m,) in place; True if one acted."""
    m = dl.shape[0]
    _, _, _, _, dl_prev, _, _, _, _, _ = _blocks(state, m, k)
    step_max, dl_max = sp[10], sp[9]
    limited = False
    worst = 0.0
    for i in range(m):
        worst = max(worst, abs(dl[i] - dl_prev[i]))
    if worst > step_max:
        scale = step_max / worst
        for i in range(m):
            dl[i] = dl_prev[i] + scale * (dl[i] - dl_prev[i])
        limited = True
    for i in range(m):
        if dl[i] > dl_max:
            dl[i] = dl_max
            limited = True
        elif dl[i] < -dl_max:
            dl[i] = -dl_max
            limited = True
    return limited


@njit
def supervisor_beta_hold(state: np.ndarray, k: int) -> np.ndarray:
    """The beta held since the fault (a view of the state)."""
    return state[_NSCALAR : _NSCALAR + k]


@njit
def supervisor_beta_from(state: np.ndarray, k: int) -> np.ndarray:
    """The beta the recovery blends from (a view of the state)."""
    return state[_NSCALAR + k : _NSCALAR + 2 * k]


@njit
def first_faulty_cable(state: np.ndarray, mask: int, m: int, k: int) -> int:
    """The first cable (1-based) with a latched cause, 1 if only LOST is set, 0 if none."""
    o = _NSCALAR + 2 * k + (_NBLOCKS - 1) * m
    cause = state[o : o + m]
    for i in range(m):
        if cause[i] != 0.0:
            return i + 1
    return 1 if mask != 0 else 0


@njit
def track_kernel(
    state: np.ndarray, f: np.ndarray, l_cmd: np.ndarray, dl: np.ndarray, k: int
) -> None:
    """End of the cycle: remember f, l_cmd and dl; for a reading that changed in this cycle,
    the commanded length it changed at (the anchor a frozen run's length change counts from)."""
    m = f.shape[0]
    _, _, f_prev, l_prev, dl_prev, n_same, l_anchor, _, _, _ = _blocks(state, m, k)
    for i in range(m):
        if n_same[i] == 0.0:
            l_anchor[i] = l_cmd[i]
        f_prev[i] = f[i]
        l_prev[i] = l_cmd[i]
        dl_prev[i] = dl[i]
    state[_HAS_PREV] = 1.0

"""Figures of the paper, rendered with matplotlib.

Files are written with the non-interactive Agg backend; nothing is shown.
"""

from __future__ import annotations

import json
import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cdpr import POSITIONS, Robot

from .scenarios import NOMINAL, TARGETS, p_measure

if TYPE_CHECKING:
    from sims.cosim.master import Result

    from .sweep.spec import SweepSpec
    from .tuning.data import StepData
    from .tuning.design import Design
    from .tuning.identify import IdentifiedModel

__all__ = [
    "plot_workspace",
    "plot_vector_field",
    "plot_figure6",
    "plot_figure7",
    "plot_figure8",
    "plot_tuning",
    "plot_sweep",
    "plot_study_border",
    "plot_study_disturbance",
    "plot_study_lines",
]


def _pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, imported only when a figure is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --- Figure 5: wrench-feasible workspace --------------------------------------------------------

_LINE_COLOURS = {"r1": "tab:blue", "r2": "tab:green", "r3": "tab:purple"}


def plot_workspace(
    robot: Robot,
    result: dict[str, Any],
    path: str | Path,
    kinematics: str = "pulley",
    method: str = "lp",
    mass: float | None = None,
    *,
    resolution: float = 0.03,
) -> Path:
    """The analogue of Figure 5: frame, platform at r0, wrench-feasible workspace (R = I) and the
    lines of Eq. 21 from r0 to r1, r2, r3 with the workspace border marked on each.

    ``result`` is a :func:`cdpr.workspace.workspace_report` dict (border distances in mm); the
    workspace volume is recomputed with :func:`cdpr.workspace.workspace_volume` at
    ``resolution`` (m) and drawn as the convex hull of the feasible grid points (the hull may
    cover non-convex dents of the workspace). Two views, like the paper's. Returns the path.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from cdpr.kinematics import exit_points, inverse_kinematics
    from cdpr.workspace import workspace_volume

    plt = _pyplot()
    path = Path(path)
    vol = workspace_volume(robot, method, kinematics, mass, resolution)
    r0 = np.asarray(POSITIONS["r0"], dtype=float)
    kin = inverse_kinematics(robot, model=kinematics, r=r0, R=np.eye(3))
    b0 = r0 + kin.Rb
    t0 = exit_points(robot, kin)

    fig = plt.figure(figsize=(12, 5.5))
    for k, (elev, azim) in enumerate(((20.0, -60.0), (60.0, 30.0))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.scatter(*robot.a.T, color="k", s=12, label="proximal anchors $a_i$")
        for i in range(robot.m):
            ax.plot(*np.vstack([t0[i], b0[i]]).T, color="0.6", lw=0.7)
        ax.scatter(*b0.T, color="0.3", s=6)
        if vol.hull is not None:
            faces = vol.points[vol.hull.simplices]
            ax.add_collection3d(
                Poly3DCollection(faces, facecolor="tab:red", edgecolor="none", alpha=0.18)
            )
        elif len(vol.points):
            ax.scatter(*vol.points.T, color="tab:red", s=2, alpha=0.3)
        for key, colour in _LINE_COLOURS.items():
            end = np.asarray(POSITIONS[key], dtype=float)
            seg = np.vstack([r0, end])
            ax.plot(*seg.T, color=colour, lw=1.8, label=f"$r_0 \\to r_{key[1]}$")
            ax.scatter(*end, color=colour, marker="o", s=25)
            d_mm = result.get(key)
            if d_mm is not None:
                e = (end - r0) / np.linalg.norm(end - r0)
                border = r0 + 1e-3 * d_mm * e
                if d_mm * 1e-3 > np.linalg.norm(end - r0):  # border beyond r_k: extend the line
                    ax.plot(*np.vstack([end, border]).T, color=colour, lw=0.8, ls="--")
                ax.scatter(*border, color=colour, marker="x", s=60, linewidths=2)
        ax.scatter(*r0, color="k", marker="*", s=60)
        lo, hi = robot.a.min(axis=0), robot.a.max(axis=0)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(hi - lo)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.view_init(elev=elev, azim=azim)
        if k == 0:
            ax.legend(loc="upper left", fontsize=7)

    def shown(key: str) -> str:
        d = result.get(key)
        return ">= frame" if d is None else f"{d:.1f}"

    fig.suptitle(
        f"{robot.name}: wrench-feasible workspace (red, R = I; {kinematics} kinematics, {method}, "
        f"platform mass {result.get('mass', robot.mass):.3f} kg)\n"
        f"border on the lines through r1, r2, r3 (x): {shown('r1')}, {shown('r2')}, "
        f"{shown('r3')} mm (paper: 155, 182, 127 mm); volume {vol.grid_volume * 1e3:.2f} L "
        f"(grid {resolution * 1e3:.0f} mm), hull {vol.hull_volume * 1e3:.2f} L",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --- Figure 4: the force correction vector field ------------------------------------------------


def plot_vector_field(
    path: str | Path,
    f_min: float = 10.0,
    f_max: float = 25.0,
    p_scale: float = 2.0,
    f_range: tuple[float, float] = (0.0, 35.0),
    grid: int = 25,
) -> Path:
    """Figure 4: Delta f of Eq. 13 for m = 2 cables over all force pairs (f_1, f_2).

    f_ref is the mean of the limits, as in the paper. Arrows show the direction of Delta f,
    coloured by p (Eq. 12); the dashed box is the feasible set of Eq. 4. Inside the box p = 1
    and Delta f = -f^ points straight at f_ref 1; outside, the signed power skews it towards the
    most-violating cable.
    """
    from fcn_fmu.algorithm import force_correction

    plt = _pyplot()
    f_ref = 0.5 * (f_min + f_max)
    values = np.linspace(*f_range, grid)
    F1, F2 = np.meshgrid(values, values)
    U, V, P = np.zeros_like(F1), np.zeros_like(F1), np.zeros_like(F1)
    identity = np.eye(2)  # m = 2 with no platform constraint: the nullspace is all of R^2
    for idx in np.ndindex(F1.shape):
        f = np.array([F1[idx], F2[idx]])
        _, delta_f, p = force_correction(f, identity, f_ref, f_min, f_max, p_scale)
        U[idx], V[idx], P[idx] = delta_f[0], delta_f[1], p
    norm = np.hypot(U, V)
    with np.errstate(invalid="ignore", divide="ignore"):
        Un, Vn = np.where(norm > 0, U / norm, 0.0), np.where(norm > 0, V / norm, 0.0)
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    q = ax.quiver(F1, F2, Un, Vn, P, cmap="viridis", pivot="mid", scale=grid * 1.1)
    fig.colorbar(q, ax=ax, label="p (Eq. 12)")
    ax.plot(
        [f_min, f_max, f_max, f_min, f_min],
        [f_min, f_min, f_max, f_max, f_min],
        "k--",
        lw=1.2,
        label="force limits (Eq. 4)",
    )
    ax.plot([f_ref], [f_ref], "r*", ms=12, label="$f_{ref}$")
    ax.set_xlabel("$f_1$ [N]")
    ax.set_ylabel("$f_2$ [N]")
    ax.set_title(f"$\\Delta f$ of Eq. 13 for m = 2 ($p_{{scale}}$ = {p_scale:g})")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


# --- Section 4 analogues (report.md) -----------------------------------------------------------


def _finish(fig: Any, ax: Any, title: str, path: Path, legend: str | None) -> None:
    """Grid (and legends at ``legend``) on every axis, the title, save as PNG, close."""
    for a in np.ravel(ax):
        if legend is not None:
            a.legend(fontsize=7, loc=legend)
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)


def plot_figure7(
    results: dict[str, Result],
    t_place: float,
    path: Path,
    t_remove: float | None = None,
    ramp: float | None = None,
    *,
    f_ref: float | None = None,
    title: str | None = None,
) -> None:
    """Figure 7 analogue at r0: forces with their mean, |alpha| and |beta|, Delta r, Delta g_xyz.

    ``f_ref`` (default the Mini's) is drawn as the reference line; ``title`` replaces the
    Mini's title (another robot's study, :mod:`sims.experiments.study`).

    |alpha| (right axis) and |beta| (left) are scaled to the second before placing on (the
    FCN's start-up correction of the model errors, in the first 0.3 s, is off scale). With
    ``t_remove`` and ``ramp`` the load transfers are shaded.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    colours = {"ik": "tab:blue", "fcn": "tab:red"}
    for ctrl, res in results.items():
        t, f = res.time, res.vector("Plant", "f")
        c = colours[ctrl]
        ax[0].plot(t, f, color=c, lw=0.4, alpha=0.5)
        ax[0].plot(t, f.mean(axis=1), color=c, lw=2.0, label=f"{ctrl.upper()} mean")
        if ctrl == "fcn":
            late = t >= t_place - 1.0
            a, b = res["Controller.alpha_norm"], res["Controller.beta_norm"]
            ax[1].plot(t, b, color="tab:orange", label="‖β‖ (FCN, left)")
            ax1r = ax[1].twinx()
            ax1r.plot(t, a, color="tab:red", label="‖α‖ (FCN, right)")
            ax1r.set_ylim(0.0, 1.15 * max(float(a[late].max()), 1e-9))
            ax[1].set_ylim(0.0, 1.15 * max(float(b[late].max()), 1e-9))
            ax1r.set_ylabel("‖α‖ [N]")
            h0, l0 = ax[1].get_legend_handles_labels()
            h1, l1 = ax1r.get_legend_handles_labels()
            ax1r.legend(h0 + h1, l0 + l1, fontsize=9, loc="center right")
        r = res.vector("Plant", "r")
        k0 = int(np.searchsorted(t, t_place)) - 1
        ax[2].plot(t, np.linalg.norm(r - r[k0], axis=1) * 1e3, color=c, label=ctrl.upper())
        g = res.vector("Plant", "g_xyz")
        for j, ls in zip(range(3), ("-", "--", ":"), strict=True):
            ax[3].plot(t, g[:, j] - g[k0, j], color=c, ls=ls, label=f"{ctrl.upper()} g_{'xyz'[j]}")
    if ramp is not None:
        for t0 in (t_place, t_remove):
            if t0 is not None:
                for a_ in ax:
                    a_.axvspan(t0, t0 + ramp, color="0.85", lw=0)
    ax[0].axhline(
        NOMINAL.f_ref if f_ref is None else f_ref, color="k", lw=0.8, ls="--", label="f_ref"
    )
    ax[0].set_ylabel("cable forces [N]")
    ax[1].set_ylabel("‖β‖ [N]")
    ax[2].set_ylabel("|Δr| [mm]")
    ax[3].set_ylabel("Δg_xyz [N] (Eq. 22)")
    ax[3].set_xlabel("time [s]" + ("; shaded: the load transfer" if ramp is not None else ""))
    for i, a_ in enumerate(ax):
        if i != 1:
            a_.legend(fontsize=9, loc="upper right")
        a_.grid(alpha=0.3)
    fig.suptitle(
        title or "Disturbance rejection at r0 (2.916 kg placed and removed): Figure 7 analogue"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_figure8(runs: dict[tuple[str, float, str], dict[str, Any]], path: Path) -> None:
    """Figure 8 analogue: mean force, p, |alpha|, |beta| against the distance along each line.

    ``runs[(target, speed, controller)]``: ``s_mm`` and ``series`` (``f_mean``, ``p``,
    ``alpha_norm``, ``beta_norm``) over the motion (the static case: its 50 poses), and
    ``after`` (None for the static case): ``t_s`` (time since the stop) and ``series`` over
    the second at rest after it. The distance does not change after the stop, so those values
    go to a narrow panel beside each line, against the time since the stop, instead of a
    vertical line at the end position. |alpha| and |beta| are the FCN's (IK applies no
    correction). One legend for the whole figure: colour = method, line style = speed.
    """
    from matplotlib.lines import Line2D

    plt = _pyplot()
    rows = ("f_mean", "p", "alpha_norm", "beta_norm")
    names = ("mean force f̄ [N]", "p (Eq. 12)", "‖α‖ [N]", "‖β‖ [N]")
    n = len(TARGETS)
    fig, ax = plt.subplots(
        4,
        3 * n - 1,
        figsize=(15, 11),
        gridspec_kw={"width_ratios": ([3.2, 1.0, 0.22] * n)[:-1]},
        sharey="row",
    )
    for c in range(n - 1):  # spacer columns between the lines
        for a in ax[:, 3 * c + 2]:
            a.set_visible(False)
    styles = {0.0: ":", 1 / 3: "-.", 2 / 3: "--", 1.0: "-"}
    colours = {"ik": "tab:blue", "fcn": "tab:red"}
    for col, target in enumerate(TARGETS):
        main, side = 3 * col, 3 * col + 1
        for (tg, speed, ctrl), run in runs.items():
            if tg != target:
                continue
            style = {"color": colours[ctrl], "ls": styles.get(speed, "-"), "lw": 1.3}
            for row, key in enumerate(rows):
                if ctrl == "ik" and key in ("alpha_norm", "beta_norm"):
                    continue
                ax[row, main].plot(run["s_mm"], run["series"][key], **style)
                after = run.get("after")
                if after is not None:
                    ax[row, side].plot(after["t_s"], after["series"][key], **style)
        for a in (ax[0, main], ax[0, side]):
            a.axhline(NOMINAL.f_ref, color="k", lw=0.8)
        ax[0, main].set_title(f"r0 → {target}: along the line", fontsize=11)
        ax[0, side].set_title("after the stop", fontsize=11)
        ax[3, main].set_xlabel("distance along the line [mm]", fontsize=10)
        ax[3, side].set_xlabel("time since stop [s]", fontsize=10)
        for row in range(4):
            ax[row, side].tick_params(labelleft=False)
            ax[row, side].set_xlim(0.0, None)
            if row < 3:
                ax[row, main].tick_params(labelbottom=False)
                ax[row, side].tick_params(labelbottom=False)
    for row, name in enumerate(names):
        ax[row, 0].set_ylabel(name, fontsize=10)
    for a in np.ravel(ax):
        if a.get_visible():
            a.grid(alpha=0.3)
            a.tick_params(labelsize=9)
    handles = [Line2D([], [], color=c, lw=2.0, label=k.upper()) for k, c in colours.items()]
    speeds = sorted({k[1] for k in runs})
    handles += [
        Line2D([], [], color="0.3", ls=styles.get(v, "-"), lw=1.5, label=_speed_label(v))
        for v in speeds
    ]
    fig.legend(
        handles=handles,
        loc="lower center",
        ncol=len(handles),
        fontsize=11,
        frameon=False,
        bbox_to_anchor=(0.5, 0.0),
    )
    fig.suptitle("Workspace investigation: Figure 8 analogue (‖α‖, ‖β‖: FCN only)", fontsize=13)
    fig.subplots_adjust(left=0.055, right=0.99, top=0.93, bottom=0.1, hspace=0.12, wspace=0.06)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _speed_label(v: float) -> str:
    known = {0.0: "static (0 m/s)", 1 / 3: "1/3 m/s", 2 / 3: "2/3 m/s", 1.0: "1 m/s"}
    return known.get(v, f"{v:.2g} m/s")


def plot_figure6(
    results: dict[str, tuple[dict[str, Any], Result]], path: Path, subtitle: str = ""
) -> None:
    """Figure 6 analogue: FCN vs MPC on trajectory 3 at 1 m/s: the cable forces with their mean
    f_bar (Eq. 20) per method, p (Eq. 12) and |r - r_des|, with the windows of the profile
    (``summary["phase_times"]``: start of acceleration, cruise, deceleration, the stop) marked."""
    plt = _pyplot()
    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    colours = {"fcn": "tab:red", "mpc": "tab:green"}
    for row, ctrl in enumerate(("fcn", "mpc")):
        summary, res = results[ctrl]
        t, f = res.time, res.vector("Plant", "f")
        c = colours[ctrl]
        ax[row].plot(t, f, color=c, lw=0.5, alpha=0.6)
        ax[row].plot(t, f.mean(axis=1), color="k", lw=2.0, label=f"{ctrl.upper()} mean force")
        ax[row].axhline(NOMINAL.f_ref, color="k", lw=0.8, ls="--", label="f_ref")
        ax[row].axhline(NOMINAL.f_min, color="0.4", ls=":")
        ax[row].axhline(NOMINAL.f_max, color="0.4", ls=":")
        ax[row].set_ylabel(f"{ctrl.upper()} forces [N]")
        ax[2].plot(t, p_measure(f), color=c, label=ctrl.upper())
        dev = np.linalg.norm(
            res.vector("Plant", "r") - res.vector("Trajectory", "x_des")[:, :3], axis=1
        )
        ax[3].plot(t, dev * 1e3, color=c, label=ctrl.upper())
    phases = results["fcn"][0]["phase_times"]
    for a in ax:
        for tb in phases:
            a.axvline(tb, color="0.6", lw=0.8, ls="--")
    for name, t0, t1 in zip(("accel", "cruise", "decel"), phases, phases[1:], strict=False):
        ax[0].text(
            0.5 * (t0 + t1),
            1.0,
            name,
            transform=ax[0].get_xaxis_transform(),
            ha="center",
            va="bottom",
            fontsize=7,
        )
    ax[2].set_ylabel("p (Eq. 12)")
    ax[3].set_ylabel("|r - r_des| [mm]")
    ax[3].set_xlabel("time [s]")
    _finish(
        fig,
        ax,
        "FCN vs MPC, trajectory 3 (r0 -> r3) at 1 m/s: Figure 6 analogue"
        + (f"\n{subtitle}" if subtitle else ""),
        path,
        legend="upper left",
    )


# --- tuning (cdpr-fcn tune --plot) -------------------------------------------------------------


def plot_tuning(result: Mapping[str, Any], data: StepData, path: str | Path) -> Path:
    """Figure: the step response with the fitted model, and the Bode plot of the designed open
    loop ``H = R G`` (the Pade loop the margins are computed on) with the gain crossover, phase
    crossover and both margins marked. Written with matplotlib's Agg backend."""
    from .tuning.identify import DiscreteIdentifiedModel, PiIdentifiedModel

    plt = _pyplot()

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
    ax0.plot(d.time, fit, "C0", lw=1.5, label="fitted M (fit from half-way to the step)")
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
    if isinstance(model, PiIdentifiedModel | DiscreteIdentifiedModel):
        title = f"step experiment (K_p = {model.K_p_step:g}), {model.describe()}"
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
    w_hi = min(w_top * (1.0 - 1e-6), 10.0 * w_pc)
    w = np.logspace(math.log10(design.w_gc / 100.0), math.log10(w_hi), 1500)
    h = np.asarray(design.H_response(w)).ravel()  # R (with T_f) times the identified G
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
        f"K_d = {design.K_d:.4g}, T_f = {design.T_f * 1e3:g} ms",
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


# --- sweeps (cdpr-fcn sweep) --------------------------------------------------------------------


def plot_sweep(spec: SweepSpec, rows: Sequence[Mapping[str, Any]], plot_dir: Path) -> list[Path]:
    """One PNG per swept parameter x: each metric against x, one series per group value.

    Defaults: metrics of the experiment (``DEFAULT_METRICS``), x = the swept parameters except
    the group (at most 6), group = ``controller`` when it is swept. Points of a grid are joined
    by the mean over the other axes; failed points are left out. Non-numeric x are categories.
    """
    from .sweep.spec import DEFAULT_METRICS, MAX_DEFAULT_PLOTS, RANGE
    from .sweep.table import number, safe_name

    plt = _pyplot()

    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return []
    group = spec.plot.group
    if group is None and "controller" in spec.swept:
        group = "controller"
    # default x: the swept keys but the group and the index ranges (one plot per element of a
    # vector is noise; name an element in [plot] x to get it)
    xs = spec.plot.x or [k for k in spec.swept if k != group and not RANGE.match(k)]
    xs = xs[:MAX_DEFAULT_PLOTS] if not spec.plot.x else xs
    wanted = spec.plot.metrics or DEFAULT_METRICS[spec.experiment]
    metrics = [m for m in wanted if any(number(r["summary"].get(m)) is not None for r in ok)]
    if not xs or not metrics:
        return []

    def value(r: Mapping[str, Any], key: str) -> Any:
        return r["parameters"].get(key, r["summary"].get(key))

    def order(text: str) -> tuple[int, float, str]:
        v = number(json.loads(text))
        return (0, v, "") if v is not None else (1, 0.0, text)

    groups = sorted({json.dumps(value(r, group)) for r in ok}, key=order) if group else ["null"]
    paths = []
    plot_dir.mkdir(parents=True, exist_ok=True)
    for x in xs:
        raw = [value(r, x) for r in ok]
        numeric = all(number(v) is not None for v in raw)
        cats = [] if numeric else sorted({json.dumps(v) for v in raw}, key=order)
        fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4), squeeze=False)
        for ax, metric in zip(axes[0], metrics, strict=True):
            for g in groups:
                pts = [
                    (
                        float(value(r, x)) if numeric else cats.index(json.dumps(value(r, x))),
                        number(r["summary"].get(metric)),
                    )
                    for r in ok
                    if (not group or json.dumps(value(r, group)) == g)
                ]
                pts = [(a, b) for a, b in pts if b is not None]
                if not pts:
                    continue
                label = json.loads(g) if group else None
                px, py = np.array(pts).T
                sc = ax.scatter(px, py, s=14, alpha=0.7, label=label)
                if spec.mode == "grid" or x in spec.grid:
                    ux = np.unique(px)
                    if ux.size > 1:
                        means = [py[px == u].mean() for u in ux]
                        ax.plot(ux, means, color=sc.get_facecolor()[0], alpha=0.9)
            ax.set_xlabel(x)
            ax.set_ylabel(metric)
            if cats:
                ax.set_xticks(range(len(cats)), [str(json.loads(c)) for c in cats])
            ax.grid(alpha=0.3)
            if group:
                ax.legend(title=group, fontsize="small")
        fig.suptitle(f"{spec.name}: {spec.experiment}, {len(ok)} points")
        fig.tight_layout()
        path = plot_dir / f"{safe_name(x)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# --- cdpr-fcn study (sims.experiments.study): any robot --------------------------------------


def plot_study_border(robot: Robot, borders: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """The frame (anchors a_i), the platform at home and the lines from home through the named
    points with the wrench-feasible border marked (x) on each: Figure 5's lines without the
    workspace volume (cheap for any robot). ``borders``: rows of
    :func:`sims.experiments.study.border_lines`. Returns the path."""
    from cdpr.kinematics import inverse_kinematics

    from .scenarios import robot_home, robot_points

    plt = _pyplot()
    home = robot_home(robot)
    points = robot_points(robot)
    kin = inverse_kinematics(robot, home, "point")
    b0 = home[:3] + kin.Rb
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    ax.scatter(*robot.a.T, color="k", s=12, label="proximal anchors $a_i$")
    for i in range(robot.m):
        ax.plot(*np.vstack([robot.a[i], b0[i]]).T, color="0.6", lw=0.7)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, row in enumerate(borders):
        c = colours[k % len(colours)]
        end = points[row["point"]][:3]
        ax.plot(*np.vstack([home[:3], end]).T, color=c, lw=1.8, label=f"home -> {row['point']}")
        ax.scatter(*end, color=c, s=25)
        if row["border_mm"] is not None:
            e = (end - home[:3]) / np.linalg.norm(end - home[:3])
            border = home[:3] + 1e-3 * row["border_mm"] * e
            if row["border_mm"] > row["line_mm"]:
                ax.plot(*np.vstack([end, border]).T, color=c, lw=0.8, ls="--")
            ax.scatter(*border, color=c, marker="x", s=60, linewidths=2)
    ax.scatter(*home[:3], color="k", marker="*", s=60, label="home")
    lo, hi = robot.a.min(axis=0), robot.a.max(axis=0)
    ax.set_box_aspect(np.maximum(hi - lo, 1e-3))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(f"{robot.name}: wrench-feasible border (x) on the lines from home", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_study_disturbance(rows: Sequence[Mapping[str, Any]], f_ref: float, path: Path) -> Path:
    """The disturbance test per point, IK beside FCN: p without / with the payload (Eq. 12) and
    |f_bar - f_ref| without / with it (Table 2 as bars). Failed runs are left out."""
    plt = _pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    names = [r["point"] for r in rows]
    x = np.arange(len(names))
    width = 0.2
    colours = {"ik": "tab:blue", "fcn": "tab:red"}
    for j, (ctrl, key, hatch) in enumerate(
        (("ik", "", ""), ("ik", "_w", "//"), ("fcn", "", ""), ("fcn", "_w", "//"))
    ):
        p = [r[ctrl].get(f"p{key}", np.nan) if r[ctrl].get("ok") else np.nan for r in rows]
        dev = [abs(r[ctrl][f"f_mean{key}"] - f_ref) if r[ctrl].get("ok") else np.nan for r in rows]
        label = f"{ctrl.upper()}{' with payload' if key else ''}"
        for a, values in ((ax[0], p), (ax[1], dev)):
            a.bar(
                x + (j - 1.5) * width,
                values,
                width,
                color=colours[ctrl],
                hatch=hatch,
                alpha=0.85 if key else 0.55,
                label=label,
            )
    ax[0].axhline(1.0, color="k", lw=0.8, ls="--")
    ax[0].set_ylabel("p (Eq. 12; 1: all forces within limits)")
    ax[1].set_ylabel("|f̄ - f_ref| [N]")
    for a in ax:
        a.set_xticks(x, names)
        a.grid(alpha=0.3, axis="y")
    ax[0].legend(fontsize=8)
    fig.suptitle("Disturbance test per point (Table 2 analogue)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_study_lines(rows: Sequence[Mapping[str, Any]], f_ref: float, path: Path) -> Path:
    """The line experiments (Figure 8 analogue in figures): p_mean and f_dev_mean over the
    motion against the peak speed (0: the static case), per line, IK and FCN."""
    plt = _pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    colours = {"ik": "tab:blue", "fcn": "tab:red"}
    targets = list(dict.fromkeys(r["point"] for r in rows))
    styles = ["-", "--", ":", "-."]
    for k, target in enumerate(targets):
        sub = [r for r in rows if r["point"] == target]
        v = [r["speed"] for r in sub]
        for ctrl in ("ik", "fcn"):
            p = [r[ctrl]["p_mean"] if r[ctrl].get("ok") else np.nan for r in sub]
            dev = [r[ctrl]["f_dev_mean"] if r[ctrl].get("ok") else np.nan for r in sub]
            style = dict(color=colours[ctrl], ls=styles[k % len(styles)], marker="o")
            ax[0].plot(v, p, label=f"{ctrl.upper()} home -> {target}", **style)
            ax[1].plot(v, dev, **style)
    ax[0].axhline(1.0, color="k", lw=0.8, ls="--")
    ax[0].set_ylabel("p_mean over the motion")
    ax[1].set_ylabel(f"mean |f̄ - f_ref| [N] (f_ref {f_ref:g} N)")
    for a in ax:
        a.set_xlabel("peak speed [m/s] (0: static)")
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    fig.suptitle("Line experiments: static and three speeds (Figure 8 analogue)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_gain_map(robot: Robot, result: Mapping[str, Any], path: Path) -> Path:
    """:func:`sims.experiments.gain_map.gain_map`'s result: Algorithm 2's gain along each line
    from home (left) and on the plane through home (right), with the loop's gain margin."""
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    for name, line in result["lines"].items():
        s = np.array(line["samples"])
        if s.size:
            ax1.plot(s[:, 0], s[:, 1], lw=1.6, label=f"home -> {name}")
    if result["margin"] is not None:
        ax1.axhline(result["margin"], color="k", ls="--", lw=1, label="gain margin")
    ax1.set_xlabel("distance from home, mm")
    ax1.set_ylabel("gain of Algorithm 2")
    ax1.set_yscale("log")
    ax1.legend()
    ax1.set_title(f"{robot.name}, payload {result['mass']:g} kg")
    pl = np.array(result["plane"])
    if pl.size:
        sc = ax2.scatter(pl[:, 0], pl[:, 1], c=np.log10(pl[:, 2]), cmap="viridis", s=40)
        fig.colorbar(sc, ax=ax2, label="log10 gain")
        if result["margin"] is not None:
            over = pl[:, 2] > result["margin"]
            ax2.scatter(pl[over, 0], pl[over, 1], marker="x", color="r", s=25, label="above margin")
            ax2.legend(loc="lower left", fontsize=8)
    ax2.set_xlabel("x, m")
    ax2.set_ylabel("y, m")
    ax2.set_aspect("equal")
    ax2.set_title("plane through home (R = I)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)

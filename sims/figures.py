"""Figures of the paper, rendered with matplotlib.

Files are written with the non-interactive Agg backend; nothing is shown.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cdpr import POSITIONS, Robot

__all__ = ["plot_workspace", "plot_vector_field"]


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

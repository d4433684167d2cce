"""The paper's figures from a run's logged signals (Figs. 6a–c, 7a–c, 8a–c, 9)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drake_suture.kinematics import psm


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _unit(i: int) -> tuple[float, str]:
    return (1.0, "m") if psm.PRISMATIC[i] else (np.rad2deg(1.0), "deg")


def stitch_plane_axes(stitch) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(origin, u, v, w)`` of the stitch's own plane (the plane of ``p_i``, ``p_e``, ``c``): the
    origin at ``p_i``, ``u`` along the chord ``p_i → p_e``, ``v`` perpendicular to it in the
    plane toward the needle centre ``c``, ``w = u × v`` the plane's normal (world frame, unit)."""
    p_i, p_e, c = (np.asarray(p, dtype=float) for p in (stitch.p_i, stitch.p_e, stitch.c))
    u = (p_e - p_i) / np.linalg.norm(p_e - p_i)
    v = (c - p_i) - ((c - p_i) @ u) * u
    v = v / np.linalg.norm(v)
    return p_i, u, v, np.cross(u, v)


def in_stitch_plane(points, stitch) -> np.ndarray:
    """World points (..., 3) in the stitch's plane coordinates ``[u, v, w]`` (:func:`stitch_plane_axes`;
    ``w`` the distance off the plane) [m]."""
    origin, u, v, w = stitch_plane_axes(stitch)
    return (np.asarray(points, dtype=float) - origin) @ np.column_stack([u, v, w])


def tip_path_data(logs: dict, scenario, num_arc: int = 201) -> dict:
    """What ``tip_path.png`` plots, in the stitch's plane coordinates ``[u, v, w]`` [m]
    (:func:`in_stitch_plane`): ``planned_arc`` (``num_arc``, 3) the stitch's planned tip arc
    ``s ∈ [0, 1]``, ``desired`` and ``actual`` (the logged tip during the stitch), ``points``
    (``p_i``, ``p_e``, ``c``)."""
    stitch = scenario.resolved_scene().stitch_geometry()
    _, stitching_log = logs["stitching"]
    stitching = stitching_log[:, 0] > 0.5
    arc = np.array([stitch.tip_position(float(s)) for s in np.linspace(0.0, 1.0, num_arc)])
    return {"planned_arc": in_stitch_plane(arc, stitch),
            "desired": in_stitch_plane(logs["needle_tip_desired"][1][stitching], stitch),
            "actual": in_stitch_plane(logs["needle_tip_position"][1][stitching], stitch),
            "points": {name: in_stitch_plane(p, stitch) for name, p in
                       (("p_i", stitch.p_i), ("p_e", stitch.p_e), ("c", stitch.c))}}


#: The figures of a run, in the order :func:`write_figures` draws them (``optimizer_guidance.png``
#: only for a run whose optimizer ran).
FIGURE_NAMES = ("joints.png", "tip_error.png", "joint_velocities.png", "tip_path.png", "optimizer_guidance.png")


def write_figures(summary: dict, logs: dict, scenario, out_dir: Path, only=None) -> list[Path]:
    """Writes the figures of one run; returns their paths. ``only``: the names (of
    :data:`FIGURE_NAMES`) to draw, default all (:mod:`drake_suture.results.figure_workers` shares
    them between processes)."""
    unknown = set(only or ()) - set(FIGURE_NAMES)
    if unknown:
        raise ValueError(f"only must name figures of {FIGURE_NAMES}; got {sorted(unknown)}")

    def want(figure: str) -> bool:
        return only is None or figure in only

    plt = _plt()
    out_dir = Path(out_dir)
    written = []
    t, x = logs["psm_state"]
    q, v = x[:, :6], x[:, 6:]
    _, sat = logs["stitch_saturated"]
    _, stitching_log = logs["stitching"]
    stitching = stitching_log[:, 0] > 0.5
    name = summary["scenario"]
    limits = scenario.joint_limits()
    note = None
    if not summary.get("sim_time_s"):  # (e.g. no feasible grasp: the run ended at t = 0)
        note = (f"nothing was simulated: {summary['outcome']}"
                + (f" ({summary['outcome_reason']})" if summary.get("outcome_reason") else "") + " at t = 0 s")

    # joint values with limits and saturated spans (Figs. 6a / 8a)
    if want("joints.png"):
        fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
        for i, ax in enumerate(axes.flat):
            k, unit = _unit(i)
            ax.plot(t, q[:, i] * k, "C0", lw=1.4, label="q (simulated)")
            for lim in (limits.lower[i], limits.upper[i]):
                ax.axhline(lim * k, color="r", ls="--", lw=1)
            if limits != psm.DVRK:  # the hardware's range for comparison
                for lim in (psm.DVRK.lower[i], psm.DVRK.upper[i]):
                    ax.axhline(lim * k, color="0.4", ls=":", lw=1)
            for a, b in summary["saturated_spans_s"].get(str(i + 1), []):
                ax.axvspan(a, b, color="gold", alpha=0.4, label="saturated")
            if summary.get("grasp_time_s") not in (None, 0.0):
                ax.axvline(summary["grasp_time_s"], color="k", lw=0.8, ls=":",
                           label=f"grasp (t = {summary['grasp_time_s']:.2f} s)")
            ax.set_title(f"joint {i + 1} ({psm.JOINT_NAMES[i]}) [{unit}]")
            ax.grid(alpha=0.3)
        for ax in axes[1]:
            ax.set_xlabel("time [s]")
        axes[0, 0].legend(loc="best", fontsize=8)
        fig.suptitle(f"{name}: PSM joint values, {limits.name} limits (red), the dVRK's range "
                     "(grey dotted) and saturated spans (yellow)")
        fig.tight_layout()
        written.append(_save(fig, out_dir / "joints.png", note))

    # tip tracking error (Figs. 6b / 8b)
    if want("tip_error.png"):
        _, tip = logs["needle_tip_position"]
        _, tip_d = logs["needle_tip_desired"]
        err = tip_d - tip
        fig, ax = plt.subplots(figsize=(8, 4))
        for j, label in enumerate("xyz"):
            ax.plot(t[stitching], err[stitching, j] * 1e3, label=f"{label}")
        ax.plot(t[stitching], np.linalg.norm(err[stitching], axis=1) * 1e3, "k", lw=1.5, label="|p_d − p|")
        if stitching.any():  # the margin the verdict judges: |p_d − p| above it is path_lost
            ax.axhline(scenario.path_tolerance * 1e3, color="r", ls="--", lw=1,
                       label=f"path_tolerance ({scenario.path_tolerance * 1e3:.2f} mm)")
            ax.set_ylim(top=max(ax.get_ylim()[1], 1.15 * scenario.path_tolerance * 1e3))  # the line inside the frame
        ax.set_xlabel("time [s]")
        ax.set_ylabel("needle-tip error p_d − p [mm]")
        ax.set_title(f"{name}: needle-tip tracking error during the stitch (max {summary['max_tip_error_m'] * 1e3:.2f} mm)"
                     if summary["max_tip_error_m"] is not None else f"{name}: no stitch")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        written.append(_save(fig, out_dir / "tip_error.png", note))

    # joint velocities (Figs. 6c / 8c), with the TOV manipulability
    if want("joint_velocities.png"):
        _, tov = logs["tov_manipulability"]
        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for i in range(6):
            k, unit = _unit(i)
            ax.plot(t[stitching], v[stitching, i] / limits.span[i],
                    label=f"q{i + 1}")
        ax.set_ylabel("joint velocity / joint range [1/s]")
        ax.set_title(f"{name}: joint velocities during the stitch (normalized by range)")
        ax.legend(ncol=6, fontsize=8)
        ax.grid(alpha=0.3)
        ax2.plot(t[stitching], tov[stitching, 0], "k")
        ax2.set_ylabel("TOV manipulability")
        ax2.set_xlabel("time [s]")
        ax2.grid(alpha=0.3)
        fig.tight_layout()
        written.append(_save(fig, out_dir / "joint_velocities.png", note))

    # desired vs actual tip path (Fig. 9), in the stitch's own plane (u along the chord, v toward c)
    if want("tip_path.png"):
        path = tip_path_data(logs, scenario)
        fig, ax = plt.subplots(figsize=(7, 5))
        ax.plot(path["planned_arc"][:, 0], path["planned_arc"][:, 1], color="0.6", lw=4, alpha=0.5,
                label="planned arc")
        ax.plot(path["desired"][:, 0], path["desired"][:, 1], "b-", lw=2, label="desired p_d")
        ax.plot(path["actual"][:, 0], path["actual"][:, 1], "r--", lw=1.5, label="actual p")
        for lab, p in path["points"].items():
            ax.plot(p[0], p[1], "ko", ms=4)
            ax.annotate(lab, (p[0], p[1]), textcoords="offset points", xytext=(4, 4))
        ax.set_aspect("equal")
        ax.set_xlabel("u: along the chord p_i → p_e [m]")
        ax.set_ylabel("v: in the stitch's plane, toward c [m]")
        off = (f", actual tip off the plane ≤ {np.abs(path['actual'][:, 2]).max() * 1e3:.2f} mm"
               if len(path["actual"]) else "")
        ax.set_title(f"{name}: needle-tip path in the stitch's plane{off}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        written.append(_save(fig, out_dir / "tip_path.png", note))

    # optimizer and guidance force (Figs. 7a–c)
    if want("optimizer_guidance.png"):
        opt = summary["optimizer"]
        if opt["H"]:
            fig, axes = plt.subplots(1, 3, figsize=(14, 4))
            H = np.asarray(opt["H"], dtype=float)
            zh = np.asarray(opt["z_history"], dtype=float)
            its = np.arange(len(H))
            axes[0].plot(its, H, "o-")
            axes[0].set_xlabel("optimizer update")
            axes[0].set_ylabel("H(z)")
            axes[0].set_title("cost over iterations (7a)")
            axes[1].plot(its, zh[:, 0], "o-", label="n")
            axes[1].plot(its, zh[:, 1], "s-", label="α [rad]")
            axes[1].set_xlabel("optimizer update")
            axes[1].legend()
            axes[1].set_title("grasp z over iterations (7b)")
            tw, w = logs["rendered_wrench"]
            axes[2].plot(tw, np.linalg.norm(w[:, :3], axis=1), "C3")
            if summary.get("grasp_time_s"):
                axes[2].axvline(summary["grasp_time_s"], color="k", ls=":", lw=0.8, label="grasp")
                axes[2].legend()
            axes[2].set_xlabel("time [s]")
            axes[2].set_ylabel("|f| [N]")
            axes[2].set_title("guidance force felt by the operator (7c)")
            for ax in axes:
                ax.grid(alpha=0.3)
            fig.suptitle(f"{name}: grasp optimization and haptic guidance")
            fig.tight_layout()
            written.append(_save(fig, out_dir / "optimizer_guidance.png", note))
    return written


def _save(fig, path: Path, note: str | None = None) -> Path:
    """Saves ``fig``; ``note`` (a run that simulated nothing) is written across every axes, so that
    an empty figure says why it is empty."""
    if note:
        for ax in fig.axes:
            ax.text(0.5, 0.5, note, transform=ax.transAxes, ha="center", va="center", fontsize=8, color="0.35",
                    wrap=True)
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path

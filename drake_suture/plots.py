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


def write_figures(summary: dict, logs: dict, scenario, out_dir: Path) -> list[Path]:
    """Writes the figures of one run; returns their paths."""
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

    # joint values with limits and saturated spans (Figs. 6a / 8a)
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
            ax.axvline(summary["grasp_time_s"], color="k", lw=0.8, ls=":")
        ax.set_title(f"joint {i + 1} ({psm.JOINT_NAMES[i]}) [{unit}]")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{name}: PSM joint values, {limits.name} limits (red), the dVRK's range "
                 "(grey dotted) and saturated spans (yellow)")
    fig.tight_layout()
    written.append(_save(fig, out_dir / "joints.png"))

    # tip tracking error (Figs. 6b / 8b)
    _, tip = logs["needle_tip_position"]
    _, tip_d = logs["needle_tip_desired"]
    err = tip_d - tip
    fig, ax = plt.subplots(figsize=(8, 4))
    for j, label in enumerate("xyz"):
        ax.plot(t[stitching], err[stitching, j] * 1e3, label=f"{label}")
    ax.plot(t[stitching], np.linalg.norm(err[stitching], axis=1) * 1e3, "k", lw=1.5, label="|p_d − p|")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("needle-tip error p_d − p [mm]")
    ax.set_title(f"{name}: needle-tip tracking error during the stitch (max {summary['max_tip_error_m'] * 1e3:.2f} mm)"
                 if summary["max_tip_error_m"] is not None else f"{name}: no stitch")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    written.append(_save(fig, out_dir / "tip_error.png"))

    # joint velocities (Figs. 6c / 8c), with the TOV manipulability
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
    written.append(_save(fig, out_dir / "joint_velocities.png"))

    # desired vs actual tip path (Fig. 9), in the stitch plane (x–z)
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(tip_d[stitching, 0], tip_d[stitching, 2], "b-", lw=2, label="desired p_d")
    ax.plot(tip[stitching, 0], tip[stitching, 2], "r--", lw=1.5, label="actual p")
    st = scenario.resolved_scene().stitch
    for p, lab in ((st.p_i, "p_i"), (st.p_e, "p_e"), (st.c, "c")):
        ax.plot(p[0], p[2], "ko", ms=4)
        ax.annotate(lab, (p[0], p[2]), textcoords="offset points", xytext=(4, 4))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(f"{name}: needle-tip path")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    written.append(_save(fig, out_dir / "tip_path.png"))

    # optimizer and guidance force (Figs. 7a–c)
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
        written.append(_save(fig, out_dir / "optimizer_guidance.png"))
    return written


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path

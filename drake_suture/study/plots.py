"""The figures of a study (:mod:`drake_suture.study`), from runs.csv's rows.

- ``study_paired.png``: each metric with vs without guidance, one line per operator
  (pairs in which both runs have the metric), with the medians.
- ``study_grasps.png``: the grasps chosen on the manifold ``z = [n, α]`` over a heat
  map of the base scene's cost ``H(z)`` (each operator's scene is a draw around it) (:func:`drake_suture.kinematics.grasp.grid_search`; white where no
  grasp is feasible), with the optimizer's ``z*``, each operator's intended grasp and
  the grasps achieved with and without guidance.
- ``study_compliance.png``: the primary endpoints' rates against compliance (binned), guided
  and unguided, with 95 % Wilson intervals.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from drake_suture.study.stats import METRICS, wilson_interval

FIGURES = ("study_paired.png", "study_grasps.png", "study_compliance.png")

_LABELS = {
    "min_joint_margin": "min joint margin\n(fraction of range)",
    "peak_joint_speed_normalized": "peak joint speed\n(range / s)",
    "min_tov_manipulability": "min TOV\nmanipulability",
    "max_tip_error_m": "max tip error [mm]",
    "grasp_time_s": "time to grasp [s]",
    "peak_guidance_force_n": "peak guidance force [N]",
}
_SCALE = {"max_tip_error_m": 1e3}


def _save(fig, folder: Path, name: str) -> Path:
    import matplotlib.pyplot as plt

    path = folder / name
    tmp = folder / f".{name}.tmp-{os.getpid()}.png"
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def write_study_figures(rows: list[dict], scene, folder, num_samples: int | None = None,
                        lam: float | None = None, grid: int = 41, limits=None, name: str = "") -> list[Path]:
    """Writes the three figures into ``folder``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    by = {(r["operator"], r["guidance"]): r for r in rows}
    ops = sorted({r["operator"] for r in rows})
    pairs = [(by[(i, True)], by[(i, False)]) for i in ops if (i, True) in by and (i, False) in by]
    written = []

    # 1. paired distributions
    fig, axes = plt.subplots(1, len(METRICS), figsize=(3.0 * len(METRICS), 3.6))
    for ax, metric in zip(axes, METRICS):
        k = _SCALE.get(metric, 1.0)
        both = [(u[metric] * k, g[metric] * k) for g, u in pairs if g[metric] is not None and u[metric] is not None]
        for u, g in both:
            ax.plot([0, 1], [u, g], color="0.6", lw=0.6, alpha=0.6)
        if both:
            arr = np.array(both)
            ax.scatter(np.zeros(len(arr)), arr[:, 0], s=9, color="tab:red", zorder=3)
            ax.scatter(np.ones(len(arr)), arr[:, 1], s=9, color="tab:blue", zorder=3)
            med = np.median(arr, axis=0)
            ax.plot([0, 1], med, color="k", lw=2.0, marker="D", zorder=4, label="median")
        ax.set_xticks([0, 1], ["unguided", "guided"])
        ax.set_xlim(-0.4, 1.4)
        ax.set_title(f"{_LABELS[metric]}\n({len(both)} pairs)", fontsize=9)
        ax.tick_params(labelsize=8)
    fig.suptitle((f"{name}: " if name else "") + "paired runs: each line one operator without and with guidance",
                 fontsize=10)
    fig.tight_layout()
    written.append(_save(fig, folder, FIGURES[0]))

    # 2. grasps on the manifold over H(z)
    from drake_suture.kinematics import grasp

    kwargs = {}
    if num_samples is not None:
        kwargs["num_samples"] = num_samples
    if lam is not None:
        kwargs["lam"] = lam
    _, _, ns, alphas, H = grasp.grid_search(scene, grid, grid, **kwargs,
                                            **({} if limits is None else {"limits": limits}))
    z_star = grasp.optimize(scene, **kwargs, **({} if limits is None else {"limits": limits})).z_star
    fig, ax = plt.subplots(figsize=(7.0, 5.6))
    Hm = np.ma.masked_invalid(np.where(np.isfinite(H), H, np.nan))
    if Hm.count():
        mesh = ax.pcolormesh(ns, alphas, np.log10(Hm.T), shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="log10 H(z) (white: infeasible)")
    ax.scatter([r["intended_n"] for r in rows if not r["guidance"]],
               [r["intended_alpha"] for r in rows if not r["guidance"]], s=14, facecolors="none",
               edgecolors="0.3", label="intended")
    for flag, color, marker, label in ((False, "tab:red", "x", "grasped, unguided"),
                                       (True, "tab:blue", "o", "grasped, guided")):
        pts = [(r["grasp_n"], r["grasp_alpha"]) for r in rows if r["guidance"] == flag and r["grasp_n"] is not None]
        if pts:
            arr = np.array(pts)
            ax.scatter(arr[:, 0], arr[:, 1], s=16, c=color, marker=marker, label=label, zorder=3)
    ax.scatter([z_star[0]], [z_star[1]], s=160, marker="*", c="gold", edgecolors="k", zorder=4, label="z*")
    ax.set_xlim(ns[0], ns[-1])
    ax.set_ylim(alphas[0], alphas[-1])
    ax.set_xlabel("n (0 swage, 1 tip)")
    ax.set_ylabel("α [rad]")
    ax.set_title("grasps on the manifold over the base scene's H(z) (each operator's scene is drawn around it)"
                 + (f": {name}" if name else ""), fontsize=9)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.legend(*ax.get_legend_handles_labels(), fontsize=8, loc="lower center", ncol=4, frameon=False)
    written.append(_save(fig, folder, FIGURES[1]))

    # 3. the primary endpoints against compliance
    from drake_suture.study.stats import BINARY, PRIMARY

    edges = np.linspace(0.0, 1.0, 6)
    centres = (edges[:-1] + edges[1:]) / 2
    fig, axes = plt.subplots(1, len(PRIMARY), figsize=(5.2 * len(PRIMARY), 4.0), sharey=True)
    for ax, endpoint in zip(axes, PRIMARY):
        ok = BINARY[endpoint]
        for flag, color, label, dx in ((True, "tab:blue", "guided", 0.01), (False, "tab:red", "unguided", -0.01)):
            rates, lo, hi = [], [], []
            for a, b in zip(edges[:-1], edges[1:]):
                sel = [r for r in rows if r["guidance"] == flag and a <= r["compliance"] < b + (b == 1.0)]
                k = sum(bool(ok(r)) for r in sel)
                ci = wilson_interval(k, len(sel))
                rates.append(k / len(sel) if sel else np.nan)
                lo.append(ci[0] if ci else np.nan)
                hi.append(ci[1] if ci else np.nan)
            rates, lo, hi = map(np.array, (rates, lo, hi))
            # (a Wilson bound can sit a rounding error on the wrong side of the rate: clip at 0)
            yerr = [np.maximum(rates - lo, 0.0, where=np.isfinite(lo), out=np.full_like(rates, np.nan)),
                    np.maximum(hi - rates, 0.0, where=np.isfinite(hi), out=np.full_like(rates, np.nan))]
            ax.errorbar(centres + dx, rates, yerr=yerr, color=color, marker="o", capsize=3, label=label)
        ax.set_xlabel("operator compliance (binned; unguided runs by their operator's)")
        ax.set_title(endpoint.replace("_", " "), fontsize=10)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlim(0, 1)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("rate (intention to treat)")
    fig.suptitle((f"{name}: " if name else "") + "primary endpoints against compliance (95 % Wilson intervals)",
                 fontsize=10)
    fig.tight_layout()
    written.append(_save(fig, folder, FIGURES[2]))
    return written


__all__ = ["FIGURES", "write_study_figures"]

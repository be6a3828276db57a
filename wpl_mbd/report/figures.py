"""Figures of the paper's Section IV from recorded runs (matplotlib, Agg, PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

STYLES: dict[str, dict[str, Any]] = {
    "proposed": dict(marker="o", ls="-"),
    "adam": dict(marker="s", ls="--", ms=8, mfc="none"),
    "ilc": dict(marker="^", ls="-."),
    "none": dict(marker="x", ls=":"),
}  # overlapping curves stay visible
TITLES = {
    "proposed": "Proposed (Adam + ILC)",
    "adam": "Adam path optimisation [17]",
    "ilc": "Spatial ILC [14]",
    "none": "No learning (impedance only)",
}


def _iteration_samples(run, iteration: int):
    rec = run.recorder
    mask = (rec["controller.iteration"] == iteration) & (rec["controller.learning"] == 1.0)
    pos = np.column_stack([rec[c][mask] for c in run.position_columns])
    force = np.column_stack([rec[c][mask] for c in run.force_columns])
    return rec["time_s"][mask], pos, force


def fig4_paths(runs: dict, path, out: Path) -> Path:
    """Fig. 4: the actual path of each iteration, per method, against the desired path."""
    desired = path.dense(2001)
    height = 2.6 * len(runs) + 0.4
    fig = Figure(figsize=(7, height))
    axes = fig.subplots(len(runs), 1, sharex=True, squeeze=False)
    for ax, (name, run) in zip(axes[:, 0], runs.items()):
        n = len(run.records)
        colours = colormaps["viridis"](np.linspace(0, 0.9, max(n, 1)))
        for rec, colour in zip(run.records, colours):
            _, pos, _ = _iteration_samples(run, rec.summary.iteration)
            ax.plot(pos[:, 0], pos[:, 1], color=colour, lw=1, label=f"iteration {rec.summary.iteration}")
        ax.plot(desired[:, 0], desired[:, 1], "k--", lw=1.5, label="desired path")
        ax.set_title(TITLES.get(name, name))
        ax.set_ylabel("y (m)")
    axes[-1, 0].set_xlabel("x (m)")
    axes[0, 0].legend(fontsize=6, ncol=3, loc="upper right")
    fig.subplots_adjust(left=0.11, right=0.98, top=1 - 0.35 / height, bottom=0.5 / height, hspace=0.35)
    fig.savefig(out, dpi=120)
    return out


def fig5a_force_function(metrics: dict, out: Path, methods=("adam", "ilc", "proposed")) -> Path:
    """Fig. 5a: the force function eps_t (Eq. 6) per iteration."""
    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    for name in methods:
        rows = metrics[name]["iterations"]
        ax.plot(
            [r["iteration"] for r in rows],
            [r["force_function"] for r in rows],
            label=TITLES[name],
            **STYLES.get(name, {}),
        )
    ax.set_xlabel("iteration")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(r"force function $\varepsilon_t$ (N)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.13, right=0.97, top=0.95, bottom=0.15)
    fig.savefig(out, dpi=120)
    return out


def fig5b_force_iteration3(runs: dict, out: Path, methods=("adam", "ilc", "proposed"), iteration: int = 3) -> Path:
    """Fig. 5b: the interaction force |F_h| in the third iteration, along the path (x)."""
    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    for name in methods:
        _, pos, force = _iteration_samples(runs[name], iteration)
        if len(pos):
            ax.plot(pos[:, 0], np.linalg.norm(force, axis=1), label=TITLES[name])
    ax.set_xlabel("x (m)")
    ax.set_ylabel(f"|F_h| in iteration {iteration} (N)")
    if ax.get_lines():
        ax.legend()
    ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.13, right=0.97, top=0.95, bottom=0.15)
    fig.savefig(out, dpi=120)
    return out


def fig8_force_over_time(run, out: Path, label: str = "") -> Path:
    """Fig. 8: the measured interaction force |F_h| over time, iterations shaded, returns grey."""
    rec = run.recorder
    t = rec["time_s"]
    force = np.linalg.norm(np.column_stack([rec[c] for c in run.force_columns]), axis=1)
    learning = rec["controller.learning"] == 1.0
    fig = Figure(figsize=(8, 3.2))
    ax = fig.subplots()
    ax.plot(t, np.where(learning, np.nan, force), lw=0.6, color="0.75", label="return to P_0")
    ax.plot(t, np.where(learning, force, np.nan), lw=0.6, color="C0", label="iteration")
    for rec_it in run.records:
        ax.axvspan(rec_it.t_start_s, rec_it.t_end_s, color=f"C{rec_it.summary.iteration % 10}", alpha=0.08)
        ax.text(
            0.5 * (rec_it.t_start_s + rec_it.t_end_s),
            ax.get_ylim()[1] * 0.95 if len(force) else 1.0,
            f"{rec_it.summary.iteration}",
            ha="center",
            va="top",
            fontsize=8,
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("|F_h| measured (N)")
    ax.set_title(f"Interaction force {label}".strip())
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.15)
    fig.savefig(out, dpi=120)
    return out


def fig9_per_iteration(metrics_by_label: dict[str, list[dict]], out: Path) -> Path:
    """Fig. 9 a-c: mean path error, maximum force and force function per iteration, per run."""
    fig = Figure(figsize=(11, 3.2))
    axes = fig.subplots(1, 3)
    keys = (
        ("mean_path_error_m", "(a) mean path error (m)"),
        ("max_force_N", "(b) max interaction force (N)"),
        ("force_function", r"(c) force function $\varepsilon_t$ (N)"),
    )
    for ax, (key, title) in zip(axes, keys):
        for label, rows in metrics_by_label.items():
            ax.plot([r["iteration"] for r in rows], [r[key] for r in rows], "o-", label=label)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("iteration")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0].axhline(0.015, color="k", ls=":", lw=1)
    if len(metrics_by_label) > 1:
        axes[0].legend(fontsize=7)
    fig.subplots_adjust(left=0.06, right=0.99, top=0.9, bottom=0.16, wspace=0.3)
    fig.savefig(out, dpi=120)
    return out

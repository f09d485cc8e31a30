"""The paper's figures, recomputed: training curves (Fig. 4) and the testing bars (Fig. 5)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from safenav_recipes.atomic import atomic_path  # noqa: E402

from ..paper_numbers import E2E_TRAINING_SUCCESS, METHOD_NAMES  # noqa: E402
from .data import FolderResults  # noqa: E402


class _Palette(dict):
    """The paper's three methods keep their colours; any other method takes the next of tab10's."""

    def __missing__(self, method: str) -> str:
        free = [c for c in plt.get_cmap("tab10").colors if matplotlib.colors.to_hex(c) not in self.values()]
        self[method] = matplotlib.colors.to_hex(free[0])
        return self[method]


COLORS = _Palette({"e2e": "#d62728", "tol": "#1f77b4", "ft": "#2ca02c"})
WINDOW = 100  # episodes in the rolling rates of metrics.csv


def save_figure(fig, folder: Path, name: str) -> None:
    """PNG and PDF, atomically; the PDF without a creation date, so the same results give the same file."""
    for ext in ("png", "pdf"):
        with atomic_path(folder / f"{name}.{ext}") as tmp:
            fig.savefig(tmp, format=ext, dpi=150, bbox_inches="tight",
                        metadata={"CreationDate": None} if ext == "pdf" else None)
    plt.close(fig)


def _window_sizes(curve: dict[str, np.ndarray]) -> np.ndarray:
    """Episodes in each row's rolling window (the window restarts at each stage)."""
    start = np.zeros_like(curve["episodes"])
    for i in range(1, len(start)):
        start[i] = curve["episodes"][i - 1] if curve["stage"][i] != curve["stage"][i - 1] else start[i - 1]
    return np.minimum(WINDOW, curve["episodes"] - start)


def training_figure(res: FolderResults, stage_rooms: dict[str, list[str]]) -> None:
    """Rolling success per method: median over seeds, band = min..max, stage changes marked and named."""
    methods = res.methods
    n_seeds = len(res.profile["train_seeds"])
    windows = np.concatenate([_window_sizes(res.curves[run])[1:] for m in methods for run in res.runs(m)])
    if np.median(windows) >= WINDOW:
        ylabel = f"rolling success (last {WINDOW} episodes)"
    else:  # short runs: a stage ends before its window fills
        ylabel = f"rolling success (last {int(windows.min())}-{int(windows.max())} episodes)"
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    panels = [("(a) E2E", ["e2e"]), ("(b) ToL vs FT", ["tol", "ft"]), ("(c) E2E vs ToL", ["e2e", "tol"])]
    for ax, (title, ms) in zip(axes, panels, strict=True):
        marked = False
        for m in [m for m in ms if m in methods]:
            series = [res.curves[run] for run in res.runs(m)]
            n = min(len(c["step"]) for c in series)
            steps = series[0]["step"][:n] / 1e6
            ys = np.stack([c["rolling_success"][:n] for c in series])
            ax.plot(steps, np.nanmedian(ys, 0), color=COLORS[m], lw=1.2)
            ax.fill_between(steps, np.nanmin(ys, 0), np.nanmax(ys, 0), color=COLORS[m], alpha=0.2, lw=0)
            changes = np.flatnonzero(np.diff(series[0]["stage"][:n]) != 0)
            if len(changes) and not marked:  # one set of stage marks per panel (the curricula share them)
                marked = True
                edges = [0.0, *[steps[b] for b in changes], steps[-1]]
                for b in changes:
                    ax.axvline(steps[b], color="0.35", ls=":", lw=0.9)
                for room, a, b in zip(stage_rooms.get(m, []), edges, edges[1:], strict=False):
                    ax.text((a + b) / 2, 1.01, room, ha="center", va="bottom", fontsize=8, color="0.3",
                            transform=ax.get_xaxis_transform())
        if {"tol", "ft"} <= set(ms) and {"tol", "ft"} <= set(methods):
            ax.text(0.02, 0.03, "first stage: ToL and FT are the same run\n(no layer frozen yet), so FT hides ToL",
                    transform=ax.transAxes, fontsize=7, color="0.3", va="bottom")
        ax.axhline(E2E_TRAINING_SUCCESS, color="grey", lw=0.6, ls="--")
        ax.set_xlabel("environment steps (M)")
        ax.set_ylabel(ylabel)
        ax.set_ylim(0, 1)
        ax.set_title(title, pad=16)
    handles = [Line2D([], [], color=COLORS[m], lw=1.5, label=f"{METHOD_NAMES[m]}: median of {n_seeds} seeds")
               for m in methods]
    handles += [Patch(color="0.6", alpha=0.4, label="band: min..max over seeds"),
                Line2D([], [], color="grey", lw=0.8, ls="--",
                       label=f"{100 * E2E_TRAINING_SUCCESS:.0f} % (the paper's high success)"),
                Line2D([], [], color="0.35", lw=0.9, ls=":", label="stage change (next room)")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, -0.06))
    fig.tight_layout()
    save_figure(fig, res.out / "figures", "training")


def testing_figure(res: FolderResults) -> None:
    """Success, collision and path deviation per room (ordered by obstacle area) and method."""
    methods = res.methods
    order = sorted(res.rooms, key=lambda r: res.difficulty(r)["obstacle_area_m2"])
    n_seeds = len(res.profile["train_seeds"])
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    width = 0.8 / len(methods)
    x = np.arange(len(order))
    panels = [("success_rate", "success rate"), ("collision_rate", "collision rate"),
              ("deviation_mean", "path deviation\n(travelled / shortest)")]
    for ax, (key, label) in zip(axes, panels, strict=True):
        for i, m in enumerate(methods):
            vals = np.array([np.nanmean(res.per_seed(key, m, r)) for r in order])
            err = np.array([np.nanstd(res.per_seed(key, m, r)) for r in order])
            ax.bar(x + (i - (len(methods) - 1) / 2) * width, vals, width, yerr=err, color=COLORS[m],
                   label=METHOD_NAMES[m], capsize=2, error_kw={"lw": 0.8})
        ax.set_ylabel(label)
        ax.grid(axis="y", lw=0.3, alpha=0.5)
    axes[1].set_ylim(bottom=0)
    axes[2].set_ylim(bottom=1.0)  # a deviation is at least 1
    d = {r: res.difficulty(r) for r in order}
    axes[-1].set_xticks(x, [f"{r}\n{d[r]['obstacle_area_m2']:.0f} m²\ngap {d[r]['min_cluster_gap_m']:.2f} m"
                            for r in order], fontsize=8)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(methods), bbox_to_anchor=(0.5, 1.0), frameon=False)
    episodes = res.profile["eval_episodes"] * len(res.profile["eval_seeds"])
    fig.text(0.01, -0.01, f"Bars: mean over {n_seeds} training seeds, each evaluated on {episodes} episodes per "
             f"room. Error bars: ±1 standard deviation over the training seeds.\nRooms ordered by the area their "
             "obstacles cover; gap = the smallest distance between two obstacles that do not touch.",
             fontsize=8, va="top")
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    save_figure(fig, res.out / "figures", "testing")

"""The paper's figures, recomputed: training curves (Fig. 4) and the testing bars (Fig. 5); and what the
robots did: where they crashed (crash maps) and the paths of a few fixed episodes (path figures).

Colours come from one palette over the conditions a folder holds (its trained methods, then the authors'
networks where it has them), so any set of methods gets distinct colours."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from safenav_recipes.atomic import atomic_path  # noqa: E402
from safenav_recipes.errors import InputError  # noqa: E402

from ..layout import REFERENCE_METHODS, ResultsDir  # noqa: E402
from ..paper_numbers import E2E_TRAINING_SUCCESS, METHOD_NAMES  # noqa: E402
from .data import FolderResults, read_eval_summary  # noqa: E402

if TYPE_CHECKING:
    from safenav.robots import RobotSpec
    from safenav.room import RoomSpec

WINDOW = 100  # episodes in the rolling rates of metrics.csv
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22")
"""Tableau's ten colours, handed out in the order of a folder's conditions."""
AUTHORS_HATCH = "///"
"""Bars of the authors' released networks are hatched."""


@dataclass(frozen=True)
class Condition:
    """One thing a folder evaluated: a trained method (its runs, one per training seed) or an authors' network."""

    key: str
    """The method ("tol") or the authors' network ("authors-tol")."""
    label: str
    """How figures name it."""
    runs: tuple[str, ...]
    """Its evaluation folders under eval/."""
    authors: bool
    color: str


def method_name(method: str) -> str:
    return METHOD_NAMES.get(method, method.upper())


def conditions(res: FolderResults) -> list[Condition]:
    """The folder's trained methods, then the authors' networks it evaluated, each with its palette colour."""
    found = [(m, method_name(m), tuple(res.runs(m)), False) for m in res.methods]
    found += [(f"authors-{m}", f"{method_name(m)} (authors')", (f"authors-{m}",), True) for m in REFERENCE_METHODS
              if ResultsDir(res.out).eval_summary(f"authors-{m}").is_file()]
    return [Condition(k, label, runs, authors, PALETTE[i % len(PALETTE)])
            for i, (k, label, runs, authors) in enumerate(found)]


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
    colors = {c.key: c.color for c in conditions(res)}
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
            ax.plot(steps, np.nanmedian(ys, 0), color=colors[m], lw=1.2)
            ax.fill_between(steps, np.nanmin(ys, 0), np.nanmax(ys, 0), color=colors[m], alpha=0.2, lw=0)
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
    handles = [Line2D([], [], color=colors[m], lw=1.5, label=f"{method_name(m)}: median of {n_seeds} seeds")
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
    """Success, collision and path deviation per room (ordered by obstacle area) and condition: trained methods
    as the mean over their training seeds (± 1 sd), the authors' networks (hatched) as their one network."""
    conds = conditions(res)
    order = sorted(res.rooms, key=lambda r: res.difficulty(r)["obstacle_area_m2"])
    n_seeds = len(res.profile["train_seeds"])
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    width = 0.8 / len(conds)
    x = np.arange(len(order))
    panels = [("success_rate", "success rate"), ("collision_rate", "collision rate"),
              ("deviation_mean", "path deviation\n(travelled / shortest)")]
    summaries = {run: read_eval_summary(res.out, run) for c in conds for run in c.runs}
    for ax, (key, label) in zip(axes, panels, strict=True):
        for i, c in enumerate(conds):
            per_run = np.array([[_number(summaries[run][r][key]) for run in c.runs] for r in order])
            vals = np.nanmean(per_run, axis=1)
            err = np.nanstd(per_run, axis=1) if len(c.runs) > 1 else None
            ax.bar(x + (i - (len(conds) - 1) / 2) * width, vals, width, yerr=err, color=c.color, label=c.label,
                   capsize=2, error_kw={"lw": 0.8}, hatch=AUTHORS_HATCH if c.authors else None,
                   edgecolor="white" if c.authors else None, lw=0)
        ax.set_ylabel(label)
        ax.grid(axis="y", lw=0.3, alpha=0.5)
    axes[1].set_ylim(bottom=0)
    axes[2].set_ylim(bottom=1.0)  # a deviation is at least 1
    d = {r: res.difficulty(r) for r in order}
    axes[-1].set_xticks(x, [f"{r}\n{d[r]['obstacle_area_m2']:.0f} m²\ngap {d[r]['min_cluster_gap_m']:.2f} m"
                            for r in order], fontsize=8)
    axes[-1].set_xlabel("test room (obstacle area; smallest gap between groups of obstacles)", fontsize=9)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=min(len(conds), 6), bbox_to_anchor=(0.5, 1.0),
               frameon=False, fontsize=9)
    episodes = res.profile["eval_episodes"] * len(res.profile["eval_seeds"])
    note = (f"Bars: mean over {n_seeds} training seeds, each evaluated on {episodes} episodes per room. Error bars: "
            "±1 standard deviation over the training seeds.")
    if any(c.authors for c in conds):
        note += (f"\nHatched: the authors' released networks, one network each, on the same {episodes} episodes per "
                 "room (no error bar: one network).")
    note += ("\nRooms ordered by the area their obstacles cover; gap = the smallest distance between two obstacles "
             "that do not touch.")
    fig.text(0.01, -0.01, note, fontsize=8, va="top")
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    save_figure(fig, res.out / "figures", "testing")


def _number(v: Any) -> float:
    return np.nan if v is None else float(v)


# -- what the robots did: crash maps and paths -------------------------------------------------------------

CRASH_FILE = "crashes-{room}"
PATHS_FILE = "paths-{room}"
PATHS_DATA = "paths.json"
"""figures/paths.json: the traced episodes the path figures draw (a few per room and condition)."""
PATH_EPISODES = 4
"""Episodes per room in a path figure."""
_EPISODE_COLORS = ("#1f77b4", "#e6550d", "#31a354", "#756bb1", "#636363", "#bcbd22")
_OUTCOME_MARKERS = {"success": ("*", 110), "collision": ("X", 70), "timeout": ("o", 40)}


def _panels(n: int, width: float = 3.6, height: float = 3.75):
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows + 1.4), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def _space(fig, legend: bool) -> None:
    """Fixed margins in inches (tight_layout lets a lower row's two-line titles run into the row above): the
    figure title on top, each panel's title and tick labels, the legend below."""
    h, w = fig.get_figheight(), fig.get_figwidth()
    fig.subplots_adjust(left=0.55 / w, right=1 - 0.1 / w, top=1 - 0.85 / h, bottom=(1.05 if legend else 0.5) / h,
                        hspace=0.32, wspace=0.12)


def _room_axes(ax, room, title: str) -> None:
    from safenav.render import draw_room_axes

    draw_room_axes(ax, room, muted=True)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.label_outer()  # one axis label per row and column: inner ones would run into the next panel's title


def crash_points(res: FolderResults, cond: Condition, room: str) -> tuple[np.ndarray, int, int] | None:
    """Where the collision episodes of `cond` in `room` ended (N, 2), the episodes and the collisions; None when
    an evaluation of it has no final poses."""
    import pyarrow.parquet as pq

    points, episodes, collisions = [], 0, 0
    for run in cond.runs:
        path = ResultsDir(res.out).episodes(run)
        if not path.is_file() or "final_x" not in pq.read_schema(path).names:
            return None
        t = pq.read_table(path, columns=["room", "outcome", "final_x", "final_y"]).to_pydict()
        for r, o, x, y in zip(t["room"], t["outcome"], t["final_x"], t["final_y"], strict=True):
            if r == room:
                episodes += 1
                if o == "collision":
                    collisions += 1
                    points.append((x, y))
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    return pts[np.isfinite(pts).all(axis=1)], episodes, collisions


def crash_maps(res: FolderResults) -> list[dict[str, Any]] | None:
    """One figure per room: the room and, per condition, a dot where each of its collision episodes ended.
    None when the folder's evaluations hold no final poses (older files: `artifact evaluate --final-poses-for`)."""
    conds = conditions(res)
    made = []
    for room in res.rooms:
        data = [crash_points(res, c, room) for c in conds]
        if any(d is None for d in data):
            return None
        fig, axes = _panels(len(conds))
        spec = res.room_spec(room)
        for ax, c, (pts, n, k) in zip(axes, conds, data, strict=True):
            _room_axes(ax, spec, f"{c.label}: {k} collisions\nin {n:,} episodes")
            ax.scatter(pts[:, 0], pts[:, 1], s=9, color=c.color, alpha=0.6, lw=0, zorder=3)
        fig.suptitle(f"{room}: where the collision episodes ended (one dot each)", fontsize=10)
        _space(fig, legend=False)
        save_figure(fig, res.out / "figures", CRASH_FILE.format(room=room))
        made.append({"room": room, "file": f"figures/{CRASH_FILE.format(room=room)}.png",
                     "collisions": {c.label: k for c, (_, _, k) in zip(conds, data, strict=True)},
                     "episodes": {c.label: n for c, (_, n, _) in zip(conds, data, strict=True)},
                     "without_pose": sum(k - len(p) for p, _, k in data)})
    return made


def path_episodes(room: str | RoomSpec, seed: int, available: int, k: int = PATH_EPISODES,
                  robot: RobotSpec | None = None) -> list[int]:
    """The first k episodes of `seed` (by index) whose goal is not in plain sight of the start: the shortest path
    is at least 5 % longer than the straight line, so the paths show how a method goes round obstacles.
    `robot`: whose spawns and clearance (None: the presets' robot)."""
    import math

    from safenav.room import get_room
    from safenav.shortest_path import ShortestPaths
    from safenav_recipes.evaluation.seeding import episode_spawn

    spec = get_room(room) if isinstance(room, str) else room
    sp = ShortestPaths(spec, None if robot is None else robot.clearance)
    out = []
    for e in range(available):
        s = episode_spawn(spec, seed, e, robot)
        if sp.length(s.robot[:2], s.goal) > 1.05 * math.dist(s.robot[:2], s.goal):
            out.append(e)
            if len(out) == k:
                break
    return out


def _traced_paths(res: FolderResults, conds: list[Condition]) -> dict[str, Any]:
    """figures/paths.json, with what it lacks traced now: per condition (its first run) and room, the fixed
    episodes' poses and outcomes, replayed exactly as their evaluation ran them."""
    from safenav_recipes.atomic import write_json
    from safenav_recipes.evaluation.replay import read_settings, replay

    path = res.out / "figures" / PATHS_DATA
    data = json.loads(path.read_text()) if path.is_file() else {}
    seed = res.profile["eval_seeds"][0]
    changed = False
    for c in conds:
        run = c.runs[0]
        settings = None  # read (its checkpoints found) only when something must be traced
        sha = json.loads(ResultsDir(res.out).eval_summary(run).read_text())["checkpoints"][0]["sha256"]
        entry = data.get(run)
        if entry is None or entry.get("sha256") != sha:
            entry = data[run] = {"sha256": sha, "rooms": {}}
        for room in res.rooms:
            eps = path_episodes(res.room_spec(room), seed, res.profile["eval_episodes"], robot=res.robot)
            if entry["rooms"].get(room, {}).get("episodes") == eps:
                continue
            try:
                settings = settings or read_settings(ResultsDir(res.out).eval_dir(run), study=res.out)
            except InputError:  # its checkpoint is not in this folder: the path figures leave the condition out
                data.pop(run, None)
                break
            got = replay(list(settings.paths), settings.config, room, [(0, seed, e) for e in eps])
            entry["rooms"][room] = {"seed": seed, "episodes": eps, "traces": [
                {"episode": e, "outcome": got[(0, seed, e)].row["outcome"], "steps": got[(0, seed, e)].row["steps"],
                 "xy": np.round(np.asarray(got[(0, seed, e)].trace.poses)[:, :2], 3).tolist()} for e in eps]}
            changed = True
    if changed:
        write_json(path, data)
    return data


def path_figures(res: FolderResults) -> list[dict[str, Any]]:
    """One figure per room: the same few episodes (start, goal, path, outcome) for every condition side by side."""
    from safenav_recipes.evaluation.seeding import episode_spawn

    data = _traced_paths(res, conditions(res))
    conds = [c for c in conditions(res) if set(res.rooms) <= set(data.get(c.runs[0], {}).get("rooms", {}))]
    made = []
    for room in res.rooms if conds else []:
        spec = res.room_spec(room)
        fig, axes = _panels(len(conds))
        first = data[conds[0].runs[0]]["rooms"][room]
        seed, eps = first["seed"], first["episodes"]
        for ax, c in zip(axes, conds, strict=True):
            traces = data[c.runs[0]]["rooms"][room]["traces"]
            outcomes = [t["outcome"] for t in traces]
            run_label = c.label if c.authors else f"{c.label} (training seed {res.profile['train_seeds'][0]})"
            _room_axes(ax, spec, f"{run_label}\n" + ", ".join(f"{o[0].upper()}" for o in outcomes))
            for i, t in enumerate(traces):
                col = _EPISODE_COLORS[i % len(_EPISODE_COLORS)]
                xy = np.asarray(t["xy"])
                spawn = episode_spawn(spec, seed, t["episode"], res.robot)
                gx, gy = spawn.goal
                ax.add_patch(plt.Rectangle((gx - 0.5, gy - 0.5), 1.0, 1.0, color=col, zorder=4))
                ax.plot(xy[:, 0], xy[:, 1], color=col, lw=1.1, zorder=5)
                ax.scatter(*xy[0], s=30, facecolor="white", edgecolor=col, lw=1.4, zorder=6)
                marker, size = _OUTCOME_MARKERS.get(t["outcome"], ("o", 40))
                ax.scatter(*xy[-1], s=size, marker=marker, color=col, edgecolor="black", lw=0.6, zorder=7)
        handles = [Line2D([], [], color=_EPISODE_COLORS[i], lw=1.5, label=f"episode {e}") for i, e in enumerate(eps)]
        handles += [Line2D([], [], ls="", marker="o", markerfacecolor="white", markeredgecolor="0.2", label="start"),
                    Patch(color="0.4", label="goal tile")]
        handles += [Line2D([], [], ls="", marker=m, markersize=8 if m == "*" else 6, color="0.3", markeredgecolor="black",
                           label=f"end: {o}") for o, (m, _) in _OUTCOME_MARKERS.items()]
        fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8, frameon=False, bbox_to_anchor=(0.5, 0.005))
        fig.suptitle(f"{room}: the same {len(eps)} episodes (seed {seed}) for every method", fontsize=10)
        _space(fig, legend=True)
        save_figure(fig, res.out / "figures", PATHS_FILE.format(room=room))
        made.append({"room": room, "file": f"figures/{PATHS_FILE.format(room=room)}.png", "seed": seed,
                     "episodes": eps})
    return made


def behaviour_sections(res: FolderResults) -> list[str]:
    """Make the crash maps and path figures and return REPORT.md's sections showing them, with the videos the
    folder holds (videos/videos.json)."""
    conds = conditions(res)
    n_eval = res.profile["eval_episodes"] * len(res.profile["eval_seeds"])
    names = ", ".join(c.label for c in conds)
    lines = ["## Where the robots crash", ""]
    crashes = crash_maps(res)
    if crashes is None:
        lines += ["This folder's evaluation files were written before final poses were recorded, so it has no "
                  f"crash maps yet: `artifact evaluate --final-poses-for results/{res.out.name} --jobs 2` reruns "
                  "its evaluations with their own settings and adds them (docs/evaluation.md); then rerun the "
                  "report.", ""]
    else:
        seeds = len(res.profile["train_seeds"])
        for c in crashes:
            per = "; ".join(f"{k}: {v} of {c['episodes'][k]:,}" for k, v in c["collisions"].items())
            lines += [f"![crashes in {c['room']}]({c['file']})", "",
                      f"{c['room']}: the room from above (walls grey, boxes brown, spheres blue) and one dot where "
                      f"each collision episode ended, per condition ({names}), from every evaluation episode: "
                      f"{n_eval:,} episodes per network, a trained method's {seeds} training seeds pooled. "
                      f"Collisions: {per}."
                      + (f" {c['without_pose']} collision(s) have no final pose (their rerun went another way)."
                         if c["without_pose"] else ""), ""]
    lines += ["## Paths of fixed episodes", ""]
    for p in path_figures(res):
        lines += [f"![paths in {p['room']}]({p['file']})", "",
                  f"{p['room']}: the full paths of episodes {', '.join(map(str, p['episodes']))} of evaluation seed "
                  f"{p['seed']} (the first whose goal is not in plain sight of the start), the same start and goal "
                  f"for every condition, as their evaluation ran them ({len(p['episodes'])} episodes per panel; "
                  "trained methods: their first training seed's network). Circle: start; square: goal tile; end "
                  "marker: star = success, cross = collision, dot = timeout; the panel title lists the outcomes "
                  "(S, C, T).", ""]
    videos = res.out / "videos" / "videos.json"
    if videos.is_file():
        lines += ["## Episode videos", "", "One evaluation episode per condition, rendered from the environment's "
                  "rgb_array frames exactly as the evaluation ran it (room, robot, beams, goal, step counter, "
                  "outcome):", ""]
        for v in json.loads(videos.read_text()):
            lines += [f"- [{v['label']}]({v['file']}): {v['room']}, seed {v['seed']}, episode {v['episode']}, "
                      f"{v['outcome']} after {v['steps']} steps; made with `{v['command']}`"]
        lines.append("")
    return lines

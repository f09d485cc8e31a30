"""SUMMARY.md's crash maps: where E2E and ToL collide in the unseen rooms, for the authors' networks and for
networks trained here, side by side.

Table 1's claim is about how often each method collides; these maps show where. Each panel is one room,
one dot per collision episode at the pose where it ended, over every evaluation episode of that method in
that folder (all its training seeds). A condition shows only where its evaluation files hold final poses
(`artifact evaluate --final-poses-for` fills older ones).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..paper_numbers import method_name  # noqa: E402
from .data import FolderResults, read_stage_rooms  # noqa: E402
from .figures import Condition, _room_axes, conditions, crash_points, save_figure  # noqa: E402

SUMMARY_CRASH_FILE = "summary_crashes"
"""The figure's stem, beside SUMMARY.md."""
COMPARED = ("e2e", "tol")
"""The methods whose crashes are set side by side: Table 1's main claim."""


@dataclass(frozen=True)
class CrashRow:
    """One row of the figure: one method of one folder."""

    label: str
    res: FolderResults
    condition: Condition
    crashes: dict[str, tuple]
    """Per unseen room: crash_points' (final positions of the collisions, episodes, collisions)."""


def _rows(folder: Path, authors: bool) -> list[CrashRow] | None:
    """E2E and ToL of `folder` (its authors' networks, or its trained runs) when all their episodes have final
    poses in every unseen room, else None."""
    res = _folder(folder)
    if res is None:
        return None
    profile = res.profile
    by_key = {c.key: c for c in conditions(res)}
    keys = [f"authors-{m}" if authors else m for m in COMPARED]
    if not all(k in by_key for k in keys) or not res.unseen:
        return None
    rows = []
    for k in keys:
        cond = by_key[k]
        crashes = {room: crash_points(res, cond, room) for room in res.unseen}
        if any(c is None for c in crashes.values()):
            return None
        seeds = "" if authors else f", {len(res.profile['train_seeds'])} training seeds"
        rows.append(CrashRow(f"{cond.label}\n{profile['name']}{seeds}", res, cond, crashes))
    return rows


def pick_rows(folders: list[Path]) -> list[CrashRow]:
    """The authors' networks (the first folder that has them with final poses) and one trained condition: of the
    folders whose E2E and ToL runs have them, the one with the most training seeds (the first of those)."""
    reference = next((r for f in folders if (r := _rows(f, authors=True))), [])
    trained = [r for f in folders if (r := _rows(f, authors=False))]
    best = max(trained, key=lambda r: len(r[0].res.profile["train_seeds"]), default=[])
    return reference + best


def _profile_of(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())["profile"]


def _folder(folder: Path) -> FolderResults | None:
    """What the maps read of a folder (its profile, its stages' rooms, its evaluations); None when it lacks them."""
    try:
        profile = _profile_of(folder)
        return FolderResults(out=folder, profile=profile, curves={}, evals={}, verify={}, records=[], reference={},
                             stage_rooms=read_stage_rooms(folder, profile))
    except (OSError, ValueError, KeyError):
        return None


def crash_figure(root: Path, folders: list[Path]) -> dict | None:
    """Write root/summary_crashes.{png,pdf}; what it shows (rows, rooms, counts), or None when no folder has the
    final poses it needs."""
    rows = pick_rows(folders)
    if not rows:
        return None
    rooms = rows[0].res.unseen
    fig, axes = plt.subplots(len(rows), len(rooms), figsize=(2.45 * len(rooms), 2.75 * len(rows)), squeeze=False)
    shown = []
    for i, row in enumerate(rows):
        counts = {}
        for j, room in enumerate(rooms):
            pts, n, k = row.crashes.get(room) or crash_points(row.res, row.condition, room)
            ax = axes[i, j]
            _room_axes(ax, row.res.room_spec(room), f"{room}: {k} of {n:,}")
            ax.scatter(pts[:, 0], pts[:, 1], s=5, color=row.condition.color, alpha=0.55, lw=0, zorder=3)
            counts[room] = {"collisions": k, "episodes": n}
            if j == 0:
                ax.annotate(row.label, xy=(-0.42, 0.5), xycoords="axes fraction", rotation=90, ha="center",
                            va="center", fontsize=8.5)
        shown.append({"label": row.label.replace("\n", " "), "folder": row.res.out.name, "rooms": counts})
    fig.suptitle("Where E2E and ToL collide in the unseen rooms: one dot per collision episode, where it ended",
                 fontsize=10)
    fig.subplots_adjust(left=0.9 / fig.get_figwidth(), right=0.99, top=1 - 0.7 / fig.get_figheight(),
                        bottom=0.45 / fig.get_figheight(), hspace=0.3, wspace=0.1)
    save_figure(fig, root, SUMMARY_CRASH_FILE)
    return {"file": f"{SUMMARY_CRASH_FILE}.png", "rows": shown, "rooms": rooms}


def crash_section(root: Path, folders: list[Path]) -> list[str]:
    """SUMMARY.md's lines showing the figure (none when no folder has final poses)."""
    made = crash_figure(root, folders)
    if made is None:
        return []
    totals = [(r["label"], sum(v["collisions"] for v in r["rooms"].values()),
               sum(v["episodes"] for v in r["rooms"].values())) for r in made["rows"]]
    names = " and ".join(method_name(m) for m in COMPARED)
    return ["## Where the robots collide", "",
            f"![crash maps]({made['file']})", "",
            f"{names} side by side in the unseen rooms ({', '.join(made['rooms'])}): each dot is the pose where one collision "
            "episode ended, over every evaluation episode of that row (all training seeds of a trained method). "
            "Panel titles: collision episodes of all episodes. Totals: "
            + "; ".join(f"{label}: {k:,} of {n:,}" for label, k, n in totals) + ".", ""]

"""Top-down pictures of a room: walls, obstacles, goal tile, robot, its beams, a scale bar and the name;
the room alone on a matplotlib axes in metres (for figures); an episode's frames."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from .robots import RobotSpec, load_robot  # noqa: E402
from .room import RoomSpec  # noqa: E402


def draw_room(room: RoomSpec, pose=None, goal=None, beams=None, size_px: int = 480,
              path: str | None = None, label: str | None = None, max_range: float | None = None,
              robot: RobotSpec | None = None) -> np.ndarray:
    """Render `room` from above as an RGB uint8 array (size_px x size_px); save to `path` if given.

    pose: robot (x, y, yaw), drawn with `robot`'s footprint (default: the shipped presets' robot);
    goal: tile centre (x, y); beams: (angles in rad, distances in m),
    drawn from the robot, with a dot where a beam hits something (shorter than max_range, when
    given); label: text in the top-left corner (default: the room's name). A scale bar sits in
    the bottom-left corner.
    """
    fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
    ax = fig.add_axes([0, 0, 1, 1])
    ox = room.interior[0] / 2 + room.wall_thickness
    oy = room.interior[1] / 2 + room.wall_thickness
    ax.set_xlim(-ox, ox)
    ax.set_ylim(-oy, oy)
    ax.set_aspect("equal")
    ax.axis("off")
    draw_room_axes(ax, room)
    if goal is not None:
        gx, gy = room.goal_size
        ax.add_patch(plt.Rectangle((goal[0] - gx / 2, goal[1] - gy / 2), gx, gy, color="#2ca02c"))
    if pose is not None:
        x, y, yaw = pose
        if beams is not None:
            angles, dists = np.asarray(beams[0], float), np.asarray(beams[1], float)
            ex, ey = x + dists * np.cos(yaw + angles), y + dists * np.sin(yaw + angles)
            for bx, by in zip(ex, ey, strict=True):
                ax.plot([x, bx], [y, by], color="#d62728", lw=0.6, alpha=0.6)
            hit = dists < max_range if max_range is not None else np.ones(len(dists), bool)
            ax.scatter(ex[hit], ey[hit], s=4, color="#d62728", zorder=3)
        if robot is None:
            from .preset import DEFAULT_ROBOT

            robot = load_robot(DEFAULT_ROBOT)
        ax.add_patch(MplPolygon(np.asarray(robot.footprint(x, y, yaw).exterior.coords), color="#1f1f7a"))
        ax.plot([x, x + 0.8 * math.cos(yaw)], [y, y + 0.8 * math.sin(yaw)], color="white", lw=1.5)
    _scale_bar(ax, room)
    ax.text(-room.interior[0] / 2 + 0.02 * ox, room.interior[1] / 2 - 0.02 * oy, label or room.name,
            ha="left", va="top", fontsize=11, color="#222222", zorder=5,
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 2})
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
    if path is not None:
        fig.savefig(path, format="png")
    plt.close(fig)
    return image


ROOM_COLORS = {"floor": "#f4f1ea", "wall": "#555555", "box": "#8c6d4f", "sphere": "#5f7fa8"}
"""The colours every picture of a room uses."""


def draw_room_axes(ax, room: RoomSpec, muted: bool = False) -> None:
    """Floor, walls, boxes and spheres of `room` on a matplotlib axes in room coordinates (metres); `muted`
    draws the obstacles paler, for data drawn over them."""
    ox = room.interior[0] / 2 + room.wall_thickness
    oy = room.interior[1] / 2 + room.wall_thickness
    ax.add_patch(plt.Rectangle((-ox, -oy), 2 * ox, 2 * oy, color=ROOM_COLORS["floor"], zorder=0))
    style = {"alpha": 0.55, "lw": 0} if muted else {}
    for shape, color in [(w.footprint(), ROOM_COLORS["wall"]) for w in room.walls] + [
            (b.footprint(), ROOM_COLORS["box"]) for b in room.boxes] + [
            (s.footprint(), ROOM_COLORS["sphere"]) for s in room.spheres]:
        ax.add_patch(MplPolygon(np.asarray(shape.exterior.coords), closed=True, color=color, zorder=1, **style))
    ax.set_xlim(-ox, ox)
    ax.set_ylim(-oy, oy)
    ax.set_aspect("equal")


def episode_frame(room: RoomSpec, pose, goal, beams, max_range: float, step: int, max_steps: int,
                  outcome: str | None = None, title: str | None = None, size_px: int = 480) -> np.ndarray:
    """One frame of an episode as the environment's rgb_array render draws it (`draw_room`), its label
    naming the room (or `title`), the step counter and, on the last frame, the outcome."""
    label = f"{title or room.name}\nstep {step}/{max_steps}" + (f"   {outcome}" if outcome else "")
    return draw_room(room, pose=pose, goal=goal, beams=beams, size_px=size_px, label=label, max_range=max_range)


def _scale_bar(ax, room: RoomSpec) -> None:
    """A bar of a round length (1, 2 or 5 times a power of ten, about a fifth of the room's width)."""
    target = room.interior[0] / 5
    power = 10 ** math.floor(math.log10(target))
    length = max(m * power for m in (1, 2, 5) if m * power <= target)
    x0, y0 = -room.interior[0] / 2 + 0.04 * room.interior[0], -room.interior[1] / 2 + 0.04 * room.interior[1]
    tick = 0.012 * room.interior[1]
    box = {"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 2}
    ax.text(x0 + length / 2, y0 + 2 * tick, f"{length:g} m", ha="center", va="bottom", fontsize=9,
            color="#222222", zorder=6, bbox=box)
    ax.plot([x0, x0 + length], [y0, y0], color="#222222", lw=2.5, solid_capstyle="butt", zorder=6)
    for xt in (x0, x0 + length):
        ax.plot([xt, xt], [y0 - tick, y0 + tick], color="#222222", lw=1.5, zorder=6)

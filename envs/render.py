"""Top-down pictures of a room: walls, obstacles, goal tile, robot and its beams."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from .room import RoomSpec, robot_footprint  # noqa: E402


def draw_room(room: RoomSpec, pose=None, goal=None, beams=None, size_px: int = 480,
              path: str | None = None) -> np.ndarray:
    """Render `room` from above as an RGB uint8 array (size_px x size_px); save to `path` if given.

    pose: robot (x, y, yaw); goal: tile centre (x, y); beams: (angles in rad, distances in m).
    """
    fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
    ax = fig.add_axes([0, 0, 1, 1])
    ox = room.interior[0] / 2 + room.wall_thickness
    oy = room.interior[1] / 2 + room.wall_thickness
    ax.set_xlim(-ox, ox)
    ax.set_ylim(-oy, oy)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.add_patch(plt.Rectangle((-ox, -oy), 2 * ox, 2 * oy, color="#f4f1ea"))
    for shape, color in [(w.footprint(), "#555555") for w in room.walls] + [
        (b.footprint(), "#8c6d4f") for b in room.boxes] + [(s.footprint(), "#5f7fa8") for s in room.spheres]:
        ax.add_patch(MplPolygon(np.asarray(shape.exterior.coords), closed=True, color=color))
    if goal is not None:
        gx, gy = room.goal_size
        ax.add_patch(plt.Rectangle((goal[0] - gx / 2, goal[1] - gy / 2), gx, gy, color="#2ca02c"))
    if pose is not None:
        x, y, yaw = pose
        if beams is not None:
            for a, d in zip(*beams, strict=True):
                ax.plot([x, x + d * math.cos(yaw + a)], [y, y + d * math.sin(yaw + a)],
                        color="#d62728", lw=0.5, alpha=0.6)
        ax.add_patch(MplPolygon(np.asarray(robot_footprint(x, y, yaw).exterior.coords), color="#1f1f7a"))
        ax.plot([x, x + 0.8 * math.cos(yaw)], [y, y + 0.8 * math.sin(yaw)], color="white", lw=1.5)
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
    if path is not None:
        fig.savefig(path, format="png")
    plt.close(fig)
    return image

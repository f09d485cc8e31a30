"""The simulated lidar: a fast batched caster and the PhysX reference.

`LidarCaster` reads the collision shapes (boxes, spheres) of every room slot
out of the SAPIEN scene once, then casts all beams of all slots in one compiled
loop: the hot path of the environment. PhysX has no batched raycast, and one
Python call per ray costs about 2 us, so `physx_scan` (one `px.raycast` per
beam) is kept as the reference that the fast caster is tested against.

All beams are horizontal, at the lidar's mount height. A sphere is seen as the
circle where that plane cuts it, exactly as a PhysX ray at that height sees it.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import sapien
import sapien.physx as px

HIT_NONE, HIT_WALL, HIT_SPHERE = 0, 1, 2


class LidarCaster:
    """Casts horizontal beams against the boxes and spheres of N room slots at once."""

    def __init__(self, boxes: list[np.ndarray], circles: list[np.ndarray], max_range: float):
        """boxes[k]: (nb, 6) rows (cx, cy, cos yaw, sin yaw, half x, half y) of slot k, in the slot's
        frame; circles[k]: (nc, 3) rows (cx, cy, radius at mount height)."""
        self.n_slots = len(boxes)
        self.max_range = float(max_range)
        self._box_start = np.cumsum([0] + [len(b) for b in boxes]).astype(np.int64)
        self._circle_start = np.cumsum([0] + [len(c) for c in circles]).astype(np.int64)
        self._boxes = np.concatenate([np.asarray(b, np.float64).reshape(-1, 6) for b in boxes])
        self._circles = np.concatenate([np.asarray(c, np.float64).reshape(-1, 3) for c in circles])
        # Bounding-circle radius of each box, padded so that rounding never rejects a real hit.
        self._box_radius = np.hypot(self._boxes[:, 4], self._boxes[:, 5]) + 1e-6

    @classmethod
    def from_scene(
        cls, scene: sapien.Scene, slot_origins: np.ndarray, mount_height: float, max_range: float,
        slot_of_entity,
    ) -> LidarCaster:
        """Read every static box and sphere collider of `scene`, assigned to slots by
        `slot_of_entity(entity) -> int | None`, expressed in each slot's own frame."""
        boxes: list[list] = [[] for _ in slot_origins]
        circles: list[list] = [[] for _ in slot_origins]
        for entity in scene.entities:
            k = slot_of_entity(entity)
            if k is None:
                continue
            body = entity.find_component_by_type(px.PhysxRigidStaticComponent)
            if body is None:
                continue
            ox, oy = slot_origins[k][0], slot_origins[k][1]
            for shape in body.collision_shapes:
                pose = entity.pose * shape.local_pose
                p = pose.p
                if isinstance(shape, px.PhysxCollisionShapeBox):
                    hx, hy, hz = shape.half_size
                    if not (p[2] - hz <= mount_height <= p[2] + hz):
                        continue  # the beam plane passes above or below it
                    yaw = _yaw_of(pose)
                    boxes[k].append((p[0] - ox, p[1] - oy, math.cos(yaw), math.sin(yaw), hx, hy))
                elif isinstance(shape, px.PhysxCollisionShapeSphere):
                    dz = mount_height - p[2]
                    if abs(dz) < shape.radius:
                        circles[k].append((p[0] - ox, p[1] - oy, math.sqrt(shape.radius**2 - dz**2)))
                else:
                    raise TypeError(f"lidar cannot cast against collision shape {type(shape).__name__}")
        return cls([np.array(b) for b in boxes], [np.array(c) for c in circles], max_range)

    def cast(self, poses: np.ndarray, beam_angles: np.ndarray, slots: np.ndarray | None = None,
             directions: BeamDirections | None = None) -> tuple[np.ndarray, np.ndarray]:
        """poses: (M, 3) = (x, y, yaw) in the slot frame, one row per slot of `slots` (default: all
        slots in order); beam_angles: (B,) radians, robot frame. Returns distances (M, B)
        (max_range where nothing is hit) and hit kinds (M, B): HIT_NONE, HIT_WALL (a box) or
        HIT_SPHERE. `directions`: the beams' world directions kept from the last cast of each slot
        (for these `beam_angles`), reused where a slot's heading has not changed."""
        slots = np.arange(self.n_slots) if slots is None else np.asarray(slots, np.int64)
        if len(poses) != len(slots):
            raise ValueError(f"{len(poses)} poses for {len(slots)} slots")
        poses = np.ascontiguousarray(poses, np.float64)
        out_dist = np.empty((len(slots), len(beam_angles)), np.float64)
        out_kind = np.empty((len(slots), len(beam_angles)), np.int8)
        if directions is None:
            directions = BeamDirections(0, len(beam_angles))  # none kept: every row computes its own
        elif directions.dirs.shape[1:] != (len(beam_angles), 2) or len(directions.yaw_bits) < self.n_slots:
            raise ValueError(f"beam directions kept for {directions.dirs.shape[:2]} (slots, beams), "
                             f"this cast has {self.n_slots} slots and {len(beam_angles)} beams")
        _cast(poses, poses.view(np.int64), np.ascontiguousarray(beam_angles, np.float64), slots,
              self._boxes, self._box_radius, self._box_start, self._circles, self._circle_start, self.max_range,
              directions.dirs, directions.yaw_bits, out_dist, out_kind)
        return out_dist, out_kind


class BeamDirections:
    """Per slot, the world directions (cos, sin) of its beams at the heading it was last cast at.

    A robot that drives without turning keeps its heading to the bit, and the same heading gives the
    same directions: reusing them skips two transcendental calls per beam, the lidar's largest cost.
    """

    def __init__(self, n_slots: int, n_beams: int) -> None:
        self.dirs = np.zeros((n_slots, n_beams, 2))
        # The heading's float64 bits; a NaN pattern that no heading takes marks a slot with none kept.
        self.yaw_bits = np.full(n_slots, _NO_HEADING, np.int64)


_NO_HEADING = np.int64(-1)
"""Bits of a NaN (all ones): a NaN heading is never kept or reused, so no heading matches it."""


def _yaw_of(pose: sapien.Pose) -> float:
    w, x, y, z = pose.q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@numba.njit(cache=True, fastmath=False, inline="always")
def _slab(o, u, h, t0, t1):
    """Clip [t0, t1] to where o + t u lies in [-h, h] (one axis of a box); t0 > t1 when it never does."""
    if abs(u) < 1e-12:
        return (t0, t1) if abs(o) <= h else (1.0, 0.0)
    ta, tb = (-h - o) / u, (h - o) / u
    if ta > tb:
        ta, tb = tb, ta
    return max(t0, ta), min(t1, tb)


@numba.njit(cache=True, fastmath=False)
def _cast(poses, pose_bits, angles, slots, boxes, box_radius, box_start, circles, circle_start, max_range,
          kept_dirs, kept_yaw_bits, out_dist, out_kind):
    n, nb = poses.shape[0], angles.shape[0]
    dxs, dys = np.empty(nb), np.empty(nb)
    keep = kept_yaw_bits.shape[0] > 0
    for row in range(n):
        k = slots[row]
        px_, py_, yaw = poses[row, 0], poses[row, 1], poses[row, 2]
        if keep and kept_yaw_bits[k] == pose_bits[row, 2] and yaw == yaw:  # the same heading, bit for bit
            for j in range(nb):
                dxs[j], dys[j] = kept_dirs[k, j, 0], kept_dirs[k, j, 1]
        else:
            for j in range(nb):
                a = yaw + angles[j]
                dxs[j], dys[j] = math.cos(a), math.sin(a)
            if keep and yaw == yaw:  # not NaN
                kept_yaw_bits[k] = pose_bits[row, 2]
                for j in range(nb):
                    kept_dirs[k, j, 0], kept_dirs[k, j, 1] = dxs[j], dys[j]
        for j in range(nb):
            out_dist[row, j] = max_range
            out_kind[row, j] = 0
        # Obstacles outside, beams inside: each box's frame change is done once per pose. Every beam
        # still meets the boxes, then the circles, in the same order, so the nearest hit is the same.
        for i in range(box_start[k], box_start[k + 1]):
            c, s, hx, hy = boxes[i, 2], boxes[i, 3], boxes[i, 4], boxes[i, 5]
            rx, ry = px_ - boxes[i, 0], py_ - boxes[i, 1]
            ox, oy = c * rx + s * ry, -s * rx + c * ry
            reach = box_radius[i]
            for j in range(nb):
                dx, dy = dxs[j], dys[j]
                best = out_dist[row, j]
                # Cheap rejection by the box's bounding circle (radius padded by 1e-6 m, so only beams
                # the slab test would also reject are skipped): passes too wide, behind, or beyond best.
                along = -(rx * dx + ry * dy)
                if abs(ry * dx - rx * dy) > reach or along < -reach or along - reach > best:
                    continue
                # Ray in the box's frame, then the slab test on each axis.
                ux, uy = c * dx + s * dy, -s * dx + c * dy
                t0, t1 = _slab(ox, ux, hx, 0.0, best)
                if t0 > t1:
                    continue
                t0, t1 = _slab(oy, uy, hy, t0, t1)
                if t0 > t1:
                    continue
                if t0 < best:
                    out_dist[row, j] = t0
                    out_kind[row, j] = 1
        for i in range(circle_start[k], circle_start[k + 1]):
            rx, ry = px_ - circles[i, 0], py_ - circles[i, 1]
            r = circles[i, 2]
            cq = rx * rx + ry * ry - r * r
            for j in range(nb):
                dx, dy = dxs[j], dys[j]
                bq = rx * dx + ry * dy
                if cq <= 0.0:
                    t = 0.0  # the beam starts inside the circle
                else:
                    disc = bq * bq - cq
                    if disc < 0.0 or bq > 0.0:
                        continue  # misses, or the circle lies behind the beam
                    t = -bq - math.sqrt(disc)
                if t < out_dist[row, j]:
                    out_dist[row, j] = t
                    out_kind[row, j] = 2


def physx_scan(system: px.PhysxCpuSystem, origin: np.ndarray, yaw: float, beam_angles: np.ndarray,
               max_range: float, is_sphere=None) -> tuple[np.ndarray, np.ndarray]:
    """The reference: one PhysX raycast per beam from `origin` (world frame, at mount height).
    `is_sphere(component) -> bool` classifies hits for the hit-kind output."""
    dist = np.full(len(beam_angles), max_range)
    kind = np.zeros(len(beam_angles), np.int8)
    o = np.asarray(origin, np.float32)
    for j, a in enumerate(beam_angles):
        d = np.array([math.cos(yaw + a), math.sin(yaw + a), 0.0], np.float32)
        hit = system.raycast(o, d, max_range)
        if hit is not None:
            dist[j] = hit.distance
            kind[j] = HIT_SPHERE if (is_sphere is not None and is_sphere(hit.component)) else HIT_WALL
    return dist, kind

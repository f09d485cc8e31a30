"""`NavWorld`: N rooms stepped together; the dynamics, sensing and reward of the task.

This is the one implementation of the task; the Gymnasium env (N = 1) and the
batched TorchRL env are thin views of it. Everything is numpy, one row per slot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .lidar import HIT_NONE, HIT_WALL, LidarCaster, physx_scan
from .preset import Preset
from .room import ROBOT_LENGTH, ROBOT_WIDTH, RoomSpec
from .scene import LIDAR_HEIGHT, RoomScene
from .shortest_path import ShortestPaths
from .spawn import Spawn, draw_spawn

OUTCOME_NONE, OUTCOME_SUCCESS, OUTCOME_COLLISION, OUTCOME_TIMEOUT = 0, 1, 2, 3
STATE_ARRAYS = ("pose", "goal", "start", "steps", "path_length", "shortest_path", "goal_distance", "outcome",
                "needs_reset", "parked", "obs")
"""The per-slot arrays of `NavWorld.state_dict()`: every array that changes during an episode."""


@dataclass
class StepResult:
    """What one step of all slots returns (row k = slot k)."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray


class NavWorld:
    """N room slots with a robot each; step them with one discrete action per slot."""

    def __init__(self, rooms: list[RoomSpec], preset: Preset, lidar: str = "fast",
                 shortest_paths: bool = True):
        if lidar not in ("fast", "physx"):
            raise ValueError(f"lidar must be 'fast' or 'physx', got {lidar!r}")
        self.rooms = list(rooms)
        self.n = len(self.rooms)
        self.preset = preset
        self.lidar = lidar
        self.scene = RoomScene(self.rooms, preset.control_period / preset.physics_substeps,
                               beam_range=preset.sensor.max_range)
        sensor = preset.sensor
        self.beam_angles = np.radians(np.asarray(sensor.beam_angles_deg, np.float64))
        self.caster = LidarCaster.from_scene(
            self.scene.scene, np.array([s.origin for s in self.scene.slots]), LIDAR_HEIGHT,
            sensor.max_range, self.scene.slot_of_entity,
        )
        # Body-frame velocity (forward, left, yaw rate) of each action.
        self._twist = np.array([[a.forward, a.left, a.turn] for a in preset.actions], np.float64)
        self._goal_half = np.array([r.goal_size for r in self.rooms]) / 2
        # One path graph per distinct room, not per slot.
        self._paths = {r.name: ShortestPaths(r) for r in {r.name: r for r in self.rooms}.values()} \
            if shortest_paths else None

        n = self.n
        self.pose = np.zeros((n, 3))  # x, y, yaw in the slot frame
        self.goal = np.zeros((n, 2))
        self.start = np.zeros((n, 3))
        self.steps = np.zeros(n, np.int64)
        self.path_length = np.zeros(n)
        self.shortest_path = np.full(n, np.nan)
        self.goal_distance = np.zeros(n)
        self.outcome = np.zeros(n, np.int8)
        self.needs_reset = np.ones(n, bool)
        self.parked = np.zeros(n, bool)  # slots left out of stepping until their next reset (see park)
        self.obs = np.zeros((n, sensor.obs_size), np.float32)  # the latest observation of every slot

    # -- episodes -------------------------------------------------------------

    def reset_slots(self, slots: np.ndarray, rngs: list[np.random.Generator] | None = None,
                    spawns: list[Spawn] | None = None) -> None:
        """Start a new episode in each of `slots`, from `spawns` or drawn with `rngs`."""
        for i, k in enumerate(np.asarray(slots, np.int64)):
            spawn = spawns[i] if spawns is not None else draw_spawn(self.rooms[k], rngs[i])
            x, y, yaw = spawn.robot
            slot = self.scene.slots[k]
            slot.robot.set_qpos(np.array([x, y, yaw], np.float32))
            slot.robot.set_qvel(np.zeros(3, np.float32))
            for j in slot.joints:
                j.set_drive_velocity_target(0.0)
            qpos = slot.robot.get_qpos()  # float32 round trip: the pose PhysX really holds
            self.pose[k] = qpos
            self.start[k] = qpos
            self.goal[k] = spawn.goal
            self.steps[k] = 0
            self.path_length[k] = 0.0
            self.outcome[k] = OUTCOME_NONE
            self.needs_reset[k] = False
            self.parked[k] = False
            if self._paths is not None:
                self.shortest_path[k] = self._paths[self.rooms[k].name].length(qpos[:2], spawn.goal)
        self.goal_distance = np.hypot(*(self.goal - self.pose[:, :2]).T)

    def park(self, slots: np.ndarray) -> None:
        """Stop the robots of `slots` (whose episodes have ended) and leave them out of stepping and
        sensing until their next reset.

        For batches that run out of work (an evaluation's last episodes): a parked robot stands still,
        so PhysX lets it rest, and it is neither moved, read back nor scanned. A robot in free motion
        moves the same bit for bit whatever the other slots do (tested); PhysX batches the contact
        constraints of different slots together, though, so a robot grazing an obstacle can end up
        ~1e-4 m elsewhere when other slots are parked instead of driving (docs/evaluation.md).
        """
        slots = np.asarray(slots, np.int64)
        if (~self.needs_reset[slots]).any():
            bad = slots[~self.needs_reset[slots]].tolist()
            raise RuntimeError(f"park() on slot(s) {bad} whose episode is still running")
        for k in slots:
            slot = self.scene.slots[k]
            for j in slot.joints:
                j.set_drive_velocity_target(0.0)
            slot.robot.set_qvel(np.zeros(3, np.float32))
        self.parked[slots] = True
        self.outcome[slots] = OUTCOME_NONE

    # -- state ----------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything that decides the world's future, as CPU tensors (one row per slot).

        The per-slot arrays (`STATE_ARRAYS`, same dtypes) and each robot's joint state as PhysX
        holds it (float32): "qpos", "qvel" and "drive" (joint velocity targets), all (N, 3).
        PhysX also integrates link poses and velocities step by step; they drift from what the
        joint state gives by rounding (~1e-7), and neither this state nor PhysX's packed state
        (`PhysxCpuSystem.pack()`: root pose and velocity, qpos, qvel, drive targets) holds them, nor
        can they be set: `load_state_dict` rebuilds them from the joint state, so a world loaded
        from this state continues like the saved one up to that drift. Exact continuation replays
        the actions since the world's first reset instead (`ResumableEnv` in the recipes).
        """
        import torch  # here only: the Gymnasium view of the world needs no torch

        joints = [(s.robot.get_qpos(), s.robot.get_qvel(),
                   [np.ravel(j.get_drive_velocity_target())[0] for j in s.joints]) for s in self.scene.slots]
        state = {k: torch.from_numpy(np.array(getattr(self, k))) for k in STATE_ARRAYS}
        for i, key in enumerate(("qpos", "qvel", "drive")):
            state[key] = torch.from_numpy(np.array([j[i] for j in joints], np.float32).reshape(self.n, -1))
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Put back a `state_dict()` (tensors or arrays); the slots' rooms must be the same."""
        want = {k: getattr(self, k) for k in STATE_ARRAYS}
        want.update({k: np.zeros((self.n, len(self.scene.slots[0].joints)), np.float32)
                     for k in ("qpos", "qvel", "drive")})
        missing = sorted(set(want) - set(state))
        if missing:
            raise ValueError(f"world state lacks {missing}")
        arrays = {}
        for k, ref in want.items():
            v = state[k]
            v = np.array(v.numpy() if hasattr(v, "numpy") else v, dtype=ref.dtype)
            if v.shape != ref.shape:
                raise ValueError(f"world state {k!r} has shape {v.shape}, this world needs {ref.shape}")
            arrays[k] = v
        for k in STATE_ARRAYS:
            setattr(self, k, arrays[k])
        for k, slot in enumerate(self.scene.slots):
            slot.robot.set_qpos(arrays["qpos"][k])
            slot.robot.set_qvel(arrays["qvel"][k])
            for j, t in zip(slot.joints, arrays["drive"][k].tolist(), strict=True):
                j.set_drive_velocity_target(t)

    def step(self, actions: np.ndarray) -> StepResult:
        """Apply one action per slot for one control period (parked slots: any action, ignored)."""
        actions = np.asarray(actions)
        if actions.shape != (self.n,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"actions must be {self.n} integers, got shape {actions.shape} dtype {actions.dtype}")
        if actions.min(initial=0) < 0 or actions.max(initial=0) >= len(self._twist):
            raise ValueError(f"actions must lie in 0..{len(self._twist) - 1}, got {actions.tolist()}")
        live = ~self.parked
        if (self.needs_reset & live).any():
            bad = np.flatnonzero(self.needs_reset & live).tolist()
            raise RuntimeError(f"step() on slot(s) {bad} whose episode has ended: reset them first")
        live_slots = np.flatnonzero(live)
        moving = live_slots.tolist()

        twist = self._twist[actions]
        c, s = np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])
        # Python floats: one joint call per value, no numpy scalar boxing in this hot loop.
        vx = (c * twist[:, 0] - s * twist[:, 1]).tolist()
        vy = (s * twist[:, 0] + c * twist[:, 1]).tolist()
        wz = twist[:, 2].tolist()
        slots = self.scene.slots
        for k in moving:
            jx, jy, jyaw = slots[k].joints
            jx.set_drive_velocity_target(vx[k])
            jy.set_drive_velocity_target(vy[k])
            jyaw.set_drive_velocity_target(wz[k])
        for _ in range(self.preset.physics_substeps):
            self.scene.scene.step()

        old_xy = self.pose[:, :2].copy()
        for k in moving:
            self.pose[k] = slots[k].robot.get_qpos()
        self.steps += live
        self.path_length += np.hypot(*(self.pose[:, :2] - old_xy).T)

        collision = np.zeros(self.n, bool)
        for k, sphere in self.scene.contacts():
            if not sphere or self.preset.spheres_end_episode:
                collision[k] = True
        collision &= live  # a parked robot may still rest against the wall it hit
        success = _touches_goal(self.pose, self.goal, self._goal_half) & ~collision & live

        old_distance = self.goal_distance
        self.goal_distance = np.hypot(*(self.goal - self.pose[:, :2]).T)
        r = self.preset.reward
        if r.progress_unit == "metre":
            reward = r.progress_scale * (old_distance - self.goal_distance)
        else:  # the change of distance / scale, unclipped (the build's reward does not clip it either)
            reward = r.progress_scale * ((old_distance - self.goal_distance) / self.preset.sensor.goal_distance_scale)
        reward = np.where(success, r.reach, np.where(collision, r.crash, reward))  # parked: pose unchanged, 0
        terminated = success | collision
        truncated = ~terminated & (self.steps >= self.preset.max_steps) & live
        self.outcome = np.where(success, OUTCOME_SUCCESS, np.where(
            collision, OUTCOME_COLLISION, np.where(truncated, OUTCOME_TIMEOUT, OUTCOME_NONE))).astype(np.int8)
        self.needs_reset |= terminated | truncated
        return StepResult(self.observe(live_slots).copy(), reward.astype(np.float32), terminated, truncated)

    # -- sensing --------------------------------------------------------------

    def scan(self, slots: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Beam distances (M, B) in metres and hit kinds (M, B) of `slots` (default: all)."""
        slots = np.arange(self.n) if slots is None else np.asarray(slots, np.int64)
        if self.lidar == "fast":
            return self.caster.cast(self.pose[slots], self.beam_angles, slots)
        sensor = self.preset.sensor
        dist = np.empty((len(slots), sensor.n_beams))
        kind = np.empty((len(slots), sensor.n_beams), np.int8)
        for row, k in enumerate(slots):
            slot = self.scene.slots[k]
            origin = slot.origin + np.array([self.pose[k, 0], self.pose[k, 1], LIDAR_HEIGHT])
            dist[row], kind[row] = physx_scan(self.scene.system, origin, self.pose[k, 2], self.beam_angles,
                                              sensor.max_range, self.scene.is_sphere)
        return dist, kind

    def observe(self, slots: np.ndarray | None = None) -> np.ndarray:
        """Recompute the observation of `slots` (default: all); returns every slot's, float32 (N, obs_size)."""
        slots = np.arange(self.n) if slots is None else np.asarray(slots, np.int64)
        if len(slots):
            self.obs[slots] = self._observation(slots)
        return self.obs

    def _observation(self, slots: np.ndarray) -> np.ndarray:
        sensor = self.preset.sensor
        dist, kind = self.scan(slots)
        ranges = np.minimum(dist, sensor.max_range) / sensor.max_range
        m, nb = len(slots), sensor.n_beams
        obs = np.empty((m, sensor.obs_size), np.float32)
        if sensor.values_per_beam == 1:
            obs[:, :nb] = ranges
        else:
            block = obs[:, : 3 * nb].reshape(m, nb, 3)
            block[:, :, 0] = kind == HIT_WALL
            block[:, :, 1] = kind == HIT_NONE
            block[:, :, 2] = ranges
        delta = self.goal[slots] - self.pose[slots, :2]
        angle = np.degrees(_wrap(np.arctan2(delta[:, 1], delta[:, 0]) - self.pose[slots, 2]))
        distance = np.hypot(delta[:, 0], delta[:, 1])
        a = angle / 180.0
        obs[:, sensor.goal_angle_index] = (a + 1.0) / 2.0 if sensor.goal_angle_encoding == "unit" else a
        obs[:, sensor.goal_distance_index] = np.minimum(distance / sensor.goal_distance_scale, sensor.goal_distance_max)
        return obs


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _touches_goal(pose: np.ndarray, goal: np.ndarray, goal_half: np.ndarray) -> np.ndarray:
    """Separating-axis test: the robot's rotated collider rectangle against the axis-aligned tile."""
    d = goal - pose[:, :2]
    c, s = np.abs(np.cos(pose[:, 2])), np.abs(np.sin(pose[:, 2]))
    hl, hw = ROBOT_LENGTH / 2, ROBOT_WIDTH / 2
    gx, gy = goal_half[:, 0], goal_half[:, 1]
    # World axes: robot's extent along x and y.
    sep_x = np.abs(d[:, 0]) > hl * c + hw * s + gx
    sep_y = np.abs(d[:, 1]) > hl * s + hw * c + gy
    # Robot axes: tile's extent along the robot's heading and its left.
    cs, sn = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    du = np.abs(d[:, 0] * cs + d[:, 1] * sn)
    dv = np.abs(-d[:, 0] * sn + d[:, 1] * cs)
    sep_u = du > hl + gx * c + gy * s
    sep_v = dv > hw + gx * s + gy * c
    return ~(sep_x | sep_y | sep_u | sep_v)

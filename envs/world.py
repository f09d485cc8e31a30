"""`NavWorld`: N rooms stepped together; the dynamics, sensing and reward of the task.

This is the one implementation of the task; the Gymnasium env (N = 1) and the
batched TorchRL env are thin views of it. Everything is numpy, one row per slot.
"""

from __future__ import annotations

import operator
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from .lidar import HIT_NONE, HIT_WALL, BeamDirections, LidarCaster, physx_scan
from .preset import Preset
from .reward import step_reward
from .robots import RobotSpec
from .room import RoomSpec
from .scene import RoomScene
from .shortest_path import ShortestPaths
from .spawn import Spawn, spawn_rule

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
    cost: np.ndarray
    """float32: 1 where the robot touched anything during the step (a wall, a box, or a sphere, also where
    spheres end nothing), else 0: the per-step cost of safe RL."""


class NavWorld:
    """N room slots with a robot each; step them with one discrete action per slot.

    The robot is the preset's unless `robot` (a shipped robot's name, a robot folder or a `RobotSpec`)
    names another; then `preset` is that preset on that robot (its beams reach the robot's range).
    """

    def __init__(self, rooms: list[RoomSpec], preset: Preset, lidar: str = "fast",
                 shortest_paths: bool = True, robot: str | Path | RobotSpec | None = None):
        if lidar not in ("fast", "physx"):
            raise ValueError(f"lidar must be 'fast' or 'physx', got {lidar!r}")
        self.rooms = list(rooms)
        self.n = len(self.rooms)
        self.preset = preset if robot is None else preset.with_robot(robot)
        preset = self.preset
        self.robot: RobotSpec = preset.robot
        self.lidar = lidar
        self.scene = self._make_scene(self.rooms, preset.control_period / preset.physics_substeps,
                                      preset.sensor.max_range)
        sensor = preset.sensor
        self.beam_angles = np.radians(np.asarray(sensor.beam_angles_deg, np.float64))
        self.caster = LidarCaster.from_scene(
            self.scene.scene, np.array([s.origin for s in self.scene.slots]), self.robot.lidar_height,
            sensor.max_range, self.scene.slot_of_entity,
        )
        self._beam_dirs = BeamDirections(self.n, len(self.beam_angles))
        # Body-frame velocity (forward, left, yaw rate) of each action.
        self._twist = np.array([[a.forward, a.left, a.turn] for a in preset.actions], np.float64)
        self._goal_half = np.array([r.goal_size for r in self.rooms]) / 2
        self._half_length, self._half_width = self.robot.half_length, self.robot.half_width
        # Where this robot may start in each slot's room (made once per room and robot).
        self._spawn_rules = [spawn_rule(r, self.robot) for r in self.rooms]
        # One path graph per distinct room, not per slot.
        self._paths = {r.name: ShortestPaths(r, clearance=self.robot.clearance)
                       for r in {r.name: r for r in self.rooms}.values()} if shortest_paths else None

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
        self.cost = np.zeros(n, np.float32)  # the last step's cost (StepResult.cost); 0 after a reset
        self.parked = np.zeros(n, bool)  # slots left out of stepping until their next reset (see park)
        self.obs = np.zeros((n, sensor.obs_size), np.float32)  # the latest observation of every slot
        # The joint velocity targets PhysX holds (float32, as it stores them), so that a step sets only
        # those that change (see `_plan_drives`), and the step's buffers for them.
        self._drive = np.array([[np.ravel(j.get_drive_velocity_target())[0] for j in s.joints]
                                for s in self.scene.slots], np.float32).reshape(n, 3)
        self._target = np.zeros_like(self._drive)
        self._drive_bits, self._target_bits = self._drive.view(np.int32), self._target.view(np.int32)
        self._set_index = np.zeros(3 * n, np.int64)
        self._set_value = np.zeros(3 * n, np.float32)
        self._all_slots = np.arange(n)
        self._max_steps = int(preset.max_steps)

    def _make_scene(self, rooms: list[RoomSpec], timestep: float, beam_range: float) -> RoomScene:
        """The SAPIEN scene of the world's slots (a study of other physics builds its own here)."""
        return RoomScene(rooms, timestep, beam_range=beam_range, robot=self.robot)

    # -- episodes -------------------------------------------------------------

    def reset_slots(self, slots: np.ndarray, rngs: list[np.random.Generator] | None = None,
                    spawns: list[Spawn] | None = None) -> None:
        """Start a new episode in each of `slots`, from `spawns` or drawn with `rngs`."""
        for i, k in enumerate(np.asarray(slots, np.int64)):
            spawn = spawns[i] if spawns is not None else self._spawn_rules[k].draw(rngs[i])
            x, y, yaw = spawn.robot
            slot = self.scene.slots[k]
            slot.robot.set_qpos(np.array([x, y, yaw], np.float32))
            slot.robot.set_qvel(np.zeros(3, np.float32))
            for j in slot.joints:
                j.set_drive_velocity_target(0.0)
            self._drive[k] = 0.0
            qpos = slot.robot.get_qpos()  # float32 round trip: the pose PhysX really holds
            self.pose[k] = qpos
            self.start[k] = qpos
            self.goal[k] = spawn.goal
            self.steps[k] = 0
            self.path_length[k] = 0.0
            self.outcome[k] = OUTCOME_NONE
            self.needs_reset[k] = False
            self.cost[k] = 0.0
            self.parked[k] = False
            if self._paths is not None:
                self.shortest_path[k] = self._paths[self.rooms[k].name].length(qpos[:2], spawn.goal)
        self.goal_distance = np.hypot(*(self.goal - self.pose[:, :2]).T)

    def end_episodes(self, slots: np.ndarray) -> None:
        """End the running episodes of `slots` where something outside the world ends them (a vector env's
        step limit): they need a reset before they step again, and can be parked."""
        self.needs_reset[np.asarray(slots, np.int64)] = True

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
        self._drive[slots] = 0.0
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
        self._drive[:] = arrays["drive"]

    def step(self, actions: np.ndarray) -> StepResult:
        """Apply one action per slot for one control period (parked slots: any action, ignored)."""
        actions = np.asarray(actions)
        if actions.shape != (self.n,) or actions.dtype.kind not in "iu":
            raise ValueError(f"actions must be {self.n} integers, got shape {actions.shape} dtype {actions.dtype}")
        n_set = _plan_drives(actions, self._twist, np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2]), self.parked,
                             self.needs_reset, self._drive, self._drive_bits, self._target, self._target_bits,
                             self._set_index, self._set_value)
        if n_set == _BAD_ACTION:
            raise ValueError(f"actions must lie in 0..{len(self._twist) - 1}, got {actions.tolist()}")
        if n_set == _ENDED:
            bad = np.flatnonzero(self.needs_reset & ~self.parked).tolist()
            raise RuntimeError(f"step() on slot(s) {bad} whose episode has ended: reset them first")
        if n_set:
            setters = self.scene.drive_setters
            deque(map(operator.call, [setters[i] for i in self._set_index[:n_set].tolist()],
                      self._set_value[:n_set].tolist()), maxlen=0)
        for _ in range(self.preset.physics_substeps):
            self.scene.scene.step()

        old_xy = self.pose[:, :2].copy()
        if self.parked.any():
            live_slots = np.flatnonzero(~self.parked)
            self.pose[live_slots] = self.scene.joint_positions()[live_slots]
        else:
            live_slots = self._all_slots
            self.pose[:] = self.scene.joint_positions()
        step_length = np.hypot(*(self.pose[:, :2] - old_xy).T)

        collision = np.zeros(self.n, bool)
        contact = np.zeros(self.n, bool)
        for k, sphere in self.scene.contacts():
            contact[k] = True
            if not sphere or self.preset.spheres_end_episode:
                collision[k] = True
        self.cost = (contact & ~self.parked).astype(np.float32)

        old_distance = self.goal_distance
        self.goal_distance = np.hypot(*(self.goal - self.pose[:, :2]).T)
        terminated, truncated = np.empty(self.n, bool), np.empty(self.n, bool)
        _settle(self.pose, self.goal, self._goal_half, np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2]),
                self._half_length, self._half_width, collision, self.parked, step_length, self._max_steps,
                self.steps, self.path_length, self.outcome, self.needs_reset, terminated, truncated)
        reward = step_reward(self.preset, self.outcome == OUTCOME_SUCCESS, self.outcome == OUTCOME_COLLISION,
                             old_distance, self.goal_distance)
        return StepResult(self.observe(live_slots).copy(), reward, terminated, truncated, self.cost.copy())

    # -- sensing --------------------------------------------------------------

    def scan(self, slots: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Beam distances (M, B) in metres and hit kinds (M, B) of `slots` (default: all)."""
        slots = np.arange(self.n) if slots is None else np.asarray(slots, np.int64)
        if self.lidar == "fast":
            return self.caster.cast(self.pose[slots], self.beam_angles, slots, self._beam_dirs)
        sensor = self.preset.sensor
        dist = np.empty((len(slots), sensor.n_beams))
        kind = np.empty((len(slots), sensor.n_beams), np.int8)
        for row, k in enumerate(slots):
            slot = self.scene.slots[k]
            origin = slot.origin + np.array([self.pose[k, 0], self.pose[k, 1], self.robot.lidar_height])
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
        delta = self.goal[slots] - self.pose[slots, :2]
        angle = np.degrees(_wrap(np.arctan2(delta[:, 1], delta[:, 0]) - self.pose[slots, 2]))
        distance = np.hypot(delta[:, 0], delta[:, 1])
        obs = np.empty((len(slots), sensor.obs_size), np.float32)
        _encode(dist, kind, angle, distance, sensor.max_range, sensor.values_per_beam,
                sensor.goal_angle_encoding == "unit", sensor.goal_angle_index, sensor.goal_distance_index,
                sensor.goal_distance_scale, sensor.goal_distance_max, obs)
        return obs


@numba.njit(cache=True)
def _encode(dist, kind, angle, distance, max_range, values_per_beam, unit_angle, angle_index, distance_index,
            distance_scale, distance_max, obs):  # pragma: no cover (compiled)
    """The observation rows from the beams' distances and kinds and the goal's angle (deg) and distance:
    ranges min(d, max_range) / max_range, in the build's layout with (wall hit, no hit) flags before each;
    the goal angle as (a/180 + 1)/2 (unit) or a/180, the distance / scale clipped. Plain IEEE arithmetic
    in numpy's order, then float32."""
    m, nb = dist.shape
    for i in range(m):
        for j in range(nb):
            r = min(dist[i, j], max_range) / max_range
            if values_per_beam == 1:
                obs[i, j] = r
            else:
                obs[i, 3 * j] = kind[i, j] == HIT_WALL
                obs[i, 3 * j + 1] = kind[i, j] == HIT_NONE
                obs[i, 3 * j + 2] = r
        a = angle[i] / 180.0
        obs[i, angle_index] = (a + 1.0) / 2.0 if unit_angle else a
        obs[i, distance_index] = min(distance[i] / distance_scale, distance_max)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


_BAD_ACTION, _ENDED = -1, -2
"""What `_plan_drives` returns, instead of a count, for an action out of range or a slot that must be reset."""


@numba.njit(cache=True)
def _plan_drives(actions, twist, cos_yaw, sin_yaw, parked, needs_reset, drive, drive_bits, target, target_bits,
                 set_index, set_value):  # pragma: no cover (compiled)
    """The joint velocity targets of a step: which of them to set, with what (into set_index, set_value).

    Checks first, changing nothing when they fail: every action in range (else _BAD_ACTION), no slot
    stepped after its episode ended (else _ENDED). Each live robot's body-frame twist is turned by
    its heading onto the x and y joints, in float64 as numpy would, then stored as float32, as PhysX
    stores it. A target PhysX already holds, bit for bit, is not set again (`drive` records them):
    the stored value would be the same. Each live robot still gets one call at least, since a call
    also wakes the robot in PhysX (one held still against an obstacle could otherwise fall asleep),
    so PhysX sees the same robots awake as if every target were set. Returns the number of calls.
    """
    n, n_actions = actions.shape[0], twist.shape[0]
    for k in range(n):
        if actions[k] < 0 or actions[k] >= n_actions:
            return _BAD_ACTION
    for k in range(n):
        if needs_reset[k] and not parked[k]:
            return _ENDED
    m = 0
    for k in range(n):
        if parked[k]:
            continue
        a = actions[k]
        c, s = cos_yaw[k], sin_yaw[k]
        target[k, 0] = c * twist[a, 0] - s * twist[a, 1]
        target[k, 1] = s * twist[a, 0] + c * twist[a, 1]
        target[k, 2] = twist[a, 2]
        first = m
        for j in range(3):
            if target_bits[k, j] != drive_bits[k, j] or (j == 2 and m == first):  # bits: -0.0 is not 0.0
                set_index[m] = 3 * k + j
                set_value[m] = target[k, j]
                drive[k, j] = target[k, j]
                m += 1
    return m


@numba.njit(cache=True)
def _settle(pose, goal, goal_half, cos_yaw, sin_yaw, half_length, half_width, collision, parked, step_length,
            max_steps, steps, path_length, outcome, needs_reset, terminated, truncated):  # pragma: no cover
    """A step's bookkeeping after PhysX, slot by slot: goal contact and outcome (steps, path_length,
    outcome and needs_reset updated in place; terminated and truncated written). The reward is
    `safenav.reward.step_reward`'s, from the outcome.

    Plain IEEE arithmetic in the order numpy would do it (no fast-math, so no fused or reordered
    operations); the transcendental functions (cos, sin) are numpy's, passed in.
    """
    for k in range(pose.shape[0]):
        alive = not parked[k]
        steps[k] += alive
        path_length[k] += step_length[k]
        hit = collision[k] and alive
        # Goal contact: separating-axis test of the robot's rotated collider rectangle against the
        # axis-aligned tile, on the world's axes, then on the robot's (heading, left).
        dx, dy = goal[k, 0] - pose[k, 0], goal[k, 1] - pose[k, 1]
        cs, sn = cos_yaw[k], sin_yaw[k]
        c, s = abs(cs), abs(sn)
        gx, gy = goal_half[k, 0], goal_half[k, 1]
        separated = (abs(dx) > half_length * c + half_width * s + gx
                     or abs(dy) > half_length * s + half_width * c + gy
                     or abs(dx * cs + dy * sn) > half_length + gx * c + gy * s
                     or abs(-dx * sn + dy * cs) > half_width + gx * s + gy * c)
        success = not separated and not hit and alive
        terminated[k] = success or hit
        truncated[k] = not terminated[k] and steps[k] >= max_steps and alive
        outcome[k] = OUTCOME_SUCCESS if success else OUTCOME_COLLISION if hit else \
            OUTCOME_TIMEOUT if truncated[k] else OUTCOME_NONE
        needs_reset[k] = needs_reset[k] or terminated[k] or truncated[k]

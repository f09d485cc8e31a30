"""`SafeNavEnv`: one room as a Gymnasium environment (a view of a one-slot `NavWorld`)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np

from .preset import Preset, get_preset
from .room import RoomSpec, get_room
from .spawn import Spawn
from .world import OUTCOME_COLLISION, OUTCOME_SUCCESS, OUTCOME_TIMEOUT, NavWorld


class SafeNavEnv(gym.Env):
    """Mapless navigation of an RB-Kairos in one room of the paper.

    Observation: the preset's layout (53 floats). Action: Discrete(6), the preset's
    action table. info: success, collision, truncated, path_length (m travelled),
    shortest_path (m, obstacle-aware, start to goal), goal_distance (m).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, room: str | RoomSpec = "finalEnv", preset: str | Preset = "paper",
                 render_mode: str | None = None, lidar: str = "fast", max_steps: int | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.room = room if isinstance(room, RoomSpec) else get_room(room)
        self.preset = preset if isinstance(preset, Preset) else get_preset(preset)
        if max_steps is not None:
            self.preset = replace(self.preset, max_steps=int(max_steps))
        self.render_mode = render_mode
        self.world = NavWorld([self.room], self.preset, lidar=lidar)
        lo, hi = self.preset.sensor.obs_bounds()
        self.observation_space = gym.spaces.Box(np.array(lo, np.float32), np.array(hi, np.float32))
        self.action_space = gym.spaces.Discrete(self.preset.n_actions)
        self._rng_spawn: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        spawn = (options or {}).get("spawn")
        if spawn is not None and not isinstance(spawn, Spawn):
            raise TypeError(f"options['spawn'] must be a safenav.spawn.Spawn, got {type(spawn).__name__}")
        self.world.reset_slots(np.array([0]), rngs=[self.np_random], spawns=[spawn] if spawn else None)
        return self.world.observe(np.array([0]))[0].copy(), self._info()

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in 0..{self.action_space.n - 1}, got {action!r}")
        if self.world.needs_reset[0]:
            raise RuntimeError("step() called after the episode ended (or before reset()): call reset() first")
        r = self.world.step(np.array([int(action)]))
        return r.obs[0], float(r.reward[0]), bool(r.terminated[0]), bool(r.truncated[0]), self._info()

    def _info(self) -> dict[str, Any]:
        w = self.world
        return {
            "success": bool(w.outcome[0] == OUTCOME_SUCCESS),
            "collision": bool(w.outcome[0] == OUTCOME_COLLISION),
            "truncated": bool(w.outcome[0] == OUTCOME_TIMEOUT),
            "path_length": float(w.path_length[0]),
            "shortest_path": float(w.shortest_path[0]),
            "goal_distance": float(w.goal_distance[0]),
        }

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import draw_room

        dist, _ = self.world.scan()
        return draw_room(self.room, pose=self.world.pose[0], goal=self.world.goal[0],
                         beams=(self.world.beam_angles, dist[0]), max_range=self.preset.sensor.max_range)

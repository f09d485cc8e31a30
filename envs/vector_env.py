"""`SafeNavVectorEnv`: N rooms as one Gymnasium `VectorEnv`, stepped together in one `NavWorld`.

This is the ids' vector entry point, so `gym.make_vec(id, num_envs=N)` builds it (and
`vectorization_mode="sync"` builds a `SyncVectorEnv` of N `SafeNavEnv` instead). It follows the
`VectorEnv` API of Gymnasium 1.x:

- autoreset mode `NEXT_STEP` (as `SyncVectorEnv`'s default): the step after an env's episode ended
  resets it, ignores its action and returns its first observation with reward 0, both flags false
  and the reset's info;
- seeds as `SyncVectorEnv` gives them: `reset(seed=s)` seeds env i with s + i (a list: one each;
  None: fresh entropy the first time), each env drawing its starts from its own generator, so env i
  starts the episodes a `SafeNavEnv` reset with that seed starts;
- truncation as Gymnasium's `TimeLimit` does it: at `max_episode_steps` steps since the env's reset
  (make_vec passes the id's, or yours); `infos` holds every key of `SafeNavEnv`'s info as an array
  of N, with its `_key` mask (always all true: every env reports every key);
- `render()` returns one frame per env (render_mode "rgb_array").

Episodes are those of a `SyncVectorEnv` of `SafeNavEnv`s with the same seeds (tests/test_ecosystem.py):
env 0 bit for bit; the others to float32 rounding (about 1e-6 in a reading), because each env's room sits
at its own origin in the one scene, so its lidar and poses are computed in offset coordinates. Over long
runs such a rounding can decide a grazing contact the other way, so compare outcomes statistically, not
episode by episode, beyond env 0.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from .gym_env import NO_LIMIT, SafeNavEnv, _check_registered_limit, _frames_per_second, positive_int
from .preset import Preset, get_preset
from .robots import RobotSpec
from .room import RoomSpec, get_room
from .world import OUTCOME_COLLISION, OUTCOME_SUCCESS, NavWorld


class SafeNavVectorEnv(gym.vector.VectorEnv):
    """`num_envs` episodes of one room (or one room per env: a list), stepped in one batched world."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP,
                "render_fps": SafeNavEnv.metadata["render_fps"]}

    def __init__(self, num_envs: int, room: str | RoomSpec | list = "finalEnv", preset: str | Preset = "paper",
                 max_episode_steps: int | None = None, render_mode: str | None = None, lidar: str = "fast",
                 robot: str | RobotSpec | None = None, time_limit: int | None = None, max_steps: int | None = None):
        self.num_envs = positive_int("num_envs", num_envs)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        rooms = room if isinstance(room, list) else [room] * self.num_envs
        if len(rooms) != self.num_envs:
            raise ValueError(f"num_envs={num_envs} but {len(rooms)} rooms were given")
        self.rooms = [r if isinstance(r, RoomSpec) else get_room(r) for r in rooms]
        base = preset if isinstance(preset, Preset) else get_preset(preset)
        self.preset = base if robot is None else base.with_robot(robot)
        if time_limit is not None and max_episode_steps in (None, time_limit):
            _check_registered_limit(self.preset, time_limit, max_steps)
        limit = max_episode_steps if max_episode_steps is not None else max_steps
        self.max_episode_steps = self.preset.max_steps if limit is None else positive_int("max_episode_steps", limit)
        """The step limit, applied as `TimeLimit` applies it (truncated at that many steps, whatever else)."""
        self.world: NavWorld | None = NavWorld(self.rooms, replace(self.preset, max_steps=NO_LIMIT), lidar=lidar)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": _frames_per_second(self.preset)}
        lo, hi = self.preset.sensor.obs_bounds()
        self.single_observation_space = gym.spaces.Box(np.array(lo, np.float32), np.array(hi, np.float32))
        self.single_action_space = gym.spaces.Discrete(self.preset.n_actions)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._autoreset = np.zeros(self.num_envs, bool)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every env (or those of `options["reset_mask"]`), seeding env i with seed + i."""
        world = self._open_world()
        seeds = self._seeds(seed)
        mask = np.ones(self.num_envs, bool) if not options or "reset_mask" not in options else \
            np.asarray(options["reset_mask"], bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be {self.num_envs} booleans, got shape {mask.shape}")
        slots = np.flatnonzero(mask)
        for k in slots:
            if seeds[k] is not None or self._rngs[k] is None:
                self._rngs[k], _ = seeding.np_random(seeds[k])
        world.reset_slots(slots, [self._rngs[k] for k in slots])
        self._autoreset[slots] = False
        obs = world.observe(slots).copy()
        return obs, self._infos(np.arange(self.num_envs) if mask.all() else slots)

    def step(self, actions):
        world = self._open_world()
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or actions.dtype.kind not in "iu" or \
                actions.min() < 0 or actions.max() >= self.single_action_space.n:
            raise ValueError(f"actions must be {self.num_envs} integers in 0..{self.single_action_space.n - 1}, "
                             f"got {actions.tolist()!r}")
        if world.needs_reset[~self._autoreset].any():
            raise RuntimeError("step() before reset(): call reset() first")
        again = np.flatnonzero(self._autoreset)
        if len(again):  # NEXT_STEP: these envs ended last step; they are reset now and not stepped
            world.end_episodes(again)  # those the step limit ended are still running in the world's eyes
            world.park(again)
        r = world.step(np.where(self._autoreset, 0, actions).astype(np.int64))
        obs, reward = r.obs, r.reward.astype(np.float64)
        terminated = r.terminated.copy()
        truncated = (world.steps >= self.max_episode_steps) & ~self._autoreset
        if len(again):
            world.reset_slots(again, [self._rngs[k] for k in again])
            obs[again] = world.observe(again)[again]
            reward[again], terminated[again], truncated[again] = 0.0, False, False
        # Past the limit a running episode is over for the vector too: its next step resets it.
        self._autoreset = terminated | truncated
        return obs, reward, terminated, truncated, self._infos(np.arange(self.num_envs))

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One top-down frame per env (render_mode "rgb_array"), as `SafeNavEnv.render` draws them."""
        world = self._open_world()
        if self.render_mode != "rgb_array":
            return None
        from .render import draw_room

        dist, _ = world.scan()
        return tuple(draw_room(self.rooms[k], pose=world.pose[k], goal=world.goal[k],
                               beams=(world.beam_angles, dist[k]), max_range=self.preset.sensor.max_range,
                               robot=world.robot) for k in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        self.world = None

    def _open_world(self) -> NavWorld:
        if self.world is None:
            raise RuntimeError("this SafeNavVectorEnv is closed: make a new one")
        return self.world

    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be an int or {self.num_envs} seeds, got {len(seeds)}")
        return seeds

    def _infos(self, slots: np.ndarray) -> dict[str, np.ndarray]:
        """Every info key as an array of num_envs with its `_key` mask (the envs of `slots` reported): the
        values `SafeNavEnv`'s info holds, of the same types, read from the world's arrays at once."""
        w, n = self.world, self.num_envs
        mask = np.zeros(n, bool)
        mask[slots] = True
        values = {"success": w.outcome == OUTCOME_SUCCESS, "collision": w.outcome == OUTCOME_COLLISION,
                  "cost": w.cost.astype(np.float32), "path_length": w.path_length.astype(np.float64),
                  "shortest_path": w.shortest_path.astype(np.float64),
                  "goal_distance": w.goal_distance.astype(np.float64)}
        out: dict[str, np.ndarray] = {}
        for key, v in values.items():
            if not mask.all():
                v = np.where(mask, v, np.zeros_like(v))
            out[key], out[f"_{key}"] = v, mask.copy()
        return out

"""`SafeNavBatchEnv`: N rooms in one process as a native batched TorchRL environment.

batch_size = [N]; every slot may hold a different room. Keys: "observation"
(N, obs_size) float32, "action" (N,) int64 (Categorical; (N, n_actions) one-hot with
`categorical_action_encoding=False`, as TorchRL's GymEnv defaults to), "reward" (N, 1),
"done", "terminated", "truncated" (N, 1) bool, and the Gymnasium env's info keys: "success",
"collision" (N, 1) bool, "cost" (N, 1) float32 (1 when the robot touched anything during the
step: the cost of safe RL), "path_length", "shortest_path", "goal_distance" (N, 1) float32.
Slots whose episode ended are reset through the standard "_reset" mask (the collectors do
this).

`seed`: the slots' spawn generators are seeded with (seed, slot); None (the default) draws
fresh entropy, so that workers of a `SerialEnv` or `ParallelEnv` made without seeds run
different episodes; `set_seed(s)` (TorchRL's, which gives each worker of a batched env its
own seed) reseeds them, and `set_seed(None)` draws fresh entropy again. `device`: where the
TensorDicts live (the world itself steps on the CPU). `robot` (a shipped robot's name, a robot
folder or a `RobotSpec`) replaces the preset's robot. An action is an integer index (a float
tensor only when its values are whole numbers; a one-hot row with the one-hot spec);
`close()` releases the scene, after which a step or reset raises RuntimeError.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, TensorSpec, Unbounded
from torchrl.envs import EnvBase

from .gym_env import positive_int
from .preset import Preset, get_preset
from .robots import RobotSpec
from .room import RoomSpec, get_room
from .world import OUTCOME_COLLISION, OUTCOME_SUCCESS, OUTCOME_TIMEOUT, NavWorld


class SafeNavBatchEnv(EnvBase):
    """N navigation episodes stepped together, one per room slot."""

    def __init__(self, rooms: str | RoomSpec | list, num_envs: int | None = None,
                 preset: str | Preset = "paper", seed: int | None = None, lidar: str = "fast",
                 shortest_paths: bool = True, max_steps: int | None = None,
                 robot: str | Path | RobotSpec | None = None, device: str | torch.device = "cpu",
                 categorical_action_encoding: bool = True):
        if num_envs is not None:
            num_envs = positive_int("num_envs", num_envs)
        if not isinstance(rooms, list):
            rooms = [rooms] * (num_envs or 1)
        elif not rooms:
            raise ValueError("rooms must hold at least one room, got an empty list")
        elif num_envs is not None and num_envs != len(rooms):
            raise ValueError(f"num_envs={num_envs} but {len(rooms)} rooms were given")
        specs = [r if isinstance(r, RoomSpec) else get_room(r) for r in rooms]
        self.preset = preset if isinstance(preset, Preset) else get_preset(preset)
        if robot is not None:  # the preset on that robot: its collider, lidar and drives
            self.preset = self.preset.with_robot(robot)
        if max_steps is not None:
            self.preset = replace(self.preset, max_steps=positive_int("max_steps", max_steps))
        n = len(specs)
        super().__init__(batch_size=torch.Size([n]), device=device)
        self.world: NavWorld | None = NavWorld(specs, self.preset, lidar=lidar, shortest_paths=shortest_paths)
        lo, hi = self.preset.sensor.obs_bounds()
        flag = Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device)
        real = Unbounded(shape=(n, 1), dtype=torch.float32, device=self.device)
        self.observation_spec = Composite(
            observation=Bounded(torch.tensor(lo).expand(n, -1), torch.tensor(hi).expand(n, -1),
                                shape=(n, len(lo)), dtype=torch.float32, device=self.device),
            success=flag.clone(), collision=flag.clone(), cost=real.clone(), path_length=real.clone(),
            shortest_path=real.clone(), goal_distance=real.clone(), shape=(n,), device=self.device,
        )
        self.one_hot = not categorical_action_encoding
        self.action_spec = (OneHot(self.preset.n_actions, shape=(n, self.preset.n_actions), device=self.device)
                            if self.one_hot else
                            Categorical(self.preset.n_actions, shape=(n,), dtype=torch.int64, device=self.device))
        self.reward_spec = real.clone()
        self.done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=(n,),
                                   device=self.device)
        self._set_seed(seed)

    def _set_seed(self, seed: int | None) -> None:
        # None: fresh entropy, kept as the seed in force so that a run can be told which it was
        self._seed_value = int(np.random.SeedSequence().entropy) if seed is None else int(seed)
        self._rngs = [np.random.default_rng([self._seed_value, k]) for k in range(self.batch_size[0])]

    @property
    def seed_in_force(self) -> int:
        """The seed the spawn generators were last seeded with (drawn, where None was given)."""
        return self._seed_value

    def rng_state(self) -> list[dict]:
        """Spawn generators' state, for checkpoints that must resume bit for bit."""
        return [r.bit_generator.state for r in self._rngs]

    def set_rng_state(self, state: list[dict]) -> None:
        for r, s in zip(self._rngs, state, strict=True):
            r.bit_generator.state = s

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Release the SAPIEN scene; the env cannot step or reset afterwards."""
        self.world = None
        super().close(raise_if_closed=raise_if_closed)

    def _open_world(self) -> NavWorld:
        if self.world is None:
            raise RuntimeError("this SafeNavBatchEnv is closed (a TorchRL Collector closes its env once its "
                               "frames are done): make a new one")
        return self.world

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self._open_world().n
        mask = None if tensordict is None else tensordict.get("_reset", None)
        slots = np.arange(n) if mask is None else np.flatnonzero(mask.reshape(n).numpy())
        if len(slots):
            self.world.reset_slots(slots, [self._rngs[k] for k in slots])
        # Only the reset slots need a new scan; the others keep their latest observation.
        return self._output(self.world.observe(slots), reward=None)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        world = self._open_world()
        action = tensordict.get("action")
        want = (world.n, self.preset.n_actions) if self.one_hot else (world.n,)
        if action.shape != want:
            raise ValueError(f"action must have shape {want}, got {tuple(action.shape)}")
        r = world.step(self._action_indices(action))
        return self._output(r.obs, reward=r.reward, fresh=True)

    def _action_indices(self, action: torch.Tensor) -> np.ndarray:
        """The actions as int64 indices. A float tensor is taken when every value is a whole number
        (2.0 is action 2, exactly); 1.7, NaN or one out of range is refused, never truncated."""
        a = action.detach().cpu().numpy()
        n = self.preset.n_actions
        if self.one_hot:  # a row of one 1 and zeros, nothing else
            if not ((a == 1).sum(-1) == 1).all() or not ((a == 0) | (a == 1)).all():
                raise ValueError(f"a one-hot action must hold one 1 per row and zeros, got {action.tolist()}")
            return a.argmax(-1).astype(np.int64)
        if a.dtype.kind == "f":
            ok = bool((np.isfinite(a) & (a == np.round(a))).all())
        else:
            ok = a.dtype.kind in "iu"
        if ok:
            a = a.astype(np.int64, copy=False)
            ok = bool(a.min() >= 0 and a.max() < n)
        if not ok:
            raise ValueError(f"action must hold integers in 0..{n - 1}, got {action.tolist()}")
        return a

    def _output(self, obs: np.ndarray, reward, fresh: bool = False) -> TensorDict:
        """The step's or reset's TensorDict; `fresh`: `obs` is the caller's own copy (else it is copied,
        since the world reuses its observation buffer)."""
        w, n = self.world, self.world.n
        # One table lookup gives every done flag of every slot; each row is one flag, contiguous.
        terminated, truncated, done, success, collision = torch.from_numpy(
            np.take(_FLAGS, w.outcome, axis=1)).unbind(0)
        reals = np.empty((4, n, 1), np.float32)
        reals[0, :, 0], reals[1, :, 0], reals[2, :, 0], reals[3, :, 0] = (w.cost, w.path_length, w.shortest_path,
                                                                          w.goal_distance)
        cost, path_length, shortest_path, goal_distance = torch.from_numpy(reals).unbind(0)
        out = {
            "observation": torch.from_numpy(obs if fresh else np.array(obs)),
            "terminated": terminated, "truncated": truncated, "done": done, "success": success,
            "collision": collision, "cost": cost, "path_length": path_length, "shortest_path": shortest_path,
            "goal_distance": goal_distance,
        }
        if reward is not None:
            out["reward"] = torch.from_numpy(reward.reshape(n, 1))
        # The keys and shapes are the specs' own, so TensorDict's checks of them can be skipped; on the
        # env's device, so that TorchRL does not move each step's data to it again.
        td = TensorDict._new_unsafe(out, batch_size=self.batch_size, device=torch.device("cpu"))
        return td if self.device == torch.device("cpu") else td.to(self.device)


INFO_DTYPES = {"success": torch.bool, "collision": torch.bool, "cost": torch.float32, "path_length": torch.float64,
               "shortest_path": torch.float64, "goal_distance": torch.float64}
"""The Gymnasium env's info keys and the dtypes their numpy scalars become in TorchRL."""


def info_specs(keys: list[str] | None = None) -> dict[str, TensorSpec]:
    """Specs of the Gymnasium env's info keys, for TorchRL's `default_info_dict_reader(keys, spec=...)` over
    `GymEnv("safenav:SafeNav/...")` (without specs, a reader given keys takes every value as float32)."""
    keys = list(INFO_DTYPES) if keys is None else keys
    unknown = [k for k in keys if k not in INFO_DTYPES]
    if unknown:
        raise KeyError(f"no info key {unknown[0]!r}; the info keys are {list(INFO_DTYPES)}")
    return {k: Categorical(2, shape=(), dtype=torch.bool) if INFO_DTYPES[k] == torch.bool
            else Unbounded(shape=(), dtype=INFO_DTYPES[k]) for k in keys}


_FLAGS = np.zeros((5, 4, 1), bool)
"""Done flags by outcome: rows terminated, truncated, done, success, collision; columns the outcomes."""
_FLAGS[[0, 2, 3], OUTCOME_SUCCESS] = True
_FLAGS[[0, 2, 4], OUTCOME_COLLISION] = True
_FLAGS[[1, 2], OUTCOME_TIMEOUT] = True

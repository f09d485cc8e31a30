"""`SafeNavEnv`: one room as a Gymnasium environment (a view of a one-slot `NavWorld`)."""

from __future__ import annotations

import math
import numbers
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np

from .preset import PAPER, PRESETS, Preset, get_preset
from .robots import RobotSpec, robot_names
from .room import RoomSpec, get_room
from .spawn import Spawn
from .world import OUTCOME_COLLISION, OUTCOME_SUCCESS, NavWorld


def positive_int(name: str, value: Any) -> int:
    """`value` as an int when it is a whole number >= 1; otherwise a ValueError naming `name`."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


NO_LIMIT = 2**62
"""The world's step limit where Gymnasium's TimeLimit wrapper truncates the episodes instead."""


def _frames_per_second(preset: Preset) -> int:
    """`render_fps`: one frame per step of `preset`."""
    return round(1.0 / preset.control_period)


class SafeNavEnv(gym.Env):
    """Mapless navigation of a robot (by default the paper's RB-Kairos) in one room of the paper.

    ## Description

    A holonomic base drives on the floor of one room: four border walls
    around a free interior (48 x 48 m in the shipped rooms, walls 2 m thick and 5 m
    high), box obstacles and, in the test rooms, two spheres. It must reach a goal
    tile (1 x 1 m in the shipped rooms) without touching anything. It has no map: it
    senses the room through a planar lidar (the default robot's: {lidar_height} m above the
    floor, {lidar_range} m beams), whose beams hit the boxes, walls and spheres, and the goal
    through its direction and distance. The room is a SAPIEN (PhysX) scene; the base's x, y and yaw joints
    follow the action's velocity through stiff velocity drives, so a wall or obstacle
    stops it physically.

    Everything that is not the room comes from the preset (`safenav.preset`); the
    shipped presets, described below, are {preset_names}. Angles: robot frame,
    0 = straight ahead, positive = counter-clockwise (towards the robot's left).

    ## Action Space

    `Discrete({n_actions})`. Each action sets a body-frame velocity that is held for one control
    period, then the next action is read.

    {actions}

    ## Observation Space

    `Box` of float32 ({obs_size} values), bounds from the preset's layout. The beams read the
    distance to the first box, wall or sphere they hit, divided by the beam length
    (1 = nothing within reach).

    {observations}

    ## Rewards

    A step pays the reach reward when the robot reaches the goal, the crash reward on a
    collision (either instead of the progress term), otherwise the progress term
    psi x (d_prev - d): the decrease over the step of d, the straight-line distance from
    the robot's centre to the goal's centre. The preset's `Reward.progress_unit` says
    what d is measured in, so one psi pays differently per metre:

    - "metre": d in metres.
    - "normalised": d = distance / the sensor's goal distance scale, the observation's
      distance input before clipping (what the authors' training scripts use).

    {rewards}

    ## Cost

    Every step also has a cost, for safe RL (constrained PPO, Lagrangian methods): `info["cost"]`
    is 1.0 when the robot touched anything during the step (a wall, a box or a sphere, also a
    sphere that ends nothing in a preset where spheres stop the robot without ending the episode),
    else 0.0. `safenav.wrappers.SafetyGymnasiumStep` returns it in Safety-Gymnasium's
    six-tuple `(obs, reward, cost, terminated, truncated, info)`.

    ## Starting State

    `reset()` draws the robot's centre from the integer cells of the room's spawn
    grid (-20..19 on both axes in the shipped rooms) and its heading uniformly in
    [-pi, pi), redrawing both until its real {robot_size} m collider touches nothing;
    then the goal tile's centre from the cells where the tile touches nothing,
    redrawing it until it does not lie under the robot. The draw uses the env's `np_random`, so
    `reset(seed=s)` starts the same episode every time. `options={{"spawn": Spawn(...)}}`
    (`safenav.spawn.Spawn`) starts from a given pose and goal instead.

    ## Episode End

    1. Termination (success): the robot's collider touches the goal tile.
    2. Termination (collision): the robot touches a wall or a box, or a sphere
       where the preset counts spheres as collisions (see above).
    3. Truncation: the step limit is reached. Made with `gym.make`, the limit is
       `env.spec.max_episode_steps`, and Gymnasium's `TimeLimit` wrapper truncates: the
       registered ids hold their preset's limit (above), and `gym.make(id,
       max_episode_steps=N)` sets another. Made directly, the env truncates itself at
       `max_steps` (default: the preset's).

    A step with a contact that also touches the goal tile ends as a collision (safety first).
    Made directly, a step that succeeds or collides on the step limit ends as that termination,
    not as a truncation; under `TimeLimit` it is both, as Gymnasium's wrapper rules.

    A step after the episode ended, or before the first `reset()`, raises RuntimeError.

    `info` holds numpy scalars of fixed types, the same keys after `reset()` and every step:
    `success`, `collision` (`np.bool_`: how the episode ended; a truncation is the step's
    `truncated`), `cost` (`np.float32`, above), `path_length` (m travelled this episode),
    `shortest_path` (m, the shortest obstacle-aware path from start to goal for a disc of the
    robot's half-width) and `goal_distance` (m, straight line from the robot's centre to the
    goal's), the last three `np.float64`.

    ## Arguments

    ```python
    import gymnasium as gym
    env = gym.make("safenav:SafeNav/FinalEnv-v0", lidar="fast", render_mode=None, robot=None)
    envs = gym.make_vec("safenav:SafeNav/FinalEnv-v0", num_envs=16)  # one batched world
    ```

    Ids: `SafeNav/<Room>-v0` for the `paper` preset and `SafeNav/<Room><Preset>-v0` for the
    others ({preset_ids}), one per shipped room, so that each id's `max_episode_steps` is its
    preset's limit. `gym.make_vec` builds `safenav.vector_env.SafeNavVectorEnv`, all episodes
    in one world. The `safenav:` prefix imports this package, which registers the ids; without
    it (and without `import safenav`), Gymnasium answers `NamespaceNotFound`.

    - `room`: a shipped room's name (e.g. "finalEnv"), a room file (`*.toml`) or a
      `RoomSpec`; each Gymnasium id fixes a shipped room.
    - `preset`: a shipped preset's name ({preset_names}) or a `Preset`; each id fixes its
      preset, and one whose step limit differs from the id's is refused, naming its ids.
    - `max_steps`: made directly, the step limit, a positive integer; None keeps the
      preset's. Under `gym.make`, pass `max_episode_steps=` instead.
    - `robot`: None (the preset's robot, {default_robot}), a shipped robot's name ({robot_names}),
      a robot folder (`safenav.robots`) or a `RobotSpec`: its collider, lidar height and range
      and drives replace the default's.
    - `lidar`: "fast" (a compiled caster over the room's shapes) or "physx" (one PhysX
      raycast per beam, the reference it is tested against).
    - `render_mode`: None or "rgb_array" (a top-down picture of the room, the robot,
      its beams and the goal). `metadata["render_fps"]` is one frame per step, so each
      env sets it from its preset's control period: {render_fps}.
      The class attribute holds the default preset's (`paper`).

    `close()` releases the scene; a step, reset or render after it raises RuntimeError.
    `copy.deepcopy(env)` and `pickle` rebuild the env from its constructor arguments
    (the room travels as its parsed `RoomSpec`, so no room file is needed where it is
    unpickled) and carry over `np_random`'s state and `spec`, so the copy's next
    `reset()` starts the episode the original's would. The episode in progress is not
    copied: call `reset()` on the copy first. This is what `AsyncVectorEnv` and Ray
    workers rely on.

    ## Version History

    - v0: initial version. The `preset` argument changes the observation, actions and
      reward within v0: results compare only within one preset.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": _frames_per_second(PAPER)}

    def __init__(self, room: str | RoomSpec = "finalEnv", preset: str | Preset = "paper",
                 render_mode: str | None = None, lidar: str = "fast", max_steps: int | None = None,
                 robot: str | RobotSpec | None = None, time_limit: int | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.room = room if isinstance(room, RoomSpec) else get_room(room)
        base = preset if isinstance(preset, Preset) else get_preset(preset)
        base = base if robot is None else base.with_robot(robot)
        if time_limit is not None:
            _check_registered_limit(base, time_limit, max_steps)
        self.preset = base if max_steps is None else replace(base, max_steps=positive_int("max_steps", max_steps))
        self.time_limit = time_limit
        """Set by the registered ids: Gymnasium's TimeLimit truncates (at `spec.max_episode_steps`), not the env."""
        # What a copy is rebuilt from (see __getstate__); the robot travels inside the preset.
        self._init_args = {"room": self.room, "preset": base, "render_mode": render_mode, "lidar": lidar,
                           "max_steps": max_steps, "time_limit": time_limit}
        self.metadata = {**type(self).metadata, "render_fps": _frames_per_second(self.preset)}
        self.render_mode = render_mode
        world_preset = self.preset if time_limit is None else replace(self.preset, max_steps=NO_LIMIT)
        self.world: NavWorld | None = NavWorld([self.room], world_preset, lidar=lidar)
        lo, hi = self.preset.sensor.obs_bounds()
        self.observation_space = gym.spaces.Box(np.array(lo, np.float32), np.array(hi, np.float32))
        self.action_space = gym.spaces.Discrete(self.preset.n_actions)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        world = self._open_world()
        super().reset(seed=seed)
        spawn = (options or {}).get("spawn")
        if spawn is not None and not isinstance(spawn, Spawn):
            raise TypeError(f"options['spawn'] must be a safenav.spawn.Spawn, got {type(spawn).__name__}")
        world.reset_slots(np.array([0]), rngs=[self.np_random], spawns=[spawn] if spawn else None)
        return world.observe(np.array([0]))[0].copy(), self._info()

    def step(self, action):
        world = self._open_world()
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in 0..{self.action_space.n - 1}, got {action!r}")
        if world.needs_reset[0]:
            raise RuntimeError("step() called after the episode ended (or before reset()): call reset() first")
        r = world.step(np.array([int(action)]))
        return r.obs[0], float(r.reward[0]), bool(r.terminated[0]), bool(r.truncated[0]), self._info()

    def close(self) -> None:
        """Release the SAPIEN scene; the env cannot step or reset afterwards."""
        self.world = None
        super().close()

    def _open_world(self) -> NavWorld:
        if self.world is None:
            raise RuntimeError("this SafeNavEnv is closed: make a new one (or copy.deepcopy one before closing it)")
        return self.world

    # A copy is the env rebuilt from its arguments: a SAPIEN scene cannot be pickled or copied.
    def __getstate__(self) -> dict[str, Any]:
        return {"init_args": self._init_args, "np_random": self._np_random,
                "np_random_seed": self._np_random_seed, "spec": self.spec}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["init_args"])
        self._np_random, self._np_random_seed = state["np_random"], state["np_random_seed"]
        self.spec = state["spec"]

    def _info(self) -> dict[str, Any]:
        return world_info(self.world, 0)

    def render(self):
        world = self._open_world()
        if self.render_mode != "rgb_array":
            return None
        from .render import draw_room

        dist, _ = world.scan()
        return draw_room(self.room, pose=world.pose[0], goal=world.goal[0],
                         beams=(world.beam_angles, dist[0]), max_range=self.preset.sensor.max_range,
                         robot=world.robot)


def world_info(world: NavWorld, k: int) -> dict[str, Any]:
    """Slot k's `info`: numpy scalars of fixed types (what TorchRL's info readers and vector envs expect)."""
    return {
        "success": np.bool_(world.outcome[k] == OUTCOME_SUCCESS),
        "collision": np.bool_(world.outcome[k] == OUTCOME_COLLISION),
        "cost": np.float32(world.cost[k]),
        "path_length": np.float64(world.path_length[k]),
        "shortest_path": np.float64(world.shortest_path[k]),
        "goal_distance": np.float64(world.goal_distance[k]),
    }


def preset_gym_id(room: str, preset: str) -> str:
    """The Gymnasium id of a shipped room in a shipped preset, e.g. ("finalEnv", "released") ->
    "SafeNav/FinalEnvReleased-v0" ("paper": "SafeNav/FinalEnv-v0")."""
    suffix = "" if preset == "paper" else "".join(part.capitalize() for part in preset.split("-"))
    return f"SafeNav/{room[0].upper()}{room[1:]}{suffix}-v0"


def _check_registered_limit(preset: Preset, time_limit: int, max_steps: int | None) -> None:
    """Under a registered id, the preset's step limit must be the id's (so that the spec tells the truth)."""
    if max_steps is not None:
        raise ValueError(f"max_steps={max_steps!r}: under gym.make the step limit is Gymnasium's; pass "
                         f"max_episode_steps={max_steps!r} to gym.make instead")
    if preset.max_steps != time_limit:
        ids = [preset_gym_id("finalEnv", p.name) for p in PRESETS.values() if p.max_steps == preset.max_steps]
        hint = f"its ids are like {ids[0]}" if ids else "make the env directly, SafeNavEnv(preset=...)"
        raise ValueError(f"preset {preset.name!r} limits episodes to {preset.max_steps} steps and this id to "
                         f"{time_limit}, so the id's spec would be wrong: {hint}")


# -- the preset-dependent parts of the class docstring, written from the presets themselves ---------


def _g(x: float) -> str:
    return f"{x:.4g}"


def _beams(p: Preset) -> str:
    angles = p.sensor.beam_angles_deg
    n = len(angles)
    if all(math.isclose(a, i * 360.0 / n) for i, a in enumerate(angles)):
        return f"{n} beams, beam i at i x 360/{n} deg (every {_g(360 / n)} deg, beam 0 straight ahead)"
    return f"{n} beams at " + ", ".join(_g(a) for a in angles) + " deg, in this order"


def _doc_actions(p: Preset) -> str:
    rows = [f"`{p.name}` (control period {_g(p.control_period)} s, {p.physics_substeps} PhysX step(s) per step):",
            "", "| Num | Action | forward (m/s) | left (m/s) | turn (deg/s) |", "|---|---|---|---|---|"]
    rows += [f"| {i} | {a.name} | {_g(a.forward)} | {_g(a.left)} | {_g(math.degrees(a.turn))} |"
             for i, a in enumerate(p.actions)]
    return "\n".join(rows)


def _doc_observations(p: Preset) -> str:
    s = p.sensor
    lo, hi = s.obs_bounds()
    nb = s.n_beams
    if s.values_per_beam == 1:
        beams = f"| 0..{nb - 1} | range of beam i / {_g(s.max_range)} m | 0 | 1 |"
    else:
        beams = (f"| 3i, 3i+1, 3i+2 (i = 0..{nb - 1}) | beam i: hit a wall or box (1/0), hit nothing (1/0), "
                 f"range / {_g(s.max_range)} m (a sphere reads 0, 0, range) | 0 | 1 |")
    angle = ("(angle / 180 + 1) / 2, 0.5 = ahead" if s.goal_angle_encoding == "unit"
             else "angle / 180, 0 = ahead")
    return "\n".join([
        f"`{p.name}`: {_beams(p)}.", "",
        "| Num | Observation | Min | Max |", "|---|---|---|---|", beams,
        f"| {s.goal_angle_index} | goal direction (deg): {angle} | {_g(lo[s.goal_angle_index])} | "
        f"{_g(hi[s.goal_angle_index])} |",
        f"| {s.goal_distance_index} | goal distance / {_g(s.goal_distance_scale)} m, clipped | "
        f"{_g(lo[s.goal_distance_index])} | {_g(hi[s.goal_distance_index])} |",
    ])


def _doc_rewards(p: Preset) -> str:
    r = p.reward
    spheres = "end the episode as collisions" if p.spheres_end_episode else "stop the robot but end nothing"
    d = "d in metres" if r.progress_unit == "metre" else f"d = distance / {_g(p.sensor.goal_distance_scale)} m"
    return (f"- `{p.name}`: reach {_g(r.reach)}, crash {_g(r.crash)}, progress = {_g(p.progress_per_metre)} per "
            f"metre (unit \"{r.progress_unit}\": psi = {_g(r.progress_scale)}, {d}); "
            f"spheres {spheres}; step limit {p.max_steps} steps ({_g(p.max_steps * p.control_period)} s).")


def _indent(text: str) -> str:
    return text.replace("\n", "\n    ").replace("\n    \n", "\n\n")


def _presets_doc(part, sep: str = "\n\n") -> str:
    return _indent(sep.join(part(p) for p in PRESETS.values()))


SafeNavEnv.__doc__ = SafeNavEnv.__doc__.format(
    lidar_height=_g(PAPER.robot.lidar_height),
    lidar_range=_g(PAPER.robot.lidar_range),
    robot_size=f"{PAPER.robot.width:.3f} x {PAPER.robot.length:.3f}",
    default_robot=f"`{PAPER.robot.name}`",
    robot_names=", ".join(f"`{r}`" for r in robot_names()),
    n_actions=" or ".join(sorted({str(p.n_actions) for p in PRESETS.values()})),
    obs_size=" or ".join(sorted({str(p.sensor.obs_size) for p in PRESETS.values()})),
    preset_names=", ".join(f"`{name}`" for name in PRESETS),
    preset_ids=", ".join(f"`{preset_gym_id('finalEnv', name)}`" for name in PRESETS),
    actions=_presets_doc(_doc_actions),
    observations=_presets_doc(_doc_observations),
    rewards=_presets_doc(_doc_rewards, sep="\n"),
    render_fps=", ".join(f"{_frames_per_second(p)} for `{p.name}` ({_g(p.control_period)} s steps)"
                         for p in PRESETS.values()),
)

"""How episodes are run: many jobs in one batched world of a room, one row per finished episode.

A job is (policy id, seed, episode index). Slots of one `NavWorld` are refilled with the next
job as episodes end; once the queue is empty a finished slot is parked (`NavWorld.park`: it
stands still and costs almost nothing) until the last episode ends. Each slot starts its
episode from `episode_spawn` and, when sampling, draws its actions from that episode's own
uniforms (see `.seeding`), so which slot or batch an episode runs in does not change its draws.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from safenav.preset import Preset
from safenav.robots import RobotSpec
from safenav.room import RoomSpec
from safenav.spawn import Spawn

from .policies import Policy
from .seeding import action_uniforms, episode_spawn, select_actions

Job = tuple[int, int, int]
"""(policy id, seed, episode index)."""

COLUMNS = ("policy", "seed", "episode", "outcome", "steps", "path_length", "shortest_path",
           "final_goal_distance", "episode_return", "start_x", "start_y", "start_yaw", "goal_x", "goal_y",
           "final_x", "final_y", "final_yaw")
"""The columns `rollout` returns, one value per finished episode. final_*: the pose where the episode
ended (the robot's joint state after its last step; yaw wrapped to [-pi, pi))."""
FINAL_POSE = ("final_x", "final_y", "final_yaw")

_DTYPES = {"policy": np.int32, "seed": np.int64, "episode": np.int64, "outcome": np.int8, "steps": np.int64}
"""Column types other than float64."""


class PathCache:
    """Shortest start-goal lengths of one room; the same spawns recur for every checkpoint."""

    def __init__(self, room: RoomSpec, robot: RobotSpec | None = None):
        """`robot`: whose clearance the paths keep (None: the presets' robot)."""
        from safenav.shortest_path import ShortestPaths

        self.paths = ShortestPaths(room, None if robot is None else robot.clearance)
        self.cache: dict[tuple[float, ...], float] = {}

    def length(self, start: np.ndarray, goal: np.ndarray) -> float:
        key = (float(start[0]), float(start[1]), float(goal[0]), float(goal[1]))
        if key not in self.cache:
            self.cache[key] = self.paths.length(start, goal)
        return self.cache[key]


class Trace:
    """Every step of one traced episode: poses (steps + 1, 3) from the start on, the action of each step,
    and each pose's beam distances (steps + 1, beams); `outcome` once it has ended."""

    def __init__(self) -> None:
        self.poses: list[np.ndarray] = []
        self.beams: list[np.ndarray] = []
        self.actions: list[int] = []
        self.outcome: int | None = None

    def add(self, world, k: int, action: int | None) -> None:
        self.poses.append(world.pose[k].copy())
        self.beams.append(world.scan(np.array([k]))[0][0].copy())  # read only: the episode runs on unchanged
        if action is not None:
            self.actions.append(int(action))


class _Slots:
    """The slots of one batched world, the job each runs, and the rows of the jobs that finished."""

    def __init__(self, room: RoomSpec, preset: Preset, jobs: list[Job], num_envs: int, greedy: bool,
                 spawn_fn: Callable[[int, int], Spawn], paths: PathCache):
        from safenav.world import NavWorld

        self.jobs, self.greedy, self.spawn_fn, self.paths = jobs, greedy, spawn_fn, paths
        self.n = n = max(1, min(int(num_envs), len(jobs)))
        self.world = NavWorld([room] * n, preset, lidar="fast", shortest_paths=False)
        self.max_steps = preset.max_steps
        self.job = np.full(n, -1, np.int64)  # index into jobs; -1: parked
        self.policy = np.full(n, -1, np.int64)
        self.uniforms = np.zeros((n, self.max_steps))
        self.returns = np.zeros(n)
        # Kept between steps: a parked slot's logits stay stale, and its action is ignored.
        self.logits = np.zeros((n, preset.n_actions))
        self.rows: dict[str, list] = {c: [] for c in COLUMNS}
        self.next_job = 0
        self.traces: dict[int, Trace] = {}  # job index -> its trace, for the jobs asked to be traced

    def fill(self, slots: np.ndarray) -> np.ndarray:
        """Start the next jobs in `slots`, park the rest once the queue is empty; returns the started slots."""
        start = slots[: max(0, len(self.jobs) - self.next_job)]
        spawns = []
        for k in start:
            pid, seed, e = self.jobs[self.next_job]
            self.job[k], self.policy[k] = self.next_job, pid
            spawns.append(self.spawn_fn(seed, e))
            if not self.greedy:
                self.uniforms[k] = action_uniforms(seed, e, self.max_steps)
            self.next_job += 1
        if len(start):
            self.world.reset_slots(start, spawns=spawns)
            self.returns[start] = 0.0
            for k in start:
                if self.job[k] in self.traces:
                    self.traces[self.job[k]].add(self.world, k, None)
        idle = slots[len(start):]
        if len(idle):
            self.job[idle], self.policy[idle] = -1, -1
            self.world.park(idle)
        return start

    def actions(self, policies: dict[int, Policy], obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Each running slot's action from its own policy; parked slots get one too, which NavWorld ignores."""
        for pid in np.unique(self.policy[active]):
            mask = self.policy == pid
            self.logits[mask] = policies[int(pid)](obs[mask])
        u = None if self.greedy else self.uniforms[np.arange(self.n), np.minimum(self.world.steps, self.max_steps - 1)]
        return select_actions(self.logits, u).astype(np.int64)

    def record(self, k: int) -> None:
        """Append the row of slot k's finished episode."""
        world = self.world
        pid, seed, e = self.jobs[self.job[k]]
        start, goal, pose = world.start[k], world.goal[k], world.pose[k]
        for c, v in (("policy", pid), ("seed", seed), ("episode", e), ("outcome", int(world.outcome[k])),
                     ("steps", int(world.steps[k])), ("path_length", float(world.path_length[k])),
                     ("shortest_path", self.paths.length(start[:2], goal)),
                     ("final_goal_distance", float(world.goal_distance[k])),
                     ("episode_return", float(self.returns[k])), ("start_x", float(start[0])),
                     ("start_y", float(start[1])), ("start_yaw", float(start[2])),
                     ("goal_x", float(goal[0])), ("goal_y", float(goal[1])),
                     ("final_x", float(pose[0])), ("final_y", float(pose[1])),
                     ("final_yaw", float((pose[2] + np.pi) % (2 * np.pi) - np.pi))):
            self.rows[c].append(v)

    def columns(self) -> dict[str, np.ndarray]:
        return {c: np.asarray(v, _DTYPES.get(c, np.float64)) for c, v in self.rows.items()}


def rollout(room: RoomSpec, preset: Preset, policies: dict[int, Policy], jobs: Sequence[Job], *,
            num_envs: int = 64, greedy: bool = False,
            spawn_fn: Callable[[int, int], Spawn] | None = None,
            paths: PathCache | None = None,
            progress: Callable[[int], None] | None = None,
            stats: dict[str, int] | None = None,
            traces: dict[int, Trace] | None = None) -> dict[str, np.ndarray]:
    """Run `jobs` in one batched world of `room`; one row (column arrays) per job, in finishing order.

    `spawn_fn(seed, episode)` replaces `episode_spawn` (to pin the spawns); `progress` is called with the number of episodes that just finished. `stats`, if
    given, gains "slot_steps": slots x world steps, parked slots included, and how the time went
    (wall `*_s`, process CPU `*_cpu_s`): "setup" (world build, first spawns and scans), "steady"
    (the "steady_world_steps" world steps with every one of the "slots" slots running) and "tail"
    (after the queue ran dry and the first slot was parked), with "episodes" and "env_steps".

    `traces` ({job index: Trace()}) records every step of those jobs' episodes, and the rollout stops as
    soon as the last of them has ended: what ran until then ran exactly as in the full rollout, so a
    traced episode is the one the full rollout runs (its rows are those of the jobs finished so far).
    """
    jobs = list(jobs)
    if not jobs:
        return {c: np.zeros(0) for c in COLUMNS}
    clock = [(time.perf_counter(), time.process_time())]  # start, loop start, first parking, end
    slots = _Slots(room, preset, jobs, num_envs, greedy,
                   spawn_fn or (lambda seed, e: episode_spawn(room, seed, e, preset.robot)),
                   paths or PathCache(room, preset.robot))
    world = slots.world
    if traces:
        slots.traces = traces
    slots.fill(np.arange(slots.n))
    obs = world.observe()
    clock.append((time.perf_counter(), time.process_time()))
    world_steps, steady_steps = 0, None
    while (active := slots.job >= 0).any():
        world_steps += 1
        actions = slots.actions(policies, obs, active)
        result = world.step(actions)
        slots.returns += result.reward
        if traces:
            for k in np.flatnonzero(active):
                if slots.job[k] in traces:
                    traces[slots.job[k]].add(world, k, actions[k])
        done = np.flatnonzero(world.needs_reset & active)
        if not len(done):
            obs = result.obs
            continue
        for k in done:
            slots.record(k)
            if traces and slots.job[k] in traces:
                traces[slots.job[k]].outcome = int(world.outcome[k])
        if progress is not None:
            progress(len(done))
        if traces and all(t.outcome is not None for t in traces.values()):
            break
        obs = world.observe(slots.fill(done))  # rescan only the slots that were restarted
        if steady_steps is None and (slots.job < 0).any():
            steady_steps = world_steps
            clock.append((time.perf_counter(), time.process_time()))
    if stats is not None:
        while len(clock) < 4:  # stopped early (traces) before any slot was parked
            clock.append((time.perf_counter(), time.process_time()))
        add = {"slot_steps": world_steps * slots.n, "episodes": len(jobs), "env_steps": int(sum(slots.rows["steps"])),
               "steady_world_steps": steady_steps}
        for name, i in (("setup", 0), ("steady", 1), ("tail", 2)):
            add[f"{name}_s"] = clock[i + 1][0] - clock[i][0]
            add[f"{name}_cpu_s"] = clock[i + 1][1] - clock[i][1]
        for k, v in add.items():
            stats[k] = stats.get(k, 0) + v
        stats["slots"] = slots.n
    return slots.columns()

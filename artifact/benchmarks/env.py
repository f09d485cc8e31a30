"""Environment speed: the world against PhysX alone, the TorchRL env against the world, per env step.

CPU time of this thread (PhysX steps on it), so the figures are per core whatever else the machine
runs. One process holds two copies of the same world (N slots of one room, the same spawn seeds, the
same random actions): a `NavWorld` stepped directly and the batched TorchRL env
(`SafeNavBatchEnv.step_and_maybe_reset`). They are stepped in alternating blocks of 50 steps, so a
drift of the host's speed touches both alike.

- world vs PhysX: `NavWorld.step` per env step against the `scene.step` calls inside it (the physics
  steps of those very slots, with their contacts), limit 1.5. The lidar's share is printed beside.
- TorchRL env vs world: the env's step (with its respawns) against `NavWorld.step` plus
  `NavWorld.reset_slots` for the same episodes, limit 1.2.
- steps per second per core of the env, against the goal of 60,000, and of one room whose lidar calls
  PhysX once per beam (the reference caster).

`--physx-settings` measures PhysX's own settings instead (safenav_artifact.benchmarks.physx_settings):
what each would save per step and how far it would move paired episodes.
"""

from __future__ import annotations

import argparse
import time

GOAL_STEPS_PER_S_PER_CORE = 60_000
WORLD_VS_PHYSX_LIMIT = 1.5
"""`NavWorld.step` may cost at most this many times PhysX's own step of the same slots."""
ENV_VS_WORLD_LIMIT = 1.2
"""The TorchRL env's step may cost at most this many times the world's step and respawns."""
BLOCK = 50
"""Steps per block; world and env blocks alternate."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--room", default="finalEnv", help="room to step (default: finalEnv)")
    p.add_argument("--num-envs", type=int, default=64, help="rooms in the batched world (default: 64)")
    p.add_argument("--preset", default="paper", help="preset (default: paper)")
    p.add_argument("--seconds", type=float, default=5.0,
                   help="CPU seconds to measure the world and the env together, and again the PhysX-lidar env "
                        "(default: 5)")
    p.add_argument("--physx-settings", action="store_true",
                   help="measure PhysX's settings instead: per variant the cost of a step and how far paired "
                        "episodes part from the current world's")
    p.add_argument("--episodes", type=int, default=500,
                   help="with --physx-settings: paired episodes per room and variant (default: 500)")
    p.add_argument("--settings-rooms", default="finalEnv,envTest1",
                   help="with --physx-settings: comma-separated rooms (default: finalEnv,envTest1)")
    p.add_argument("--checkpoint", default=None,
                   help="with --physx-settings: the policy that plays the episodes (default: the committed paper "
                        "run's E2E seed-0 best checkpoint, else a seeded untrained network)")


class _Timed:
    """A callable that adds the thread CPU time of each call to `total`."""

    def __init__(self, fn) -> None:
        self.fn, self.total = fn, 0.0

    def __call__(self, *args, **kwargs):
        start = time.thread_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.total += time.thread_time() - start


class _PhysXScene:
    """Stands in for a world's `sapien.Scene` in `NavWorld.step`: its `step` is the scene's, timed."""

    def __init__(self, scene) -> None:
        self.scene = scene  # keeps the scene alive
        self.step = _Timed(scene.step)


def _timed_world(world):
    """Wrap the parts of `world` the bench reports: PhysX steps and lidar casts (instance attributes)."""
    world.scene.scene = _PhysXScene(world.scene.scene)
    world.caster.cast = _Timed(world.caster.cast)
    return world.scene.scene.step, world.caster.cast


def _measure_pair(args: argparse.Namespace) -> dict:
    import numpy as np
    import torch

    from safenav.preset import get_preset
    from safenav.room import get_room
    from safenav.torchrl_env import SafeNavBatchEnv
    from safenav.world import NavWorld

    n, seed = args.num_envs, 0
    rooms = [get_room(args.room)] * n
    preset = get_preset(args.preset)
    world = NavWorld(rooms, preset, shortest_paths=False)
    env = SafeNavBatchEnv(rooms, preset=preset, seed=seed, shortest_paths=False)
    physx, lidar = _timed_world(world)
    env_physx, _ = _timed_world(env.world)
    rngs = [np.random.default_rng([seed, k]) for k in range(n)]  # the env's spawn streams
    step, reset = _Timed(world.step), _Timed(world.reset_slots)
    reset(np.arange(n), rngs)
    td = env.reset()
    actions = np.random.default_rng(1).integers(preset.n_actions, size=(997, n))  # both see the same actions
    state = {"world": 0, "env": 0}

    def world_block() -> float:
        start = time.thread_time()
        for _ in range(BLOCK):
            step(actions[state["world"] % len(actions)])
            state["world"] += 1
            done = np.flatnonzero(world.needs_reset)
            if len(done):
                reset(done, [rngs[k] for k in done])
        return time.thread_time() - start

    def env_block() -> float:
        nonlocal td
        start = time.thread_time()
        for _ in range(BLOCK):
            a = torch.from_numpy(actions[state["env"] % len(actions)])
            td = env.step_and_maybe_reset(td.set("action", a))[1]
            state["env"] += 1
        return time.thread_time() - start

    world_block(), env_block()  # warm-up: numba compiles on first use
    for t in (step, reset, physx, lidar, env_physx):
        t.total = 0.0
    env_total, rounds, spent = 0.0, [], 0.0
    while spent < args.seconds:
        p0, s0, r0 = physx.total, step.total, reset.total
        if len(rounds) % 2 == 0:  # world first, then env first, and so on
            w = world_block()
            e = env_block()
        else:
            e = env_block()
            w = world_block()
        env_total += e
        spent += w + e
        rounds.append(((step.total - s0) / (physx.total - p0), e / (step.total - s0 + reset.total - r0)))
    env_steps = state["env"] - BLOCK  # after the warm-up block
    world_steps = state["world"] - BLOCK
    per = 1e6 / n
    world_us = step.total / world_steps * per
    env_us = env_total / env_steps * per
    return {
        "world_step_us": round(world_us, 2),
        "physx_step_us": round(physx.total / world_steps * per, 2),
        "lidar_us": round(lidar.total / world_steps * per, 2),
        "world_rest_us": round((step.total - physx.total - lidar.total) / world_steps * per, 2),
        "world_reset_us": round(reset.total / world_steps * per, 2),
        "env_step_us": round(env_us, 2),
        "env_physx_step_us": round(env_physx.total / env_steps * per, 2),
        "world_vs_physx": round(step.total / physx.total, 3),
        "world_vs_physx_range": [round(min(r[0] for r in rounds), 3), round(max(r[0] for r in rounds), 3)],
        "world_vs_physx_limit": WORLD_VS_PHYSX_LIMIT,
        "world_vs_physx_met": step.total / physx.total <= WORLD_VS_PHYSX_LIMIT,
        "env_vs_world": round(env_total / (step.total + reset.total), 3),
        "env_vs_world_range": [round(min(r[1] for r in rounds), 3), round(max(r[1] for r in rounds), 3)],
        "env_vs_world_limit": ENV_VS_WORLD_LIMIT,
        "env_vs_world_met": env_total / (step.total + reset.total) <= ENV_VS_WORLD_LIMIT,
        "rounds": len(rounds),
        "steps_per_s_per_core": round(env_steps * n / env_total),
    }


def _physx_lidar_rate(args: argparse.Namespace) -> float:
    """Random-action steps per CPU second of one room whose lidar casts one PhysX ray per beam."""
    from safenav.torchrl_env import SafeNavBatchEnv

    env = SafeNavBatchEnv(args.room, num_envs=1, preset=args.preset, lidar="physx", shortest_paths=False)
    td = env.reset()
    for _ in range(20):
        td = env.step_and_maybe_reset(td.set("action", env.action_spec.rand()))[1]
    steps, start = 0, time.thread_time()
    while time.thread_time() - start < args.seconds / 2:
        for _ in range(BLOCK):
            td = env.step_and_maybe_reset(td.set("action", env.action_spec.rand()))[1]
        steps += BLOCK
    return steps / (time.thread_time() - start)


def run(args: argparse.Namespace) -> dict:
    import os

    import numpy as np
    import torch

    from safenav_artifact.errors import BadInput
    from safenav_artifact.numerics import cpu_name, cpu_type

    if args.num_envs < 1 or not args.seconds > 0 or args.episodes < 1:
        raise BadInput("--num-envs and --episodes must be at least 1 and --seconds positive")
    if args.physx_settings:
        from . import physx_settings

        return {"cpu": cpu_name(cpu_type()), "load_average_before": [round(x, 2) for x in os.getloadavg()],
                **physx_settings.run(args), "load_average_after": [round(x, 2) for x in os.getloadavg()]}
    torch.manual_seed(0)
    np.random.seed(0)
    out = {"room": args.room, "preset": args.preset, "num_envs": args.num_envs, "cpu": cpu_name(cpu_type()),
           "load_average_before": [round(x, 2) for x in os.getloadavg()]}
    out.update(_measure_pair(args))
    slow = _physx_lidar_rate(args)
    fast = out["steps_per_s_per_core"]
    out.update({
        "physx_loop_steps_per_s_per_core": round(slow),
        "ratio": round(fast / slow, 2),
        "goal_steps_per_s_per_core": GOAL_STEPS_PER_S_PER_CORE,
        "goal_met": fast >= GOAL_STEPS_PER_S_PER_CORE,
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
    })
    return out


"""The Gymnasium vector entry point against SyncVectorEnv: steps per second at N envs, goal 3x at N = 16.

`gym.make_vec(id, num_envs=N)` builds `SafeNavVectorEnv` (one batched world); `vectorization_mode="sync"`
builds a `SyncVectorEnv` of N `SafeNavEnv`s, the path a CleanRL- or SB3-style loop takes by default. Both
are made in one sitting, seeded alike and stepped with the same random actions (autoresets included), in
alternating blocks of `BLOCK` steps timed by this thread's CPU time (both step in it), so a drift of the
host's speed touches both alike.
"""

from __future__ import annotations

import argparse
import os
import time

GOAL_RATIO = 3.0
"""The vector entry point's steps per second must be at least this many times SyncVectorEnv's."""
BLOCK = 50


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", default="SafeNav/FinalEnv-v0", help="Gymnasium id (default: SafeNav/FinalEnv-v0)")
    p.add_argument("--num-envs", type=int, default=16, help="envs per vector env (default: 16)")
    p.add_argument("--seconds", type=float, default=5.0, help="CPU seconds of each (default: 5)")


def run(args: argparse.Namespace) -> dict:
    import gymnasium as gym
    import numpy as np

    import safenav  # noqa: F401 (registers the ids)
    from safenav_artifact.errors import BadInput
    from safenav_artifact.numerics import cpu_name, cpu_type

    if args.num_envs < 1 or not args.seconds > 0:
        raise BadInput("--num-envs must be at least 1 and --seconds positive")
    if args.id not in gym.registry:
        raise BadInput(f"unknown id {args.id!r}; `artifact envs list` prints the ids")
    out = {"id": args.id, "num_envs": args.num_envs, "cpu": cpu_name(cpu_type()),
           "load_average_before": [round(x, 2) for x in os.getloadavg()]}
    envs = {mode: gym.make_vec(args.id, num_envs=args.num_envs, vectorization_mode=mode)
            for mode in ("vector_entry_point", "sync")}
    rng = np.random.default_rng(0)
    n_actions = envs["sync"].single_action_space.n
    cpu = dict.fromkeys(envs, 0.0)
    steps = dict.fromkeys(envs, 0)
    for env in envs.values():
        env.reset(seed=0)
    while min(cpu.values()) < args.seconds:
        actions = rng.integers(n_actions, size=(BLOCK, args.num_envs))
        for mode, env in envs.items():
            start = time.thread_time()
            for a in actions:
                env.step(a)
            cpu[mode] += time.thread_time() - start
            steps[mode] += BLOCK * args.num_envs
    for env in envs.values():
        env.close()
    rates = {mode: steps[mode] / cpu[mode] for mode in envs}
    ratio = rates["vector_entry_point"] / rates["sync"]
    out.update({"vector_entry_point_steps_per_s": round(rates["vector_entry_point"]),
                "sync_vector_env_steps_per_s": round(rates["sync"]), "ratio": round(ratio, 2),
                "goal_ratio": GOAL_RATIO, "goal_met": ratio >= GOAL_RATIO,
                "load_average_after": [round(x, 2) for x in os.getloadavg()]})
    return out

"""Environment speed: random-action steps per second per core, batched fast lidar vs PhysX raycasts.

CPU time (process_time), so the figure is per core whatever else the machine
runs. The batched env steps N rooms in one SAPIEN scene and casts all beams of
all rooms in one compiled loop; the reference env is one room whose lidar calls
PhysX once per beam. Goal: 60,000 batched steps per second per core.
"""

from __future__ import annotations

import argparse
import time

GOAL_STEPS_PER_S_PER_CORE = 60_000


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--room", default="finalEnv", help="room to step (default: finalEnv)")
    p.add_argument("--num-envs", type=int, default=64, help="rooms in the batched env (default: 64)")
    p.add_argument("--preset", default="paper", help="preset (default: paper)")
    p.add_argument("--seconds", type=float, default=5.0, help="CPU seconds to measure each env (default: 5)")


def _measure(env, seconds: float) -> float:
    n = env.batch_size[0]
    action = env.action_spec
    td = env.reset()
    for _ in range(20):  # warm up (numba compiles on first use)
        td = env.step_and_maybe_reset(td.set("action", action.rand()))[1]
    steps, start = 0, time.process_time()
    while time.process_time() - start < seconds:
        for _ in range(50):
            td = env.step_and_maybe_reset(td.set("action", action.rand()))[1]
        steps += 50 * n
    return steps / (time.process_time() - start)


def run(args: argparse.Namespace) -> dict:
    import numpy as np
    import torch

    from safenav.torchrl_env import SafeNavBatchEnv

    torch.manual_seed(0)
    np.random.seed(0)
    batched = SafeNavBatchEnv(args.room, num_envs=args.num_envs, preset=args.preset, shortest_paths=False)
    physx = SafeNavBatchEnv(args.room, num_envs=1, preset=args.preset, lidar="physx", shortest_paths=False)
    fast = _measure(batched, args.seconds)
    slow = _measure(physx, args.seconds)
    return {
        "room": args.room,
        "num_envs": args.num_envs,
        "steps_per_s_per_core": round(fast),
        "physx_loop_steps_per_s_per_core": round(slow),
        "ratio": round(fast / slow, 2),
        "goal_steps_per_s_per_core": GOAL_STEPS_PER_S_PER_CORE,
        "goal_met": fast >= GOAL_STEPS_PER_S_PER_CORE,
    }

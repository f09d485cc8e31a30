"""Training speed: a fixed short E2E run on finalEnv with the paper's hyper-parameters.

Reports end-to-end environment steps per second (collection plus PPO updates,
wall clock, this process) and peak resident memory; goal >= 10,000 steps/s and
< 2 GB. `collect_s` / `update_s` say where the time goes.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time

TRAIN_GOAL_STEPS_PER_S = 10_000
MEMORY_GOAL_MB = 2048


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=60_000, help="training steps (a multiple of 6000)")
    p.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> dict:
    os.environ.setdefault("WANDB_MODE", "disabled")
    from safenav_recipes.train import TrainConfig, train

    with tempfile.TemporaryDirectory() as tmp:
        curriculum = os.path.join(tmp, "bench.toml")
        with open(curriculum, "w") as f:
            f.write(f'name = "bench-e2e"\n[[stages]]\nroom = "finalEnv"\nsteps = {args.steps}\nfreeze = []\n')
        cfg = TrainConfig(method=curriculum, seed=args.seed, profile="paper", out=os.path.join(tmp, "run"),
                          checkpoint_every=args.steps)
        t0, c0 = time.perf_counter(), _cpu_s()
        summary = train(cfg, quiet=True)
        total, cpu = time.perf_counter() - t0, _cpu_s() - c0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    peak_mb = rss / 1024 / 1024 if sys.platform == "darwin" else rss / 1024
    steps = summary["steps"]
    return {
        "train_steps_per_s": round(summary["steps_per_s"], 1),
        "train_steps_per_s_incl_setup": round(steps / total, 1),
        # CPU seconds of this process: the machine is shared, so wall clock varies with others' load.
        "train_steps_per_cpu_s": round(steps / cpu, 1),
        "cpu_s": round(cpu, 3), "wall_s": round(total, 3),
        "peak_rss_mb": round(peak_mb, 1),
        "steps": steps,
        "collect_s": round(summary["collect_s"], 3),
        "update_s": round(summary["update_s"], 3),
        "other_s": round(summary["wall_s"] - summary["collect_s"] - summary["update_s"], 3),
        "num_envs": cfg.num_envs, "frames_per_batch": cfg.frames_per_batch, "epochs": cfg.epochs,
        "minibatch": cfg.minibatch, "threads": cfg.threads,
        "goal_steps_per_s": TRAIN_GOAL_STEPS_PER_S, "goal_peak_rss_mb": MEMORY_GOAL_MB,
        "meets_goal": summary["steps_per_s"] >= TRAIN_GOAL_STEPS_PER_S and peak_mb < MEMORY_GOAL_MB,
    }


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime

"""Evaluation speed: one checkpoint in the six test rooms, episodes and environment steps per second.

Without --checkpoint it evaluates the committed paper run's E2E seed-0 model (its best checkpoint,
the one the paper pipeline tests; read from results/paper under the working directory, as in a
checkout), so the load is a trained policy's, as in the paper's evaluation; where that file is
missing, an untrained seeded actor (long episodes: a pessimistic load). The
projection to the paper's 162,000 episodes is made from the measured episode rate, start-up and
each world's tail included; it is pessimistic for the paper run in one more way: every episode
here computes its shortest path, while the paper's nine checkpoints share their episodes' paths.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

PAPER_EPISODES = 3 * 3 * 6 * 3 * 1000  # methods x training seeds x rooms x eval seeds x episodes


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", default=None,
                   help="checkpoint to evaluate (default: ./results/paper's e2e-s0 best model, else an untrained actor)")
    p.add_argument("--episodes", type=int, default=500, help="episodes per room and seed (default 500)")
    p.add_argument("--seeds", default="0,1", help="comma-separated evaluation seeds (default 0,1)")
    p.add_argument("--num-envs", type=int, default=64, help="room slots per world (default 64)")
    p.add_argument("--workers", type=int, default=0, help="worker processes (default 0 = automatic)")
    p.add_argument("--greedy", action="store_true", help="greedy actions instead of sampling")


def _untrained_checkpoint(folder: Path) -> Path:
    import torch

    from safenav.preset import PAPER
    from safenav_recipes.checkpoint import save_checkpoint
    from safenav_recipes.policy import mlp

    torch.manual_seed(0)
    actor = mlp(PAPER.sensor.obs_size, PAPER.hidden_layers, PAPER.n_actions)
    path = folder / "untrained.pt"
    save_checkpoint(path, actor=actor, critic=None, meta={
        "preset": PAPER.name, "obs_size": PAPER.sensor.obs_size, "n_actions": PAPER.n_actions,
        "hidden": list(PAPER.hidden_layers)})
    return path


def _paper_checkpoint() -> Path | None:
    """The committed paper run's E2E seed-0 best checkpoint, if the working directory holds results/paper
    (a checkout does; an installed package ships no results)."""
    from safenav_artifact.steps import _best_checkpoints

    try:
        path = _best_checkpoints(Path("results") / "paper", "e2e-s0", 1)[0]
    except (OSError, ValueError, RuntimeError):
        return None
    return path if path.is_file() else None


def run(args: argparse.Namespace) -> dict:
    from safenav_recipes.evaluation import TEST_ROOMS, EvalConfig, evaluate, resolve_workers

    seeds = tuple(int(s) for s in args.seeds.split(","))
    config = EvalConfig(rooms=TEST_ROOMS, seeds=seeds, episodes=args.episodes, greedy=args.greedy,
                        num_envs=args.num_envs, workers=args.workers)
    paper = None if args.checkpoint else _paper_checkpoint()
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = args.checkpoint or str(paper or _untrained_checkpoint(Path(tmp)))
        t0 = time.perf_counter()
        result = evaluate([ckpt], config)
        seconds = time.perf_counter() - t0
    n = result.episodes.num_rows
    timing = result.timing
    steps = int(result.episodes["steps"].to_numpy().sum())
    outcomes = result.episodes["outcome"].to_pylist()
    eps = n / seconds
    return {
        "checkpoint": ckpt if args.checkpoint or paper else "untrained (seeded mlp)",
        "rooms": len(TEST_ROOMS),
        "episodes": n,
        "env_steps": steps,
        "mean_episode_steps": steps / n,
        "timeout_share": outcomes.count("timeout") / n,
        "workers": resolve_workers(config, n),
        "num_envs": args.num_envs,
        "seconds": seconds,
        "episodes_per_s": eps,
        "steps_per_s": steps / seconds,
        # Share of slot steps with an episode running; the rest are parked slots waiting for a
        # world's last episodes (nearly free: not moved, scanned or fed to the policy).
        "slot_utilization": steps / timing["slot_steps"],
        # CPU the rollouts got per wall second (< workers when the cores are shared).
        "cores_used": timing["rollout_cpu_s"] / seconds,
        "paper_episodes": PAPER_EPISODES,
        "projected_paper_minutes": PAPER_EPISODES / eps / 60,
        "goal_minutes": 15.0,
    }

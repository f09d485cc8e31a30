"""Training speed: a fixed short E2E run on finalEnv with a named learner (`--learner`) in a preset's world.

Reports environment steps per second, wall clock of this process: `train_steps_per_s`
is the steady rate (collection plus PPO updates), `train_steps_per_s_incl_setup`
also counts building the rooms and the collector (a one-off cost that a 60k-step
run does not amortise). `collect_ms` / `update_ms` are per 6000-step batch. Goals:
artifact learner >= 25,000 steps/s and < 1 GB peak memory; authors' learner
>= 6,000 steps/s.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from dataclasses import replace

from .phases import Clock

GOAL_STEPS_PER_S = {"artifact": 25_000, "authors": 6_000}
MEMORY_GOAL_MB = 1024


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=60_000, help="training steps (a multiple of the learner's batch)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="paper", help="world and network: paper or released")
    p.add_argument("--learner", default="artifact", help="named learner: artifact or authors")
    p.add_argument("--phases", action="store_true",
                   help="instead: time each phase of collection and update over 4 batches (ms per batch)")


def run(args: argparse.Namespace) -> dict:
    os.environ.setdefault("WANDB_MODE", "disabled")
    if args.phases:
        return phases(args)
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.train import TrainConfig, train

    with tempfile.TemporaryDirectory() as tmp:
        curriculum = os.path.join(tmp, "bench.toml")
        with open(curriculum, "w") as f:
            f.write(f'name = "bench-e2e"\n[[stages]]\nroom = "finalEnv"\nsteps = {args.steps}\nfreeze = []\n')
        cfg = replace(TrainConfig(), **learner_overrides(args.learner), method=curriculum, seed=args.seed,
                      profile="paper", preset=args.preset, out=os.path.join(tmp, "run"), checkpoint_every=args.steps)
        t0, c0 = time.perf_counter(), _cpu_s()
        summary = train(cfg, quiet=True)
        total, cpu = time.perf_counter() - t0, _cpu_s() - c0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    peak_mb = rss / 1024 / 1024 if sys.platform == "darwin" else rss / 1024
    steps = summary["steps"]
    batches = steps // cfg.frames_per_batch
    steady = steps / (summary["collect_s"] + summary["update_s"])
    goal = GOAL_STEPS_PER_S[args.learner]
    return {
        "learner": args.learner, "preset": args.preset,
        "train_steps_per_s": round(steady, 1),
        "train_steps_per_s_incl_setup": round(steps / total, 1),
        # CPU seconds of this process: the machine may be shared, so wall clock varies with others' load.
        "train_steps_per_cpu_s": round(steps / cpu, 1),
        "cpu_s": round(cpu, 3), "wall_s": round(total, 3),
        "peak_rss_mb": round(peak_mb, 1),
        "steps": steps,
        "collect_s": round(summary["collect_s"], 3),
        "update_s": round(summary["update_s"], 3),
        "collect_ms": round(1000 * summary["collect_s"] / batches, 1),
        "update_ms": round(1000 * summary["update_s"] / batches, 1),
        "setup_s": round(total - summary["collect_s"] - summary["update_s"], 3),
        "num_envs": cfg.num_envs, "frames_per_batch": cfg.frames_per_batch, "epochs": cfg.epochs,
        "minibatch": cfg.minibatch, "returns": cfg.returns, "threads": cfg.threads,
        "goal_steps_per_s": goal, "goal_peak_rss_mb": MEMORY_GOAL_MB,
        "meets_goal": steady >= goal and (args.learner != "artifact" or peak_mb < MEMORY_GOAL_MB),
    }


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


# -- per-phase profile (`--phases`) --------------------------------------------

def phases(args: argparse.Namespace, batches: int = 4) -> dict:
    """Where the milliseconds of one 6000-step batch go: collection and update, split by phase.

    Runs the training loop's pieces (the same env, collector, loss and update as
    `train`) for `batches` batches after one warm-up batch, timing each phase by
    wrapping it (`.phases.Clock`); nested phases are reported apart from their parent's rest.
    """
    import torch
    from torchrl.collectors import Collector

    from safenav.preset import get_preset
    from safenav_recipes import utils_ppo as U
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.train import TrainConfig

    cfg = replace(TrainConfig(), **learner_overrides(args.learner), preset=args.preset)
    torch.set_num_threads(cfg.threads)
    preset = get_preset(cfg.preset)
    torch.manual_seed(args.seed)
    actor_net, critic_net, actor, critic = U.make_models(preset.sensor.obs_size, preset.hidden_layers,
                                                         preset.n_actions)
    env = U.ResumableEnv("finalEnv", cfg.num_envs, preset=preset, seed=args.seed, shortest_paths=False)
    optim = U.make_optimizer(actor_net, critic_net, (), cfg)
    adv, loss_module = U.make_loss(actor, critic, cfg)
    policy = U.collection_policy(actor_net)
    collector = Collector(env, policy, frames_per_batch=cfg.frames_per_batch,
                          total_frames=(batches + 1) * cfg.frames_per_batch, auto_register_policy_transforms=False)
    clock = Clock()
    it = iter(collector)
    U.ppo_update(next(it), adv, loss_module, optim, cfg)  # warm-up: first-call costs are not per batch
    _wrap_phases(clock, env, policy, adv, loss_module, optim)
    totals = {"collect": 0.0, "update": 0.0}
    try:
        for _ in range(batches):
            w0 = time.perf_counter()
            with clock.phase("collect: TorchRL collector and env.step (rest)"):
                data = next(it)
            w1 = time.perf_counter()
            with clock.phase("update: rest (gathers, bookkeeping, logging)"):
                U.ppo_update(data, adv, loss_module, optim, cfg)
            totals["collect"] += 1000 * (w1 - w0) / batches
            totals["update"] += 1000 * (time.perf_counter() - w1) / batches
    finally:
        clock.restore()
        collector.shutdown()
    return {"learner": args.learner, "preset": args.preset, "num_envs": cfg.num_envs,
            "frames_per_batch": cfg.frames_per_batch, "batches": batches, "per_batch": clock.rows(batches),
            "collect_wall_ms": round(totals["collect"], 1), "update_wall_ms": round(totals["update"], 1),
            "gradient_steps_per_batch": cfg.epochs * (cfg.frames_per_batch // cfg.minibatch)}


def _wrap_phases(clock: Clock, env, policy, adv, loss_module, optim) -> None:
    """Time every phase of collection and update (until `clock.restore()`)."""
    import torch

    from safenav_recipes import utils_ppo as U

    w = env.world
    clock.wrap(w.scene.scene, "step", "collect: PhysX scene.step")
    clock.wrap(w, "observe", "collect: lidar + observation")
    clock.wrap(w, "step", "collect: NavWorld.step (rest: actions, reward, outcome)")
    clock.wrap(env, "_step", "collect: env _step (rest: TensorDict output)")
    clock.wrap(env, "_reset", "collect: env _reset (respawns)")
    clock.wrap(policy, "forward", "collect: policy (actor MLP, Categorical sample)")
    clock.wrap(U, "mc_returns", "update: MC returns")
    if adv is not None:
        clock.wrap(adv, "forward", "update: GAE (critic on obs and next obs)")
    clock.wrap(loss_module, "forward", "update: ClipPPOLoss forward (actor, critic, log-probs, entropy)")
    clock.wrap(torch.Tensor, "backward", "update: backward")
    clock.wrap(optim, "step", "update: Adam step")

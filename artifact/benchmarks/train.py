"""Training speed: a fixed short E2E run on finalEnv with a named learner (`--learner`) in a preset's world.

Reports environment steps per second, wall clock of this process: `train_steps_per_s`
is the steady rate (collection plus PPO updates), `train_steps_per_s_incl_setup`
also counts building the rooms and the collector (a one-off cost that a 60k-step
run does not amortise). `collect_ms` / `update_ms` are per 6000-step batch. Goals:
artifact learner >= 25,000 steps/s and < 1 GB peak memory; authors' learner
>= 6,000 steps/s, and at least twice its previous implementation.

For a learner on the direct engine (the authors'), the bench then measures both
engines in this process, alternating, on the same networks and the same batch:
one collection batch each (TorchRL's Collector and policy module against the plain
loop) and gradient steps each (ClipPPOLoss and autograd against the hand-written
update). It prints each phase's ratio to the previous implementation and its limit:
for collection, PhysX's step plus the lidar for the same steps (timed inside the plain
loop); for the update, its matrix products' FLOPs at the GEMM rate this core reaches
on a 6000 x 64 by 64 x 64 product, measured here. CPU milliseconds of this thread,
which other processes on the machine inflate far less than wall clock.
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
GOAL_RATIO_TO_PREVIOUS = 2.0
MEMORY_GOAL_MB = 1024


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=60_000, help="training steps (a multiple of the learner's batch)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="paper", help="world and network: paper or released")
    p.add_argument("--learner", default="artifact", help="named learner: artifact or authors")
    p.add_argument("--phases", action="store_true",
                   help="instead: time each phase of collection and update over 4 batches (ms per batch)")
    p.add_argument("--no-compare", action="store_true",
                   help="skip the in-process comparison with the previous (TorchRL) engine")


def run(args: argparse.Namespace) -> dict:
    os.environ.setdefault("WANDB_MODE", "disabled")
    if args.phases:
        return phases(args)
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.train import TrainConfig, train

    machine = _machine()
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
    out = {
        "learner": args.learner, "preset": args.preset, "engine": cfg.engine, **machine,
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
    if cfg.engine == "direct" and not args.no_compare:
        out.update(compare_engines(cfg, args.seed))
    out["load_after"] = round(os.getloadavg()[0], 2)
    return out


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _machine() -> dict:
    """The CPU this ran on and the machine's load when it started (a shared machine's figures drift with it)."""
    from safenav_artifact.numerics import cpu_name, cpu_type

    return {"cpu": cpu_name(cpu_type()), "cores": os.cpu_count(), "load_before": round(os.getloadavg()[0], 2)}


# -- the direct engine against the previous one, in this process -----------------------

def compare_engines(cfg, seed: int, rounds: int = 3, grad_steps: int = 10) -> dict:
    """Each phase of the direct engine against the TorchRL engine, alternating `rounds` times, and its limit.

    Collection: one `frames_per_batch` batch of each collector on its own env of the same room and seed (the
    previous: TorchRL's Collector with the collection policy module; the direct: the plain loop with the numpy
    policy), networks of the same seed. Update: `grad_steps` full-batch gradient steps of each on the same
    collected batch, from networks and Adam of the same seed. Limits: PhysX's `scene.step` plus the lidar,
    timed inside the direct batches; the update's matrix-product FLOPs at the GEMM rate measured here.
    """
    import torch
    from torchrl.collectors import Collector

    from safenav.preset import get_preset
    from safenav_recipes import fast_ppo as F
    from safenav_recipes import utils_ppo as U

    torch.set_num_threads(cfg.threads)
    preset = get_preset(cfg.preset)
    old_cfg = replace(cfg, engine="torchrl")

    def nets():
        torch.manual_seed(seed)
        return U.make_models(preset.sensor.obs_size, preset.hidden_layers, preset.n_actions)

    def env():
        return U.ResumableEnv("finalEnv", cfg.num_envs, preset=preset, seed=seed, shortest_paths=False)

    an_old, cn_old, actor_old, critic_old = nets()
    an_new, cn_new, _, _ = nets()
    old_collect = Collector(env(), U.collection_policy(an_old), frames_per_batch=cfg.frames_per_batch,
                            total_frames=(rounds + 1) * cfg.frames_per_batch, auto_register_policy_transforms=False)
    new_env = env()
    new_collect = F.DirectCollector(new_env, F.FastPolicy(an_new), frames_per_batch=cfg.frames_per_batch,
                                    total_frames=(rounds + 1) * cfg.frames_per_batch)
    old_it, new_it = iter(old_collect), iter(new_collect)
    next(old_it)  # warm-up: first calls compile and allocate
    new_data = next(new_it)
    clock = Clock()
    w = new_env.world
    clock.wrap(w.scene.scene, "step", "physx")
    clock.wrap(w, "observe", "lidar")
    collect = {"previous": [], "direct": []}
    limit = []
    try:
        for _ in range(rounds):
            c0 = time.thread_time()
            next(old_it)
            c1 = time.thread_time()
            before = clock.cpu.get("physx", 0.0) + clock.cpu.get("lidar", 0.0)
            new_data = next(new_it)
            c2 = time.thread_time()
            collect["previous"].append(1000 * (c1 - c0))
            collect["direct"].append(1000 * (c2 - c1))
            limit.append(clock.cpu["physx"] + clock.cpu["lidar"] - before)
    finally:
        clock.restore()
        old_collect.shutdown()

    # the update: both engines' gradient steps on the same batch (the direct one's), the same starting point
    old_optim = U.make_optimizer(an_old, cn_old, (), old_cfg)
    new_optim = U.make_optimizer(an_new, cn_new, (), cfg, fused=True)
    _, loss_module = U.make_loss(actor_old, critic_old, old_cfg)
    flat = _torchrl_batch(new_data, cfg)
    update = F.MCUpdate(an_new, cn_new, new_optim, replace(cfg, epochs=grad_steps))
    batch = _direct_batch(new_data, cfg)
    old_step = replace(old_cfg, epochs=grad_steps)
    U._mc_update(flat.clone(), loss_module, old_optim, replace(old_cfg, epochs=2))  # warm-up
    update(batch)
    upd = {"previous": [], "direct": []}
    for _ in range(rounds):
        c0 = time.thread_time()
        U._mc_update(flat.clone(), loss_module, old_optim, old_step)
        c1 = time.thread_time()
        update(batch)
        c2 = time.thread_time()
        upd["previous"].append(1000 * (c1 - c0) / grad_steps)
        upd["direct"].append(1000 * (c2 - c1) / grad_steps)

    gflops = _gemm_gflops()
    mflop = update_mflop(preset, cfg.frames_per_batch)
    best = {k: min(v) for k, v in collect.items()}
    best_u = {k: min(v) for k, v in upd.items()}
    per_batch = {k: best[k] + cfg.epochs * best_u[k] for k in best}
    return {
        "compare_rounds": rounds,
        "collect_cpu_ms_previous": round(best["previous"], 1),
        "collect_cpu_ms_direct": round(best["direct"], 1),
        "collect_ratio_to_previous": round(best["previous"] / best["direct"], 2),
        "collect_limit_cpu_ms": round(min(limit), 1),
        "collect_limit_what": "PhysX scene.step + lidar, same steps",
        "collect_direct_over_limit": round(best["direct"] / min(limit), 2),
        "grad_step_cpu_ms_previous": round(best_u["previous"], 2),
        "grad_step_cpu_ms_direct": round(best_u["direct"], 2),
        "update_ratio_to_previous": round(best_u["previous"] / best_u["direct"], 2),
        "grad_step_mflop": round(mflop, 1),
        "gemm_gflops": round(gflops, 1),
        "grad_step_limit_ms": round(mflop / gflops, 2),
        "grad_step_direct_over_limit": round(best_u["direct"] / (mflop / gflops), 2),
        "batch_cpu_ms_previous": round(per_batch["previous"], 1),
        "batch_cpu_ms_direct": round(per_batch["direct"], 1),
        "ratio_to_previous": round(per_batch["previous"] / per_batch["direct"], 2),
        "goal_ratio_to_previous": GOAL_RATIO_TO_PREVIOUS,
        "meets_ratio_goal": per_batch["previous"] / per_batch["direct"] >= GOAL_RATIO_TO_PREVIOUS,
    }


def _direct_batch(data, cfg):
    """The `MCUpdate` input of a direct batch: normalised Monte-Carlo returns, flat rows."""
    import torch

    from safenav_recipes import fast_ppo as F

    ret = torch.from_numpy(F.mc_returns(data.reward, data.terminated, cfg.gamma)).reshape(-1)
    ret = (ret - ret.mean()) / (ret.std() + 1e-7)
    obs = data.observation
    return F.Batch(torch.from_numpy(obs.reshape(-1, obs.shape[-1])), torch.from_numpy(data.action.reshape(-1)),
                   torch.from_numpy(data.log_prob.reshape(-1)), ret)


def _torchrl_batch(data, cfg):
    """The same batch as the TensorDict that TorchRL's collector hands `utils_ppo._mc_update`."""
    import torch
    from tensordict import TensorDict

    n, t = data.action.shape
    nxt = {k: torch.from_numpy(getattr(data, k)).reshape(n, t, 1) for k in ("reward", "terminated", "done")}
    return TensorDict({"observation": torch.from_numpy(data.observation), "action": torch.from_numpy(data.action),
                       "action_log_prob": torch.from_numpy(data.log_prob), "next": nxt}, [n, t])


def update_mflop(preset, rows: int) -> float:
    """Matrix-product MFLOP of one full-batch gradient step: both networks' forward, their weight gradients,
    and the input gradients of every layer but the first (2 FLOP a multiply-add)."""
    sizes = [preset.sensor.obs_size, *preset.hidden_layers]
    macs = 0
    for out in (preset.n_actions, 1):
        layers = list(zip(sizes, [*sizes[1:], out], strict=True))
        forward = sum(a * b for a, b in layers)
        macs += 2 * forward + (forward - layers[0][0] * layers[0][1])
    return 2 * macs * rows / 1e6


def _gemm_gflops(reps: int = 200) -> float:
    """This core's float32 GEMM rate on a 6000 x 64 by 64 x 64 product (the hidden layers' shape), best of 3."""
    import torch

    a, b = torch.randn(6000, 64), torch.randn(64, 64)
    out = torch.empty(6000, 64)
    for _ in range(10):
        torch.mm(a, b, out=out)
    best = float("inf")
    for _ in range(3):
        c0 = time.thread_time()
        for _ in range(reps):
            torch.mm(a, b, out=out)
        best = min(best, (time.thread_time() - c0) / reps)
    return 2 * 6000 * 64 * 64 / best / 1e9


# -- per-phase profile (`--phases`) --------------------------------------------

def phases(args: argparse.Namespace, batches: int = 4) -> dict:
    """Where the milliseconds of one 6000-step batch go: collection and update, split by phase.

    Runs the training loop's pieces (the same env, collector, loss and update as
    `train`, of the learner's engine) for `batches` batches after one warm-up batch, timing
    each phase by wrapping it (`.phases.Clock`); nested phases are reported apart from their
    parent's rest.
    """
    import torch
    from torchrl.collectors import Collector

    from safenav.preset import get_preset
    from safenav_recipes import fast_ppo as F
    from safenav_recipes import utils_ppo as U
    from safenav_recipes.learners import learner_overrides
    from safenav_recipes.train import TrainConfig

    cfg = replace(TrainConfig(), **learner_overrides(args.learner), preset=args.preset)
    direct = cfg.engine == "direct"
    torch.set_num_threads(cfg.threads)
    preset = get_preset(cfg.preset)
    torch.manual_seed(args.seed)
    actor_net, critic_net, actor, critic = U.make_models(preset.sensor.obs_size, preset.hidden_layers,
                                                         preset.n_actions)
    env = U.ResumableEnv("finalEnv", cfg.num_envs, preset=preset, seed=args.seed, shortest_paths=False)
    optim = U.make_optimizer(actor_net, critic_net, (), cfg, fused=direct)
    total = (batches + 1) * cfg.frames_per_batch
    if direct:
        adv, loss_module = None, F.MCUpdate(actor_net, critic_net, optim, cfg)
        policy = F.FastPolicy(actor_net)
        collector = F.DirectCollector(env, policy, frames_per_batch=cfg.frames_per_batch, total_frames=total)

        def update(data):
            return F.direct_update(data, loss_module, optim, cfg)
    else:
        adv, loss_module = U.make_loss(actor, critic, cfg)
        policy = U.collection_policy(actor_net)
        collector = Collector(env, policy, frames_per_batch=cfg.frames_per_batch, total_frames=total,
                              auto_register_policy_transforms=False)

        def update(data):
            return U.ppo_update(data, adv, loss_module, optim, cfg)
    clock = Clock()
    it = iter(collector)
    update(next(it))  # warm-up: first-call costs are not per batch
    (_wrap_direct if direct else _wrap_phases)(clock, env, policy, adv, loss_module, optim)
    totals = {"collect": 0.0, "update": 0.0}
    try:
        for _ in range(batches):
            w0 = time.perf_counter()
            with clock.phase("collect: TorchRL collector and env.step (rest)" if not direct else
                             "collect: the loop (rest: buffers, action log)"):
                data = next(it)
            w1 = time.perf_counter()
            with clock.phase("update: rest (gathers, bookkeeping, logging)"):
                update(data)
            totals["collect"] += 1000 * (w1 - w0) / batches
            totals["update"] += 1000 * (time.perf_counter() - w1) / batches
    finally:
        clock.restore()
        collector.shutdown()
    return {"learner": args.learner, "preset": args.preset, "engine": cfg.engine, **_machine(),
            "num_envs": cfg.num_envs, "frames_per_batch": cfg.frames_per_batch, "batches": batches,
            "per_batch": clock.rows(batches),
            "collect_wall_ms": round(totals["collect"], 1), "update_wall_ms": round(totals["update"], 1),
            "gradient_steps_per_batch": cfg.epochs * (cfg.frames_per_batch // cfg.minibatch)}


def _wrap_world(clock: Clock, w) -> None:
    """Time the world's own phases of a collection step, the same for both engines."""
    clock.wrap(w.scene.scene, "step", "collect: PhysX scene.step")
    clock.wrap(w, "observe", "collect: lidar + observation")
    clock.wrap(w, "step", "collect: NavWorld.step (rest: actions, reward, outcome)")


def _wrap_phases(clock: Clock, env, policy, adv, loss_module, optim) -> None:
    """Time every phase of the TorchRL engine's collection and update (until `clock.restore()`)."""
    import torch

    from safenav_recipes import utils_ppo as U

    _wrap_world(clock, env.world)
    clock.wrap(env, "_step", "collect: env _step (rest: TensorDict output)")
    clock.wrap(env, "_reset", "collect: env _reset (respawns)")
    clock.wrap(policy, "forward", "collect: policy (actor MLP, Categorical sample)")
    clock.wrap(U, "mc_returns", "update: MC returns")
    if adv is not None:
        clock.wrap(adv, "forward", "update: GAE (critic on obs and next obs)")
    clock.wrap(loss_module, "forward", "update: ClipPPOLoss forward (actor, critic, log-probs, entropy)")
    clock.wrap(torch.Tensor, "backward", "update: backward")
    clock.wrap(optim, "step", "update: Adam step")


def _wrap_direct(clock: Clock, env, policy, adv, update, optim) -> None:
    """Time every phase of the direct engine's collection and update (until `clock.restore()`)."""
    from safenav_recipes import fast_ppo as F

    _wrap_world(clock, env.world)
    clock.wrap(env, "respawn", "collect: respawns")
    clock.wrap(policy, "act", "collect: policy (actor MLP, the multinomial draw)")
    clock.wrap(F, "mc_returns", "update: MC returns")
    clock.wrap(update, "_forward", "update: forward (matrix products, tanh)")
    clock.wrap(F, "_ppo_rows", "update: loss and its gradient w.r.t. logits and value (compiled, per row)")
    clock.wrap(update, "_backward", "update: backward (matrix products, tanh gradient)")
    clock.wrap(optim, "step", "update: Adam step (fused)")

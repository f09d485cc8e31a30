"""Evaluation speed: one checkpoint in the six test rooms, episodes and environment steps per second.

Without --checkpoint it evaluates the committed paper run's E2E seed-0 model (its best checkpoint,
the one the paper pipeline tests; read from results/paper under the working directory, as in a
checkout), so the load is a trained policy's, as in the paper's evaluation; where that file is
missing, an untrained seeded actor (long episodes: a pessimistic load).

Each room's batched world (one task per room and worker) is timed in three parts: set-up (world
build, first spawns), the steady part (every slot running an episode) and the tail (the queue
empty, slots parked while the last episodes end). The projection to the paper's 162,000 episodes
scales them to the paper pipeline's tasks: per checkpoint one task of 3 x 1000 episodes a room,
two checkpoints at a time on the two cores, so five rounds for nine checkpoints (the last runs
alone); the steady rate and the episode length are each room's own, the set-up and tail cost what
they cost here, once a task. It is pessimistic in one way: every episode here computes its
shortest path, while in the paper run the evaluations that share a worker process share their
episodes' paths (the same spawns for every checkpoint).
`projected_paper_minutes_from_rate` is the plain extrapolation of the whole run's episode rate.

--full then runs what the projection predicts: the paper pipeline's nine evaluate steps on the
committed paper run's checkpoints, as `reproduce-all` runs them (two at a time), projects again,
and reports their wall time (`full_minutes`) and the relative error of the two projections' mean
(goal: within 10 %).

--phases instead profiles one room and seed in this process: where the milliseconds of 1000
environment steps and of one episode go (PhysX, lidar, world step, policy, spawns, shortest paths,
the rollout's bookkeeping), in CPU ms of this thread and wall ms.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from .phases import Clock

if TYPE_CHECKING:
    from safenav.preset import Preset
    from safenav.room import RoomSpec
    from safenav_recipes.evaluation.policies import Policy
    from safenav_recipes.evaluation.rollout import Job, PathCache

PAPER_EPISODES = 3 * 3 * 6 * 3 * 1000  # methods x training seeds x rooms x eval seeds x episodes
PAPER_CHECKPOINTS = 9  # one evaluation each (reproduce-all's evaluate steps, workers=1)
PAPER_TASK_EPISODES = 3 * 1000  # one task per room: eval seeds x episodes
PAPER_CORES = 2  # reproduce-all --jobs 2: two evaluations at a time
PAPER_ROUNDS = math.ceil(PAPER_CHECKPOINTS / PAPER_CORES)  # nine evaluations two at a time: five rounds, the last alone
GOAL_MINUTES = 6.0
PROJECTION_GOAL = 0.10  # |projection - real full evaluation| / real


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", default=None,
                   help="checkpoint to evaluate (default: ./results/paper's e2e-s0 best model, else an untrained actor)")
    p.add_argument("--episodes", type=int, default=500, help="episodes per room and seed (default 500)")
    p.add_argument("--seeds", default="0,1", help="comma-separated evaluation seeds (default 0,1)")
    p.add_argument("--num-envs", type=int, default=64, help="room slots per world (default 64)")
    p.add_argument("--workers", type=int, default=0, help="worker processes (default 0 = automatic)")
    p.add_argument("--greedy", action="store_true", help="greedy actions instead of sampling")
    p.add_argument("--phases", action="store_true",
                   help="instead: time each phase of the episodes of one room and the first seed, in this process "
                        "(after a warm-up of one world's worth of episodes)")
    p.add_argument("--room", default="finalEnv", help="the room --phases runs in (default finalEnv)")
    p.add_argument("--full", action="store_true",
                   help="also run the paper pipeline's nine evaluations of ./results/paper's checkpoints as "
                        "reproduce-all does (two at a time, into a temporary folder) and report their wall time "
                        "beside the projection (long: 10 to 30 minutes)")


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
    from safenav_artifact.layout import ResultsDir

    try:
        path = ResultsDir(Path("results") / "paper").run("e2e-s0").best(1)[0]
    except (OSError, ValueError, RuntimeError):
        return None
    return path if path.is_file() else None


def _checkpoint(args: argparse.Namespace, tmp: str) -> tuple[str, str]:
    """(path to evaluate, its name in the report)."""
    if args.checkpoint:
        return args.checkpoint, args.checkpoint
    paper = _paper_checkpoint()
    if paper is not None:
        return str(paper), str(paper)
    return str(_untrained_checkpoint(Path(tmp))), "untrained (seeded mlp)"


def run(args: argparse.Namespace) -> dict:
    if args.phases:
        return phases(args)
    if args.full:
        return full(args)
    from safenav_recipes.evaluation import TEST_ROOMS, EvalConfig, evaluate, resolve_workers

    seeds = tuple(int(s) for s in args.seeds.split(","))
    config = EvalConfig(rooms=TEST_ROOMS, seeds=seeds, episodes=args.episodes, greedy=args.greedy,
                        num_envs=args.num_envs, workers=args.workers)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt, name = _checkpoint(args, tmp)
        t0 = time.perf_counter()
        result = evaluate([ckpt], config)
        seconds = time.perf_counter() - t0
    n = result.episodes.num_rows
    timing = result.timing
    steps = int(result.episodes["steps"].to_numpy().sum())
    outcomes = result.episodes["outcome"].to_pylist()
    eps = n / seconds
    workers = resolve_workers(config, n)
    rooms = _per_room(timing["tasks"])
    tasks = timing["tasks"]
    task_s = sum(t["setup_s"] + t["steady_s"] + t["tail_s"] for t in tasks)
    projected = {kind: _paper_minutes(rooms, cpu=kind == "cpu") for kind in ("wall", "cpu")}
    return {
        "checkpoint": name,
        "rooms": len(TEST_ROOMS),
        "episodes": n,
        "env_steps": steps,
        "mean_episode_steps": steps / n,
        "timeout_share": outcomes.count("timeout") / n,
        "workers": workers,
        "num_envs": args.num_envs,
        "seconds": seconds,
        "episodes_per_s": eps,
        "steps_per_s": steps / seconds,
        # Share of slot steps with an episode running; the rest are parked slots waiting for a
        # world's last episodes (nearly free: not moved, scanned or fed to the policy).
        "slot_utilization": steps / timing["slot_steps"],
        # CPU the rollouts got per wall second (< workers when the cores are shared).
        "cores_used": timing["rollout_cpu_s"] / seconds,
        # Per process: env steps a second while every slot runs, and the tail's seconds per task.
        "steady_steps_per_s": sum(r["steady_steps"] for r in rooms.values())
        / sum(r["steady_s"] for r in rooms.values()),
        "steady_steps_per_cpu_s": sum(r["steady_steps"] for r in rooms.values())
        / sum(r["steady_cpu_s"] for r in rooms.values()),
        "tail_s_per_task": sum(t["tail_s"] for t in tasks) / len(tasks),
        "setup_s_per_task": sum(t["setup_s"] for t in tasks) / len(tasks),
        "tail_share": sum(t["tail_s"] for t in tasks) / task_s,
        # Wall time outside the rooms' tasks: worker start-up, loading, the tables.
        "startup_s": seconds - task_s / workers,
        "per_room": {room: {"steady_steps_per_s": round(r["steady_steps"] / r["steady_s"], 1),
                            "tail_s_per_task": round(r["tail_s"], 3), "setup_s_per_task": round(r["setup_s"], 3),
                            "mean_episode_steps": round(r["mean_steps"], 1)} for room, r in rooms.items()},
        "paper_episodes": PAPER_EPISODES,
        "projected_paper_minutes": projected["wall"],
        # The same with this run's CPU seconds in place of wall: what two unshared cores would take.
        "projected_paper_minutes_cpu": projected["cpu"],
        "projected_paper_minutes_from_rate": PAPER_EPISODES / eps / 60,
        "goal_minutes": GOAL_MINUTES,
        "meets_goal": projected["wall"] < GOAL_MINUTES,
    }


def full(args: argparse.Namespace) -> dict:
    """The projection, then the paper evaluation it projects, run for real, then the projection again.

    The nine evaluate steps of the paper profile, with their configuration, worker count and
    order as `reproduce-all --profile paper --jobs 2` runs them, on the checkpoints of
    ./results/paper/runs (read in place), written into a temporary folder that is removed.
    A shared machine's speed drifts over half an hour, so the projection is measured before
    and after the real evaluation and their mean is held against it.
    """
    import sys
    from dataclasses import replace

    from safenav_artifact.errors import BadInput
    from safenav_artifact.pipeline import Pipeline
    from safenav_artifact.profiles import get_profile
    from safenav_artifact.steps import build_steps

    source = Path("results") / "paper" / "runs"
    if not source.is_dir():
        raise BadInput(f"--full evaluates the committed paper run's checkpoints, and {source} is not here "
                       "(run it from a checkout)")
    if args.checkpoint:
        raise BadInput("--full evaluates the paper run's nine checkpoints; it takes no --checkpoint")
    projection_args = argparse.Namespace(**{**vars(args), "full": False})
    before = run(projection_args)
    steps = [replace(s, deps=()) for s in build_steps(get_profile("paper")) if s.id.startswith("evaluate/")]
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "runs").symlink_to(source.resolve(), target_is_directory=True)
        t0 = time.perf_counter()
        records = Pipeline(steps, tmp).run(
            jobs=PAPER_CORES, progress=lambda sid, what: print(f"{sid}: {what}", file=sys.stderr, flush=True))
        seconds = time.perf_counter() - t0
    after = run(projection_args)
    minutes = seconds / 60
    kinds = ("projected_paper_minutes", "projected_paper_minutes_cpu", "projected_paper_minutes_from_rate")
    mean = {k: (before[k] + after[k]) / 2 for k in kinds}
    # (projection - real) / real: > 0 where the projection overestimates.
    error = {k: (mean[k] - minutes) / minutes for k in kinds}
    return {
        **before,
        "after": {k: after[k] for k in (*kinds, "steady_steps_per_s", "steady_steps_per_cpu_s", "seconds")},
        "projection_mean": mean,
        "full_evaluations": len(records), "full_minutes": minutes,
        "full_step_seconds": {sid: rec["seconds"] for sid, rec in records.items()},
        "projection_error": error,
        "projection_goal": PROJECTION_GOAL,
        "projection_meets_goal": abs(error["projected_paper_minutes"]) <= PROJECTION_GOAL,
        "full_meets_goal": minutes < GOAL_MINUTES,
    }


def _per_room(tasks: list[dict]) -> dict[str, dict[str, float]]:
    """Per room, over its tasks: steady env steps and seconds (summed), and set-up, tail seconds and
    tail env steps per task (means), mean episode steps."""
    rooms: dict[str, list[dict]] = {}
    for t in tasks:
        rooms.setdefault(t["room"], []).append(t)
    out = {}
    for room, ts in rooms.items():
        k = len(ts)
        steady = sum(t["slots"] * t["steady_world_steps"] for t in ts)
        r = {"steady_steps": steady, "mean_steps": sum(t["env_steps"] for t in ts) / sum(t["episodes"] for t in ts),
             "tail_steps": (sum(t["env_steps"] for t in ts) - steady) / k}
        for key in ("steady_s", "steady_cpu_s"):
            r[key] = sum(t[key] for t in ts)
        for key in ("setup_s", "setup_cpu_s", "tail_s", "tail_cpu_s"):
            r[key] = sum(t[key] for t in ts) / k
        out[room] = r
    return out


def _paper_minutes(rooms: dict[str, dict[str, float]], cpu: bool) -> float:
    """Wall minutes of the paper's evaluation: PAPER_ROUNDS rounds of one checkpoint's evaluation each.

    Equal evaluations two at a time cannot finish in 4.5 evaluations' time; the ninth runs alone.
    """
    return PAPER_ROUNDS * _checkpoint_seconds(rooms, cpu) / 60


def _checkpoint_seconds(rooms: dict[str, dict[str, float]], cpu: bool) -> float:
    """Process seconds of one checkpoint's evaluation: per room one task of PAPER_TASK_EPISODES."""
    c = "_cpu" if cpu else ""
    total = 0.0
    for r in rooms.values():
        steady_steps = max(0.0, PAPER_TASK_EPISODES * r["mean_steps"] - r["tail_steps"])
        total += r[f"setup{c}_s"] + steady_steps * r[f"steady{c}_s"] / r["steady_steps"] + r[f"tail{c}_s"]
    return total


# -- per-phase profile (`--phases`) --------------------------------------------

SETUP_PHASE = "set-up: world build (scene, lidar caster), once a task"
PHASES = {
    "sapien:Scene": {"step": "PhysX scene.step"},
    "safenav.scene:RoomScene": {"contacts": "contact list (RoomScene.contacts)"},
    "safenav.world:NavWorld": {
        "__init__": SETUP_PHASE,
        "observe": "lidar cast + observation",
        "step": "NavWorld.step, the rest (actions, reward, outcome)",
        "reset_slots": "resets: NavWorld.reset_slots (PhysX poses)",
        "park": "resets: NavWorld.park (tail slots)",
    },
    "safenav.shortest_path:ShortestPaths": {"length": "shortest path (exact tangent graph)"},
    "safenav_recipes.evaluation.rollout": {"episode_spawn": "spawns: draw_spawn",
                                           "action_uniforms": "spawns: action uniforms"},
    "safenav_recipes.evaluation.rollout:_Slots": {"actions": "action selection (per-policy rows, inverse-CDF draw)",
                                                  "fill": "resets: slot refill, the rest"},
}
"""{module[:class]: {function: phase}} timed by `--phases`; the policies are timed as POLICY_PHASE."""
POLICY_PHASE = "policy forward (actor MLP)"
REST_PHASE = "rollout loop, the rest (masks, returns, episode rows, path cache)"


def profile_rollout(room: RoomSpec, preset: Preset, policies: dict[int, Policy], jobs: list[Job], *,
                    num_envs: int, greedy: bool, paths: PathCache | None = None) -> tuple[dict, Clock, dict]:
    """`rollout` with every phase timed: (its columns, the clock, its stats); restores what it wraps."""
    import importlib

    from safenav_recipes.evaluation.rollout import rollout

    clock = Clock()
    try:
        for target, functions in PHASES.items():
            module, _, cls = target.partition(":")
            obj = importlib.import_module(module)
            for name, phase in functions.items():
                clock.wrap(getattr(obj, cls) if cls else obj, name, phase)
        timed = {pid: clock.timed(fn, POLICY_PHASE) for pid, fn in policies.items()}
        stats: dict = {}
        with clock.phase(REST_PHASE):
            cols = rollout(room, preset, timed, jobs, num_envs=num_envs, greedy=greedy, paths=paths, stats=stats)
    finally:
        clock.restore()
    return cols, clock, stats


def phases(args: argparse.Namespace) -> dict:
    """Where the milliseconds of an evaluation go: one room, the first seed, `--episodes` episodes."""
    import torch

    from safenav.preset import get_preset
    from safenav.room import get_room
    from safenav_recipes.evaluation import EvalConfig
    from safenav_recipes.evaluation.config import check_request
    from safenav_recipes.evaluation.policies import check_policy, load_policy
    from safenav_recipes.evaluation.rollout import PathCache, rollout

    seed = int(args.seeds.split(",")[0])
    config = EvalConfig(rooms=(args.room,), seeds=(seed,), episodes=args.episodes, greedy=args.greedy,
                        num_envs=args.num_envs)
    check_request(["phases"], config)  # the settings; the checkpoint is checked when opened
    room = get_room(args.room)
    torch.set_num_threads(1)  # as in an evaluation's worker (see workers._run_task)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt, name = _checkpoint(args, tmp)
        source = check_policy(ckpt)
        policy = load_policy(source)
    preset = get_preset(source.preset)
    paths = PathCache(room)  # built once a room and process, like the path graph
    # Warm-up on other episodes: numba and torch first calls, allocator; not per step.
    rollout(room, preset, {0: policy}, [(0, seed + 10_000, e) for e in range(min(args.num_envs, args.episodes))],
            num_envs=args.num_envs, greedy=args.greedy, paths=paths)
    jobs = [(0, seed, e) for e in range(args.episodes)]
    w0, c0 = time.perf_counter(), time.thread_time()
    cols, clock, stats = profile_rollout(room, preset, {0: policy}, jobs, num_envs=args.num_envs, greedy=args.greedy,
                                         paths=paths)
    wall, cpu = 1000 * (time.perf_counter() - w0), 1000 * (time.thread_time() - c0)
    env_steps = int(cols["steps"].sum())
    setup = {"wall_ms": round(clock.wall.pop(SETUP_PHASE), 1), "cpu_ms": round(clock.cpu.pop(SETUP_PHASE), 1)}
    return {
        "checkpoint": name, "room": room.name, "seed": seed, "episodes": len(jobs), "env_steps": env_steps,
        "world_steps": stats["slot_steps"] // stats["slots"], "slots": stats["slots"],
        "mean_episode_steps": round(env_steps / len(jobs), 1),
        "slot_utilization": round(env_steps / stats["slot_steps"], 3),
        "steady_world_steps": stats["steady_world_steps"],
        "steady_s": round(stats["steady_s"], 3), "tail_s": round(stats["tail_s"], 3),
        "per_1000_steps": clock.rows(env_steps / 1000, 2),
        "per_episode": clock.rows(len(jobs), 3),
        "setup": setup,
        # Measured around the whole profiled rollout; the phases (with set-up) add up to it but for the
        # clock's own calls outside them.
        "total_wall_ms": round(wall, 1), "total_cpu_ms": round(cpu, 1),
        "phases_wall_ms": round(sum(clock.wall.values()) + setup["wall_ms"], 1),
        "phases_cpu_ms": round(sum(clock.cpu.values()) + setup["cpu_ms"], 1),
    }

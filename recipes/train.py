"""Train one method (E2E, ToL, FT or a user's curriculum) with discrete actor-critic PPO.

    python -m safenav_recipes.train --method tol --seed 0 --profile quick --out runs/tol-0
    python -m safenav_recipes.train --method tol --seed 0 --profile quick --out runs/tol-0 --resume

Output under --out: config.json, metrics.csv (one row per 6000-step update),
checkpoints/last.pt (every checkpoint_every steps and at every stage end),
checkpoints/stage-<i>-<room>.pt, checkpoints/best-<k>.pt + best.json (the five best
of the last stage by rolling success), and done.json, written last.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from torchrl.collectors import Collector

from safenav.preset import get_preset

from .atomic import write_json
from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .curriculum import METHODS, PROFILES, Curriculum, CurriculumError, load_curriculum  # noqa: F401 (METHODS, PROFILES: re-exported)
from .run_lock import OutFolderError, hold_folder
from .train_config import (  # noqa: F401 (re-exported: the config lives in a torch-free module for a cheap --help)
    ConfigError,
    TrainConfig,
    _bool,
    _field_docs,
    add_arguments,
    config_from_args,
)
from .train_logging import EpisodeStats, RunLog, progress_bar
from .utils_ppo import (
    ResumableEnv,
    TrainingError,
    collection_policy,
    make_loss,
    make_models,
    make_optimizer,
    ppo_update,
)

N_BEST = 5
logging.getLogger("torchrl").setLevel(logging.WARNING)  # its buffer-initialised INFO lines are noise here


def stage_env_seed(seed: int, stage: int) -> int:
    """Seed of stage `stage`'s env: slot k draws its spawns and goals from `default_rng([this, k])`.

    Each stage starts a fresh env, so its episodes are shifted by a large prime per stage; for run seeds
    below that prime, no two (seed, stage) pairs share a stream.
    """
    return seed + 1_000_003 * stage


def stage_torch_seed(seed: int, stage: int) -> int:
    """torch's global seed when stage `stage` starts afresh: the policy's sampled actions and PPO's
    minibatch order (a stage resumed mid-way puts back the saved torch RNG state instead)."""
    return seed * 1000 + stage + 1


_HASH_NEUTRAL = {"learner": "artifact", "returns": "gae", "optimizer_scope": "stage"}
"""Fields added after results were committed: left out of the hash at these values, so old runs keep theirs."""


def config_hash(cfg: TrainConfig, curriculum: Curriculum) -> str:
    """sha256 of the canonical JSON of the config (minus `out`) and the resolved curriculum."""
    d = {k: v for k, v in asdict(cfg).items() if k != "out" and not (k in _HASH_NEUTRAL and _HASH_NEUTRAL[k] == v)}
    d["curriculum"] = curriculum.as_dict()
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def train(cfg: TrainConfig, *, resume: bool = False, quiet: bool = False,
          stop_after: int | None = None, root: str | Path | None = None,
          group: str | None = None) -> dict[str, Any]:
    """Run (or resume) a training run; returns the summary also written to done.json.

    `root`, when given, is the folder that `cfg.out` is relative to (the run records
    `cfg.out` as given, so a results folder can name its runs relative to itself).

    `group` names the run's wandb group (default: the method).

    `stop_after` ends the run early after the first checkpoint at or past that
    step, as a kill would (used by the resume tests). The run folder is locked
    for the whole run: a second writer gets FolderBusy (an OutFolderError).
    """
    cfg.validate()
    with hold_folder(Path(cfg.out) if root is None else Path(root) / cfg.out):
        return _train(cfg, resume=resume, quiet=quiet, stop_after=stop_after, root=root, group=group)


def _train(cfg: TrainConfig, *, resume: bool, quiet: bool, stop_after: int | None,
           root: str | Path | None, group: str | None) -> dict[str, Any]:
    preset = get_preset(cfg.preset)
    n_hidden = len(preset.hidden_layers)
    curriculum = load_curriculum(cfg.method, profile=cfg.profile, frames_per_batch=cfg.frames_per_batch,
                                 n_hidden=n_hidden)
    chash = config_hash(cfg, curriculum)
    out = Path(cfg.out) if root is None else Path(root) / cfg.out
    ckpt_dir = out / "checkpoints"
    state = _resume_state(ckpt_dir / "last.pt", cfg, chash) if resume else None
    if state is not None and (out / "done.json").exists():
        return json.loads((out / "done.json").read_text())  # finished already: nothing to resume
    if not resume and (ckpt_dir / "last.pt").exists():
        raise CheckpointError(f"{out} already holds a run; pass --resume to continue it or pick another --out")
    torch.set_num_threads(cfg.threads)
    run_info = {**asdict(cfg), "config_hash": chash, "curriculum": curriculum.as_dict()}
    write_json(out / "config.json", run_info)
    log = RunLog(out, run_info, resume_step=None if state is None else state["step"], group=group)

    torch.manual_seed(cfg.seed)
    actor_net, critic_net, actor, critic = make_models(preset.sensor.obs_size, preset.hidden_layers,
                                                       preset.n_actions)
    policy = collection_policy(actor_net)
    stats = EpisodeStats(cfg.num_envs)
    best: list[dict] = []
    step = 0
    if state is not None:
        try:
            actor_net.load_state_dict(state["actor"])
            critic_net.load_state_dict(state["critic"])
        except RuntimeError as e:
            raise CheckpointError(f"{ckpt_dir / 'last.pt'}: weights do not fit this run's networks: {e}") from None
        stats.load_state_dict(state["stats"])
        best = state["best"]
        step = state["step"]
        _clean_after_kill(ckpt_dir, best)
    meta = {"preset": preset.name, "obs_size": preset.sensor.obs_size, "n_actions": preset.n_actions,
            "hidden": list(preset.hidden_layers), "method": curriculum.name, "seed": cfg.seed,
            "config_hash": chash}
    pbar = progress_bar(curriculum.total_steps, step, quiet)
    timing = {"collect_s": 0.0, "update_s": 0.0}
    t_run = time.perf_counter()
    steps_run = 0
    last = len(curriculum.stages) - 1
    optim = None

    for i, (stage, (start, end)) in enumerate(zip(curriculum.stages, curriculum.stage_bounds(), strict=True)):
        if step >= end:
            continue
        env = ResumableEnv(stage.room, cfg.num_envs, preset=preset, seed=stage_env_seed(cfg.seed, i),
                           shortest_paths=False)
        optim = make_optimizer(actor_net, critic_net, stage.freeze, cfg, freeze_critic=stage.freeze_critic,
                               previous=optim)
        adv, loss_module = make_loss(actor, critic, cfg)
        mid_stage = step > start
        if mid_stage:
            try:
                env.restore_on_next_reset(state["episodes"])
            except TrainingError as e:
                raise CheckpointError(f"{ckpt_dir / 'last.pt'}: {e}") from None
            optim.load_state_dict(state["optimizer"])
        else:
            stats.new_stage(cfg.num_envs)
            if state is not None and step == state["step"] and cfg.optimizer_scope == "run":
                optim.load_state_dict(state["optimizer"])  # the run's one Adam carries over the stage change
        collector = Collector(env, policy, frames_per_batch=cfg.frames_per_batch, total_frames=end - step,
                              auto_register_policy_transforms=False)
        # The RNG is set after the collector is built, so construction cannot shift it.
        if mid_stage:
            torch.set_rng_state(state["torch_rng"])
        else:
            torch.manual_seed(stage_torch_seed(cfg.seed, i))
        pbar.set_description(f"{curriculum.name} s{cfg.seed} {i}:{stage.room}")
        t0 = time.perf_counter()
        for data in collector:
            t1 = time.perf_counter()
            stats.update(data)
            try:
                losses = ppo_update(data, adv, loss_module, optim, cfg)
            except TrainingError as e:
                collector.shutdown()
                raise TrainingError(f"step {step}, stage {i} ({stage.room}): {e}") from None
            t2 = time.perf_counter()
            step += data.numel()
            steps_run += data.numel()
            timing["collect_s"] += t1 - t0
            timing["update_s"] += t2 - t1
            rates = stats.rates()
            row = {"step": step, "stage": i, "room": stage.room, **rates, **losses,
                   "steps_per_s": data.numel() / (t2 - t0), "collect_s": t1 - t0, "update_s": t2 - t1}
            log.log(row)
            pbar.update(data.numel())
            pbar.set_postfix(success=f"{rates['rolling_success']:.2f}", refresh=False)

            nets = {"meta": {**meta, "stage": i, "room": stage.room, "step": step},
                    "actor": actor_net, "critic": critic_net}
            if i == last and not math.isnan(rates["rolling_success"]):
                best = _keep_best(ckpt_dir, best, step, rates["rolling_success"], nets)
            if step % cfg.checkpoint_every == 0 or step == end:
                extra = {"optimizer": optim.state_dict(), "torch_rng": torch.get_rng_state(),
                         "episodes": env.episode_state(with_actions=step != end), "stats": stats.state_dict(), "best": best,
                         "step": step, "stage_index": i, "config": run_info}
                if step == end:
                    save_checkpoint(ckpt_dir / f"stage-{i}-{Path(stage.room).stem}.pt", **nets, **extra)
                save_checkpoint(ckpt_dir / "last.pt", **nets, **extra)
                if stop_after is not None and step >= stop_after:
                    collector.shutdown()
                    pbar.close()
                    log.close()
                    return {"stopped_at": step}
            t0 = time.perf_counter()
        collector.shutdown()

    pbar.close()
    log.close()
    wall = time.perf_counter() - t_run
    summary = {"method": curriculum.name, "seed": cfg.seed, "profile": cfg.profile, "steps": step,
               "config_hash": chash, "wall_s": wall, "steps_per_s": steps_run / wall if wall else 0.0, **timing,
               "final": stats.rates(), "best": best}
    write_json(out / "done.json", summary)
    return summary


def _resume_state(path: Path, cfg: TrainConfig, chash: str) -> dict | None:
    if not path.exists():
        return None  # killed before the first checkpoint: start from scratch, same result
    state = load_checkpoint(path)
    for key in ("config", "step", "optimizer", "episodes", "torch_rng"):
        if key not in state:
            raise CheckpointError(f"{path}: not a resumable training checkpoint (no {key!r})")
    rng, saved = state["torch_rng"], state["config"]
    if not (isinstance(rng, torch.Tensor) and rng.dtype == torch.uint8) or not isinstance(saved, dict) \
            or not isinstance(state["step"], int) or not isinstance(state["episodes"], dict):
        raise CheckpointError(f"{path}: not a resumable training checkpoint (torch_rng, config, step or "
                              "episodes of the wrong type)")
    if saved.get("config_hash") != chash:
        now = asdict(cfg)
        diff = sorted(k for k in now if k != "out" and saved.get(k) != now[k])
        if saved.get("curriculum") != load_curriculum(
                cfg.method, profile=cfg.profile, frames_per_batch=cfg.frames_per_batch,
                n_hidden=len(get_preset(cfg.preset).hidden_layers)).as_dict():
            diff.append("curriculum")
        detail = ", ".join(f"{k}: checkpoint {saved.get(k)!r} vs now {now.get(k, '(stages)')!r}"
                           for k in diff) or "unknown fields"
        raise CheckpointError(f"{path}: refusing to resume with a different configuration ({detail})")
    return state


def _keep_best(ckpt_dir: Path, best: list[dict], step: int, success: float, payload: dict) -> list[dict]:
    """Keep the N_BEST checkpoints of the last stage with the highest rolling success (earlier wins ties)."""
    if len(best) >= N_BEST and success <= min(b["rolling_success"] for b in best):
        return best
    used = {b["file"] for b in best}
    if len(best) < N_BEST:
        file = next(f"best-{k}.pt" for k in range(1, N_BEST + 1) if f"best-{k}.pt" not in used)
        kept = list(best)
    else:
        worst = min(best, key=lambda b: (b["rolling_success"], -b["step"]))
        file = worst["file"]
        kept = [b for b in best if b is not worst]
    save_checkpoint(ckpt_dir / file, **payload)
    kept.append({"file": file, "step": step, "rolling_success": success})
    kept.sort(key=lambda b: (-b["rolling_success"], b["step"]))
    write_json(ckpt_dir / "best.json", kept)
    return kept


def _clean_after_kill(ckpt_dir: Path, best: list[dict]) -> None:
    """On resume: drop half-written temp files and best files newer than the checkpoint (a run with no kill has none)."""
    for tmp in ckpt_dir.glob(".*.tmp"):
        tmp.unlink()
    write_json(ckpt_dir / "best.json", best)
    keep = {b["file"] for b in best}
    for k in range(1, N_BEST + 1):
        f = ckpt_dir / f"best-{k}.pt"
        if f.name not in keep and f.exists():
            f.unlink()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    args = p.parse_args(argv)
    os.environ.setdefault("WANDB_SILENT", "true")
    try:
        summary = train(config_from_args(args), resume=args.resume, quiet=args.quiet)
    except (ConfigError, CurriculumError, CheckpointError, OutFolderError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: summary[k] for k in ("method", "seed", "steps", "steps_per_s", "final")}, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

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
import ast
import hashlib
import inspect
import json
import logging
import math
import os
import textwrap
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import torch
from torchrl.collectors import Collector

from safenav.preset import get_preset

from .atomic import write_json
from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .curriculum import METHODS, PROFILES, Curriculum, load_curriculum
from .train_logging import EpisodeStats, RunLog, progress_bar
from .utils_ppo import (
    ResumableEnv,
    TrainingError,
    make_buffer,
    make_loss,
    make_models,
    make_optimizer,
    ppo_update,
)

N_BEST = 5
logging.getLogger("torchrl").setLevel(logging.WARNING)  # its buffer-initialised INFO lines are noise here


class ConfigError(ValueError):
    """A training configuration that cannot be run; the message names the field."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run's result (all but `out` go into its hash)."""

    method: str = "e2e"
    """Curriculum: "e2e", "tol", "ft", or the path of a curriculum .toml file."""
    seed: int = 0
    """Seeds the network initialisation, the action sampling and the spawns."""
    profile: str = "quick"
    """Budget scale: "paper" (6M steps in all) or "quick" (1/100, rounded to whole batches)."""
    preset: str = "paper"
    """Agent preset: "paper" (3x64 network) or "released" (the authors' build, 2x64)."""
    num_envs: int = 60
    """Rooms stepped together in one process; must divide frames_per_batch."""
    frames_per_batch: int = 6000
    """Environment steps per PPO update (paper: an update every 6000 steps)."""
    lr: float = 3e-4
    """Actor learning rate (paper: Adam 3e-4)."""
    critic_lr: float = 1e-3
    """Critic learning rate (authors' code: 1e-3; the paper is silent)."""
    gamma: float = 0.99
    """Discount (paper)."""
    gae_lambda: float = 0.95
    """GAE lambda (paper silent; the authors used Monte-Carlo returns, i.e. lambda = 1)."""
    clip: float = 0.2
    """PPO clip epsilon (paper)."""
    epochs: int = 5
    """Passes over each batch (paper silent; authors: 80 full-batch steps)."""
    minibatch: int = 1500
    """Minibatch size; must divide frames_per_batch."""
    entropy_coef: float = 0.01
    """Entropy bonus (authors' code)."""
    value_coef: float = 0.5
    """Critic loss weight (authors' code; separate networks, so it only scales the critic's step)."""
    max_grad_norm: float = 0.5
    """Gradient-norm clip per update (common PPO default; the paper is silent)."""
    reward_scale: float = 0.01
    """Rewards are multiplied by this for the learner only (value targets of order 1); the task is unchanged."""
    freeze_critic: bool = False
    """Freeze the critic's layers too (False = actor only, as the authors' code)."""
    checkpoint_every: int = 120_000
    """Steps between last.pt checkpoints (a multiple of frames_per_batch); stage ends always checkpoint."""
    threads: int = 1
    """torch threads; bit-identical results need the same count (one is also fastest for a 64-wide MLP)."""
    out: str = "runs/train"
    """Output directory (not part of the hash)."""

    def validate(self) -> None:
        try:
            get_preset(self.preset)
        except ValueError as e:
            raise ConfigError(str(e)) from None
        if self.method not in METHODS and not self.method.endswith(".toml"):
            raise ConfigError(f"unknown method {self.method!r}; known methods: {list(METHODS)} "
                             "(or a curriculum .toml file)")
        if self.profile not in PROFILES:
            raise ConfigError(f"unknown profile {self.profile!r}; known profiles: {list(PROFILES)}")
        for name in ("num_envs", "minibatch", "checkpoint_every"):
            div = getattr(self, name)
            base = self.frames_per_batch if name != "checkpoint_every" else None
            if div <= 0:
                raise ConfigError(f"{name} must be positive, got {div}")
            if base is not None and base % div:
                raise ConfigError(f"{name}={div} must divide frames_per_batch={base}")
        if self.checkpoint_every % self.frames_per_batch:
            raise ConfigError(f"checkpoint_every={self.checkpoint_every} is not a multiple of "
                             f"frames_per_batch={self.frames_per_batch}")


def config_hash(cfg: TrainConfig, curriculum: Curriculum) -> str:
    """sha256 of the canonical JSON of the config (minus `out`) and the resolved curriculum."""
    d = {k: v for k, v in asdict(cfg).items() if k != "out"}
    d["curriculum"] = curriculum.as_dict()
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def train(cfg: TrainConfig, *, resume: bool = False, quiet: bool = False,
          stop_after: int | None = None) -> dict[str, Any]:
    """Run (or resume) a training run; returns the summary also written to done.json.

    `stop_after` ends the run early after the first checkpoint at or past that
    step, as a kill would (used by the resume tests).
    """
    cfg.validate()
    preset = get_preset(cfg.preset)
    n_hidden = len(preset.hidden_layers)
    curriculum = load_curriculum(cfg.method, profile=cfg.profile, frames_per_batch=cfg.frames_per_batch,
                                 n_hidden=n_hidden)
    chash = config_hash(cfg, curriculum)
    out = Path(cfg.out)
    ckpt_dir = out / "checkpoints"
    state = _resume_state(ckpt_dir / "last.pt", cfg, chash) if resume else None
    if state is not None and (out / "done.json").exists():
        return json.loads((out / "done.json").read_text())  # finished already: nothing to resume
    if not resume and (ckpt_dir / "last.pt").exists():
        raise CheckpointError(f"{out} already holds a run; pass --resume to continue it or pick another --out")
    torch.set_num_threads(cfg.threads)
    run_info = {**asdict(cfg), "config_hash": chash, "curriculum": curriculum.as_dict()}
    write_json(out / "config.json", run_info)
    log = RunLog(out, run_info, resume_step=None if state is None else state["step"], quiet=quiet)

    torch.manual_seed(cfg.seed)
    actor_net, critic_net, actor, critic = make_models(preset.sensor.obs_size, preset.hidden_layers,
                                                       preset.n_actions)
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
    buffer = make_buffer(cfg.frames_per_batch, cfg.minibatch)
    pbar = progress_bar(curriculum.total_steps, step, quiet)
    timing = {"collect_s": 0.0, "update_s": 0.0}
    t_run = time.perf_counter()
    steps_run = 0
    last = len(curriculum.stages) - 1

    for i, (stage, (start, end)) in enumerate(zip(curriculum.stages, curriculum.stage_bounds(), strict=True)):
        if step >= end:
            continue
        env = ResumableEnv(stage.room, cfg.num_envs, preset=preset, seed=cfg.seed + 1_000_003 * i,
                           shortest_paths=False)
        optim = make_optimizer(actor_net, critic_net, stage.freeze, cfg)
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
        collector = Collector(env, actor, frames_per_batch=cfg.frames_per_batch, total_frames=end - step,
                              auto_register_policy_transforms=False)
        # The RNG is set after the collector is built, so construction cannot shift it.
        if mid_stage:
            torch.set_rng_state(state["torch_rng"])
        else:
            torch.manual_seed(cfg.seed * 1000 + i + 1)
        pbar.set_description(f"{curriculum.name} s{cfg.seed} {i}:{stage.room}")
        t0 = time.perf_counter()
        for data in collector:
            t1 = time.perf_counter()
            stats.update(data)
            try:
                losses = ppo_update(data, adv, loss_module, optim, buffer, cfg)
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


# -- command line --------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    """The train options, shared by this script and `artifact train`."""
    p.add_argument("--method", default="e2e", help=f"one of {list(METHODS)}")
    p.add_argument("--curriculum", metavar="FILE.toml", help="a user curriculum (replaces --method)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", default="quick", help=f"one of {list(PROFILES)}")
    p.add_argument("--preset", default="paper", help="paper or released")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    docs = _field_docs(TrainConfig)
    for f in fields(TrainConfig):
        if f.name in ("method", "seed", "profile", "preset", "out"):
            continue
        flag = "--" + f.name.replace("_", "-")
        help_ = f"{docs.get(f.name, '')} (default {f.default})"
        if f.type in ("bool", bool):
            p.add_argument(flag, type=_bool, default=f.default, metavar="{true,false}", help=help_)
        else:
            p.add_argument(flag, type=type(f.default), default=f.default, help=help_)


def _field_docs(cls) -> dict[str, str]:
    """The one-line docstrings under a dataclass's fields, for --help."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for a, b in zip(body, body[1:], strict=False):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
            docs[a.target.id] = str(b.value.value).replace("%", "%%")
    return docs


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    kw = {f.name: getattr(args, f.name) for f in fields(TrainConfig) if hasattr(args, f.name)}
    if getattr(args, "curriculum", None):
        kw["method"] = args.curriculum
    return replace(TrainConfig(), **kw)


def _bool(s: str) -> bool:
    if s.lower() in ("1", "true", "yes"):
        return True
    if s.lower() in ("0", "false", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {s!r}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    args = p.parse_args(argv)
    os.environ.setdefault("WANDB_SILENT", "true")
    summary = train(config_from_args(args), resume=args.resume, quiet=args.quiet)
    print(json.dumps({k: summary[k] for k in ("method", "seed", "steps", "steps_per_s", "final")}, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

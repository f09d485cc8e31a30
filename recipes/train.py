"""Train one method (E2E, ToL, FT or a user's curriculum) with discrete actor-critic PPO.

This module runs the curriculum: its stages, the logging, the checkpoints and resume. What learns in
each stage is the learner that the config's `engine` names (`--learner authors` sets "direct"; see
safenav_recipes.learner: one protocol, one registry).

    python -m safenav_recipes.train --method tol --seed 0 --profile quick --out runs/tol-0
    python -m safenav_recipes.train --method tol --seed 0 --profile quick --out runs/tol-0 --resume

Output under --out (the layout is safenav_recipes.run_dir's): config.json, metrics.csv
(one row per 6000-step update), checkpoints/last.pt (every checkpoint_every steps and at
every stage end), checkpoints/stage-<i>-<room>.pt, checkpoints/best-<k>.pt + best.json
(the five best of the last stage by rolling success), checkpoints/authors-rule.pt (learners
with the authors' checkpoint rule: the last network it saved), and done.json, written last.
"""

from __future__ import annotations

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

from safenav.preset import get_preset

from .checkpoint import CheckpointError, save_checkpoint
from .curriculum import METHODS, PROFILES, Curriculum, CurriculumError, load_curriculum  # noqa: F401 (METHODS, PROFILES: re-exported)
from .errors import InputError
from .learner import Batch, Learner, StagePlan, learner_class
from .run_dir import N_BEST, RunDir, config_hash  # noqa: F401 (N_BEST: re-exported)
from .train_config import (  # noqa: F401 (re-exported: the config lives in a torch-free module for a cheap --help)
    ArtifactTrainArgs,
    ConfigError,
    TrainArgs,
    TrainConfig,
    parse_args,
)
from .train_logging import AuthorsRule, EpisodeStats, RunLog, progress_bar
from .utils_ppo import TrainingError, make_networks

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
    with RunDir(Path(cfg.out) if root is None else Path(root) / cfg.out).lock() as run:
        return _train(cfg, run, resume=resume, quiet=quiet, stop_after=stop_after, group=group)


def _train(cfg: TrainConfig, run: RunDir, *, resume: bool, quiet: bool, stop_after: int | None,
           group: str | None) -> dict[str, Any]:
    """Set up (or resume) the run; then per stage a learner (`cfg.engine`'s); per update log, best-k and
    checkpoint."""
    preset = get_preset(cfg.preset, robot=cfg.robot)
    curriculum = load_curriculum(cfg.method, profile=cfg.profile, frames_per_batch=cfg.frames_per_batch,
                                 n_hidden=len(preset.hidden_layers))
    chash = config_hash(cfg, curriculum)
    state = _previous_state(run, cfg, curriculum, chash, resume)
    if state is not None and run.is_done():
        return run.read_done()  # finished already: nothing to resume
    torch.set_num_threads(cfg.threads)
    run_info = {**asdict(cfg), "config_hash": chash, "curriculum": curriculum.as_dict()}
    run.write_config(run_info)
    log = RunLog(run.path, run_info, resume_step=None if state is None else state["step"], group=group)

    torch.manual_seed(cfg.seed)
    actor_net, critic_net = make_networks(preset.sensor.obs_size, preset.hidden_layers, preset.n_actions)
    make_learner = learner_class(cfg.engine)
    stats = EpisodeStats(cfg.num_envs)
    best, step = _resume_networks(run, state, actor_net, critic_net, stats)
    threshold = cfg.rule_success_e2e if len(curriculum.stages) == 1 else cfg.rule_success_curriculum
    rule = _resume_rule(run, state, threshold, curriculum.stage_bounds()[-1][0])
    meta = {"preset": preset.name, "obs_size": preset.sensor.obs_size, "n_actions": preset.n_actions,
            "hidden": list(preset.hidden_layers), "method": curriculum.name, "seed": cfg.seed,
            "config_hash": chash}
    progress = _Progress(progress_bar(curriculum.total_steps, step, quiet))
    last, learner = len(curriculum.stages) - 1, None

    for i, (stage, (start, end)) in enumerate(zip(curriculum.stages, curriculum.stage_bounds(), strict=True)):
        if step >= end:
            continue
        plan = StagePlan(preset, stage.room, stage.freeze, stage.freeze_critic,
                         env_seed=stage_env_seed(cfg.seed, i), torch_seed=stage_torch_seed(cfg.seed, i),
                         frames=end - step)
        learner = make_learner(cfg, plan, actor_net, critic_net, learner)
        _resume_stage(run, cfg, state, step, start, learner, stats)
        stage_rule = rule if i == last else None
        progress.pbar.set_description(f"{curriculum.name} s{cfg.seed} {i}:{stage.room}")
        progress.start()
        for _ in range(plan.frames // cfg.frames_per_batch):
            batch = learner.collect()
            progress.collected()
            ended = stats.update_arrays(batch.reward, batch.done, batch.success, batch.collision)
            nets = {"meta": {**meta, "stage": i, "room": stage.room, "step": step},
                    "actor": actor_net, "critic": critic_net}
            # The rule sees each episode when it ends: those that end before the batch's last step with the
            # networks that collected it, those at its last step after the update (their loop updates first).
            t_last = batch.reward.shape[1] - 1
            _apply_rule(run, stage_rule, [o for t, o in ended if t < t_last], step, nets)
            losses = _update(learner, batch, f"step {step}, stage {i} ({stage.room})")
            step += batch.steps
            rates = stats.rates()
            log.log({"step": step, "stage": i, "room": stage.room, **rates, **losses,
                     **progress.updated(batch.steps)})
            progress.pbar.set_postfix(success=f"{rates['rolling_success']:.2f}", refresh=False)
            nets = {"meta": {**meta, "stage": i, "room": stage.room, "step": step},
                    "actor": actor_net, "critic": critic_net}
            _apply_rule(run, stage_rule, [o for t, o in ended if t == t_last], step, nets)
            if i == last and not math.isnan(rates["rolling_success"]):
                best = run.keep_best(best, step, rates["rolling_success"], nets)
            if step % cfg.checkpoint_every == 0 or step == end:
                _checkpoint(run, nets, learner, stats, best, run_info, i, stage.room, step, end, stage_rule)
                if stop_after is not None and step >= stop_after:
                    learner.close()
                    progress.pbar.close()
                    log.close()
                    return {"stopped_at": step}
            progress.start()
        learner.close()

    progress.pbar.close()
    log.close()
    summary = {"method": curriculum.name, "seed": cfg.seed, "profile": cfg.profile, "steps": step,
               "config_hash": chash, **progress.summary(), "final": stats.rates(), "best": best}
    if rule is not None:
        summary["authors_rule"] = {**rule.summary(), "file": run.rule.name if rule.saved else None}
    run.write_done(summary)
    return summary


def _previous_state(run: RunDir, cfg: TrainConfig, curriculum: Curriculum, chash: str,
                    resume: bool) -> dict | None:
    """The checkpoint to go on from, None to start afresh; a folder that holds a run needs `resume`."""
    if resume:
        return run.resume_state(cfg, curriculum, chash)
    if run.last.exists():
        raise CheckpointError(f"{run.path} already holds a run; pass --resume to continue it or pick another --out")
    return None


def _resume_networks(run: RunDir, state: dict | None, actor_net: torch.nn.Module, critic_net: torch.nn.Module,
                     stats: EpisodeStats) -> tuple[list[dict], int]:
    """Put back the checkpoint's networks and episode statistics; the best-k list and the step to go on from."""
    if state is None:
        return [], 0
    try:
        actor_net.load_state_dict(state["actor"])
        critic_net.load_state_dict(state["critic"])
    except RuntimeError as e:
        raise CheckpointError(f"{run.last}: weights do not fit this run's networks: {e}") from None
    stats.load_state_dict(state["stats"])
    run.clean_after_kill(state["best"])
    return state["best"], state["step"]


def _resume_rule(run: RunDir, state: dict | None, threshold: float | None, last_start: int) -> AuthorsRule | None:
    """The authors' rule of the last stage (None when the learner has none), as the checkpoint left it.

    Its file is put back as the checkpoint knew it: rewritten from the network the rule's state holds, or
    removed when the rule had saved none by then (a kill can fall between a save and the next checkpoint).
    """
    if threshold is None:
        return None
    rule = AuthorsRule(threshold)
    if state is not None and state["step"] > last_start and state.get("authors_rule") is not None:
        rule.load_state_dict(state["authors_rule"])
    if state is not None:
        if rule.saved is not None:
            save_checkpoint(run.rule, **rule.payload())
        elif run.rule.exists():
            run.rule.unlink()
    return rule


def _apply_rule(run: RunDir, rule: AuthorsRule | None, outcomes: list[int], step: int, nets: dict[str, Any]) -> None:
    """Feed ended episodes to the authors' rule; when it saves, write its file (atomically) with `nets`."""
    if rule is None or not outcomes:
        return
    fired = rule.observe(outcomes)
    if fired is not None:
        save_checkpoint(run.rule, **rule.save(*fired, step, nets))


def _resume_stage(run: RunDir, cfg: TrainConfig, state: dict | None, step: int, start: int, learner: Learner,
                  stats: EpisodeStats) -> None:
    """Set up a stage's learner and statistics: mid-way from the checkpoint, or afresh (with a run-wide
    Adam carried over)."""
    if step > start:
        try:
            learner.load_state(state)
        except TrainingError as e:
            raise CheckpointError(f"{run.last}: {e}") from None
        return
    stats.new_stage(cfg.num_envs)
    if state is not None and step == state["step"] and cfg.optimizer_scope == "run":
        learner.load_state({"optimizer": state["optimizer"]})  # the run's one Adam goes on over the change


def _update(learner: Learner, batch: Batch, where: str) -> dict[str, float]:
    """One PPO update; a failed one closes the learner and names the step and stage."""
    try:
        return learner.update(batch)
    except TrainingError as e:
        learner.close()
        raise TrainingError(f"{where}: {e}") from None


def _checkpoint(run: RunDir, nets: dict[str, Any], learner: Learner, stats: EpisodeStats, best: list[dict],
                run_info: dict[str, Any], stage: int, room: str, step: int, end: int,
                rule: AuthorsRule | None) -> None:
    """last.pt with all that --resume needs (and the stage's own file at its end)."""
    extra = {} if rule is None else {"authors_rule": rule.state_dict()}
    run.save(nets, {**learner.state(), "stats": stats.state_dict(), "best": best, "step": step,
                    "stage_index": stage, "config": run_info, **extra},
             stage_end=(stage, room) if step == end else None)


class _Progress:
    """The progress bar and the timing columns: per update the collection and update seconds, and their sums."""

    def __init__(self, pbar):
        self.pbar, self.t_run, self.steps_run = pbar, time.perf_counter(), 0
        self.collect_s = self.update_s = 0.0

    def start(self) -> None:
        self.t0 = time.perf_counter()  # checkpoint writes fall between updates, outside both phases

    def collected(self) -> None:
        self.t1 = time.perf_counter()

    def updated(self, steps: int) -> dict[str, float]:
        t2 = time.perf_counter()
        self.steps_run += steps
        self.collect_s += self.t1 - self.t0
        self.update_s += t2 - self.t1
        self.pbar.update(steps)
        return {"steps_per_s": steps / (t2 - self.t0), "collect_s": self.t1 - self.t0, "update_s": t2 - self.t1}

    def summary(self) -> dict[str, float]:
        wall = time.perf_counter() - self.t_run
        return {"wall_s": wall, "steps_per_s": self.steps_run / wall if wall else 0.0,
                "collect_s": self.collect_s, "update_s": self.update_s}


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("WANDB_SILENT", "true")
    try:
        args = parse_args(argv, prog="python -m safenav_recipes.train", description=__doc__)
        summary = train(args.train_config(), resume=args.resume, quiet=args.quiet)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: summary[k] for k in ("method", "seed", "steps", "steps_per_s", "final")}, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A run that starts from another run's shared curriculum prefix, exactly.

Two curricula whose first stages are the same (the same rooms, steps and freezes) train the same run through
those stages when everything else is the same: a run's seeds depend on its seed and stage index only
(train.stage_env_seed, train.stage_torch_seed), each stage starts a fresh env, and a stage boundary is a
checkpoint that training resumes from bit for bit. ToL as the authors' code ran it and FT are such a pair:
their first freeze never ran, so both are one run through baseEnv and intEnv. `start_from_prefix` gives the
second run the first's checkpoint at the end of the last shared stage (and its stage checkpoints and
metrics rows before it), relabelled as the second run's, and training goes on from there by --resume. On
one CPU type and numerics the result is the run trained from scratch, bit for bit (tests/test_shared_prefix.py);
it costs only the stages after the prefix, and ToL against FT becomes a paired comparison of the freeze alone.
"""

from __future__ import annotations

import csv
from typing import Any

from .checkpoint import load_checkpoint, save_checkpoint
from .curriculum import Curriculum, Stage
from .errors import InputError
from .run_dir import RunDir
from .train_config import TrainConfig

RUN_LABELS = ("out", "method", "config_hash", "curriculum")
"""What a run's config says about which run it is, beside its settings: left out when two runs' settings
are compared, and rewritten when one's prefix is given to the other."""


class PrefixError(InputError):
    """A prefix that cannot be shared: the runs differ in a setting or in the stages they share."""


def _stage_key(stage: Stage, cfg: TrainConfig) -> tuple:
    critic = cfg.freeze_critic if stage.freeze_critic is None else stage.freeze_critic
    return stage.room, stage.steps, tuple(stage.freeze), bool(critic) and bool(stage.freeze)


def shared_stages(a: Curriculum, b: Curriculum, cfg: TrainConfig) -> int:
    """How many leading stages two curricula share, as the same run trains them (a frozen critic counts only
    where layers are frozen); fewer than both have, so that each run keeps a stage of its own."""
    n = 0
    for x, y in zip(a.stages[:-1], b.stages[:-1], strict=False):
        if _stage_key(x, cfg) != _stage_key(y, cfg):
            break
        n += 1
    return n


def start_from_prefix(source: RunDir, target: RunDir, stages: int, run_info: dict[str, Any],
                      curriculum: Curriculum) -> int:
    """Give `target` (no checkpoint yet) the first `stages` stages of `source`; the step it goes on from.

    `run_info` is the target's config as training writes it (asdict(cfg), config_hash, curriculum). The
    source's checkpoint at the end of stage `stages - 1` must hold the same settings and the same stages.
    """
    if target.last.exists():
        raise PrefixError(f"{target.path} holds a run already; a prefix is given to a run that has not started")
    end = sum(s.steps for s in curriculum.stages[:stages])
    boundary = source.stage(stages - 1, curriculum.stages[stages - 1].room)
    state = load_checkpoint(boundary)
    theirs, ours = state["config"], run_info
    differ = sorted(k for k in set(theirs) | set(ours) if k not in RUN_LABELS and theirs.get(k) != ours.get(k))
    if differ:
        raise PrefixError(f"{boundary}: its run differs in {', '.join(differ)}; only the curricula may differ")
    if theirs["curriculum"]["stages"][:stages] != ours["curriculum"]["stages"][:stages] or state["step"] != end:
        raise PrefixError(f"{boundary}: its first {stages} stages are not {target.path.name}'s")
    labels = {"method": curriculum.name, "config_hash": ours["config_hash"]}
    for i, stage in enumerate(curriculum.stages[:stages]):
        saved = load_checkpoint(source.stage(i, stage.room))
        payload = {**saved, "meta": {**saved["meta"], **labels}, "config": ours}
        save_checkpoint(target.stage(i, stage.room), **payload)
    save_checkpoint(target.last, **{**state, "meta": {**state["meta"], **labels}, "config": ours})
    with open(source.metrics, newline="") as f:
        rows = [r for r in csv.reader(f)]
    header, body = rows[0], [r for r in rows[1:] if int(r[0]) <= end]
    with open(target.metrics, "w", newline="") as f:
        csv.writer(f).writerows([header, *body])
    return end


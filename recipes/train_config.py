"""The training configuration and its command-line options, without torch.

Kept apart from safenav_recipes.train so that building the `artifact train` parser
(and `--help`) does not import torch; safenav_recipes.train re-exports every name.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import math
import textwrap
from dataclasses import dataclass, fields, replace

from .curriculum import METHODS, PROFILES
from .errors import InputError
from .learners import LEARNERS, learner_overrides


class ConfigError(InputError):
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
    """Agent preset: "paper" (3x64 network), "paper-normalised" (its other progress unit) or "released" (2x64)."""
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
    learner: str = "artifact"
    """Named learner the PPO settings start from (recipes/learners.py): "artifact" or "authors"."""
    returns: str = "gae"
    """Advantages: "gae" (GAE, normalised per minibatch) or "mc" (the authors': normalised Monte-Carlo returns)."""
    gae_lambda: float = 0.95
    """GAE lambda (paper silent; the authors used Monte-Carlo returns, i.e. lambda = 1); unused with returns="mc"."""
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
    """Gradient-norm clip per update (common PPO default; the paper is silent); 0 = no clipping."""
    reward_scale: float = 0.01
    """Rewards are multiplied by this for the learner only (value targets of order 1); the task is unchanged."""
    freeze_critic: bool = False
    """Freeze the critic's layers too (False = actor only); a stage's own freeze_critic overrides it."""
    optimizer_scope: str = "stage"
    """"stage": a fresh Adam per stage over the trainable parameters; "run": one Adam for the whole curriculum (the authors')."""
    checkpoint_every: int = 120_000
    """Steps between last.pt checkpoints (a multiple of frames_per_batch); stage ends always checkpoint."""
    threads: int = 1
    """torch threads; bit-identical results need the same count (one is also fastest for a 64-wide MLP)."""
    out: str = "runs/train"
    """Output directory (not part of the hash)."""

    def __post_init__(self) -> None:
        self.validate()  # a config that exists is a config that can run

    def validate(self) -> None:
        """Refuse any field out of its range with one error naming it (run whenever a config is built)."""
        def num(ok, rng, integer=False):  # a numeric field's rule: a test and its range in words
            return ("an integer" if integer else "a finite number", ok, rng)

        # One row per field; a new field gets its row here.
        rules = {
            "seed": num(lambda v: v >= 0, ">= 0", integer=True),
            "num_envs": num(lambda v: v >= 1, ">= 1", integer=True),
            "frames_per_batch": num(lambda v: v > 0, "> 0", integer=True),
            "lr": num(lambda v: v > 0, "> 0"),
            "critic_lr": num(lambda v: v > 0, "> 0"),
            "gamma": num(lambda v: 0 < v <= 1, "in (0, 1]"),
            "gae_lambda": num(lambda v: 0 <= v <= 1, "in [0, 1]"),
            "clip": num(lambda v: v > 0, "> 0"),
            "epochs": num(lambda v: v >= 1, ">= 1", integer=True),
            "minibatch": num(lambda v: v >= 1, ">= 1", integer=True),
            "entropy_coef": num(lambda v: v >= 0, ">= 0"),
            "value_coef": num(lambda v: v >= 0, ">= 0"),
            "max_grad_norm": num(lambda v: v >= 0, ">= 0 (0 = no clipping)"),
            "reward_scale": num(lambda v: v > 0, "> 0"),
            "checkpoint_every": num(lambda v: v > 0, "> 0", integer=True),
            "threads": num(lambda v: v >= 1, ">= 1", integer=True),
        }
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in rules:
                kind, ok, rng = rules[f.name]
                typed = isinstance(v, int) if kind == "an integer" else \
                    isinstance(v, int | float) and math.isfinite(v)
                if isinstance(v, bool) or not typed or not ok(v):
                    raise ConfigError(f"{f.name} must be {kind} {rng}, got {v!r}")
            elif isinstance(f.default, bool) and not isinstance(v, bool):
                raise ConfigError(f"{f.name} must be true or false, got {v!r}")
            elif isinstance(f.default, str) and not (isinstance(v, str) and v):
                raise ConfigError(f"{f.name} must be a non-empty string, got {v!r}")
        # Imported here, not at module level: --help stays free of the simulator's packages.
        from safenav.preset import get_preset

        try:
            get_preset(self.preset)
        except ValueError as e:
            raise ConfigError(str(e)) from None
        if self.method not in METHODS and not self.method.endswith(".toml"):
            raise ConfigError(f"unknown method {self.method!r}; known methods: {list(METHODS)} "
                             "(or a curriculum .toml file)")
        if self.profile not in PROFILES:
            raise ConfigError(f"unknown profile {self.profile!r}; known profiles: {list(PROFILES)}")
        for name in ("num_envs", "minibatch"):
            if self.frames_per_batch % getattr(self, name):
                raise ConfigError(f"{name}={getattr(self, name)} must divide frames_per_batch={self.frames_per_batch}")
        if self.checkpoint_every % self.frames_per_batch:
            raise ConfigError(f"checkpoint_every={self.checkpoint_every} is not a multiple of "
                             f"frames_per_batch={self.frames_per_batch}")
        for name, known in (("learner", tuple(LEARNERS)), ("returns", ("gae", "mc")),
                            ("optimizer_scope", ("stage", "run"))):
            if getattr(self, name) not in known:
                raise ConfigError(f"{name} must be one of {list(known)}, got {getattr(self, name)!r}")


# -- command line --------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    """The train options, shared by this script and `artifact train`."""
    p.add_argument("--method", default="e2e", help=f"one of {list(METHODS)}")
    p.add_argument("--curriculum", metavar="FILE.toml", help="a user curriculum (replaces --method)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", default="quick", help=f"one of {list(PROFILES)}")
    p.add_argument("--preset", default="paper", help="paper, paper-normalised or released")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    docs = _field_docs(TrainConfig)
    for f in fields(TrainConfig):
        if f.name in ("method", "seed", "profile", "preset", "out"):
            continue
        flag = "--" + f.name.replace("_", "-")
        help_ = f"{docs.get(f.name, '')} (default {f.default}, or the --learner's setting)"
        # default None: config_from_args tells a flag the user gave from the --learner's setting
        if f.type in ("bool", bool):
            p.add_argument(flag, type=_bool, default=None, metavar="{true,false}", help=help_)
        else:
            p.add_argument(flag, type=type(f.default), default=None, help=help_)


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
    kw = {f.name: getattr(args, f.name) for f in fields(TrainConfig) if getattr(args, f.name, None) is not None}
    if getattr(args, "curriculum", None):
        kw["method"] = args.curriculum
    try:
        base = learner_overrides(kw.get("learner", "artifact"))
    except ValueError as e:
        raise ConfigError(str(e)) from None
    return replace(TrainConfig(), **{**base, **kw})


def _bool(s: str) -> bool:
    if s.lower() in ("1", "true", "yes"):
        return True
    if s.lower() in ("0", "false", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {s!r}")

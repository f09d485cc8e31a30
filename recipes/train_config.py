"""The training configuration and its command line, without torch.

Kept apart from safenav_recipes.train so that parsing the train options (and `--help`)
does not import torch; safenav_recipes.train re-exports every name. The command line is
TrainConfig itself, read by tyro: a field's docstring is its flag's help.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Annotated, Optional

import tyro
from tyro.constructors import ConstructorRegistry, PrimitiveConstructorSpec, PrimitiveTypeInfo

from .curriculum import METHODS, PROFILES
from .errors import InputError
from .learner import ENGINES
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
    engine: str = "torchrl"
    """The learner's implementation, by its name in recipes/learner.py's ENGINES: "torchrl": TorchRL's
    Collector and ClipPPOLoss; "direct": a plain collection loop and a hand-written update (the same
    algorithm, other float rounding, faster: docs/speed.md; Monte-Carlo returns only)."""
    rule_success_e2e: Optional[float] = None  # noqa: UP045 (tyro: see TrainArgs.curriculum)
    """The authors' checkpoint rule for a one-stage run: checkpoints/authors-rule.pt is the last network saved when
    the success over the last 100 ended episodes, checked every 100 episodes, is at least this and the best so far."""
    rule_success_curriculum: Optional[float] = None  # noqa: UP045
    """The same rule's threshold for a curriculum of several stages (checked in its last stage)."""
    checkpoint_every: int = 120_000
    """Steps between last.pt checkpoints (a multiple of frames_per_batch); stage ends always checkpoint."""
    threads: int = 1
    """torch threads; bit-identical results need the same count (one is also fastest for a 64-wide MLP)."""
    # Optional, not `str | None`, for tyro (see TrainArgs.curriculum); not a command-line flag.
    robot: Annotated[Optional[str], tyro.conf.Suppress] = None  # noqa: UP045
    """The robot: a shipped robot's name or a robot folder (safenav.robots); None = the preset's robot.
    Left out of the hash when None, so the runs made before the field keep their hashes."""
    out: Annotated[str, tyro.conf.Suppress] = "runs/train"
    """Output directory (not part of the hash); on the command line the required --out of TrainArgs."""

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
            if f.name in ("rule_success_e2e", "rule_success_curriculum"):
                if v is not None and (isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= v <= 1):
                    raise ConfigError(f"{f.name} must be a number in [0, 1] or None (no rule), got {v!r}")
            elif f.name in rules:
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
            get_preset(self.preset, robot=self.robot)
        except ValueError as e:
            raise ConfigError(f"robot: {e}" if self.robot is not None else str(e)) from None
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
                            ("optimizer_scope", ("stage", "run")), ("engine", tuple(ENGINES))):
            if getattr(self, name) not in known:
                raise ConfigError(f"{name} must be one of {list(known)}, got {getattr(self, name)!r}")
        if self.engine == "direct" and self.returns != "mc":
            raise ConfigError("engine 'direct' runs the authors' update (returns 'mc', full-batch steps); "
                              f"returns {self.returns!r} needs engine 'torchrl'")


# -- command line --------------------------------------------------------------


@dataclass(frozen=True)
class TrainArgs:
    """The train options: TrainConfig's fields as flags (--num-envs for num_envs), and what is not config."""

    out: str
    """Output directory (not part of the hash)."""
    config: Annotated[TrainConfig, tyro.conf.arg(name=""), tyro.conf.FlagConversionOff]
    # Optional, not `str | None`: tyro checks a typing.Union default itself, a `|` union through typeguard,
    # whose import alone would double the time --help takes.
    curriculum: Annotated[Optional[str], tyro.conf.arg(metavar="FILE.toml")] = None  # noqa: UP045
    """A user curriculum .toml file (replaces --method)."""
    resume: tyro.conf.FlagCreatePairsOff[bool] = False
    """Continue the run in --out from its last checkpoint."""
    quiet: tyro.conf.FlagCreatePairsOff[bool] = False
    """No progress bar."""

    def train_config(self) -> TrainConfig:
        """The run's config: the flags, --curriculum as its method and --out as its folder."""
        return replace(self.config, out=self.out, **({"method": self.curriculum} if self.curriculum else {}))


@dataclass(frozen=True)
class ArtifactTrainArgs(TrainArgs):
    """`artifact train`'s options: the train options and the output format."""

    json: tyro.conf.FlagCreatePairsOff[bool] = False
    """Print the run summary as one JSON object."""


USAGE_NOTE = ("The PPO defaults shown are --learner artifact's; --learner authors starts from the authors' "
              "settings instead (recipes/learners.py), and any flag given as well overrides that one field.")

_BOOLS = ConstructorRegistry()


@_BOOLS.primitive_rule
def _bool_values(info: PrimitiveTypeInfo) -> PrimitiveConstructorSpec | None:
    """A config bool takes a value, as in `--freeze-critic true` (1/0 and yes/no work as well)."""
    if info.type is not bool:
        return None
    return PrimitiveConstructorSpec(nargs=1, metavar="{true,false}", instance_from_str=lambda a: _bool(a[0]),
                                    is_instance=lambda v: isinstance(v, bool),
                                    str_from_instance=lambda v: [str(v).lower()])


def parse_args(argv: Sequence[str] | None = None, *, prog: str, description: str,
               command: type[TrainArgs] = TrainArgs) -> TrainArgs:
    """Parse the train options; ConfigError names the first field out of its range.

    A --learner sets the defaults of the PPO flags, so it is read first and the other flags
    parsed over its settings (the run's config and hash record the resolved values).
    """
    pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    pre.add_argument("--learner", default="artifact")
    argv = list(sys.argv[1:] if argv is None else argv)
    learner = pre.parse_known_args(argv)[0].learner
    try:
        overrides = learner_overrides(learner)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    # Building a TrainConfig checks its preset, which loads the simulator's packages: --help (which shows
    # the artifact learner's defaults, as the note says) and the default learner go without one.
    default = tyro.MISSING_NONPROP
    if learner != "artifact" and not {"-h", "--help"} & set(argv):
        default = command(out=tyro.MISSING, config=TrainConfig(**overrides))
    # tyro reports a bad token (an int that is not one, a missing --out) itself and exits 2; a ConfigError
    # from TrainConfig's checks comes through as raised (the flattened config is built as part of the root),
    # so the caller prints it as one line (tests/test_bad_input.py holds it to that).
    return tyro.cli(command, args=argv, prog=prog, description=f"{description}\n{USAGE_NOTE}", default=default,
                    registry=_BOOLS)


def _bool(s: str) -> bool:
    if s.lower() in ("1", "true", "yes"):
        return True
    if s.lower() in ("0", "false", "no"):
        return False
    raise ValueError(f"expected true or false, got {s!r}")

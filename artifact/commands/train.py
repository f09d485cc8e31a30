"""`artifact train --method {e2e,tol,ft} --seed N --profile {quick,paper} --out DIR [--resume]`: PPO training.

The same options as `python -m safenav_recipes.train`; see that module for the
output layout. Exit 2 on bad input (unknown method, room or profile, a budget
that is not whole batches, a corrupted or mismatched checkpoint), 1 when
training itself fails (a non-finite loss); earlier checkpoints are left intact.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from safenav_artifact.errors import EXIT_FAILED


def add_parser(sub, name: str) -> None:
    # Every argument goes on to the train options' own parser (tyro, in run), which also answers --help:
    # with no prefix character argparse takes nothing here for an option of its own, not even -h.
    p = sub.add_parser(name, help="train E2E, ToL or FT with PPO", description=__doc__, add_help=False,
                       prefix_chars="\0", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("options", nargs=argparse.REMAINDER, help="the train options; see artifact train --help")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_recipes.train_config import ArtifactTrainArgs, parse_args  # torch-free: --help stays fast

    opts = parse_args(args.options, prog="artifact train", description=__doc__, command=ArtifactTrainArgs)

    from safenav_recipes.train import train
    from safenav_recipes.utils_ppo import TrainingError

    try:
        cfg = opts.train_config()
        summary = train(cfg, resume=opts.resume, quiet=opts.quiet)
    except TrainingError as e:
        print(f"error: training stopped: {e}", file=sys.stderr)
        return EXIT_FAILED
    if opts.json:
        print(json.dumps(summary, sort_keys=True, default=float))
    else:
        f = summary["final"]
        print(f"{summary['method']} seed {summary['seed']}: {summary['steps']} steps in {summary['wall_s']:.0f} s "
              f"({summary['steps_per_s']:.0f} steps/s); last-stage rolling success {f['rolling_success']:.2f}, "
              f"collision {f['rolling_collision']:.2f}; output in {cfg.out}")
        from safenav_artifact.tracking import sync_hint

        hint = sync_hint(Path(cfg.out))
        if hint:
            print(hint, file=sys.stderr)
    return 0

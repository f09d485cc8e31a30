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
    from safenav_recipes.train_config import add_arguments  # torch-free: --help stays fast

    p = sub.add_parser(name, help="train E2E, ToL or FT with PPO", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.add_argument("--json", action="store_true", help="print the run summary as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_recipes.train import config_from_args, train
    from safenav_recipes.utils_ppo import TrainingError

    try:
        cfg = config_from_args(args)
        summary = train(cfg, resume=args.resume, quiet=args.quiet)
    except TrainingError as e:
        print(f"error: training stopped: {e}", file=sys.stderr)
        return EXIT_FAILED
    if args.json:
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

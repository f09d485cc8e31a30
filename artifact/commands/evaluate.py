"""`artifact evaluate`: the paper's test protocol (rooms x seeds x episodes) for one or more checkpoints."""

from __future__ import annotations

import argparse

from safenav_recipes.evaluate import add_arguments


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="success / collision / timeout rates and path deviation per room",
                       description=__doc__)
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav_recipes.evaluate import run_from_args

    run_from_args(args)  # bad input raises an InputError: exit 2 (cli.main)
    return 0

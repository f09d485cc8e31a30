"""`artifact evaluate`: the paper's test protocol (rooms x seeds x episodes) for one or more checkpoints."""

from __future__ import annotations

import argparse

from safenav_recipes.evaluate import add_arguments

from ..cli import BadInput


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="success / collision / timeout rates and path deviation per room",
                       description=__doc__)
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from safenav.room import RoomFileError
    from safenav_recipes.evaluate import run_from_args
    from safenav_recipes.evaluation import EvaluationError

    try:
        run_from_args(args)
    except (EvaluationError, RoomFileError) as e:
        raise BadInput(str(e)) from None
    return 0

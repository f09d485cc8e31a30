"""The `artifact` command line: one subcommand per module in safenav_artifact.commands.

Exit codes: 0 success, 1 a run that failed (a check that did not pass, a step
that raised), 2 bad input (unknown room, malformed file, wrong sizes): any
`InputError` (safenav.errors), whichever module raised it, and nothing else.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from safenav_artifact.errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, BadInput, InputError

# Each entry: subcommand name -> module under safenav_artifact.commands that
# defines `add_parser(subparsers)` and `run(args) -> int`.
COMMANDS = {
    "envs": "envs",
    "train": "train",
    "export-onnx": "export_onnx",
    "evaluate": "evaluate",
    "verify": "verify",
    "bench": "bench",
    "reproduce-all": "reproduce_all",
    "compare": "compare",
    "summarize": "summarize",
    "numerics": "numerics",
    "weights": "weights",
    "show-episode": "show_episode",
}

__all__ = ["COMMANDS", "EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT", "BadInput", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="artifact",
        description="Reproducibility artifact for 'Curriculum Learning for Safe Mapless Navigation' (SAC '22).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module in COMMANDS.items():
        importlib.import_module(f"safenav_artifact.commands.{module}").add_parser(sub, name)
    return parser


def main(argv: list[str] | None = None) -> int:
    warnings.filterwarnings("ignore", module="sapien._vulkan_tricks")
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as e:  # the one place bad input becomes exit code 2
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`artifact ... | head`): no traceback; stdout is pointed at /dev/null so
        # that the interpreter's own flush at exit does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())

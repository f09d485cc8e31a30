"""Exit codes of the `artifact` command line, and its name for the error that means "bad input".

`BadInput` is safenav's `InputError`, the base class every module derives its own
input errors from (RoomFileError, ConfigError, CheckpointError, ...); safenav_artifact.cli
maps any of them to EXIT_BAD_INPUT in one place. A module of its own, not cli.py, so that
`python -m safenav_artifact.cli` and the `artifact` script see one and the same class.
"""

from safenav_recipes.errors import InputError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2

BadInput = InputError
"""Raised for input the user must fix; the CLI prints it and exits with 2."""

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT", "BadInput", "InputError"]

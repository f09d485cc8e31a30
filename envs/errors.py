"""The base class of every error that means "the input is wrong, fix it and run again".

Defined here, in the lowest layer, so that the environments, the recipes and the
command line share one class: each module raises its own subclass (RoomFileError,
ConfigError, CheckpointError, ...), and `artifact` maps any of them to exit code 2 in
one place (safenav_artifact.cli.main). Anything else is a failure or a bug, not bad input.
"""

from __future__ import annotations


class InputError(ValueError):
    """Input the user must fix: a file, a name or a value; the one-line message names the field or file.

    A ValueError, so code that catches ValueError for these keeps working.
    """

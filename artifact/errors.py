"""Exit codes of the `artifact` command line, and the error that means "bad input".

In a module of its own (not cli.py), so that `python -m safenav_artifact.cli` and the
`artifact` script see one and the same class.
"""

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class BadInput(Exception):
    """Raised for input the user must fix; the CLI prints it and exits with 2."""

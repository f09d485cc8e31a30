"""The one exception the verification module raises for input the user must fix."""

from __future__ import annotations


class VerificationInputError(ValueError):
    """A malformed property file, an unsupported network operator or mismatched sizes.

    The message names what to fix (the operator, the dimensions or the line); the
    `artifact verify` command turns it into a BadInput (exit code 2).
    """

"""The one exception the verification module raises for input the user must fix."""

from __future__ import annotations

from ..errors import InputError


class VerificationInputError(InputError):
    """A malformed property file, an unsupported network operator or mismatched sizes.

    The message names what to fix (the operator, the dimensions or the line); the
    `artifact` command line exits with code 2 on it.
    """

"""The one error a run's composition raises for what it was given (an endpoint that does not
parse, a port taken, a run not found): the command line says it in one line, exit status 2."""

from __future__ import annotations

__all__ = ["RunInputError"]


class RunInputError(Exception):
    """What a run was given cannot be flown or served; the message is the whole reason."""

"""The one exception family of fallplan.

Every error a user can cause is a :class:`FallplanError`; its message names the file, the field
and the offending value, so the CLI can print it as a single line.
"""

from __future__ import annotations


class FallplanError(Exception):
    """Base class of every error fallplan raises on bad input or an unsolvable problem."""


def one_line(text: str) -> str:
    """Control characters (a key with a newline in a broken file) escaped, so errors stay one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class RoomSpecError(FallplanError):
    """A room file is missing, unreadable, or does not describe a valid room.

    Parameters
    ----------
    source : str
        The file (or ``"<memory>"``) the room came from.
    field : str
        Dotted path of the offending field, e.g. ``objects[3].polygon``.
    message : str
        What is wrong, including the offending value.
    """

    def __init__(self, source: str, field: str, message: str):
        self.source = source
        self.field = field
        location = f"{source}: {field}" if field else source
        super().__init__(one_line(f"{location}: {message}"))


class ConfigError(FallplanError, ValueError):
    """A parameter or option has an invalid value (the message names it and the value)."""


class InfeasibleError(FallplanError):
    """An optimisation problem has no acceptable solution.

    Attributes
    ----------
    solver : str or None
    status : str or None
        The solver's result code, e.g. ``kInfeasibleConstraints``.
    infeasible_constraints : list of str
        Names (descriptions) of the constraints the solver left violated.
    """

    def __init__(self, message: str, solver: str | None = None, status: str | None = None, infeasible_constraints=()):
        super().__init__(message)
        self.solver = solver
        self.status = status
        self.infeasible_constraints = list(infeasible_constraints)

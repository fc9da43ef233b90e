"""The root of mavlift's error tree.

Every error mavlift raises on purpose derives from :class:`MavliftError`, mixed with the standard class that
says what kind of failure it is (``ValueError`` for bad input, ``TimeoutError`` for a wait that ran out, ...),
so a caller can catch all of mavlift's errors at once or only one kind (python-can's ``can/exceptions.py``
pattern). The CLI turns any ``MavliftError`` into one line and exit code 2 or 1.
"""

from __future__ import annotations


class MavliftError(Exception):
    """Base class of every error mavlift raises on purpose."""


class UsageError(MavliftError):
    """Bad input on the command line (arguments that exclude each other, a bad count): one line, exit 2."""


class FieldError(MavliftError, ValueError):
    """A value a validated dataclass refuses: ``owner`` (what it belongs to, e.g. ``params``), ``key`` (the
    field, with an index for a list entry: ``k_p[1]``) and ``problem``. ``str()``: ``owner.key: problem``.

    Typed so a config reader can name the file's own table and key without parsing the message
    (``mavlift.config.files.build``)."""

    def __init__(self, owner: str, key: str, problem: str) -> None:
        self.owner = owner
        self.key = key
        self.problem = problem
        super().__init__(f"{owner}.{key}: {problem}" if owner else f"{key}: {problem}")

    def __reduce__(self) -> tuple[object, ...]:
        return FieldError, (self.owner, self.key, self.problem)

    @property
    def field(self) -> str:
        """``owner.key``."""
        return f"{self.owner}.{self.key}" if self.owner else self.key

"""The root of mavlift's error tree.

Every error mavlift raises on purpose derives from :class:`MavliftError`, mixed with the standard class that
says what kind of failure it is (``ValueError`` for bad input, ``TimeoutError`` for a wait that ran out, ...),
so a caller can catch all of mavlift's errors at once or only one kind (python-can's ``can/exceptions.py``
pattern). The CLI turns any ``MavliftError`` into one line and exit code 2 or 1.
"""

from __future__ import annotations


class MavliftError(Exception):
    """Base class of every error mavlift raises on purpose."""
